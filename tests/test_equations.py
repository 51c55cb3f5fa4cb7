"""Eqs. (4) and (6) of the station (station/model/equations.py via LinearModel) against references
built independently of equations.py and linear.py, from the derivation's own kinematics.

The simulator integrates the estimator's own equations, so these are the only independent checks of
the damping law and the output equation:

1. Output equation (6). tests/_kinematics.py takes the IMU point M = O + R_IB rho_M of
   station.model.derive.rig_kinematics(), differentiates its position twice in F_I with sympy,
   subtracts gravity (f = a - g e_z, Z down), expresses it in F_B, takes omega_B from F_B's angular
   velocity in F_I, replaces R and phi by the derivation's second-order series and linearises in
   (q, q', q''). q'' comes from eq. (3), M q'' + K q = Q, with derive.derive()'s M and K and the
   damping forces Q of check 2 (included consistently); the result goes to F_M with
   C_MB = small_rotation(rho) dcm_from_euler(nominal) (station.frames: the frame convention, not the
   equation under test) and gets the biases. Compared with LinearModel (R_l = R_o) through
   `trajectory(...).observe` and `outputs`, to 1e-12 of the dynamic part of y.
   A second-order check documents what eq. (6) leaves out: the exact kinematics (R, phi solved from
   the arm constraints by Newton, their rates by differentiating the constraints) differ from the
   station's output by terms quadratic in the amplitude (the difference falls by 4 when the amplitude
   halves), e.g. the roll rate p = phi' - psi' sin theta ~ (sigma psi)' - psi' theta.
2. Damping (4) by virtual power: Q = J_cg^T [X, Y, 0] + J_w^T [0, M, N] per unit mass with
   V_cg = J_cg q', omega_B = J_w q' from the same kinematics, X = -m (d_X V_X^2 sign V_X + c_X V_X), ...
   against equations.damping_forces with LinearModel's jac, for every sign of V_X, V_Y, psi', theta'.
3. The state-space right-hand side (5): trajectory(...).rhs = [q', M^-1 (-K q + Q)].
"""
from __future__ import annotations

import itertools

import numpy as np
import pytest

pytest.importorskip("sympy")

from station import frames  # noqa: E402
from station.constants import G0  # noqa: E402
from station.model.contract import batch  # noqa: E402
from station.model.equations import DAMPING, damping_forces  # noqa: E402
from station.model.linear import LinearModel  # noqa: E402
from station.rig import Rig  # noqa: E402

import _kinematics as kinematics  # noqa: E402

OUTPUT_RTOL = 1e-12
"""Largest |y_station - y_reference| allowed, relative to the largest dynamic part |y_ref - y_ref(rest)|."""
DAMPING_RTOL = 1e-13
RHS_RTOL = 1e-13


@pytest.fixture(scope="module")
def ref() -> kinematics.Reference:
    """The sympy reference, derived and lambdified once for the module (~3 s)."""
    return kinematics.build()


# --------------------------------------------------------------------------- random cases

def random_case(seed: int, damped: bool = True, level: bool = False) -> dict:
    """A plausible rig, aircraft, IMU installation, biases and damping coefficients."""
    rng = np.random.default_rng(seed)
    R_o, d = rng.uniform(1.0, 5.0), rng.uniform(0.3, 2.0)
    mass = rng.uniform(200.0, 3000.0)
    pos = tuple(rng.uniform(-1.5, 1.5, 3))
    orient = (0.0, 0.0, 0.0) if level else tuple(rng.uniform(-180.0, 180.0, 3) * [1, 0.5, 1])
    rig = Rig(pendulum_length=R_o, half_separation=d, mass=mass, imu_position=pos,
              imu_orientation_deg=orient)
    inertia_m = (rng.uniform(1.0, 5.0), rng.uniform(2.0, 8.0), rng.uniform(-0.3, 0.3))
    r, e = rng.uniform(0.1, 1.5), rng.uniform(-0.2, 0.2)
    coeffs = dict(zip(DAMPING, (np.concatenate([rng.uniform(0.05, 0.5, 2), rng.uniform(0.1, 2.0, 2),
                                                rng.uniform(0.01, 0.2, 2), rng.uniform(0.05, 1.0, 2)])
                                if damped else np.zeros(8))))
    rho = np.zeros(3) if level else rng.uniform(-0.05, 0.05, 3)
    bias = np.zeros(6) if level else rng.normal(0.0, [0.01, 0.01, 0.01, 0.1, 0.1, 0.1])
    values = LinearModel().default_parameters(rig).values()
    values.update({"r": r, "e": e, "Iy_B": inertia_m[0] * mass, "Iz_B": inertia_m[1] * mass,
                   "Iyz_B": inertia_m[2] * mass, "R_l": R_o,
                   "x_M": pos[0], "y_M": pos[1], "z_M": pos[2],
                   "rho_x_M": rho[0], "rho_y_M": rho[1], "rho_z_M": rho[2],
                   **{f"bias_{k}": b for k, b in zip(("p", "q", "r", "ax", "ay", "az"), bias)},
                   **coeffs})
    c_mb = frames.small_rotation(rho) @ frames.dcm_from_euler(*np.radians(orient))
    return dict(rig=rig, values=values, geom=(R_o, d, r, e, G0), inertia_m=inertia_m, pos=pos,
                coeffs=coeffs, c_mb=c_mb, bias=bias, rng=rng)


def random_states(rng: np.random.Generator, n: int, angle: float = 0.05, rate: float = 0.1) -> np.ndarray:
    """n states [q, q'] (n, 8): small angles [rad] and rates [rad/s] of both signs."""
    return np.hstack([rng.normal(0.0, angle, (n, 4)), rng.normal(0.0, rate, (n, 4))])


# --------------------------------------------------------------------------- the references

def damping_reference(ref, case, qd: np.ndarray) -> np.ndarray:
    """Eq. (4) by virtual power, per unit mass: Q = J_cg^T [X, Y, 0] + J_w^T [0, M, N] (4,)."""
    c, geom = case["coeffs"], case["geom"]
    j_cg, j_w = ref.j_cg(geom), ref.j_w(geom)
    v_x, v_y, _ = j_cg @ qd                          # c.g. velocity along X_B, Y_B
    _, q_rate, r_rate = j_w @ qd                     # body rates about Y_B (theta'), Z_B (psi')

    def law(d_, c_, v):
        return -(d_ * v ** 2 * np.sign(v) + c_ * v)

    force = np.array([law(c["dX"], c["cX"], v_x), law(c["dY"], c["cY"], v_y), 0.0])
    moment = np.array([0.0, law(c["dM"], c["cM"], q_rate), law(c["dN"], c["cN"], r_rate)])
    return j_cg.T @ force + j_w.T @ moment


def accelerations(ref, case, x: np.ndarray, damped: bool = True) -> np.ndarray:
    """q'' of eq. (3): M q'' = -K q + Q, derive.derive()'s M, K and the reference damping Q."""
    m_, k_ = ref.mass_stiffness(case["geom"], case["inertia_m"])
    q, qd = x[:4], x[4:]
    w = damping_reference(ref, case, qd) if damped else np.zeros(4)
    return np.linalg.solve(m_, -k_ @ q + w)


def to_measurement_frame(case, y_b: np.ndarray) -> np.ndarray:
    """[omega_B; f_B] (6,) in F_B -> y (6,) in F_M with the biases."""
    c = case["c_mb"]
    return np.concatenate([c @ y_b[:3], c @ y_b[3:]]) + case["bias"]


def output_reference(ref, case, xs: np.ndarray) -> np.ndarray:
    """Eq. (6) rebuilt from the sympy kinematics, first order: y (N, 6) in F_M for states xs (N, 8)."""
    y_rest, h_q, h_qd, h_qdd = ref.linear(case["pos"], case["geom"])
    out = []
    for x in xs:
        qdd = accelerations(ref, case, x)
        y_b = y_rest.ravel() + h_q @ x[:4] + h_qd @ x[4:] + h_qdd @ qdd
        out.append(to_measurement_frame(case, y_b))
    return np.array(out)


def station_outputs(case, xs: np.ndarray) -> np.ndarray:
    return LinearModel().trajectory(case["values"], case["rig"]).observe(xs)


def relative_error(y, y_ref, y_rest) -> float:
    """max |y - y_ref| over the largest dynamic part |y_ref - y_rest|."""
    return float(np.abs(y - y_ref).max() / np.abs(y_ref - y_rest).max())


# --------------------------------------------------------------------------- 1. eq. (6)

def test_reference_jacobians_are_the_derivations(ref):
    """The reference pipeline's J_cg and J_w agree with derive.derive()'s own (and are first order)."""
    for seed in range(3):
        geom = random_case(seed)["geom"]
        np.testing.assert_allclose(ref.j_cg(geom), ref.derived_j_cg(geom), rtol=0, atol=1e-15)
        np.testing.assert_allclose(ref.j_w(geom), ref.derived_j_w(geom), rtol=0, atol=1e-15)


@pytest.mark.parametrize("seed", range(6))
def test_output_equation_matches_the_kinematics(ref, seed):
    """Eq. (6) of the station = the IMU's linearised acceleration minus gravity, and body rates, in F_M,
    random rig, IMU position, orientation (any attitude), biases and damping."""
    case = random_case(seed)
    xs = random_states(case["rng"], 12)
    y_ref = output_reference(ref, case, xs)
    y_rest = output_reference(ref, case, np.zeros((1, 8)))
    y = station_outputs(case, xs)
    assert y.shape == (12, 6)
    assert relative_error(y, y_ref, y_rest) < OUTPUT_RTOL


@pytest.mark.parametrize("seed", range(2))
def test_output_equation_without_damping_matches_the_kinematics(ref, seed):
    case = random_case(100 + seed, damped=False)
    xs = random_states(case["rng"], 8)
    y_ref = output_reference(ref, case, xs)
    y_rest = output_reference(ref, case, np.zeros((1, 8)))
    assert relative_error(station_outputs(case, xs), y_ref, y_rest) < OUTPUT_RTOL


def test_outputs_at_the_initial_state_match_the_kinematics(ref):
    """The batch path, LinearModel.outputs (complex arithmetic), at t = 0 where x = x0."""
    case = random_case(7)
    x0 = random_states(case["rng"], 1)[0]
    names = ("sigma", "tau", "psi", "theta")
    values = dict(case["values"])
    values.update({f"{n}_0": v for n, v in zip(names, x0[:4])})
    values.update({f"{n}_dot_0": v for n, v in zip(names, x0[4:])})
    t = np.arange(5) * 0.05
    y = np.real(LinearModel().outputs(batch(values), t, case["rig"])[0, 0])
    y_ref = output_reference(ref, case, x0[None])[0]
    y_rest = output_reference(ref, case, np.zeros((1, 8)))[0]
    assert relative_error(y, y_ref, y_rest) < OUTPUT_RTOL


def test_rest_level_imu_reads_minus_g(ref):
    """At rest a level IMU (F_M = F_B, no biases) reads Az_M = -g and nothing else, in the station,
    in the linearised reference and in the exact kinematics."""
    case = random_case(3, level=True)
    expected = np.array([0, 0, 0, 0, 0, -G0])
    y = station_outputs(case, np.zeros((1, 8)))[0]
    np.testing.assert_allclose(y, expected, rtol=0, atol=1e-15)
    np.testing.assert_allclose(output_reference(ref, case, np.zeros((1, 8)))[0], expected, rtol=0, atol=1e-15)
    z = np.zeros(6)
    np.testing.assert_allclose(ref.exact(z, z, z, case["pos"], case["geom"]), expected, rtol=0, atol=1e-15)


def exact_outputs(ref, case, x: np.ndarray) -> np.ndarray:
    """Exact kinematics in F_M at the state x (8,), with q'' from eq. (3) (undamped): R, phi and their
    rates solved from the arm constraints, no linearisation."""
    qdd = accelerations(ref, case, x, damped=False)
    x6, xd6, xdd6 = kinematics.solve_dependent(ref, x[:4], x[4:], qdd, case["geom"])
    assert np.abs(ref.constraints(x6, case["geom"])).max() < 1e-13
    return to_measurement_frame(case, ref.exact(x6, xd6, xdd6, case["pos"], case["geom"]))


@pytest.mark.parametrize("seed", range(3))
def test_output_equation_misses_second_order_terms(ref, seed):
    """What eq. (6) leaves out: at amplitude a the exact kinematics differ from the station's output by
    O(a^2) (the difference falls 4-fold when a halves); the roll rate, zero in eq. (6), is
    p = phi' - psi' sin theta = (sigma psi)' - psi' theta + O(a^3). The series R, phi of derive.py keep
    the arms' length to O(a^3)."""
    case = random_case(200 + seed, damped=False, level=True)
    rng = case["rng"]
    x1 = np.hstack([rng.uniform(0.5, 1.0, 4) * rng.choice([-1, 1], 4),
                    rng.uniform(0.5, 1.0, 4) * rng.choice([-1, 1], 4)])   # direction: rad, rad/s
    amplitudes = np.array([0.02, 0.01, 0.005])
    diffs, arm = [], []
    for a in amplitudes:
        x = a * x1
        diffs.append(exact_outputs(ref, case, x) - station_outputs(case, x[None])[0])
        q = x[:4]
        x6 = np.zeros(6)
        x6[kinematics.IND] = q
        x6[kinematics.DEP] = ref.dependent_series(q, case["geom"])
        arm.append(np.abs(ref.constraints(x6, case["geom"])).max())
    norms = np.linalg.norm(diffs, axis=1)
    ratios = norms[:-1] / norms[1:]
    assert np.all((ratios > 3.6) & (ratios < 4.4)), ratios
    # Not merely small: the first-order output equation is right only to first order.
    assert norms[-1] > 1e-3 * amplitudes[-1] ** 2
    sigma, tau, psi, theta, sigma_d, tau_d, psi_d, theta_d = x1
    roll_2 = sigma_d * psi + sigma * psi_d - psi_d * theta          # second-order roll rate coefficient
    for a, diff in zip(amplitudes, diffs):          # the level IMU's p_M is p_B: eq. (6) gives 0
        assert abs(diff[0] / a ** 2 - roll_2) < 5 * a * max(1.0, abs(roll_2)), (a, diff[0] / a ** 2, roll_2)
    assert np.all(np.array(arm[:-1]) / np.array(arm[1:]) > 7.0)      # arm length error O(a^3)


# --------------------------------------------------------------------------- 2. eq. (4)

def damping_states(case, ref) -> np.ndarray:
    """States (N, 8) whose V_X, V_Y, psi', theta' take every one of the 16 sign combinations, with
    random magnitudes; sigma', tau' are solved from the chosen c.g. velocities through J_cg."""
    rng = case["rng"]
    j_cg = ref.j_cg(case["geom"])
    states = []
    for signs in itertools.product((-1.0, 1.0), repeat=4):
        for _ in range(2):
            v_x, v_y, psi_d, theta_d = np.array(signs) * rng.uniform(0.02, 0.5, 4)
            # [V_X, V_Y] = J_cg[:2, :2] [sigma', tau'] + J_cg[:2, 2:] [psi', theta']
            sway = np.linalg.solve(j_cg[:2, :2], [v_x, v_y] - j_cg[:2, 2:] @ [psi_d, theta_d])
            qd = np.array([*sway, psi_d, theta_d])
            assert np.allclose((j_cg @ qd)[:2], [v_x, v_y], rtol=1e-12, atol=0)
            states.append(np.concatenate([rng.normal(0, 0.05, 4), qd]))
    return np.array(states)


@pytest.mark.parametrize("seed", range(4))
def test_damping_is_eq4_by_virtual_power(ref, seed):
    case = random_case(300 + seed)
    sy = LinearModel().system(batch(case["values"]), case["rig"])
    jac = np.ascontiguousarray(np.real(sy.jac[:1]))
    dc = np.array([[case["coeffs"][n] for n in DAMPING]])
    # The station's damping kinematics and coefficient vector are the derivation's and DAMPING's.
    np.testing.assert_allclose(jac[0], ref.j_cg(case["geom"])[:2], rtol=1e-15, atol=1e-15)
    np.testing.assert_array_equal(np.real(sy.dc[0]), dc[0])
    xs = damping_states(case, ref)
    w = damping_forces(np.ascontiguousarray(xs[None]), jac, dc)[0]
    w_ref = np.array([damping_reference(ref, case, x[4:]) for x in xs])
    scale = np.abs(w_ref).max(axis=1, keepdims=True)
    assert np.all(np.abs(w - w_ref) <= DAMPING_RTOL * scale)
    # Dissipative: the damping's power Q . q' = X V_X + Y V_Y + M theta' + N psi' < 0; and odd in q'.
    assert np.all(np.einsum("ij,ij->i", w, xs[:, 4:]) < 0)
    flipped = xs.copy()
    flipped[:, 4:] *= -1
    np.testing.assert_allclose(damping_forces(np.ascontiguousarray(flipped[None]), jac, dc)[0], -w,
                               rtol=1e-15, atol=0)


@pytest.mark.parametrize("name", DAMPING)
def test_each_damping_coefficient_acts_on_its_own_velocity(ref, name):
    """One coefficient at a time: a swapped or mis-signed coefficient shows here by name."""
    case = random_case(400)
    case["coeffs"] = {n: (0.7 if n == name else 0.0) for n in DAMPING}
    sy = LinearModel().system(batch(case["values"]), case["rig"])
    jac = np.ascontiguousarray(np.real(sy.jac[:1]))
    dc = np.array([[case["coeffs"][n] for n in DAMPING]])
    xs = damping_states(case, ref)
    w = damping_forces(np.ascontiguousarray(xs[None]), jac, dc)[0]
    w_ref = np.array([damping_reference(ref, case, x[4:]) for x in xs])
    np.testing.assert_allclose(w, w_ref, rtol=DAMPING_RTOL, atol=DAMPING_RTOL * np.abs(w_ref).max())


# --------------------------------------------------------------------------- 3. eq. (5)

@pytest.mark.parametrize("damped", [False, True])
def test_state_space_rhs_is_eq3(ref, damped):
    """x' = [q', M^-1 (-K q + Q)] with derive.derive()'s M, K (Q = 0 without damping)."""
    for seed in range(3):
        case = random_case(500 + seed, damped=damped)
        traj = LinearModel().trajectory(case["values"], case["rig"])
        for x in random_states(case["rng"], 6):
            got = traj.rhs(0.0, x)
            want = np.concatenate([x[4:], accelerations(ref, case, x, damped=damped)])
            np.testing.assert_allclose(got, want, rtol=0, atol=RHS_RTOL * np.abs(want).max())


@pytest.mark.parametrize("scale", [0.0, 1e-6, 0.01, 0.3, 1.0])
def test_compiled_imu_orientation_is_the_frames_series_and_its_complex_step(scale):
    """equations.imu_dcm (compiled, what LinearModel.dcm evaluates) against station.frames'
    small_rotation(rho) dcm_from_euler(nominal): the values and the complex-step derivatives along
    rho_x, rho_y, rho_z agree to rounding, real and complex, from rho = 0 to 1 rad."""
    from station import frames
    from station.model.contract import complex_step_batch
    from station.model.equations import imu_dcm
    rho = np.random.default_rng(7).normal(scale=scale, size=3)
    names = ["rho_x_M", "rho_y_M", "rho_z_M"]
    v, h = complex_step_batch(dict(zip(names, rho)), names)
    r = np.stack([v[n] for n in names], -1)
    nominal = frames.dcm_from_euler(0.4, -1.2, 2.5)
    ref = frames.small_rotation(r) @ nominal
    got = imu_dcm(r, nominal.astype(complex))
    assert np.max(np.abs(got.real - ref.real)) < 1e-15
    assert np.max(np.abs((got[1:].imag - ref[1:].imag) / h[:, None, None])) < 1e-15
    assert np.max(np.abs(got[1:].imag / h[:, None, None])) > 0.1   # the derivatives are there
    real = imu_dcm(np.ascontiguousarray(rho[None]), nominal)
    assert real.dtype == np.float64 and np.max(np.abs(real[0] - ref[0].real)) < 1e-15
