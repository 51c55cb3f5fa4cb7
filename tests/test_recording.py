"""MCAP recordings: round trips, unfinished and truncated files, recovery, and bad input."""
from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from mcap.writer import CompressionType, Writer

import station
from station.io import recording
from station.errors import RecordingError
from station.io.recording import (RecordingWriter, latest_recording, read_recording, recover,
                               rig_metadata)
from station.io.presets import load_preset
from station.io.rigfile import dump_rig
from station.rig import Rig
from station.series import ImuSeries

ROOT = Path(__file__).resolve().parents[1]
RATE = 100.0  # [Hz]


@pytest.fixture
def rig() -> Rig:
    return load_preset("beaver")


def swing(n: int, seed: int = 0) -> ImuSeries:
    """A gyro + accelerometer series with one absent channel and irregular, exact float times."""
    rng = np.random.default_rng(seed)
    t_acq = np.cumsum(rng.uniform(0.9, 1.1, n)) / RATE
    y = rng.normal(size=(n, 6)) * [0.1, 0.2, 0.05, 0.3, 0.3, 9.8]
    y[:, 1] = np.nan  # q not measured
    seq = [i if i % 7 else None for i in range(n)]
    return ImuSeries(t_acq - 0.05, y, t_acq, {"seq": seq})


def write(path: Path, rig: Rig, series: ImuSeries, **meta: str) -> None:
    with RecordingWriter(path, rig, meta or {"driver": "sim", "port": "sim://"}) as w:
        w.write_series(series)
        w.set_counts(bad=2, lost=1, duplicates=0)


def assert_same_samples(got: ImuSeries, want: ImuSeries, n: int | None = None) -> None:
    n = len(want) if n is None else n
    assert len(got) == n
    np.testing.assert_array_equal(got.t, want.t[:n])
    np.testing.assert_array_equal(got.t_acq, want.t_acq[:n])
    np.testing.assert_array_equal(got.y, want.y[:n])  # NaN == NaN here
    assert got.meta["seq"] == list(want.meta["seq"][:n])


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def one_line(e: pytest.ExceptionInfo) -> str:
    message = str(e.value)
    assert "\n" not in message and "Traceback" not in message
    return message


def recording_error(call, *args) -> str:
    """The one-line message of the RecordingError that call(*args) raises."""
    with pytest.raises(RecordingError) as e:
        call(*args)
    return one_line(e)


# --- round trips ------------------------------------------------------------------------------

def test_round_trip_every_sample_metadata_and_rig(tmp_path, rig):
    path = tmp_path / "swing.mcap"
    series = swing(1234)
    write(path, rig, series, driver="sim", port="sim://", load_condition="empty",
          pitch_attitude_deg="2.5", yaw_attitude_deg="0", source="test")
    rec = read_recording(path)
    assert rec.complete and rec.path == path
    assert_same_samples(rec.series, series)
    assert rec.rig == rig
    assert rec.rig.text == rig.text
    assert rec.rig.source == f"{path}:rig.toml"
    info = rec.metadata["station.recording"]
    assert info["format_version"] == "2"   # format 1 (nulls, log_time from 0) still reads: test_foxglove.py
    assert info["software_version"] == station.__version__
    assert info["filter_delay_removed"] == "true"
    assert info["created"].endswith("+00:00")
    assert {k: info[k] for k in ("driver", "port", "load_condition", "pitch_attitude_deg",
                                 "yaw_attitude_deg", "source")} == {
        "driver": "sim", "port": "sim://", "load_condition": "empty", "pitch_attitude_deg": "2.5",
        "yaw_attitude_deg": "0", "source": "test"}
    assert rec.metadata["station.rig"] == rig_metadata(rig)
    assert rec.metadata["station.counts"] == {"bad": "2", "lost": "1", "duplicates": "0",
                                              "samples": "1234"}
    assert rec.counts == {"bad": 2, "lost": 1, "duplicates": 0, "samples": 1234}
    assert rec.series.present == ("p", "r", "ax", "ay", "az")
    assert all(isinstance(v, str) for m in rec.metadata.values() for v in m.values())


def test_rig_metadata_keys_carry_units(rig):
    meta = rig_metadata(rig)
    assert meta["pendulum_length_m"] == "2.5" and meta["half_separation_m"] == "1.0"
    assert meta["mass_kg"] == "2116.0" and meta["arm_mass_kg"] == "15.0"
    assert meta["imu_position_z_m"] == "0.3" and meta["imu_orientation_theta_deg"] == "0.0"
    assert meta["filter_delay_s"] == "0.05"
    assert meta["resolution_p_rad_s"] == "1.745e-05" and meta["resolution_az_m_s2"] == "0.003"


def test_rig_built_in_code_is_attached_as_dump(tmp_path):
    rig = Rig(3.0, 0.5, 900.0, (0.1, 0.0, 0.4))
    path = tmp_path / "a.mcap"
    write(path, rig, swing(30))
    rec = read_recording(path)
    assert rec.rig == rig and rec.rig.text == dump_rig(rig)


def test_message_layout_and_times(tmp_path, rig):
    """log_time = publish_time = the recording's wall-clock origin + physical time [ns], no clamping;
    exact t in JSON; an absent channel or seq left out (format 2; format 1 in test_foxglove.py)."""
    from mcap.reader import make_reader
    path = tmp_path / "a.mcap"
    with RecordingWriter(path, rig) as w:
        w.write(-0.05, 0.0, [0.1, np.nan, 0.0, 1.0, 2.0, 3.0], seq=7)
        w.write(0.1 / 3, 0.1 / 3 + 0.05, [0.0] * 6)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        (channel,) = summary.channels.values()
        schema = summary.schemas[channel.schema_id]
        assert (channel.topic, channel.message_encoding) == ("/imu", "json")
        assert (schema.name, schema.encoding) == ("station.ImuSample", "jsonschema")
        messages = [m for _, _, m in reader.iter_messages()]
        attachments = list(reader.iter_attachments())
    origin = int(read_recording(path).metadata["station.recording"]["log_time_origin_ns"])
    assert [m.log_time for m in messages] == [origin - round(0.05 * 1e9), origin + round(0.1 / 3 * 1e9)]
    assert [m.publish_time for m in messages] == [m.log_time for m in messages]
    assert attachments[0].log_time == origin
    first, second = (json.loads(m.data) for m in messages)
    assert first == {"t": -0.05, "t_acq": 0.0, "seq": 7, "p": 0.1, "r": 0.0, "ax": 1.0, "ay": 2.0, "az": 3.0}
    assert second["t"] == 0.1 / 3 and "seq" not in second
    assert [(a.name, a.media_type) for a in attachments] == [("rig.toml", "application/toml")]
    assert attachments[0].data.decode() == rig.text


def test_empty_recording(tmp_path, rig):
    path = tmp_path / "a.mcap"
    with RecordingWriter(path, rig):
        pass
    rec = read_recording(path)
    assert rec.complete and len(rec.series) == 0 and rec.counts["samples"] == 0


# --- unfinished and truncated files -----------------------------------------------------------

def test_flush_makes_samples_readable_while_writing(tmp_path, rig):
    path = tmp_path / "a.mcap"
    series = swing(50)
    with RecordingWriter(path, rig) as w:
        w.write_series(series)
        w.flush()
        rec = read_recording(path)
        assert not rec.complete
        assert_same_samples(rec.series, series)
        assert "station.counts" not in rec.metadata and rec.counts == {}
    assert read_recording(path).complete


def test_write_flushes_each_second_of_sample_time(tmp_path, rig):
    path = tmp_path / "a.mcap"
    series = swing(int(3.5 * RATE))
    with RecordingWriter(path, rig) as w:
        w.write_series(series)
        rec = read_recording(path)
        assert series.t[-1] - rec.series.t[-1] < recording.FLUSH_INTERVAL
        assert_same_samples(rec.series, series, len(rec.series))


def test_write_flushes_each_second_of_wall_time(tmp_path, rig, monkeypatch):
    class Clock:
        now = 0.0

        @staticmethod
        def monotonic() -> float:
            return Clock.now

        time_ns = staticmethod(recording.time.time_ns)

    monkeypatch.setattr(recording, "time", Clock)
    path = tmp_path / "a.mcap"
    with RecordingWriter(path, rig) as w:
        w.write(0.0, 0.05, [0.0] * 6)  # slow samples: sample time hardly moves
        w.write(0.001, 0.051, [0.0] * 6)
        assert len(read_recording(path).series) == 0
        Clock.now = 1.0
        w.write(0.002, 0.052, [0.0] * 6)
        assert len(read_recording(path).series) == 3


KILLED_WRITER = textwrap.dedent("""
    import os, sys
    import numpy as np
    from station.io.recording import RecordingWriter
    from station.io.presets import load_preset
    w = RecordingWriter(sys.argv[1], load_preset("beaver"), {"driver": "sim"})
    n = int(sys.argv[2])
    for i in range(n):
        t = i / 100.0
        w.write(t - 0.05, t, [np.sin(t), np.cos(t), 0.0, 0.1, 0.2, 9.8], seq=i)
    sys.stdout.flush()
    os._exit(9)  # as if killed: no close, no finally, buffers not flushed
""")


def test_killed_writer_loses_at_most_the_last_second(tmp_path):
    path = tmp_path / "killed.mcap"
    n = 550
    done = subprocess.run([sys.executable, "-c", KILLED_WRITER, str(path), str(n)], cwd=ROOT,
                          env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=60)
    assert done.returncode == 9
    before = digest(path)
    rec = read_recording(path)
    assert digest(path) == before  # reading never modifies the file
    assert not rec.complete
    assert n - RATE * recording.FLUSH_INTERVAL <= len(rec.series) < n
    k = len(rec.series)
    assert rec.series.meta["seq"] == list(range(k))
    np.testing.assert_array_equal(rec.series.t_acq, np.arange(k) / 100.0)
    np.testing.assert_array_equal(rec.series.y[:, 0], np.sin(np.arange(k) / 100.0))
    assert rec.rig == load_preset("beaver")

    out = recover(path)
    assert out == tmp_path / "killed.recovered.mcap"
    assert digest(path) == before
    fixed = read_recording(out)
    assert fixed.complete
    assert_same_samples(fixed.series, rec.series)
    assert fixed.metadata["station.recording"] == rec.metadata["station.recording"]
    assert fixed.metadata["station.recovery"]["messages"] == str(k)
    assert fixed.rig == rec.rig and fixed.rig.text == rec.rig.text


def test_truncated_at_many_offsets(tmp_path, rig):
    """Any prefix past the metadata reads back a prefix of the samples, more bytes never fewer."""
    path = tmp_path / "a.mcap"
    series = swing(int(6 * RATE))
    write(path, rig, series)
    data = path.read_bytes()
    cut_path = tmp_path / "cut.mcap"
    header_end = None
    last = 0
    offsets = sorted({*range(0, len(data), 997), *range(len(data) - 300, len(data))})
    for cut in offsets:
        cut_path.write_bytes(data[:cut])
        try:
            rec = read_recording(cut_path)
        except RecordingError as e:
            assert header_end is None, f"cut at {cut}: {e}"  # only before the metadata is whole
            assert "\n" not in str(e)
            continue
        header_end = header_end or cut
        assert not rec.complete
        assert len(rec.series) >= last
        last = len(rec.series)
        assert_same_samples(rec.series, series, last)
        assert cut_path.read_bytes() == data[:cut]
    assert header_end is not None and header_end < 2000
    assert last == len(series)  # the whole data section survives losing only the summary


def test_zero_filled_tail_is_treated_as_truncation(tmp_path, rig):
    path = tmp_path / "a.mcap"
    series = swing(300)
    write(path, rig, series)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2] + bytes(4096))
    rec = read_recording(path)
    assert not rec.complete and 0 < len(rec.series) < 300
    assert_same_samples(rec.series, series, len(rec.series))


def test_recover_truncated_file_to_named_output(tmp_path, rig):
    path = tmp_path / "a.mcap"
    series = swing(400)
    write(path, rig, series)
    path.write_bytes(path.read_bytes()[:-200])
    before = digest(path)
    out = recover(path, tmp_path / "fixed.mcap")
    assert out == tmp_path / "fixed.mcap" and digest(path) == before
    rec = read_recording(out)
    assert rec.complete and rec.metadata["station.counts"]["samples"] == "400"
    assert int(rec.metadata["station.recovery"]["bytes_discarded"]) > 0
    assert_same_samples(rec.series, series)


def test_recover_complete_file_is_an_error(tmp_path, rig):
    path = tmp_path / "a.mcap"
    write(path, rig, swing(30))
    assert recording_error(recover, path) == f"{path}: recording is complete; nothing to recover"


def test_recover_never_overwrites(tmp_path, rig):
    path = tmp_path / "a.mcap"
    write(path, rig, swing(30))
    path.write_bytes(path.read_bytes()[:-100])
    (tmp_path / "a.recovered.mcap").write_bytes(b"keep")
    with pytest.raises(RecordingError) as e:
        recover(path)
    assert "already exists" in one_line(e)
    assert (tmp_path / "a.recovered.mcap").read_bytes() == b"keep"


# --- bad input --------------------------------------------------------------------------------

def test_read_not_found(tmp_path):
    assert recording_error(read_recording, tmp_path / "none.mcap") == f"{tmp_path / 'none.mcap'}: recording not found"


def test_read_not_mcap(tmp_path):
    path = tmp_path / "a.mcap"
    path.write_text("t,p\n0,1\n")
    assert recording_error(read_recording, path) == f"{path}: not an MCAP file (bad magic bytes)"


def test_read_empty_file(tmp_path):
    path = tmp_path / "a.mcap"
    path.write_bytes(b"")
    with pytest.raises(RecordingError, match="not an MCAP file"):
        read_recording(path)


def test_read_directory(tmp_path):
    with pytest.raises(RecordingError, match="is a directory"):
        read_recording(tmp_path)


def foreign_mcap(path: Path, rig: Rig, topic: str = "/camera", metadata: bool = True) -> None:
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.NONE)
        w.start()
        if metadata:
            w.add_attachment(0, 0, "rig.toml", "application/toml", rig.text.encode())
            w.add_metadata("station.recording", {"format_version": "1"})
        sid = w.register_schema("x", "jsonschema", b"{}")
        cid = w.register_channel(topic, "json", sid)
        w.add_message(cid, 0, b"{}", 0)
        w.finish()


def test_read_no_imu_channel(tmp_path, rig):
    path = tmp_path / "a.mcap"
    foreign_mcap(path, rig)
    assert recording_error(read_recording, path) == f"{path}: no IMU channel /imu (channels found: /camera)"


def test_read_mcap_that_is_not_a_station_recording(tmp_path, rig):
    path = tmp_path / "a.mcap"
    foreign_mcap(path, rig, metadata=False)
    assert recording_error(read_recording, path) == f"{path}: no station.recording metadata; not a station recording"


def test_read_corrupt_chunk(tmp_path, rig):
    path = tmp_path / "a.mcap"
    write(path, rig, swing(300))
    data = bytearray(path.read_bytes())
    i = data.index(b'"t_acq"', 3000)
    data[i + 1] = ord("X")  # inside a whole chunk: the chunk CRC catches it
    path.write_bytes(bytes(data))
    assert recording_error(read_recording, path).startswith(f"{path}: corrupt recording: crc validation failed")


def test_writer_never_overwrites(tmp_path, rig):
    path = tmp_path / "a.mcap"
    path.write_bytes(b"old")
    with pytest.raises(RecordingError) as e:
        RecordingWriter(path, rig)
    assert one_line(e) == f"{path}: already exists; recordings are never overwritten"
    assert path.read_bytes() == b"old"


def test_writer_cannot_create(tmp_path, rig):
    with pytest.raises(RecordingError, match="cannot create recording"):
        RecordingWriter(tmp_path / "no" / "dir" / "a.mcap", rig)


def test_writer_rejects_non_string_metadata(tmp_path, rig):
    with pytest.raises(RecordingError) as e:
        RecordingWriter(tmp_path / "a.mcap", rig, {"pitch_attitude_deg": 2.5})
    assert "metadata 'pitch_attitude_deg' must be a string, found float 2.5" in one_line(e)


def test_writer_rejects_reserved_metadata(tmp_path, rig):
    with pytest.raises(RecordingError, match="format_version is set by the writer"):
        RecordingWriter(tmp_path / "a.mcap", rig, {"format_version": "2"})


def test_write_wrong_number_of_values(tmp_path, rig):
    with RecordingWriter(tmp_path / "a.mcap", rig) as w:
        with pytest.raises(RecordingError) as e:
            w.write(0.0, 0.05, [1.0, 2.0, 3.0])
    assert "a sample needs 6 values (p, q, r, ax, ay, az), found 3" in one_line(e)


def test_write_infinite_value(tmp_path, rig):
    with RecordingWriter(tmp_path / "a.mcap", rig) as w:
        with pytest.raises(RecordingError, match=r"az must be finite or NaN \(absent\), found inf"):
            w.write(0.0, 0.05, [0.0] * 5 + [np.inf])
        with pytest.raises(RecordingError, match="sample times must be finite"):
            w.write(np.nan, 0.05, [0.0] * 6)


def test_write_after_close(tmp_path, rig):
    w = RecordingWriter(tmp_path / "a.mcap", rig)
    w.close()
    w.close()  # closing twice is harmless
    with pytest.raises(RecordingError, match="recording is closed"):
        w.write(0.0, 0.05, [0.0] * 6)


def test_bad_counts(tmp_path, rig):
    with RecordingWriter(tmp_path / "a.mcap", rig) as w:
        with pytest.raises(RecordingError, match=r"count lost must be an integer >= 0, found -1"):
            w.set_counts(lost=-1)


def test_writer_closes_on_exception(tmp_path, rig):
    path = tmp_path / "a.mcap"
    with pytest.raises(KeyboardInterrupt):
        with RecordingWriter(path, rig) as w:
            w.write_series(swing(40))
            raise KeyboardInterrupt
    rec = read_recording(path)
    assert rec.complete and len(rec.series) == 40


# --- latest_recording -------------------------------------------------------------------------

def test_latest_recording(tmp_path):
    for i, name in enumerate(["b.mcap", "a.mcap", "c.mcap"]):
        (tmp_path / name).write_bytes(b"")
        os.utime(tmp_path / name, ns=(10**18 + i, 10**18 + i))
    (tmp_path / "z.csv").write_bytes(b"")
    assert latest_recording(tmp_path) == tmp_path / "c.mcap"
    os.utime(tmp_path / "a.mcap", ns=(2 * 10**18, 2 * 10**18))
    assert latest_recording(tmp_path) == tmp_path / "a.mcap"


def test_latest_recording_none(tmp_path):
    assert recording_error(latest_recording, tmp_path) == f"{tmp_path}: no recordings (*.mcap) found"


def test_latest_recording_missing_directory(tmp_path):
    with pytest.raises(RecordingError, match="recordings directory not found"):
        latest_recording(tmp_path / "nope")


def test_a_rig_changed_in_code_is_recorded_as_it_is_now(tmp_path):
    """A preset changed with dataclasses.replace keeps the preset's file text; the recording must
    hold the rig's values, not that text (the arms' mass once came back as the preset's 15 kg)."""
    import dataclasses
    rig = dataclasses.replace(load_preset("beaver"), arm_mass=None, pendulum_length=2.6)
    out = tmp_path / "changed.mcap"
    with RecordingWriter(out, rig, {"driver": "test"}) as w:
        w.write(0.0, 0.05, [0.0] * 5 + [-9.81])
    back = read_recording(out).rig
    assert back.arm_mass is None and back.pendulum_length == 2.6
    same = load_preset("beaver")
    out2 = tmp_path / "same.mcap"
    with RecordingWriter(out2, same, {"driver": "test"}) as w:
        w.write(0.0, 0.05, [0.0] * 5 + [-9.81])
    assert read_recording(out2).rig.text == same.text      # an unchanged rig keeps its file's text
