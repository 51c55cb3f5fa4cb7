"""Device counters that wrap: a clock in ticks and a packet sequence number.

A device counts modulo M (2^32 us for the line protocol's clock, 2^16 for its seq, 2^8 for MAVLink's
seq). Between two readings r0, r1 the counter advanced by (r1 - r0) mod M, assumed less than M.
"""
from __future__ import annotations


class Unwrap:
    """Unwraps a device's wrapping counter (a clock in ticks) into a monotonically increasing count.

    The counter is assumed to advance by less than one modulus between two readings; every step is
    taken forward, so a counter that restarts shows as a jump forward, never as time going back.
    """

    def __init__(self, modulus: int) -> None:
        self.modulus = modulus
        self._last: int | None = None
        self._total = 0

    def __call__(self, raw: int) -> int:
        """The unwrapped count for the raw reading raw (0 <= raw < modulus) [ticks]."""
        if self._last is None:
            self._total = raw
        else:
            self._total += (raw - self._last) % self.modulus
        self._last = raw
        return self._total


class SeqGaps:
    """Classifies a wrapping packet counter: new, duplicate of the previous, or after a gap.

    `step(seq)` returns how many packets were lost before this one (k - 1 for a step of k modulo the
    counter's range), or None when seq repeats the previous packet's (a duplicate).
    """

    def __init__(self, modulus: int) -> None:
        self.modulus = modulus
        self._last: int | None = None

    def step(self, seq: int) -> int | None:
        last, self._last = self._last, seq
        if last is None:
            return 0
        gap = (seq - last) % self.modulus
        return None if gap == 0 else gap - 1
