"""The error budget of the Beaver example, and how well each input must be measured for a target accuracy.

The built-in Beaver swing (exact physics, 15 kg arms, seed 0) fitted with the station's default
model; the consider covariance (station.estimation.budget) of each measured input, per unit of its
error, gives:
  1. the shift of r, e, Iy_B, Iz_B, Iyz_B per unit error of each input, in % and in Cramer-Rao sigmas;
  2. the tolerance each input needs alone for --target % (default 0.1 %) in r, Iy_B and Iz_B;
  3. the budget of a tape-and-scale measurement (R_o 1 mm, d 0.5 mm, m 2 kg, y_M 2 mm, arms 0.1 kg,
     filter delay 2 ms): sigma_total beside the Cramer-Rao sigma.
Prints the machine, the BLAS threads and the load first.

    python bench/error_budget.py [--target 0.1]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from diagnose import machine  # noqa: E402
from station.estimation import default_model, fit  # noqa: E402
from station.estimation.budget import consider  # noqa: E402
from station.io.presets import simulate_preset  # noqa: E402
from station.rig import UNCERTAIN  # noqa: E402

UNIT = {"pendulum_length": 1e-3, "half_separation": 1e-3, "mass": 1.0, "imu.position.y": 1e-3,
        "arm_mass": 0.1, "filter_delay": 1e-3}
UNIT_TEXT = {"pendulum_length": "1 mm", "half_separation": "1 mm", "mass": "1 kg", "imu.position.y": "1 mm",
             "arm_mass": "0.1 kg", "filter_delay": "1 ms"}
TAPE = {"pendulum_length": 0.001, "half_separation": 0.0005, "mass": 2.0, "imu.position.y": 0.002,
        "arm_mass": 0.1, "filter_delay": 0.002}
NAMES = ("r", "e", "Iy_B", "Iz_B", "Iyz_B")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--target", type=float, default=0.1, help="target accuracy [%%] of r, Iy_B, Iz_B")
    args = ap.parse_args(argv)
    print(f"bench/error_budget.py on {machine()}")
    rig, series = simulate_preset("beaver", seed=0)
    res = fit(series, rig, model=default_model(rig))
    print(f"Beaver preset, exact physics, seed 0; model {res.model}; converged {res.converged}")
    per = consider(res, rig, UNIT, series)
    print("\n1. shift per unit error of each input: % of the value (Cramer-Rao sigmas)")
    print(f"{'input':16s} {'unit':>7s} " + " ".join(f"{n:>17s}" for n in NAMES))
    for src in per.sources:
        cells = []
        for n in NAMES:
            c = per.contribution[n][src]
            cells.append(f"{100 * c / abs(res.params[n].value):8.3f}% ({c / per.sigma_noise[n]:5.1f})")
        print(f"{src:16s} {UNIT_TEXT[src]:>7s} " + " ".join(f"{c:>17s}" for c in cells))
    print(f"\n2. tolerance of each input alone for {args.target:g} % in r, Iy_B, Iz_B [input unit]")
    print(f"{'input':16s} {'r':>10s} {'Iy_B':>10s} {'Iz_B':>10s}  unit")
    for src in per.sources:
        tol = []
        for n in ("r", "Iy_B", "Iz_B"):
            c = per.contribution[n][src] / UNIT[src]           # shift per unit of the input
            need = args.target / 100 * abs(res.params[n].value)
            tol.append(need / c if c > 0 else float("inf"))
        print(f"{src:16s} " + " ".join(f"{t:10.3g}" for t in tol) + f"  {UNCERTAIN[src][0]}")
    tape = consider(res, rig, TAPE, series)
    print("\n3. budget of " + ", ".join(f"{k} +- {v:g} {UNCERTAIN[k][0]}" for k, v in TAPE.items()))
    print(f"{'parameter':10s} {'value':>12s} {'CR sigma':>10s} {'sigma_total':>12s} {'total %':>8s} "
          f"{'ratio':>6s}  largest share")
    for n in NAMES:
        v = res.params[n].value
        src, share = tape.dominant(n)
        print(f"{n:10s} {v:12.6g} {tape.sigma_noise[n]:10.3g} {tape.sigma_total[n]:12.3g} "
              f"{100 * tape.sigma_total[n] / abs(v):7.3f}% {tape.sigma_total[n] / tape.sigma_noise[n]:6.1f}  "
              f"{src} ({share:.3g} {res.params[n].unit})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
