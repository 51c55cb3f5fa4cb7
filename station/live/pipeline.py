"""The live pipeline: every sample to the recording, the swing detector and Rerun; a fit per swing.

    Reader thread (drivers)            main thread (Pipeline.process, .tick)        fit worker (1 thread)
    read() -> decoder.feed -> queue -> RecordingWriter.write  (every sample)
                                       SwingDetector.feed      -> swing ended -> fit(series, rig)
                                       Viz.log_samples (batches)                  |
                                       status line              <-----------------'
                                       result line, .fits.json, Viz.log_fit

Every sample the decoder yields is written to the recording first, then fed to the detector, in
arrival order, in one thread; a swing's fit is given exactly those samples' floats (the recording
stores them as JSON, which reads back to the same floats), so a replay gives the same fits, bit for bit.
"""
from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Iterable, Mapping
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import IO, Any

import numpy as np

from drivers.sample import ImuSample

from ..errors import StationError
from ..io.recording import RecordingWriter
from ..io.results import fit_to_json, swing_entry, write_fits
from ..rig import Rig
from ..series import ImuSeries
from ..swings import Swing, SwingDetector, SwingEvent
from .status import StatusLine, result_line

VIZ_INTERVAL = 0.01
"""[s] samples go to Rerun at most this often, as soon as they come when the last batch is older
(10 ms: a frame of the viewer; the latency stays under it plus the processing time)."""
RECENT_S = 10.0  # [s] of samples kept before a swing start (an "already swinging" start is in the past)

class Pipeline:
    """Recording, swing detection, fitting and display of a stream of samples (one thread drives it).

    rig : the rig the samples were recorded on
    writer : the recording to write every sample to; None for a replay
    detector : the swing detector
    viz : a station.viz.Viz (mode "off" for none)
    fits_out : where to write the .fits.json; None: nowhere
    model : estimator model variant (default: station.estimation.default_model of the rig)
    """

    def __init__(self, rig: Rig, writer: RecordingWriter | None, detector: SwingDetector, viz,
                 fits_out: Path | None, status: StatusLine, results: IO[str] | None,
                 model: str | None = None, latency_log: list[float] | None = None,
                 diagnose: bool = False) -> None:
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
        self.samples = 0
        self.rejected = 0
        self.t_first: float | None = None
        self.entries: list[dict[str, Any]] = []
        self._recent: deque[tuple[float, float, tuple]] = deque()
        self._swing: list[tuple[float, float, tuple]] | None = None
        self._swing_index = 0
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="fit")
        self._fits: list[tuple[int, Swing, int, Future]] = []   # index, swing, samples, fit
        self._viz_t: list[float] = []
        self._viz_y: list[tuple] = []
        self._viz_arrivals: list[tuple[float, int]] = []
        self._viz_last = -math.inf
        self._wall_start = time.monotonic()
        self._rate_marks: deque[tuple[float, int]] = deque()
        self._header_printed = False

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
                self.writer.write(s.t, s.t_acq, values, s.seq)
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
        if self.samples > n0:
            if arrived is not None:
                self._viz_arrivals.append((arrived, self.samples - n0))
        return ok

    def _on_event(self, event: SwingEvent) -> None:
        self.viz.log_swing_state(event.t, f"{event.kind} ({event.reason})", event.amplitude)
        if event.kind == "started":
            t0 = event.t
            self._swing = [r for r in self._recent if r[0] >= t0]
            return
        if event.kind not in ("ended", "discarded") or event.swing is None:
            return
        swing = event.swing
        rows = [r for r in (self._swing or []) if swing.t_start <= r[0] <= swing.t_end]
        self._swing = None
        k = self._swing_index
        self._swing_index += 1
        if event.kind == "discarded":
            self._add_entry(swing_entry(k, swing.t_start, swing.t_end, swing.reason, len(rows),
                                        status="discarded"))
            return
        series = ImuSeries(np.array([r[0] for r in rows], dtype=float),
                           np.array([r[2] for r in rows], dtype=float).reshape(len(rows), 6),
                           np.array([r[1] for r in rows], dtype=float), {"swing": k})
        self.viz.log_swing_state(swing.t_end, f"fitting swing {k}")
        self._fits.append((k, swing, len(rows), self._pool.submit(self._fit, series)))

    def _fit(self, series: ImuSeries):
        """The swing's fit; with `diagnose`, the diagnosis's final fit and the diagnosis."""
        if self.diagnose:
            from ..diagnosis.engine import diagnose
            d = diagnose(series, self.rig, self.model)
            return d.fit, d
        from ..estimation import fit
        return fit(series, self.rig, model=self.model), None

    def _add_entry(self, entry: dict[str, Any]) -> None:
        self.entries.append(entry)
        self.entries.sort(key=lambda e: e["swing"])
        if self.fits_out is not None:
            write_fits(self.fits_out, self.entries)
        if self.results is not None:
            self.status.clear()
            self.results.write(result_line(entry) + "\n")
            self.results.flush()

    # -- housekeeping ----------------------------------------------------------------------------

    def tick(self, now: float | None = None, force_viz: bool = False) -> None:
        """Send due samples to Rerun, collect finished fits, fsync the recording when a second is up."""
        now = time.monotonic() if now is None else now
        if self._viz_t and (force_viz or now >= self._viz_last + VIZ_INTERVAL):
            self.flush_viz(now)
        self.collect_fits()
        if self.writer is not None:
            self.writer.flush_if_due()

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
        if self.latency_log is not None:
            logged = time.monotonic()
            for arrived, n in self._viz_arrivals:
                self.latency_log.extend([logged - arrived] * n)
        self._viz_arrivals = []

    def collect_fits(self, wait: bool = False) -> None:
        """Handle the fits that are done (all of them, in swing order, if wait)."""
        while self._fits:
            k, swing, n, future = self._fits[0]
            if not future.done():
                if not wait:
                    return
                self.status.message(f"waiting for the fit of swing {k} "
                                    f"({swing.t_start:.1f} - {swing.t_end:.1f} s) ...")
            self._fits.pop(0)
            try:
                result, diagnosis = future.result()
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
            self.viz.log_fit(result, self.rig, swing_index=k)
            entry = swing_entry(k, swing.t_start, swing.t_end, swing.reason, n, status="fitted",
                                fit=fit_to_json(result, self.rig))
            if diagnosis is not None:
                from ..diagnosis.report import diagnosis_to_json
                self.viz.log_diagnosis(diagnosis, self.rig, swing_index=k)
                entry["diagnosis"] = diagnosis_to_json(diagnosis, entry["fit"])
                entry["diagnosis"].pop("fit")   # the entry's own fit is the diagnosis's final fit
            self._add_entry(entry)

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
        return (f"samples {self.samples}  rate {rate:.1f}/s  bad {counts.get('bad', 0)} "
                f"lost {counts.get('lost', 0)}  elapsed {now - self._wall_start:.1f} s  swing: {state}")

    def finish(self) -> None:
        """End a running swing (STOPPED), then wait for every fit and handle it."""
        for event in self.detector.finish():
            self._on_event(event)
        self.flush_viz()
        self.collect_fits(wait=True)
        self._pool.shutdown(wait=True)


def samples_to_series(samples: Iterable[ImuSample], meta: dict | None = None) -> ImuSeries:
    """Decoded samples as an ImuSeries (t, y, t_acq), in the order given."""
    samples = list(samples)
    t = np.array([s.t for s in samples], dtype=float)
    t_acq = np.array([s.t_acq for s in samples], dtype=float)
    y = np.array([s.values for s in samples], dtype=float).reshape(len(samples), 6)
    return ImuSeries(t, y, t_acq, dict(meta or {}))


def _counts(stats, rejected: int) -> dict[str, int]:
    return {"bad": stats.bad_checksum + stats.malformed + rejected, "lost": stats.lost,
            "duplicates": stats.duplicates}
