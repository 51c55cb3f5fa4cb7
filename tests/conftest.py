"""Shared fixtures: the Beaver rig and truth, simulated swings (cached per session), the real data."""
from __future__ import annotations

import contextlib
import functools
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

# Under pytest-xdist the workers already share the cores: a worker's parallel kernels on numba's
# default threads (one per core) oversubscribe them, and their threads' spinning costs ~15 % of the
# suite's CPU on this project's 2-core machine (two default-model fits at once: 3.97-4.24 s with two
# kernel threads each, 3.44-3.51 s with one). So each worker runs its kernels on one thread, unless
# the user says otherwise. The numbers do not depend on it: every parallel kernel computes its
# members and samples independently (tests/test_runtime.py holds a fit's numbers equal on one
# and on two kernel threads).
if int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")) > 1:
    os.environ.setdefault("STATION_KERNEL_THREADS", "1")

import station.live  # noqa: E402,F401 - registers the station's simulator as the sim:// swing source

from station.io.presets import load_preset  # noqa: E402
from station.io.presets import preset_truth  # noqa: E402
from station.simulation import simulate  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
REALDATA_ENV = "STATION_REALDATA"


@functools.lru_cache(maxsize=64)
def beaver_swing(seed: int = 0, seconds: float = 30.0):
    rig = load_preset("beaver")
    return rig, simulate(rig, preset_truth("beaver"), seed=seed, seconds=seconds)


@pytest.fixture(scope="session")
def beaver():
    """(rig, truth, series) of the built-in Beaver swing, seed 0."""
    rig, series = beaver_swing(0)
    return rig, preset_truth("beaver"), series


def realdata_dir() -> Path:
    """Where the Crazyflie bifilar logs live: the directory named by $STATION_REALDATA, else
    ../shared/realdata/crazyflie-bifilar beside the repository (the data are not in the repository)."""
    env = os.environ.get(REALDATA_ENV)
    return Path(env) if env else REPO.parent / "shared/realdata/crazyflie-bifilar"


@pytest.fixture(scope="session")
def realdata() -> Path:
    """The real-data directory (see realdata_dir); the test is skipped, saying how to provide the
    data, when it is absent."""
    path = realdata_dir()
    if not (path / "BaseModel").is_dir():
        pytest.skip(f"real data not found at {path}: put shared/realdata/crazyflie-bifilar beside the "
                    f"repository, or set {REALDATA_ENV} to that directory")
    return path


@contextlib.contextmanager
def station_recorder(url: str, out: Path, *extra: str):
    """`station record --port URL --out OUT --rerun off EXTRA...` in a subprocess (stdout and stderr
    piped); killed at the end if the test left it running."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "station.cli", "record", "--port", url, "--out", str(out), "--rerun", "off", *extra],
        cwd=Path(__file__).resolve().parents[1], stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE)
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def wait_for_samples(out: Path, seconds: float, proc: subprocess.Popen, timeout: float = 30.0,
                     count: int | None = None) -> tuple[float, float]:
    """Poll a growing recording until it spans `seconds` of samples (or holds `count`) while the
    recorder `proc` runs; (wall time [s, monotonic], its last sample time [s])."""
    from station.errors import RecordingError
    from station.io.recording import read_recording
    tick = threading.Event()
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.stderr.read().decode()
        try:
            rec = read_recording(out)
            n = len(rec.series)
            if n and (n == count if count is not None else rec.series.t[-1] - rec.series.t[0] >= seconds):
                return time.monotonic(), float(rec.series.t[-1])
        except RecordingError:
            pass   # not created yet, or killed before its metadata
        tick.wait(0.1)   # the file is polled: it has no event to wait on
    pytest.fail(f"{out} did not reach {seconds} s of samples within {timeout} s")


def assert_last_swing_fitted_or_abandoned(entry: dict, stdout: bytes, stderr: bytes) -> str:
    """The swing in progress at a stop is fitted within the stop's time limit or abandoned and said
    so (issue 8, item 3): which of the two depends on the machine's load, so a test of a stop
    accepts either and checks that each is reported as it must be. Returns "fitted" or "abandoned"."""
    if entry["status"] == "fitted":
        assert entry["reason"] == "stopped", entry
        assert b"swing 0:" in stdout, stdout.decode()
        return "fitted"
    assert entry["status"] == "failed" and "abandoned" in entry["error"], entry
    assert b"abandoned" in stdout + stderr, (stdout + stderr).decode()
    assert b"station fit" in stdout + stderr, (stdout + stderr).decode()   # how to fit it later
    return "abandoned"


def assert_error_waits_for_every_part(run_parts, error: Exception) -> None:
    """run_parts(part, ks) runs part(k) for each k of ks = [0, 1, 2] at once (in threads): part 1
    raises `error`, part 2 ends 50 ms after part 0. The error must reach the caller as itself, and
    only once parts 0 and 2 have ended (none left writing into the caller's arrays)."""
    ended = []

    def part(k):
        if k == 1:
            raise error
        time.sleep(0.05 if k == 2 else 0.0)
        ended.append(k)
        return k

    with pytest.raises(type(error), match=str(error)):
        run_parts(part, [0, 1, 2])
    assert sorted(ended) == [0, 2]
