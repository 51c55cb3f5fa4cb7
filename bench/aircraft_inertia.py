"""The paper's Table 1 from simulated swings: a Beaver of known mass properties hung at three pitch
(-5, 0, 5 deg) and two more yaw (45, 90 deg) attitudes, load conditions A (as is), B (a test weight
on the left wing) and C (one on the tail wheel), several swings per attitude, the exact physics with
the preset's 15 kg arms, fitted with the default model, converted (station.aircraft.workflow, two
passes). Prints the Table 1 layout with sigma, each component's error in sigma against the truth,
the conditioning with pitch attitudes only, the reproducibility, and the time taken.

    .venv/bin/python bench/aircraft_inertia.py [--swings 2] [--seconds 30]
"""
from __future__ import annotations

import argparse
import os
import platform
import time
from datetime import datetime, timezone

import numpy as np

from station.aircraft import conversion as cv
from station.aircraft import scenario as sc
from station.aircraft.setup import AircraftSetup, load_conditions
from station.aircraft.table import reproducibility_text, table_text
from station.aircraft.tensors import COMPONENTS
from station.aircraft.workflow import SwingInput, aircraft_inertia
from station.io.presets import load_preset, preset_truth
from station.simulation.exact import simulate_exact
from station.simulation.simulate import Truth

AIRCRAFT = sc.Aircraft(1916.0, (0.532, 0.025, -0.781), (5368.0, 6929.0, 11159.0, -20.0, 118.0, 10.0))
PARTS = (cv.MassItem("suspension beam", 120.0, (0.5, 0.0, -1.3), (60.0, 5.0, 60.0, 0.0, 0.0, 0.0)),
         cv.MassItem("lower links", 14.0, (0.5, 0.0, -1.25)))
WEIGHTS = {"A": (), "B": (cv.MassItem("left wing weight", 50.0, (0.5, -3.0, -0.6)),),
           "C": (cv.MassItem("tail wheel weight", 50.0, (7.0, 0.0, -0.3)),)}
ATTITUDES = [(-5.0, 0.0), (0.0, 0.0), (5.0, 0.0), (0.0, 45.0), (0.0, 90.0)]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--swings", type=int, default=2, help="swings per attitude and load condition")
    ap.add_argument("--seconds", type=float, default=30.0, help="length of each swing [s]")
    args = ap.parse_args()
    base, beaver = load_preset("beaver"), preset_truth("beaver")
    t0 = time.perf_counter()
    items, attachments, truths = [], [], {}
    seed = 1000
    for lc, weights in WEIGHTS.items():
        setup, hungs = sc.campaign(AIRCRAFT, ATTITUDES, PARTS, weights, load_condition=lc)
        for h, a in zip(hungs, setup.attachments):
            a = type(a)(f"{lc}:{a.name}", a.origin, a.pitch_deg, a.yaw_deg, a.parts)
            attachments.append(a)
            for k in range(args.swings):
                rig, imu = sc.rig_for(base, h, (1.5, 0.25, -0.5), position_error=(0.02, -0.02),
                                      orientation_error_deg=(0.5, -0.2, 0.3))
                values = dict(beaver.values)
                values.update({n: h.swing[n] for n in ("r", "e", "Iy_B", "Iz_B", "Iyz_B", "Ix_B", "Ixy_B", "Ixz_B")})
                values.update(imu)
                seed += 1
                series = simulate_exact(rig, Truth(values, seconds=args.seconds, seed=seed), {"arm-dynamics": None})
                items.append(SwingInput(name=f"{lc} p{h.pitch_deg:+g} y{h.yaw_deg:g} #{k + 1}", load_condition=lc,
                                        attachment=a.name, rig=rig, series=series, nominal_deg=(h.pitch_deg, h.yaw_deg)))
        truths[lc] = sc.with_items(AIRCRAFT, weights)
    t_sim = time.perf_counter() - t0
    setup = AircraftSetup("simulated Beaver", PARTS, tuple(attachments), {k: v for k, v in WEIGHTS.items() if v})
    t1 = time.perf_counter()
    out = aircraft_inertia(items, setup, passes=2)
    t_fit = time.perf_counter() - t1
    print(f"# bench/aircraft_inertia.py, {datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC, {platform.machine()} "
          f"{platform.processor() or ''} ({os.cpu_count()} cores), python {platform.python_version()}")
    print(f"# {len(items)} swings of {args.seconds:g} s ({args.swings} per attitude and load condition), exact physics "
          f"with 15 kg arms; simulated in {t_sim:.0f} s, fitted (2 passes) and converted in {t_fit:.0f} s")
    print()
    print(table_text(out.results))
    print()
    print("truth (aircraft alone; raw rows include the test weight)")
    print("error / sigma of every component against the truth:")
    worst = 0.0
    for lc, res in out.results.items():
        for label, got, tr in ((lc, res.raw, truths[lc]), (f"{lc}-corrected", res.corrected, AIRCRAFT)):
            if label.endswith("corrected") and not WEIGHTS[lc]:
                continue
            z = [(got.cg[k].value - v) / got.cg[k].sigma for k, v in zip("xyz", tr.cg)]
            z += [(got.inertia[k].value - v) / got.inertia[k].sigma for k, v in zip(COMPONENTS, tr.inertia)]
            worst = max(worst, max(abs(v) for v in z))
            print(f"  {label:12s} " + "  ".join(f"{n} {v:+.2f}" for n, v in zip(("x", "y", "z", *COMPONENTS), z)))
    print(f"  largest |error| / sigma: {worst:.2f}")
    print()
    pitch_only = [e for e, it in zip(out.estimates, items) if it.nominal_deg[1] == 0.0]
    po = load_conditions(pitch_only, setup)
    print("pitch attitudes only (-5, 0, +5 deg), as in the paper:")
    print(table_text(po, title=" "))
    print()
    print(reproducibility_text({"A": out.results["A"]}))


if __name__ == "__main__":
    main()
