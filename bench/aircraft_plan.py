"""`station plan`'s predicted sigma against Monte-Carlo: the Beaver of bench/aircraft_inertia.py
hung at pitch -5, 0, 5 deg (the paper's set) and at yaw 0, 45, 90 deg (its suggestion 3); the
information-matrix prediction (station.aircraft.plan) beside the standard deviation of the
converted result over independently simulated campaigns (exact physics, 15 kg arms, default model
with the true roll terms fixed, so that the spread is the noise's alone).

    .venv/bin/python bench/aircraft_plan.py [--replicates 10] [--seconds 20]
"""
from __future__ import annotations

import argparse
import os
import platform
import time
from datetime import datetime, timezone

import numpy as np

from station.aircraft import combine as cb
from station.aircraft import conversion as cv
from station.aircraft import scenario as sc
from station.aircraft.plan import plan, swing_values
from station.aircraft.table import TABLE_ORDER
from station.aircraft.workflow import SwingInput, fit_one
from station.io.presets import load_preset, preset_truth
from station.simulation.exact import simulate_exact
from station.simulation.simulate import Truth

AIRCRAFT = sc.Aircraft(1916.0, (0.532, 0.025, -0.781), (5368.0, 6929.0, 11159.0, -20.0, 118.0, 10.0))
PARTS = (cv.MassItem("suspension beam", 120.0, (0.5, 0.0, -1.3), (60.0, 5.0, 60.0, 0.0, 0.0, 0.0)),
         cv.MassItem("lower links", 14.0, (0.5, 0.0, -1.25)))
IMU = (1.5, 0.25, -0.5)
SETS = {"pitch -5, 0, 5": [(-5.0, 0.0), (0.0, 0.0), (5.0, 0.0)], "yaw 0, 45, 90": [(0.0, 0.0), (0.0, 45.0), (0.0, 90.0)]}


def _get(c: cb.Combined, k: str) -> cb.Quantity:
    return c.cg[k] if k in c.cg else c.inertia[k]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--replicates", type=int, default=10)
    ap.add_argument("--seconds", type=float, default=20.0)
    args = ap.parse_args()
    base, beaver = load_preset("beaver"), preset_truth("beaver")
    t0 = time.perf_counter()
    print(f"# bench/aircraft_plan.py, {datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC, {platform.machine()} "
          f"({os.cpu_count()} cores), python {platform.python_version()}; {args.replicates} replicates of "
          f"{args.seconds:g} s swings")
    for label, atts in SETS.items():
        predicted = plan(AIRCRAFT, atts, base, PARTS, beaver.values, IMU, r=0.40, e=0.025, seconds=args.seconds).result
        hungs = [sc.hang(AIRCRAFT, p, y, PARTS, 0.40, 0.025) for p, y in atts]
        runs = []
        for k in range(args.replicates):
            ests = []
            for j, h in enumerate(hungs):
                rig, values = swing_values(base, h, beaver.values, IMU)
                truth = dict(beaver.values)
                truth.update({n: h.swing[n] for n in ("r", "e", "Iy_B", "Iz_B", "Iyz_B", "Ix_B", "Ixy_B", "Ixz_B")})
                truth.update({n: values[n] for n in ("x_M", "y_M", "z_M", "rho_x_M", "rho_y_M", "rho_z_M")})
                series = simulate_exact(rig, Truth(truth, seconds=args.seconds, seed=5000 + 10 * k + j),
                                        {"arm-dynamics": None})
                item = SwingInput(name=f"{k}/{j}", load_condition="A", attachment=str(j), rig=rig, series=series)
                ests.append(fit_one(item, {n: values[n] for n in cv.ROLL_TERMS})[0])
            runs.append(cb.combine(ests, [cb.Hanging(h.origin, PARTS) for h in hungs]))
        print(f"\n{label} deg: predicted sigma (information matrix) | Monte-Carlo std over {args.replicates} "
              f"| mean reported sigma | conditioning (predicted)")
        for name in TABLE_ORDER:
            unit = "m" if name in "xyz" else "kg m^2"
            vals = np.array([_get(r, name).value for r in runs], dtype=float)
            rep = np.mean([_get(r, name).sigma for r in runs])
            pred = _get(predicted, name).sigma
            print(f"  {name:4s} {pred:10.3g} | {vals.std(ddof=1):10.3g} | {rep:10.3g} {unit:7s} | "
                  f"{predicted.conditioning[name]}")
    print(f"\n# {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
