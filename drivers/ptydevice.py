"""A pseudo-terminal posing as a serial device: the station opens `port_name`, we play the device.

For tests and for replaying recorded byte streams to the station without hardware (POSIX only).
Bytes written with `write`/`play` arrive at whoever has `port_name` open; what the station writes
to the port comes back from `read`.
"""
from __future__ import annotations

import os
import select
import threading
from collections.abc import Iterable


class PtyDevice:
    """The device end (pty master) of a pty pair; the station opens port_name (the slave)."""

    def __init__(self) -> None:
        self.master, self._slave = os.openpty()
        self.port_name = os.ttyname(self._slave)
        self._writer: threading.Thread | None = None

    def write(self, data: bytes) -> None:
        """Send data to the station (blocks while the terminal's buffer is full)."""
        view = memoryview(data)
        while view:
            view = view[os.write(self.master, view):]

    def play(self, chunks: Iterable[bytes]) -> threading.Thread:
        """Send chunks one after another from a thread of its own; returns that thread."""
        self._writer = threading.Thread(target=lambda: [self.write(c) for c in chunks],
                                        name=f"PtyDevice({self.port_name})", daemon=True)
        self._writer.start()
        return self._writer

    def read(self, size: int = 4096, timeout: float = 5.0) -> bytes:
        """Up to size bytes the station sent; b"" if none came within timeout [s]."""
        ready, _, _ = select.select([self.master], [], [], timeout)
        return os.read(self.master, size) if ready else b""

    def unplug(self) -> None:
        """Close the device end: the station's next reads fail as on an unplugged USB port."""
        if self.master >= 0:
            os.close(self.master)
            self.master = -1

    def close(self) -> None:
        self.unplug()
        if self._slave >= 0:
            os.close(self._slave)
            self._slave = -1

    def __enter__(self) -> "PtyDevice":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
