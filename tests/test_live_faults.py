"""Faults while recording: bad checksums, garbage, seq gaps and duplicates, the device vanishing
mid-swing, the recorder killed with SIGKILL, and SIGTERM. The expected samples are regenerated from
the simulated device's seed (sim://) or are the lines we played (pty)."""
from __future__ import annotations


import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from drivers.lineproto import LineDecoder, encode_line
from drivers.ptydevice import PtyDevice
from drivers.sim import SimOptions, build_device
from station.io import results as results_io
from station.cli import cli as standalone_cli
from station.live.session import EXIT_DEVICE_GONE, STOP_DEVICE, STOP_SECONDS, run_live
from station.io.recording import read_recording
from station.io.presets import load_preset
from station.io.presets import simulate_preset
from conftest import assert_last_swing_fitted_or_abandoned, station_recorder, wait_for_samples

ROOT = Path(__file__).resolve().parents[1]


def device_samples(url: str):
    """What the simulated device at url sends, decoded: (samples, decoder stats)."""
    opts = SimOptions.from_url(url)
    rig, series = simulate_preset(opts.preset, opts.seconds, opts.seed)
    decoder = LineDecoder(rig.filter_delay)
    samples = decoder.feed(build_device(opts, rig, series).stream)
    return samples, decoder.stats


def assert_prefix(rec, expected, n: int | None = None) -> None:
    """The recording holds exactly the first n (default: all) expected samples, bit for bit."""
    n = len(rec.series) if n is None else n
    assert len(rec.series) == n
    exp = expected[:n]
    assert np.array_equal(rec.series.t, [s.t for s in exp])
    assert np.array_equal(rec.series.t_acq, [s.t_acq for s in exp])
    assert np.array_equal(rec.series.y, np.array([s.values for s in exp]), equal_nan=True)
    assert rec.series.meta["seq"] == [s.seq for s in exp]


def test_bad_checksums_garbage_and_gaps_are_counted_and_every_good_sample_is_recorded(tmp_path):
    url = "sim://beaver?speed=max&seed=7&seconds=20&bad_checksum=0.05&garbage=0.05&drop=0.05&disconnect_after=20"
    out = tmp_path / "faults.mcap"
    summary = run_live(url, load_preset("beaver"), out_path=out, status_stream=None, result_stream=None)
    expected, stats = device_samples(url)
    assert stats.bad_checksum > 0 and stats.malformed > 0 and stats.lost > 0
    rec = read_recording(out)
    assert rec.complete
    assert_prefix(rec, expected, len(expected))
    counts = {"bad": stats.bad_checksum + stats.malformed, "lost": stats.lost, "duplicates": 0}
    assert rec.counts == {**counts, "samples": len(expected)}
    assert summary.counts == counts


def test_duplicates_and_seq_gaps_through_a_pty(tmp_path):
    rate = 100.0
    lines, sent = [], []
    skipped = {30, 31, 77}
    repeated = {10, 50, 51, 120}
    for k in range(200):
        if k in skipped:
            continue
        values = (0.01 * np.sin(k / 10), 0.02, -0.01, 0.1, 0.0, -9.81)
        line = encode_line(k, round(k / rate * 1e6), values)
        lines.append(line)
        sent.append(k)
        if k in repeated:
            lines.append(line)
    lines.append(encode_line(200, round(10.0 * 1e6), (0.0,) * 6))   # past --seconds: ends the run
    out = tmp_path / "pty.mcap"
    with PtyDevice() as dev:
        # opening a tty flushes its input: play once the station has the port open
        summary = run_live(dev.port_name, load_preset("beaver"), out_path=out, seconds=5.0,
                           status_stream=None, result_stream=None, on_ready=lambda: dev.play(lines))
    assert summary.stop_reason == STOP_SECONDS and summary.exit_code == 0
    rec = read_recording(out)
    assert rec.series.meta["seq"] == sent
    assert rec.counts == {"bad": 0, "lost": len(skipped), "duplicates": len(repeated), "samples": len(sent)}


def test_the_device_vanishing_mid_swing_keeps_every_sample_and_exits_non_zero(tmp_path):
    url = "sim://beaver?speed=max&seed=4&seconds=30&disconnect_after=15"
    out = tmp_path / "gone.mcap"
    result = CliRunner().invoke(standalone_cli, ["record", "--port", url, "--out", str(out), "--rerun", "off"])
    assert result.exit_code == EXIT_DEVICE_GONE
    assert "vanished" in result.stderr and "device disconnected" in result.stderr
    assert "Traceback" not in result.output + result.stderr
    expected, _ = device_samples(url)
    rec = read_recording(out)
    assert rec.complete
    assert_prefix(rec, expected, len(expected))
    # the swing running when the device went is fitted with what came
    [entry] = results_io.read_fits(results_io.fits_path(out))
    assert entry["status"] == "fitted" and entry["reason"] == "stopped"


def test_run_live_reports_the_vanished_device_in_its_summary(tmp_path):
    summary = run_live("sim://beaver?speed=max&seed=4&seconds=12&disconnect_after=3", load_preset("beaver"),
                       out_path=tmp_path / "x.mcap", status_stream=None, result_stream=None)
    assert summary.stop_reason == STOP_DEVICE and summary.exit_code == EXIT_DEVICE_GONE
    assert "vanished" in summary.error
    assert [e["status"] for e in summary.swings] == ["discarded"]   # 3 s: shorter than a swing


_recorder = station_recorder


def _wait_for_samples(out: Path, seconds: float, proc: subprocess.Popen, timeout: float = 30.0,
                      count: int | None = None) -> tuple[float, float]:
    return wait_for_samples(out, seconds, proc, timeout, count)


def test_kill_9_leaves_every_sample_but_the_last_second(tmp_path):
    url = "sim://beaver?speed=1&seed=5&seconds=60"
    out = tmp_path / "killed.mcap"
    with _recorder(url, out) as proc:
        t_read, t_seen = _wait_for_samples(out, 3.0, proc)
        threading.Event().wait(1.5)   # let it record on past what we saw
        t_kill = time.monotonic()
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    rec = read_recording(out)
    assert not rec.complete and rec.counts == {}
    expected, _ = device_samples(url)
    assert_prefix(rec, expected)
    # the device had sent up to t_seen + (t_kill - t_read) [s] when the recorder died
    assert rec.series.t[-1] >= t_seen + (t_kill - t_read) - 1.0 - 0.5
    # station recover finishes it
    result = CliRunner().invoke(standalone_cli, ["recover", str(out)])
    assert result.exit_code == 0, result.output
    fixed = read_recording(out.with_name("killed.recovered.mcap"))
    assert fixed.complete and len(fixed.series) == len(rec.series)


def test_sigterm_finishes_the_file_fits_or_abandons_the_swing_and_exits_0(tmp_path):
    url = "sim://beaver?speed=4&seed=6&seconds=60"
    out = tmp_path / "term.mcap"
    with _recorder(url, out) as proc:
        _, t_seen = _wait_for_samples(out, 12.0, proc)
        proc.send_signal(signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=30)
    assert proc.returncode == 0, stderr.decode()
    rec = read_recording(out)
    assert rec.complete and rec.series.t[-1] >= t_seen
    expected, _ = device_samples(url)
    assert_prefix(rec, expected)
    assert rec.counts == {"bad": 0, "lost": 0, "duplicates": 0, "samples": len(rec.series)}
    [entry] = results_io.read_fits(results_io.fits_path(out))
    assert_last_swing_fitted_or_abandoned(entry, stdout, stderr)


def test_an_existing_recording_is_never_overwritten(tmp_path):
    out = tmp_path / "exists.mcap"
    out.write_bytes(b"x")
    result = CliRunner().invoke(standalone_cli, ["record", "--port", "sim://beaver?speed=max&seconds=5",
                                                 "--out", str(out), "--rerun", "off"])
    assert result.exit_code != 0
    assert out.read_bytes() == b"x"


def test_mavlink_asks_for_the_imu_stream_on_open_and_records_highres_imu(tmp_path):
    from pymavlink.dialects.v20 import common as mavcommon

    mav = mavcommon.MAVLink(None, srcSystem=1, srcComponent=1)

    def frame(time_usec: int, gyro_x: float) -> bytes:
        buf = bytes(mav.highres_imu_encode(time_usec, 0.1, 0.0, -9.8, gyro_x, 0.0, 0.0,
                                           0, 0, 0, 0, 0, 0, 0, 0).pack(mav))
        mav.seq = (mav.seq + 1) % 256   # pack does not count
        return buf

    frames = [frame(round(k * 1e4), 0.01 * k) for k in range(50)]
    frames.append(frame(round(30e6), 0.0))   # past --seconds: ends the run
    out = tmp_path / "mav.mcap"
    with PtyDevice() as dev:
        summary = run_live(dev.port_name, load_preset("beaver"), driver="mavlink", out_path=out,
                           seconds=5.0, status_stream=None, result_stream=None,
                           on_ready=lambda: dev.play(frames))
        (cmd,) = mavcommon.MAVLink(None).parse_buffer(dev.read(4096))
    assert cmd.get_type() == "COMMAND_LONG" and cmd.param1 == mavcommon.MAVLINK_MSG_ID_HIGHRES_IMU
    assert summary.samples == 50
    assert read_recording(out).metadata["station.recording"]["driver"] == "mavlink"


def test_a_silent_device_ends_the_run_with_everything_kept(tmp_path):
    """The port stays open but the device stops sending: the file is finished with every sample,
    and the run ends like a vanished port (exit code 3) with a clear message."""
    from station.live.session import STOP_SILENT
    out = tmp_path / "silent.mcap"
    summary = run_live("sim://beaver?speed=max&seed=8&seconds=6", load_preset("beaver"), out_path=out,
                       seconds=60.0, status_stream=None, result_stream=None, silence_timeout=0.5)
    assert summary.stop_reason == STOP_SILENT and summary.exit_code == 3
    assert "stopped sending" in summary.error
    rec = read_recording(out)
    assert rec.complete and len(rec.series) == 120
