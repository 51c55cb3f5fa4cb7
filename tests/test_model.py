"""The model: frames, eq. (3) as used by the estimator, simulator agreement, sensitivities."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from station import frames
from station.estimation import Problem
from station.model import generated
from station.constants import G0
from station.model.contract import batch
from station.model.linear import LinearModel
from station.model import propagate
from station.model.propagate import Grid
from station.io.presets import load_preset
from station.io.presets import preset_truth
from station.simulation import simulate, truth_parameters

angles = st.floats(-3.0, 3.0)


@given(angles, st.floats(-1.5, 1.5), angles)
def test_euler_dcm_round_trip(psi, theta, phi):
    c = frames.dcm_from_euler(psi, theta, phi)
    assert np.allclose(c @ c.T, np.eye(3), atol=1e-12)
    c2 = frames.dcm_from_euler(*frames.euler_from_dcm(c))
    assert np.allclose(c, c2, atol=1e-9)


@given(st.lists(st.floats(-0.5, 0.5), min_size=3, max_size=3))
@settings(max_examples=50)
def test_small_rotation_is_a_rotation(rho):
    c = frames.small_rotation(np.array(rho))
    assert np.allclose(c @ c.T, np.eye(3), atol=1e-12)
    assert np.isclose(np.linalg.det(c), 1.0)
    # first order: exp(-[rho x]) u = u - rho x u
    u = np.array([0.3, -0.2, 0.9])
    small = np.array(rho) * 1e-4
    assert np.allclose(frames.small_rotation(small) @ u, u - np.cross(small, u), atol=1e-12)


def test_gimbal_lock_orientation_is_regular():
    """A drone hung nose-down (theta_M = 90 deg): the small-rotation parameters stay independent."""
    nominal = frames.dcm_from_euler(0.0, np.pi / 2, 0.0)
    cols = []
    for k in range(3):
        d = np.zeros(3)
        d[k] = 1e-6
        cols.append(((frames.small_rotation(d) @ nominal) - nominal).ravel() / 1e-6)
    assert np.linalg.matrix_rank(np.array(cols), tol=1e-6) == 3


def test_estimator_uses_eq3_with_lateral_length():
    rig = load_preset("beaver")
    m = LinearModel()
    ps = m.default_parameters(rig).with_values({"r": 0.4, "e": 0.02, "Iy_B": 7000, "Iz_B": 11000,
                                                "Iyz_B": 30, "R_l": 2.3})
    M, K, jac = m.matrices(batch(ps.values()), rig)
    R_o, d, mass = rig.pendulum_length, rig.half_separation, rig.mass
    r, e = 0.4, 0.02
    M3 = np.array([[R_o ** 2, 0, -R_o * e, R_o * r], [0, 2.3 ** 2, 0, 0],
                   [-R_o * e, 0, 11000 / mass + e ** 2, -30 / mass - r * e],
                   [R_o * r, 0, -30 / mass - r * e, 7000 / mass + r ** 2]])
    K3 = G0 * np.array([[R_o, 0, -e, 0], [0, 2.3, 0, 0], [-e, 0, d ** 2 / R_o, 0], [0, 0, 0, r]])
    assert np.allclose(M[0].real, M3, rtol=1e-14)
    assert np.allclose(K[0].real, K3, rtol=1e-14)
    assert np.allclose(jac[0].real, [[R_o, 0, -e, r], [0, -2.3, 0, 0]])


def test_rest_outputs_are_gravity_only():
    """At rest and with no biases, Az_M = -g and every rate is zero (F_M = F_B)."""
    rig = load_preset("beaver")
    m = LinearModel()
    ps = m.default_parameters(rig)
    t = np.arange(20) * 0.05
    y = np.real(m.outputs(batch(ps.values()), t, rig)[0])
    assert np.allclose(y[:, :5], 0.0, atol=1e-14)
    assert np.allclose(y[:, 5], -G0)


def test_discretisation_matches_the_independent_integrator():
    """The estimator's ETD3 recursion vs DOP853 (rtol 1e-11) on the noise-free Beaver swing:
    the difference is below 1 % of each channel's resolution."""
    rig = dataclasses.replace(load_preset("beaver"), filter_delay=0.0, resolution=(1e-12,) * 6)
    truth = dataclasses.replace(preset_truth("beaver"), noise_scale=0.0)
    s = simulate(rig, truth)
    m = LinearModel()
    y = np.real(m.outputs(batch(truth_parameters(rig, truth).values()), s.t, rig)[0])
    res = np.array(load_preset("beaver").resolution)
    assert np.all(np.abs(y - s.y).max(axis=0) < 0.01 * res)


@pytest.mark.parametrize("h", [1e-3, 0.05, 0.2, 0.6])
def test_second_order_series_is_the_block_exponential(h):
    """discretise3's series in h^2 A (eq. (5)'s second-order form) against scipy's expm of the block
    matrix, on complex-step members of a random stiff-and-damped system: a few units in the last place."""
    rng = np.random.default_rng(7)
    nb = 5
    L = rng.normal(size=(nb, 4, 4))
    M = L @ np.swapaxes(L, 1, 2) + 4 * np.eye(4)
    K = rng.normal(size=(nb, 4, 4))
    Minv = np.linalg.inv(M).astype(complex) + 1e-30j * rng.normal(size=(nb, 4, 4))
    A = -(np.linalg.inv(M) @ (K @ np.swapaxes(K, 1, 2) + np.eye(4))) + 1e-30j * rng.normal(size=(nb, 4, 4))
    F = np.zeros((nb, 8, 8), complex)
    F[:, :4, 4:] = np.eye(4)
    F[:, 4:, :4] = A
    G = np.zeros((nb, 8, 4), complex)
    G[:, 4:] = Minv
    assert float(np.abs(A).sum(axis=1).max()) * h * h <= propagate.SERIES_NORM
    for got, ref in zip(propagate.discretise3(F, G, h), propagate.block_exponential(F, G, h)):
        for part in (np.real, np.imag):
            scale = np.abs(part(ref)).max()
            assert np.abs(part(got) - part(ref)).max() <= 1e-14 * scale


def test_discretisation_falls_back_to_the_block_exponential():
    """A step too long for the series, a system not of eq. (5)'s form, or one with NaN in it: the block
    exponential itself."""
    rig = load_preset("beaver")
    sy = LinearModel().system(batch(LinearModel().default_parameters(rig).values()), rig)
    long_step = 4.0 * np.sqrt(propagate.SERIES_NORM / np.abs(sy.A).sum(axis=1).max())
    other = sy.F.copy()
    other[:, 0, 0] = -0.1   # a term eq. (5) does not have
    diverged = sy.F.copy()
    diverged[:, 4, 0] = np.nan   # a diverging fit's system: NaN as the block exponential gives it
    for F, h in ((sy.F, long_step), (other, 0.05), (diverged, 0.05)):
        for got, ref in zip(propagate.discretise3(F, sy.Gm, h), propagate.block_exponential(F, sy.Gm, h)):
            np.testing.assert_array_equal(got, ref)


def test_sensitivities_agree_with_finite_differences(beaver):
    """Complex-step sensitivities vs central finite differences, every free parameter."""
    rig, truth, series = beaver
    m = LinearModel()
    prob = Problem(m, series.window(0, 10), rig)
    ps = truth_parameters(rig, truth)
    free = ps.free_names()
    _, S = prob.evaluate(ps, free)
    for k, name in enumerate(free):
        h = 1e-6 * max(abs(ps[name].value), 1e-2)
        yp, _ = prob.evaluate(ps.with_values({name: ps[name].value + h}), free, sens=False)
        ym, _ = prob.evaluate(ps.with_values({name: ps[name].value - h}), free, sens=False)
        fd = (yp - ym) / (2 * h)
        scale = np.abs(S[k]).max()
        assert scale > 0, name
        assert np.abs(fd - S[k]).max() < 1e-5 * scale, name


def test_nonuniform_times_use_hermite_interpolation(beaver):
    """Outputs at jittered sample times agree with a fine-grid evaluation (interpolation error small)."""
    rig, truth, series = beaver
    m = LinearModel()
    v = batch(truth_parameters(rig, truth).values())
    rng = np.random.default_rng(1)
    # the initial state belongs to the first sample, so both time sets start at 0
    t = np.concatenate([[0.0], np.sort(rng.uniform(0, 20, 300))])
    y_irregular = np.real(m.outputs(v, t, rig)[0])
    fine = Grid(0.0, 0.0005, int(20 / 0.0005) + 1)
    y_fine = np.real(m.outputs(v, t, rig, fine)[0])
    res = np.array(rig.resolution)
    assert np.all(np.abs(y_irregular - y_fine).max(axis=0) < 0.02 * res)


@pytest.mark.parametrize("name", ["linear"])
def test_variant_registry(name):
    from station.model import get_variant
    assert get_variant(name).name == name


def test_generated_module_has_arms_variant():
    M, K = generated.arms_mass_stiffness(2.5, 1.0, 0.4, 0.0, 3.3, 5.1, 0.0, G0, 0.0, 0.0)
    M0, K0 = generated.linear_mass_stiffness(2.5, 1.0, 0.4, 0.0, 3.3, 5.1, 0.0, G0)
    assert np.allclose(M, M0) and np.allclose(K, K0)
