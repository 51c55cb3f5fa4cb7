"""Swing detection on synthetic rate signals: quiet start and push, already swinging, Enter,
swing_seconds, too-short swings, and the batch result equal to the incremental one."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from station.series import ImuSeries
from station.swings import (DECAYED, ENTER, STOPPED, SWING_SECONDS, DetectorOptions, Swing,
                            SwingDetector, detect_swings)

RATE = 20.0  # [Hz]


def signal(seconds: float, *, quiet: float = 10.0, push: float = 1.5, amplitude: float = 0.03,
           tau: float = 15.0, seed: int = 0) -> ImuSeries:
    """Rates [rad/s]: noise, then a push ramping up over `push` s, then a free swing decaying with tau [s].

    quiet = 0 and push = 0: swinging from the first sample.
    """
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * RATE)) / RATE
    t_free = quiet + push
    env = np.where(t < quiet, 0.0,
                   np.where(t < t_free, amplitude * (t - quiet) / max(push, 1e-9),
                            amplitude * np.exp(-(t - t_free) / tau)))
    y = np.full((t.size, 6), np.nan)
    y[:, 0] = 0.2 * env * np.sin(2 * np.pi * t / 5.5) + rng.normal(0, 1e-4, t.size)
    y[:, 1] = env * np.sin(2 * np.pi * t / 3.2) + rng.normal(0, 1e-4, t.size)
    y[:, 2] = 0.6 * env * np.cos(2 * np.pi * t / 5.5) + rng.normal(0, 1e-4, t.size)
    y[:, 3:] = [0.0, 0.0, -9.81]
    return ImuSeries(t, y)


def feed_all(series: ImuSeries, det: SwingDetector, enter_at: float | None = None):
    events = []
    for t, w in zip(series.t, series.y[:, :3]):
        if enter_at is not None and t >= enter_at and det.state == "swinging":
            det.mark_end()
            enter_at = None
        events += det.feed(t, w)
    return events + det.finish()


def test_a_push_after_a_quiet_start_starts_a_swing_after_the_transient_and_it_ends_when_decayed():
    s = signal(60.0)
    swings = detect_swings(s)
    assert len(swings) == 1
    sw = swings[0]
    assert sw.reason == DECAYED
    # the push ends at 11.5 s; the start waits until the amplitude has stopped rising sharply
    assert 11.5 <= sw.t_start <= 14.5
    # 25 % of the peak: about tau ln 4 = 21 s after the push, less the window's lag
    assert 28.0 <= sw.t_end <= 36.0


def test_the_events_say_push_started_ended_with_reasons():
    det = SwingDetector()
    kinds = [(e.kind, e.reason) for e in feed_all(signal(60.0), det)]
    assert kinds == [("push", "push"), ("started", "push"), ("ended", DECAYED)]
    assert det.floor == pytest.approx(DetectorOptions().noise_floor_min)  # 1e-4 noise: floor clamps


def test_already_swinging_at_the_start_starts_at_the_first_sample():
    s = signal(40.0, quiet=0.0, push=0.0, tau=1e9, seed=1)
    swings = detect_swings(s)
    assert swings == [Swing(0.0, float(s.t[-1]), STOPPED)]


def test_enter_ends_the_swing_at_the_next_sample_and_a_replay_with_the_mark_agrees():
    s = signal(60.0)
    det = SwingDetector()
    events = feed_all(s, det, enter_at=25.0)
    ended = [e for e in events if e.kind == "ended"]
    assert len(ended) == 1 and ended[0].reason == ENTER
    assert ended[0].swing.t_end == s.t[s.t >= 25.0][0]
    assert det.applied_marks == [ended[0].swing.t_end]
    assert detect_swings(s, marks=det.applied_marks) == [ended[0].swing]
    # after an Enter the detector waits for quiet: the decaying rest is no new swing
    assert [e.kind for e in events].count("started") == 1


def test_enter_when_no_swing_runs_is_ignored():
    s = signal(30.0)
    det = SwingDetector()
    det.mark_end()
    det.feed(s.t[0], s.y[0, :3])
    assert det.applied_marks == []


def test_swing_seconds_ends_the_swing():
    s = signal(60.0, tau=1e9)
    swings = detect_swings(s, DetectorOptions(swing_seconds=12.0))
    assert len(swings) == 1
    assert swings[0].reason == SWING_SECONDS
    assert swings[0].duration == pytest.approx(12.0, abs=1.0 / RATE + 1e-9)


def test_a_swing_shorter_than_the_minimum_is_discarded():
    s = signal(40.0, tau=2.0)
    det = SwingDetector()
    kinds = [e.kind for e in feed_all(s, det)]
    assert "discarded" in kinds and "ended" not in kinds
    assert detect_swings(s) == []


def test_quiet_data_hold_no_swing():
    assert detect_swings(signal(30.0, quiet=100.0)) == []


def test_a_second_push_after_quiet_is_a_second_swing():
    a = signal(45.0, tau=10.0, amplitude=0.02)
    b = signal(45.0, tau=10.0, amplitude=0.03, seed=2)
    y = np.concatenate([a.y, b.y])
    t = np.arange(y.shape[0]) / RATE
    swings = detect_swings(ImuSeries(t, y))
    assert len(swings) == 2
    assert swings[1].t_start > 45.0 + 11.5


def test_absent_rate_channels_are_taken_as_zero():
    s = signal(60.0)
    y = s.y.copy()
    y[:, 0] = np.nan
    assert len(detect_swings(ImuSeries(s.t, y))) == 1


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), quiet=st.floats(0.0, 12.0), tau=st.floats(3.0, 40.0),
       swing_seconds=st.one_of(st.none(), st.floats(5.0, 30.0)))
def test_batch_equals_incremental(seed, quiet, tau, swing_seconds):
    s = signal(50.0, quiet=quiet, push=1.5 if quiet else 0.0, tau=tau, seed=seed)
    opts = DetectorOptions(swing_seconds=swing_seconds)
    det = SwingDetector(opts)
    got = [e.swing for e in feed_all(s, det) if e.kind == "ended"]
    assert detect_swings(s, opts) == got


def test_bad_options_say_which():
    with pytest.raises(ValueError, match="end_fraction"):
        DetectorOptions(end_fraction=1.5)
    with pytest.raises(ValueError, match="swing_seconds"):
        DetectorOptions(swing_seconds=0.0)
