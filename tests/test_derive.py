"""The derived equations of motion against the paper's eq. (3), and generated.py against derive.py.

Eq. (3) (massless arms), q = [sigma, tau, psi, theta], per unit aircraft mass m:

    M = [[R_o^2, 0, -R_o e, R_o r], [0, R_o^2, 0, 0],
         [-R_o e, 0, Iz/m + e^2, -Iyz/m - r e], [R_o r, 0, -Iyz/m - r e, Iy/m + r^2]]
    K = g [[R_o, 0, -e, 0], [0, R_o, 0, 0], [-e, 0, d^2/R_o, 0], [0, 0, 0, r]]
    right-hand side [R_o X, -R_o Y, N - e X, M + r X] / m

The tests marked by ``pytest.importorskip("sympy")`` rerun the derivation (about 2 s); the
LagrangesMethod cross-check takes ~40 s and runs only with STATION_SLOW_TESTS=1.
"""
from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numpy as np
import pytest

from station.model import generated

GEOMETRY_NAMES = ("R_o", "d", "r", "e", "Iy_m", "Iz_m", "Iyz_m", "g")


def paper_eq3(R_o, d, r, e, Iy_m, Iz_m, Iyz_m, g):
    """M, K of eq. (3), transcribed from the paper term by term."""
    M = np.array([
        [R_o**2, 0, -R_o * e, R_o * r],
        [0, R_o**2, 0, 0],
        [-R_o * e, 0, Iz_m + e**2, -Iyz_m - r * e],
        [R_o * r, 0, -Iyz_m - r * e, Iy_m + r**2],
    ])
    K = g * np.array([
        [R_o, 0, -e, 0],
        [0, R_o, 0, 0],
        [-e, 0, d**2 / R_o, 0],
        [0, 0, 0, r],
    ])
    return M, K


def arms_by_hand(R_o, d, r, e, Iy_m, Iz_m, Iyz_m, g, mu):
    """Eq. (3) plus two slender rods of mass mu m, worked by hand (independent of derive.py).

    At first order v_P' = (R_o sigma' + d psi', -R_o tau', 0), v_Q' = (R_o sigma' - d psi', -R_o tau', 0),
    so T_arms = (mu m / 6) (|v_P'|^2 + |v_Q'|^2) = (mu m / 3) (R_o^2 sigma'^2 + R_o^2 tau'^2 + d^2 psi'^2);
    the rods' centres sit at half O's height, V_arms = -mu m g (R_o + R) cos sigma cos tau.
    """
    M, K = paper_eq3(R_o, d, r, e, Iy_m, Iz_m, Iyz_m, g)
    return (M + 2 * mu / 3 * np.diag([R_o**2, R_o**2, d**2, 0]),
            K + mu * g * np.diag([R_o, R_o, d**2 / R_o, 0]))


def random_geometry(rng: np.random.Generator) -> dict[str, float]:
    """A plausible rig and aircraft: lengths ~ 1 m, inertia/mass ~ 1 m^2, signed offsets."""
    return {
        "R_o": rng.uniform(1.0, 5.0), "d": rng.uniform(0.3, 2.0), "r": rng.uniform(0.1, 1.5),
        "e": rng.uniform(-0.2, 0.2), "Iy_m": rng.uniform(1.0, 5.0), "Iz_m": rng.uniform(2.0, 8.0),
        "Iyz_m": rng.uniform(-0.3, 0.3), "g": rng.uniform(9.78, 9.83),
    }


@pytest.mark.parametrize("seed", range(5))
def test_generated_linear_model_is_eq3(seed):
    p = random_geometry(np.random.default_rng(seed))
    M, K = generated.linear_mass_stiffness(**p)
    M_ref, K_ref = paper_eq3(**p)
    assert M.shape == K.shape == (4, 4) and M.dtype == K.dtype == np.float64
    np.testing.assert_allclose(M, M_ref, rtol=1e-14, atol=0)
    np.testing.assert_allclose(K, K_ref, rtol=1e-14, atol=0)


@pytest.mark.parametrize("seed", range(3))
def test_generated_force_and_cg_velocity_jacobians_are_eq3(seed):
    p = random_geometry(np.random.default_rng(seed))
    R_o, r, e = p["R_o"], p["r"], p["e"]
    # Columns X, Y, M, N of eq. (3)'s right-hand side [R_o X, -R_o Y, N - e X, M + r X].
    F_ref = np.array([[R_o, 0, 0, 0], [0, -R_o, 0, 0], [-e, 0, 0, 1], [r, 0, 1, 0]])
    np.testing.assert_allclose(generated.generalized_force_matrix(R_o, r, e), F_ref, rtol=1e-15, atol=0)
    J = generated.cg_velocity_jacobian(R_o, r, e)
    assert J.shape == (3, 4)
    # Virtual power: the force columns of X and Y are the rows V_X, V_Y of J_cg; no vertical c.g. rate.
    np.testing.assert_allclose(J[:2].T, F_ref[:, :2], rtol=1e-15, atol=0)
    np.testing.assert_array_equal(J[2], 0.0)


def test_generated_functions_take_complex_steps():
    p = random_geometry(np.random.default_rng(11))
    h = 1e-30
    for name in GEOMETRY_NAMES:
        stepped = {**p, name: p[name] + 1j * h}
        M, K = generated.linear_mass_stiffness(**stepped)
        assert M.dtype == K.dtype == np.complex128
        eps = 1e-6 * max(1.0, abs(p[name]))
        M_hi, K_hi = paper_eq3(**{**p, name: p[name] + eps})
        M_lo, K_lo = paper_eq3(**{**p, name: p[name] - eps})
        np.testing.assert_allclose(M.imag / h, (M_hi - M_lo) / (2 * eps), rtol=1e-7, atol=1e-8)
        np.testing.assert_allclose(K.imag / h, (K_hi - K_lo) / (2 * eps), rtol=1e-7, atol=1e-7)
        np.testing.assert_array_equal(M.real, paper_eq3(**p)[0])
    M, K = generated.arms_mass_stiffness(**p, mk=0.01 + 1j * h, mg=0.005)
    assert M.dtype == np.complex128
    np.testing.assert_allclose(M.imag / h, 2 * np.diag([p["R_o"]**2, p["R_o"]**2, p["d"]**2, 0]), rtol=1e-14)
    assert generated.cg_velocity_jacobian(2.0 + 1j * h, 0.5, 0.1).imag[0, 0] == h


def test_generated_functions_take_a_batch():
    """(B,) arrays of parameters give (B, rows, cols), each member what its own scalars give (bit for
    bit, complex steps included): the estimator builds a batch's matrices in one call."""
    rng = np.random.default_rng(5)
    members = [random_geometry(rng) for _ in range(4)]
    members[2]["e"] += 1j * 1e-30
    members[3]["R_o"] += 1j * 1e-30
    stacked = {n: np.array([m[n] for m in members], dtype=complex) for n in members[0]}
    for fn, extra in ((generated.linear_mass_stiffness, {}),
                      (generated.arms_mass_stiffness, {"mk": np.full(4, 0.01 + 0j), "mg": np.full(4, 0.005 + 0j)})):
        got = fn(**stacked, **extra)
        for b, m in enumerate(members):
            ref = fn(**{n: complex(v) for n, v in m.items()}, **{k: complex(v[b]) for k, v in extra.items()})
            for a, r in zip(got, ref):
                assert a.shape == (4, 4, 4)
                np.testing.assert_array_equal(a[b], r)
    J = generated.cg_velocity_jacobian(stacked["R_o"], stacked["r"], 0.1)   # arrays and a scalar
    assert J.shape == (4, 3, 4)
    for b, m in enumerate(members):
        np.testing.assert_array_equal(J[b], generated.cg_velocity_jacobian(complex(m["R_o"]), complex(m["r"]), 0.1))


def test_generated_files_are_up_to_date_with_derive_py():
    from station.model import generated_exact
    derive_py = Path(generated.__file__).with_name("derive.py")
    digest = hashlib.sha256(derive_py.read_bytes()).hexdigest()
    for module in (generated, generated_exact):
        assert module.SOURCE_HASH == digest, (
            f"{module.__file__} is stale: derive.py changed since it was generated; "
            "run `python -m station.model.derive`")


@pytest.mark.parametrize("seed", range(3))
def test_arms_variant_reduces_to_base_and_adds_two_slender_rods(seed):
    """Pinned arms with a uniform rod's mass ratios, mk = mu/3 and mg = mu/2, are the hand-worked rods."""
    p = random_geometry(np.random.default_rng(seed))
    M0, K0 = generated.arms_mass_stiffness(**p, mk=0.0, mg=0.0)
    M, K = generated.linear_mass_stiffness(**p)
    np.testing.assert_allclose(M0, M, rtol=1e-15, atol=0)
    np.testing.assert_allclose(K0, K, rtol=1e-15, atol=0)
    mu = 15.0 / 1916.0  # the paper's arms (15 kg each) on its 1916 kg Beaver
    M_arms, K_arms = generated.arms_mass_stiffness(**p, mk=mu / 3, mg=mu / 2)
    M_ref, K_ref = arms_by_hand(**p, mu=mu)
    np.testing.assert_allclose(M_arms, M_ref, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(K_arms, K_ref, rtol=1e-14, atol=1e-15)


# --------------------------------------------------------------------------- symbolic checks

@pytest.fixture(scope="module")
def derived():
    """(derive module, base LinearModel, arms LinearModel), derived once for the module."""
    pytest.importorskip("sympy")
    from station.model import derive
    return derive, derive.derive(), derive.derive(derive.PINNED_ARMS)


def test_derivation_simplifies_exactly_to_eq3(derived):
    import sympy as sp
    D, base, _ = derived
    R_o, d, r, e, g = D.R_o, D.d, D.r, D.e, D.g
    M_ref = sp.Matrix([
        [R_o**2, 0, -R_o * e, R_o * r],
        [0, R_o**2, 0, 0],
        [-R_o * e, 0, D.Iz_m + e**2, -D.Iyz_m - r * e],
        [R_o * r, 0, -D.Iyz_m - r * e, D.Iy_m + r**2],
    ])
    K_ref = g * sp.Matrix([[R_o, 0, -e, 0], [0, R_o, 0, 0], [-e, 0, d**2 / R_o, 0], [0, 0, 0, r]])
    F_ref = sp.Matrix([[R_o, 0, 0, 0], [0, -R_o, 0, 0], [-e, 0, 0, 1], [r, 0, 1, 0]])
    J_ref = sp.Matrix([[R_o, 0, -e, r], [0, -R_o, 0, 0], [0, 0, 0, 0]])
    assert sp.simplify(base.mass - M_ref) == sp.zeros(4, 4)
    assert sp.simplify(base.stiffness - K_ref) == sp.zeros(4, 4)
    assert sp.simplify(base.forces - F_ref) == sp.zeros(4, 4)
    assert sp.simplify(base.cg_velocity - J_ref) == sp.zeros(3, 4)
    # Roll inertia and the mass itself drop out of the per-unit-mass equations.
    assert not (base.mass.free_symbols | base.stiffness.free_symbols) & {D.Ix, D.Ixy, D.Ixz, D.m}


def test_dependent_coordinates_to_second_order(derived):
    import sympy as sp
    D, base, arms = derived
    sigma, _, psi, _ = base.independent
    assert sp.simplify(base.dependent["R"] + D.d**2 * psi**2 / (2 * D.R_o)) == 0
    assert sp.simplify(base.dependent["phi"] - sigma * psi) == 0
    assert arms.dependent == base.dependent  # the arms add mass, not kinematics


def test_generated_code_evaluates_the_derivation(derived):
    import sympy as sp
    D, base, arms = derived
    p = random_geometry(np.random.default_rng(7))
    mu = 0.02
    subs = {getattr(D, n): v for n, v in p.items()} | {D.mk: mu / 3, D.mg: mu / 2}

    def num(mat):
        return np.array(mat.xreplace(subs).evalf(), dtype=float)

    M, K = generated.linear_mass_stiffness(**p)
    np.testing.assert_allclose(M, num(base.mass), rtol=1e-14)
    np.testing.assert_allclose(K, num(base.stiffness), rtol=1e-14)
    M_a, K_a = generated.arms_mass_stiffness(**p, mk=mu / 3, mg=mu / 2)
    np.testing.assert_allclose(M_a, num(arms.mass), rtol=1e-14)
    np.testing.assert_allclose(K_a, num(arms.stiffness), rtol=1e-14)
    np.testing.assert_allclose(generated.cg_velocity_jacobian(p["R_o"], p["r"], p["e"]),
                               num(base.cg_velocity), rtol=1e-14)
    assert sp.simplify(arms.mass.subs({D.mk: 0, D.mg: 0}) - base.mass) == sp.zeros(4, 4)
    assert sp.simplify(arms.stiffness.subs({D.mk: 0, D.mg: 0}) - base.stiffness) == sp.zeros(4, 4)


# --------------------------------------------------------------------------- exact nonlinear model

class NumericNonlinear:
    """The exact T, V, f of derive.nonlinear_model as numpy functions at fixed parameter values."""

    def __init__(self, D, extra_bodies, values):
        import sympy as sp
        nl = D.nonlinear_model(extra_bodies)
        x, xd = nl.coordinates, nl.speeds
        f = sp.Matrix(nl.constraints).xreplace(values)
        self.dep = [D.COORDINATE_NAMES.index(n) for n in D.DEPENDENT]
        self.ind = [D.COORDINATE_NAMES.index(n) for n in D.INDEPENDENT]
        self.kinetic = sp.lambdify([x, xd], nl.kinetic.xreplace(values), "numpy")
        self.potential = sp.lambdify([x], nl.potential.xreplace(values), "numpy")
        self.constraints = sp.lambdify([x], f, "numpy")
        self.constraint_jacobian = sp.lambdify([x], f.jacobian(x), "numpy")

    def solve_dependent(self, q, guess):
        """Full x with R, phi solved from f(x) = 0 by Newton, starting from guess [R, phi]."""
        x = np.zeros(6)
        x[self.ind], x[self.dep] = q, guess
        for _ in range(50):
            f = np.ravel(self.constraints(x))
            step = np.linalg.solve(np.asarray(self.constraint_jacobian(x))[:, self.dep], f)
            x[self.dep] -= step
            if np.max(np.abs(step)) < 1e-17:
                break
        assert np.max(np.abs(np.ravel(self.constraints(x)))) < 1e-13
        return x

    def dependent_rates(self, x, q_dot):
        """Full x' with R', phi' from the constraint rates J x' = 0."""
        jac = np.asarray(self.constraint_jacobian(x))
        xd = np.zeros(6)
        xd[self.ind] = q_dot
        xd[self.dep] = -np.linalg.solve(jac[:, self.dep], jac[:, self.ind] @ q_dot)
        return xd


@pytest.mark.parametrize("variant", ["base", "arms"])
def test_exact_energies_at_small_amplitude_match_the_quadratic_forms(derived, variant):
    D, _, _ = derived
    p = random_geometry(np.random.default_rng(3))
    mass, mu = 2.5, 0.01
    inertia = {"Ix": 3.0, "Iy": p["Iy_m"] * mass, "Iz": p["Iz_m"] * mass, "Iyz": p["Iyz_m"] * mass,
               "Ixy": 0.2, "Ixz": -0.4}
    values = {getattr(D, n): v for n, v in p.items() if not n.endswith("_m")}
    values |= {getattr(D, n): v for n, v in inertia.items()} | {D.m: mass, D.m_a: mu * mass}
    if variant == "base":
        model = NumericNonlinear(D, (), values)
        M, K = generated.linear_mass_stiffness(**p)
    else:
        model = NumericNonlinear(D, D.ARMS, values)
        M, K = generated.arms_mass_stiffness(**p, mk=mu / 3, mg=mu / 2)
    rest = model.solve_dependent(np.zeros(4), [0.0, 0.0])
    np.testing.assert_allclose(rest, 0.0, atol=1e-15)
    v0 = model.potential(rest)

    rng = np.random.default_rng(5)
    direction, rate_direction = rng.normal(size=4), rng.normal(size=4)
    errors = []
    for amplitude in (1e-2, 5e-3, 2.5e-3):
        q, q_dot = amplitude * direction, amplitude * rate_direction
        sigma, _, psi, _ = q
        series = [-p["d"]**2 * psi**2 / (2 * p["R_o"]), sigma * psi]  # R, phi to second order
        x = model.solve_dependent(q, series)
        # The second-order series leaves a third-order residual.
        assert np.max(np.abs(x[model.dep] - series)) < 10 * amplitude**3
        v_quadratic = 0.5 * q @ K @ q * mass
        t_quadratic = 0.5 * q_dot @ M @ q_dot * mass
        v_err = abs(model.potential(x) - v0 - v_quadratic) / v_quadratic
        t_err = abs(model.kinetic(x, model.dependent_rates(x, q_dot)) - t_quadratic) / t_quadratic
        errors.append(max(v_err, t_err))
        assert errors[-1] < 5 * amplitude
    # The relative error is of first order in the amplitude: halving it halves the error, or better.
    assert errors[1] < 0.6 * errors[0] and errors[2] < 0.6 * errors[1]


@pytest.mark.skipif(not os.environ.get("STATION_SLOW_TESTS"),
                    reason="LagrangesMethod cross-check takes ~40 s; set STATION_SLOW_TESTS=1 to run it")
def test_lagranges_method_with_holonomic_constraints_agrees(derived):
    """Eq. (1) with its multipliers, linearised by sympy's Linearizer, gives the same eq. (3)."""
    import sympy as sp
    from sympy.physics import mechanics as me
    D, _, _ = derived
    kin = D.rig_kinematics()
    aircraft = D.aircraft_body(kin)
    R, sigma, tau, psi, theta, phi = kin.coordinates
    q_ind, q_dep = [sigma, tau, psi, theta], [R, phi]
    lagranges = me.LagrangesMethod(me.Lagrangian(kin.inertial, aircraft), q_ind + q_dep,
                                   hol_coneqs=list(D.arm_constraints(kin)), frame=kin.inertial)
    equations = lagranges.form_lagranges_equations()
    rest = {c: 0 for c in kin.coordinates} | {c.diff(): 0 for c in kin.coordinates}
    rest |= {c.diff().diff(): 0 for c in kin.coordinates}
    multipliers = sp.solve(list(equations.subs(rest)), list(lagranges.lam_vec), dict=True)[0]
    linearizer = lagranges.to_linearizer(q_ind=q_ind, qd_ind=[c.diff() for c in q_ind],
                                         q_dep=q_dep, qd_dep=[c.diff() for c in q_dep])
    M_lin, A_lin, _ = linearizer.linearize(op_point=[rest, multipliers], A_and_B=False)

    p = random_geometry(np.random.default_rng(9))
    mass = 3.0
    values = {getattr(D, n): v for n, v in p.items() if not n.endswith("_m")}
    values |= {D.m: mass, D.Iy: p["Iy_m"] * mass, D.Iz: p["Iz_m"] * mass, D.Iyz: p["Iyz_m"] * mass,
               D.Ix: 4.0, D.Ixy: 0.3, D.Ixz: -0.2}
    # Unknowns [q_ind', q_dep', u_ind', u_dep', lambda] (14) against the state [q_ind, u_ind] (8).
    rates = np.linalg.solve(np.array(M_lin.xreplace(values).evalf(), dtype=float),
                            np.array(A_lin.xreplace(values).evalf(), dtype=float))
    M, K = generated.linear_mass_stiffness(**p)
    np.testing.assert_allclose(rates[6:10, :4], -np.linalg.solve(M, K), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(rates[6:10, 4:], 0.0, atol=1e-12)
