"""Shared fixtures: the Beaver rig and truth, simulated swings (cached per session), the real data."""
from __future__ import annotations

import contextlib
import functools
import os
import subprocess
import sys
from pathlib import Path

import pytest

import station.live  # noqa: F401 - registers the station's simulator as the sim:// swing source

from station.io.presets import load_preset
from station.io.presets import preset_truth
from station.simulation import simulate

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
