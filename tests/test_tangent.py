"""The tangent-linear sensitivities (station.model.tangent) against complex step through the model."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from conftest import beaver_swing
from station.estimation import Problem
from station.model.contract import Variant, batch
from station.model.linear import LinearModel
from station.params import FREE
from station.io.presets import load_preset
from station.series import ImuSeries
from station.io.presets import preset_truth
from station.simulation import simulate, truth_parameters

RTOL = 1e-8


def assert_same_sensitivities(prob: Problem, ps, free):
    """Tangent (the estimator's hook) == complex step, parameter by parameter; y0 equal too."""
    y_t, S_t = prob.evaluate(ps, free)
    # the contract's default derivative: complex step through the variant's outputs
    y_c, S_c = Variant.sensitivities(prob.model, ps.values(), free, prob.t, prob.rig, prob.grid)
    assert S_t.shape == S_c.shape == (len(free),) + y_c.shape
    np.testing.assert_allclose(y_t, y_c, rtol=0, atol=1e-13 * np.abs(y_c).max())
    for k, n in enumerate(free):
        scale = np.abs(S_c[k]).max()
        assert scale > 0, n
        err = np.abs(S_t[k] - S_c[k]).max() / scale
        assert err < RTOL, (n, err)


def with_free(ps, names):
    for n in names:
        ps = ps.with_status(n, FREE)
    return ps


ALL_OUTPUT = ("y_M", "bias_ax", "bias_ay", "bias_az")


def test_beaver_swing_every_parameter():
    rig, series = beaver_swing(0)
    prob = Problem(LinearModel(), series, rig)
    ps = with_free(truth_parameters(rig, preset_truth("beaver")), ALL_OUTPUT)
    # off the truth, so that no term vanishes by symmetry
    ps = ps.with_values({"e": 0.03, "Iyz_B": 40.0, "rho_x_M": 0.01, "R_l": 2.38})
    assert_same_sensitivities(prob, ps, ps.free_names())
    # samples on the grid: the nominal outputs are the complex-step path's bit for bit (the
    # fast-math flags of tangent.TANGENT_MATH reach the tangent columns only)
    y_t, _ = prob.evaluate(ps, ps.free_names())
    y_c = prob.model.outputs(batch(ps.values()), prob.t, prob.rig, prob.grid)
    np.testing.assert_array_equal(y_t, np.real(y_c[0]))


def test_irregular_sample_times_with_gaps():
    rig, series = beaver_swing(0)
    rng = np.random.default_rng(3)
    keep = np.ones(len(series), bool)
    keep[100:140] = False  # a 2 s gap
    keep[rng.choice(len(series), 60, replace=False)] = False
    t = series.t[keep] + rng.uniform(-0.01, 0.01, keep.sum())
    t[0] = series.t[0]
    irregular = ImuSeries(t, series.y[keep], None, {})
    prob = Problem(LinearModel(), irregular, rig)
    u = (prob.t - prob.grid.t0) / prob.grid.h
    assert np.abs(u - np.rint(u)).max() > 1e-3  # samples off the grid: Hermite interpolation
    ps = truth_parameters(rig, preset_truth("beaver"))
    assert_same_sensitivities(prob, ps, ps.free_names())


def test_linear_damping_freed():
    rig, series = beaver_swing(0)
    prob = Problem(LinearModel(), series, rig)
    ps = with_free(truth_parameters(rig, preset_truth("beaver")), ("cX", "cY", "cN", "cM"))
    ps = ps.with_values({"cX": 0.02, "cN": 0.3, "cM": 0.1})
    free = ps.free_names()
    assert {"cX", "cN"} <= set(free)
    assert_same_sensitivities(prob, ps, free)


@pytest.mark.parametrize("orientation", [(0.0, 90.0, 0.0)])
def test_imu_orientation(orientation):
    rig = dataclasses.replace(load_preset("beaver"), imu_orientation_deg=orientation)
    truth = preset_truth("beaver")
    series = simulate(rig, truth, seed=2, seconds=20.0)
    prob = Problem(LinearModel(), series, rig)
    ps = with_free(truth_parameters(rig, truth), ALL_OUTPUT)
    assert_same_sensitivities(prob, ps, ps.free_names())


def test_subset_of_free_parameters_and_no_structure():
    """Only initial-state and output parameters free: no structure columns (empty arrays)."""
    rig, series = beaver_swing(0)
    prob = Problem(LinearModel(), series, rig)
    ps = truth_parameters(rig, preset_truth("beaver"))
    assert_same_sensitivities(prob, ps, ["bias_q", "psi_0", "theta_dot_0", "rho_z_M"])
    assert_same_sensitivities(prob, ps, ["Iz_B", "bias_r"])


def test_free_response_is_the_tangent_without_damping():
    """The start values' closed form (C Phi^n by doubling, no damping, zero initial state) gives the
    tangent kernel's outputs and initial-state sensitivities; off the grid, for an extension, or
    beyond WHOLE_BYTES it declines (None) and the caller propagates."""
    from station.model import get_variant
    from station.model import linear as linear_module
    from station.model.equations import DAMPING, INITIAL_STATE
    rig, series = beaver_swing(0)
    model = LinearModel()
    prob = Problem(model, series, rig)
    values = truth_parameters(rig, preset_truth("beaver")).values()
    values.update({"e": 0.03, "Iyz_B": 40.0, "rho_x_M": 0.01, "rho_z_M": -0.02, "bias_q": 2e-3, "x_M": 0.1})
    for n in DAMPING + INITIAL_STATE:
        values[n] = 0.0
    y_t, S_t = model.sensitivities(values, list(INITIAL_STATE), prob.t, rig, prob.grid)
    y_f, S_f = model.free_response(values, prob.t, rig, prob.grid)
    assert S_f.shape == (8,) + y_t.shape
    np.testing.assert_allclose(y_f, y_t, rtol=0, atol=1e-14 * np.abs(y_t).max())
    for i, n in enumerate(INITIAL_STATE):
        assert np.abs(S_f[i] - S_t[i]).max() < 1e-12 * np.abs(S_t[i]).max(), n
    # declines: samples between nodes, an extension, a record beyond WHOLE_BYTES
    shifted = prob.t + 0.3 * prob.grid.h
    assert model.free_response(values, shifted, rig, prob.grid) is None
    assert get_variant("linear+nonlinear-kinematics").free_response(values, prob.t, rig, prob.grid) is None
    old = linear_module.WHOLE_BYTES
    try:
        linear_module.WHOLE_BYTES = 0.0
        assert model.free_response(values, prob.t, rig, prob.grid) is None
    finally:
        linear_module.WHOLE_BYTES = old


def test_node_memo_follows_the_times_array():
    """The nodes kept per sample-time array are found again for that array alone: another array of
    other times, or the same array with an end point changed, gets its own."""
    from station.model.tangent import _nodes
    rig, series = beaver_swing(0)
    prob = Problem(LinearModel(), series, rig)
    t = prob.t.copy()
    node, consecutive = _nodes(prob.grid, t)
    assert consecutive and node[0] == 0 and node.size == t.size
    assert _nodes(prob.grid, t)[0] is node          # the kept one
    later = t[10:].copy()
    node2, consecutive2 = _nodes(prob.grid, later)
    assert consecutive2 and node2[0] == 10
    t[-1] += 0.3 * prob.grid.h                      # an end point between nodes now
    assert _nodes(prob.grid, t) == (None, False)


def test_node_memo_lets_its_arrays_go():
    """An entry of the node memo leaves when its times array is freed (no record's nodes kept)."""
    import gc
    from station.model import tangent
    rig, series = beaver_swing(0)
    prob = Problem(LinearModel(), series, rig)
    t = prob.t.copy()
    tangent._nodes(prob.grid, t)
    key = id(t)
    assert key in tangent._NODE_MEMO
    del t
    gc.collect()
    assert key not in tangent._NODE_MEMO
