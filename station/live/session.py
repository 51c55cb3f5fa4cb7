"""Live sessions: `run_live` (port -> reader thread -> the pipeline of station.live.pipeline) and
`run_replay` (a recording through the same pipeline: the same swings and fits, bit for bit).

Stopping: `stop_event` (the CLI sets it on Ctrl-C, SIGTERM and SIGHUP), `seconds` of samples, the
port vanishing (summary.exit_code 3), or a storage fault (disk full, file-size limit: exit code 5).
In every case the samples received are written (or, after a storage fault, counted as not
written), the recording is closed (counts of bad, lost and duplicate samples in its metadata), a
swing still running is ended ("stopped") and fitted, and running fits are waited for; once a stop
is requested, for STOP_GRACE seconds at most (then they are abandoned, and the entries say so).

The swing coach (station.diagnosis.coach, in a process of its own: station.live.fitter.coach_worker)
runs in both unless `coach` is False; `target_sigma` [%] is its target relative sigma.
"""
from __future__ import annotations

import math
import queue
import sys
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import IO, Any

import numpy as np

from drivers.sample import ImuSample

from ..errors import DeviceError, RecordingError, StationError, StorageError
from ..io.recording import RecordingWriter, read_recording, refuse_recording
from ..io.results import enter_marks, fits_path, read_fits
from ..rig import Rig
from ..swings import DetectorOptions, SwingDetector
from .pipeline import MAX_SWING_S, MAX_WAITING_FITS, Pipeline, _counts
from .status import StatusLine

WALL_GRACE = 5.0       # [s] `seconds` also ends a run this long past it on the wall clock
SILENCE_TIMEOUT = 5.0  # [s] of wall time without a sample, once samples came: the device stopped sending
FIRST_TIMEOUT = 10.0   # [s] of wall time without any sample after opening: wrong port, baud or driver
QUEUE_WAIT = 0.05      # [s] longest the main loop sleeps on an empty queue
_WAKE = object()       # put on the queue when a fit is done (Pipeline.wake): no samples
EXIT_DEVICE_GONE = 3   # exit code when the device vanished
EXIT_STORAGE = StorageError.exit_code   # exit code when the disk filled or the file-size limit was reached

# why a run ended
STOP_REQUESTED = "stopped"       # stop_event (Ctrl-C, SIGTERM)
STOP_SECONDS = "seconds"         # `seconds` of samples recorded
STOP_DEVICE = "device gone"      # the port vanished
STOP_SILENT = "device silent"    # the port stayed open but no sample came for a while
STOP_END = "end of recording"    # replay reached the last sample
STOP_STORAGE = "storage full"    # the disk is full or the file-size limit reached


@dataclass
class LiveSummary:
    """What a live run or replay did.

    recording : the recording written (live) or read (replay)
    fits_path : the .fits.json written; None if none was
    samples : samples written (live) or replayed
    counts : bad, lost, duplicates (decoder counts; replay: from the recording)
    swings : the .fits.json entries, one per swing detected
    stop_reason : STOP_REQUESTED, STOP_SECONDS, STOP_DEVICE, STOP_SILENT, STOP_STORAGE or STOP_END
    error : one-line message when the device vanished or a storage fault ended the recording, else None
    storage_fault : the recording could not store every sample (disk full, file-size limit)
    viz_note : where the Rerun data went
    result_delays : per fitted (or failed) swing, the wall time [s] from its end being detected to
        its result line (live only)
    latency_fitting : the read-to-viewer delays [s] of the samples logged while a fit ran or waited
        (live only; the last station.live.pipeline.LATENCY_KEPT of them)
    """

    recording: Path | None
    fits_path: Path | None
    samples: int = 0
    counts: dict[str, int] = field(default_factory=dict)
    swings: list[dict[str, Any]] = field(default_factory=list)
    stop_reason: str = ""
    error: str | None = None
    viz_note: str = ""
    storage_fault: bool = False
    result_delays: list[float] = field(default_factory=list)
    latency_fitting: list[float] = field(default_factory=list)

    @property
    def exit_code(self) -> int:
        """0; EXIT_STORAGE (5) after a storage fault; EXIT_DEVICE_GONE (3) if the device vanished."""
        if self.storage_fault:
            return EXIT_STORAGE
        return EXIT_DEVICE_GONE if self.stop_reason in (STOP_DEVICE, STOP_SILENT) else 0


def _detector_options(options: DetectorOptions | None, swing_seconds: float | None) -> DetectorOptions:
    opts = options or DetectorOptions()
    if swing_seconds is not None and not float(swing_seconds) <= MAX_SWING_S:
        raise StationError(f"swing_seconds must be <= {MAX_SWING_S:g} s (the longest swing kept), "
                           f"found {swing_seconds}")
    return opts if swing_seconds is None else replace(opts, swing_seconds=float(swing_seconds))


def _check_target(target_sigma: float | None) -> None:
    if target_sigma is not None and not (math.isfinite(target_sigma) and target_sigma > 0):
        raise StationError(f"target_sigma must be > 0 %, found {target_sigma}")


def _coach(on: bool):
    """The swing coach's worker (its own process, started now), or None."""
    if not on:
        return None
    from .fitter import coach_worker
    worker = coach_worker()
    worker.prestart()
    return worker


class _Tolerant:
    """A text stream whose write failures (EIO once the terminal hung up, EPIPE) end its output
    instead of the session: what the session does matters more than what it prints."""

    def __init__(self, stream: IO[str]) -> None:
        self._stream = stream
        self.broken = False

    def write(self, text: str) -> int:
        if not self.broken:
            try:
                return self._stream.write(text)
            except (OSError, ValueError):
                self.broken = True
        return len(text)

    def flush(self) -> None:
        if not self.broken:
            try:
                self._stream.flush()
            except (OSError, ValueError):
                self.broken = True

    def isatty(self) -> bool:
        try:
            return bool(self._stream.isatty())
        except (OSError, ValueError, AttributeError):
            return False


def _streams(status, results):
    """The streams asked for; "stderr"/"stdout" (the defaults) are looked up now, not at import."""
    status, results = (sys.stderr if status == "stderr" else status, sys.stdout if results == "stdout" else results)
    return (None if status is None else _Tolerant(status), None if results is None else _Tolerant(results))


def _make_parent(path: Path) -> None:
    """Create the directory the recording goes in, or say in one line why it cannot be."""
    parent = path.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        blocker = next((p for p in (parent, *parent.parents) if p.exists() and not p.is_dir()), parent)
        raise RecordingError(f"{blocker}: is not a directory, so {path} cannot be created in it") from None
    except OSError as e:
        raise RecordingError(f"{parent}: cannot create the directory for the recording: {e.strerror}") from None


def _refuse_rerun_target(rerun_mode: str, rerun_target: str | None, recording: Path) -> None:
    if rerun_mode == "save" and rerun_target:
        refuse_recording(rerun_target, "--rerun save", [recording])


def _open_viz(rerun_mode: str, rerun_target: str | None, fallback: Path):
    from ..viz import open_sink
    return open_sink(rerun_mode, rerun_target, fallback_path=fallback)


# --------------------------------------------------------------------------- live


def run_live(port_or_url: str, rig: Rig, *, driver: str = "line", baud: int = 115200,
             out_path: str | Path, metadata: Mapping[str, str] | None = None,
             seconds: float | None = None, swing_seconds: float | None = None,
             rerun_mode: str = "off", rerun_target: str | None = None,
             status_stream: IO[str] | None | str = "stderr", result_stream: IO[str] | None | str = "stdout",
             stop_event: threading.Event | None = None, enter_events: queue.Queue | None = None,
             detector_options: DetectorOptions | None = None, model: str | None = None,
             latency_log: list[float] | None = None,
             on_ready: Callable[[], None] | None = None,
             silence_timeout: float = SILENCE_TIMEOUT, diagnose: bool = False,
             unique_name: bool = False, coach: bool = True, target_sigma: float | None = None) -> LiveSummary:
    """Record from a device, find swings, fit each as it ends; returns what happened.

    A device that sends nothing for silence_timeout [s] of wall time once samples came (or for
    FIRST_TIMEOUT after opening) ends the run like a vanished port: file finished, exit code 3.

    port_or_url : device path or pyserial URL (sim://beaver?speed=max)
    driver : "line" (station line protocol) or "mavlink" (asks for HIGHRES_IMU at 20 Hz on open)
    baud : line speed [bit/s]
    out_path : the .mcap to create (never overwritten); fits go to <out_path>.fits.json
    unique_name : if out_path exists (another recorder took the name), record to <stem>-1.mcap,
        <stem>-2.mcap, ... instead (summary.recording says which); else that is an error
    metadata : station.recording values (load_condition, pitch_attitude_deg, ...), strings
    seconds : stop after this many seconds of samples [s] (or that plus WALL_GRACE of wall time)
    swing_seconds : a swing ends after this long [s]
    rerun_mode, rerun_target : station.viz.open_sink's mode and target
    status_stream : where the live status line goes (default sys.stderr; None: nowhere);
        result_stream : where the result lines go (default sys.stdout)
    stop_event : set it to stop (Ctrl-C, SIGTERM); enter_events : a queue, one item per Enter press
    latency_log : if a list, gets the delay [s] from each sample's read to its Rerun log call
    on_ready : called once the port is open and the recording created (a device may start then)
    coach : run the swing coach;  target_sigma : its target relative sigma [%] (default
        station.diagnosis.coach.TARGET_SIGMA)
    Raises DeviceError if the port cannot be opened, RecordingError if the file cannot be created.
    A storage fault while recording ends the run (STOP_STORAGE): summary.error says what the file
    holds, summary.exit_code is EXIT_STORAGE.
    """
    from drivers.serial_port import PortError, Reader, make_decoder, open_port

    out_path = Path(out_path)
    opts = _detector_options(detector_options, swing_seconds)
    _check_target(target_sigma)
    stop_event = stop_event or threading.Event()
    meta = {"driver": driver, "port": port_or_url, "source": "station record", **(metadata or {})}
    decoder = make_decoder(driver, rig.filter_delay)
    send_first = b""
    if driver == "mavlink":
        from drivers.mavlink import request_interval_message
        send_first = request_interval_message(20.0)
    if out_path.exists() and not unique_name:
        raise RecordingError(f"{out_path}: already exists; recordings are never overwritten")
    _refuse_rerun_target(rerun_mode, rerun_target, out_path)
    _make_parent(out_path)
    try:
        port = open_port(port_or_url, baud)
    except PortError as e:
        raise DeviceError(str(e)) from e
    status_stream, result_stream = _streams(status_stream, result_stream)
    status = StatusLine(status_stream)
    try:
        writer = RecordingWriter(out_path, rig, meta, unique=unique_name)
        out_path = writer.path
        try:
            viz = _open_viz(rerun_mode, rerun_target, out_path.with_suffix(".rrd"))
        except BaseException:
            writer.close()
            out_path.unlink()   # it holds no sample yet
            raise
    except BaseException:
        port.close()
        raise
    fits_out = fits_path(out_path)
    status.message(f"recording {out_path} from {port_or_url} ({driver}); Rerun: {viz.note}")
    if enter_events is not None:
        status.message("press Enter to end a swing, Ctrl-C to stop")
    _warn_low_space(writer, status)
    pipe = Pipeline(rig, writer, SwingDetector(opts), viz, fits_out, status, result_stream,
                    model, latency_log, diagnose=diagnose, max_waiting=MAX_WAITING_FITS,
                    stop_event=stop_event, source=out_path, coach=_coach(coach), coach_target=target_sigma)
    pipe.fitter.prestart(pipe.rig, pipe.model)
    q: queue.Queue = queue.Queue()
    pipe.wake = lambda: q.put(_WAKE)   # a finished fit ends the loop's wait: its result line at once
    reader = Reader(port, decoder, on_batch=lambda arrived, samples: q.put((arrived, samples)),
                    send_first=send_first)
    summary = LiveSummary(out_path, None)
    wall0 = time.monotonic()
    last_data, last_count = wall0, 0
    try:
        reader.start()
        if on_ready is not None:
            on_ready()
        reason = ""
        while not reason:
            if stop_event.is_set():
                reason = STOP_REQUESTED
                break
            try:
                items = [q.get(timeout=min(QUEUE_WAIT, pipe.viz_wait(time.monotonic())))]
            except queue.Empty:
                items = []
            while True:
                try:
                    items.append(q.get_nowait())
                except queue.Empty:
                    break
            while enter_events is not None and not enter_events.empty():
                enter_events.get_nowait()
                pipe.detector.mark_end()
            for item in items:
                if item is _WAKE:
                    continue
                arrived, samples = item
                if not pipe.process(samples, arrived, seconds):
                    reason = STOP_SECONDS
                    break
            if pipe.storage_error is not None:
                reason = STOP_STORAGE   # the rest of what came is taken, counted as not written
            now = time.monotonic()
            if not reason and seconds is not None and now - wall0 > seconds + WALL_GRACE:
                reason = STOP_SECONDS
            if not reason and not reader.is_alive() and q.empty():
                reason = STOP_DEVICE
            if pipe.samples != last_count:
                last_data, last_count = now, pipe.samples
            elif not reason and now - last_data > (silence_timeout if last_count else max(FIRST_TIMEOUT, silence_timeout)):
                reason = STOP_SILENT
            pipe.tick(now)
            if pipe.storage_error is not None:
                reason = STOP_STORAGE
            _warn_low_space(writer, status)
            status.update(pipe.status_text(_counts(decoder.stats, pipe.rejected), now), now)
        reader.stop()
        if reason != STOP_SECONDS:
            # what the reader got before it stopped is part of the recording
            while True:
                try:
                    item = q.get_nowait()
                except queue.Empty:
                    break
                if item is not _WAKE:
                    pipe.process(item[1], item[0])
        summary.stop_reason = reason
        if reason == STOP_SILENT:
            summary.error = (f"no data from {port_or_url} for {now - last_data:.0f} s: the device stopped sending"
                             if last_count else
                             f"no data from {port_or_url} in {now - last_data:.0f} s: check the port, "
                             f"--baud and --driver")
        if reason == STOP_DEVICE:
            err = reader.error
            summary.error = str(err) if err is not None else f"port {port_or_url} stopped delivering data"
            if err is not None and not isinstance(err, PortError):
                summary.error = f"reading {port_or_url} failed: {type(err).__name__}: {err}"
    finally:
        reader.stop()
        try:
            port.close()
        except Exception:  # noqa: BLE001 - the port may be gone already
            pass
        counts = _counts(decoder.stats, pipe.rejected)
        writer.set_counts(**counts)
        try:
            writer.close()
        except StorageError:
            pass    # told below, from writer.error
        status.clear()
    if summary.error:
        status.message(f"station record: {summary.error}; the recording {out_path} holds the "
                       f"{pipe.samples} samples received")
    if writer.error is not None:
        summary.storage_fault = True
        summary.stop_reason = summary.stop_reason or STOP_STORAGE
        summary.error = str(writer.error)
    pipe.finish()
    viz.close()
    status.update(pipe.status_text(counts, time.monotonic()), time.monotonic(), force=True)
    status.clear()
    summary.samples = pipe.samples
    summary.counts = counts
    summary.swings = list(pipe.entries)
    summary.result_delays = list(pipe.result_delays)
    summary.latency_fitting = list(pipe.latency_fitting)
    summary.fits_path = fits_out if fits_out.exists() else None
    summary.viz_note = viz.note
    return summary


def _warn_low_space(writer: RecordingWriter, status: StatusLine) -> None:
    warning = writer.take_warning()
    if warning is not None:
        status.message(f"station record: warning: {warning}")


# --------------------------------------------------------------------------- replay


def run_replay(recording_path: str | Path, speed: float | None = None, rerun_mode: str = "off",
               rerun_target: str | None = None, *, fits_out: str | Path | None = None,
               marks: Iterable[float] | None = None, swing_seconds: float | None = None,
               detector_options: DetectorOptions | None = None, model: str | None = None,
               status_stream: IO[str] | None | str = "stderr", result_stream: IO[str] | None | str = "stdout",
               stop_event: threading.Event | None = None, diagnose: bool = False,
               coach: bool = True, target_sigma: float | None = None) -> LiveSummary:
    """Run a recording's samples through the live pipeline; the same swings and fits as live.

    speed : times real time (2.0: twice as fast); None: as fast as possible
    fits_out : where to write the replay's .fits.json; None: nowhere (neither the live one nor a
        recording is ever replaced: RecordingError)
    marks : sample times [s] of Enter presses; None: those of the live run's .fits.json, if any
    swing_seconds : as given to the live run [s]
    coach, target_sigma : as for run_live; a replay as fast as possible shows the coach's answers it
        kept up with (a request due while one runs is dropped, as live)
    """
    path = Path(recording_path)
    if fits_out is not None:
        refuse_recording(fits_out, "--fits-out", [path])
    _refuse_rerun_target(rerun_mode, rerun_target, path)
    rec = read_recording(path)
    if marks is None:
        live_fits = fits_path(path)
        marks = enter_marks(read_fits(live_fits)) if live_fits.exists() else []
    opts = _detector_options(detector_options, swing_seconds)
    _check_target(target_sigma)
    if speed is not None and not speed > 0:
        raise StationError(f"replay: speed must be > 0 (times real time), found {speed}")
    stop_event = stop_event or threading.Event()
    status_stream, result_stream = _streams(status_stream, result_stream)
    status = StatusLine(status_stream)
    viz = _open_viz(rerun_mode, rerun_target, path.with_suffix(".replay.rrd"))
    status.message(f"replaying {path} ({len(rec.series)} samples"
                   f"{'' if rec.complete else ', unfinished file'}); Rerun: {viz.note}")
    out = Path(fits_out) if fits_out is not None else None
    marks = list(marks)
    pipe = Pipeline(rec.rig, None, SwingDetector(opts, marks), viz, out, status, result_stream, model,
                    diagnose=diagnose, stop_event=stop_event, marks=marks, source=path,
                    coach=_coach(coach), coach_target=target_sigma)
    pipe.fitter.prestart(pipe.rig, pipe.model)
    s = rec.series
    order = np.argsort(s.t, kind="stable")
    t_all, t_acq_all, y_all = s.t[order].tolist(), s.t_acq[order].tolist(), s.y[order].tolist()
    seq_all = s.meta.get("seq") or [None] * len(s)
    seq_all = [seq_all[i] for i in order]
    wall0 = time.monotonic()
    reason = STOP_END
    chunk = 64
    i = 0
    n = len(t_all)
    while i < n:
        if stop_event.is_set():
            reason = STOP_REQUESTED
            break
        j = min(n, i + chunk)
        if speed is not None:
            due = wall0 + (t_all[i] - t_all[0]) / speed
            wait = due - time.monotonic()
            if wait > 0 and stop_event.wait(wait):
                reason = STOP_REQUESTED
                break
            # take only the samples that are due by now (at least one)
            now_t = t_all[0] + (time.monotonic() - wall0) * speed
            j = i + 1
            while j < n and t_all[j] <= now_t:
                j += 1
        pipe.process([ImuSample(seq_all[k], t_acq_all[k], t_all[k], tuple(y_all[k])) for k in range(i, j)])
        i = j
        now = time.monotonic()
        pipe.tick(now)
        status.update(pipe.status_text(rec.counts, now), now)
    status.clear()
    pipe.finish()
    viz.close()
    summary = LiveSummary(path, out if out is not None and out.exists() else None)
    summary.samples = pipe.samples
    summary.counts = dict(rec.counts)
    summary.swings = list(pipe.entries)
    summary.stop_reason = reason
    summary.viz_note = viz.note
    return summary
