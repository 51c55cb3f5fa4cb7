"""Memory of a fit: block-wise products equal the whole-record ones, and the memory per sample is bounded.

The estimator never holds the sensitivities of a long record: the trajectories are propagated in
pieces (station.model.propagate.Propagation), the complex-step outputs and sensitivities come a
block of samples at a time (Variant.sensitivity_blocks), the information matrix and gradient are
summed from them as channel-wise moments (station.estimation.problem.Moments), and the
coloured-residual middle term from a second pass with only the correlation length's history
(coloured_middle_blocks). These tests check that the pieces add up to the same numbers (the
propagation bit for bit) and that the peak memory traced during a fit grows with the record by at
most a bound per sample (tracemalloc: independent of the machine's load).
"""
from __future__ import annotations

import os
import tracemalloc
from dataclasses import replace

import numpy as np
import pytest

from station.estimation import Problem, fit
from station.estimation import problem as problem_module
from station.estimation.problem import influence, information
from station.estimation.solver import coloured_middle, coloured_middle_blocks
from station.estimation.start import initial_state_lsq, start_parameters
from station.io.presets import load_preset, preset_truth
from station.model import extended, get_variant, linear
from station.model.contract import Variant, batch, complex_step_batch
from station.series import ImuSeries
from station.simulation import simulate

MODEL = "linear+nonlinear-kinematics+arm-dynamics"  # the live recorder's default for the Beaver rig

# Bound on the slope of a fit's peak traced memory against its samples [bytes per sample]: issue 9's
# goal. Measured on the Beaver swing (26 free parameters): 8.3-18 KB/sample with S over the record,
# 11.4 KB after the block-wise sums; with the sensitivities in blocks (2026-12-18) see the test.
BYTES_PER_SAMPLE = 1000


@pytest.fixture(scope="module")
def swing():
    rig = load_preset("beaver")
    truth = preset_truth("beaver")
    s = simulate(rig, truth, seed=3, seconds=30.0)
    y = s.y.copy()
    y[::7, 1] = np.nan  # absent samples: the masks must be applied block by block too
    return rig, ImuSeries(t=s.t, y=y)


@pytest.fixture(scope="module")
def evaluated(swing):
    rig, series = swing
    model = get_variant(MODEL)
    prob = Problem(model, series, rig)
    ps = start_parameters(model, rig, series, prob.grid)
    free = ps.free_names()
    y0, S = prob.evaluate(ps, free)
    return model, prob, ps, free, y0, S


def _rel(a, b):
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


def test_blockwise_information_equals_the_whole_record(evaluated):
    model, prob, ps, free, y0, S = evaluated
    v = prob.residuals(y0)
    R = prob.noise_var(v)
    whole = information(S, v, R, prob.mask, chunk=S.shape[1])
    for chunk in (1, 7, 256):
        Mi, g = information(S, v, R, prob.mask, chunk=chunk)
        assert _rel(Mi, whole[0]) < 1e-12
        assert _rel(g, whole[1]) < 1e-12
    # and the plain definition, sum_j S_j^T S_j / R_j over the present samples
    Sm = S * prob.mask[None]
    direct = sum(Sm[:, :, j] @ Sm[:, :, j].T / R[j] for j in range(6))
    assert _rel(whole[0], direct) < 1e-12


def test_blockwise_influence_and_coloured_middle_equal_the_whole_record(evaluated):
    model, prob, ps, free, y0, S = evaluated
    v = prob.residuals(y0)
    R = prob.noise_var(v)
    assert _rel(influence(S, prob.mask, chunk=5), np.sqrt((S ** 2 * prob.mask[None]).sum(axis=(1, 2)))) < 1e-12
    whole = coloured_middle(S, v, R, prob.mask, rows=S.shape[0])
    for rows in (1, 3):
        assert _rel(coloured_middle(S, v, R, prob.mask, rows=rows), whole) < 1e-12


@pytest.mark.parametrize("group", [1, 3])
def test_member_groups_give_the_single_batch_complex_step(evaluated, swing, monkeypatch, group):
    """ExtendedModel.sensitivities takes a long record's complex-step batch a few members at a time:
    the same outputs and sensitivities as the contract's one batch of 1 + n members."""
    model, prob, ps, free, y0, S = evaluated
    rig, series = swing
    monkeypatch.setattr(extended, "STEP_BYTES", group * extended.MEMBER_BYTES * (prob.grid.n_steps + 1))
    y, Sg = model.sensitivities(ps.values(), free, series.t, rig, prob.grid)
    y1, S1 = Variant.sensitivities(model, ps.values(), free, series.t, rig, prob.grid)
    assert _rel(y, y1) < 1e-12
    for k in range(len(free)):
        assert _rel(Sg[k], S1[k]) < 1e-12, free[k]


@pytest.mark.parametrize("block", [1, 37, 600])
def test_outputs_in_pieces_are_the_outputs_at_once_bit_for_bit(evaluated, swing, block):
    """Propagation resumed piece by piece does the same arithmetic in the same order as at once."""
    model, prob, ps, free, y0, S = evaluated
    rig, series = swing
    v, _ = complex_step_batch(ps.values(), free[:5])
    whole = model.outputs(batch(v), series.t, rig, prob.grid)
    pieces = list(model.output_blocks(v, series.t, rig, prob.grid, block))
    assert [a for a, _, _ in pieces] == list(range(0, len(series), block))
    assert np.array_equal(np.concatenate([y for _, _, y in pieces], axis=1), whole)


def test_outputs_in_pieces_on_a_grid_finer_than_the_samples(swing):
    """10 Hz samples on the 0.05 s grid (every other node a sample): the same outputs in pieces."""
    rig, series = swing
    t, y = series.t[::2], series.y[::2]
    model = get_variant(MODEL)
    prob = Problem(model, ImuSeries(t=t, y=y), rig)
    assert np.array_equal(prob.grid.nodes(t), 2 * np.arange(t.size))
    ps = start_parameters(model, rig, ImuSeries(t=t, y=y), prob.grid)
    v = batch(ps.values())
    whole = model.outputs(v, t, rig, prob.grid)
    pieces = model.output_blocks(v, t, rig, prob.grid, 17)
    assert np.array_equal(np.concatenate([y for _, _, y in pieces], axis=1), whole)


def test_sensitivity_blocks_are_the_complex_step(evaluated, swing, monkeypatch):
    """Where the record is taken in blocks (the trajectory's tangent turned off, as for a record
    beyond its WHOLE_BYTES), the blocks are the complex step at once, bit for bit."""
    model, prob, ps, free, y0, S = evaluated
    rig, series = swing
    monkeypatch.setattr(extended.ExtendedModel, "_tangent_ready", lambda self, *a: False)
    blocks = list(model.sensitivity_blocks(ps.values(), free, series.t, rig, prob.grid, block=101))
    assert len(blocks) == -(-len(series) // 101)
    y1, S1 = Variant.sensitivities(model, ps.values(), free, series.t, rig, prob.grid)
    assert np.array_equal(np.concatenate([y for _, _, y, _ in blocks]), y1)
    assert np.array_equal(np.concatenate([s for *_, s in blocks], axis=1), S1)


def test_moments_give_the_information_of_the_sensitivities(evaluated, monkeypatch):
    """Problem.moments sums the blocks' moments: the information, gradient and influence of S."""
    model, prob, ps, free, y0, S = evaluated
    monkeypatch.setattr(extended, "STEP_BYTES", 50 * extended.MEMBER_BYTES * (1 + len(free)))  # 50-sample blocks
    v = prob.residuals(y0)
    R = prob.noise_var(v)
    Mi, g = information(S, v, R, prob.mask)
    y, mom = prob.moments(ps, free, retain=0)
    assert mom.S is None
    assert _rel(y, y0) < 1e-15
    Mi2, g2 = mom.information(R)
    assert _rel(Mi2, Mi) < 1e-12 and _rel(g2, g) < 1e-12
    assert _rel(mom.influence(), influence(S, prob.mask)) < 1e-12
    kept = prob.moments(ps, free)[1]
    assert kept.S is not None and np.array_equal(kept.S, S)
    sub = kept.subset([3, 0])
    Mi3, g3 = sub.information(R)
    k = np.array([3, 0])
    Mi_all, g_all = kept.information(R)
    assert _rel(Mi3, Mi_all[np.ix_(k, k)]) < 1e-14 and _rel(g3, g_all[k]) < 1e-14
    # S's rows follow: a matrix bilinear in S comes back in the subset's order
    assert sub.S is kept.S and np.array_equal(np.diag(sub.mapped_back(np.diag(np.arange(len(free), dtype=float)))),
                                              [3.0, 0.0])


@pytest.mark.parametrize("block", [1, 50, 600])
def test_coloured_middle_in_blocks_equals_the_whole_record(evaluated, block):
    """At the start values the residuals are strongly coloured (correlation length ~ N/4): the
    banded sum with the kept history gives the FFT product over the whole record."""
    model, prob, ps, free, y0, S = evaluated
    v = prob.residuals(y0)
    R = prob.noise_var(v)
    whole = coloured_middle(S, v, R, prob.mask)
    blocks = ((a, min(a + block, S.shape[1]), S[:, a:a + block]) for a in range(0, S.shape[1], block))
    assert _rel(coloured_middle_blocks(blocks, S.shape[0], v, R, prob.mask), whole) < 1e-10


def test_a_streamed_fit_is_the_fit(swing, monkeypatch):
    """A fit whose record is too long to keep S (made so here: RETAIN_BYTES 0, 64-sample blocks)
    gives the fit that keeps it, to the 1e-9 of the speed issue's contract, bounds included."""
    rig, series = swing
    ref = fit(series, rig, model=MODEL)
    monkeypatch.setattr(problem_module, "RETAIN_BYTES", 0.0)
    monkeypatch.setattr(extended, "STEP_BYTES", 64 * extended.MEMBER_BYTES * 40)
    got = fit(series, rig, model=MODEL)
    assert got.iterations == ref.iterations
    for n in ref.sigma:
        scale = ref.sigma[n]
        assert abs(got.params[n].value - ref.params[n].value) <= 1e-9 * max(abs(ref.params[n].value), scale), n
        assert abs(got.sigma[n] - scale) <= 1e-9 * scale, n
        assert abs(got.sigma_corrected[n] - ref.sigma_corrected[n]) <= 1e-9 * ref.sigma_corrected[n], n


def test_a_long_record_of_the_linear_model_by_complex_step_in_blocks(swing, monkeypatch):
    """Beyond WHOLE_BYTES the linear model's sensitivities come by complex step a block at a time:
    the tangent-linear ones to rounding (two exact derivatives of the same recursion)."""
    rig, series = swing
    model = get_variant("linear")
    prob = Problem(model, series, rig)
    ps = start_parameters(model, rig, series, prob.grid)
    free = ps.free_names()
    y_t, S_t = model.sensitivities(ps.values(), free, series.t, rig, prob.grid)
    monkeypatch.setattr(linear, "WHOLE_BYTES", 0.0)
    blocks = list(model.sensitivity_blocks(ps.values(), free, series.t, rig, prob.grid, block=128))
    assert len(blocks) == 5
    assert _rel(np.concatenate([y for _, _, y, _ in blocks]), y_t) < 1e-13
    S_c = np.concatenate([s for *_, s in blocks], axis=1)
    for k, n in enumerate(free):
        assert _rel(S_c[k], S_t[k]) < 1e-9, n


def test_start_least_squares_in_blocks_is_the_whole_record(swing, monkeypatch):
    """The initial-state least squares from blocks (merged co-moments) gives the whole record's."""
    rig, series = swing
    model = get_variant(MODEL)
    prob = Problem(model, series, rig)
    ps = start_parameters(model, rig, series, prob.grid)
    whole = initial_state_lsq(model, ps, series, rig, prob.grid)
    monkeypatch.setattr(linear, "WHOLE_BYTES", 0.0)
    monkeypatch.setattr(linear, "STEP_BYTES", 45 * linear.MEMBER_BYTES * 12)   # 45-sample blocks
    pieces = initial_state_lsq(model, ps, series, rig, prob.grid)
    for n, x in whole.items():
        assert abs(pieces[n] - x) <= 1e-8 * max(abs(x), 1e-6), n


@pytest.mark.parametrize("retain", [None, 0.0])
def test_a_joint_swing_never_pads_S_and_gives_the_padded_numbers(swing, monkeypatch, retain):
    """In a joint fit a swing's moments and coloured middle term stay in its own parameters, placed
    among the global ones only when asked for: the same numbers as from S padded to every global
    parameter, with S kept (RETAIN_BYTES default) or computed again in blocks (0)."""
    from station.estimation.solver import SwingTerm
    if retain is not None:
        monkeypatch.setattr(problem_module, "RETAIN_BYTES", retain)
    rig, series = swing
    model = get_variant(MODEL)
    prob = Problem(model, series, rig)
    local = start_parameters(model, rig, series, prob.grid)
    shared = {"r", "e", "Iy_B", "Iz_B", "Iyz_B"}
    to_global = {n: n if n in shared else f"{n}#1" for n in local.names()}
    gvals = {to_global[n]: x for n, x in local.values().items()}
    free = ["other#0"] + [to_global[n] for n in local.free_names()][::-1]   # another swing's first, reversed
    gvals["other#0"] = 0.0
    term = SwingTerm(prob, local, to_global)
    y0, mom = term.moments(gvals, free)
    k = len(free) - 1   # the swing's own free parameters: "other#0" is not among them
    assert mom.M.shape == (6, k, k) and mom.size == len(free) and (mom.S is None or mom.S.shape[0] == k)
    y1, S_pad = term.evaluate(gvals, free)
    v = prob.residuals(y0)
    R = prob.noise_var(v)
    Mi, g = mom.information(R)
    Mi1, g1 = information(S_pad, v, R, prob.mask)
    assert np.all(Mi[0] == 0) and _rel(Mi, Mi1) < 1e-12 and _rel(g, g1) < 1e-12
    mid = term.coloured_middle(gvals, free, mom, v)
    assert _rel(mid, coloured_middle(S_pad, v, R, prob.mask)) < 1e-10


def _peak(series, rig) -> int:
    """Peak memory traced during one fit above what was held before it [bytes]."""
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        tracemalloc.reset_peak()
        fit(series, rig, model=MODEL)
        return tracemalloc.get_traced_memory()[1] - before
    finally:
        tracemalloc.stop()


@pytest.mark.skipif(not os.environ.get("STATION_SLOW_TESTS"),
                    reason="two fits under tracemalloc take ~150 s; set STATION_SLOW_TESTS=1 to run it "
                           "(bench/scaling.py prints the same slope)")
def test_memory_per_sample_of_a_fit_is_bounded(monkeypatch):
    """The slope of the peak traced memory between a 30 s and a 75 s swing (20 Hz) stays under
    BYTES_PER_SAMPLE: the per-sample cost, without the fixed base. The block temporaries have a
    fixed budget (STEP_BYTES, made 100 samples' here) and a short record keeps its S (RETAIN_BYTES,
    WHOLE_BYTES, made zero): so these short swings are measured as a long one is."""
    monkeypatch.setattr(problem_module, "RETAIN_BYTES", 0.0)
    monkeypatch.setattr(linear, "WHOLE_BYTES", 0.0)
    for module in (linear, extended):   # 100-sample blocks: the block budget full in both swings
        monkeypatch.setattr(module, "STEP_BYTES", 100 * extended.MEMBER_BYTES * 40)
    rig = load_preset("beaver")
    truth = replace(preset_truth("beaver"), rate=20.0)
    short, long = (simulate(rig, truth, seed=4, seconds=s) for s in (30.0, 75.0))
    fit(short, rig, model=MODEL)  # kernels compiled / loaded outside the measurement
    slope = (_peak(long, rig) - _peak(short, rig)) / (len(long) - len(short))
    assert 0 < slope < BYTES_PER_SAMPLE, f"{slope:.0f} B per sample"


def test_coloured_middle_lag_sums_are_the_fft_product(evaluated, monkeypatch):
    """The direct lag sums (correlation length up to DIRECT_LAGS) and the FFT convolution give the
    same middle term: white-ish residuals (short L) and the start values' coloured ones (long L),
    with a channel's samples missing."""
    from station.estimation import solver
    model, prob, ps, free, y0, S = evaluated
    v = prob.residuals(y0)
    R = prob.noise_var(v)
    mask = prob.mask.copy()
    mask[100:130, 2] = False
    mask[7, 4] = False
    rng = np.random.default_rng(5)
    white = rng.normal(size=v.shape) * np.sqrt(R) * mask
    for resid, m in ((white, mask), (white, prob.mask), (v * mask, mask)):
        Ls = [a.size - 1 for a in solver._acf_kernels(resid, prob.noise_var(resid), m) if a is not None]
        monkeypatch.setattr(solver, "DIRECT_LAGS", 10 ** 6)
        direct = coloured_middle(S, resid, prob.noise_var(resid), m)
        monkeypatch.setattr(solver, "DIRECT_LAGS", -1)
        fft = coloured_middle(S, resid, prob.noise_var(resid), m)
        assert _rel(direct, fft) < 1e-12, Ls
    assert max(Ls) > 32   # the start values' residuals take the FFT path by default


def test_autocorrelations_one_channel_at_a_time_are_the_batch(evaluated, monkeypatch):
    """The channels' residual autocorrelations in one transform (a short record) or one at a time
    (a long record's, COLOURED_BYTES) are the same numbers."""
    from station.estimation import solver
    model, prob, ps, free, y0, S = evaluated
    v = prob.residuals(y0)
    R = prob.noise_var(v)
    batch_ = solver._acf_kernels(v, R, prob.mask)
    monkeypatch.setattr(solver, "COLOURED_BYTES", 1.0)
    single = solver._acf_kernels(v, R, prob.mask)
    assert len(batch_) == len(single) == 6
    for a, b in zip(batch_, single):
        assert (a is None) == (b is None)
        if a is not None:
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15 * np.abs(b).max())
