"""End to end: sim:// device -> `station record` -> MCAP -> swings -> fits -> .rrd and .fits.json;
replay reproduces the fits bit for bit; fit_to_json's derived angles; list; the status line."""
from __future__ import annotations

import errno
import io
import json
import math
import os

import numpy as np
import pytest
from click.testing import CliRunner

from station.estimation import derived
from station.io import results as results_io
from station.cli import cli as standalone_cli
from station.errors import RecordingError
from station.live.session import StatusLine, run_replay
from station.io.recording import read_recording
from station.io.presets import load_preset
from station.io.presets import preset_truth
from rrd import read_rrd

URL = "sim://beaver?speed=max&seed=3&seconds=41"
SECONDS = 40.0


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    d = tmp_path_factory.mktemp("live")
    out, rrd = d / "swing.mcap", d / "swing.rrd"
    result = CliRunner().invoke(standalone_cli, [
        "record", "--port", URL, "--seconds", str(SECONDS), "--rerun", "save", "--rerun-target", str(rrd),
        "--out", str(out), "--load-condition", "A", "--pitch-attitude", "0"])
    assert result.exit_code == 0, result.output + result.stderr
    return out, rrd, result


def test_the_recording_holds_the_swing_with_its_metadata(recorded):
    out, _, _ = recorded
    rec = read_recording(out)
    assert rec.complete
    assert len(rec.series) == int(SECONDS * 20) + 1
    assert rec.counts == {"bad": 0, "lost": 0, "duplicates": 0, "samples": len(rec.series)}
    info = rec.metadata["station.recording"]
    assert info["load_condition"] == "A" and info["pitch_attitude_deg"] == "0.0"
    assert info["driver"] == "line" and info["port"] == URL


def test_the_fit_is_within_three_sigma_of_the_truth(recorded):
    out, _, result = recorded
    entries = results_io.read_fits(results_io.fits_path(out))
    assert [e["status"] for e in entries] == ["fitted"]
    e = entries[0]
    assert e["t_start"] == 0.0 and e["reason"] == "stopped" and e["samples"] == int(SECONDS * 20) + 1
    fit = e["fit"]
    assert fit["converged"]
    truth = preset_truth("beaver").values
    for name in ("Iy_B", "Iz_B", "r"):
        p = fit["parameters"][name]
        assert abs(p["value"] - truth[name]) < 3 * p["sigma"], (name, p, truth[name])
    assert "swing 0:" in result.stdout and "Iy_B = " in result.stdout


def test_the_rrd_holds_signals_residuals_and_convergence(recorded):
    _, rrd, _ = recorded
    rows = read_rrd(rrd)
    for ch in ("rates/p", "rates/q", "rates/r", "forces/az"):
        assert rows.get(f"signals/{ch}", 0) > 0, ch
    assert rows.get("fit/0/residuals/q", 0) > 0
    assert rows.get("fit/0/convergence/cost", 0) > 0
    assert rows.get("swing/state", 0) > 0


def test_replay_reproduces_the_live_fits_bit_for_bit(recorded, tmp_path):
    out, _, _ = recorded
    replayed = tmp_path / "replay.fits.json"
    summary = run_replay(out, fits_out=replayed, status_stream=None, result_stream=None)
    live = results_io.read_fits(results_io.fits_path(out))
    again = results_io.read_fits(replayed)
    assert summary.samples == len(read_recording(out).series)
    assert again == live   # JSON floats read back exactly: equal values are equal bits
    for name, p in live[0]["fit"]["parameters"].items():
        a, b = p["value"], again[0]["fit"]["parameters"][name]["value"]
        assert (a is None and b is None) or np.float64(a).tobytes() == np.float64(b).tobytes(), name


def test_the_replay_command_prints_the_same_result_lines(recorded):
    out, _, record = recorded
    result = CliRunner().invoke(standalone_cli, ["replay", str(out), "--rerun", "off"])
    assert result.exit_code == 0, result.output
    lines = [l for l in result.stdout.splitlines() if l.startswith("swing ")]
    assert lines == [l for l in record.stdout.splitlines() if l.startswith("swing ")]


def test_replay_applies_enter_marks(recorded, tmp_path):
    out, _, _ = recorded
    fits = tmp_path / "enter.fits.json"
    summary = run_replay(out, marks=[20.0], fits_out=fits, status_stream=None, result_stream=None)
    [entry] = summary.swings
    assert entry["reason"] == "enter" and entry["t_end"] == pytest.approx(20.0, abs=0.05)
    assert entry["t_end"] >= 20.0
    # a replay of that replay picks the mark up from its .fits.json
    assert results_io.enter_marks(results_io.read_fits(fits)) == [entry["t_end"]]


def test_list_shows_recordings_with_metadata_and_fits(recorded):
    out, _, _ = recorded
    result = CliRunner().invoke(standalone_cli, ["list", str(out.parent)])
    assert result.exit_code == 0, result.output
    assert f"{out.name}  load A  pitch 0.0 deg" in result.stdout
    assert "complete" in result.stdout and "swing 0:" in result.stdout


def test_fit_to_json_derives_the_imu_angles_in_degrees(recorded):
    out, _, _ = recorded
    fit = results_io.read_fits(results_io.fits_path(out))[0]["fit"]
    ps = fit["parameters"]
    rho = [ps[n]["value"] for n in derived.RHO_NAMES]
    for name, rho_name in zip(derived.ANGLE_NAMES, ("rho_z_M", "rho_y_M", "rho_x_M")):
        a = ps[name]
        assert a["status"] == "derived" and a["unit"] == "deg"
        # nominal orientation zero: small angles equal the rotation vector's components
        assert a["value"] == pytest.approx(math.degrees(ps[rho_name]["value"]), abs=0.01)  # to first order
        assert a["sigma"] == pytest.approx(math.degrees(ps[rho_name]["sigma"]), rel=0.05)
    assert derived.imu_angles(rho, load_preset("beaver")) == pytest.approx(
        [ps[n]["value"] for n in derived.ANGLE_NAMES])
    excluded = [p for p in ps.values() if p["status"] in ("fixed", "excluded")]
    assert excluded and all(p["sigma"] is None for p in excluded)
    assert fit["residual_rms"]["q"] > 0


class _DiskFullMidway:
    """A file whose write stores the first half of the text, then fails as a full disk does."""

    def __init__(self, f, on_failure):
        self.f, self.on_failure = f, on_failure

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.f.close()

    def write(self, text: str) -> int:
        self.f.write(text[: len(text) // 2])
        self.f.flush()
        self.on_failure()
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    def flush(self) -> None:
        self.f.flush()

    def fileno(self) -> int:
        return self.f.fileno()


@pytest.mark.parametrize("stage", ["write", "fsync", "replace"])
def test_write_fits_is_atomic(tmp_path, monkeypatch, stage):
    """A rewrite that fails part way (the disk full half-way through the text, fsync failing, the
    rename failing) leaves the previous file whole and readable and no temporary beside it, and says
    so in one RecordingError line; the next rewrite then succeeds and replaces the file whole."""
    path = tmp_path / "x.mcap.fits.json"
    old = [{"swing": 0, "status": "fitted"}]
    new = [{"swing": k, "status": "fitted", "note": "x" * 200} for k in range(20)]
    results_io.write_fits(path, old)
    before = path.read_bytes()
    seen: list = []  # what the directory held when the failure struck: {name: size [bytes]}
    real_fdopen = os.fdopen

    def snapshot():
        seen.append({p.name: p.stat().st_size for p in tmp_path.iterdir()})

    def fail(*args, **kwargs):
        snapshot()
        raise OSError(errno.EIO, os.strerror(errno.EIO))

    if stage == "write":
        monkeypatch.setattr(os, "fdopen", lambda fd, *a, **k: _DiskFullMidway(real_fdopen(fd, *a, **k), snapshot))
    else:
        monkeypatch.setattr(os, stage, fail)
    with pytest.raises(RecordingError) as info:
        results_io.write_fits(path, new)
    monkeypatch.undo()

    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"{path}: cannot write fit results: ")
    assert os.strerror(errno.ENOSPC if stage == "write" else errno.EIO) in message
    # the failure struck with a temporary beside the file (half the new text, for a full disk)
    assert len(seen) == 1
    temps = {name: size for name, size in seen[0].items() if name != path.name}
    assert len(temps) == 1 and next(iter(temps)).endswith(".tmp"), seen
    if stage == "write":
        assert 0 < next(iter(temps.values())) < len(json.dumps(new, indent=1))
    assert path.read_bytes() == before and results_io.read_fits(path) == old
    assert [p.name for p in tmp_path.iterdir()] == [path.name]

    results_io.write_fits(path, new)
    assert results_io.read_fits(path) == new
    assert [p.name for p in tmp_path.iterdir()] == [path.name]


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_the_status_line_is_rewritten_in_place_on_a_terminal_and_printed_plainly_otherwise():
    tty = _Tty()
    s = StatusLine(tty)
    s.update("one", 0.0)
    s.update("two", 10.0)
    s.message("result")
    assert tty.getvalue() == "\rone\x1b[K\rtwo\x1b[K\r\x1b[Kresult\n"
    plain = io.StringIO()
    s = StatusLine(plain)
    s.update("one", 0.0)
    s.update("skipped", 1.0)
    s.update("two", 10.0)
    assert plain.getvalue() == "one\ntwo\n"


def test_the_live_run_measures_each_result_delay_and_the_latency_while_fitting(tmp_path):
    """run_live says, per fitted swing, how long after its end its result line came, and keeps the
    read-to-viewer delays of the samples that arrived while a fit ran (bench/live_latency.py prints
    them against the goals). The swing cut at 15 s, the device at 8x real time: the rest of the push
    streams in while the swing is fitted."""
    from station.live.session import run_live
    latency: list[float] = []
    summary = run_live("sim://beaver?speed=8&seed=3&seconds=41", load_preset("beaver"), out_path=tmp_path / "r.mcap",
                       seconds=40.0, swing_seconds=15.0, rerun_mode="off", status_stream=None,
                       result_stream=io.StringIO(), latency_log=latency)
    ended = [e for e in summary.swings if e["status"] in ("fitted", "failed")]
    assert ended and any(e["status"] == "fitted" for e in ended)
    assert len(summary.result_delays) == len(ended)
    assert all(math.isfinite(x) and x >= 0.0 for x in summary.result_delays)
    assert summary.latency_fitting, "no sample arrived while a fit ran"
    assert len(summary.latency_fitting) < len(latency) == summary.samples
    assert set(summary.latency_fitting) <= set(latency)


def test_a_fit_process_warmed_for_the_rig_keeps_its_process_and_gives_the_same_fit(monkeypatch):
    """prestart(rig, model) loads the model's kernels in the fit process before the first swing
    ends (a warm-up job); the fit that follows runs in that same process (a warm-up's answer once
    read as a dead process started a second, cold one) and equals the fit made here bit for bit."""
    from station.estimation import fit
    from station.live import fitter as fitter_mod
    from station.simulation import simulate
    rig = load_preset("beaver")
    series = simulate(rig, preset_truth("beaver"), seed=2, seconds=20.0)
    model = "linear+nonlinear-kinematics+arm-dynamics"
    started = []
    real_start = fitter_mod._start

    def counting(*args, **kwargs):
        started.append(1)
        return real_start(*args, **kwargs)

    monkeypatch.setattr(fitter_mod, "_start", counting)
    worker = fitter_mod.FitWorker()
    try:
        worker.prestart(rig, model)
        remote, _ = worker.submit(series, rig, model).result(timeout=600)
        again, _ = worker.submit(series, rig, model).result(timeout=600)
    finally:
        worker.close()
    assert len(started) == 1
    here = fit(series, rig, model=model)
    for res in (remote, again):
        assert {p.name: p.value for p in res.params} == {p.name: p.value for p in here.params}
        assert res.sigma == here.sigma
