"""The sim:// pyserial URL handler: a simulated IMU speaking the line protocol from a simulated swing.

    serial.serial_for_url("sim://beaver?speed=20&seed=3")      (after `import drivers`)

    option            meaning                                                         default
    speed             device seconds per wall-clock second; 0 or 'max': as fast as read     1
    seed              seeds the swing and the injected faults                                0
    seconds           length of the swing [s]                                               60
    rate              line rate [Hz]                                                        20
    bad_checksum      probability that a line's checksum is wrong                            0
    drop              probability that a line is not sent (its seq is skipped)               0
    garbage           probability of 1..16 garbage bytes (0x80..0xFF) before a line          0
    disconnect_after  device time [s] after which reads raise SerialException (unplugged)  never

Device time tau starts at 0 when the port is opened (nothing is sent before). The swing
(SWING_SOURCE: the station registers its simulator there) is resampled at the line rate,
t_k = t_0 + k / rate; line k carries seq k, t_us = round((t_k + rig.filter_delay) * 1e6), and is
readable once tau = (now - t_open) * speed >= t_k - t_0.
"""
from __future__ import annotations

import threading
import time
import urllib.parse
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from serial.serialutil import PortNotOpenError, SerialBase, SerialException

from drivers.lineproto import encode_line

SWING_SOURCE: Callable | None = None
"""(preset: str, seconds: float, seed: int) -> (rig, series): where the swings come from. The rig
needs `filter_delay` [s], the series `t` [s] and `y` (N, 6); the station registers its simulator here
(station.live). None: no device can be opened."""

GARBAGE_MAX = 16  # [bytes]


@dataclass(frozen=True)
class SimOptions:
    """The options of a sim:// URL (see the module docstring)."""

    preset: str
    speed: float = 1.0          # 0: as fast as read
    seed: int = 0
    seconds: float = 60.0       # [s]
    rate: float = 20.0          # [Hz]
    bad_checksum: float = 0.0
    drop: float = 0.0
    garbage: float = 0.0
    disconnect_after: float | None = None   # [s] of device time

    @classmethod
    def from_url(cls, url: str) -> "SimOptions":
        """Options of url; SerialException saying which option is wrong."""
        parts = urllib.parse.urlsplit(url)
        usage = "expected sim://<preset>?speed=..&seed=..&seconds=..&rate=..&bad_checksum=..&drop=..&garbage=..&disconnect_after=.."
        if parts.scheme.lower() != "sim" or not parts.netloc:
            raise SerialException(f"not a sim:// URL, {usage}")
        kw: dict = {"preset": parts.netloc}
        for name, values in urllib.parse.parse_qs(parts.query, keep_blank_values=True).items():
            value = values[-1]
            try:
                if name == "speed":
                    kw[name] = 0.0 if value.lower() == "max" else float(value)
                    ok = kw[name] >= 0
                elif name == "seed":
                    kw[name] = int(value)
                    ok = True
                elif name in ("seconds", "rate"):
                    kw[name] = float(value)
                    ok = kw[name] > 0
                elif name in ("bad_checksum", "drop", "garbage"):
                    kw[name] = float(value)
                    ok = 0 <= kw[name] <= 1
                elif name == "disconnect_after":
                    kw[name] = float(value)
                    ok = kw[name] >= 0
                else:
                    raise SerialException(f"unknown option {name!r}, {usage}")
            except ValueError:
                ok = False
            if not ok:
                raise SerialException(f"option {name} out of range or not a number, found {value!r}")
        return cls(**kw)


@dataclass(frozen=True)
class SimFaults:
    """What the simulated device did wrong, for checking a decoder's counts.

    dropped : seqs of lines not sent
    bad_checksum : seqs of lines sent with a wrong checksum
    garbage : number of garbage runs sent (each directly before a line)
    lines : lines sent, bad ones included
    """

    dropped: tuple[int, ...]
    bad_checksum: tuple[int, ...]
    garbage: int
    lines: int


@dataclass(frozen=True)
class SimDevice:
    """The device's whole output, fixed at open: the byte stream and when each chunk of it is sent.

    stream : every byte the device sends, in order
    ends : (K,) offset in stream just after chunk k (a line with the garbage before it) [bytes]
    t_send : (K,) device time at which chunk k is sent [s]
    gone_at : device time of the disconnect [s]; None if never
    """

    stream: bytes
    ends: np.ndarray
    t_send: np.ndarray
    gone_at: float | None
    faults: SimFaults

    def sent(self, tau: float) -> int:
        """Bytes sent by device time tau [s]."""
        k = int(np.searchsorted(self.t_send, tau, side="right"))
        return int(self.ends[k - 1]) if k else 0

    def next_event(self, tau: float) -> float | None:
        """Device time of the next chunk or of the disconnect after tau [s]; None if nothing comes."""
        k = int(np.searchsorted(self.t_send, tau, side="right"))
        if k < self.t_send.size:
            return float(self.t_send[k])
        if self.gone_at is not None and tau < self.gone_at:
            return self.gone_at
        return None

    def gone(self, tau: float) -> bool:
        return self.gone_at is not None and tau >= self.gone_at


def build_device(options: SimOptions, rig, series) -> SimDevice:
    """The output of a device streaming series (an ImuSeries) with the faults options ask for."""
    t = np.asarray(series.t, dtype=float)
    n = int(np.floor((t[-1] - t[0]) * options.rate + 1e-9)) + 1
    t_k = t[0] + np.arange(n) / options.rate
    t_send = t_k - t[0]
    if options.disconnect_after is not None:
        keep = t_send < options.disconnect_after
        t_k, t_send = t_k[keep], t_send[keep]
    y = np.column_stack([np.interp(t_k, t, series.y[:, i]) for i in range(series.y.shape[1])])
    t_us = np.round((t_k + rig.filter_delay) * 1e6).astype(np.int64)

    rng = np.random.default_rng(options.seed)
    chunks, sent_at, dropped, bad = [], [], [], []
    garbage = 0
    for k in range(t_k.size):
        u_drop, u_bad, u_garbage = rng.random(3)
        if u_drop < options.drop:
            dropped.append(k)
            continue
        line = encode_line(k, int(t_us[k]), y[k])
        if u_bad < options.bad_checksum:
            cs = int(line[-4:-2], 16) ^ int(rng.integers(1, 256))
            line = line[:-4] + b"%02X\r\n" % cs
            bad.append(k)
        if u_garbage < options.garbage:
            line = rng.integers(0x80, 0x100, int(rng.integers(1, GARBAGE_MAX + 1))).astype(np.uint8).tobytes() + line
            garbage += 1
        chunks.append(line)
        sent_at.append(t_send[k])
    ends = np.cumsum([len(c) for c in chunks], dtype=np.int64)
    faults = SimFaults(tuple(dropped), tuple(bad), garbage, len(chunks))
    return SimDevice(b"".join(chunks), ends, np.asarray(sent_at, dtype=float),
                     options.disconnect_after, faults)


def _swing(options: SimOptions):
    source = SWING_SOURCE
    if source is None:
        raise SerialException("no swing to play: no swing source registered "
                              "(import station.live, or set drivers.sim.SWING_SOURCE)")
    try:
        return source(options.preset, options.seconds, options.seed)
    except Exception as e:  # noqa: BLE001 - any failure to simulate is a port that cannot open
        raise SerialException(f"cannot simulate preset {options.preset!r}: {e}") from e


class Serial(SerialBase):
    """A serial port with a simulated IMU on the other end (URL sim://<preset>?<options>)."""

    clock = staticmethod(time.monotonic)   # [s]; tests may replace it

    def __init__(self, *args, **kwargs) -> None:
        self.options: SimOptions | None = None
        self.device: SimDevice | None = None
        self.written = bytearray()
        self._pos = 0
        self._t_open = 0.0
        self._wake = threading.Event()
        super().__init__(*args, **kwargs)

    @property
    def injected(self) -> SimFaults:
        """The faults the device injected into what it sends (fixed at open)."""
        if self.device is None:
            raise PortNotOpenError()
        return self.device.faults

    def open(self) -> None:
        if self.is_open:
            raise SerialException("Port is already open.")
        if self._port is None:
            raise SerialException("Port must be configured before it can be used.")
        self.options = SimOptions.from_url(self._port)
        rig, series = _swing(self.options)
        self.device = build_device(self.options, rig, series)
        self._pos = 0
        self._wake.clear()
        self._t_open = self.clock()   # the device starts now: nothing was sent before the port opened
        self.is_open = True

    def close(self) -> None:
        if self.is_open:
            self.is_open = False
            self._wake.set()
        super().close()

    def _tau(self, now: float) -> float:
        speed = self.options.speed
        return float("inf") if speed == 0 else (now - self._t_open) * speed

    def _wall(self, tau: float) -> float:
        return self._t_open + tau / self.options.speed

    def _check_connected(self, tau: float) -> None:
        if self.device.gone(tau) and self._pos >= len(self.device.stream):
            raise SerialException(f"device disconnected (unplugged after "
                                  f"{self.device.gone_at:g} s of device time)")

    @property
    def in_waiting(self) -> int:
        if not self.is_open:
            raise PortNotOpenError()
        tau = self._tau(self.clock())
        self._check_connected(tau)
        return self.device.sent(tau) - self._pos

    def read(self, size: int = 1) -> bytes:
        """Up to size bytes: all of them, or what came before the timeout (None: wait for all)."""
        if not self.is_open:
            raise PortNotOpenError()
        now = self.clock()
        deadline = None if self._timeout is None else now + self._timeout
        out = bytearray()
        while True:
            tau = self._tau(now)
            take = min(self.device.sent(tau) - self._pos, size - len(out))
            out += self.device.stream[self._pos:self._pos + take]
            self._pos += take
            if len(out) >= size or not self.is_open:
                break
            if not out:
                self._check_connected(tau)
            elif self.device.gone(tau) and self._pos >= len(self.device.stream):
                break                       # return what was read; the next read raises
            if deadline is not None and now >= deadline:
                break
            nxt = self.device.next_event(tau)
            wake_at = [w for w in (deadline, None if nxt is None else self._wall(nxt)) if w is not None]
            if self._wake.wait(max(0.0, min(wake_at) - now) if wake_at else None):
                self._wake.clear()          # cancel_read() or close()
                break
            now = self.clock()
        return bytes(out)

    def write(self, data) -> int:
        """Accepts and records what the station sends (the device ignores it)."""
        if not self.is_open:
            raise PortNotOpenError()
        self._check_connected(self._tau(self.clock()))
        data = bytes(data)
        self.written += data
        return len(data)

    def cancel_read(self) -> None:
        self._wake.set()

    def reset_input_buffer(self) -> None:
        if not self.is_open:
            raise PortNotOpenError()
        self._pos = max(self._pos, self.device.sent(self._tau(self.clock())))

    def reset_output_buffer(self) -> None:
        if not self.is_open:
            raise PortNotOpenError()

    @property
    def out_waiting(self) -> int:
        return 0

    # pyserial calls these when settings change on an open port; a simulated line has none
    def _reconfigure_port(self, *args) -> None:
        pass

    def _update_break_state(self) -> None:
        pass

    def _update_rts_state(self) -> None:
        pass

    def _update_dtr_state(self) -> None:
        pass

    @property
    def cts(self) -> bool:
        return True

    @property
    def dsr(self) -> bool:
        return True

    @property
    def ri(self) -> bool:
        return False

    @property
    def cd(self) -> bool:
        return True
