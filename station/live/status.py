"""What the live station prints: the one-line status, and one result line per swing."""
from __future__ import annotations

import math
from collections.abc import Mapping
from typing import IO, Any

STATUS_TTY_INTERVAL = 0.25   # [s] between carriage-return updates of the status line on a terminal
STATUS_LINE_INTERVAL = 5.0   # [s] between plain status lines when the stream is not a terminal


class StatusLine:
    """The one-line live status: rewritten in place on a terminal, a plain line every few seconds else."""

    def __init__(self, stream: IO[str] | None) -> None:
        self.stream = stream
        self.tty = bool(stream is not None and getattr(stream, "isatty", lambda: False)())
        self._shown = False
        self._last = -math.inf

    def update(self, text: str, now: float, force: bool = False) -> None:
        if self.stream is None:
            return
        interval = STATUS_TTY_INTERVAL if self.tty else STATUS_LINE_INTERVAL
        if not force and now - self._last < interval:
            return
        self._last = now
        if self.tty:
            self.stream.write("\r" + text + "\x1b[K")
            self._shown = True
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def message(self, text: str) -> None:
        """A line of its own (the status line is cleared first and redrawn at the next update)."""
        if self.stream is None:
            return
        self.clear()
        self.stream.write(text + "\n")
        self.stream.flush()

    def clear(self) -> None:
        if self.tty and self._shown and self.stream is not None:
            self.stream.write("\r\x1b[K")
            self.stream.flush()
            self._shown = False


TIME_COUNTS: tuple[tuple[str, str], ...] = (("out_of_order", "out of order"), ("time_jumps", "time jumps"))
"""The time-axis counts (drivers.counters), as the status line names them; shown once non-zero."""


def counts_text(counts: Mapping[str, int]) -> str:
    """The decoder's counts for the status line: "bad 0 lost 2", then the time-axis counts that
    are not zero ("out of order 1 time jumps 1")."""
    text = f"bad {counts.get('bad', 0)} lost {counts.get('lost', 0)}"
    return text + "".join(f" {label} {counts[key]}" for key, label in TIME_COUNTS if counts.get(key))


def time_counts(stats) -> dict[str, int]:
    """The time-axis counts of a decoder's stats that are not zero (absent from a recording's
    station.counts means none)."""
    return {key: n for key, _ in TIME_COUNTS if (n := getattr(stats, key, 0))}


RESULT_PARAMS: tuple[tuple[str, str, str], ...] = (
    ("r", "m", "{:.4f}"), ("e", "m", "{:.4f}"),
    ("Iy_B", "kg m^2", "{:.1f}"), ("Iz_B", "kg m^2", "{:.1f}"), ("Iyz_B", "kg m^2", "{:.1f}"))


def result_line(entry: Mapping[str, Any]) -> str:
    """One line of the result table for a .fits.json entry."""
    head = (f"swing {entry['swing']}: {entry['t_start']:7.2f} - {entry['t_end']:7.2f} s "
            f"({entry['reason']}, {entry['samples']} samples)")
    if entry["status"] == "discarded":
        return f"{head}  discarded: shorter than the minimum swing length"
    if entry["status"] == "failed":
        return f"{head}  fit failed: {entry['error']}"
    fit = entry["fit"]
    parts = []
    for name, unit, fmt in RESULT_PARAMS:
        p = fit["parameters"].get(name)
        if p is None or p["value"] is None:
            continue
        sigma = "" if p["sigma"] is None else f" +- {p['sigma']:.2g}"
        parts.append(f"{name} = {fmt.format(p['value'])}{sigma} {unit}")
    conv = "converged" if fit["converged"] else "NOT converged"
    return f"{head}  " + "  ".join(parts) + f"  [{conv}, {fit['iterations']} it]"
