"""Opening the files a user names: one-line errors for a missing file, a directory, an unreadable one,
and for anything that is not a regular file (a FIFO would block the open or the read for ever)."""
from __future__ import annotations

import os
import stat
from pathlib import Path
from typing import IO, Any

from ..errors import StationError

_KINDS = ((stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
          (stat.S_ISSOCK, "a socket"))


def open_input(path: str | Path, error: type[StationError], noun: str, expected: str,
               mode: str = "rb", **kwargs: Any) -> IO[Any]:
    """`open(path, mode, **kwargs)` for reading, or `error` in one line naming the file:
    "<path>: <noun> not found", "<path>: is a directory, expected <expected>",
    "<path>: is not a regular file (a FIFO), expected <expected>",
    "<path>: cannot read <noun>: <reason>" (noun "file": "cannot read: <reason>").

    The file is opened without blocking (O_NONBLOCK, which a regular file ignores) and checked
    before anything is read, so a FIFO with no writer is refused instead of hanging."""
    where = str(path)
    found: list[str] = []

    def regular_only(name: str, flags: int) -> int:
        fd = os.open(name, flags | getattr(os, "O_NONBLOCK", 0))
        mode_bits = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode_bits):
            os.close(fd)
            found.append("a directory" if stat.S_ISDIR(mode_bits) else
                         next((k for test, k in _KINDS if test(mode_bits)), "an unknown kind of file"))
            raise IsADirectoryError(where)
        return fd

    try:
        return open(path, mode, opener=regular_only, **kwargs)
    except FileNotFoundError:
        raise error(f"{where}: {noun} not found") from None
    except IsADirectoryError:
        if found and found[0] != "a directory":
            raise error(f"{where}: is not a regular file ({found[0]}), expected {expected}") from None
        raise error(f"{where}: is a directory, expected {expected}") from None
    except OSError as e:
        what = "" if noun == "file" else f" {noun}"
        raise error(f"{where}: cannot read{what}: {e.strerror}") from None
