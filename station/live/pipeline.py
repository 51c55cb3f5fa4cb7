"""The live pipeline: every sample to the recording, the swing detector and Rerun; a fit per swing.

    Reader thread (drivers)            main thread (Pipeline.process, .tick)        fit process (live.fitter)
    read() -> decoder.feed -> queue -> RecordingWriter.write  (every sample)
                                       SwingDetector.feed      -> swing ended -> fit(series, rig)
                                       Viz.log_samples (batches)                  |
                                       status line              <-----------------'
                                       result line, .fits.json, Viz.log_fit

Every sample the decoder yields is written to the recording first, then fed to the detector, in
arrival order, in one thread; a swing's fit is given exactly those samples' floats (the recording
stores them as JSON, which reads back to the same floats), so a replay gives the same fits, bit for bit.

Bounds (the pipeline's memory does not grow with the session):
    a swing is at most MAX_SWING_S long and holds at most MAX_SWING_SAMPLES samples: there it is
        closed (reason "max_length") and fitted, and detection starts afresh at the next sample (a
        swing still going is then "already swinging": the next part starts at once);
    the samples of a swing are kept as float64 columns (64 bytes a sample), the last RECENT_S s as rows;
    `max_waiting` fits at most wait for the fit process (live: MAX_WAITING_FITS); a swing ending
        when that many wait is listed "failed" (not fitted: the fitter was behind) with the
        `station fit` command that fits it later.
Stopping: `finish` waits for the fits; once `stop_event` is set, while they use STOP_GRACE more of
CPU time at most (STOP_WALL_LIMIT of wall time on a busy machine), then it abandons what is still
running (the fit process is killed) and lists those swings "failed" ("abandoned ..."), so a signal
ends a session in about STOP_GRACE whatever runs.

The swing coach (station.diagnosis.coach; `coach` given): while a swing runs, `tick` sends its
samples so far to the coach's own process every COACH_INTERVAL of sample time (the first once the
swing is COACH_FIRST_S long); a request due while the previous one still runs is dropped, so the coach
never queues up and never runs in the sample path. Its latest answer goes into the status line and
to Rerun (Viz.log_coach); `finish` waits for a request still running (a stop abandons it).
"""
from __future__ import annotations

import math
import threading
import time
from array import array
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from concurrent.futures import Future
from concurrent.futures import TimeoutError as FutureTimeout
from pathlib import Path
from typing import IO, Any

import numpy as np

from drivers.sample import ImuSample

from ..errors import RecordingError, StationError, StorageError
from ..io.recording import RecordingWriter
from ..io.results import fit_to_json, swing_entry, write_fits
from ..rig import Rig
from ..series import ImuSeries
from ..swings import Swing, SwingDetector, SwingEvent
from .fitter import FitAbandoned
from .status import StatusLine, counts_text, result_line, time_counts

VIZ_INTERVAL = 0.01
"""[s] samples go to Rerun at most this often, as soon as they come when the last batch is older
(10 ms: a frame of the viewer; the latency stays under it plus the processing time)."""
RECENT_S = 10.0  # [s] of samples kept before a swing start (an "already swinging" start is in the past)
MAX_SWING_S = 120.0
"""[s] the longest swing: a swing still running this long after its start is closed and fitted."""
MAX_SWING_SAMPLES = 30_000
"""the most samples in a swing (30 s at 1 kHz; a fit needs ~17 kB a sample, ~0.5 GB at this size)."""
MAX_LENGTH = "max_length"   # the end reason of a swing closed at MAX_SWING_S or MAX_SWING_SAMPLES
MAX_WAITING_FITS = 4
LATENCY_KEPT = 200_000  # read-to-viewer delays kept while fits run (Pipeline.latency_fitting): 1.6 MB
"""live: swings at most that wait for the fit process (each up to MAX_SWING_SAMPLES samples)."""
STOP_GRACE = 1.2
"""[s] of the fit process's CPU time that fits may still use once a stop is requested (Ctrl-C,
SIGTERM, SIGHUP): on an idle machine that is the wall time, and which fits finish does not depend on
how busy the machine is ..."""
STOP_WALL_LIMIT = 1.8
"""[s] ... but a busy machine does not hold the stop up longer than this (the goal: exit within 2 s
of a signal; with 4 s here the exit took up to 3.05 s with both cores busy)."""
WAIT_POLL = 0.05  # [s] how often a wait for fits checks for a stop request
COACH_INTERVAL = 5.0
"""[s] of sample time between the swing coach's requests (a request still running drops the next)."""
COACH_FIRST_S = 10.0
"""[s] the swing's length at its first coach request (a fit needs several periods; the yaw's is 7 s)."""


class _SwingSamples:
    """The samples of the running swing as float64 columns (t, t_acq, six values): 64 bytes each."""

    def __init__(self) -> None:
        self.t = array("d")
        self.t_acq = array("d")
        self.y = array("d")

    def append(self, row: tuple[float, float, tuple]) -> None:
        self.t.append(row[0])
        self.t_acq.append(row[1])
        self.y.extend(row[2])

    def __len__(self) -> int:
        return len(self.t)

    def series(self, t_start: float, t_end: float, meta: dict) -> ImuSeries:
        """The samples with t_start <= t <= t_end [s] as an ImuSeries (copies: the buffer may go)."""
        t = np.frombuffer(self.t, dtype=float)
        keep = (t >= t_start) & (t <= t_end)
        return ImuSeries(t[keep].copy(), np.frombuffer(self.y, dtype=float).reshape(t.size, 6)[keep].copy(),
                         np.frombuffer(self.t_acq, dtype=float)[keep].copy(), meta)


class Pipeline:
    """Recording, swing detection, fitting and display of a stream of samples (one thread drives it).

    rig : the rig the samples were recorded on
    writer : the recording to write every sample to; None for a replay
    detector : the swing detector
    viz : a station.viz.Viz (mode "off" for none)
    fits_out : where to write the .fits.json; None: nowhere
    model : estimator model variant (default: station.estimation.default_model of the rig)
    fitter : what runs the fits (submit(series, rig, model, diagnose) -> Future, prestart(),
        abandon()); default the process's station.live.fitter.FitWorker
    max_waiting : most fits waiting for the fitter (None: no limit; a replay waits for every fit)
    stop_event : once set, `finish` gives running fits STOP_GRACE [s] of CPU time more, then abandons them
    marks : sample times [s] of Enter presses the detector was given (kept for a fresh detector)
    source : the recording, for the `station fit` command a skipped or abandoned swing's entry names
    coach : what runs the swing coach (submit_coach(series, rig, model, target) -> Future, abandon());
        None: no coach (see the module docstring);  coach_target : its target relative sigma [%]
        (default station.diagnosis.coach.TARGET_SIGMA)
    """

    def __init__(self, rig: Rig, writer: RecordingWriter | None, detector: SwingDetector, viz,
                 fits_out: Path | None, status: StatusLine, results: IO[str] | None,
                 model: str | None = None, latency_log: list[float] | None = None,
                 diagnose: bool = False, *, fitter=None, max_waiting: int | None = None,
                 stop_event: threading.Event | None = None, marks: Iterable[float] = (),
                 source: str | Path | None = None, coach=None, coach_target: float | None = None) -> None:
        self.rig = rig
        self.writer = writer
        self.detector = detector
        self.viz = viz
        self.fits_out = fits_out
        self.status = status
        self.results = results
        from ..estimation import default_model
        self.model = model or default_model(rig)
        self.diagnose = diagnose
        self.latency_log = latency_log
        self.latency_fitting: deque[float] = deque(maxlen=LATENCY_KEPT)
        """The read-to-viewer delays [s] of the last LATENCY_KEPT samples logged while a fit ran or
        waited (also in latency_log when that is given)."""
        self.result_delays: list[float] = []
        """Per fitted or failed swing, the wall time [s] from its end being detected (the fit
        submitted as the sample that ended it was taken) to its result line."""
        self._submitted: dict[int, float] = {}
        self.wake: Callable[[], None] | None = None
        """Called (from another thread) when a fit is done, so that the driver's loop, which may be
        waiting for samples, collects it at once (`tick`) instead of after its wait."""
        self.samples = 0
        self.rejected = 0
        self.t_first: float | None = None
        self.entries: list[dict[str, Any]] = []
        self._recent: deque[tuple[float, float, tuple]] = deque()
        self._swing: _SwingSamples | None = None
        self._swing_start: float | None = None
        self._swing_index = 0
        if fitter is None:
            from .fitter import shared_worker
            fitter = shared_worker()
        self.fitter = fitter
        self.max_waiting = max_waiting
        self.stop_event = stop_event
        self._marks = sorted(float(m) for m in marks)
        self.source = str(source if source is not None else (writer.path if writer is not None else "REC"))
        self.storage_error: StorageError | None = None
        self._fits_write_failed = False
        self._fits: list[tuple[int, Swing, int, Future]] = []   # index, swing, samples, fit
        self._viz_t: list[float] = []
        self._viz_y: list[tuple] = []
        self._viz_arrivals: list[tuple[float, int]] = []
        self._viz_last = -math.inf
        self._wall_start = time.monotonic()
        self._rate_marks: deque[tuple[float, int]] = deque()
        self._header_printed = False
        self.coach = coach
        if coach_target is None:
            from ..diagnosis.coach import TARGET_SIGMA
            coach_target = TARGET_SIGMA
        self.coach_target = float(coach_target)
        self.coaching = None          # the coach's latest answer (a Coaching) for swing _coached
        self._coached = -1
        self._coach_future: tuple[int, Future] | None = None
        self._coach_next: float | None = None   # sample time [s] of the next coach request

    # -- samples ---------------------------------------------------------------------------------

    def process(self, samples: Iterable[ImuSample], arrived: float | None = None,
                t_limit: float | None = None) -> bool:
        """Take samples in arrival order; False (and the rest not taken) once t_limit [s] is passed.

        arrived : wall time (time.monotonic) the samples were read [s], for the latency figures
        t_limit : samples later than t_first + t_limit are not taken
        """
        n0 = self.samples
        ok = True
        for s in samples:
            values = s.values
            if any(math.isinf(v) for v in values) or not (math.isfinite(s.t) and math.isfinite(s.t_acq)):
                self.rejected += 1   # a recording holds finite values or NaN (absent) only
                continue
            if self.t_first is None:
                self.t_first = s.t
            if t_limit is not None and s.t - self.t_first > t_limit:
                ok = False
                break
            if self.writer is not None:
                if self.storage_error is None:
                    try:
                        self.writer.write(s.t, s.t_acq, values, s.seq)
                    except StorageError as e:
                        self.storage_error = e   # this sample and later ones are taken, not stored
                else:
                    self.writer.count_unwritten()
            self.samples += 1
            row = (s.t, s.t_acq, values)
            self._recent.append(row)
            while self._recent[0][0] < s.t - RECENT_S:
                self._recent.popleft()
            if self._swing is not None:
                self._swing.append(row)
            self._viz_t.append(s.t)
            self._viz_y.append(values)
            for event in self.detector.feed(s.t, values):
                self._on_event(event)
            if self._swing is not None and self._swing_start is not None and (
                    s.t - self._swing_start >= MAX_SWING_S - 1e-9 or len(self._swing) >= MAX_SWING_SAMPLES):
                self._cut(s.t)
        if self.samples > n0:
            if arrived is not None:
                self._viz_arrivals.append((arrived, self.samples - n0))
        return ok

    def _on_event(self, event: SwingEvent) -> None:
        self.viz.log_swing_state(event.t, f"{event.kind} ({event.reason})", event.amplitude)
        if event.kind == "started":
            t0 = event.t
            self._swing = _SwingSamples()
            self._swing_start = t0
            self._coach_next = t0 + COACH_FIRST_S
            for r in self._recent:
                if r[0] >= t0:
                    self._swing.append(r)
            return
        if event.kind not in ("ended", "discarded") or event.swing is None:
            return
        self._end_swing(event.swing, event.kind == "discarded")

    def _cut(self, t: float) -> None:
        """Close the running swing at sample time t [s] (MAX_LENGTH) and detect afresh from the next
        sample on: a swing still going then restarts at once ("already swinging")."""
        self._end_swing(Swing(self._swing_start, t, MAX_LENGTH), False)
        self.viz.log_swing_state(t, f"ended ({MAX_LENGTH})", self.detector.amplitude)
        self.detector = SwingDetector(self.detector.options, [m for m in self._marks if m > t])

    def _end_swing(self, swing: Swing, discarded: bool) -> None:
        buf = self._swing if self._swing is not None else _SwingSamples()
        self._swing = self._swing_start = self._coach_next = None
        k = self._swing_index
        self._swing_index += 1
        series = buf.series(swing.t_start, swing.t_end, {"swing": k})
        n = len(series)
        del buf
        if discarded:
            self._add_entry(swing_entry(k, swing.t_start, swing.t_end, swing.reason, n, status="discarded"))
            return
        waiting = sum(1 for *_, f in self._fits if not f.running() and not f.done())
        if self.max_waiting is not None and waiting >= self.max_waiting:
            self._add_entry(swing_entry(
                k, swing.t_start, swing.t_end, swing.reason, n, status="failed",
                error=f"not fitted: {waiting} swings were waiting for the fitter; {self._later(swing)}"))
            return
        self.viz.log_swing_state(swing.t_end, f"fitting swing {k}")
        self._submitted[k] = time.monotonic()
        future = self.fitter.submit(series, self.rig, self.model, self.diagnose)
        if self.wake is not None:
            future.add_done_callback(lambda _f: self.wake())
        self._fits.append((k, swing, n, future))

    def _later(self, swing: Swing) -> str:
        return f"fit it with `station fit {self.source} --from {swing.t_start:.3f} --to {swing.t_end:.3f}`"

    def _add_entry(self, entry: dict[str, Any]) -> None:
        """Print the swing's result line, then write every entry to the fits file (atomically, with
        an fsync that may take a while: after the line)."""
        self.entries.append(entry)
        self.entries.sort(key=lambda e: e["swing"])
        if self.results is not None:
            self.status.clear()
            self.results.write(result_line(entry) + "\n")
            self.results.flush()
        if entry["swing"] in self._submitted:
            self.result_delays.append(time.monotonic() - self._submitted.pop(entry["swing"]))
        if self.fits_out is not None:
            try:
                write_fits(self.fits_out, self.entries)
            except RecordingError as e:   # a full disk: the results are still printed
                if not self._fits_write_failed:
                    self._fits_write_failed = True
                    self.status.message(f"warning: {e}; the results are printed only")

    # -- housekeeping ----------------------------------------------------------------------------

    def tick(self, now: float | None = None, force_viz: bool = False) -> None:
        """Send due samples to Rerun, collect finished fits, fsync the recording when a second is up."""
        now = time.monotonic() if now is None else now
        if self._viz_t and (force_viz or now >= self._viz_last + VIZ_INTERVAL):
            self.flush_viz(now)
        self.collect_fits()
        if self.coach is not None:
            self._coach_tick()
        if self.writer is not None and self.storage_error is None:
            try:
                self.writer.flush_if_due()
            except StorageError as e:
                self.storage_error = e

    def _coach_tick(self) -> None:
        """Take the coach's answer when it came; send the running swing's samples when a request is due
        and the coach is free (else the request is dropped)."""
        if self._coach_future is not None and self._coach_future[1].done():
            k, future = self._coach_future
            self._coach_future = None
            try:
                coaching = future.result()
            except Exception:  # noqa: BLE001 - too little data yet, a diverging short fit: no advice
                coaching = None
            if coaching is not None:
                if k >= self._coached:
                    self.coaching, self._coached = coaching, k
                self.viz.log_coach(coaching)
        buf, t0 = self._swing, self._swing_start
        if buf is None or t0 is None or self._coach_next is None or not len(buf) or buf.t[-1] < self._coach_next:
            return
        t_last = buf.t[-1]
        self._coach_next = t_last + COACH_INTERVAL
        if self._coach_future is not None:
            return   # the coach is behind: this request is dropped
        series = buf.series(t0, t_last, {"swing": self._swing_index})
        self._coach_future = (self._swing_index,
                              self.coach.submit_coach(series, self.rig, self.model, self.coach_target))

    def viz_wait(self, now: float) -> float:
        """How long the driver may sleep before samples are due in Rerun [s] (inf: none waiting)."""
        return max(0.0, self._viz_last + VIZ_INTERVAL - now) if self._viz_t else math.inf

    def flush_viz(self, now: float | None = None) -> None:
        """Send the samples taken since the last batch to Rerun."""
        self._viz_last = time.monotonic() if now is None else now
        if not self._viz_t:
            return
        t = np.array(self._viz_t, dtype=float)
        y = np.array(self._viz_y, dtype=float).reshape(t.size, 6)
        self._viz_t, self._viz_y = [], []
        self.viz.log_samples(t, y)
        logged = time.monotonic()
        fitting = any(not f.done() for *_, f in self._fits)
        for arrived, n in self._viz_arrivals:
            if self.latency_log is not None:
                self.latency_log.extend([logged - arrived] * n)
            if fitting:
                self.latency_fitting.extend([logged - arrived] * n)
        self._viz_arrivals = []

    def collect_fits(self, wait: bool = False) -> None:
        """Handle the fits that are done (all of them, in swing order, if wait; see `finish` for a
        stop requested meanwhile)."""
        stop_began: tuple[float, float | None] | None = None   # (wall time, fit process CPU time) [s]
        while self._fits:
            k, swing, n, future = self._fits[0]
            if not future.done():
                if not wait:
                    return
                self.status.message(f"waiting for the fit of swing {k} "
                                    f"({swing.t_start:.1f} - {swing.t_end:.1f} s) ...")
                while not future.done():
                    if self.stop_event is not None and self.stop_event.is_set():
                        stop_began = stop_began or (time.monotonic(), self._fit_cpu())
                        if self._grace_over(stop_began):
                            self._abandon()
                            break
                    try:
                        future.result(timeout=WAIT_POLL)
                    except FutureTimeout:
                        continue
                    except BaseException:  # noqa: BLE001 - handled below
                        break
            self._fits.pop(0)
            try:
                result, diagnosis = future.result()
            except FitAbandoned as e:
                self._add_entry(swing_entry(k, swing.t_start, swing.t_end, swing.reason, n,
                                            status="failed", error=f"{e}; {self._later(swing)}"))
                continue
            except StationError as e:
                self._add_entry(swing_entry(k, swing.t_start, swing.t_end, swing.reason, n,
                                            status="failed", error=str(e)))
                self.viz.log_text(f"swing {k}: fit failed: {e}", level="ERROR", t=swing.t_end)
                continue
            except Exception as e:  # noqa: BLE001 - one failed fit must not end the recording
                msg = f"{type(e).__name__}: {e}"
                self._add_entry(swing_entry(k, swing.t_start, swing.t_end, swing.reason, n,
                                            status="failed", error=msg))
                continue
            entry = swing_entry(k, swing.t_start, swing.t_end, swing.reason, n, status="fitted",
                                fit=fit_to_json(result, self.rig))
            if diagnosis is not None:
                from ..diagnosis.report import diagnosis_to_json
                entry["diagnosis"] = diagnosis_to_json(diagnosis, entry["fit"])
                entry["diagnosis"].pop("fit")   # the entry's own fit is the diagnosis's final fit
            self._add_entry(entry)   # the result line first: the viewer's share (~50 ms) comes after
            self.viz.log_fit(result, self.rig, swing_index=k)
            if diagnosis is not None:
                self.viz.log_diagnosis(diagnosis, self.rig, swing_index=k)

    def status_text(self, counts: Mapping[str, int], now: float) -> str:
        """samples, rate [1/s], bad/lost, elapsed [s], swing state."""
        self._rate_marks.append((now, self.samples))
        while len(self._rate_marks) > 2 and self._rate_marks[1][0] < now - 2.0:
            self._rate_marks.popleft()
        t0, n0 = self._rate_marks[0]
        rate = (self.samples - n0) / (now - t0) if now > t0 else 0.0
        det = self.detector
        state = det.state
        if det.swing_start is not None and det.t_last is not None:
            state += f" {det.t_last - det.swing_start:.1f} s"
        if math.isfinite(det.amplitude):
            state += f", amplitude {det.amplitude:.4f} rad/s"
        if self._fits:
            state += f", fitting swing {self._fits[0][0]}"
        coach = ""
        if self.coaching is not None and self._coached == self._swing_index and self._swing is not None:
            coach = "  " + self.coaching.text()
        return (f"samples {self.samples}  rate {rate:.1f}/s  {counts_text(counts)}  "
                f"elapsed {now - self._wall_start:.1f} s  swing: {state}{coach}")

    def _fit_cpu(self) -> float | None:
        cpu = getattr(self.fitter, "cpu_seconds", None)
        return cpu() if cpu is not None else None

    def _grace_over(self, began: tuple[float, float | None]) -> bool:
        """STOP_GRACE of fit CPU time (of wall time when that is unknown) or STOP_WALL_LIMIT of wall
        time since the stop began."""
        wall = time.monotonic() - began[0]
        cpu = self._fit_cpu()
        used = cpu - began[1] if cpu is not None and began[1] is not None else wall
        return used >= STOP_GRACE or wall >= STOP_WALL_LIMIT

    def _abandon(self) -> None:
        """Stop the fits still running or waiting (the stop's grace is over), and say so."""
        running = [(k, s) for k, s, _, f in self._fits if not f.done()]
        if running:
            which = ", ".join(f"swing {k} ({s.t_start:.1f} - {s.t_end:.1f} s)" for k, s in running)
            self.status.message(f"stopping: the fit of {which} is abandoned (stop requested); "
                                f"`station fit {self.source} --from T0 --to T1` fits it later")
        self.fitter.abandon()
        self._abandon_coach()

    def _abandon_coach(self) -> None:
        if self.coach is not None and self._coach_future is not None:
            self._coach_future = None
            self.coach.abandon()

    def _finish_coach(self) -> None:
        """Wait for a coach request still running and log its answer (a stop abandons it)."""
        if self.coach is None or self._coach_future is None:
            return
        future = self._coach_future[1]
        while not future.done():
            if self.stop_event is not None and self.stop_event.is_set():
                self._abandon_coach()
                return
            try:
                future.result(timeout=WAIT_POLL)
            except FutureTimeout:
                continue
            except BaseException:  # noqa: BLE001 - handled by _coach_tick
                break
        self._coach_tick()

    def finish(self) -> None:
        """End a running swing (STOPPED), then wait for every fit and handle it (once stop_event is
        set, STOP_GRACE [s] at most: then the fits still running are abandoned)."""
        if self.stop_event is not None and self.stop_event.is_set():
            self._abandon_coach()   # a stop: the fits' grace gets the CPU
        for event in self.detector.finish():
            self._on_event(event)
        self._swing = self._swing_start = self._coach_next = None
        self.flush_viz()
        self._finish_coach()
        self.collect_fits(wait=True)


def samples_to_series(samples: Iterable[ImuSample], meta: dict | None = None) -> ImuSeries:
    """Decoded samples as an ImuSeries (t, y, t_acq), in the order given."""
    samples = list(samples)
    t = np.array([s.t for s in samples], dtype=float)
    t_acq = np.array([s.t_acq for s in samples], dtype=float)
    y = np.array([s.values for s in samples], dtype=float).reshape(len(samples), 6)
    return ImuSeries(t, y, t_acq, dict(meta or {}))


def _counts(stats, rejected: int) -> dict[str, int]:
    return {"bad": stats.bad_checksum + stats.malformed + rejected, "lost": stats.lost,
            "duplicates": stats.duplicates, **time_counts(stats)}
