"""The diagnosis finds what is hidden in the data: every hypothesis, by tests that do not tell it.

Each case simulates the Beaver rig (arms not in the rig file) with the exact physics
(station.simulation.exact: the derived Lagrangian, checked against MuJoCo in tests/test_mujoco.py,
never the linearised model the diagnosis fits) and one effect hidden at one of two amplitudes,
then runs the diagnosis from the station's default model (the paper's linear model for
nonlinear-kinematics, which the default already includes). It must (a) reject the base model,
(b) accept the hidden effect first, (c) end with r, Iy_B and Iz_B within 3 sigma of the truth and
residuals white at the instrument's level. The amplitudes are ones the diagnosis detects reliably;
bench/diagnose.py prints the detection rates at smaller ones (e.g. 15 kg arms: about half the
seeds) and the false-alarm rate over 40 seeds.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from station.diagnosis.engine import diagnose
from station.io.presets import load_preset, preset_truth
from station.simulation.exact import effect_truth, simulate_exact

CASES = [
    ("nonlinear-kinematics", 0.5, 1), ("nonlinear-kinematics", 1.0, 2),
    ("arm-dynamics", 25.0, 3), ("arm-dynamics", 35.0, 4),
    ("lateral-friction", 5e-4, 5), ("lateral-friction", 1e-3, 6),
    ("viscous-damping", 3e-3, 7), ("viscous-damping", 1e-2, 8),
    ("gyro-scale", {"q": 1.01}, 9), ("gyro-scale", 1.03, 10),
    ("accel-scale", {"ax": 0.98}, 11), ("accel-scale", 1.02, 12),
    ("time-offset", 0.02, 13), ("time-offset", 0.04, 14),
    ("accel-bias", {"ay": 0.02}, 15), ("accel-bias", {"ax": 0.01, "ay": 0.01, "az": 0.01}, 16),
    ("clock-rate", 0.01, 17), ("clock-rate", 0.02, 18),
    ("pendulum-length", 0.05, 19), ("pendulum-length", 0.1, 20),
]


def rig_truth():
    return dataclasses.replace(load_preset("beaver"), arm_mass=None), preset_truth("beaver")


def hidden(effects: dict, seed: int, push: float = 1.0):
    """(series, true values) of an exact-physics swing with these effects."""
    rig, truth = rig_truth()
    series = simulate_exact(rig, truth, effects, seed=seed, push=push)
    tv = effect_truth(rig, truth, effects)
    return series, {k: (v * push if k.endswith("_0") else v) for k, v in tv.items()}


def assert_recovered(d, tv):
    for n in ("r", "Iy_B", "Iz_B"):
        z = (d.fit.params[n].value - tv[n]) / d.fit.sigma[n]
        assert abs(z) < 3.0, (n, z)
    assert not d.unexplained, [u.text for u in d.unexplained]


@pytest.mark.parametrize("effect,amplitude,seed", CASES, ids=[f"{e}-{a}" for e, a, _ in CASES])
def test_the_hidden_effect_is_found(effect, amplitude, seed):
    rig, _ = rig_truth()
    if effect == "nonlinear-kinematics":
        series, tv = hidden({}, seed, push=amplitude)
        base = "linear"
    else:
        series, tv = hidden({effect: amplitude}, seed)
        base = None
    d = diagnose(series, rig, base)
    assert d.rejected_base, [c.name for c in d.candidates]                      # (a)
    assert d.accepted[0] == effect, (d.accepted, [(c.name, c.statistic) for c in d.candidates])   # (b)
    assert_recovered(d, tv)                                                      # (c)
    # the base model's estimates were biased where the effect moves them; the report says by how much
    assert d.steps[0].statistic > 0 and d.steps[0].p_value < d.alpha


def test_two_effects_at_once():
    rig, _ = rig_truth()
    effects = {"lateral-friction": 1e-3, "gyro-scale": {"q": 1.02}}
    series, tv = hidden(effects, 31)
    d = diagnose(series, rig)
    assert set(d.accepted[:2]) == set(effects), d.accepted
    assert_recovered(d, tv)


@pytest.mark.parametrize("seed", range(4))
def test_nothing_hidden_nothing_accepted(seed):
    """The negative control: the default model's own physics (exact, nothing hidden); the false-alarm
    rate over 40 seeds is bench/diagnose.py's."""
    rig, truth = rig_truth()
    d = diagnose(simulate_exact(rig, truth, {}, seed=200 + seed), rig)
    assert d.accepted == [], [(s.accepted, s.statistic) for s in d.steps]
    assert d.final_model == d.base_model


def test_rates_in_deg_s_are_named_a_unit_error():
    rig, _ = rig_truth()
    series, tv = hidden({"gyro-scale": 180 / np.pi}, 41)
    d = diagnose(series, rig)
    assert d.accepted == ["gyro-scale"] and "deg/s" in d.steps[0].note
    assert d.base_fit is None        # the base model cannot fit rates 57 times too large
    for n in ("r", "Iy_B", "Iz_B"):
        assert abs(d.fit.params[n].value / tv[n] - 1) < 1e-3


def test_specific_forces_in_g_are_named_a_unit_error():
    rig, _ = rig_truth()
    series, tv = hidden({"accel-scale": 1 / 9.80665}, 42)
    d = diagnose(series, rig)
    assert d.accepted[0] == "accel-scale" and "g" in d.steps[0].note
    for n in ("r", "Iy_B", "Iz_B"):
        assert abs(d.fit.params[n].value / tv[n] - 1) < 1e-3


def test_a_delay_common_to_every_channel_cannot_be_seen():
    """The whole swing shifted in time is another swing of the same rig (its initial state absorbs
    it): a filter delay 20 ms longer than the rig file's leaves the estimates unbiased and nothing to
    name (docs/diagnosis.md). The accelerometers' delay against the gyros' is seen (time-offset)."""
    rig, _ = rig_truth()
    series, tv = hidden({"filter-delay": 0.02}, 43)
    d = diagnose(series, rig)
    assert d.accepted == []
    for n in ("r", "Iy_B", "Iz_B"):
        assert abs((d.fit.params[n].value - tv[n]) / d.fit.sigma[n]) < 3.0


def test_a_whole_log_fits_without_a_window():
    """A whole log as a radio link delivers it: 100 samples/s with jittered instants, handling
    before the push (large, erratic rates), the push, the decay, then rest. `fit_swing` with no window
    finds the swing and fits that part, and the estimates are within 3 sigma of the truth. (The
    shared real logs are 31 samples/s: tests/test_realdata.py fits them whole too.)"""
    from station.estimation import default_model, fit_swing
    from station.series import ImuSeries
    rig, truth = rig_truth()
    truth = dataclasses.replace(truth, rate=100.0)
    swing = simulate_exact(rig, truth, {}, seed=51, seconds=40.0, jitter=0.003)
    rng = np.random.default_rng(51)
    n_h, n_r = 600, 400            # 6 s of handling, then 4 s at rest before the push
    t_h = np.sort(rng.uniform(0, 10.0, n_h + n_r))
    handling = np.zeros((n_h + n_r, 6))
    handling[:, 5] = -9.80665
    slow = np.cumsum(rng.normal(0, 0.004, (n_h, 3)), axis=0)          # hands on: erratic rates
    handling[:n_h, :3] = slow + rng.normal(0, 0.002, (n_h, 3))
    handling[:n_h, 3:] += rng.normal(0, 0.05, (n_h, 3))
    handling[n_h:, :3] = rng.normal(0, 1.745e-5, (n_r, 3)) + np.array([2e-4, -1e-4, 5e-5])
    handling[n_h:, 3:] += rng.normal(0, 0.002, (n_r, 3))
    t = np.concatenate([t_h, 10.0 + swing.t])
    y = np.concatenate([handling, swing.y])
    record = ImuSeries(t, y, t + rig.filter_delay)
    sel, res = fit_swing(record, rig)
    assert sel.swing == 0 and sel.note and "fitting the swing found" in sel.note
    assert sel.series.t[0] >= 9.9 and sel.series.t[-1] - sel.series.t[0] > 25.0
    assert res.converged and res.model == default_model(rig)
    for n in ("r", "Iy_B", "Iz_B"):
        assert abs((res.params[n].value - truth.values[n]) / res.sigma[n]) < 3.0, n
