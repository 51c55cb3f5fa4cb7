"""Benchmark: the live station while it fits: read-to-viewer latency during fits, and how soon a
swing's result is printed after its end.

`station.live.session.run_live` records the simulated Beaver device (sim://beaver, paced in real
time, speed 1) with the swing coach on and fits every swing as it ends, exactly as
`station record` does: the fits and the coach run in processes of their own (station.live.fitter)
beside the recorder, the viewer gets a Rerun save sink. Each run's swing is cut every
--swing-seconds, so the next swing is recorded while the previous one is fitted. Printed per line
rate:

    latency while fitting   read return -> Viz.log_samples of the samples logged while a fit ran
                            or waited: median, p99, max [ms]  (goal p99 < 20 ms)
    latency overall         the same for every sample
    result delay            per swing, from its end being detected to its result line [s]
                            (goal <= 0.3 s)

with the machine, BLAS and kernel threads, load and date. Benchmarks print; they assert nothing.

    python bench/live_latency.py [--rates 20,200] [--seconds 65] [--swing-seconds 30] [--model NAME]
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

from station.io.presets import load_preset  # noqa: E402
from station.live.session import run_live  # noqa: E402


def _ms(a) -> str:
    a = np.asarray(a, float) * 1e3
    if not a.size:
        return "none"
    return f"median {np.median(a):.2f} ms, p99 {np.percentile(a, 99):.2f} ms, max {a.max():.2f} ms ({a.size} samples)"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rates", default="20,200", help="line rates [Hz], comma-separated")
    ap.add_argument("--seconds", type=float, default=65.0, help="length of each run [s] (device time = wall time)")
    ap.add_argument("--swing-seconds", type=float, default=30.0, help="a swing ends after this long [s]")
    ap.add_argument("--model", default=None, help="the fits' model (default: the station's default for the rig)")
    args = ap.parse_args()
    from threadpoolctl import threadpool_info
    import numba
    from station.estimation import default_model
    rig = load_preset("beaver")
    model = args.model or default_model(rig)
    blas = sorted({i["num_threads"] for i in threadpool_info() if i.get("user_api") == "blas"})
    print(f"machine: {platform.machine()} {os.cpu_count()} cores, {platform.python_implementation()} "
          f"{platform.python_version()}, numpy {np.__version__}; BLAS threads {blas}, kernel threads "
          f"{numba.get_num_threads()}; date {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; "
          f"load average {os.getloadavg()[0]:.2f}; model {model}")
    for rate in (float(r) for r in args.rates.split(",") if r.strip()):
        latency: list[float] = []
        with tempfile.TemporaryDirectory() as d:
            url = f"sim://beaver?speed=1&rate={rate:g}&seconds={args.seconds + 5:g}&seed=1"
            t0 = time.perf_counter()
            summary = run_live(url, rig, out_path=Path(d) / "live.mcap", seconds=args.seconds,
                               swing_seconds=args.swing_seconds, model=model, rerun_mode="save",
                               rerun_target=str(Path(d) / "live.rrd"), status_stream=None, result_stream=None,
                               latency_log=latency)
            wall = time.perf_counter() - t0
            fitted = [e for e in summary.swings if e.get("status") == "fitted"]
            again = []
            if fitted:   # the same fits in this process, for the share of the delay that is the fit
                from station.estimation import fit
                from station.io.recording import read_recording
                rec = read_recording(Path(d) / "live.mcap")
                for e in fitted:
                    part = rec.series.window(e["t_start"], e["t_end"])
                    fit(part, rec.rig, model=model)   # the kernels loaded, as in the warm fit process
                    f0 = time.perf_counter()
                    res = fit(part, rec.rig, model=model)
                    again.append((time.perf_counter() - f0, res.iterations))
        print(f"[{rate:g} Hz, {args.seconds:g} s paced, swings cut at {args.swing_seconds:g} s] {summary.samples} "
              f"samples in {wall:.1f} s, {len(summary.swings)} swings, {len(fitted)} fitted, stop: "
              f"{summary.stop_reason}; load average {os.getloadavg()[0]:.2f}")
        print(f"  latency while fitting: {_ms(summary.latency_fitting)}  (goal p99 < 20 ms)")
        print(f"  latency overall:       {_ms(latency)}")
        delays = ", ".join(f"{x:.3f} s" for x in summary.result_delays) or "none"
        print(f"  result delay per swing (end detected -> result line): {delays}  (goal <= 0.3 s)")
        if again:
            print("  the same fits again in this process, warm, nothing else running: "
                  + ", ".join(f"{w:.2f} s ({n} iterations)" for w, n in again))


if __name__ == "__main__":
    main()
