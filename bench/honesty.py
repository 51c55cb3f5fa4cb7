"""Are the reported error bars honest? The 20-seed study of the Beaver swing.

For seeds 0..19: simulate the 30 s Beaver swing (paper-level noise: white noise of one resolution
and quantisation, the Bessel anti-aliasing filter), fit it, and collect error/sigma for r, e, Iy_B,
Iz_B, Iyz_B. Prints, per parameter, max |error/sigma|, RMS(error/sigma) (1 = honest) for the
Cramer-Rao sigma and for the sigma corrected for coloured residuals, and the median relative sigma.

    python bench/honesty.py [--seeds N] [--gyro-only] [--physics exact [--arms KG]]

--physics linear (default) simulates with the estimator's own linear equations and fits the paper's
model: it checks the statistics. --physics exact simulates the rig's exact nonlinear physics
(station.simulation.exact, checked against MuJoCo) and fits the station's default model
(linear+nonlinear-kinematics, +arm-dynamics with the arms' mass when --arms is given): it checks the
error bars a user gets.
"""
from __future__ import annotations

import argparse

import numpy as np

import dataclasses

from station.estimation import default_model, fit
from station.io.presets import load_preset, preset_truth
from station.series import ImuSeries
from station.simulation import simulate
from station.simulation.exact import effect_truth, simulate_exact

NAMES = ("r", "e", "Iy_B", "Iz_B", "Iyz_B")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--gyro-only", action="store_true", help="drop the accelerometer channels")
    ap.add_argument("--physics", choices=("linear", "exact"), default="linear")
    ap.add_argument("--arms", type=float, default=None, help="arm mass [kg] (exact physics; in the rig file)")
    args = ap.parse_args()
    rig, truth = load_preset("beaver"), preset_truth("beaver")
    model = "linear"
    values = truth.values
    if args.physics == "exact":
        rig = dataclasses.replace(rig, arm_mass=args.arms)
        effects = {"arm-dynamics": args.arms} if args.arms else {}
        values = effect_truth(rig, truth, effects)
        model = default_model(rig)
    z = {n: [] for n in NAMES}
    zc = {n: [] for n in NAMES}
    rel = {n: [] for n in NAMES}
    iters = []
    for seed in range(args.seeds):
        s = simulate(rig, truth, seed=seed) if args.physics == "linear" else \
            simulate_exact(rig, truth, effects, seed=seed)
        if args.gyro_only:
            y = s.y.copy()
            y[:, 3:] = np.nan
            s = ImuSeries(s.t, y, s.t_acq)
        res = fit(s, rig, model=model)
        iters.append(res.iterations)
        for n in NAMES:
            err = res.params[n].value - values[n]
            z[n].append(err / res.sigma[n])
            zc[n].append(err / res.sigma_corrected[n])
            rel[n].append(res.sigma[n] / abs(truth.values[n]))
    print(f"{args.seeds} seeds, 30 s Beaver swing{' (gyro only)' if args.gyro_only else ''}, "
          f"{args.physics} physics, model {model}; iterations {min(iters)}-{max(iters)}")
    print(f"{'param':6s} {'truth':>10s} {'max|z|':>7s} {'RMS z':>6s} {'mean z':>7s} "
          f"{'max|z_c|':>8s} {'RMS z_c':>7s} {'rel sigma':>10s}")
    for n in NAMES:
        a, c = np.array(z[n]), np.array(zc[n])
        print(f"{n:6s} {values[n]:10.4g} {np.abs(a).max():7.2f} {np.sqrt(np.mean(a**2)):6.2f} "
              f"{a.mean():+7.2f} {np.abs(c).max():8.2f} {np.sqrt(np.mean(c**2)):7.2f} {np.median(rel[n]):10.2e}")


if __name__ == "__main__":
    main()
