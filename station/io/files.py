"""Opening the files a user names: one-line errors for a missing file, a directory, an unreadable one."""
from __future__ import annotations

from pathlib import Path
from typing import IO, Any

from ..errors import StationError


def open_input(path: str | Path, error: type[StationError], noun: str, expected: str,
               mode: str = "rb", **kwargs: Any) -> IO[Any]:
    """`open(path, mode, **kwargs)` for reading, or `error` in one line naming the file:
    "<path>: <noun> not found", "<path>: is a directory, expected <expected>",
    "<path>: cannot read <noun>: <reason>" (noun "file": "cannot read: <reason>")."""
    where = str(path)
    try:
        return open(path, mode, **kwargs)
    except FileNotFoundError:
        raise error(f"{where}: {noun} not found") from None
    except IsADirectoryError:
        raise error(f"{where}: is a directory, expected {expected}") from None
    except OSError as e:
        what = "" if noun == "file" else f" {noun}"
        raise error(f"{where}: cannot read{what}: {e.strerror}") from None
