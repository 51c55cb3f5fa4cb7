"""What several commands share: finding and reading a recording whole, writing a new file once."""
from __future__ import annotations

from pathlib import Path

import click

from ..errors import StationError
from .main import RECORDINGS


def recording_path(path: str) -> Path:
    """The recording a command names: a path, or `latest` (the newest in recordings/)."""
    from ..io.recording import latest_recording
    if path == "latest":
        return latest_recording(RECORDINGS)
    p = Path(path)
    if not p.exists():
        raise StationError(f"{p}: no such recording")
    return p


def read_whole(path: str, partial: bool):
    """The recording at path; StationError if only a part of it could be read, unless partial."""
    from ..io.recording import read_recording
    rec = read_recording(recording_path(path))
    for note in rec.notes:
        click.echo(f"note: {note}", err=True)
    if rec.problem:
        if not partial:
            raise StationError(f"{rec.path}: {rec.problem}; --partial uses what was read")
        click.echo(f"warning: {rec.path}: {rec.problem}; --partial: using what was read", err=True)
    return rec


def write_new_file(path: Path | str, text: str, what: str) -> None:
    """Write text to a file that must not exist yet (a report is never replaced); one-line errors."""
    try:
        with open(path, "x", encoding="utf-8") as f:
            f.write(text)
    except FileExistsError:
        raise StationError(f"{path}: exists already; never replaced (choose another file)") from None
    except OSError as e:
        raise StationError(f"{path}: cannot write the {what}: {e.strerror}") from None
