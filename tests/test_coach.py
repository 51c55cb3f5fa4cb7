"""The swing coach (issue 11, section 2, second point): during a swing, each mode's excitation and the
predicted sigma of r, Iy_B, Iz_B, Iyz_B from the data so far; in the status line and in Rerun."""
from __future__ import annotations

import io
import itertools
import math
from concurrent.futures import Future
from dataclasses import replace

import numpy as np
import pytest
from click.testing import CliRunner

from conftest import beaver_swing
from drivers.sample import ImuSample
from rrd import read_rrd, read_scalars
from station.cli import cli as standalone_cli
from station.diagnosis import coach as coach_mod
from station.diagnosis.coach import COACH_NAMES, Coaching, advice, coach, mode_amplitudes
from station.estimation import default_model, fit
from station.io.presets import load_preset, preset_truth
from station.live.pipeline import COACH_FIRST_S, COACH_INTERVAL, Pipeline
from station.live.session import run_replay
from station.live.status import StatusLine
from station.series import ImuSeries
from station.simulation import simulate
from station.swings import SwingDetector
from station.viz import open_sink
from test_live_bounds import _NoFits

FINAL_FACTOR = 1.5   # the coach's sigma at the end within this factor of the final fit's


def _head(series: ImuSeries, seconds: float) -> ImuSeries:
    keep = series.t <= series.t[0] + seconds
    return ImuSeries(series.t[keep], series.y[keep], series.t_acq[keep], {})


@pytest.fixture(scope="module")
def beaver30():
    rig, series = beaver_swing(0, 30.0)
    return rig, series


# --------------------------------------------------------------------------- the core


def test_the_predicted_sigma_falls_as_the_swing_goes_on_and_meets_the_final_fits(beaver30):
    rig, series = beaver30
    early, middle, end = (coach(_head(series, s), rig) for s in (10.0, 20.0, 30.0))
    final = fit(series, rig, model=default_model(rig))
    for name in COACH_NAMES:
        assert early.sigma[name] > middle.sigma[name] and early.sigma[name] > end.sigma[name], name
        ratio = end.sigma[name] / final.sigma[name]
        assert 1 / FINAL_FACTOR < ratio < FINAL_FACTOR, (name, end.sigma[name], final.sigma[name])
    # relative sigma [%]: Iyz_B against sqrt(Iy_B Iz_B)
    v = final.params.values()
    assert end.relative["Iy_B"] == pytest.approx(100 * end.sigma["Iy_B"] / v["Iy_B"], rel=0.05)
    assert end.relative["Iyz_B"] == pytest.approx(100 * end.sigma["Iyz_B"] / math.sqrt(v["Iy_B"] * v["Iz_B"]),
                                                  rel=0.05)
    # 30 s of the Beaver's push reach the default target, 10 s do not
    assert end.good and not early.good


def test_thinning_keeps_the_sigma(beaver30, monkeypatch):
    """Every k-th sample with the covariance divided by k: about the full data's sigma."""
    rig, series = beaver30
    series = _head(series, 20.0)
    full = coach(series, rig)
    most = (len(series) + 1) // 2
    data, k = coach_mod.thinned(series, most)
    assert k == 2 and len(data) <= most and np.array_equal(data.t, series.t[::2])
    monkeypatch.setattr(coach_mod, "COACH_MAX_SAMPLES", most)
    half = coach(series, rig)
    for name in COACH_NAMES:
        assert half.sigma[name] == pytest.approx(full.sigma[name], rel=0.3), name


@pytest.mark.parametrize("unexcited, push", [
    (None, None),                                        # the built-in push: no mode to push
    (("psi_0", "psi_dot_0"), "yaw"),
    (("theta_0", "theta_dot_0"), "pitch"),
])
def test_a_mode_left_unexcited_is_the_one_to_push(unexcited, push):
    rig = load_preset("beaver")
    truth = preset_truth("beaver")
    if unexcited is not None:
        truth = replace(truth, values={**truth.values, **{n: 0.0 for n in unexcited}})
    c = coach(simulate(rig, truth, seed=1, seconds=20.0), rig)
    assert c.push == push, c.text()
    assert set(c.relative_excitation) == {"longitudinal sway", "lateral sway", "yaw", "pitch"}
    if push is not None:
        assert c.relative_excitation[push] < coach_mod.PUSH_BELOW
        assert f"push {push}" in c.text()


def test_mode_amplitudes_of_uncoupled_initial_states():
    """With e = Iyz_B = 0 lateral sway and yaw are modes of their own: a start in tau or psi alone
    excites that mode alone, with the start as its amplitude [rad]; amplitudes scale with the start."""
    rig = load_preset("beaver")
    base = {k: v for k, v in preset_truth("beaver").values.items()}
    base.update(e=0.0, Iyz_B=0.0, **{f"{s}_0": 0.0 for s in ("sigma", "tau", "psi", "theta")},
                **{f"{s}_dot_0": 0.0 for s in ("sigma", "tau", "psi", "theta")})
    lat = mode_amplitudes({**base, "tau_0": 0.01}, rig)
    assert lat["lateral sway"] == pytest.approx(0.01, rel=1e-6)
    assert max(v for m, v in lat.items() if m != "lateral sway") < 1e-9
    yaw = mode_amplitudes({**base, "psi_0": 0.03}, rig)
    assert yaw["yaw"] == pytest.approx(0.03, rel=1e-6)
    both = mode_amplitudes({**base, "sigma_0": 0.015, "theta_0": 0.01}, rig)
    twice = mode_amplitudes({**base, "sigma_0": 0.03, "theta_0": 0.02}, rig)
    assert both["pitch"] > 1e-4 and both["longitudinal sway"] > 1e-4
    for m in both:
        assert twice[m] == pytest.approx(2 * both[m], rel=1e-9, abs=1e-15)


def test_the_rules():
    rel_ok = {"r": 0.05, "Iy_B": 0.05, "Iz_B": 0.09, "Iyz_B": 0.01}
    modes = {"longitudinal sway": 1.0, "lateral sway": 0.0, "yaw": 0.8, "pitch": 0.9}
    assert advice(rel_ok, modes, 0.1) == (True, None)                 # lateral sway is exempt
    assert advice({**rel_ok, "Iz_B": 0.11}, modes, 0.1) == (False, None)
    assert advice(rel_ok, {**modes, "yaw": 0.2, "pitch": 0.25}, 0.1) == (True, "yaw")
    assert advice({}, modes, 0.1) == (False, None)


# --------------------------------------------------------------------------- the live pipeline


class _Coach:
    """A coach that answers at once with a made-up Coaching (or never, if busy), recording requests."""

    def __init__(self, busy: bool = False) -> None:
        self.busy = busy
        self.requests: list[tuple[float, float, float]] = []   # first, last sample time [s], target [%]
        self.abandoned = 0

    def submit_coach(self, series, rig, model, target) -> Future:
        self.requests.append((float(series.t[0]), float(series.t[-1]), target))
        f: Future = Future()
        if not self.busy:
            f.set_result(Coaching(float(series.t[-1]), float(series.t[-1] - series.t[0]),
                                  {n: 1.0 for n in COACH_NAMES}, {"r": 0.2, "Iy_B": 0.3, "Iz_B": 0.4, "Iyz_B": 0.01},
                                  {"yaw": 0.03, "pitch": 0.001}, {"yaw": 1.0, "pitch": 0.03}, target, False, "pitch"))
        return f

    def abandon(self) -> None:
        self.abandoned += 1


def _feed(pipe, series: ImuSeries, batch: int = 64, statuses: list[str] | None = None) -> None:
    rows = (ImuSample(i, float(series.t_acq[i]), float(series.t[i]), tuple(series.y[i])) for i in range(len(series)))
    while chunk := list(itertools.islice(rows, batch)):
        pipe.process(chunk)
        pipe.tick()
        if statuses is not None:
            statuses.append(pipe.status_text({}, 0.0))


def _pipe(tmp_path, coach_worker, viz=None) -> Pipeline:
    viz = viz or open_sink("off", None, fallback_path=tmp_path / "x.rrd")
    return Pipeline(load_preset("beaver"), None, SwingDetector(), viz, None, StatusLine(None), None,
                    fitter=_NoFits(), coach=coach_worker, coach_target=0.05)


def test_the_pipeline_asks_the_coach_every_interval_and_shows_its_answer(beaver30, tmp_path):
    _, series = beaver30
    worker = _Coach()
    pipe = _pipe(tmp_path, worker)
    statuses: list[str] = []
    _feed(pipe, series, statuses=statuses)
    pipe.finish()
    starts = {r[0] for r in worker.requests}
    assert starts == {float(series.t[0])}              # the running swing's samples from its start
    ends = np.array([r[1] for r in worker.requests])
    assert ends[0] >= series.t[0] + COACH_FIRST_S
    step = np.diff(ends)
    assert np.all(step >= COACH_INTERVAL - 1e-9) and np.all(step < COACH_INTERVAL + 64 / 20 + 1e-9)
    assert {r[2] for r in worker.requests} == {0.05}
    coached = [s for s in statuses if "coach (" in s]
    assert coached and "push pitch" in coached[-1] and "sigma r 0.2 %" in coached[-1]
    assert "coach" not in statuses[0]                   # nothing before the first answer


def test_a_busy_coach_drops_the_requests_and_a_stop_abandons_it(beaver30, tmp_path):
    import threading
    _, series = beaver30
    worker = _Coach(busy=True)
    pipe = _pipe(tmp_path, worker)
    pipe.stop_event = threading.Event()
    _feed(pipe, series)
    assert len(worker.requests) == 1                    # one running: every later request dropped
    pipe.stop_event.set()
    pipe.finish()
    assert worker.abandoned == 1
    assert "coach" not in pipe.status_text({}, 0.0)


def test_the_coach_goes_to_rerun(beaver30, tmp_path):
    _, series = beaver30
    path = tmp_path / "coach.rrd"
    viz = open_sink("save", str(path))
    pipe = _pipe(tmp_path, _Coach(), viz)
    _feed(pipe, series)
    pipe.finish()
    viz.close()
    rows = read_rrd(path)
    for name in COACH_NAMES:
        assert f"coach/sigma/{name}" in rows
    t, v = read_scalars(path, "coach/sigma/Iz_B")
    assert len(t) >= 3 and np.allclose(v, 0.4)
    t, v = read_scalars(path, "coach/mode/pitch")
    assert np.allclose(v, 0.03)
    assert "coach/advice" in rows


# --------------------------------------------------------------------------- end to end


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    out = tmp_path_factory.mktemp("coach") / "swing.mcap"
    result = CliRunner().invoke(standalone_cli, [
        "record", "--port", "sim://beaver?speed=max&seed=3&seconds=26", "--seconds", "25", "--rerun", "off",
        "--no-coach", "--out", str(out)])
    assert result.exit_code == 0, result.output + result.stderr
    return out


def test_a_replay_with_rerun_save_carries_the_real_coachs_entities(recorded, tmp_path):
    rrd = tmp_path / "replay.rrd"
    status = io.StringIO()
    summary = run_replay(recorded, rerun_mode="save", rerun_target=str(rrd), status_stream=status,
                         result_stream=None, target_sigma=0.2)
    assert [e["status"] for e in summary.swings] == ["fitted"]
    rows = read_rrd(rrd)
    for name in COACH_NAMES:
        t, v = read_scalars(rrd, f"coach/sigma/{name}")
        assert len(t) >= 1 and np.all(v > 0) and np.all(np.isfinite(v)), name
        assert np.all(t >= COACH_FIRST_S - 1e-9)
    assert {"coach/mode/yaw", "coach/mode/pitch", "coach/mode/longitudinal_sway", "coach/mode/lateral_sway",
            "coach/advice"} <= set(rows)


def test_the_cli_takes_the_target_and_refuses_a_bad_one(recorded, tmp_path):
    result = CliRunner().invoke(standalone_cli, ["replay", str(recorded), "--rerun", "off", "--target-sigma", "0"])
    assert result.exit_code == 2 and "--target-sigma" in result.output and "Traceback" not in result.output
    rrd = tmp_path / "cli.rrd"
    result = CliRunner().invoke(standalone_cli, ["replay", str(recorded), "--rerun", "save", "--rerun-target",
                                                 str(rrd), "--target-sigma", "0.5"])
    assert result.exit_code == 0, result.output
    assert "coach/sigma/r" in read_rrd(rrd)


def test_the_coach_runs_in_a_nicer_process_of_its_own():
    """Advice may wait, fits and the recorder not: the coach's process is COACH_NICENESS nicer."""
    import os
    from station.errors import DataError
    from station.live.fitter import COACH_NICENESS, coach_worker, shared_worker
    rig, series = beaver_swing(0, 30.0)
    worker = coach_worker()
    assert worker is not shared_worker()
    with pytest.raises(DataError):   # a request too short to coach: answered as its error, in one line
        worker.submit_coach(_head(series, 1.0), rig, default_model(rig), 0.1).result(120)
    pid = worker._proc.pid
    assert os.getpriority(os.PRIO_PROCESS, pid) - os.getpriority(os.PRIO_PROCESS, 0) == min(COACH_NICENESS, 19 - os.getpriority(os.PRIO_PROCESS, 0))
