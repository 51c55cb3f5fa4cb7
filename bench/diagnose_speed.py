"""How long the diagnosis and the nonlinear fit take, on this machine.

Goals (issue "Diagnosis"): the full diagnosis of a 30 s swing in at most 3 s; a fit with
nonlinear-kinematics in at most 1 s. Measured on the 30 s Beaver swing (20 samples/s, exact
physics), warm (the kernels compiled and loaded by a first run, which is not counted), the median
of --repeat runs, for:

    fit                linear+nonlinear-kinematics on a swing it describes
    diagnose, clean    the default model, nothing hidden: the score tests find nothing
    diagnose, linear   from the paper's linear model: nonlinear-kinematics found, refitted, retested
    diagnose, effect   the default model and one hidden effect (lateral-friction): found, refitted

Prints the machine, the BLAS threads and the load average first.

    python bench/diagnose_speed.py [--repeat 5]
"""
from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from diagnose import machine  # noqa: E402
from station.diagnosis.engine import diagnose  # noqa: E402
from station.estimation import fit  # noqa: E402
from station.io.presets import load_preset, preset_truth  # noqa: E402
from station.simulation.exact import simulate_exact  # noqa: E402


def timed(f, repeat: int) -> tuple[float, object]:
    f()   # warm: compiled kernels loaded
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = f()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    print(f"bench/diagnose_speed.py on {machine()}")
    rig = dataclasses.replace(load_preset("beaver"), arm_mass=None)
    truth = preset_truth("beaver")
    clean = simulate_exact(rig, truth, {}, seed=7)
    friction = simulate_exact(rig, truth, {"lateral-friction": 1e-3}, seed=7)
    rows = [
        ("fit linear+nonlinear-kinematics", 1.0,
         lambda: fit(clean, rig, model="linear+nonlinear-kinematics"), lambda r: f"{r.iterations} iterations"),
        ("diagnose, clean swing", 3.0, lambda: diagnose(clean, rig), lambda d: f"accepted {d.accepted}"),
        ("diagnose, from the linear model", 3.0, lambda: diagnose(clean, rig, "linear"),
         lambda d: f"accepted {d.accepted}"),
        ("diagnose, one effect hidden", 3.0, lambda: diagnose(friction, rig), lambda d: f"accepted {d.accepted}"),
    ]
    print(f"{'case':36s} {'median':>8s} {'goal':>6s}  result")
    for name, goal, f, what in rows:
        t, out = timed(f, args.repeat)
        print(f"{name:36s} {t:7.2f}s {goal:5.1f}s  {what(out)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
