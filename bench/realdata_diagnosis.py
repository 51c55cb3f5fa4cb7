"""The diagnosis on the real Crazyflie swings (docs/realdata.md), with its gain figures.

For each of the eight BaseModel runs (gyro only, ~31 samples/s, irregular), imported with the column
map of docs/realdata.md and diagnosed with the station's defaults (`station diagnose`: the default
model, default statuses, every hypothesis), prints: the base and final model, the extensions
accepted, the residual RMS per gyro channel before and after (in resolutions), the whiteness before
and after, the log-likelihood gain, the yaw inertia the data determine (I_psi = Iz_B d^2/(d^2-e^2),
docs/estimation.md) before and after against upstream's value, what is left unexplained, and the
seconds each diagnosis took. Prints the machine, the BLAS threads and the load first.

    python bench/realdata_diagnosis.py [--runs Izz-1,Iyy-3] [--linear]

The data live outside the repository: ../shared/realdata/crazyflie-bifilar beside the clone, or the
directory named by STATION_REALDATA.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from diagnose import machine  # noqa: E402
from station.diagnosis.engine import diagnose  # noqa: E402
from station.io.importers import import_csv, parse_map  # noqa: E402
from station.io.rigfile import load_rig  # noqa: E402

UPSTREAM = {"Izz": 31.19e-6, "Iyy": 17.00e-6}
MAPS = dict(parse_map(spec) for spec in ("p=wx", "q=wy", "r=wz"))
RUNS = [f"{a}-{k}" for a in ("Izz", "Iyy") for k in (1, 2, 3, 4)]


def data_dir() -> Path:
    env = os.environ.get("STATION_REALDATA")
    return Path(env) if env else ROOT.parent / "shared" / "realdata" / "crazyflie-bifilar"


def yaw_inertia(result, rig) -> float:
    """I_psi = Iz_B d^2 / (d^2 - e^2) [kg m^2]: what a yaw swing determines."""
    v = result.params.values()
    d2 = rig.half_separation ** 2
    return v["Iz_B"] * d2 / (d2 - v["e"] ** 2)


def run(name: str, base_model: str | None):
    axis, k = name.split("-")
    rig = load_rig(ROOT / "docs" / "realdata" / f"crazyflie-{axis.lower()}.toml")
    series = import_csv(data_dir() / "BaseModel" / f"BaseModel_{axis}_Log-{k}.csv", rig, MAPS)
    t0 = time.perf_counter()
    d = diagnose(series, rig, base_model)
    seconds = time.perf_counter() - t0
    return axis, rig, d, seconds


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", default=",".join(RUNS), help="comma-separated, e.g. Izz-1,Iyy-3")
    ap.add_argument("--linear", action="store_true", help="start from the paper's linear model")
    args = ap.parse_args(argv)
    if not data_dir().is_dir():
        print(f"no real data at {data_dir()} (set STATION_REALDATA)", file=sys.stderr)
        return 2
    print(f"bench/realdata_diagnosis.py on {machine()}")
    print("RMS in resolutions (0.001 rad/s) for p q r; white: y/n per channel; I_psi in 1e-6 kg m^2")
    print(f"{'run':6} {'base -> final':44} {'RMS before':>17} {'RMS after':>17} {'white':>9} "
          f"{'dlogL':>7} {'I_psi before':>13} {'after':>13} {'s':>5}")
    for name in args.runs.split(","):
        axis, rig, d, seconds = run(name, "linear" if args.linear else None)
        res = rig.resolution[:3]
        before = d.base_fit
        after = d.fit
        rb = " ".join(f"{before.residual_rms[c] / r:5.1f}" for c, r in zip("pqr", res)) if before else "-"
        ra = " ".join(f"{after.residual_rms[c] / r:5.1f}" for c, r in zip("pqr", res))
        wb = "".join("y" if d.residuals_before[c].whiteness.white else "n"
                     for c in "pqr") if d.residuals_before else "-"
        wa = "".join("y" if d.residuals_after[c].whiteness.white else "n" for c in "pqr")
        gain = sum(s.log_likelihood_after - s.log_likelihood_before for s in d.steps)
        up = UPSTREAM[axis]
        ib = yaw_inertia(before, rig) if before else float("nan")
        ia = yaw_inertia(after, rig)
        print(f"{name:6} {d.base_model + ' -> +' + ','.join(d.accepted) if d.accepted else d.base_model:44} "
              f"{rb:>17} {ra:>17} {wb + '/' + wa:>9} {gain:7.0f} "
              f"{ib * 1e6:6.2f} ({(ib / up - 1) * 100:+4.1f}%) {ia * 1e6:6.2f} ({(ia / up - 1) * 100:+4.1f}%) "
              f"{seconds:5.1f}")
        for u in d.unexplained:
            print(f"       unexplained: {u.text or (u.channel + ' ' + u.what)}")
        for s in d.steps:
            print(f"       step {s.accepted}: LR {s.statistic:.1f} (p {s.p_value:.2g}), dAIC {s.delta_aic:.1f}, "
                  f"estimates " + ", ".join(f"{n} = {v:.4g} +- {sg:.2g}" for n, (v, sg) in s.estimates.items()))
        sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
