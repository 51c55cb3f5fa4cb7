"""Which test weight calibrates the pendulum length best: R_o's sigma against the weight's mass and place.

For the built-in Beaver (2116 kg, R_o 2.5 m, 15 kg arms), a bare swing and a swing with a test weight
are simulated with the exact physics (the weighted body's c.g., full inertia tensor and hanging
attitude computed independently of the estimator: tests/_massprops.py); the rig file states R_o
2 mm long. `station calibrate`'s joint fit (station.estimation.calibration) then gives R_o and its
sigma, and the bare swing's r and Iy_B with the calibrated length. Printed per weight: its mass (and
share of the aircraft's), place, the pitch it causes, R_o's sigma, R_o's error in sigma, and the
errors and sigmas of r and Iy_B in %. The places are the paper's (a weight on the left wing, load
condition B; on the tail wheel, C) and others reachable on a high-wing aircraft, F_B from O (the
knife-edge midpoint; the c.g. is 0.40 m below it).

Prints the machine, the BLAS threads and the load first.

    python bench/calibration.py [--masses 21,42,63] [--seeds 1]
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _massprops import with_weight  # noqa: E402
from diagnose import machine  # noqa: E402
from station.estimation.calibration import Weight, calibrate  # noqa: E402
from station.io.presets import load_preset, preset_truth  # noqa: E402
from station.simulation.exact import simulate_exact  # noqa: E402

PLACES = [
    ("left wing (paper B)", (0.0, -4.5, -0.6)),
    ("tail wheel (paper C)", (-6.5, 0.0, 1.4)),
    ("cabin floor at the c.g.", (0.0, 0.0, 1.0)),
    ("belly, below the c.g.", (0.0, 0.0, 1.6)),
    ("main gear leg, left", (0.0, -1.4, 1.9)),
    ("engine", (2.6, 0.0, 0.5)),
]
STATED_ERROR = 0.002
"""[m] the rig file states R_o this much long."""


def run(mass: float, place: tuple[float, float, float], seed: int):
    rig = load_preset("beaver")
    truth = preset_truth("beaver")
    vw, rig_w, alpha = with_weight(dict(truth.values), rig, mass, place)
    bare = simulate_exact(rig, truth, {"arm-dynamics": None}, seed=2 * seed + 1)
    weighted = simulate_exact(rig_w, dataclasses.replace(truth, values=vw), {"arm-dynamics": None},
                              seed=2 * seed + 2)
    stated = dataclasses.replace(rig, pendulum_length=rig.pendulum_length + STATED_ERROR)
    t0 = time.perf_counter()
    cal = calibrate(bare, weighted, stated, Weight(mass, place), weighted_rig=stated)
    return rig, truth, alpha, cal, time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--masses", default="21,42,63", help="test-weight masses [kg], comma-separated")
    ap.add_argument("--seeds", type=int, default=1, help="noise seeds per case")
    ap.add_argument("--places", default=None, help="indices into the list of places, e.g. 0,2")
    args = ap.parse_args(argv)
    print(f"bench/calibration.py on {machine()}")
    print(f"Beaver, m = 2116 kg, R_o = 2.5 m, stated {2.5 + STATED_ERROR} m; errors vs the truth")
    print(f"{'place':26s} {'kg':>4s} {'%m':>4s} {'pitch':>7s} {'sigma R_o':>10s} {'R_o err':>8s} "
          f"{'r err':>8s} {'sigma r':>8s} {'Iy err':>8s} {'sigma Iy':>8s} {'conv':>5s} {'s':>5s}")
    places = PLACES if args.places is None else [PLACES[int(i)] for i in args.places.split(",")]
    for label, place in places:
        for mass in (float(x) for x in args.masses.split(",")):
            for seed in range(args.seeds):
                rig, truth, alpha, cal, secs = run(mass, place, seed)
                s = max(cal.sigma_R_o, cal.sigma_R_o_corrected)
                r, iy = cal.bare.params["r"].value, cal.bare.params["Iy_B"].value
                print(f"{label:26s} {mass:4.0f} {100 * mass / rig.mass:4.1f} {math.degrees(alpha):+6.1f}d "
                      f"{1e3 * s:8.3f}mm {(cal.R_o - rig.pendulum_length) / s:+7.1f}s "
                      f"{100 * (r / truth.values['r'] - 1):+7.3f}% {100 * cal.bare.sigma['r'] / r:7.3f}% "
                      f"{100 * (iy / truth.values['Iy_B'] - 1):+7.3f}% {100 * cal.bare.sigma['Iy_B'] / iy:7.3f}% "
                      f"{'yes' if cal.converged else 'NO':>5s} {secs:5.1f}")
                sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
