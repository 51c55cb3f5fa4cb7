"""Benchmark: one complete fit of a 30 s Beaver swing from the rig's start values, idle and busy.

Prints the median wall time of station.estimation.fit (modified Gauss-Newton, exact
tangent-linear sensitivities) beside a baseline fit of the same model, data and start values with
scipy.optimize.least_squares (trust-region reflective, finite-difference Jacobian '2-point'),
and their ratio, first with the machine as it is, then with a CPU hog it starts itself (one busy
process per core but one: the other core busy, as in the live station), and how much the
baseline's own model evaluation (one thread) slowed beside the hog: where it slows, the second
core is not a free core on this host, and the busy figures move with it. Prints the machine, the
BLAS and kernel threads and the load average beside every figure, and a fresh interpreter's first
fit against its warm ones, the swing read from a file as `station fit` has it: with the fit's
kernels by their ahead-of-time twins (station._aot, built by `station compile`: the linear and the
default model's; the line says whether numba's JIT was initialised all the same), then by the JIT
alone (STATION_AOT=0: numba's own initialisation with the first kernel), and by the JIT after
numba's initialisation on another kernel (as in a process that simulated its swing first).
The baseline's time is the median over nine starts (the station's start values, then moved by ~1e-12
relative): its path moves with rounding-level changes of its start. The swing follows the physics the model describes (the exact physics with the rig file's arms for
a model with nonlinear-kinematics, else the linear); the baseline always fits the linear model. Goals (issue 9): the station's fit at most
15 ms median idle and busy, at least 15x the baseline in the same run; a fresh process's first
fit at most 50 ms over a warm one. --complex-step: the extended models' sensitivities by complex
step instead of the trajectory's tangent (station.model.forcing_tangent), the path before it.

    python bench/fit_speed.py [--repeat N] [--no-busy] [--model NAME] [--complex-step]
"""
from __future__ import annotations

import argparse
import multiprocessing
import os
import platform
import statistics
import time

import numpy as np
import scipy.optimize

from station.estimation import Problem, fit
from station.model import get_variant
from station.io.presets import model_physics, simulate_preset
from station.estimation.start import start_parameters


def baseline(series, rig, jitter: int = 0):
    """The same maximum-likelihood problem solved by scipy's least_squares with FD Jacobian.

    jitter: 0 starts from the station's start values; k > 0 from them moved by ~1e-12 relative
    (seed k): the baseline's path, and so its count of Jacobians, moves with rounding-level
    changes of its start, so `run` takes the median over several such starts."""
    model = get_variant("linear")
    prob = Problem(model, series, rig)
    ps0 = start_parameters(model, rig, series, prob.grid)  # the same start values, timed too
    free = ps0.free_names()
    # weights: a first pass' noise estimate, as the ML relaxation does (one relaxation step)
    x0 = np.array([ps0[n].value for n in free])
    if jitter:
        x0 = x0 * (1.0 + 1e-12 * np.random.default_rng(jitter).standard_normal(x0.size))
    scale = np.maximum(np.abs(x0), 1e-3)

    base = ps0.values()

    def values(z):
        vals = dict(base)
        vals.update(zip(free, (z * scale).tolist()))
        return vals

    calls = [0]

    def residuals(z, w):
        calls[0] += 1
        y0, _ = prob.evaluate(values(z), free, sens=False)
        return (prob.residuals(y0) * w)[prob.mask]

    w = 1.0 / np.asarray(rig.resolution)
    sol = x0 / scale
    jacobians = 0
    for _ in range(2):  # relaxation: solve, re-estimate the noise, solve again
        res = scipy.optimize.least_squares(residuals, sol, args=(w,), jac="2-point", method="trf",
                                           x_scale="jac", xtol=1e-10, ftol=1e-10, gtol=1e-10)
        sol = res.x
        jacobians += res.njev
        y0, _ = prob.evaluate(values(sol), free, sens=False)
        w = 1.0 / np.sqrt(prob.noise_var(prob.residuals(y0)))
    return dict(zip(free, sol * scale)), (res.nfev, calls[0], jacobians)


def _hog(stop) -> None:
    """A CPU hog: spins until `stop` is set."""
    x = 0
    while not stop.is_set():
        for _ in range(100_000):
            x += 1


def run(series, rig, repeat: int, model: str) -> tuple[float, float, object, dict, int]:
    """Median wall times [s] of the station's fit and of the baseline, the last result and estimates."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = fit(series, rig, model=model)
        times.append(time.perf_counter() - t0)
    times_b, counts = [], []
    for k in range(max(9, repeat // 3)):
        t0 = time.perf_counter()
        est, nfev = baseline(series, rig, jitter=k)
        times_b.append(time.perf_counter() - t0)
        counts.append(nfev[1])
        if k == 0:
            est_b, nfev_b = est, nfev
    return statistics.median(times), statistics.median(times_b), result, est_b, nfev_b + (counts,)


FRESH = r"""
import json, pickle, sys, time
import numpy as np
from station.estimation import fit
model, path, mode = sys.argv[1], sys.argv[2], sys.argv[3]
with open(path, "rb") as f:
    rig, s = pickle.load(f)   # the swing from a file, as `station fit` has it: no kernel has run yet
t0 = time.perf_counter()
if mode == "numba-ready":
    # numba's own first-use cost (its typing and target registries, the runtime's functions) paid
    # on a kernel the fit does not run: the fit's first call then loads only its kernels
    from station.model.exact import forcing_vector, rhs
    rhs(np.zeros(8), np.full(16, 0.5), forcing_vector())
ready = time.perf_counter() - t0
t0 = time.perf_counter()
fit(s, rig, model=model)
first = time.perf_counter() - t0
warm = []
for _ in range(5):
    t0 = time.perf_counter()
    fit(s, rig, model=model)
    warm.append(time.perf_counter() - t0)
print(json.dumps(dict(first=first, warm=sorted(warm)[2], ready=ready,
                      numba_initialised="numba.np.arraymath" in sys.modules)))
"""


def fresh_process(model: str, series, rig, mode: str, env: dict | None = None) -> tuple[float, float, float, bool]:
    """A new interpreter's first fit [s] of the swing read from a file (kernels loaded from the cache
    the main run filled), the median of its next five, (mode "numba-ready") the time numba's own
    initialisation took on another kernel before the fit, and whether numba's JIT was initialised
    (numba.np.arraymath imported: a JIT kernel ran)."""
    import json
    import pickle
    import subprocess
    import sys
    import tempfile
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "swing.pkl")
        with open(path, "wb") as f:
            pickle.dump((rig, series), f)
        out = subprocess.run([sys.executable, "-c", FRESH, model, path, mode], capture_output=True, text=True,
                             check=True, env=dict(os.environ, **(env or {})))
    r = json.loads(out.stdout.strip().splitlines()[-1])
    return r["first"], r["warm"], r["ready"], r["numba_initialised"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=15)
    ap.add_argument("--no-busy", action="store_true", help="skip the run beside the CPU hog")
    ap.add_argument("--model", default="linear", help="the station's model (the baseline fits the linear one)")
    ap.add_argument("--complex-step", action="store_true",
                    help="the extended models' sensitivities by complex step, not by the trajectory's tangent (the "
                         "path before it, for a comparison back to back; the fresh-process lines are skipped)")
    args = ap.parse_args()
    if args.complex_step:
        from station.model.extended import ExtendedModel
        ExtendedModel._tangent_ready = lambda self, *a: False
    from threadpoolctl import threadpool_info
    import numba
    physics = model_physics(args.model)   # the physics the model describes
    rig, series = simulate_preset("beaver", 30.0, seed=1, physics=physics)
    fit(series, rig, model=args.model)  # compile and cache the numba kernels once
    blas = sorted({i["num_threads"] for i in threadpool_info() if i.get("user_api") == "blas"})
    print(f"machine: {platform.machine()} {os.cpu_count()} cores, {platform.python_implementation()} "
          f"{platform.python_version()}, numpy {np.__version__}; BLAS threads {blas}, kernel threads "
          f"{numba.get_num_threads()}; date {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}"
          + ("; sensitivities by complex step (--complex-step)" if args.complex_step else ""))
    cases = [("idle", 0)] + ([] if args.no_busy else [("busy", max(1, (os.cpu_count() or 2) - 1))])
    per_evaluation = {}   # the baseline's model evaluation [s] in each case: the machine's own speed
    for label, hogs in cases:
        stop = multiprocessing.Event()
        procs = [multiprocessing.Process(target=_hog, args=(stop,), daemon=True) for _ in range(hogs)]
        for p in procs:
            p.start()
        time.sleep(0.5 if hogs else 0.0)
        try:
            t_fit, t_base, result, est_b, nfev = run(series, rig, args.repeat, args.model)
            load = os.getloadavg()[0]
        finally:
            stop.set()
            for p in procs:
                p.join()
        print(f"[{label}: {hogs} CPU hog(s), load average {load:.2f}] swing: 30 s Beaver "
              f"({physics} physics), {len(series)} samples, "
              f"{len(result.sigma)} free parameters, model {result.model}")
        print(f"  station fit (Gauss-Newton, exact sensitivities): median {t_fit * 1e3:.1f} ms over "
              f"{args.repeat} runs, {result.iterations} iterations, converged={result.converged}  (goal <= 15 ms)")
        last, calls, jacobians, counts = nfev
        print(f"  baseline least_squares (TRF, 2-point FD): median {t_base * 1e3:.0f} ms over {len(counts)} starts "
              f"(the station's start values, then moved by ~1e-12 relative), {statistics.median(counts):.0f} model "
              f"evaluations median ({min(counts)}-{max(counts)}; from the start values themselves {calls}: "
              f"{jacobians} finite-difference Jacobians, {last} residual evaluations in its last pass), "
              f"{t_base / statistics.median(counts) * 1e3:.2f} ms per evaluation")
        print("    (its path, and so its Jacobian count, moves with rounding-level changes of its start and of the "
              "model's outputs: hence the median over several starts)")
        for n in ("r", "Iy_B", "Iz_B"):
            print(f"    {n:5s} station {result.params[n].value:.6g}  baseline {est_b[n]:.6g}  "
                  f"difference {(est_b[n] - result.params[n].value) / result.sigma[n]:+.2f} sigma")
        other = "" if args.model == "linear" else " (the baseline fits the linear model: not the same problem)"
        print(f"  ratio baseline/station: {t_base / t_fit:.1f}x  (goal >= 15x){other}")
        per_evaluation[label] = t_base / statistics.median(nfev[3])
    if "busy" in per_evaluation:
        slow = per_evaluation["busy"] / per_evaluation["idle"]
        print(f"the machine beside the hog: the baseline's model evaluation (one thread, no station kernel "
              f"threads) {per_evaluation['busy'] * 1e3:.2f} ms against {per_evaluation['idle'] * 1e3:.2f} ms idle, "
              f"{slow:.2f}x" + ("  (the second core is not a free core here: shared with other work on the "
                                "host, so every busy figure above moves with it)" if slow > 1.1 else ""))
    if args.complex_step:
        return
    from station import _aot
    twins = _aot.load() is not None
    first, warm, _, jit = fresh_process(args.model, series, rig, "cold")
    served = ("no ahead-of-time twins in the kernel cache (run `station compile`): the JIT's kernels" if not twins
              else "some kernels by the JIT: numba initialised" if jit
              else "every kernel by its ahead-of-time twin (station._aot): numba's JIT never initialised")
    print(f"fresh process, the swing read from a file: first fit {first * 1e3:.0f} ms ({served}), then "
          f"median {warm * 1e3:.0f} ms: {(first - warm) * 1e3:+.0f} ms  (goal <= +50 ms; load average "
          f"{os.getloadavg()[0]:.2f})")
    first, warm, _, _ = fresh_process(args.model, series, rig, "cold", {"STATION_AOT": "0"})
    print(f"fresh process, the JIT's kernels alone (STATION_AOT=0): first fit {first * 1e3:.0f} ms (numba's own "
          f"initialisation and the kernels from the cache), then median {warm * 1e3:.0f} ms: "
          f"{(first - warm) * 1e3:+.0f} ms  (load average {os.getloadavg()[0]:.2f})")
    first, warm, ready, _ = fresh_process(args.model, series, rig, "numba-ready", {"STATION_AOT": "0"})
    print(f"fresh process, the JIT's kernels, numba initialised first ({ready * 1e3:.0f} ms on another kernel): "
          f"first fit {first * 1e3:.0f} ms (its kernels from the cache), then median {warm * 1e3:.0f} ms: "
          f"{(first - warm) * 1e3:+.0f} ms  (load average {os.getloadavg()[0]:.2f})")


if __name__ == "__main__":
    main()
