"""Device counters and the station's time axis: a packet sequence number and a clock that wrap.

A device counts modulo M (2^32 us for the line protocol's clock, 2^16 for its seq, 2^8 for MAVLink's
seq, 2^32 ms for SCALED_IMU's clock). Between two readings r0, r1 the counter advanced by
(r1 - r0) mod M if nothing went wrong. Things do go wrong on real devices, so the clock's readings
are taken as a step only when they are consistent with the sequence numbers (docs/recording-format.md,
"The time axis"):

    step d = r1 - r0 (signed, the shorter way round the modulus) [s];  k = seq steps;  P = period [s]

    seq behind, and it was counted lost      late (two lines swapped): dropped, out_of_order + 1,
                                             lost - 1
    -JITTER <= d <= 0                        a stamp a little before the last: dropped, out_of_order + 1
    0 < d <= MAX_STEP, k plausible for d     time passing (a wrap included): taken, lost + (k - 1)
    |d - k P| small (seq counts the loss)    a long loss: taken, lost + (k - 1)
    anything else                            a jump (clock stepped, device reset): a new segment,
                                             time_jumps + 1

A new segment starts max(d, SEGMENT_GAP) after the last sample on the station's axis: a forward jump
keeps its length, a backward jump or a reset (whose true length is unknown) gets SEGMENT_GAP, longer
than any gap a swing may span, so that no swing spans the discontinuity.
"""
from __future__ import annotations

import statistics
from collections import deque
from dataclasses import dataclass

JITTER = 0.005
"""[s] a stamp at most this much before the previous one is stamp jitter: the sample is dropped."""
MAX_STEP = 10.0
"""[s] a forward step up to this is time passing (a pause, lost samples); longer ones must be
accounted for by the sequence numbers, or they are a jump."""
SEGMENT_GAP = 2.0
"""[s] where a segment after a backward jump or a reset starts, after the last sample: more than
station.swings.DetectorOptions.max_gap_s, so the swing detector ends a swing there."""
SEQ_WINDOW = 64
"""Packets remembered as lost, so that one arriving late is recognised (and lines remembered as
seen, to drop repeats); also the most losses a jump's seq step is believed for."""
REL_TOL = 0.01
"""[-] relative tolerance of a step against k periods (clock rates agree to far better than 1 %)."""
PERIOD_STEPS = 15  # steps whose median is the period estimate

# what a reading is
SAMPLE = "sample"         # taken, on the current segment
JUMP = "jump"             # taken, first of a new segment
LATE = "late"             # dropped: out of order
DUPLICATE = "duplicate"   # dropped: the previous packet again
AHEAD = "ahead"


class SeqGaps:
    """A wrapping packet counter: packets lost, duplicates of the previous one, late ones.

    A packet whose seq was counted lost and that arrives after a later one (two lines swapped) is
    late: the loss is taken back. Any other step of k modulo the range is k - 1 packets lost.
    """

    def __init__(self, modulus: int, window: int = SEQ_WINDOW) -> None:
        self.modulus = modulus
        self._last: int | None = None
        self._missing: deque[int] = deque(maxlen=window)

    def classify(self, seq: int) -> tuple[str, int]:
        """(AHEAD, k: steps from the last seq), (DUPLICATE, 0) or (LATE, 0); changes nothing."""
        if self._last is None:
            return AHEAD, 1
        gap = (seq - self._last) % self.modulus
        if gap == 0:
            return DUPLICATE, 0
        if seq in self._missing:
            return LATE, 0
        return AHEAD, gap

    def advance(self, seq: int, gap: int, count_lost: bool = True) -> int:
        """Take seq, `gap` steps after the last, as the newest; the packets counted lost before it."""
        lost = gap - 1 if count_lost and self._last is not None else 0
        if not count_lost:
            self._missing.clear()       # a restarted counter: what was missing will not come
        for i in range(min(lost, self._missing.maxlen or 0), 0, -1):
            self._missing.append((seq - i) % self.modulus)
        self._last = seq
        return lost

    def found(self, seq: int) -> None:
        """A late packet came: it is no longer missing."""
        self._missing.remove(seq)

    def step(self, seq: int) -> tuple[str, int]:
        """Classify seq and take it: (AHEAD, packets lost before it), (DUPLICATE, 0), or (LATE, -1):
        a packet counted lost came after all, and the loss is taken back."""
        kind, gap = self.classify(seq)
        if kind == AHEAD:
            return AHEAD, self.advance(seq, gap)
        if kind == LATE:
            self.found(seq)
            return LATE, -1
        return DUPLICATE, 0


@dataclass(frozen=True)
class Stamp:
    """Where one reading goes.

    kind : SAMPLE or JUMP (taken), LATE or DUPLICATE (dropped)
    t_acq : its acquisition time on the station's axis [s] (taken readings only)
    lost : change of the lost count this reading reveals (-1: a late one that had been counted lost)
    """

    kind: str
    t_acq: float = 0.0
    lost: int = 0


class DeviceClock:
    """The station's time axis from a device's clock readings (the policy of the module docstring).

    per_second : clock ticks per second (1e6 for a microsecond clock)
    modulus : the clock wraps modulo this many ticks; None: it does not wrap (MAVLink time_usec)
    seq_modulus : the packet counter advances by one per sample modulo this (the line protocol);
        None: the caller counts packets itself and passes `lost` (MAVLink, whose seq counts every
        message of the sender)

    The station's axis starts at the device's first reading and follows the device's clock within
    a segment; `place` says what to do with each reading; `out_of_order`, `time_jumps` and `lost`
    count what happened.
    """

    def __init__(self, per_second: float, modulus: int | None = None, seq_modulus: int | None = None) -> None:
        self.per_second = float(per_second)
        self.modulus = modulus
        self.seq = SeqGaps(seq_modulus) if seq_modulus else None
        self.out_of_order = 0
        self.time_jumps = 0
        self.lost = 0
        self._raw: int | None = None    # the last taken reading [ticks]
        self._ticks = 0                 # its place on the station's axis [ticks]
        self._steps: deque[float] = deque(maxlen=PERIOD_STEPS)   # [ticks per sample]

    @property
    def started(self) -> bool:
        """Whether a reading has been taken."""
        return self._raw is not None

    @property
    def period(self) -> float | None:
        """The sample period seen so far [s]; None until a few steps were seen."""
        p = self._period()
        return None if p is None else p / self.per_second

    def _period(self) -> float | None:
        return statistics.median(self._steps) if len(self._steps) >= 3 else None

    def _signed(self, raw: int, modulus: int | None) -> int:
        d = raw - self._raw
        if modulus is None:
            return d
        d %= modulus
        return d if d <= modulus // 2 else d - modulus

    def place(self, raw: int, seq: int | None = None, lost: int = 0) -> Stamp:
        """What to do with a reading raw [ticks] of packet seq.

        lost : packets the caller counted lost since the last reading (when seq_modulus is None)
        The step from the last reading is taken modulo `self.modulus` as it is now (MAVLink sets it
        per message: SCALED_IMU's clock wraps, HIGHRES_IMU's does not).
        """
        modulus = self.modulus
        gap = 1 + max(lost, 0)
        if self.seq is not None and seq is not None:
            kind, gap = self.seq.classify(seq)
            if kind == DUPLICATE:
                return Stamp(DUPLICATE)
            if kind == LATE:
                self.seq.found(seq)
                self.out_of_order += 1
                self.lost -= 1
                return Stamp(LATE, lost=-1)
        if self._raw is None:
            return self._take(raw, 0, seq, gap, SAMPLE)
        d = self._signed(raw, modulus)
        tick = self.per_second
        p = self._period()
        per_sample = self.seq is not None and seq is not None
        if -JITTER * tick <= d <= 0:
            # a stamp a little before the last (or equal to it): its time is wrong, or the last one's
            self.out_of_order += 1
            return Stamp(LATE, lost=self._advance_seq(seq, gap, per_sample))
        if d > 0:
            if per_sample:
                regular = d <= MAX_STEP * tick and gap - 1 <= (d / p * (1 + REL_TOL) if p else 0) + SEQ_WINDOW
                counted = p is not None and abs(d - gap * p) <= JITTER * tick + REL_TOL * gap * p
                if regular or counted:
                    return self._take(raw, d, seq, gap, SAMPLE)
            elif d <= MAX_STEP * tick + ((gap - 1) * p * (1 + REL_TOL) if p else 0):
                return self._take(raw, d, seq, gap, SAMPLE)
        # a jump: the clock stepped, or the device restarted
        self.time_jumps += 1
        return self._take(raw, max(d, round(SEGMENT_GAP * tick)), seq, gap, JUMP)

    def _advance_seq(self, seq: int | None, gap: int, per_sample: bool) -> int:
        """Take seq of a dropped reading (its successor is then not counted lost); the losses before
        it, believed only for a small step: the clock did not move, so many lines cannot have passed."""
        if not per_sample:
            return 0
        lost = self.seq.advance(seq, gap, count_lost=gap <= SEQ_WINDOW)
        self.lost += lost
        return lost

    def _take(self, raw: int, step: int, seq: int | None, gap: int, kind: str) -> Stamp:
        first = self._raw is None
        per_sample = self.seq is not None and seq is not None
        lost = 0
        if per_sample:
            # across a jump the seq step is believed only when it is small: a restarted device
            # restarts its counter too, and what it lost is unknown
            believed = kind == SAMPLE or gap <= SEQ_WINDOW
            lost = self.seq.advance(seq, gap, count_lost=believed)
            self.lost += lost
        if kind == SAMPLE and not first and (per_sample or gap == 1):
            self._steps.append(step / gap)
        self._raw = raw
        self._ticks = raw if first else self._ticks + step
        return Stamp(kind, self._ticks / self.per_second, lost)
