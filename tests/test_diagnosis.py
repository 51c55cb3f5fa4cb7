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


# --------------------------------------------------------------------------- the commands

def _recording(tmp_path, effects, name, seed=61, physics_rig=None):
    from station.io.recording import RecordingWriter
    rig, truth = rig_truth()
    series = simulate_exact(rig, truth, effects, seed=seed)
    out = tmp_path / name
    with RecordingWriter(out, rig, {"driver": "test"}) as w:
        w.write_series(series)
    return out


def test_station_fit_refuses_rates_logged_in_deg_s(tmp_path, capsys):
    """Acceptance: `station fit` on the deg/s log declared rad/s exits non-zero with one line naming it."""
    from station.cli import main
    out = _recording(tmp_path, {"gyro-scale": 180 / np.pi}, "deg.mcap")
    code = main(["fit", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and err[-1].startswith("error:") and "deg/s" in err[-1] and "Traceback" not in "".join(err)


def test_station_fit_says_when_the_model_does_not_explain_the_data(tmp_path, capsys):
    """The linear model on an ordinary push: the table, then one line naming the channel and the
    remedy, "model_mismatch" in the JSON, exit code 4; the recording untouched."""
    from station.cli import main
    out = _recording(tmp_path, {}, "push.mcap")
    before = out.read_bytes()
    code = main(["fit", str(out), "--model", "linear", "--json"])
    captured = capsys.readouterr()
    obj = __import__("json").loads(captured.out)
    assert code == 4
    assert obj["model_mismatch"]["channel"] == "p" and obj["model_mismatch"]["ratio"] > 10
    last = captured.err.strip().splitlines()[-1]
    assert last.startswith("error: the model does not explain the data: the p residual") and "station diagnose" in last
    assert out.read_bytes() == before
    assert main(["fit", str(out)]) == 0      # the default model explains it


def test_station_diagnose_json_contract(tmp_path, capsys):
    import json
    from station.cli import main
    out = _recording(tmp_path, {"lateral-friction": 1e-3}, "friction.mcap", seed=62)
    assert main(["diagnose", str(out), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert {"base_model", "final_model", "accepted", "steps", "candidates", "unexplained", "fit"} <= set(d)
    assert d["accepted"] == ["lateral-friction"] and d["final_model"] == d["base_model"] + "+lateral-friction"
    step = d["steps"][0]
    assert {"accepted", "statistic", "p_value", "delta_aic", "residual_rms_before", "residual_rms_after",
            "shift_sigma"} <= set(step)
    assert step["p_value"] < 1e-3 and step["delta_aic"] < 0 and set(step["shift_sigma"]) >= {"r", "Iy_B", "Iz_B"}
    assert [c["name"] for c in d["candidates"]][0] == "lateral-friction"
    assert all({"name", "statistic", "p_value"} <= set(c) for c in d["candidates"])
    assert d["fit"]["model"] == d["final_model"] and d["fit"]["converged"]
    # the text report names the cause and the gain
    assert main(["diagnose", str(out)]) == 0
    text = capsys.readouterr().out
    assert "accepted lateral-friction" in text and "final model:" in text


def test_station_diagnose_bad_input_is_one_line(tmp_path, capsys):
    from station.cli import main
    assert main(["diagnose", str(tmp_path / "none.mcap")]) == 2
    assert capsys.readouterr().err.strip().startswith("error:")
    out = _recording(tmp_path, {}, "short.mcap")
    assert main(["diagnose", str(out), "--from", "0", "--to", "2"]) == 2
    assert "too short" in capsys.readouterr().err


def test_replay_with_diagnose_shows_the_spectra_in_rerun(tmp_path):
    """`station replay --diagnose`: the diagnosis stored with the swing's fit, and the residual
    spectra before and after in the .rrd."""
    import json
    from rrd import read_rrd
    from station.live.session import run_replay
    out = _recording(tmp_path, {"lateral-friction": 1e-3}, "live.mcap", seed=63)
    rrd = tmp_path / "live.rrd"
    fits = tmp_path / "fits.json"
    run_replay(out, None, "save", str(rrd), fits_out=fits, diagnose=True, status_stream=None, result_stream=None)
    [entry] = json.loads(fits.read_text())
    assert entry["diagnosis"]["accepted"] == ["lateral-friction"]
    rows = read_rrd(rrd)
    for which in ("before", "after"):
        assert rows.get(f"fit/0/diagnosis/spectrum/{which}/ay", 0) > 100, sorted(r for r in rows if "diagnosis" in r)
    assert rows.get("fit/0/diagnosis/report", 0) == 1
