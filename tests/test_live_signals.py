"""Signals and stalls (issue 8, item 3): SIGHUP is handled like SIGTERM; a signal stops the recorder
within seconds even while a long fit runs (the fit is abandoned and said so, the file finished);
`station fit` and `station replay` refuse a FIFO in one line instead of hanging."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from drivers.lineproto import LineDecoder
from drivers.sim import SimOptions, build_device
from station.io.presets import simulate_preset
from station.io import results as results_io
from station.io.recording import read_recording
from conftest import assert_last_swing_fitted_or_abandoned, station_recorder, wait_for_samples

ROOT = Path(__file__).resolve().parents[1]
EXIT_MARGIN = 5.0   # [s] the acceptance is 2 s; tests run under load, the bench reports the real figure


def device_samples(url: str):
    opts = SimOptions.from_url(url)
    rig, series = simulate_preset(opts.preset, opts.seconds, opts.seed)
    return LineDecoder(rig.filter_delay).feed(build_device(opts, rig, series).stream)


_recorder = station_recorder


def _wait_for_samples(out: Path, seconds: float, proc: subprocess.Popen, timeout: float = 60.0,
                      count: int | None = None) -> tuple[float, float]:
    return wait_for_samples(out, seconds, proc, timeout, count)


def test_sighup_finishes_the_file_prints_the_counts_and_fits_or_abandons_the_swing(tmp_path):
    out = tmp_path / "hup.mcap"
    with _recorder("sim://beaver?speed=4&seed=6&seconds=60", out) as proc:
        _, t_seen = _wait_for_samples(out, 12.0, proc)
        proc.send_signal(signal.SIGHUP)
        stdout, stderr = proc.communicate(timeout=30)
    assert proc.returncode == 0, stderr.decode()
    rec = read_recording(out)
    assert rec.complete and rec.series.t[-1] >= t_seen
    assert rec.counts["samples"] == len(rec.series)
    assert f"{len(rec.series)} samples (stopped)".encode() in stderr
    [entry] = results_io.read_fits(results_io.fits_path(out))
    assert_last_swing_fitted_or_abandoned(entry, stdout, stderr)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_during_a_long_fit_stops_the_recorder_at_once_and_says_the_fit_was_abandoned(tmp_path, sig):
    """12,000 samples of one swing (400 Hz): its fit takes far longer than the 2 s a stop may take."""
    url = "sim://beaver?speed=max&seed=6&seconds=30&rate=400"
    n = len(device_samples(url))
    out = tmp_path / "long.mcap"
    with _recorder(url, out) as proc:
        _wait_for_samples(out, 0.0, proc, count=n)   # every sample is in: the swing is still running
        t_signal = time.monotonic()
        proc.send_signal(sig)
        stdout, stderr = proc.communicate(timeout=120)
        took = time.monotonic() - t_signal
    assert took < EXIT_MARGIN, (took, stderr.decode())
    assert proc.returncode == 0, stderr.decode()
    assert b"Traceback" not in stderr
    rec = read_recording(out)
    assert rec.complete and len(rec.series) == n and rec.counts["samples"] == n
    [entry] = results_io.read_fits(results_io.fits_path(out))
    assert entry["status"] == "failed" and "abandoned" in entry["error"]
    assert entry["samples"] == n
    assert b"abandoned" in stderr + stdout


@pytest.fixture
def fifo(tmp_path):
    path = tmp_path / "pipe.mcap"
    os.mkfifo(path)
    return path


@pytest.mark.parametrize("command", [["fit"], ["replay", "--rerun", "off"], ["diagnose"]])
def test_a_fifo_is_refused_in_one_line_instead_of_hanging(fifo, command):
    try:
        proc = subprocess.run([sys.executable, "-m", "station.cli", command[0], str(fifo), *command[1:]],
                              cwd=ROOT, stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=30)
    except subprocess.TimeoutExpired:
        pytest.fail(f"station {command[0]} on a FIFO hung")
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    [line] = [l for l in proc.stderr.splitlines() if l.startswith("error:")]
    assert str(fifo) in line and "not a regular file" in line


def test_a_fifo_rig_file_is_refused_too(fifo, tmp_path):
    from station.io.rigfile import load_rig
    from station.errors import RigFileError
    done = threading.Event()
    caught: list[BaseException] = []

    def run():
        try:
            load_rig(fifo)
        except BaseException as e:  # noqa: BLE001 - handed to the test thread
            caught.append(e)
        done.set()

    threading.Thread(target=run, daemon=True).start()
    if not done.wait(10):
        with open(fifo, "w"):   # release the blocked open so the thread can end
            pass
        pytest.fail("load_rig blocked on a FIFO")
    assert len(caught) == 1 and isinstance(caught[0], RigFileError)
    assert "not a regular file" in str(caught[0])


def test_a_fit_process_that_dies_fails_its_fit_in_one_line_and_the_next_fit_gets_a_new_one():
    """An out-of-memory kill of the fit process is a failed fit, not a hang; the next fit works."""
    import numpy as np
    from station.errors import FitError
    from station.estimation import default_model
    from station.live.fitter import FitAbandoned, FitWorker
    from station.series import ImuSeries
    rig, s = simulate_preset("beaver", 30.0, 3)
    t = s.t[0] + np.arange(12_000) / 400.0
    long = ImuSeries(t, np.column_stack([np.interp(t, s.t, s.y[:, i]) for i in range(6)]), t + 0.05, {})
    worker = FitWorker()
    try:
        future = worker.submit(long, rig, default_model(rig))
        deadline = time.monotonic() + 30
        while (worker.cpu_seconds() or 0.0) < 0.5 and time.monotonic() < deadline:
            threading.Event().wait(0.05)   # the fit is under way
        os.kill(worker._proc.pid, signal.SIGKILL)
        with pytest.raises(FitError, match="fit process ended.*out of memory") as info:
            future.result(30)
        assert not isinstance(info.value, FitAbandoned)
        short = ImuSeries(s.t[:240], s.y[:240], s.t_acq[:240] if s.t_acq is not None else None, {})
        result, _ = worker.submit(short, rig, default_model(rig)).result(60)
        assert result.converged
    finally:
        worker.close()
