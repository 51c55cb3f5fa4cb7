"""Storage faults while recording (issue 8, item 2): a file-size limit (EFBIG, RLIMIT_FSIZE in a
subprocess) and a full disk (ENOSPC, a write that fails as the kernel's does) end the recorder with
one line and a distinct exit code; the file keeps everything that could be written, finished or left
recoverable and said so; the swing in memory is still fitted; a low-space warning comes first. A
recordings/ directory that cannot be created, and `--out` under a regular file, are one line each.
The expected samples are regenerated from the simulated device's seed."""
from __future__ import annotations

import errno
import os
import resource
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from drivers.lineproto import LineDecoder
from drivers.sim import SimOptions, build_device
from station.cli import cli as standalone_cli
from station.cli import main
from station.io import results as results_io
from station.io.presets import load_preset, simulate_preset
from station.io.recording import read_recording, recover

ROOT = Path(__file__).resolve().parents[1]


def device_samples(url: str):
    opts = SimOptions.from_url(url)
    rig, series = simulate_preset(opts.preset, opts.seconds, opts.seed)
    return LineDecoder(rig.filter_delay).feed(build_device(opts, rig, series).stream)


def assert_prefix(rec, expected) -> None:
    """The recording holds exactly the first len(rec.series) samples the device sent, bit for bit."""
    n = len(rec.series)
    assert 0 < n <= len(expected)
    assert np.array_equal(rec.series.t, [s.t for s in expected[:n]])
    assert np.array_equal(rec.series.y, np.array([s.values for s in expected[:n]]), equal_nan=True)


def run_main(capsys, *argv):
    """`station ARGV` as the console entry point runs it: (exit code, stdout, stderr)."""
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def _error_lines(stderr: str) -> list[str]:
    return [l for l in stderr.splitlines() if l.startswith("error:")]


def _limit_file_size(limit: int):
    def preexec():  # SIGXFSZ keeps its default action: the recorder itself must not die of it
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return preexec


def test_a_file_size_limit_ends_the_recorder_in_one_line_with_the_file_finished_and_the_swing_fitted(tmp_path):
    from station.live.session import EXIT_STORAGE
    url = "sim://beaver?speed=max&seed=9&seconds=60"
    out = tmp_path / "limited.mcap"
    proc = subprocess.run(
        [sys.executable, "-m", "station.cli", "record", "--port", url, "--out", str(out), "--rerun", "off"],
        cwd=ROOT, stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=120,
        preexec_fn=_limit_file_size(100_000))
    assert proc.returncode == EXIT_STORAGE, proc.stderr
    assert "Traceback" not in proc.stderr + proc.stdout
    [error] = _error_lines(proc.stderr)
    assert "file size limit" in error and str(out) in error
    # the low-space warning came first, when the recording started
    warnings = [l for l in proc.stderr.splitlines() if "warning:" in l and "left" in l]
    assert warnings and proc.stderr.index(warnings[0]) < proc.stderr.index(error)
    rec = read_recording(out)
    assert rec.complete and "finished" in error
    assert out.stat().st_size <= 100_000
    assert_prefix(rec, device_samples(url))
    # every sample received is in the file or counted as not written, in the file and on stderr
    assert rec.counts["samples"] == len(rec.series)
    summary = [l for l in proc.stderr.splitlines() if l[:1].isdigit() and " samples (" in l]
    assert summary, proc.stderr
    received = int(summary[-1].split()[0])
    assert received == len(rec.series) + rec.counts.get("unwritten", 0)
    assert f"holds the first {len(rec.series)} samples" in error
    # the swing in memory is fitted
    [entry] = results_io.read_fits(results_io.fits_path(out))
    assert entry["status"] == "fitted" and entry["reason"] == "stopped"
    assert entry["samples"] == received
    assert "swing 0:" in proc.stdout


class _FullDisk:
    """os.write for the recording's file as on a disk holding `capacity` bytes of it: a write past
    it stores what fits and the next one fails with ENOSPC; truncating the file frees the space."""

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self.failures = 0
        self._write = os.write

    def _is_recording(self, fd: int) -> bool:
        try:
            return os.readlink(f"/proc/self/fd/{fd}").endswith(".mcap")
        except OSError:
            return False

    def __call__(self, fd, data):
        if not self._is_recording(fd):
            return self._write(fd, data)
        room = self.capacity - os.lseek(fd, 0, os.SEEK_CUR)
        if room <= 0:
            self.failures += 1
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return self._write(fd, bytes(memoryview(data)[:room]))


@pytest.mark.skipif(not Path("/proc/self/fd").is_dir(), reason="needs /proc/self/fd to find the file")
def test_a_full_disk_keeps_what_was_written_says_so_and_fits_the_swing(tmp_path, monkeypatch):
    from station.live.session import EXIT_STORAGE, STOP_STORAGE, run_live
    url = "sim://beaver?speed=max&seed=10&seconds=60"
    out = tmp_path / "full.mcap"
    disk = _FullDisk(80_000)
    monkeypatch.setattr(os, "write", disk)
    summary = run_live(url, load_preset("beaver"), out_path=out, status_stream=None, result_stream=None)
    monkeypatch.undo()
    assert disk.failures > 0
    assert summary.stop_reason == STOP_STORAGE and summary.exit_code == EXIT_STORAGE
    assert "\n" not in summary.error and os.strerror(errno.ENOSPC).lower() in summary.error.lower()
    rec = read_recording(out)
    assert_prefix(rec, device_samples(url))
    if rec.complete:
        assert "finished" in summary.error
        assert rec.counts["samples"] == len(rec.series)
    else:   # no room even for the ending: the file is left readable, and the message says how to finish it
        assert "station recover" in summary.error
        fixed = read_recording(recover(out, tmp_path / "fixed.mcap"))
        assert fixed.complete and len(fixed.series) == len(rec.series)
    assert f"holds the first {len(rec.series)} samples" in summary.error
    [entry] = summary.swings
    assert entry["status"] == "fitted" and entry["samples"] == summary.samples
    assert summary.samples >= len(rec.series)


def test_disk_full_from_the_cli_is_one_line_and_its_exit_code(tmp_path, monkeypatch):
    from station.live.session import EXIT_STORAGE
    out = tmp_path / "cli-full.mcap"
    monkeypatch.setattr(os, "write", _FullDisk(60_000))
    result = CliRunner().invoke(standalone_cli, ["record", "--port", "sim://beaver?speed=max&seed=3&seconds=40",
                                                 "--out", str(out), "--rerun", "off"])
    monkeypatch.undo()
    assert result.exit_code == EXIT_STORAGE, result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)
    assert "Traceback" not in result.output + result.stderr
    [error] = _error_lines(result.stderr)
    assert "no space left on device" in error.lower()


def test_a_recordings_directory_that_cannot_be_created_is_one_line(tmp_path, monkeypatch, capsys):
    cwd = tmp_path / "read-only"
    cwd.mkdir()
    cwd.chmod(0o555)
    if os.geteuid() == 0:   # root ignores the mode: refuse as the kernel does for anyone else
        real = os.mkdir

        def mkdir(path, *args, **kwargs):
            if Path(os.path.abspath(path)).parent == cwd:
                raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(path))
            return real(path, *args, **kwargs)

        monkeypatch.setattr(os, "mkdir", mkdir)
    monkeypatch.chdir(cwd)
    code, out, err = run_main(capsys, "record", "--port", "sim://beaver?speed=max&seconds=5", "--rerun", "off")
    assert code == 2, err
    assert "Traceback" not in out + err
    [error] = _error_lines(err)
    assert "recordings" in error and os.strerror(errno.EACCES) in error
    assert not (cwd / "recordings").exists()


def test_out_under_a_regular_file_is_one_line(tmp_path, capsys):
    blocker = tmp_path / "notes.txt"
    blocker.write_text("not a directory\n")
    code, out, err = run_main(capsys, "record", "--port", "sim://beaver?speed=max&seconds=5",
                              "--out", str(blocker / "x.mcap"), "--rerun", "off")
    assert code == 2, err
    assert "Traceback" not in out + err
    [error] = _error_lines(err)
    assert str(blocker) in error and "not a directory" in error.lower()
    assert blocker.read_text() == "not a directory\n"


def test_a_kernel_cache_that_cannot_be_written_never_fails_a_compile(tmp_path):
    """A cold kernel cache under a file-size limit (or a full disk): numba's write of the compiled
    kernel fails with EFBIG; the kernel must still run (station.model makes cache writes best-effort).
    The control run without station.model shows the write does fail there."""
    src = tmp_path / "kernel_mod.py"
    src.write_text("import numba\n\n@numba.njit(cache=True)\ndef twice(x):\n    return 2.0 * x\n")
    body = ("import resource, sys\n"
            "resource.setrlimit(resource.RLIMIT_FSIZE, (16, 16))\n"
            "{setup}\n"
            "sys.path.insert(0, {d!r})\n"
            "import kernel_mod\n"
            "try:\n"
            "    print('value', kernel_mod.twice(21.0))\n"
            "except OSError as e:\n"
            "    print('OSError', e.errno)\n")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    runs = {}
    for name, setup in (("station", "import station.model"), ("bare", "import numba")):
        proc = subprocess.run([sys.executable, "-c", body.format(setup=setup, d=str(tmp_path))], cwd=ROOT,
                              env=env, capture_output=True, text=True, timeout=300)
        runs[name] = proc.stdout.strip().splitlines()[-1] if proc.stdout.strip() else proc.stderr[-300:]
        for cache in (tmp_path / "cache").rglob("*"):   # each run starts cold
            if cache.is_file():
                cache.unlink()
    assert runs["station"] == "value 42.0", runs
    assert runs["bare"].startswith("OSError"), runs   # errno 27 (EFBIG): the fault is real
