"""Package exceptions: each inherits from StationError and the matching builtin.

The CLI catches StationError and prints its one-line message, never a traceback.
"""
from __future__ import annotations


class StationError(Exception):
    """Base of every error the station reports to a user."""


class RigFileError(StationError, ValueError):
    """A rig file is missing, unreadable, or has a wrong, missing or unknown key."""


class DataError(StationError, ValueError):
    """Measured data are unusable: empty, NaN, time going backwards, implausible units, too short."""


class RecordingError(StationError, OSError):
    """An MCAP recording cannot be written or read."""


class StorageError(RecordingError):
    """The recording's disk is full or its file-size limit is reached: no more samples can be stored."""

    exit_code = 5
    """The exit code of a command a storage fault stopped (station.cli.main)."""


class FitError(StationError, RuntimeError):
    """The estimator failed: diverged, or the data hold no information on the parameters."""


class DeviceError(StationError, OSError):
    """A serial device could not be opened, or vanished."""
