"""Acquisition throughput and latency: pty -> Reader -> LineDecoder -> MCAP -> swing detector -> Rerun.

    /work/venv/bin/python bench/acquisition.py [--samples 200000] [--rate 1000]

A writer thread pushes pre-encoded line-protocol lines into a pty master as fast as the pty takes
them; `station.live.session.run_live` reads the slave, decodes, writes the MCAP, detects swings and logs to
a Rerun save sink. Printed:
    decode only        LineDecoder.feed on the whole byte stream [samples/s]
    record only        RecordingWriter.write per sample [samples/s]
    pipeline           samples / wall time from the first byte to the recording closed, the pty
                       written as fast as it takes the bytes [samples/s]
    latency            from the Reader's read returning a line to that sample's Viz.log_samples
                       call: median and p99 [ms], with the device paced in real time (--rate, in
                       bursts every 10 ms like a USB adapter's latency timer; a saturated run
                       measures only its own backlog)
Goals: pipeline >= 20,000 samples/s, latency p99 < 20 ms. Benchmarks print; they assert nothing.
"""
from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from drivers.lineproto import LineDecoder, encode_line  # noqa: E402
from drivers.ptydevice import PtyDevice  # noqa: E402
from station.live.session import run_live  # noqa: E402
from station.io.recording import RecordingWriter  # noqa: E402
from station.io.presets import load_preset  # noqa: E402


def lines(n: int, rate: float, seed: int = 0) -> list[bytes]:
    """n lines of a quiet IMU at rate [Hz], then one line past the end (it stops the run)."""
    rng = np.random.default_rng(seed)
    y = rng.normal(0, 1e-4, (n, 6)) + [0, 0, 0, 0.05, -0.02, -9.81]
    out = [encode_line(k, round((k / rate + 0.05) * 1e6), y[k]) for k in range(n)]
    out.append(encode_line(n, round((n / rate + 10.0) * 1e6), y[0]))
    return out


def chunked(data: list[bytes], size: int = 16384) -> list[bytes]:
    blob = b"".join(data)
    return [blob[i:i + size] for i in range(0, len(blob), size)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=200_000)
    ap.add_argument("--rate", type=float, default=1000.0, help="device sample rate the lines are stamped at [Hz]")
    ap.add_argument("--paced-seconds", type=float, default=5.0, help="length of the paced latency run [s]")
    args = ap.parse_args()
    n, rate = args.samples, args.rate
    rig = load_preset("beaver")
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, {platform.python_implementation()} "
          f"{platform.python_version()}, {platform.platform()}")
    data = lines(n, rate)
    stream = b"".join(data)

    t0 = time.perf_counter()
    decoded = LineDecoder(rig.filter_delay).feed(stream)
    dt = time.perf_counter() - t0
    print(f"decode only   {len(decoded) / dt:10.0f} samples/s  ({len(decoded)} samples, {len(stream)} bytes)")

    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        with RecordingWriter(Path(d) / "w.mcap", rig) as w:
            for s in decoded:
                w.write(s.t, s.t_acq, s.values, s.seq)
        dt = time.perf_counter() - t0
        print(f"record only   {len(decoded) / dt:10.0f} samples/s")

        latency: list[float] = []
        started: list[float] = []
        with PtyDevice() as dev:
            def go():
                started.append(time.perf_counter())
                dev.play(chunked(data))
            summary = run_live(dev.port_name, rig, out_path=Path(d) / "live.mcap", seconds=n / rate + 1.0,
                               rerun_mode="save", rerun_target=str(Path(d) / "live.rrd"),
                               status_stream=None, result_stream=None, latency_log=latency, on_ready=go)
            dt = time.perf_counter() - started[0]
        lat = np.array(latency) * 1e3
        print(f"pipeline      {summary.samples / dt:10.0f} samples/s  ({summary.samples} samples in {dt:.2f} s, "
              f"stop: {summary.stop_reason}, counts {summary.counts}; saturated latency median "
              f"{np.median(lat):.0f} ms is backlog)")

        m = int(args.paced_seconds * rate)
        paced = lines(m, rate, seed=1)
        burst = max(1, int(rate * 0.01))
        latency = []
        with PtyDevice() as dev:
            def play():
                t_start = time.perf_counter()
                for i in range(0, len(paced), burst):
                    wait = t_start + i / rate - time.perf_counter()
                    if wait > 0:
                        time.sleep(wait)   # the device's own clock
                    dev.write(b"".join(paced[i:i + burst]))
            import threading
            summary = run_live(dev.port_name, rig, out_path=Path(d) / "paced.mcap", seconds=m / rate + 1.0,
                               rerun_mode="save", rerun_target=str(Path(d) / "paced.rrd"),
                               status_stream=None, result_stream=None, latency_log=latency,
                               on_ready=lambda: threading.Thread(target=play, daemon=True).start())
        lat = np.array(latency) * 1e3
        print(f"latency       median {np.median(lat):.2f} ms, p99 {np.percentile(lat, 99):.2f} ms, "
              f"max {lat.max():.2f} ms  ({summary.samples} samples paced at {rate:g} Hz; "
              f"read return -> Viz.log_samples, save sink)")
        print("goals: >= 20000 samples/s, p99 < 20 ms")


if __name__ == "__main__":
    main()
