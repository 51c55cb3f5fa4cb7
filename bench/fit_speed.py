"""Benchmark: one complete fit of a 30 s Beaver swing from the rig's start values.

Prints the median wall time of station.estimation.fit (modified Gauss-Newton, exact
tangent-linear sensitivities) beside a baseline fit of the same model, data and start values with
scipy.optimize.least_squares (trust-region reflective, finite-difference Jacobian '2-point'),
and their ratio. Goal: at most 0.3 s, at least 10 times faster than the baseline.

    python bench/fit_speed.py [--repeat N]
"""
from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import numpy as np
import scipy.optimize

from station.estimation import Problem, fit
from station.model import get_variant
from station.io.presets import load_preset
from station.io.presets import preset_truth
from station.simulation import simulate
from station.estimation.start import start_parameters


def baseline(series, rig):
    """The same maximum-likelihood problem solved by scipy's least_squares with FD Jacobian."""
    model = get_variant("linear")
    prob = Problem(model, series, rig)
    ps0 = start_parameters(model, rig, series, prob.grid)  # the same start values, timed too
    free = ps0.free_names()
    # weights: a first pass' noise estimate, as the ML relaxation does (one relaxation step)
    x0 = np.array([ps0[n].value for n in free])
    scale = np.maximum(np.abs(x0), 1e-3)

    base = ps0.values()

    def values(z):
        vals = dict(base)
        vals.update(zip(free, (z * scale).tolist()))
        return vals

    def residuals(z, w):
        y0, _ = prob.evaluate(values(z), free, sens=False)
        return (prob.residuals(y0) * w)[prob.mask]

    w = 1.0 / np.asarray(rig.resolution)
    sol = x0 / scale
    for _ in range(2):  # relaxation: solve, re-estimate the noise, solve again
        res = scipy.optimize.least_squares(residuals, sol, args=(w,), jac="2-point", method="trf",
                                           x_scale="jac", xtol=1e-10, ftol=1e-10, gtol=1e-10)
        sol = res.x
        y0, _ = prob.evaluate(values(sol), free, sens=False)
        w = 1.0 / np.sqrt(prob.noise_var(prob.residuals(y0)))
    return dict(zip(free, sol * scale)), res.nfev


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=15)
    args = ap.parse_args()
    rig = load_preset("beaver")
    truth = preset_truth("beaver")
    series = simulate(rig, truth, seed=1, seconds=30.0)
    fit(series, rig)  # compile and cache the numba kernel once
    times = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        result = fit(series, rig)
        times.append(time.perf_counter() - t0)
    t_fit = statistics.median(times)
    times_b = []
    for _ in range(max(3, args.repeat // 2)):
        t0 = time.perf_counter()
        est_b, nfev = baseline(series, rig)
        times_b.append(time.perf_counter() - t0)
    t_base = statistics.median(times_b)
    print(f"machine: {platform.machine()} {os.cpu_count()} cores, {platform.python_implementation()} "
          f"{platform.python_version()}, numpy {np.__version__}")
    print(f"swing: 30 s Beaver, {len(series)} samples, {len(result.sigma)} free parameters")
    print(f"station fit (Gauss-Newton, tangent-linear sensitivities): median {t_fit:.3f} s over {args.repeat} runs, "
          f"{result.iterations} iterations, converged={result.converged}")
    print(f"baseline least_squares (TRF, 2-point FD): median {t_base:.3f} s over {len(times_b)} runs, "
          f"{nfev} residual evaluations in its last pass")
    for n in ("r", "Iy_B", "Iz_B"):
        print(f"  {n:5s} station {result.params[n].value:.6g}  baseline {est_b[n]:.6g}  "
              f"difference {(est_b[n] - result.params[n].value) / result.sigma[n]:+.2f} sigma")
    print(f"ratio baseline/station: {t_base / t_fit:.1f}x  (goal: station <= 0.3 s and >= 10x)")


if __name__ == "__main__":
    main()
