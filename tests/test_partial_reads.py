"""Never read a part as if it were the whole (issue 8, item 5): a damaged but finished MCAP file, an
unfinished one, two /imu channels, shuffled messages, a stray quote in a CSV log. Each is said, with
how much was read and why, and `station fit` / `diagnose` / `import` exit non-zero unless --partial."""
from __future__ import annotations

import struct

import numpy as np
import pytest

from conftest import beaver_swing
from station.cli import main
from station.errors import DataError, RecordingError
from station.io.importers import import_csv
from station.io.recording import MAGIC, RecordingWriter, read_recording
from station.series import ImuSeries

CHUNK = 0x06   # MCAP opcode of a Chunk record


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert "Traceback" not in err
    return code, out, err


@pytest.fixture(scope="module")
def swing_series():
    """The Beaver swing of the issue: 30 s at 20 samples/s, 600 samples."""
    rig, series = beaver_swing(0)
    assert len(series) == 600
    return rig, series


def write(path, rig, series, close: bool = True) -> None:
    w = RecordingWriter(path, rig, {"driver": "simulation"})
    w.write_series(series)
    if close:
        w.close()
    else:
        w.flush()    # left open: as after SIGKILL


def records(data: bytes):
    """(offset, opcode, length) of each record of the data section, walking the headers."""
    pos, out = len(MAGIC), []
    while pos + 9 <= len(data):
        opcode, length = struct.unpack_from("<BQ", data, pos)
        out.append((pos, opcode, length))
        pos += 9 + length
        if opcode == 0x02:   # footer
            break
    return out


def flip_chunk_length(data: bytes, which: float = 0.5, bit: int = 40) -> tuple[bytes, int]:
    """data with one bit of the length field of a chunk (the one `which` of the way in) flipped."""
    chunks = [r for r in records(data) if r[1] == CHUNK]
    assert len(chunks) > 10
    pos = chunks[int(which * len(chunks))][0]
    damaged = bytearray(data)
    damaged[pos + 1 + bit // 8] ^= 1 << (bit % 8)
    return bytes(damaged), pos


# --- a flipped bit in a chunk's length field of a finished file --------------------------------------

def test_a_flipped_length_bit_in_a_finished_file_is_read_whole_from_its_index(tmp_path, swing_series, capsys):
    """Before: read as UNFINISHED with the samples before the chunk (316 of 600), and fit exited 0."""
    rig, series = swing_series
    path = tmp_path / "flip.mcap"
    write(path, rig, series)
    damaged, pos = flip_chunk_length(path.read_bytes())
    path.write_bytes(damaged)
    rec = read_recording(path)
    assert len(rec.series) == 600 and rec.problem is None
    np.testing.assert_array_equal(rec.series.t, series.t)
    np.testing.assert_array_equal(rec.series.y, series.y)
    assert rec.metadata["station.counts"]["samples"] == "600"
    [note] = rec.notes
    assert f"byte {pos}" in note and "summary index" in note and "600" in note
    code, out, err = run(capsys, "fit", path, "--json", "--model", "linear")
    assert code == 0 and f"byte {pos}" in err


@pytest.mark.parametrize("bit", range(64))
def test_any_flipped_length_bit_of_a_finished_file_loses_nothing(tmp_path, swing_series, bit):
    """Long lengths stop the record walk; short ones frame the chunk wrongly (its CRC fails): either
    way the summary index says where every chunk is."""
    rig, series = swing_series
    path = tmp_path / "flip.mcap"
    write(path, rig, series)
    damaged, _ = flip_chunk_length(path.read_bytes(), bit=bit)
    path.write_bytes(damaged)
    rec = read_recording(path)
    assert len(rec.series) == 600 and rec.complete and rec.problem is None
    np.testing.assert_array_equal(rec.series.t, series.t)
    assert len(rec.notes) == 1 and rec.notes[0].startswith(f"{path}: damaged recording: ")


def test_a_damaged_file_the_index_cannot_mend_is_refused_unless_partial(tmp_path, swing_series, capsys):
    rig, series = swing_series
    path = tmp_path / "flip2.mcap"
    write(path, rig, series)
    data = path.read_bytes()
    damaged, pos = flip_chunk_length(data)
    # and the summary's chunk index of that chunk points nowhere: only the linear walk is left
    needle = struct.pack("<Q", pos)
    summary_at = data.rindex(needle)
    damaged = damaged[:summary_at] + struct.pack("<Q", len(data) + 10**6) + damaged[summary_at + 8:]
    path.write_bytes(damaged)
    rec = read_recording(path)
    n = len(rec.series)
    assert 0 < n < 600 and not rec.complete
    assert rec.problem and f"{n} of 600 samples" in rec.problem and f"byte {pos}" in rec.problem
    code, _, err = run(capsys, "fit", path)
    assert code == 2 and f"{n} of 600 samples" in err and "--partial" in err
    code, _, err = run(capsys, "fit", path, "--partial", "--json", "--model", "linear")
    assert code in (0, 1, 4) and f"{n} of 600 samples" in err


# --- unfinished files --------------------------------------------------------------------------------

def test_fit_on_an_unfinished_file_says_so_and_needs_partial(tmp_path, swing_series, capsys):
    rig, series = swing_series
    path = tmp_path / "open.mcap"
    write(path, rig, series, close=False)
    rec = read_recording(path)
    assert not rec.complete and rec.problem and "unfinished" in rec.problem
    assert f"{len(rec.series)} samples" in rec.problem
    code, out, err = run(capsys, "fit", path)
    lines = [l for l in err.splitlines() if l.startswith("error:")]
    assert code == 2 and len(lines) == 1 and "unfinished" in lines[0] and "--partial" in lines[0]
    assert out == ""
    code, out, err = run(capsys, "fit", path, "--partial", "--json", "--model", "linear")
    assert code == 0 and "unfinished" in err
    code, out, err = run(capsys, "diagnose", path)
    assert code == 2 and "unfinished" in err


# --- two /imu channels --------------------------------------------------------------------------------

def test_two_imu_channels_are_refused_in_one_line(tmp_path, swing_series, capsys):
    """Before: only the first channel was read and fit exited 0."""
    import json
    from mcap.writer import CompressionType, Writer
    from station.io.recording import IMU_SAMPLE_SCHEMA, SCHEMA_NAME
    rig, series = swing_series
    path = tmp_path / "two.mcap"
    with open(path, "wb") as f:     # two devices logging to one topic, as another tool might write it
        w = Writer(f, compression=CompressionType.NONE)
        w.start()
        w.add_attachment(0, 0, "rig.toml", "application/toml", rig.text.encode())
        w.add_metadata("station.recording", {"format_version": "1"})
        sid = w.register_schema(SCHEMA_NAME, "jsonschema", json.dumps(IMU_SAMPLE_SCHEMA).encode())
        channels = [w.register_channel("/imu", "json", sid) for _ in range(2)]
        for k in range(len(series)):
            for c in channels:
                sample = {"t": series.t[k], "t_acq": series.t_acq[k], "seq": k,
                          **dict(zip(("p", "q", "r", "ax", "ay", "az"), series.y[k].tolist()))}
                w.add_message(c, round(series.t[k] * 1e9), json.dumps(sample).encode(), 0)
        w.finish()
    with pytest.raises(RecordingError, match=r"2 channels on /imu \(ids \d+, \d+\)"):
        read_recording(path)
    code, _, err = run(capsys, "fit", path)
    assert code == 2 and "2 channels on /imu" in err and len(err.strip().splitlines()) == 1


# --- shuffled messages ----------------------------------------------------------------------------------

def test_shuffled_messages_are_read_in_time_order(tmp_path, swing_series, capsys):
    """Before: "too short a record: 2.40 s" for a 30 s span."""
    rig, series = swing_series
    order = np.random.default_rng(3).permutation(len(series))
    shuffled = ImuSeries(series.t[order], series.y[order], series.t_acq[order], {})
    path = tmp_path / "shuffled.mcap"
    write(path, rig, shuffled)
    rec = read_recording(path)
    np.testing.assert_array_equal(rec.series.t, series.t)
    np.testing.assert_array_equal(rec.series.y, series.y)
    assert any("out of time order" in n for n in rec.notes)
    code, out, err = run(capsys, "fit", path, "--json", "--model", "linear")
    assert code == 0, err
    assert "too short" not in err and "out of time order" in err


# --- a stray quote in a CSV log ------------------------------------------------------------------------

def csv_log(path, n: int = 600, stray_line: int | None = None) -> None:
    """A CSV log t,p,q,r,ax,ay,az; a '"' opens the p field on file line stray_line (header = line 1)."""
    _, series = beaver_swing(0)
    lines = ["t,p,q,r,ax,ay,az"]
    for k in range(n):
        fields = [f"{series.t_acq[k]:.6f}"] + [f"{v:.7g}" for v in series.y[k]]
        if k + 2 == stray_line:
            fields[1] = '"' + fields[1]
        lines.append(",".join(fields))
    path.write_text("\n".join(lines) + "\n")


def test_a_stray_quote_in_a_csv_is_refused_naming_its_line(tmp_path, swing_series, capsys):
    """Before: every row after the quote vanished into one field (449 of 600 read) and import exited 0."""
    rig, _ = swing_series
    log = tmp_path / "log.csv"
    csv_log(log, stray_line=152)
    with pytest.raises(DataError, match=r"line 152: .*stray quote") as info:
        import_csv(log, rig)
    assert "\n" not in str(info.value)
    series = import_csv(log, rig, partial=True)
    assert len(series) == 599 and series.meta["dropped_bad_lines"] == [152]

    rig_path = tmp_path / "rig.toml"
    from station.io.rigfile import dump_rig
    rig_path.write_text(dump_rig(rig))
    out = tmp_path / "log.mcap"
    code, _, err = run(capsys, "import", log, "--rig", rig_path, "-o", out)
    assert code == 2 and "line 152" in err and not out.exists()
    code, outp, err = run(capsys, "import", log, "--rig", rig_path, "-o", out, "--partial")
    assert code == 0 and "599 samples" in outp and "line 152" in err
    assert len(read_recording(out).series) == 599


def test_a_well_formed_csv_with_quoted_header_is_read_as_before(tmp_path, swing_series):
    rig, _ = swing_series
    log = tmp_path / "log.csv"
    csv_log(log, n=300)
    text = log.read_text().replace("t,p,q,r,ax,ay,az", '"t","p","q","r","ax","ay","az"', 1)
    log.write_text(text)
    assert len(import_csv(log, rig)) == 300
