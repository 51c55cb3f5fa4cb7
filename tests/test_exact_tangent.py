"""The forward-mode tangent of the exact dynamics (station.model.exact_tangent) against complex step.

Every tangent column is a directional derivative; the complex step of station.model.exact's own
generic functions along the same direction (h = 1e-30, exact to the last bits) is the reference.
The values are exact's real arithmetic, bit for bit."""
import numpy as np
import pytest

from station.model import exact, exact_tangent as et
from station.model import generated_exact as ge

P_BEAVER = np.array([2.5, 1.0, 0.4, 0.025, 9.80665, 1.8, 3.3, 5.1, 0.01, 0.15, 0.012, 0.004, 0.005,
                     0.95, 0.25, 0.3])
H = 1e-30
C = 7


def directions(rng, n, scale=1.0):
    return rng.normal(size=(n, C)) * scale


@pytest.mark.parametrize("seed", range(3))
def test_generated_kinematics_tangent_is_the_complex_step(seed):
    rng = np.random.default_rng(seed)
    x, xd, p = rng.normal(size=6) * 0.2, rng.normal(size=6) * 0.2, np.array([2.5, 1.0])
    Tx, Txd, Tp = directions(rng, 6), directions(rng, 6), directions(rng, 2)
    shapes = [(3,), (3, 6), (3,), (3, 3), (3, 6), (3,)]
    outs = [np.empty(s) for s in shapes]
    Touts = [np.empty(s + (C,)) for s in shapes]
    ge.exact_kinematics_tangent(x, xd, p, Tx, Txd, Tp, *outs, *Touts)
    ref = [np.empty(s) for s in shapes]
    ge.exact_kinematics(x, xd, p, *ref)
    for a, b in zip(outs, ref):
        np.testing.assert_array_equal(a, b)
    for c in range(C):
        co = [np.empty(s, complex) for s in shapes]
        ge.exact_kinematics(x + 1j * H * Tx[:, c], xd + 1j * H * Txd[:, c], p + 1j * H * Tp[:, c], *co)
        for a, T in zip(co, Touts):
            np.testing.assert_allclose(T[..., c], a.imag / H, rtol=1e-13, atol=1e-14 * np.abs(a.imag / H).max())
    q, Tq = x[1:5], Tx[1:5]
    out, Tout = np.empty(2), np.empty((2, C))
    ge.exact_dependent_tangent(q, p, Tq, Tp, out, Tout)
    ref2 = np.empty(2)
    ge.exact_dependent(q, p, ref2)
    np.testing.assert_array_equal(out, ref2)
    for c in range(C):
        co = np.empty(2, complex)
        ge.exact_dependent(q + 1j * H * Tq[:, c], p + 1j * H * Tp[:, c], co)
        np.testing.assert_allclose(Tout[:, c], co.imag / H, rtol=1e-12, atol=1e-14 * np.abs(co.imag / H).max())


@pytest.mark.parametrize("amplitude", [0.3, 0.05, 1e-3])
def test_dynamics_tangent_is_the_complex_step(amplitude):
    """x'' and its tangent along random directions of the state, every exact parameter and the
    forcing coefficients (damping, the hinges' friction), far from rest and near it."""
    rng = np.random.default_rng(int(amplitude * 1e4) + 1)
    s = rng.normal(size=8) * amplitude
    p = P_BEAVER.copy()
    fc = exact.forcing_vector(np.abs(rng.normal(size=8)) * 0.05, mu_l=0.02)
    Ts, Tp, Tfc = directions(rng, 8), directions(rng, 16, 0.1), directions(rng, exact.N_FORCING, 0.01)
    Tfc[9] = 0.0    # TAU_EPS is a constant
    wk = exact._work(np.dtype(float))
    tk = et.tangent_work(C)
    et.dynamics_tangent(s, Ts, p, Tp, fc, Tfc, wk, tk)
    xdd = np.empty(6)
    exact.accelerations(s, p, fc, xdd)
    np.testing.assert_array_equal(wk[exact.W_XDD], xdd)
    for c in range(C):
        ref = np.empty(6, complex)
        exact.accelerations(s + 1j * H * Ts[:, c], p + 1j * H * Tp[:, c], fc + 1j * H * Tfc[:, c], ref)
        d = ref.imag / H
        np.testing.assert_allclose(tk[et.T_XDD][:, c], d, rtol=1e-11, atol=1e-13 * np.abs(d).max())


def test_solve_tangent_is_solve_and_its_derivative():
    rng = np.random.default_rng(3)
    A = rng.normal(size=(8, 8))
    b = rng.normal(size=8)
    TA, Tb = rng.normal(size=(8, 8, C)), rng.normal(size=(8, C))
    A1, b1 = A.copy(), b.copy()
    exact._solve(A1, b1)
    A2, b2, Tb2 = A.copy(), b.copy(), Tb.copy()
    et.solve_tangent(A2, b2, TA, Tb2)
    np.testing.assert_array_equal(b2, b1)
    z = np.linalg.solve(A, b)
    for c in range(C):
        ref = np.linalg.solve(A, Tb[:, c] - TA[:, :, c] @ z)
        np.testing.assert_allclose(Tb2[:, c], ref, rtol=1e-11, atol=1e-12)
    A[3] = 0.0
    b3, Tb3 = b.copy(), Tb.copy()
    et.solve_tangent(A.copy(), b3, TA, Tb3)
    assert np.isnan(b3).all() and np.isnan(Tb3).all()
