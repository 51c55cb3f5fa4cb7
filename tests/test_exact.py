"""The exact physics: Kane's assembly equals the derived Lagrangian, the arms keep their length, the
small-amplitude limit is eq. (3), the integration is accurate, and the simulated effects do what they say.

(The independent check against another multibody engine is tests/test_mujoco.py.)
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from station.io.presets import load_preset, preset_truth
from station.model import exact
from station.model.contract import batch
from station.model.equations import DAMPING, damping
from station.model.linear import LinearModel
from station.simulation import simulate, truth_parameters
from station.simulation.exact import EFFECTS, exact_motion, exact_parameters, parse_effect, simulate_exact

P_BEAVER = np.array([2.5, 1.0, 0.4, 0.025, 9.80665, 1.8, 3.3, 5.1, 0.01, 0.15, 0.012, 0.004, 0.005,
                     0.95, 0.25, 0.3])


@pytest.fixture(scope="module")
def lagrangian():
    """The exact equations of derive.exact_equations as numpy functions (sympy lambdify)."""
    sp = pytest.importorskip("sympy")
    from station.model import derive as D
    eq = D.exact_equations()
    args = list(D.X_SYMBOLS) + list(D.XD_SYMBOLS) + list(D.EXACT_PARAMETERS)
    f = {name: sp.lambdify(args, mat, "numpy") for name, mat in (
        ("M", eq.mass), ("b", eq.bias), ("A", eq.constraint_jacobian), ("a", eq.constraint_bias),
        ("f", eq.constraints))}
    f["imu"] = sp.lambdify(args + list(D.XDD_SYMBOLS),
                           sp.Matrix(eq.imu[0]) * sp.Matrix(D.XDD_SYMBOLS) + eq.imu[1], "numpy")
    return f


def kinematics(s, p):
    wk = exact._work(np.dtype(float))
    exact.state_kinematics(s, p, wk)
    return wk[exact.W_X], wk[exact.W_XD]


@pytest.mark.parametrize("amplitude", [0.3, 0.05, 1e-3])
def test_kane_assembly_equals_the_lagrangian(lagrangian, amplitude):
    """Same accelerations and IMU specific force as the constrained Lagrange equations derived by sympy,
    with massive arms, products of inertia and an offset c.g., far from rest."""
    rng = np.random.default_rng(int(amplitude * 1e4))
    s = rng.normal(size=8) * amplitude
    fc = exact.forcing_vector()
    xdd = np.empty(6)
    exact.accelerations(s, P_BEAVER, fc, xdd)
    x, xd = kinematics(s, P_BEAVER)
    args = (*x, *xd, *P_BEAVER)
    f = np.ravel(lagrangian["f"](*args))
    A = np.asarray(lagrangian["A"](*args), float)
    assert np.abs(f).max() < 1e-13            # the arms have length R_o exactly
    assert np.abs(A @ xd).max() < 1e-13       # and keep it
    K = np.zeros((8, 8))
    K[:6, :6] = lagrangian["M"](*args)
    K[:6, 6:], K[6:, :6] = A.T, A
    ref = np.linalg.solve(K, np.concatenate([-np.ravel(lagrangian["b"](*args)), -np.ravel(lagrangian["a"](*args))]))
    assert np.abs(ref[:6] - xdd).max() < 1e-12 * max(np.abs(ref[:6]).max(), 1e-3)
    y = np.empty(6)
    exact.imu_outputs(s, P_BEAVER, fc, np.eye(3), np.zeros(6), y)
    np.testing.assert_allclose(y[3:], np.ravel(lagrangian["imu"](*args, *xdd)), rtol=0, atol=1e-12)


def test_small_amplitude_is_eq3_with_the_damping_of_eq4():
    """At 1e-6 rad the exact accelerations are the linear model's (R_l = R_o) to 1e-5 relative."""
    rig = load_preset("beaver")
    values = dict(truth_parameters(rig, preset_truth("beaver")).values(), R_l=rig.pendulum_length)
    sy = LinearModel().system(batch(values), rig)
    p = exact_parameters(rig, values)
    fc = exact.forcing_vector([values[n] for n in DAMPING])
    rng = np.random.default_rng(0)
    for _ in range(5):
        s = rng.normal(size=8) * 1e-6
        xdd = np.empty(6)
        exact.accelerations(s, p, fc, xdd)
        w = np.empty(4)
        damping(s, np.real(sy.jac[0]).copy(), np.real(sy.dc[0]).copy(), w)
        lin = np.real(sy.A[0]) @ s[:4] + np.real(sy.Minv[0]) @ w
        assert np.abs(xdd[1:5] - lin).max() < 1e-5 * np.abs(lin).max()


def test_the_integration_is_far_below_the_resolution():
    """RK4 on the fine grid against scipy's DOP853 at rtol 1e-12, 30 s of the Beaver swing."""
    import scipy.integrate
    rig = load_preset("beaver")
    values = truth_parameters(rig, preset_truth("beaver")).values()
    t, states, y = exact_motion(rig, values, 30.0)
    p = exact_parameters(rig, values)
    fc = exact.forcing_vector([values[n] for n in DAMPING])
    ref = scipy.integrate.solve_ivp(lambda _t, s: exact.rhs(s, p, fc), (0.0, 30.0), states[t == 0][0],
                                    method="DOP853", rtol=1e-12, atol=1e-15, t_eval=t[t >= 0])
    from station.simulation.exact import _c_mb
    y_ref = exact.observe_states(np.ascontiguousarray(ref.y.T), p, fc, _c_mb(rig, values), np.zeros(6))
    err = np.abs(y[t >= 0] - y_ref).max(axis=0) / np.asarray(rig.resolution)
    assert err.max() < 1e-3, err


def test_exact_equals_linear_simulation_at_a_small_push():
    """A push of 1/10 of the preset's: the exact and the linear simulators' data agree to the
    quantisation (same noise); at the full push they do not (second-order kinematics)."""
    rig = load_preset("beaver")
    truth = preset_truth("beaver")
    lin_truth = dataclasses.replace(truth, values={k: v * (0.1 if k.endswith("_0") else 1.0)
                                                   for k, v in dict(truth.values, R_l=rig.pendulum_length).items()})
    small = simulate_exact(rig, truth, seed=0, push=0.1)
    lin = simulate(rig, lin_truth, seed=0)
    assert np.abs(small.y - lin.y).max(axis=0) @ (1 / np.asarray(rig.resolution)) <= 6 * 1.01
    full = simulate_exact(rig, truth, seed=0)
    lin_full = simulate(rig, dataclasses.replace(truth, values=dict(truth.values, R_l=rig.pendulum_length)), seed=0)
    assert np.abs(full.y[:, 0] - lin_full.y[:, 0]).max() > 10 * rig.resolution[0]   # the roll rate of phi = sigma psi


def test_arms_keep_their_length_along_a_large_swing():
    """Six times the preset's push, 15 kg arms: |P' - P| = |Q' - Q| = R_o at every sample (no drift)."""
    rig = load_preset("beaver")
    values = dict(truth_parameters(rig, preset_truth("beaver")).values())
    values |= {k: 6 * v for k, v in values.items() if k.endswith("_0")}
    t, states, _ = exact_motion(rig, values, 10.0, arm_mass=15.0)
    p = exact_parameters(rig, values, arm_mass=15.0)
    assert np.abs(states[:, 2]).max() > 0.1 or np.abs(states[:, 0]).max() > 0.05   # a large swing
    worst = 0.0
    for s in states[::50]:
        wk = exact._work(np.dtype(float))
        exact.state_kinematics(s, p, wk)
        Pp, Qp = wk[exact.W_PP], wk[exact.W_QP]
        for low, up in ((Pp, (0.0, -p[1], 0.0)), (Qp, (0.0, p[1], 0.0))):
            worst = max(worst, abs(np.linalg.norm(low - np.array(up)) - p[0]))
    assert worst < 1e-12, worst


def test_effects_parse_and_refuse_bad_values():
    assert parse_effect("arm-dynamics=15") == ("arm-dynamics", 15.0)
    assert parse_effect("gyro-scale=q:1.01,r:0.99") == ("gyro-scale", {"q": 1.01, "r": 0.99})
    assert parse_effect("clock-rate") == ("clock-rate", None)
    from station.errors import StationError
    for bad in ("no-such=1", "gyro-scale", "gyro-scale=x:2", "time-offset=fast", "clock-rate=p:1"):
        with pytest.raises(StationError):
            parse_effect(bad)
    assert set(EFFECTS) >= {"arm-dynamics", "lateral-friction", "viscous-damping", "gyro-scale", "accel-scale",
                            "time-offset", "accel-bias", "clock-rate", "pendulum-length"}


def test_instrument_effects_change_what_they_name():
    rig = load_preset("beaver")
    truth = dataclasses.replace(preset_truth("beaver"), noise_scale=0.0)
    base = simulate_exact(rig, truth, seed=0)
    gyro = simulate_exact(rig, truth, {"gyro-scale": 57.29578}, seed=0)
    ratio = np.std(gyro.y[:, :3], axis=0) / np.std(base.y[:, :3], axis=0)   # the biases are not scaled
    np.testing.assert_allclose(ratio, 57.29578, rtol=2e-3)
    assert np.array_equal(gyro.y[:, 3:], base.y[:, 3:])
    acc = simulate_exact(rig, truth, {"accel-scale": 1 / 9.80665}, seed=0)
    assert abs(np.mean(acc.y[:, 5]) + 1.0) < 0.01
    clock = simulate_exact(rig, truth, {"clock-rate": 0.02}, seed=0)
    assert np.allclose(np.diff(clock.t_acq), 1.02 / 20.0) and np.array_equal(clock.y, base.y)
    bias = simulate_exact(rig, truth, {"accel-bias": {"ay": 0.01}}, seed=0)
    assert abs(np.mean(bias.y[:, 4] - base.y[:, 4]) - 0.01) < 1e-3


@pytest.fixture(scope="module")
def complex_functions():
    """Compiled z -> station.model.complexstep's (sin, cos, sqrt, tanh, asin, atan)(z), and the same
    of numba's own functions."""
    import numba
    from station.model.complexstep import casin, catan, ccos, csin, csqrt, ctanh

    @numba.njit
    def ours(z):
        return csin(z), ccos(z), csqrt(z), ctanh(z), casin(z), catan(z)

    @numba.njit
    def numbas(z):
        return np.sin(z), np.cos(z), np.sqrt(z), np.tanh(z), np.arcsin(z), np.arctan(z)

    return ours, numbas


@pytest.mark.parametrize("im", [0.0, 1e-30, 1e-12, 1e-6, 0.3])
def test_complex_step_functions_are_numbas_complex_functions(im, complex_functions):
    """station.model.complexstep's sin, cos and sqrt (what the generated exact kinematics call):
    for a complex step's tiny imaginary part the first-order form is numba's complex function bit for
    bit; for a larger one, and a square root off the positive real axis, they are numba's own to
    rounding; real arguments stay real."""
    ours, numbas = complex_functions
    for re in (-2.5, -0.3, 1e-9, 0.7, 3.0):
        z = complex(re, im * max(1.0, abs(re)))
        got, ref = ours(z)[:3], numbas(z)[:3]
        for name, g, r in zip(("sin", "cos", "sqrt"), got, ref):
            first_order = abs(z.imag) < 1e-8 and (name != "sqrt" or re > 0)
            if first_order:
                assert g == r, (name, z, g, r)
            else:
                assert abs(g - r) <= 1e-15 * abs(r) + 1e-300, (name, z, g, r)
    real = ours(0.7)[:3]
    assert all(isinstance(x, float) for x in real) and real == (np.sin(0.7), np.cos(0.7), np.sqrt(0.7))


@pytest.mark.parametrize("im", [0.0, 1e-30, 1e-12, 1e-9, 1e-6, 0.3])
def test_complex_step_tanh_asin_atan_are_the_derivative(im, complex_functions):
    """station.model.complexstep's tanh (the hinges' friction), asin and atan (the dependent
    coordinate phi): for a complex step's tiny imaginary part the first-order form, whose real part
    is the real function's and whose imaginary part is the derivative to the last bits (numba's
    complex tanh loses digits there); for larger ones and outside asin's real domain numba's own;
    real arguments stay real."""
    ours, numbas = complex_functions
    for re in (-0.999, -0.3, 1e-9, 0.7, 0.9999999, 1.5, -4.0, 30.0):
        z = complex(re, im)
        got, ref = ours(z)[3:], numbas(z)[3:]
        a = np.longdouble(re)   # the derivatives in extended precision (x86: 64-bit mantissa)
        derivative = (1 / np.cosh(a) ** 2, 1 / np.sqrt((1 - a) * (1 + a)) if abs(re) < 1 else np.nan, 1 / (1 + a * a))
        for name, g, r, d, f in zip(("tanh", "asin", "atan"), got, ref, derivative, numbas(re)[3:]):
            if im < 1e-8 * ((1 - abs(re)) if name == "asin" else 1):   # the first-order form
                assert g.real == f, (name, z, g, f)   # the real evaluation's number
                assert abs(g.imag - im * float(d)) <= 4.5e-16 * im * float(d), (name, z, g, d)
                # numba's complex function to rounding (its tanh loses cosh^2 - sinh^2's digits)
                assert abs(g - r) <= (1e-15 if name != "tanh" else 1e-15 * np.cosh(re) ** 2) * abs(r), (name, z, g, r)
            else:
                assert g == r, (name, z, g, r)
    real = ours(0.7)[3:]
    assert all(isinstance(x, float) for x in real) and real == numbas(0.7)[3:]


# ------------------------------------------------------------------ the kernels' work arrays and solve

def test_work_arrays_tile_their_buffer_without_overlap():
    """_work's arrays (views without a reference count, station.model.unmanaged) have the shapes
    WORK_SHAPES and tile the buffer they carry last: each element belongs to exactly one of them."""
    wk = exact._work(np.float64)
    buf = wk[exact.W_BUF]
    assert buf.size == exact.WORK_SIZE == sum(int(np.prod(s)) for s in exact.WORK_SHAPES)
    assert len(wk) == exact.W_BUF + 1
    for k, (a, shape) in enumerate(zip(wk[:exact.W_BUF], exact.WORK_SHAPES)):
        assert a.shape == shape and a.flags.c_contiguous
        a[...] = k + 1.0
    marks = np.concatenate([np.full(int(np.prod(s)), k + 1.0) for k, s in enumerate(exact.WORK_SHAPES)])
    assert np.array_equal(buf, marks)


def test_borrowed_arrays_are_the_same_memory():
    """borrow gives a view of a C-contiguous array's own memory (writes reach the owner); any other
    layout is passed on as itself."""
    import numba

    from station.model.unmanaged import borrow

    @numba.njit
    def through(a):
        b = borrow(a)
        b[0] += 1.0
        return b.sum()

    a = np.arange(6.0)
    assert through(a) == 16.0 and a[0] == 1.0
    strided = np.arange(12.0)[::2]
    assert through(strided) == 31.0 and strided[0] == 1.0
    assert through(np.arange(4.0).reshape(2, 2)[0].copy()) == 2.0


@pytest.mark.parametrize("dtype", [np.float64, np.complex128])
def test_solve_matches_numpy_and_carries_the_complex_step(dtype):
    """_solve (pivots on the real part, inverted once) equals numpy's solve on the KKT shape, and in
    complex-step arithmetic its imaginary part is the derivative -A^-1 dA A^-1 b."""
    rng = np.random.default_rng(4)
    for _ in range(20):
        m = rng.normal(size=(6, 6))
        K = np.zeros((8, 8))
        K[:6, :6] = m @ m.T + 6 * np.eye(6)
        K[6:, :6] = rng.normal(size=(2, 6))
        K[:6, 6:] = K[6:, :6].T
        b = rng.normal(size=8)
        dK = rng.normal(size=(8, 8))
        h = 1e-30
        A = (K + 1j * h * dK) if dtype is np.complex128 else K.copy()
        x = exact._solve(A.astype(dtype), b.astype(dtype))
        ref = np.linalg.solve(K, b)
        np.testing.assert_allclose(x.real, ref, rtol=1e-12, atol=1e-13)
        if dtype is np.complex128:
            np.testing.assert_allclose(x.imag / h, -np.linalg.solve(K, dK @ ref), rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("dtype", [np.float64, np.complex128])
def test_a_singular_system_gives_nan_not_an_exception(dtype):
    """A diverging trial step can reach a state whose constraint system is singular (the arms'
    2 x 2 system with a zero column, found in a diagnosis's wild trial): _solve answers NaN, which
    the fit rejects like any non-finite output, instead of raising a complex division by zero
    from inside a threaded kernel."""
    A = np.array([[0.0, 2.4e83], [0.0, -2.4e83]], dtype=dtype)
    x = exact._solve(A, np.array([4.1e97, -4.1e97], dtype=dtype))
    assert np.all(np.isnan(x))
    K = np.array([[2.0, 1.0], [4.0, 2.0]], dtype=dtype)   # singular after one elimination step
    assert np.all(np.isnan(exact._solve(K, np.ones(2, dtype=dtype))))
