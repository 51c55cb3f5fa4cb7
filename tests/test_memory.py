"""Memory of a fit: block-wise products equal the whole-record ones, and the memory per sample is bounded.

The estimator's sums over samples (information matrix, gradient, the coloured-residual middle
term) are taken a block at a time and the complex-step sensitivities a few members at a time, so
that no temporary of (parameters x samples) complex size is made; these tests check that the
pieces add up to the same numbers and that the peak memory traced during a fit grows with the
record by at most a bound per sample (tracemalloc: independent of the machine's load).
"""
from __future__ import annotations

import os
import tracemalloc
from dataclasses import replace

import numpy as np
import pytest

from station.estimation import Problem, fit
from station.estimation.problem import influence, information
from station.estimation.solver import coloured_middle
from station.estimation.start import start_parameters
from station.io.presets import load_preset, preset_truth
from station.model import extended, get_variant
from station.model.contract import Variant
from station.series import ImuSeries
from station.simulation import simulate

MODEL = "linear+nonlinear-kinematics+arm-dynamics"  # the live recorder's default for the Beaver rig

# Bound on the slope of a fit's peak traced memory against its samples [bytes per sample]. Measured
# 2026-12-18 on the Beaver swing (26 free parameters): ~8.3-18 KB/sample before the block-wise sums,
# ~3 KB after (1.25 KB of it the sensitivities S themselves, 26 x 6 float64). Issue 9's goal is 1 KB.
BYTES_PER_SAMPLE = 4500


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
                    reason="two fits under tracemalloc take ~110 s; set STATION_SLOW_TESTS=1 to run it "
                           "(bench/scaling.py prints the same slope)")
def test_memory_per_sample_of_a_fit_is_bounded(monkeypatch):
    """The slope of the peak traced memory between a 30 s and a 75 s swing (20 Hz) stays under
    BYTES_PER_SAMPLE: the per-sample cost, without the fixed base. The complex-step temporaries
    have a fixed budget (extended.STEP_BYTES, reached by long records); it is made small here so
    that these short swings are measured as a long one is."""
    monkeypatch.setattr(extended, "STEP_BYTES", 1.0)
    rig = load_preset("beaver")
    truth = replace(preset_truth("beaver"), rate=20.0)
    short, long = (simulate(rig, truth, seed=4, seconds=s) for s in (30.0, 75.0))
    fit(short, rig, model=MODEL)  # kernels compiled / loaded outside the measurement
    slope = (_peak(long, rig) - _peak(short, rig)) / (len(long) - len(short))
    assert 0 < slope < BYTES_PER_SAMPLE, f"{slope:.0f} B per sample"
