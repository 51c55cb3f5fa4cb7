"""Endless swings and memory (issue 8, item 4): a swing has a maximum length, after which it is closed
and fitted and a new one starts; the pipeline's memory does not grow with the session; `station list`
reads a finished recording's summary instead of decoding every message."""
from __future__ import annotations

import itertools
import math
import tracemalloc
from concurrent.futures import Future

import numpy as np
from click.testing import CliRunner

from drivers.sample import ImuSample
from station.cli import cli as standalone_cli
from station.errors import FitError
from station.io.presets import load_preset
from station.io.recording import RecordingWriter, read_recording
from station.swings import SwingDetector
from station.viz import open_sink


class _NoFits:
    """A fitter that fails every fit at once: these tests are about the samples, not the fits."""

    def __init__(self) -> None:
        self.sizes: list[int] = []

    def submit(self, series, rig, model, diagnose) -> Future:
        self.sizes.append(len(series))
        f: Future = Future()
        f.set_exception(FitError("not fitted in this test"))
        return f

    def prestart(self, rig=None, model=None) -> None:
        pass

    def abandon(self) -> None:
        pass


def endless(rate: float, n: int, k0: int = 0):
    """n samples of a swing that never decays (rates 0.05 rad/s, period 3 s), at rate [Hz]."""
    for k in range(k0, k0 + n):
        t = k / rate
        w = 0.05 * math.sin(2 * math.pi * t / 3.0)
        yield ImuSample(k, t + 0.05, t, (0.001 * w, w, 0.0, 0.1 * w, 0.0, -9.81))


def feed(pipe, samples, batch: int = 256) -> None:
    """Samples to the pipeline in batches, housekeeping between them, as a live run or replay does."""
    it = iter(samples)
    while rows := list(itertools.islice(it, batch)):
        pipe.process(rows)
        pipe.tick(force_viz=True)


def _pipeline(tmp_path, fitter):
    from station.live.pipeline import Pipeline
    from station.live.status import StatusLine
    viz = open_sink("off", None, fallback_path=tmp_path / "x.rrd")
    return Pipeline(load_preset("beaver"), None, SwingDetector(), viz, None, StatusLine(None), None,
                    fitter=fitter)


def test_an_endless_swing_is_cut_at_the_maximum_length_and_the_next_one_starts(tmp_path):
    from station.live.pipeline import MAX_SWING_S
    rate = 20.0
    fitter = _NoFits()
    pipe = _pipeline(tmp_path, fitter)
    n = int(2.6 * MAX_SWING_S * rate)
    feed(pipe, endless(rate, n))
    pipe.finish()
    swings = pipe.entries
    assert [e["reason"] for e in swings] == ["max_length", "max_length", "stopped"]
    for e in swings[:2]:
        assert e["t_end"] - e["t_start"] <= MAX_SWING_S + 1e-9
    for a, b in zip(swings, swings[1:]):   # no sample is left out between two parts
        assert 0 < b["t_start"] - a["t_end"] <= 1.0 / rate + 1e-9
    assert sum(e["samples"] for e in swings) == n
    assert fitter.sizes == [e["samples"] for e in swings]


def test_a_swing_also_ends_at_the_maximum_sample_count(tmp_path):
    from station.live.pipeline import MAX_SWING_S, MAX_SWING_SAMPLES
    rate = 1000.0
    assert MAX_SWING_SAMPLES < MAX_SWING_S * rate
    fitter = _NoFits()
    pipe = _pipeline(tmp_path, fitter)
    feed(pipe, endless(rate, MAX_SWING_SAMPLES + 5000))
    pipe.finish()
    assert pipe.entries[0]["reason"] == "max_length"
    assert pipe.entries[0]["samples"] == MAX_SWING_SAMPLES
    assert fitter.sizes[0] == MAX_SWING_SAMPLES


def test_the_pipeline_memory_does_not_grow_with_the_session(tmp_path):
    """Three times the samples of a maximum swing: what the pipeline holds stays that of one swing."""
    from station.live.pipeline import MAX_SWING_SAMPLES
    rate = 1000.0
    pipe = _pipeline(tmp_path, _NoFits())
    n = MAX_SWING_SAMPLES
    feed(pipe, endless(rate, 2000))           # warm-up: the first allocations of every structure
    tracemalloc.start()
    try:
        feed(pipe, endless(rate, n, 2000))
        one, _ = tracemalloc.get_traced_memory()
        feed(pipe, endless(rate, 2 * n, 2000 + n))
        three, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    per_sample = 8 * 8   # [bytes] t, t_acq and six values, as float64
    assert three - one < 0.5 * n * per_sample, (one, three)
    assert peak < 2 * n * per_sample + 8e6, peak   # one swing and the last 10 s, plus change
    pipe.finish()


def test_list_reads_a_finished_recording_from_its_summary(tmp_path, monkeypatch):
    rig = load_preset("beaver")
    done = tmp_path / "a.mcap"
    with RecordingWriter(done, rig, {"load_condition": "A"}) as w:
        for s in endless(100.0, 3000):
            w.write(s.t, s.t_acq, s.values, s.seq)
        w.set_counts(bad=2, lost=1, duplicates=0)
    unfinished = tmp_path / "b.mcap"
    w = RecordingWriter(unfinished, rig, {"load_condition": "B"})
    for s in endless(100.0, 500):
        w.write(s.t, s.t_acq, s.values, s.seq)
    w.flush()    # left open: as after SIGKILL
    full = read_recording(done)
    expected = (f"a.mcap  load A  pitch - deg  yaw - deg  {len(full.series)} samples  "
                f"{full.series.t[-1] - full.series.t[0]:.1f} s  complete  bad 2 lost 1")
    import station.io.recording as recording_io
    calls: list = []
    real = recording_io.read_recording

    def counting(path, *a, **k):
        calls.append(path)
        return real(path, *a, **k)

    monkeypatch.setattr(recording_io, "read_recording", counting)
    result = CliRunner().invoke(standalone_cli, ["list", str(tmp_path)])
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    assert expected in lines, result.stdout
    assert any(l.startswith("b.mcap  load B") and "500 samples" in l and "UNFINISHED" in l for l in lines)
    # only the unfinished file had to be decoded message by message
    assert [str(p) for p in calls] == [str(unfinished)]


class _LaterFits(_NoFits):
    """A fitter whose fits the test finishes itself."""

    def __init__(self) -> None:
        super().__init__()
        self.futures: list[Future] = []

    def submit(self, series, rig, model, diagnose) -> Future:
        if self.futures:   # only the first fit waits for the test
            return super().submit(series, rig, model, diagnose)
        self.sizes.append(len(series))
        f: Future = Future()
        self.futures.append(f)
        return f


def test_a_finished_fit_wakes_the_recorders_loop_and_its_line_comes_before_the_fits_file(tmp_path):
    """The live loop waits up to 50 ms for samples: a fit's end calls Pipeline.wake, so the loop
    collects it at once; the result line is printed before the fits file is written (its fsync)."""
    import io
    from station.live.pipeline import MAX_SWING_S, Pipeline
    from station.live.status import StatusLine
    fitter = _LaterFits()
    out = io.StringIO()
    fits = tmp_path / "fits.json"
    viz = open_sink("off", None, fallback_path=tmp_path / "x.rrd")
    pipe = Pipeline(load_preset("beaver"), None, SwingDetector(), viz, fits, StatusLine(None), out, fitter=fitter)
    woken = []
    pipe.wake = lambda: woken.append(len(out.getvalue()))
    feed(pipe, endless(20.0, int(1.2 * MAX_SWING_S * 20.0)))   # one swing cut at the maximum length
    assert len(fitter.futures) == 1 and not woken
    seen = {}
    import station.live.pipeline as pipeline_module
    original = pipeline_module.write_fits

    def spy(path, entries):
        seen["line printed first"] = bool(out.getvalue())
        return original(path, entries)

    pipeline_module.write_fits = spy
    try:
        fitter.futures[0].set_exception(FitError("not fitted in this test"))
        assert woken == [0]            # called as the fit ended, before anything was printed
        pipe.tick()
    finally:
        pipeline_module.write_fits = original
    assert "not fitted in this test" in out.getvalue() and seen == {"line printed first": True}
    pipe.finish()
