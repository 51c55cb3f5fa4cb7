"""Station line protocol v1: decoder (bytes in, samples out) and encoder. No port in here.

One ASCII line per sample (docs/line-protocol.md is the specification)::

    $IMU,<seq>,<t_us>,<p>,<q>,<r>,<ax>,<ay>,<az>*<CS>\\r\\n

    seq     0..65535, +1 per sample, wrapping         -> lost = (seq - seq_prev) mod 2^16 - 1
    t_us    acquisition time [us], uint32, wrapping   -> t_acq = unwrapped t_us * 1e-6 [s]
            (a step the seq does not account for, a reset, a line out of order: drivers.counters)
    p q r   rates [rad/s]; ax ay az specific forces [m/s^2]; decimal, empty = not measured (NaN)
    CS      two hex digits, XOR of every byte between '$' and '*'

The decoder resynchronises on every '$': whatever came before it (a partial line, garbage at a wrong
baud rate) is counted and dropped, and the line it starts is decoded on its own merits.
"""
from __future__ import annotations

import math
import re
from collections import deque
from collections.abc import Sequence

from drivers.counters import DUPLICATE, JUMP, LATE, SEQ_WINDOW, DeviceClock
from drivers.sample import DecoderStats, ImuSample

MAX_LINE = 256
"""Longest line accepted, '$' to '\\n' inclusive [bytes]."""

SEQ_MODULUS = 1 << 16
T_US_MODULUS = 1 << 32
_RECENT = SEQ_WINDOW  # lines remembered to spot a repeated (seq, t_us) that is not the immediate previous

_FIELDS = 9
_NUMBER = re.compile(rb"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
_UINT = re.compile(rb"\d{1,10}")
_HEX = b"0123456789abcdefABCDEF"
_SPACE = b" \t\r\n"


def checksum(body: bytes) -> int:
    """XOR of the bytes of body (the bytes between '$' and '*')."""
    cs = 0
    for b in body:
        cs ^= b
    return cs


def encode_line(seq: int, t_us: int, values: Sequence[float]) -> bytes:
    """One protocol line for a sample, as a device sends it (for simulators and tests).

    seq : packet counter, taken modulo 65536
    t_us : acquisition time [us], taken modulo 2^32
    values : (p, q, r [rad/s], ax, ay, az [m/s^2]); NaN is sent as an empty field
    """
    if len(values) != 6:
        raise ValueError(f"encode_line: expected 6 values (p q r ax ay az), found {len(values)}")
    fields = []
    for v in values:
        v = float(v)
        if math.isnan(v):
            fields.append("")
        elif math.isinf(v):
            raise ValueError(f"encode_line: values must be finite or NaN, found {v}")
        else:
            fields.append(f"{v:.7g}")
    body = f"IMU,{int(seq) % SEQ_MODULUS},{int(t_us) % T_US_MODULUS},{','.join(fields)}".encode("ascii")
    return b"$" + body + b"*%02X\r\n" % checksum(body)


class LineDecoder:
    """Turns a byte stream in the line protocol into `ImuSample`s; never raises on any input.

    filter_delay : group delay of the IMU's anti-aliasing filters, removed from t_acq [s]

    `feed(data)` takes bytes as they come (a line may be split anywhere) and returns the samples
    completed by them; `stats` counts what was dropped and why.
    """

    def __init__(self, filter_delay: float = 0.05) -> None:
        self.filter_delay = float(filter_delay)
        self.stats = DecoderStats()
        self._line = bytearray()      # the line being received, from its '$'
        self._in_line = False
        self._in_garbage = False      # a run of garbage outside lines is counted once
        self._clock = DeviceClock(1e6, T_US_MODULUS, SEQ_MODULUS)
        self._recent: deque[tuple[int, int]] = deque(maxlen=_RECENT)

    def feed(self, data: bytes) -> list[ImuSample]:
        """Samples completed by the bytes data, in order of arrival."""
        data = bytes(data)
        self.stats.bytes += len(data)
        out: list[ImuSample] = []
        i, n = 0, len(data)
        while i < n:
            if not self._in_line:
                j = data.find(b"$", i)
                end = n if j < 0 else j
                if not self._in_garbage and data[i:end].strip(_SPACE):
                    self.stats.malformed += 1
                    self._in_garbage = True
                if j < 0:
                    break
                self._start_line()
                i = j + 1
                continue
            j_dollar = data.find(b"$", i)
            j_nl = data.find(b"\n", i)
            if j_nl >= 0 and (j_dollar < 0 or j_nl < j_dollar):
                stop = j_nl + 1
            elif j_dollar >= 0:
                stop = j_dollar          # a '$' before this line's end: the line is partial
            else:
                stop = n
            if len(self._line) + (stop - i) > MAX_LINE:
                self._drop_line()
                i = stop
                continue
            self._line += data[i:stop]
            i = stop
            if self._line.endswith(b"\n"):
                sample = self._complete(bytes(self._line))
                self._in_line = False
                if sample is not None:
                    out.append(sample)
            elif stop == j_dollar:
                self._drop_line()
        return out

    def _start_line(self) -> None:
        self._line = bytearray(b"$")
        self._in_line = True
        self._in_garbage = False

    def _drop_line(self) -> None:
        """Count the line being received as malformed; skip what follows until the next '$'."""
        self.stats.malformed += 1
        self._in_line = False
        self._in_garbage = True

    def _complete(self, line: bytes) -> ImuSample | None:
        """The sample in one complete line ('$' .. '\\n'), or None (counted) if there is none."""
        parsed = self._parse(line)
        if parsed is None:
            return None
        seq, t_us, values = parsed
        if (seq, t_us) in self._recent:
            self.stats.duplicates += 1
            return None
        stamp = self._clock.place(t_us, seq)
        if stamp.kind == DUPLICATE:
            self.stats.duplicates += 1
            return None
        self.stats.lost += stamp.lost
        if stamp.kind == LATE:
            self.stats.out_of_order += 1
            return None
        self._recent.append((seq, t_us))
        self.stats.time_jumps += stamp.kind == JUMP
        self.stats.lines_ok += 1
        return ImuSample.acquired(seq, stamp.t_acq, values, self.filter_delay)

    def _parse(self, line: bytes) -> tuple[int, int, list[float]] | None:
        # line = b"$" body b"*" CS CS [b"\r"] b"\n"
        tail = line[-5:] if line.endswith(b"\r\n") else line[-4:]
        if len(line) < 6 or tail[:1] != b"*" or tail[1] not in _HEX or tail[2] not in _HEX:
            self.stats.malformed += 1
            return None
        body = line[1:len(line) - len(tail)]
        if not body.isascii():
            self.stats.malformed += 1
            return None
        if checksum(body) != int(tail[1:3], 16):
            self.stats.bad_checksum += 1
            return None
        fields = body.split(b",")
        if len(fields) != _FIELDS or fields[0] != b"IMU" \
                or not _UINT.fullmatch(fields[1]) or not _UINT.fullmatch(fields[2]):
            self.stats.malformed += 1
            return None
        seq, t_us = int(fields[1]), int(fields[2])
        if seq >= SEQ_MODULUS or t_us >= T_US_MODULUS:
            self.stats.malformed += 1
            return None
        values = []
        for f in fields[3:]:
            if not f:
                values.append(math.nan)
            elif _NUMBER.fullmatch(f) and math.isfinite(v := float(f)):
                values.append(v)
            else:
                self.stats.malformed += 1
                return None
        return seq, t_us, values
