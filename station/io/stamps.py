"""Time stamps, in two forms only: UTC in file names, ISO 8601 UTC in metadata."""
from __future__ import annotations

from datetime import datetime, timezone


def file_stamp() -> str:
    """The current UTC time for a file name: 20261214T035242Z."""
    return datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")


def iso_stamp() -> str:
    """The current UTC time for metadata: 2026-12-14T03:52:42+00:00."""
    return datetime.now(timezone.utc).isoformat(timespec="seconds")
