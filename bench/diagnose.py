"""Benchmark of the diagnosis: detection and false-alarm rates, and the bias before and after.

For each hypothesis, swings of the Beaver rig (arms not in the rig file) are simulated with the
exact physics and the effect hidden in them, at two amplitudes and several seeds; the diagnosis
starts from the station's default model (the paper's linear model for nonlinear-kinematics) and is
not told what was hidden. Printed per effect and amplitude: how often the base model was rejected,
how often the hidden effect was accepted first, the inertia estimates' error before and after
(in % and in sigma) and how often the final residuals were white. The negative control simulates
the default model's own physics (the exact equations, nothing hidden) over 40 seeds: how often
some extension is accepted (the goal: in at most 5 % of them).

    python bench/diagnose.py [--seeds 3] [--control 40] [--only NAME ...]

Prints the machine, the BLAS threads and the load first.
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from station.diagnosis.engine import diagnose  # noqa: E402
from station.io.presets import load_preset, preset_truth  # noqa: E402
from station.simulation.exact import effect_truth, simulate_exact  # noqa: E402

NAMES = ("r", "Iy_B", "Iz_B")
# effect -> (amplitudes as simulator values, the base model)
CASES: dict[str, tuple[tuple, str | None]] = {
    "nonlinear-kinematics": ((0.5, 1.0), "linear"),      # amplitude = the push
    "arm-dynamics": ((15.0, 30.0), None),
    "lateral-friction": ((5e-4, 1e-3), None),
    "viscous-damping": ((3e-3, 1e-2), None),
    "gyro-scale": (({"q": 1.01}, 1.03), None),
    "accel-scale": (({"ax": 0.98}, 1.02), None),
    "time-offset": ((0.02, 0.04), None),
    "accel-bias": (({"ay": 0.02}, {"ax": 0.01, "ay": 0.01, "az": 0.01}), None),
    "clock-rate": ((0.01, 0.02), None),
    "pendulum-length": ((0.05, 0.1), None),
}


def machine() -> str:
    from threadpoolctl import threadpool_info
    blas = ", ".join(f"{i['internal_api']} {i['num_threads']} thread(s)" for i in threadpool_info()
                     if i.get("user_api") == "blas")
    load = os.getloadavg() if hasattr(os, "getloadavg") else ("n/a",)
    return (f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
            f"numpy {np.__version__}; BLAS: {blas or 'unknown'}; load average {load[0]:.2f}")


def rig_and_truth():
    rig = dataclasses.replace(load_preset("beaver"), arm_mass=None)
    return rig, preset_truth("beaver")


def run_case(effect: str, amplitude, seed: int, base: str | None):
    """(diagnosis, true values, seconds) of one hidden-effect swing."""
    rig, truth = rig_and_truth()
    if effect == "nonlinear-kinematics":
        series = simulate_exact(rig, truth, {}, seed=seed, push=float(amplitude))
        tv = effect_truth(rig, truth, {})
        tv = {k: (v * float(amplitude) if k.endswith("_0") else v) for k, v in tv.items()}
    else:
        series = simulate_exact(rig, truth, {effect: amplitude}, seed=seed)
        tv = effect_truth(rig, truth, {effect: amplitude})
    t0 = time.perf_counter()
    d = diagnose(series, rig, base)
    return d, tv, time.perf_counter() - t0


def errors(res, tv):
    return {n: (100 * (res.params[n].value / tv[n] - 1), (res.params[n].value - tv[n]) / res.sigma[n]) for n in NAMES}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3, help="seeds per effect and amplitude")
    ap.add_argument("--control", type=int, default=40, help="seeds of the negative control")
    ap.add_argument("--only", nargs="*", default=None, help="effects to run (default: all)")
    args = ap.parse_args(argv)
    print(f"bench/diagnose.py on {machine()}")
    print(f"{'effect':22s} {'amplitude':>22s}  rejected  first  white   "
          + "  ".join(f"{n + ' before':>15s} {n + ' after':>15s}" for n in NAMES) + "   s/diagnosis")
    for effect, (amps, base) in CASES.items():
        if args.only and effect not in args.only:
            continue
        for amp in amps:
            rej = first = white = 0
            before = {n: [] for n in NAMES}
            after = {n: [] for n in NAMES}
            secs = []
            for seed in range(args.seeds):
                d, tv, dt = run_case(effect, amp, 100 + seed, base)
                secs.append(dt)
                rej += d.rejected_base
                first += bool(d.accepted) and d.accepted[0] == effect
                white += not d.unexplained
                for n, (pct, z) in (errors(d.base_fit, tv).items() if d.base_fit is not None
                                    else ((n, (np.nan, np.nan)) for n in NAMES)):
                    before[n].append((pct, z))
                for n, (pct, z) in errors(d.fit, tv).items():
                    after[n].append((pct, z))
            cells = []
            for n in NAMES:
                b = np.mean(np.array(before[n]), axis=0)
                a = np.mean(np.array(after[n]), axis=0)
                cells.append(f"{b[0]:+7.3f}% {b[1]:+6.1f}s {a[0]:+7.3f}% {a[1]:+6.1f}s")
            print(f"{effect:22s} {str(amp):>22s}  {rej:3d}/{args.seeds:<3d}  {first:2d}/{args.seeds:<2d} "
                  f"{white:2d}/{args.seeds:<2d}  " + "  ".join(cells) + f"   {np.mean(secs):5.1f}")
    if args.control:
        rig, truth = rig_and_truth()
        accepted, secs, names = 0, [], {}
        for seed in range(args.control):
            series = simulate_exact(rig, truth, {}, seed=1000 + seed)
            t0 = time.perf_counter()
            d = diagnose(series, rig)
            secs.append(time.perf_counter() - t0)
            if d.accepted:
                accepted += 1
                names[d.accepted[0]] = names.get(d.accepted[0], 0) + 1
        print(f"negative control (exact physics, nothing hidden, default model): an extension accepted in "
              f"{accepted} of {args.control} seeds ({100 * accepted / args.control:.1f} %; goal <= 5 %)"
              + (f": {names}" if names else "") + f"; {np.mean(secs):.1f} s per diagnosis")
    return 0


if __name__ == "__main__":
    sys.exit(main())
