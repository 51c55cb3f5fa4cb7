"""MCAP recordings of IMU swings, format version 2 (docs/recording-format.md); version 1 still reads.

A recording holds, in this order:
    header, attachment rig.toml (the rig file text), metadata station.recording and station.rig,
    chunks of /imu messages (one JSON message per sample), metadata station.counts (at close),
    then the MCAP summary and footer (at close).

The writer closes a chunk and fsyncs at least once a second (of wall time or of sample time), so a
process killed with SIGKILL leaves a readable file missing at most the last second of samples.
The reader never seeks past what is there: it finds the last whole record and streams up to it, so
an unfinished file (no footer, a torn last chunk) reads back every complete chunk.

Version 2 is what MCAP viewers decode (Foxglove, Lichtblick: their parseJsonSchema takes one JSON
type per field and no "null"): every field has a single type, an absent channel (or sequence number)
is left out of the message instead of written as null, and the record times are on one absolute
clock, the Unix time of the recording's start plus the sample time::

    log_time = publish_time = log_time_origin_ns + round(t * 1e9)      [ns since 1970-01-01 UTC]

(log_time_origin_ns, in station.recording, is the wall-clock time the writer opened the file, the
attachment's time too). The device's clock stays in the message (t_acq, seq); t may be negative.
Version 1 (every field "type": [T, "null"], log_time = t clamped at 0, publish_time = t_acq) is
read as before.
"""
from __future__ import annotations

import errno
import json
import math
import os
import stat
import struct
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np
try:
    import resource
except ImportError:  # not on Windows: no file-size limit to read
    resource = None
from mcap.exceptions import EndOfFile, McapError
from mcap.opcode import Opcode
from mcap.data_stream import RecordBuilder
from mcap.records import Attachment, Channel, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from .. import __version__
from ..errors import RecordingError, StorageError
from ..rig import Rig
from .files import open_input
from .rigfile import check_plausible, dump_rig, parse_rig
from .stamps import iso_stamp
from ..series import CHANNELS, ImuSeries

FORMAT_VERSION = "2"
READ_VERSIONS = ("1", "2")   # format versions the reader accepts
TOPIC = "/imu"
SCHEMA_NAME = "station.ImuSample"
RIG_ATTACHMENT = "rig.toml"
RIG_MEDIA_TYPE = "application/toml"
FLUSH_INTERVAL = 1.0  # [s] of wall time or sample time between forced chunk ends
CHUNK_SIZE = 1024 * 1024  # [bytes] a chunk also ends when it grows past this
_MESSAGE_OVERHEAD = 64    # [bytes] a message's record and index entry beside its JSON (an upper bound)
_CHUNK_OVERHEAD = 1024    # [bytes] a chunk's record header and message index header (an upper bound)
MAGIC = bytes((137, 77, 67, 65, 80, 48, 13, 10))

_CHANNEL_TEXT = {"p": "roll rate in F_M [rad/s]", "q": "pitch rate in F_M [rad/s]", "r": "yaw rate in F_M [rad/s]",
                 "ax": "specific force along x_M [m/s^2]", "ay": "specific force along y_M [m/s^2]",
                 "az": "specific force along z_M [m/s^2]"}

IMU_SAMPLE_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "$comment": f"station recording format {FORMAT_VERSION}",
    "title": SCHEMA_NAME,
    "description": ("One IMU sample in F_M. t = t_acq - filter_delay. A channel not measured, or a "
                    "sequence number the device does not send, is left out."),
    "type": "object",
    "properties": {
        "t": {"type": "number", "description": "time the physical signal occurred [s]"},
        "t_acq": {"type": "number", "description": "acquisition time stamped by the device [s]"},
        "seq": {"type": "integer", "description": "device sequence number"},
        **{c: {"type": "number", "description": _CHANNEL_TEXT[c]} for c in CHANNELS},
    },
    "required": ["t", "t_acq"],
}

IMU_SAMPLE_SCHEMA_V1: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": SCHEMA_NAME,
    "description": "One IMU sample in F_M. t = t_acq - filter_delay. null: channel not measured.",
    "type": "object",
    "properties": {
        "t": {"type": "number", "description": "time the physical signal occurred [s]"},
        "t_acq": {"type": "number", "description": "acquisition time stamped by the device [s]"},
        "seq": {"type": ["integer", "null"], "description": "device sequence number"},
        **{c: {"type": ["number", "null"], "description": f"[{u}]"}
           for c, u in (("p", "rad/s"), ("q", "rad/s"), ("r", "rad/s"),
                        ("ax", "m/s^2"), ("ay", "m/s^2"), ("az", "m/s^2"))},
    },
    "required": ["t", "t_acq", "seq", *CHANNELS],
}
"""The schema of format version 1 (recordings written before 2026-12-18), kept to document and test
what the reader still accepts."""

RECORDING_KEYS = ("driver", "port", "load_condition", "pitch_attitude_deg", "yaw_attitude_deg",
                  "source")
_RESERVED_KEYS = ("format_version", "software_version", "created", "filter_delay_removed",
                  "log_time_origin_ns")


def log_time_ns(origin_ns: int, t: float) -> int:
    """MCAP log time [ns since the Unix epoch] of sample time t [s]: origin_ns + round(t * 1e9), no
    clamping (a negative t is simply before the origin). RecordingError if it falls before 1970."""
    ns = origin_ns + round(t * 1e9)
    if ns < 0:
        raise RecordingError(f"sample time t = {t} s lies before 1970 on the recording's clock "
                             f"(origin {origin_ns} ns); MCAP times are unsigned")
    return ns


def _rig_text(rig: Rig) -> str:
    """The rig file text to attach: the one the rig was read from if it still says what the rig
    holds (a rig changed in code keeps its old text: dataclasses.replace), else dump_rig(rig)."""
    if rig.text is not None:
        try:
            if parse_rig(rig.text, rig.source or "<rig>") == rig:
                return rig.text
        except Exception:  # noqa: BLE001 - an unreadable text is replaced by the values' own
            pass
    return dump_rig(rig)


def rig_metadata(rig: Rig) -> dict[str, str]:
    """Every rig value flattened to strings, the unit in each key (metadata record station.rig)."""
    out = {
        "pendulum_length_m": repr(rig.pendulum_length),
        "half_separation_m": repr(rig.half_separation),
        "arm_mass_kg": "" if rig.arm_mass is None else repr(rig.arm_mass),
        "arm_cg_m": "" if rig.arm_cg is None else repr(rig.arm_cg),
        "arm_inertia_kg_m2": "" if rig.arm_inertia is None else repr(rig.arm_inertia),
        "mass_kg": repr(rig.mass),
    }
    out |= {f"imu_position_{a}_m": repr(v) for a, v in zip("xyz", rig.imu_position)}
    out |= {f"imu_orientation_{a}_deg": repr(v)
            for a, v in zip(("psi", "theta", "phi"), rig.imu_orientation_deg)}
    out["filter_delay_s"] = repr(rig.filter_delay)
    units = ("rad_s",) * 3 + ("m_s2",) * 3
    out |= {f"resolution_{c}_{u}": repr(v) for c, u, v in zip(CHANNELS, units, rig.resolution)}
    out["source"] = rig.source or ""
    return out


LOW_SPACE_BYTES = 64 * 1024 * 1024
"""[bytes] warn when less than this is left for the recording (free disk space or file-size limit) ..."""
LOW_SPACE_SECONDS = 600.0
"""[s] ... or less than this long of recording at the rate the file is growing."""
ENDING_RESERVE = 4096
"""[bytes] kept free for the end of the file (station.counts, footer): a chunk that would leave less
is not written, so the file can still be finished."""
UNIQUE_TRIES = 1000  # names <stem>-1 ... <stem>-999 tried after <stem>


def create_exclusive(path: str | Path, unique: bool = False) -> tuple[int, Path]:
    """Create a new file for writing, never replacing one: (file descriptor, path).

    unique : when path exists, take <stem>-1<suffix>, <stem>-2<suffix>, ... instead (the first one
        free at the moment of creation: O_EXCL, so two writers never get the same name)
    The mode is 0666 less the umask, as for any file a program creates.
    Raises RecordingError in one line: "<path>: already exists; recordings are never overwritten",
    "<path>: cannot create recording: <reason>".
    """
    base = Path(path)
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_BINARY", 0)
    for n in range(UNIQUE_TRIES if unique else 1):
        p = base if n == 0 else base.with_name(f"{base.stem}-{n}{base.suffix}")
        try:
            return os.open(p, flags, 0o666), p
        except FileExistsError:
            continue
        except OSError as e:
            raise RecordingError(f"{p}: cannot create recording: {e.strerror}") from None
    if unique:
        raise RecordingError(f"{base}: it and {UNIQUE_TRIES - 1} numbered names beside it exist already")
    raise RecordingError(f"{base}: already exists; recordings are never overwritten")


def refuse_recording(path: str | Path, option: str, recordings: Sequence[str | Path] = ()) -> None:
    """RecordingError if writing `path` (for `option`) would replace a recording: an existing MCAP
    file, one of `recordings`, or the .fits.json of one (those belong to the recorder)."""
    p = Path(path)
    for rec in map(Path, recordings):
        for mine, what in ((rec, "the recording"), (rec.with_name(rec.name + ".fits.json"), "the fits of")):
            same = p.resolve() == mine.resolve() or (p.exists() and mine.exists() and os.path.samefile(p, mine))
            if same:
                whose = "" if mine == rec else f" the recording {rec}"
                raise RecordingError(f"{p}: {option} would replace {what}{whose}; recordings are never "
                                     "replaced, choose another file")
    try:
        if not stat.S_ISREG(os.stat(p).st_mode):   # nothing to replace (and a FIFO would block the open)
            return
        with open(p, "rb") as f:
            head = f.read(len(MAGIC))
    except OSError:
        return
    if head == MAGIC:
        raise RecordingError(f"{p}: is a recording (MCAP file); {option} never replaces one, choose another file")


def _space_left(fd: int, pos: int) -> tuple[int, str] | None:
    """The bytes the file may still grow by, and what limits it ("disk" or "file size limit"),
    or None if neither is known."""
    limits: list[tuple[int, str]] = []
    try:
        st = os.fstatvfs(fd)
        free = st.f_bfree if hasattr(os, "geteuid") and os.geteuid() == 0 else st.f_bavail
        limits.append((free * st.f_frsize, "disk"))
    except (OSError, AttributeError):
        pass
    if resource is not None:
        soft, _ = resource.getrlimit(resource.RLIMIT_FSIZE)
        if soft != resource.RLIM_INFINITY:
            limits.append((soft - pos, "file size limit"))
    return min(limits) if limits else None


def _size_text(n: float) -> str:
    for unit, scale in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if abs(n) >= scale:
            return f"{n / scale:.1f} {unit}"
    return f"{n:.0f} bytes"


class _Sink:
    """The recording's file as the MCAP writer's output stream: each write goes to the disk at once
    (no buffer that could fail later), and `tell` is the number of bytes the disk accepted."""

    def __init__(self, fd: int) -> None:
        self.fd = fd
        self.pos = 0

    def write(self, data) -> int:
        view = memoryview(data).cast("B")
        while view:
            n = os.write(self.fd, view)
            self.pos += n
            view = view[n:]
        return len(data)

    def tell(self) -> int:
        return self.pos

    def flush(self) -> None:
        pass

    def truncate(self, size: int) -> None:
        os.ftruncate(self.fd, size)
        os.lseek(self.fd, size, os.SEEK_SET)
        self.pos = size


class RecordingWriter:
    """Writes a recording (every sample of a session, so every swing in it) to an MCAP file,
    crash-tolerant: at most ~1 s of samples is lost on SIGKILL.

    path : the file to create (never overwritten: an existing file is an error, unless `unique`)
    rig : the rig the swing was recorded on; its text (or dump_rig of it) is attached as rig.toml
    metadata : station.recording values (driver, port, load_condition, pitch_attitude_deg,
        yaw_attitude_deg, source, and any extra keys), all strings
    unique : if path exists, create <stem>-1.mcap, <stem>-2.mcap, ... instead (`path` says which)

    Storage faults. A write or fsync that fails (ENOSPC, EFBIG, EIO), or a chunk that would leave
    less than ENDING_RESERVE bytes of disk or file-size limit, ends the writing: the file is cut back
    to its last whole, fsynced record, `write` raises StorageError (one line, also in `error`), and
    `close` finishes the file with station.counts (`unwritten`: samples taken but not stored) and a
    footer without summary; if even that cannot be written, the file is left unfinished but readable
    (`finished` False; `station recover` completes it). `warning` says, once, when the space left
    falls below LOW_SPACE_BYTES or LOW_SPACE_SECONDS of recording.
    """

    def __init__(self, path: str | Path, rig: Rig, metadata: Mapping[str, str] | None = None, *,
                 unique: bool = False) -> None:
        self.path = Path(path)
        meta = dict(metadata or {})
        for key, value in meta.items():
            if key in _RESERVED_KEYS:
                raise RecordingError(f"{self.path}: metadata key {key} is set by the writer, not the caller")
            if not isinstance(key, str) or not isinstance(value, str):
                raise RecordingError(f"{self.path}: metadata {key!r} must be a string, "
                                     f"found {type(value).__name__} {value!r}")
        fd, self.path = create_exclusive(self.path, unique)
        self._sink = _Sink(fd)
        self._counts = {"bad": 0, "lost": 0, "duplicates": 0}
        self._samples = 0
        self._samples_flushed = 0
        self._pending = 0                 # [bytes] estimated size of the samples not yet in a chunk
        self._closed = False
        self._good = 0                    # [bytes] the file up to here is whole records, fsynced
        self.error: StorageError | None = None
        self._raised = False              # error has been raised to the caller
        self.finished = False             # close() wrote the footer
        self.warning: str | None = None   # the low-space warning, once
        self._warned = False
        self._t_flushed: float | None = None
        self._wall_open = self._wall_flushed = time.monotonic()
        self._chunks = 0
        try:
            self._start(rig, meta)
        except OSError as e:   # nothing of use is in the file yet: it goes
            self._closed = True
            os.close(fd)
            os.unlink(self.path)
            raise StorageError(f"{self.path}: cannot create recording: {e.strerror or e}") from None

    def _start(self, rig: Rig, meta: dict[str, str]) -> None:
        # a huge chunk size: chunks end only in flush(), which checks the space first
        self._writer = Writer(self._sink, chunk_size=2**62, compression=CompressionType.NONE)
        self._writer.start(profile="", library=f"station/{__version__} {LIBRARY_IDENTIFIER}")
        schema_id = self._writer.register_schema(
            SCHEMA_NAME, "jsonschema", json.dumps(IMU_SAMPLE_SCHEMA).encode())
        self._channel = self._writer.register_channel(TOPIC, "json", schema_id)
        now = time.time_ns()
        self.origin_ns = now    # [ns] Unix time of sample time 0: every log_time is on this clock
        text = _rig_text(rig)
        self._writer.add_attachment(now, now, RIG_ATTACHMENT, RIG_MEDIA_TYPE, text.encode())
        recording = {
            "format_version": FORMAT_VERSION,
            "software_version": __version__,
            "created": iso_stamp(),
            **{k: "" for k in RECORDING_KEYS},
            "filter_delay_removed": "true",
            "log_time_origin_ns": str(now),
            **meta,
        }
        self._writer.add_metadata("station.recording", recording)
        self._writer.add_metadata("station.rig", rig_metadata(rig))
        self._writer.flush()
        os.fsync(self._sink.fd)
        self._good = self._sink.pos
        self._check_space(0)

    def __enter__(self) -> "RecordingWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def samples(self) -> int:
        """Number of samples taken so far (stored, or to be stored at the next flush)."""
        return self._samples

    @property
    def samples_stored(self) -> int:
        """Number of samples in the file's whole, fsynced chunks."""
        return self._samples_flushed

    def _check_open(self) -> None:
        if self._closed:
            raise RecordingError(f"{self.path}: recording is closed")
        if self.error is not None:
            self._raised = True
            raise self.error

    def write(self, t: float, t_acq: float, values: Sequence[float], seq: int | None = None) -> None:
        """Append one sample.

        t : time the physical signal occurred, on the recording's own axis [s]
        t_acq : acquisition time stamped by the device [s]
        values : p, q, r [rad/s], ax, ay, az [m/s^2] in F_M; NaN for a channel not measured
        seq : the device's sequence number, if it has one
        Raises StorageError when the sample cannot be stored (see the class docstring).
        """
        self._check_open()
        if len(values) != len(CHANNELS):
            raise RecordingError(f"{self.path}: a sample needs {len(CHANNELS)} values "
                                 f"({', '.join(CHANNELS)}), found {len(values)}")
        t, t_acq = float(t), float(t_acq)
        if not (math.isfinite(t) and math.isfinite(t_acq)):
            raise RecordingError(f"{self.path}: sample times must be finite, found t={t}, t_acq={t_acq}")
        sample: dict[str, Any] = {"t": t, "t_acq": t_acq}
        if seq is not None:
            sample["seq"] = int(seq)
        for name, v in zip(CHANNELS, values):
            v = float(v)
            if math.isinf(v):
                raise RecordingError(f"{self.path}: {name} must be finite or NaN (absent), found {v}")
            if not math.isnan(v):      # absent: left out (format 2), never null
                sample[name] = v
        data = json.dumps(sample).encode()
        try:
            stamp = log_time_ns(self.origin_ns, t)
        except RecordingError as e:
            raise RecordingError(f"{self.path}: {e}") from None
        self._writer.add_message(self._channel, stamp, data, stamp, self._samples % 2**32)
        self._samples += 1
        self._pending += len(data) + _MESSAGE_OVERHEAD
        if self._t_flushed is None:
            self._t_flushed = t
        if (t - self._t_flushed >= FLUSH_INTERVAL or time.monotonic() - self._wall_flushed >= FLUSH_INTERVAL
                or self._pending >= CHUNK_SIZE):
            self.flush()

    def write_series(self, series: ImuSeries) -> None:
        """Append every sample of a series (t_acq defaults to t; seq from series.meta["seq"] if any)."""
        t_acq = series.t if series.t_acq is None else series.t_acq
        seq = series.meta.get("seq")
        if seq is None or len(seq) != len(series):
            seq = [None] * len(series)
        for i in range(len(series)):
            self.write(series.t[i], t_acq[i], series.y[i], seq[i])

    def flush(self) -> None:
        """End the open chunk and fsync, so that everything written so far survives a kill.
        Raises StorageError if it cannot be stored."""
        self._check_open()
        if self._samples > self._samples_flushed:
            self._check_space(self._pending + _CHUNK_OVERHEAD)
        try:
            self._writer.flush()  # mcap >= 1.2: finalizes the chunk in progress
            os.fsync(self._sink.fd)
        except OSError as e:
            self._storage_failure(e, "")
            self._raised = True
            raise self.error from None
        self._good = self._sink.pos
        self._wall_flushed = time.monotonic()
        self._t_flushed = None
        if self._samples > self._samples_flushed:
            self._chunks += 1
        self._samples_flushed = self._samples
        self._pending = 0

    def flush_if_due(self) -> None:
        """`flush` if samples were written since the last one FLUSH_INTERVAL [s] of wall time ago or
        more: a caller that writes nothing for a while still gets its last samples onto the disk."""
        if self._samples > self._samples_flushed and time.monotonic() - self._wall_flushed >= FLUSH_INTERVAL:
            self.flush()

    def _check_space(self, need: int) -> None:
        """Refuse (StorageError) a write of `need` bytes that would leave less than ENDING_RESERVE;
        set `warning` once when the space left is low."""
        left = _space_left(self._sink.fd, self._sink.pos)
        if left is None:
            return
        room, what = left
        if need and need + ENDING_RESERVE > room:
            code = errno.EFBIG if what == "file size limit" else errno.ENOSPC
            self._storage_failure(OSError(code, os.strerror(code)), what)
            self._raised = True
            raise self.error
        elapsed = time.monotonic() - self._wall_open
        rate = self._sink.pos / elapsed if elapsed > 1.0 else 0.0   # [bytes/s]
        if not self._warned and room < max(LOW_SPACE_BYTES, LOW_SPACE_SECONDS * rate):
            self._warned = True
            how_long = f", about {room / rate:.0f} s of recording at the current rate" if rate > 0 else ""
            self.warning = (f"only {_size_text(room)} left for {self.path} ({what}){how_long}; the "
                            "recording stops, finished, when it is used up")

    def _storage_failure(self, e: OSError, what: str) -> None:
        """Record the failure and cut the file back to its last whole record."""
        if self.error is not None:
            return
        code = e.errno
        reason = {errno.ENOSPC: "no space left on device", errno.EFBIG: "file size limit reached",
                  errno.EDQUOT: "disk quota exceeded"}.get(code, f"cannot write: {e.strerror or e}")
        try:
            self._sink.truncate(self._good)
        except OSError:
            pass
        early = " (stopped short of it, to keep room to finish the file)" if what else ""
        self.error = StorageError(f"{self.path}: {reason} after {self._samples} samples{early}")

    def set_counts(self, bad: int | None = None, lost: int | None = None,
                   duplicates: int | None = None, out_of_order: int | None = None,
                   time_jumps: int | None = None) -> None:
        """Driver counts written as station.counts at close: bad frames, lost and duplicate samples;
        out_of_order samples dropped and time_jumps of the device's clock, when given (drivers.counters)."""
        for name, value in (("bad", bad), ("lost", lost), ("duplicates", duplicates),
                            ("out_of_order", out_of_order), ("time_jumps", time_jumps)):
            if value is None:
                continue
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
                raise RecordingError(f"{self.path}: count {name} must be an integer >= 0, found {value!r}")
            self._counts[name] = int(value)

    def close(self) -> None:
        """Write station.counts, the summary and the footer; the file is then complete.

        After a storage fault: station.counts and a footer without summary, or, if even they do not
        fit, nothing (the file stays readable, unfinished). Raises the StorageError if the fault
        first happened here (a caller that saw it from `write` or `flush` is not told twice)."""
        if self._closed:
            return
        try:
            if self.error is None:
                try:
                    self.flush()
                except StorageError:
                    self._raised = False
            if self.error is None:
                self._finish()
            if self.error is not None:
                self._finish_after_failure()
        finally:
            self._closed = True
            os.close(self._sink.fd)
        if self.error is not None and not self._raised:
            self._raised = True
            raise self.error

    def _counts_record(self) -> dict[str, str]:
        counts = {k: str(v) for k, v in self._counts.items()} | {"samples": str(self._samples_flushed)}
        if self._samples > self._samples_flushed:
            counts["unwritten"] = str(self._samples - self._samples_flushed)
        return counts

    def _finish(self) -> None:
        """The normal end: station.counts, the summary (its indexes let readers seek), the footer;
        the short ending instead when the summary would not fit in the space left."""
        summary = 4096 + 128 * self._chunks   # [bytes] an upper bound: an index record per chunk
        left = _space_left(self._sink.fd, self._sink.pos)
        if left is not None and summary + ENDING_RESERVE > left[0]:
            self._short_ending({})
            return
        try:
            self._writer.add_metadata("station.counts", self._counts_record())
            self._writer.finish()
            os.fsync(self._sink.fd)
        except OSError as e:
            self._storage_failure(e, "")
            return
        self.finished = True

    def _short_ending(self, extra: Mapping[str, Mapping[str, str]]) -> None:
        """After the last whole record: station.counts, the `extra` metadata records and a footer
        without summary (readers then stream the file). Sets `finished`; on failure the file is cut
        back to its last whole record (unfinished, readable)."""
        b = RecordBuilder()
        Metadata(name="station.counts", metadata=self._counts_record()).write(b)
        for name, values in extra.items():
            Metadata(name=name, metadata=dict(values)).write(b)
        DataEnd(0).write(b)
        Footer(summary_start=0, summary_offset_start=0, summary_crc=0).write(b)
        try:
            self._sink.write(b.end() + MAGIC)
            os.fsync(self._sink.fd)
            self.finished = True
        except OSError:
            try:
                self._sink.truncate(self._good)
                os.fsync(self._sink.fd)
            except OSError:
                pass

    def _finish_after_failure(self) -> None:
        """The short ending with a note of the fault (metadata station.storage); the error's message
        then says what the file holds."""
        self._short_ending({"station.storage": {"error": str(self.error)}})
        stored = self._samples_flushed
        lost = self._samples - stored
        state = ("the recording is finished" if self.finished else
                 f"the recording is left unfinished but readable (`station recover {self.path}` "
                 "finishes it once there is space)")
        # the exception a caller may already hold now tells the end of the story too
        self.error.args = (f"{self.error}; {state} and holds the first {stored} samples"
                           + (f"; {lost} were not written" if lost else ""),)

    def count_unwritten(self, n: int = 1) -> None:
        """Count n samples that reached the recorder after a storage fault (station.counts
        `unwritten`), so that every sample received is in the file or counted."""
        self._samples += n

    def take_warning(self) -> str | None:
        """The low-space warning if there is a new one (each is returned once)."""
        w, self.warning = self.warning, None
        return w


@dataclass(frozen=True)
class Recording:
    """A recording read back.

    series : the samples (meta: source, format, seq, recording metadata)
    rig : the rig parsed from the rig.toml attachment
    metadata : every metadata record, by name
    complete : False if the file was never finished (process killed); what was whole is still read
    path : the file read
    problem : None if every sample the file holds was read; else one line saying how much was read
        and why (unfinished, or damaged past what its summary index mends): a part, not the whole
    notes : remarks on a whole read (messages sorted by time, a damaged record mended from the index)
    """

    series: ImuSeries
    rig: Rig
    metadata: dict[str, dict[str, str]]
    complete: bool
    path: Path
    problem: str | None = None
    notes: tuple[str, ...] = ()

    @property
    def counts(self) -> dict[str, int]:
        """station.counts as integers; empty if the recording was not finished."""
        return {k: int(v) for k, v in self.metadata.get("station.counts", {}).items() if v.isdigit()}


class _Prefix:
    """A read-only view of the first `limit` bytes of a file."""

    def __init__(self, f: IO[bytes], limit: int) -> None:
        self._f, self._left = f, limit

    def read(self, n: int = -1) -> bytes:
        n = self._left if n < 0 else min(n, self._left)
        data = self._f.read(n)
        self._left -= len(data)
        return data


@dataclass
class _Raw:
    """The records of a recording, in file order."""

    header: Header | None = None
    schemas: list[Schema] = field(default_factory=list)
    channels: list[Channel] = field(default_factory=list)
    messages: list[Message] = field(default_factory=list)
    attachments: list[Attachment] = field(default_factory=list)
    metadata: list[Metadata] = field(default_factory=list)
    complete: bool = False
    size: int = 0
    whole: int = 0  # bytes holding whole records
    damage: str | None = None     # a finished file whose records could not all be read: what and where
    expected: int | None = None   # messages the summary's statistics count, when the summary was read
    mended: str | None = None     # a damaged finished file read whole through its summary index


def _whole_extent(f: IO[bytes], size: int, where: str) -> tuple[int, bool]:
    """Byte count covering the whole records at the start of a file, and whether it was finished.

    Walks the record headers (opcode u8, length u64) without reading bodies; a record running past
    the end of the file, or a zero opcode (a zero-filled tail), ends the walk.
    """
    f.seek(0)
    if f.read(len(MAGIC)) != MAGIC:
        raise RecordingError(f"{where}: not an MCAP file (bad magic bytes)")
    pos = len(MAGIC)
    while pos + 9 <= size:
        f.seek(pos)
        opcode, length = struct.unpack("<BQ", f.read(9))
        end = pos + 9 + length
        if opcode == 0 or end > size:
            break
        pos = end
        if opcode == Opcode.FOOTER:
            f.seek(pos)
            if f.read(len(MAGIC)) == MAGIC:
                return pos + len(MAGIC), True
            break
    return pos, False


def _read_raw(path: str | Path) -> _Raw:
    where = str(path)
    f = open_input(path, RecordingError, "recording", "an .mcap recording")
    raw = _Raw()
    with f:
        raw.size = os.fstat(f.fileno()).st_size
        raw.whole, raw.complete = _whole_extent(f, raw.size, where)
        f.seek(0)
        reader = StreamReader(_Prefix(f, raw.whole), validate_crcs=True)
        try:
            for record in reader.records:
                if isinstance(record, Message):
                    raw.messages.append(record)
                elif isinstance(record, Channel):
                    # the summary repeats the channels and schemas: keep each id once
                    if all(c.id != record.id for c in raw.channels):
                        raw.channels.append(record)
                elif isinstance(record, Schema):
                    if all(s.id != record.id for s in raw.schemas):
                        raw.schemas.append(record)
                elif isinstance(record, Metadata):
                    raw.metadata.append(record)
                elif isinstance(record, Attachment):
                    raw.attachments.append(record)
                elif isinstance(record, Header):
                    raw.header = record
        except EndOfFile:
            if raw.complete:
                raise RecordingError(f"{where}: corrupt recording: ends inside its summary") from None
            # an unfinished file: every whole record has been read
        except (McapError, ValueError, struct.error) as e:
            # a length field that is wrong but still inside the file frames a chunk wrongly (its CRC
            # then fails): a finished file's index says where each chunk really is
            indexed = _read_indexed(f, raw) if _has_footer(f, raw.size) else None
            if indexed is None or indexed.damage or len(indexed.messages) != indexed.expected:
                raise RecordingError(f"{where}: corrupt recording: {e}") from None
            indexed.mended = (f"damaged recording: reading it record by record failed ({e}); read through "
                              f"the file's summary index instead: all {indexed.expected} messages")
            return indexed
        if not raw.complete and _has_footer(f, raw.size):
            raw = _damaged(f, raw)
    return raw


FOOTER_RECORD = 1 + 8 + 20   # opcode, length, summary_start, summary_offset_start, summary_crc [bytes]


def _has_footer(f: IO[bytes], size: int) -> bool:
    """Whether the file ends in a footer record and the closing magic: it was finished."""
    if size < len(MAGIC) * 2 + FOOTER_RECORD:
        return False
    f.seek(size - len(MAGIC) - FOOTER_RECORD)
    tail = f.read(FOOTER_RECORD + len(MAGIC))
    return tail[-len(MAGIC):] == MAGIC and struct.unpack_from("<BQ", tail) == (Opcode.FOOTER, 20)


def _damaged(f: IO[bytes], walked: _Raw) -> _Raw:
    """A finished file (its footer intact) whose record walk stopped early: a record's length field
    is damaged. Reads it again through the summary (every chunk from its chunk index, every metadata
    record and attachment from theirs); returns that read if it holds every message the statistics
    count, else the fuller of the two reads with `damage` saying what is missing and why."""
    f.seek(walked.whole)
    head = f.read(9)
    what = f"the record at byte {walked.whole}"
    if len(head) == 9:
        opcode, length = struct.unpack("<BQ", head)
        what += (f" (opcode {opcode:#04x}) claims {length} bytes, past the end of the file"
                 if opcode else " has opcode 0")
    indexed = _read_indexed(f, walked)
    if indexed is not None and not indexed.damage and len(indexed.messages) == indexed.expected:
        indexed.mended = (f"damaged recording: {what}; read through the file's summary index instead: "
                          f"all {indexed.expected} messages")
        return indexed
    best = indexed if indexed is not None and len(indexed.messages) > len(walked.messages) else walked
    best.complete = False
    best.expected = indexed.expected if indexed is not None else None
    more = f", and {indexed.damage}" if indexed is not None and indexed.damage else (
        "" if indexed is not None else ", and its summary cannot be read")
    best.damage = f"damaged recording: finished (its footer is intact), but {what}{more}"
    return best


def _read_indexed(f: IO[bytes], walked: _Raw) -> _Raw | None:
    """The records of a finished file read the way a seeking reader does (footer -> summary ->
    indexes), chunk by chunk, so that one damaged record costs only itself; None if the summary
    cannot be read. `damage` lists the chunks and records that could not be read."""
    from mcap.data_stream import ReadDataStream
    from mcap.reader import SeekingReader
    from mcap.records import Chunk
    from mcap.stream_reader import breakup_chunk
    try:
        f.seek(0)   # the reader checks the magic where the file stands
        summary = SeekingReader(f, validate_crcs=True).get_summary()
    except (McapError, EndOfFile, ValueError, struct.error, OSError):
        return None
    if summary is None or summary.statistics is None:
        return None
    raw = _Raw(header=walked.header, complete=True, size=walked.size, whole=walked.whole,
               expected=summary.statistics.message_count)
    raw.schemas = list(summary.schemas.values())
    raw.channels = list(summary.channels.values())
    lost: list[str] = []
    for ci in summary.chunk_indexes:
        try:
            f.seek(ci.chunk_start_offset + 9)   # past the opcode and the (possibly damaged) length
            chunk = Chunk.read(ReadDataStream(f))
            raw.messages += [r for r in breakup_chunk(chunk, validate_crc=True) if isinstance(r, Message)]
        except (McapError, EndOfFile, ValueError, struct.error, OSError):
            lost.append(f"the chunk at byte {ci.chunk_start_offset}")
    for kind, indexes, into in (("metadata", summary.metadata_indexes, raw.metadata),
                                ("attachment", summary.attachment_indexes, raw.attachments)):
        for ix in indexes:
            try:
                f.seek(ix.offset + 9)
                body = ReadDataStream(f)
                into.append(Metadata.read(body) if kind == "metadata" else Attachment.read(body))
            except (McapError, EndOfFile, ValueError, struct.error, OSError):
                lost.append(f"the {kind} record at byte {ix.offset}")
    if lost:
        raw.damage = f"{', '.join(lost)} could not be read through the summary index either"
    return raw


def _imu_channel(raw: _Raw, where: str) -> Channel:
    imu = [c for c in raw.channels if c.topic == TOPIC]
    if len(imu) > 1:
        # two devices (or two writers) on one topic: reading one of them would be reading a part
        raise RecordingError(f"{where}: {len(imu)} channels on {TOPIC} (ids "
                             f"{', '.join(str(c.id) for c in imu)}); a station recording has one")
    for channel in imu:
        if channel.message_encoding != "json":
            raise RecordingError(f"{where}: channel {TOPIC} has message encoding "
                                 f"{channel.message_encoding!r}, expected 'json'")
        return channel
    found = ", ".join(c.topic for c in raw.channels) or "none"
    raise RecordingError(f"{where}: no IMU channel {TOPIC} (channels found: {found})")


def read_recording(path: str | Path) -> Recording:
    """Read a recording, finished or not, without modifying it.

    An unfinished file (process killed: no footer, a torn last chunk) yields every whole chunk and
    complete=False; so does a finished file damaged past what its summary index mends. Either way
    `problem` says how much was read and why; callers that need the whole refuse it (station fit
    without --partial). Messages out of time order are sorted by t (a note says so); two /imu
    channels, or a rig attachment outside the plausible ranges, are a RecordingError / RigFileError.
    """
    where = str(path)
    raw = _read_raw(path)
    notes = [f"{where}: {raw.mended}"] if raw.mended else []
    metadata = {m.name: dict(m.metadata) for m in raw.metadata}
    info = metadata.get("station.recording")
    if info is None:
        if not raw.complete:
            raise RecordingError(f"{where}: unfinished recording ends after {raw.whole} bytes, "
                                 "before its station.recording metadata; nothing to read")
        raise RecordingError(f"{where}: no station.recording metadata; not a station recording")
    if info.get("format_version") not in READ_VERSIONS:
        raise RecordingError(f"{where}: recording format_version must be one of "
                             f"{', '.join(READ_VERSIONS)}, found {info.get('format_version')!r}")
    rig_files = [a for a in raw.attachments if a.name == RIG_ATTACHMENT]
    if not rig_files:
        raise RecordingError(f"{where}: no {RIG_ATTACHMENT} attachment")
    try:
        rig_text = rig_files[0].data.decode("utf-8")
    except UnicodeDecodeError:
        raise RecordingError(f"{where}: attachment {RIG_ATTACHMENT} is not UTF-8 text") from None
    rig = check_plausible(parse_rig(rig_text, f"{where}:{RIG_ATTACHMENT}"))

    if raw.channels:
        channel = _imu_channel(raw, where)
        messages = [m for m in raw.messages if m.channel_id == channel.id]
    else:
        messages = []  # killed before the first chunk was written
    n = len(messages)
    t = np.empty(n)
    t_acq = np.empty(n)
    y = np.full((n, len(CHANNELS)), np.nan)
    seq: list[int | None] = [None] * n
    for i, m in enumerate(messages):
        try:
            s = json.loads(m.data)
            t[i], t_acq[i], seq[i] = s["t"], s["t_acq"], s.get("seq")
            for j, c in enumerate(CHANNELS):
                if s.get(c) is not None:     # left out (format 2) or null (format 1): absent
                    y[i, j] = s[c]
        except (ValueError, KeyError, TypeError) as e:
            raise RecordingError(f"{where}: {TOPIC} message {i} is not a {SCHEMA_NAME}: {e}") from None
    back = int(np.count_nonzero(np.diff(t) < 0))
    if back:
        # MCAP does not require log-time order; a station reader needs time order
        order = np.argsort(t, kind="stable")
        t, t_acq, y, seq = t[order], t_acq[order], y[order], [seq[i] for i in order]
        notes.append(f"{where}: {TOPIC} messages out of time order in the file ({back} steps back in "
                     f"time among {n}); read sorted by time")
    problem = None
    if raw.damage:
        counted = metadata.get("station.counts", {}).get("samples", "")
        expected = int(counted) if counted.isdigit() else raw.expected
        problem = (f"{raw.damage}: read {n} of {expected} samples" if expected is not None
                   else f"{raw.damage}: read {n} samples; how many it held is unknown")
    elif not raw.complete:
        problem = (f"unfinished recording (no footer: the recorder was killed, or is still writing): read "
                   f"the {n} samples of its whole chunks, {raw.size - raw.whole} bytes after them ignored; "
                   f"`station recover` writes a finished copy")
    meta = {"source": where, "format": "mcap", "seq": seq, "recording": info, "complete": raw.complete}
    return Recording(ImuSeries(t, y, t_acq, meta), rig, metadata, raw.complete, Path(path), problem,
                     tuple(notes))


def recover(path: str | Path, out: str | Path | None = None) -> Path:
    """Rewrite an unfinished recording as a finished one, never touching the original.

    out : the new file; default <stem>.recovered.mcap beside the original (never overwritten)
    Returns the path written. Adds metadata station.recovery (source, bytes kept and discarded).
    """
    where = str(path)
    src = Path(path)
    raw = _read_raw(src)
    if raw.complete:
        raise RecordingError(f"{where}: recording is complete; nothing to recover")
    read_recording(src)  # the same checks a reader would make, before anything is written
    dst = Path(out) if out is not None else src.with_name(f"{src.stem}.recovered.mcap")
    try:
        f = open(dst, "xb")
    except FileExistsError:
        raise RecordingError(f"{dst}: already exists; choose another output") from None
    except OSError as e:
        raise RecordingError(f"{dst}: cannot create: {e.strerror}") from None
    with f:
        w = Writer(f, chunk_size=CHUNK_SIZE, compression=CompressionType.NONE)
        header = raw.header or Header("", "")
        w.start(profile=header.profile, library=header.library)
        schema_ids = {s.id: w.register_schema(s.name, s.encoding, s.data) for s in raw.schemas}
        channel_ids = {c.id: w.register_channel(c.topic, c.message_encoding,
                                                schema_ids.get(c.schema_id, 0), dict(c.metadata))
                       for c in raw.channels}
        for a in raw.attachments:
            w.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
        for m in raw.metadata:
            w.add_metadata(m.name, dict(m.metadata))
        for m in raw.messages:
            w.add_message(channel_ids[m.channel_id], m.log_time, m.data, m.publish_time, m.sequence)
        w.add_metadata("station.recovery", {
            "source": where,
            "recovered": iso_stamp(),
            "software_version": __version__,
            "messages": str(len(raw.messages)),
            "bytes_kept": str(raw.whole),
            "bytes_discarded": str(raw.size - raw.whole),
        })
        w.finish()
        f.flush()
        os.fsync(f.fileno())
    return dst


def latest_recording(directory: str | Path = "recordings") -> Path:
    """The newest *.mcap in a directory (latest modification time, then name)."""
    d = Path(directory)
    if not d.is_dir():
        raise RecordingError(f"{directory}: recordings directory not found")
    files = [p for p in d.glob("*.mcap") if p.is_file()]
    if not files:
        raise RecordingError(f"{directory}: no recordings (*.mcap) found")
    return max(files, key=lambda p: (p.stat().st_mtime_ns, p.name))
