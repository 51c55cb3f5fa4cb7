"""Shared fixtures: the Beaver rig and truth, simulated swings (cached per session)."""
from __future__ import annotations

import functools

import pytest

import station.live  # noqa: F401 - registers the station's simulator as the sim:// swing source

from station.io.presets import load_preset
from station.io.presets import preset_truth
from station.simulation import simulate


@functools.lru_cache(maxsize=64)
def beaver_swing(seed: int = 0, seconds: float = 30.0):
    rig = load_preset("beaver")
    return rig, simulate(rig, preset_truth("beaver"), seed=seed, seconds=seconds)


@pytest.fixture(scope="session")
def beaver():
    """(rig, truth, series) of the built-in Beaver swing, seed 0."""
    rig, series = beaver_swing(0)
    return rig, preset_truth("beaver"), series
