"""Swing detection: where, in a stream of IMU samples, a free swing starts and ends (pure: arrays in).

The detector follows one number, the rate amplitude A(t): the RMS of the gyro magnitude over the
samples of the last `window_s` seconds (t - window_s < t_i <= t)::

    A(t) = sqrt( mean_i ( p_i^2 + q_i^2 + r_i^2 ) )        [rad/s]

(non-finite rate channels count as 0). Its noise floor A_0 is A over the first full window, taken no
lower than `noise_floor_min`. A session looks like::

    A |            ____
      |           /    `--.__         push: A > start threshold; the swing starts once A grows by
      |          /           `--.__          less than rise_tol over settle_s (the hands are off)
      |  quiet  /  push |  swinging  `--.__  end: A < max(end_fraction * peak, end_factor * A_0),
      |________/        |                 `-- or Enter (mark_end), or swing_seconds, or the stream
      +-------------------------------------------> t       stops
                        t_start                 t_end

Thresholds (defaults in `DetectorOptions`, all rates in rad/s):

    start threshold   max(start_factor * A_0, start_min)             push detected above it
    already swinging  first full window A >= already_swinging_min    swing starts at the first sample
    rise test         A(t) <= (1 + rise_tol) * A(t - settle_s)        push transient over: swing starts
    end threshold     max(end_fraction * peak, end_factor * A_0)      swing ended (decayed)
    re-arm            A < rearm_factor * A_0                          after an end, wait for quiet again

A swing never spans a gap in the samples longer than `max_gap_s` (or a step back in time): it ends
at the last sample before the gap (reason TIME_GAP) and detection starts afresh after it, warming up
again. A discontinuity of the device's clock (a reset, a clock stepped) is such a gap on the station's
axis (drivers.counters: the new segment starts SEGMENT_GAP = 2 s later), and so is a stretch the
device did not send. A swing shorter than `min_swing_s` is discarded. Detection depends on sample times and values only,
never on the wall clock, so a replay of a recording finds the same swings; an Enter press is applied
at the next sample fed, and a replay reproduces it from the sample time it took effect at (`marks`).
"""
from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from .series import ImuSeries

# reasons a swing ends
DECAYED = "decayed"          # amplitude fell below the end threshold
ENTER = "enter"              # the operator pressed Enter (mark_end)
SWING_SECONDS = "swing_seconds"  # the swing reached swing_seconds
TIME_GAP = "time gap"        # the samples stop for more than max_gap_s (or time steps back)
STOPPED = "stopped"          # the stream ended (stop, Ctrl-C, --seconds, device gone, end of file)

# detector states
WARMING = "warming up"       # filling the first window (noise floor not known yet)
QUIET = "quiet"              # waiting for a push
PUSH = "push"                # push detected, waiting for the transient to pass
SWINGING = "swinging"
SETTLING = "settling"        # a swing ended; waiting for the amplitude to fall to re-arm


@dataclass(frozen=True)
class DetectorOptions:
    """Swing detection thresholds (see the module docstring for how each is used).

    window_s : length of the RMS window of A(t) [s]
    noise_floor_min : lowest noise floor A_0 taken [rad/s]
    start_factor : push when A > start_factor * A_0 ...
    start_min : ... and A > start_min [rad/s]
    already_swinging_min : first full window at or above this: swinging from the first sample [rad/s]
    rise_tol : the push transient is over when A grew by less than this fraction over settle_s [-]
    settle_s : interval of the rise test [s]
    push_timeout_s : the swing starts anyway this long after the push was detected [s]
    end_fraction : the swing has decayed below this fraction of its peak A [-] ...
    end_factor : ... or below end_factor * A_0 [-]
    rearm_factor : after an end, a new push is looked for once A < rearm_factor * A_0 [-]
    min_swing_s : shorter swings are discarded [s]
    swing_seconds : a swing ends after this long [s]; None: no limit
    max_gap_s : a longer step between samples ends the swing and restarts detection [s]
    """

    window_s: float = 2.0
    noise_floor_min: float = 5e-4
    start_factor: float = 5.0
    start_min: float = 2e-3
    already_swinging_min: float = 5e-3
    rise_tol: float = 0.10
    settle_s: float = 1.0
    push_timeout_s: float = 8.0
    end_fraction: float = 0.25
    end_factor: float = 2.0
    rearm_factor: float = 3.0
    min_swing_s: float = 10.0
    swing_seconds: float | None = None
    max_gap_s: float = 1.0

    def __post_init__(self) -> None:
        for name in ("window_s", "noise_floor_min", "start_factor", "start_min", "settle_s",
                     "push_timeout_s", "end_factor", "rearm_factor", "max_gap_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"DetectorOptions: {name} must be > 0, found {getattr(self, name)}")
        if not 0 < self.end_fraction < 1:
            raise ValueError(f"DetectorOptions: end_fraction must be in (0, 1), found {self.end_fraction}")
        if self.swing_seconds is not None and not self.swing_seconds > 0:
            raise ValueError(f"DetectorOptions: swing_seconds must be > 0 s, found {self.swing_seconds}")


@dataclass(frozen=True)
class Swing:
    """One detected swing: samples with t_start <= t <= t_end [s] belong to it."""

    t_start: float
    t_end: float
    reason: str

    @property
    def duration(self) -> float:
        """t_end - t_start [s]."""
        return self.t_end - self.t_start


@dataclass(frozen=True)
class SwingEvent:
    """What the detector saw at sample time t [s].

    kind : "push" (push detected), "started", "ended" (a swing kept), "discarded" (too short)
    amplitude : A(t) [rad/s]
    swing : the swing, for "ended" and "discarded"
    reason : why it started ("push", "already swinging") or ended (DECAYED, ENTER, ...)
    """

    kind: str
    t: float
    amplitude: float
    reason: str = ""
    swing: Swing | None = None


class SwingDetector:
    """Finds free swings in samples fed as they arrive; `feed` returns the events they cause.

    options : thresholds (DetectorOptions)
    marks : sample times [s] at which an Enter press took effect in an earlier run (for replays):
        mark_end() is applied at the first sample with t >= mark
    """

    def __init__(self, options: DetectorOptions | None = None, marks: Iterable[float] = ()) -> None:
        self.options = options or DetectorOptions()
        self._marks = deque(sorted(float(m) for m in marks))
        self._window: deque[tuple[float, float]] = deque()   # (t, p^2 + q^2 + r^2)
        self._sumsq = 0.0
        self._history: deque[tuple[float, float]] = deque()  # (t, A) of the last settle_s
        self._t_first: float | None = None
        self._t_last: float | None = None
        self.floor: float | None = None      # A_0 [rad/s]
        self.amplitude = math.nan            # A at the last sample [rad/s]
        self.state = WARMING
        self._t_start: float | None = None
        self._t_push: float | None = None
        self._peak = 0.0
        self._mark = False
        self.applied_marks: list[float] = []  # sample times at which mark_end took effect [s]

    # -- inputs ---------------------------------------------------------------------------------

    def mark_end(self) -> None:
        """The operator says the swing is over: it ends at the next sample fed (if one is running)."""
        self._mark = True

    def feed(self, t: float, rates: Sequence[float]) -> list[SwingEvent]:
        """Events caused by one sample: t [s], rates (p, q, r) [rad/s] in F_M (NaN: absent)."""
        t = float(t)
        events: list[SwingEvent] = []
        if self._t_last is not None and (t - self._t_last > self.options.max_gap_s or t < self._t_last):
            events += self._restart()
        sq = 0.0
        for w in rates[:3]:
            w = float(w)
            if math.isfinite(w):
                sq += w * w
        if self._t_first is None:
            self._t_first = t
        self._t_last = t
        self._window.append((t, sq))
        self._sumsq += sq
        o = self.options
        while self._window and self._window[0][0] <= t - o.window_s:
            self._sumsq -= self._window.popleft()[1]
        a = math.sqrt(max(self._sumsq, 0.0) / len(self._window))
        self.amplitude = a
        self._history.append((t, a))
        while len(self._history) > 1 and self._history[1][0] <= t - o.settle_s:
            self._history.popleft()

        mark = self._mark
        if self._marks and t >= self._marks[0]:
            self._marks.popleft()
            mark = True
        self._mark = False
        if mark and self.state == SWINGING:
            self.applied_marks.append(t)
            events.append(self._end(t, ENTER))
            return events

        if self.state == WARMING:
            if t - self._t_first >= o.window_s - 1e-9:
                if a >= o.already_swinging_min:
                    self.floor = o.noise_floor_min
                    self._begin(self._t_first, "already swinging", events)
                    self._peak = a
                else:
                    self.floor = max(a, o.noise_floor_min)
                    self.state = QUIET
            return events
        if self.state == QUIET:
            if a > max(o.start_factor * self.floor, o.start_min):
                self.state = PUSH
                self._t_push = t
                events.append(SwingEvent("push", t, a, "push"))
            return events
        if self.state == PUSH:
            t_ref, a_ref = self._history[0]
            settled = t - t_ref >= o.settle_s - 1e-9 and a <= (1 + o.rise_tol) * a_ref
            if settled or t - self._t_push >= o.push_timeout_s:
                self._begin(t, "push", events)
            return events
        if self.state == SWINGING:
            self._peak = max(self._peak, a)
            if o.swing_seconds is not None and t - self._t_start >= o.swing_seconds - 1e-9:
                events.append(self._end(t, SWING_SECONDS))
            elif a < max(o.end_fraction * self._peak, o.end_factor * self.floor):
                events.append(self._end(t, DECAYED))
            return events
        if self.state == SETTLING:
            if a < o.rearm_factor * self.floor:
                self.state = QUIET
        return events

    def finish(self) -> list[SwingEvent]:
        """The stream has ended: a swing still running ends at the last sample (reason STOPPED)."""
        if self.state == SWINGING and self._t_last is not None:
            return [self._end(self._t_last, STOPPED)]
        return []

    # -- state ----------------------------------------------------------------------------------

    @property
    def t_last(self) -> float | None:
        """Time of the last sample fed [s]; None before the first."""
        return self._t_last

    @property
    def swing_start(self) -> float | None:
        """Start time of the swing running now [s]; None if none is."""
        return self._t_start if self.state == SWINGING else None

    def _restart(self) -> list[SwingEvent]:
        """A gap in time: a running swing ends at the last sample before it; detection starts over."""
        events = [self._end(self._t_last, TIME_GAP)] if self.state == SWINGING else []
        self._window.clear()
        self._sumsq = 0.0
        self._history.clear()
        self._t_first = None
        self._t_push = None
        self.state = WARMING
        return events

    def _begin(self, t: float, reason: str, events: list[SwingEvent]) -> None:
        self.state = SWINGING
        self._t_start = t
        self._peak = self.amplitude
        events.append(SwingEvent("started", t, self.amplitude, reason))

    def _end(self, t: float, reason: str) -> SwingEvent:
        swing = Swing(self._t_start, t, reason)
        self.state = SETTLING
        self._t_start = None
        kind = "ended" if swing.duration >= self.options.min_swing_s - 1e-9 else "discarded"
        return SwingEvent(kind, t, self.amplitude, reason, swing)


def detect_swings(series: ImuSeries, options: DetectorOptions | None = None,
                  marks: Iterable[float] = ()) -> list[Swing]:
    """The swings (kept, not discarded) in a series: the same as feeding a SwingDetector each sample.

    series : samples; only t [s] and p, q, r [rad/s] are used
    marks : sample times [s] of Enter presses (see SwingDetector)
    """
    det = SwingDetector(options, marks)
    out: list[Swing] = []
    rates = np.asarray(series.y[:, :3], dtype=float)
    for t, w in zip(series.t.tolist(), rates.tolist()):
        out += [e.swing for e in det.feed(t, w) if e.kind == "ended"]
    out += [e.swing for e in det.finish() if e.kind == "ended"]
    return out


def time_breaks(t: np.ndarray, max_gap_s: float | None = None) -> np.ndarray:
    """Indices i of the samples that follow a break: a step longer than max_gap_s (default
    DetectorOptions.max_gap_s) [s], or back in time. No swing spans one (SwingDetector)."""
    gap = DetectorOptions().max_gap_s if max_gap_s is None else max_gap_s
    dt = np.diff(np.asarray(t, dtype=float))
    return np.flatnonzero((dt > gap) | (dt < 0)) + 1
