"""Simulated swings with known truth: a model variant through the instrument chain (pure: no files).

    simulate.py    integrate a variant's equations (DOP853), filter, sample, add noise, quantise
    instrument.py  the anti-aliasing filter, noise and quantisation

Truth and preset files are read by station.io.truthfile and station.io.presets.
"""
from __future__ import annotations

from .simulate import Truth, simulate, truth_parameters

__all__ = ["Truth", "simulate", "truth_parameters"]
