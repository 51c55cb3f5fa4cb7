"""Benchmark: how a fit's time and memory grow with the record's length and the number of swings.

Each size runs in a fresh subprocess (so one size's allocations cannot hide another's), which
simulates the Beaver swing (cached under --cache) in the physics the model describes (--physics auto:
the exact physics with the rig file's arms for a model with nonlinear-kinematics, the default; the
linear physics for the linear model; fitting a model to another model's physics leaves a coherent
misfit that a long record's Gauss-Newton iterations creep along), compiles the kernels on a short
fit, then fits the swing once, timed, with its peak memory:

    peak [MB]          the fit's peak resident set above what the process held before it (VmHWM
                       reset through /proc/self/clear_refs after the kernels are loaded: it counts
                       the compiled kernels' own arrays too, which tracemalloc does not see)
    base [MB]          what the process held before the fit (interpreter, libraries, kernels)

The slopes are least-squares lines through the sizes: memory [KB per sample] and time [s per
sample] against the samples fitted, and time [s per swing] against the swings of a joint fit.
Goal (issue 9): at most 1 KB per sample beyond the base, cost linear in samples (the slope over the
sizes of at least SATURATED samples, where the fixed budgets are full, is printed too). Time depends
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
from station.simulation.exact import simulate_exact

model, seconds, rate, swings, cache = sys.argv[1], float(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
physics = sys.argv[6]
rig = load_preset("beaver")
truth = preset_truth("beaver")

def swing(seed):
    path = Path(cache) / f"beaver-{physics}-{seconds:g}s-{rate:g}Hz-{seed}.npz"
    if path.exists():
        z = np.load(path)
        return ImuSeries(t=z["t"], y=z["y"])
    if physics == "exact":
        s = simulate_exact(rig, replace(truth, rate=rate), {"arm-dynamics": None} if rig.arm_mass else {},
                           seed=seed, seconds=seconds)
    else:
        s = simulate(rig, replace(truth, rate=rate), seed=seed, seconds=seconds)
    np.savez(path, t=s.t, y=s.y)
    return ImuSeries(t=s.t, y=s.y)

data = [(swing(k + 1), rig) for k in range(swings)]
# compile / load the kernels on a short record (every k-th sample of the first 30 s: at most 600
# samples), so that the fit measured next starts from a small heap
k = max(1, int(round(rate / 20.0)))
n30 = int(min(30.0, seconds) * rate)
fit(ImuSeries(t=data[0][0].t[:n30:k], y=data[0][0].y[:n30:k]), rig, model=model)

def run():
    return fit(data[0][0], rig, model=model) if swings == 1 else fit_joint(data, model)

def status(key):
    for line in open("/proc/self/status"):
        if line.startswith(key):
            return int(line.split()[1]) * 1024
    return 0

# the peak resident set of the fit above what the process held before it: VmHWM reset (clear_refs
# 5, Linux) after the kernels are loaded; resident memory counts what tracemalloc cannot see (the
# compiled kernels' own arrays) and costs the fit nothing (tracemalloc slows it several times)
try:
    with open("/proc/self/clear_refs", "w") as f:
        f.write("5")
    reset = True
except OSError:
    reset = False
base = status("VmRSS")
t0 = time.perf_counter(); c0 = time.process_time()
res = run()
wall, cpu = time.perf_counter() - t0, time.process_time() - c0
peak = status("VmHWM") - base if reset else float("nan")
first = res if swings == 1 else res[0]
print(json.dumps(dict(samples=sum(len(s) for s, _ in data), wall=wall, cpu=cpu, peak=peak, base=base,
                      rss=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
                      free=len(first.sigma), iterations=first.iterations, load=os.getloadavg()[0])))
""".replace("import json, resource", "import json, os, resource")


SATURATED = 10_000
"""Samples beyond which a fit's fixed budgets are full: the block temporaries (STEP_BYTES, 32 MB,
reached at ~2,600 samples with 26 parameters) and the sensitivities a short record keeps for its
coloured-residual correction (RETAIN_BYTES, 8 MB, up to ~6,400 samples). Below it the peak grows
faster than the per-sample cost while these fill; the slope above it is the cost per sample."""


def physics_of(model: str, physics: str) -> str:
    """--physics auto: the physics the model describes (station.io.presets.model_physics)."""
    from station.io.presets import model_physics
    return model_physics(model) if physics == "auto" else physics


def measure(model: str, seconds: float, rate: float, swings: int, cache: Path, physics: str) -> dict:
    """One size, in a fresh interpreter: the child's JSON line."""
    out = subprocess.run([sys.executable, "-c", CHILD, model, str(seconds), str(rate), str(swings), str(cache),
                          physics],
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
    ap.add_argument("--physics", choices=["auto", "exact", "linear"], default="auto",
                    help="the simulated swings' physics (auto: the one the model describes)")
    args = ap.parse_args()
    physics = physics_of(args.model, args.physics)
    cache = Path(args.cache)
    cache.mkdir(parents=True, exist_ok=True)
    import numba
    import station.model  # noqa: F401 - the station's thread limits, as in the children
    from threadpoolctl import threadpool_info
    threads = {"BLAS": sorted({i["num_threads"] for i in threadpool_info() if i.get("user_api") == "blas"}),
               "kernels": numba.get_num_threads()}
    print(f"machine: {platform.machine()} {os.cpu_count()} cores, Python {platform.python_version()}, "
          f"numpy {np.__version__}; threads {threads}")
    print(f"date: {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; model {args.model}, {physics} physics; load average "
          f"{os.getloadavg()[0]:.2f} at start")
    print(f"{'length':>8} {'rate':>7} {'samples':>8} {'free':>5} {'iter':>5} {'wall':>8} {'cpu':>8} "
          f"{'peak':>10} {'per sample':>11} {'base':>7} {'load':>5}")
    rows = []
    for rate in (float(r) for r in args.rates.split(",") if r):
        for seconds in (float(s) for s in args.seconds.split(",") if s):
            if seconds * rate > args.max_samples:
                print(f"{seconds:7g}s {rate:5g}Hz  skipped ({seconds * rate:.0f} samples > --max-samples)")
                continue
            r = measure(args.model, seconds, rate, 1, cache, physics)
            rows.append(r)
            print(f"{seconds:7g}s {rate:5g}Hz {r['samples']:8d} {r['free']:5d} {r['iterations']:5d} "
                  f"{r['wall']:7.2f}s {r['cpu']:7.2f}s {r['peak'] / 1e6:10.1f}MB "
                  f"{r['peak'] / r['samples'] / 1e3:8.2f}KB {r['base'] / 1e6:5.0f}MB {r['load']:5.2f}", flush=True)
    if len(rows) >= 2:
        n = [r["samples"] for r in rows]
        a_m, b_m = slope(n, [r["peak"] for r in rows])
        _, b_c = slope(n, [r["cpu"] for r in rows])
        _, b_w = slope(n, [r["wall"] for r in rows])
        print(f"memory slope: {b_m / 1e3:.3f} KB per sample (intercept {a_m / 1e6:.1f} MB; goal <= 1 KB per "
              f"sample): {'met' if b_m <= 1e3 else 'NOT met'}")
        big = [r for r in rows if r["samples"] >= SATURATED]
        if len(big) >= 2:
            a_s, b_s = slope([r["samples"] for r in big], [r["peak"] for r in big])
            print(f"memory slope over the sizes of at least {SATURATED} samples (the fixed budgets full): "
                  f"{b_s / 1e3:.3f} KB per sample (intercept {a_s / 1e6:.1f} MB; goal <= 1 KB per sample): "
                  f"{'met' if b_s <= 1e3 else 'NOT met'}")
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
            r = measure(args.model, 30.0, 20.0, k, cache, physics)
            jrows.append((k, r))
            goal = "  (goal for 8 swings: <= 0.2 s)" if k == 8 else ""
            print(f"  {k:3d} swings {r['samples']:7d} samples  {r['iterations']:3d} iterations  wall {r['wall']:7.2f} s  "
                  f"cpu {r['cpu']:7.2f} s  peak {r['peak'] / 1e6:8.1f} MB  load {r['load']:.2f}{goal}", flush=True)
        if len(jrows) >= 2:
            _, b = slope([k for k, _ in jrows], [r["cpu"] for _, r in jrows])
            lk = np.log([k for k, _ in jrows])
            _, e = slope(lk, np.log([r["cpu"] for _, r in jrows]))
            _, bm = slope([k for k, _ in jrows], [r["peak"] for _, r in jrows])
            print(f"  time slope: {b:.3f} s CPU per swing; log-log exponent {e:.2f} (1 = linear); "
                  f"memory slope {bm / 1e6:.1f} MB per swing")


if __name__ == "__main__":
    main()
