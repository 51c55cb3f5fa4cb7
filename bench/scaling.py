"""Benchmark: how a fit's time and memory grow with the record's length and the number of swings.

Each size runs in a fresh subprocess (so one size's allocations cannot hide another's), which
simulates the Beaver swing (the linear physics, cached under --cache), compiles the kernels on a
short fit, then fits the swing once timed and once under tracemalloc:

    peak traced [MB]   the largest memory numpy and Python held during the fit, above what was
                       held before it (tracemalloc; independent of the machine's load)
    peak RSS [MB]      the process's peak resident set (resource.getrusage), for the base

The slopes are least-squares lines through the sizes: memory [KB per sample] and time [s per
sample] against the samples fitted, and time [s per swing] against the swings of a joint fit.
Goal (issue 9): at most 1 KB per sample beyond the base, cost linear in samples. Time depends
on the machine's load (2 cores, shared), printed beside it; memory does not.

    python bench/scaling.py [--model NAME] [--rates 20,100,200] [--seconds 30,120,600,1800]
                            [--swings 1,2,4,8,16] [--max-samples N]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

CHILD = r"""
import json, resource, sys, time, tracemalloc
from dataclasses import replace
from pathlib import Path
import numpy as np
from station.estimation import fit, fit_joint
from station.io.presets import load_preset, preset_truth
from station.series import ImuSeries
from station.simulation import simulate

model, seconds, rate, swings, cache = sys.argv[1], float(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
rig = load_preset("beaver")
truth = preset_truth("beaver")

def swing(seed):
    path = Path(cache) / f"beaver-{seconds:g}s-{rate:g}Hz-{seed}.npz"
    if path.exists():
        z = np.load(path)
        return ImuSeries(t=z["t"], y=z["y"])
    s = simulate(rig, replace(truth, rate=rate), seed=seed, seconds=seconds)
    np.savez(path, t=s.t, y=s.y)
    return ImuSeries(t=s.t, y=s.y)

data = [(swing(k + 1), rig) for k in range(swings)]
fit(swing(1) if seconds <= 30 else ImuSeries(t=data[0][0].t[:int(20 * rate)], y=data[0][0].y[:int(20 * rate)]),
    rig, model=model)  # compile / load the kernels

def run():
    return fit(data[0][0], rig, model=model) if swings == 1 else fit_joint(data, model)

t0 = time.perf_counter(); c0 = time.process_time()
res = run()
wall, cpu = time.perf_counter() - t0, time.process_time() - c0
tracemalloc.start()
before = tracemalloc.get_traced_memory()[0]
tracemalloc.reset_peak()
res = run()
peak = tracemalloc.get_traced_memory()[1] - before
tracemalloc.stop()
first = res if swings == 1 else res[0]
print(json.dumps(dict(samples=sum(len(s) for s, _ in data), wall=wall, cpu=cpu, peak=peak,
                      rss=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
                      free=len(first.sigma), iterations=first.iterations, load=os.getloadavg()[0])))
""".replace("import json, resource", "import json, os, resource")


def measure(model: str, seconds: float, rate: float, swings: int, cache: Path) -> dict:
    """One size, in a fresh interpreter: the child's JSON line."""
    out = subprocess.run([sys.executable, "-c", CHILD, model, str(seconds), str(rate), str(swings), str(cache)],
                         capture_output=True, text=True, check=False)
    if out.returncode != 0:
        raise SystemExit(f"size {seconds:g} s at {rate:g} Hz x {swings}: the child failed:\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def slope(x, y) -> tuple[float, float]:
    """Least-squares line y = a + b x: (a, b)."""
    b, a = np.polyfit(np.asarray(x, float), np.asarray(y, float), 1)
    return float(a), float(b)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="linear+nonlinear-kinematics+arm-dynamics")
    ap.add_argument("--rates", default="20,100,200", help="sample rates [Hz]")
    ap.add_argument("--seconds", default="30,120,600,1800", help="record lengths [s]")
    ap.add_argument("--swings", default="1,2,4,8,16", help="swings of 30 s at 20 Hz in a joint fit ('' to skip)")
    ap.add_argument("--max-samples", type=int, default=400_000, help="skip sizes above this many samples")
    ap.add_argument("--cache", default="/tmp/station-scaling", help="simulated swings are kept here")
    args = ap.parse_args()
    cache = Path(args.cache)
    cache.mkdir(parents=True, exist_ok=True)
    threads = {k: os.environ.get(k, "unset") for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "NUMBA_NUM_THREADS")}
    print(f"machine: {platform.machine()} {os.cpu_count()} cores, Python {platform.python_version()}, "
          f"numpy {np.__version__}; threads {threads}")
    print(f"date: {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; model {args.model}; load average "
          f"{os.getloadavg()[0]:.2f} at start")
    print(f"{'length':>8} {'rate':>7} {'samples':>8} {'free':>5} {'iter':>5} {'wall':>8} {'cpu':>8} "
          f"{'peak traced':>12} {'per sample':>11} {'peak RSS':>9} {'load':>5}")
    rows = []
    for rate in (float(r) for r in args.rates.split(",") if r):
        for seconds in (float(s) for s in args.seconds.split(",") if s):
            if seconds * rate > args.max_samples:
                print(f"{seconds:7g}s {rate:5g}Hz  skipped ({seconds * rate:.0f} samples > --max-samples)")
                continue
            r = measure(args.model, seconds, rate, 1, cache)
            rows.append(r)
            print(f"{seconds:7g}s {rate:5g}Hz {r['samples']:8d} {r['free']:5d} {r['iterations']:5d} "
                  f"{r['wall']:7.2f}s {r['cpu']:7.2f}s {r['peak'] / 1e6:10.1f}MB "
                  f"{r['peak'] / r['samples'] / 1e3:8.2f}KB {r['rss'] / 1e6:7.0f}MB {r['load']:5.2f}", flush=True)
    if len(rows) >= 2:
        n = [r["samples"] for r in rows]
        a_m, b_m = slope(n, [r["peak"] for r in rows])
        _, b_c = slope(n, [r["cpu"] for r in rows])
        _, b_w = slope(n, [r["wall"] for r in rows])
        print(f"memory slope: {b_m / 1e3:.3f} KB per sample (intercept {a_m / 1e6:.1f} MB; goal <= 1 KB per "
              f"sample): {'met' if b_m <= 1e3 else 'NOT met'}")
        print(f"time slope: {b_c * 1e6:.2f} us CPU per sample, {b_w * 1e6:.2f} us wall per sample "
              f"(load average {os.getloadavg()[0]:.2f})")
        ratio = [r["cpu"] / r["samples"] for r in rows]
        print(f"CPU per sample from the smallest to the largest size: {min(ratio) * 1e6:.2f} .. "
              f"{max(ratio) * 1e6:.2f} us (linear cost: the two stay close)")
    swings = [int(k) for k in args.swings.split(",") if k]
    if swings:
        print(f"joint fit, swings of 30 s at 20 Hz ({args.model}):")
        jrows = []
        for k in swings:
            r = measure(args.model, 30.0, 20.0, k, cache)
            jrows.append((k, r))
            print(f"  {k:3d} swings {r['samples']:7d} samples  wall {r['wall']:7.2f} s  cpu {r['cpu']:7.2f} s  "
                  f"peak traced {r['peak'] / 1e6:8.1f} MB  load {r['load']:.2f}", flush=True)
        if len(jrows) >= 2:
            _, b = slope([k for k, _ in jrows], [r["cpu"] for _, r in jrows])
            lk = np.log([k for k, _ in jrows])
            _, e = slope(lk, np.log([r["cpu"] for _, r in jrows]))
            _, bm = slope([k for k, _ in jrows], [r["peak"] for _, r in jrows])
            print(f"  time slope: {b:.3f} s CPU per swing; log-log exponent {e:.2f} (1 = linear); "
                  f"memory slope {bm / 1e6:.1f} MB per swing")


if __name__ == "__main__":
    main()
