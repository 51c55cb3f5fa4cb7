"""MCAP recordings of IMU swings, format version 1 (docs/recording-format.md).

A recording holds, in this order:
    header, attachment rig.toml (the rig file text), metadata station.recording and station.rig,
    chunks of /imu messages (one JSON message per sample), metadata station.counts (at close),
    then the MCAP summary and footer (at close).

The writer closes a chunk and fsyncs at least once a second (of wall time or of sample time), so a
process killed with SIGKILL leaves a readable file missing at most the last second of samples.
The reader never seeks past what is there: it finds the last whole record and streams up to it, so
an unfinished file (no footer, a torn last chunk) reads back every complete chunk.
"""
from __future__ import annotations

import json
import math
import os
import struct
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np
from mcap.exceptions import EndOfFile, McapError
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from .. import __version__
from ..errors import RecordingError
from ..rig import Rig
from .files import open_input
from .rigfile import dump_rig, parse_rig
from .stamps import iso_stamp
from ..series import CHANNELS, ImuSeries

FORMAT_VERSION = "1"
TOPIC = "/imu"
SCHEMA_NAME = "station.ImuSample"
RIG_ATTACHMENT = "rig.toml"
RIG_MEDIA_TYPE = "application/toml"
FLUSH_INTERVAL = 1.0  # [s] of wall time or sample time between forced chunk ends
CHUNK_SIZE = 1024 * 1024  # [bytes] a chunk also ends when it grows past this
MAGIC = bytes((137, 77, 67, 65, 80, 48, 13, 10))

IMU_SAMPLE_SCHEMA: dict[str, Any] = {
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

RECORDING_KEYS = ("driver", "port", "load_condition", "pitch_attitude_deg", "yaw_attitude_deg",
                  "source")
_RESERVED_KEYS = ("format_version", "software_version", "created", "filter_delay_removed")


def _ns(t: float) -> int:
    """MCAP time stamp [ns] of a time on the recording's own axis [s]; negative times clamp to 0."""
    return max(0, round(t * 1e9))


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


class RecordingWriter:
    """Writes one swing to an MCAP file, crash-tolerant: at most ~1 s of samples is lost on SIGKILL.

    path : the file to create (never overwritten: an existing file is an error)
    rig : the rig the swing was recorded on; its text (or dump_rig of it) is attached as rig.toml
    metadata : station.recording values (driver, port, load_condition, pitch_attitude_deg,
        yaw_attitude_deg, source, and any extra keys), all strings
    """

    def __init__(self, path: str | Path, rig: Rig, metadata: Mapping[str, str] | None = None) -> None:
        self.path = Path(path)
        meta = dict(metadata or {})
        for key, value in meta.items():
            if key in _RESERVED_KEYS:
                raise RecordingError(f"{self.path}: metadata key {key} is set by the writer, not the caller")
            if not isinstance(key, str) or not isinstance(value, str):
                raise RecordingError(f"{self.path}: metadata {key!r} must be a string, "
                                     f"found {type(value).__name__} {value!r}")
        try:
            self._file: IO[bytes] = open(self.path, "xb")
        except FileExistsError:
            raise RecordingError(f"{self.path}: already exists; recordings are never overwritten") from None
        except OSError as e:
            raise RecordingError(f"{self.path}: cannot create recording: {e.strerror}") from None
        self._writer = Writer(self._file, chunk_size=CHUNK_SIZE, compression=CompressionType.NONE)
        self._writer.start(profile="", library=f"station/{__version__} {LIBRARY_IDENTIFIER}")
        schema_id = self._writer.register_schema(
            SCHEMA_NAME, "jsonschema", json.dumps(IMU_SAMPLE_SCHEMA).encode())
        self._channel = self._writer.register_channel(TOPIC, "json", schema_id)
        now = time.time_ns()
        text = _rig_text(rig)
        self._writer.add_attachment(now, now, RIG_ATTACHMENT, RIG_MEDIA_TYPE, text.encode())
        recording = {
            "format_version": FORMAT_VERSION,
            "software_version": __version__,
            "created": iso_stamp(),
            **{k: "" for k in RECORDING_KEYS},
            "filter_delay_removed": "true",
            **meta,
        }
        self._writer.add_metadata("station.recording", recording)
        self._writer.add_metadata("station.rig", rig_metadata(rig))
        self._counts = {"bad": 0, "lost": 0, "duplicates": 0}
        self._samples = 0
        self._closed = False
        self._t_flushed: float | None = None
        self._wall_flushed = time.monotonic()
        self._samples_flushed = 0
        self.flush()

    def __enter__(self) -> "RecordingWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def samples(self) -> int:
        """Number of samples written so far."""
        return self._samples

    def _check_open(self) -> None:
        if self._closed:
            raise RecordingError(f"{self.path}: recording is closed")

    def write(self, t: float, t_acq: float, values: Sequence[float], seq: int | None = None) -> None:
        """Append one sample.

        t : time the physical signal occurred, on the recording's own axis [s]
        t_acq : acquisition time stamped by the device [s]
        values : p, q, r [rad/s], ax, ay, az [m/s^2] in F_M; NaN for a channel not measured
        seq : the device's sequence number, if it has one
        """
        self._check_open()
        if len(values) != len(CHANNELS):
            raise RecordingError(f"{self.path}: a sample needs {len(CHANNELS)} values "
                                 f"({', '.join(CHANNELS)}), found {len(values)}")
        t, t_acq = float(t), float(t_acq)
        if not (math.isfinite(t) and math.isfinite(t_acq)):
            raise RecordingError(f"{self.path}: sample times must be finite, found t={t}, t_acq={t_acq}")
        sample: dict[str, Any] = {"t": t, "t_acq": t_acq, "seq": None if seq is None else int(seq)}
        for name, v in zip(CHANNELS, values):
            v = float(v)
            if math.isinf(v):
                raise RecordingError(f"{self.path}: {name} must be finite or NaN (absent), found {v}")
            sample[name] = None if math.isnan(v) else v
        self._writer.add_message(self._channel, _ns(t), json.dumps(sample).encode(), _ns(t_acq),
                                 self._samples % 2**32)
        self._samples += 1
        if self._t_flushed is None:
            self._t_flushed = t
        if t - self._t_flushed >= FLUSH_INTERVAL or time.monotonic() - self._wall_flushed >= FLUSH_INTERVAL:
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
        """End the open chunk and fsync, so that everything written so far survives a kill."""
        self._check_open()
        self._writer.flush()  # mcap >= 1.2: finalizes the chunk in progress, flushes the stream
        os.fsync(self._file.fileno())
        self._wall_flushed = time.monotonic()
        self._t_flushed = None
        self._samples_flushed = self._samples

    def flush_if_due(self) -> None:
        """`flush` if samples were written since the last one FLUSH_INTERVAL [s] of wall time ago or
        more: a caller that writes nothing for a while still gets its last samples onto the disk."""
        if self._samples > self._samples_flushed and time.monotonic() - self._wall_flushed >= FLUSH_INTERVAL:
            self.flush()

    def set_counts(self, bad: int | None = None, lost: int | None = None,
                   duplicates: int | None = None) -> None:
        """Driver counts written as station.counts at close: bad frames, lost and duplicate samples."""
        for name, value in (("bad", bad), ("lost", lost), ("duplicates", duplicates)):
            if value is None:
                continue
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
                raise RecordingError(f"{self.path}: count {name} must be an integer >= 0, found {value!r}")
            self._counts[name] = int(value)

    def close(self) -> None:
        """Write station.counts, the summary and the footer; the file is then complete."""
        if self._closed:
            return
        try:
            counts = {k: str(v) for k, v in self._counts.items()} | {"samples": str(self._samples)}
            self._writer.add_metadata("station.counts", counts)
            self._writer.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
        finally:
            self._closed = True
            self._file.close()


@dataclass(frozen=True)
class Recording:
    """A recording read back.

    series : the samples (meta: source, format, seq, recording metadata)
    rig : the rig parsed from the rig.toml attachment
    metadata : every metadata record, by name
    complete : False if the file was never finished (process killed); what was whole is still read
    path : the file read
    """

    series: ImuSeries
    rig: Rig
    metadata: dict[str, dict[str, str]]
    complete: bool
    path: Path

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
            raise RecordingError(f"{where}: corrupt recording: {e}") from None
    return raw


def _imu_channel(raw: _Raw, where: str) -> Channel:
    for channel in raw.channels:
        if channel.topic == TOPIC:
            if channel.message_encoding != "json":
                raise RecordingError(f"{where}: channel {TOPIC} has message encoding "
                                     f"{channel.message_encoding!r}, expected 'json'")
            return channel
    found = ", ".join(c.topic for c in raw.channels) or "none"
    raise RecordingError(f"{where}: no IMU channel {TOPIC} (channels found: {found})")


def read_recording(path: str | Path) -> Recording:
    """Read a recording, finished or not, without modifying it.

    An unfinished file (process killed: no footer, a torn last chunk) yields every whole chunk and
    complete=False.
    """
    where = str(path)
    raw = _read_raw(path)
    metadata = {m.name: dict(m.metadata) for m in raw.metadata}
    info = metadata.get("station.recording")
    if info is None:
        if not raw.complete:
            raise RecordingError(f"{where}: unfinished recording ends after {raw.whole} bytes, "
                                 "before its station.recording metadata; nothing to read")
        raise RecordingError(f"{where}: no station.recording metadata; not a station recording")
    if info.get("format_version") != FORMAT_VERSION:
        raise RecordingError(f"{where}: recording format_version must be {FORMAT_VERSION}, "
                             f"found {info.get('format_version')!r}")
    rig_files = [a for a in raw.attachments if a.name == RIG_ATTACHMENT]
    if not rig_files:
        raise RecordingError(f"{where}: no {RIG_ATTACHMENT} attachment")
    try:
        rig_text = rig_files[0].data.decode("utf-8")
    except UnicodeDecodeError:
        raise RecordingError(f"{where}: attachment {RIG_ATTACHMENT} is not UTF-8 text") from None
    rig = parse_rig(rig_text, f"{where}:{RIG_ATTACHMENT}")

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
            t[i], t_acq[i], seq[i] = s["t"], s["t_acq"], s["seq"]
            for j, c in enumerate(CHANNELS):
                if s[c] is not None:
                    y[i, j] = s[c]
        except (ValueError, KeyError, TypeError) as e:
            raise RecordingError(f"{where}: {TOPIC} message {i} is not a {SCHEMA_NAME}: {e}") from None
    meta = {"source": where, "format": "mcap", "seq": seq, "recording": info, "complete": raw.complete}
    return Recording(ImuSeries(t, y, t_acq, meta), rig, metadata, raw.complete, Path(path))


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
