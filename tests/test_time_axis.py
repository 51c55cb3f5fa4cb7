"""The time axis survives real devices (issue 8, item 1): a line stamped 1 ms early, a clock stepped
2 s back, two lines swapped, a device reset, a clock jumping 1 h forward, MAVLink time_usec = 0 for
one frame. Before, every step was taken forward: each of these became a +4295 s jump (or a sample at
t = -0.05 s), `lost` read 0 or 65536 and a swing spanned the jump. Now (drivers.counters, docs/
recording-format.md "The time axis"): a late or early-stamped sample is dropped and counted
(out_of_order), a jump starts a new segment (time_jumps), no swing spans it, both counts are in the
status line and the recording's station.counts, and `station fit` says where the axis breaks."""
from __future__ import annotations

import io

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavcommon

from conftest import beaver_swing
from drivers.counters import JITTER, SEGMENT_GAP, DeviceClock
from drivers.lineproto import LineDecoder, encode_line
from drivers.mavlink import MavlinkDecoder
from drivers.ptydevice import PtyDevice
from station.cli import main
from station.live.session import run_live, run_replay
from station.io.recording import read_recording
from station.series import ImuSeries
from station.swings import TIME_GAP, detect_swings, time_breaks

RATE = 20.0      # [Hz] the Beaver swing's line rate
AT = 300         # the fault is at line 300 of 600 (t = 15 s)
T0 = 1.0         # [s] the device's clock at the first line
HOUR = 3_600_000_000


def clean() -> list[tuple[int, int]]:
    """(seq, t_us) of the 600 lines of a fault-free device."""
    return [(k, round((T0 + k / RATE) * 1e6)) for k in range(600)]


def one_ms_back(c):            # line 300 stamped 1 ms before line 299
    c[AT] = (c[AT][0], c[AT - 1][1] - 1000)
    return c


def two_s_back(c):             # the device's clock steps back 2 s at line 300 and runs on from there
    return c[:AT] + [(s, t - 2_000_000) for s, t in c[AT:]]


def swapped(c):                # lines 300 and 301 arrive in the wrong order
    c[AT], c[AT + 1] = c[AT + 1], c[AT]
    return c


def reset(c):                  # the device restarts: seq and clock from 0 again
    return c[:AT] + [(k, round((0.02 + k / RATE) * 1e6)) for k in range(600 - AT)]


def hour_forward(c):           # the clock jumps 1 h forward (a time fix), seq runs on
    return c[:AT] + [(s, (t + HOUR) % 2**32) for s, t in c[AT:]]


# name: (fault, samples recorded, out_of_order, time_jumps); lost is 0 in every case
CASES = {
    "1 ms backward": (one_ms_back, 599, 1, 0),
    "2 s backward": (two_s_back, 600, 0, 1),
    "two swapped lines": (swapped, 599, 1, 0),
    "device reset": (reset, 600, 0, 1),
    "1 h forward": (hour_forward, 600, 0, 1),
}


def values(n: int) -> np.ndarray:
    _, series = beaver_swing(0)
    assert len(series) >= n
    return series.y[:n]


def line_bytes(pairs) -> list[bytes]:
    y = values(len(pairs))
    return [encode_line(seq, t_us, y[i]) for i, (seq, t_us) in enumerate(pairs)]


# --- the decoder ---------------------------------------------------------------------------------

@pytest.mark.parametrize("name", CASES)
def test_the_decoder_drops_late_samples_and_counts_jumps(name):
    fault, recorded, late, jumps = CASES[name]
    d = LineDecoder(0.05)
    out = d.feed(b"".join(line_bytes(fault(clean()))))
    t = np.array([s.t for s in out])
    assert len(out) == recorded
    assert (d.stats.out_of_order, d.stats.time_jumps, d.stats.lost) == (late, jumps, 0)
    assert np.all(np.diff(t) > 0)
    assert t[0] == T0 - 0.05
    steps = np.diff(t)
    if jumps:
        # the jump is one gap of SEGMENT_GAP on the station's axis; elsewhere the device's own steps
        assert np.count_nonzero(steps > 1.0) == 1 and steps.max() == pytest.approx(SEGMENT_GAP, abs=1e-9)
    else:
        assert steps.max() <= 2 / RATE + 1e-9


def test_wraps_losses_and_what_the_seq_says():
    # a wrap of the 32-bit us clock consistent with the seq is a step, not a jump
    pairs = [(k, round((2**32 / 1e6 - 15 + k / RATE) * 1e6) % 2**32) for k in range(600)]
    d = LineDecoder(0.0)
    out = d.feed(b"".join(line_bytes(pairs)))
    assert len(out) == 600 and d.stats.time_jumps == 0
    np.testing.assert_allclose(np.diff([s.t_acq for s in out]), 1 / RATE, atol=1e-9)
    # 200 lines lost: a 10 s step the seq accounts for is a loss, not a jump
    pairs = clean()
    d = LineDecoder(0.0)
    out = d.feed(b"".join(line_bytes(pairs[:AT] + pairs[AT + 200:])))
    assert (len(out), d.stats.lost, d.stats.time_jumps) == (400, 200, 0)
    # a reset just before the clock would have wrapped: the small forward step is not a wrap,
    # because the seq restarted
    pairs = [(k + 1000, round((2**32 / 1e6 - 0.5 + k / RATE) * 1e6) % 2**32) for k in range(10)]
    pairs += [(k, round((0.02 + k / RATE) * 1e6)) for k in range(10)]
    d = LineDecoder(0.0)
    out = d.feed(b"".join(line_bytes(pairs)))
    assert (len(out), d.stats.time_jumps, d.stats.lost) == (20, 1, 0)


def test_a_repeated_or_equal_stamp_is_never_a_second_sample_at_the_same_time():
    c = clean()[:20]
    c[10] = (c[10][0], c[9][1])                      # seq advances, stamp does not
    d = LineDecoder(0.0)
    out = d.feed(b"".join(line_bytes(c)))
    assert len(out) == 19 and d.stats.out_of_order == 1
    assert np.all(np.diff([s.t for s in out]) > 0)


def test_the_clock_policy_limits():
    clock = DeviceClock(1e6, 2**32, 2**16)
    assert clock.place(1_000_000, 0).kind == "sample"
    for k in range(1, 10):
        assert clock.place(1_000_000 + 50_000 * k, k).kind == "sample"
    assert clock.period == pytest.approx(0.05)
    last = 1_000_000 + 50_000 * 9
    assert clock.place(last + 50_000 - round(JITTER * 1e6) - 50_000, 10).kind == "late"   # within jitter
    assert clock.place(last - round(2 * JITTER * 1e6), 11).kind == "jump"                 # beyond it


class Autopilot:
    def __init__(self) -> None:
        self.mav = mavcommon.MAVLink(None, srcSystem=1, srcComponent=1)

    def highres(self, time_usec: int, y) -> bytes:
        buf = bytes(self.mav.highres_imu_encode(time_usec, y[3], y[4], y[5], y[0], y[1], y[2],
                                                0, 0, 0, 0, 0, 0, 0x3F, 0).pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) % 256
        return buf


def mavlink_frames(zero_at: int | None = AT, n: int = 600) -> list[bytes]:
    ap = Autopilot()
    y = values(n)
    return [ap.highres(0 if k == zero_at else round((T0 + k / RATE) * 1e6), y[k]) for k in range(n)]


def test_mavlink_time_usec_0_for_one_frame_is_dropped_not_placed_at_minus_the_delay():
    d = MavlinkDecoder(0.05)
    out = d.feed(b"".join(mavlink_frames()))
    t = np.array([s.t for s in out])
    assert len(out) == 599 and d.stats.out_of_order == 1 and d.stats.time_jumps == 0 and d.stats.lost == 0
    assert t.min() == T0 - 0.05 and np.all(np.diff(t) > 0)
    # a clock that starts at 0 is a clock, not a missing time
    d = MavlinkDecoder(0.0)
    ap = Autopilot()
    assert [s.t for s in d.feed(ap.highres(0, values(1)[0]) + ap.highres(50_000, values(1)[0]))] == [0.0, 0.05]


@pytest.mark.parametrize("name, shift, jumps", [("2 s backward", -2_000_000, 1), ("1 h forward", HOUR, 1)])
def test_mavlink_clock_jumps_start_a_segment(name, shift, jumps):
    ap = Autopilot()
    y = values(100)
    frames = [ap.highres(round((T0 + k / RATE) * 1e6) + (shift if k >= 50 else 0), y[k]) for k in range(100)]
    d = MavlinkDecoder(0.0)
    t = np.array([s.t for s in d.feed(b"".join(frames))])
    assert len(t) == 100 and d.stats.time_jumps == jumps and np.all(np.diff(t) > 0)
    assert time_breaks(t).tolist() == [50]


# --- swings never span a break ---------------------------------------------------------------------

def test_a_gap_ends_the_swing_and_detection_starts_afresh():
    _, s = beaver_swing(0)
    t = s.t.copy()
    t[AT:] += SEGMENT_GAP - 1 / RATE
    swings = detect_swings(ImuSeries(t, s.y))
    assert swings[0].reason == TIME_GAP and swings[0].t_end == t[AT - 1]
    assert all(not (w.t_start <= t[AT - 1] and w.t_end >= t[AT]) for w in swings)
    assert swings[1].t_start == t[AT]          # "already swinging" again from the segment's first sample
    assert detect_swings(s)[0].t_start == s.t[0] and len(detect_swings(s)) == 1   # unbroken: one swing


# --- through the pty: the recorder, its file, its status line, station fit ----------------------------

def record(tmp_path, chunks, name: str, driver: str = "line"):
    from station.io.presets import load_preset
    out = tmp_path / f"{name.replace(' ', '-')}.mcap"
    status, results = io.StringIO(), io.StringIO()
    with PtyDevice() as dev:
        summary = run_live(dev.port_name, load_preset("beaver"), driver=driver, out_path=out,
                           status_stream=status, result_stream=results, model="linear",
                           silence_timeout=1.0, on_ready=lambda: dev.play(chunks))
    return out, summary, status.getvalue()


@pytest.mark.parametrize("name", CASES)
def test_each_clock_fault_through_a_pty(tmp_path, name):
    fault, recorded, late, jumps = CASES[name]
    out, summary, status = record(tmp_path, line_bytes(fault(clean())), name)
    rec = read_recording(out)
    assert rec.complete and len(rec.series) == recorded == summary.samples
    t = rec.series.t
    assert np.all(np.diff(t) > 0) and t[0] == T0 - 0.05
    expected = {"bad": 0, "lost": 0, "duplicates": 0, "samples": recorded}
    expected |= {k: v for k, v in (("out_of_order", late), ("time_jumps", jumps)) if v}
    assert rec.counts == expected
    last_status = status.strip().splitlines()[-1]
    assert "lost 0" in last_status
    assert ("out of order 1" in last_status) == bool(late) and ("time jumps 1" in last_status) == bool(jumps)
    entries = summary.swings
    assert entries and all(e["status"] in ("fitted", "discarded") for e in entries)
    if jumps:
        [i] = time_breaks(t)
        assert i == AT
        assert all(not (e["t_start"] <= t[i - 1] and e["t_end"] >= t[i]) for e in entries)
        assert entries[0]["reason"] == TIME_GAP and entries[0]["t_end"] == t[i - 1]
        assert [e["status"] for e in entries] == ["fitted", "fitted"]
        assert max(e["t_end"] for e in entries) < t[-1] + 1e-9 < 60.0   # no +4295 s, no 1 h on the axis
        # a replay finds the same swings
        again = run_replay(out, status_stream=None, result_stream=None, model="linear")
        assert [(e["t_start"], e["t_end"], e["reason"]) for e in again.swings] == \
               [(e["t_start"], e["t_end"], e["reason"]) for e in entries]
    else:
        assert len(time_breaks(t)) == 0 and [e["status"] for e in entries] == ["fitted"]


def test_mavlink_time_usec_0_through_a_pty(tmp_path):
    out, summary, status = record(tmp_path, mavlink_frames(), "mavlink zero", driver="mavlink")
    rec = read_recording(out)
    t = rec.series.t
    assert len(t) == 599 and np.all(np.diff(t) > 0) and t.min() == T0 - 0.05
    assert rec.counts["out_of_order"] == 1 and "time_jumps" not in rec.counts
    assert "out of order 1" in status.strip().splitlines()[-1]


def test_station_fit_says_where_the_axis_breaks_and_never_fits_across(tmp_path, capsys):
    out, _, _ = record(tmp_path, line_bytes(two_s_back(clean())), "fit across")
    t = read_recording(out).series.t
    code = main(["fit", str(out), "--model", "linear", "--json"])
    _, err = capsys.readouterr()
    assert code == 0, err
    assert f"the time axis breaks 1 time(s), at t = {t[AT - 1]:.2f} - {t[AT]:.2f} s" in err
    assert "jumped or restarted 1 time(s)" in err
    code = main(["fit", str(out), "--model", "linear", "--from", "0", "--to", "40"])
    _, err = capsys.readouterr()
    assert code == 2 and "span the break" in err and "Traceback" not in err
    code = main(["fit", str(out), "--model", "linear", "--swing", "1", "--json"])
    _, err = capsys.readouterr()
    assert code == 0, err
    code = main(["diagnose", str(out), "--from", "10", "--to", "20"])
    _, err = capsys.readouterr()
    assert code == 2 and "span the break" in err


@settings(derandomize=True, max_examples=300, deadline=None, database=None)
@given(st.lists(st.tuples(st.integers(0, 2**16 - 1), st.integers(0, 2**32 - 1)), min_size=1, max_size=60),
       st.lists(st.tuples(st.integers(0, 59), st.integers(-3, 3), st.integers(-3_000_000, 3_000_000)),
                max_size=8))
def test_any_clock_and_seq_give_an_increasing_axis_and_every_line_is_accounted_for(random, edits):
    """Random lines, and a regular stream with random seq and clock edits: the axis always
    increases, and every line is a sample, a duplicate or out of order."""
    regular = [(k % 2**16, round((T0 + k / RATE) * 1e6)) for k in range(60)]
    for i, ds, dt in edits:
        regular[i] = ((regular[i][0] + ds) % 2**16, (regular[i][1] + dt) % 2**32)
    for pairs in (random, regular):
        d = LineDecoder(0.0)
        out = d.feed(b"".join(encode_line(s, t, (0.0,) * 6) for s, t in pairs))
        assert np.all(np.diff([s.t for s in out]) > 0)
        assert d.stats.lines_ok == len(out)
        assert len(out) + d.stats.duplicates + d.stats.out_of_order == len(pairs)
        assert d.stats.lost >= 0
