"""What `station list` shows of a recording, from the MCAP summary of a finished file.

A finished recording ends with a summary (statistics with the message count per channel, chunk and
metadata indexes) and a footer whose CRC covers it. `recording_overview` reads those, the metadata
records they point to, and the first and the last chunk holding /imu messages (for the first and
last sample times), so a 110 MB file lists in milliseconds instead of the seconds it takes to decode
every message. A file without a summary (unfinished, or finished after a storage fault), or one whose
summary does not agree with itself (CRC, station.counts, one /imu channel), gives None: the caller
then reads it whole with `station.io.recording.read_recording`, which checks every chunk.
"""
from __future__ import annotations

import json
import os
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk

from ..errors import RecordingError
from .files import open_input
from .recording import MAGIC, READ_VERSIONS, TOPIC

_FOOTER = 1 + 8 + 8 + 8 + 4   # [bytes] opcode, length, summary_start, summary_offset_start, summary_crc


@dataclass(frozen=True)
class RecordingOverview:
    """A recording at a glance.

    samples : /imu messages
    t_first, t_last : times of the first and last sample in file order [s]; None if there is none
    metadata : every metadata record, by name
    complete : the file was finished
    """

    samples: int
    t_first: float | None
    t_last: float | None
    metadata: dict[str, dict[str, str]]
    complete: bool

    @property
    def duration(self) -> float:
        """t_last - t_first [s]; 0 without samples."""
        return 0.0 if self.t_first is None or self.t_last is None else self.t_last - self.t_first

    @property
    def counts(self) -> dict[str, int]:
        """station.counts as integers; empty if the recording was not finished."""
        return {k: int(v) for k, v in self.metadata.get("station.counts", {}).items() if v.isdigit()}

    @classmethod
    def of(cls, rec) -> "RecordingOverview":
        """The overview of a station.io.recording.Recording read whole."""
        t = rec.series.t
        return cls(len(t), float(t[0]) if len(t) else None, float(t[-1]) if len(t) else None,
                   rec.metadata, rec.complete)


def recording_overview(path: str | Path) -> RecordingOverview | None:
    """The overview of a finished recording from its summary; None when it must be read whole."""
    try:
        f = open_input(path, RecordingError, "recording", "an .mcap recording")
    except RecordingError:
        return None
    try:
        with f:
            return _from_summary(f)
    except (McapError, RecordingError, OSError, ValueError, KeyError, TypeError, struct.error, StopIteration):
        return None


def _from_summary(f) -> RecordingOverview | None:
    size = os.fstat(f.fileno()).st_size
    if size < 2 * len(MAGIC) + _FOOTER:
        return None
    f.seek(size - len(MAGIC))
    if f.read(len(MAGIC)) != MAGIC:
        return None
    f.seek(size - len(MAGIC) - _FOOTER)
    opcode, length, summary_start, offsets_start, crc = struct.unpack("<BQQQI", f.read(_FOOTER))
    if opcode != Opcode.FOOTER or length != _FOOTER - 9 or summary_start == 0 or crc == 0:
        return None
    footer_at = size - len(MAGIC) - _FOOTER
    if not 0 < summary_start < footer_at:
        return None
    f.seek(summary_start)
    check = zlib.crc32(f.read(footer_at - summary_start))
    check = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, _FOOTER - 9, summary_start, offsets_start), check)
    if check != crc:
        return None
    f.seek(0)
    reader = SeekingReader(f, validate_crcs=True)
    summary = reader.get_summary()
    if summary is None or summary.statistics is None:
        return None
    imu = [c for c in summary.channels.values() if c.topic == TOPIC]
    if len(imu) != 1 or imu[0].message_encoding != "json":
        return None
    channel = imu[0].id
    n = int(summary.statistics.channel_message_counts.get(channel, 0))
    metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    if metadata.get("station.recording", {}).get("format_version") not in READ_VERSIONS:
        return None
    stored = metadata.get("station.counts", {}).get("samples")
    if stored is None or not stored.isdigit() or int(stored) != n:
        return None
    chunks = sorted((c for c in summary.chunk_indexes if channel in c.message_index_offsets),
                    key=lambda c: c.chunk_start_offset)
    if n == 0:
        return RecordingOverview(0, None, None, metadata, True)
    if not chunks:
        return None
    t_first = _sample_time(f, chunks[0], channel, first=True)
    t_last = _sample_time(f, chunks[-1], channel, first=False)
    return RecordingOverview(n, t_first, t_last, metadata, True)


def _sample_time(f, index, channel: int, first: bool) -> float:
    """t [s] of the first (or last) /imu message of the chunk `index` points to (its CRC checked)."""
    f.seek(index.chunk_start_offset + 9)
    chunk = Chunk.read(ReadDataStream(f))
    messages = [r for r in breakup_chunk(chunk, validate_crc=True)
                if isinstance(r, Message) and r.channel_id == channel]
    return float(json.loads(messages[0 if first else -1].data)["t"])
