"""Benchmark: the default model's compiled exact kernels, evaluation by evaluation.

Prints, beside the machine, the BLAS and kernel threads and the load average:
- one evaluation of the exact dynamics (station.model.exact._dynamics: the arm constraints'
  dependent coordinates, the kinematics, the 8 x 8 KKT solve) in real and in complex-step
  arithmetic, the minimum and median over --rounds rounds of 20,000 evaluations, and one with its
  forward-mode tangent along the fit's directions (station.model.exact_tangent);
- one pass of the default model's trajectory tangent (station.model.forcing_tangent, the fit's
  sensitivities: one real trajectory with its tangent columns, one call) and of its
  outputs with their tangent (forcing_tangent.observe_general_tangent), and of the complex-step
  propagation and outputs they replaced (station.model.propagate._propagate3, the exact remainder
  once a member a step; station.model.forcing.observe_general), with the arguments a fit of
  the 30 s Beaver swing gives them, on one kernel thread and on all of them: the per-member-step
  cost and what the threads gain; by the JIT and by the ahead-of-time twin (station._aot: the
  serial twin in parts, in threads), where `station compile` built it;
- one whole sensitivity pass, the outputs beside the propagation in a kernel thread (the fit's
  path) and after it.

These are the figures of docs/estimation.md ("The exact kernels"). No goal of its own: the fit's
goals are bench/fit_speed.py's.

    python bench/exact_kernels.py [--rounds N]
"""
from __future__ import annotations

import argparse
import copy
import os
import platform
import statistics
import time

import numba
import numpy as np

from station import _aot
from station.estimation import fit
from station.io.presets import model_physics, simulate_preset
from station.model import exact, exact_tangent, propagate

MODEL = "linear+nonlinear-kinematics+arm-dynamics"

# a state of a large swing and the Beaver's exact parameters (station.model.exact.EXACT_PARAMETERS)
STATE = np.array([0.05, 0.03, 0.02, 0.04, 0.1, 0.05, 0.08, 0.02])
PARAMS = np.array([2.5, 1.0, 0.4, 0.025, 9.80665, 1.8, 3.3, 5.1, 0.01, 0.15, 0.012, 0.004, 0.005, 0.95, 0.25, 0.3])


@numba.njit
def _evaluations(s, p, fc, n):
    wk = exact._work(s.dtype)
    acc = 0.0
    for _ in range(n):
        exact._dynamics(s, p, fc, wk)
        acc += wk[exact.W_XDD][1].real
    return acc


def per_evaluation(dtype, rounds: int, n: int = 20_000) -> tuple[float, float]:
    """(min, median) seconds of one exact dynamics evaluation in `dtype`."""
    s = STATE.astype(dtype) + (1e-25j if dtype is complex else 0)
    p = PARAMS.astype(dtype)
    fc = exact.forcing_vector(np.full(8, 0.01), 0.001).astype(dtype)
    _evaluations(s, p, fc, 10)
    times = []
    for _ in range(rounds):
        t = time.perf_counter()
        _evaluations(s, p, fc, n)
        times.append((time.perf_counter() - t) / n)
    return min(times), statistics.median(times)


@numba.njit
def _tangent_evaluations(s, Ts, p, Tp, fc, Tfc, n):
    wk = exact._work(s.dtype)
    tk = exact_tangent.tangent_work(Ts.shape[1])
    acc = 0.0
    for _ in range(n):
        exact_tangent.dynamics_tangent(s, Ts, p, Tp, fc, Tfc, wk, tk)
        acc += wk[exact.W_XDD][1]
    return acc


def per_tangent_evaluation(columns: int, rounds: int, n: int = 5_000) -> tuple[float, float]:
    """(min, median) seconds of one exact dynamics evaluation with its tangent along `columns`
    directions (station.model.exact_tangent.dynamics_tangent)."""
    rng = np.random.default_rng(0)
    fc = exact.forcing_vector(np.full(8, 0.01), 0.001)
    Ts, Tp = rng.normal(size=(8, columns)), rng.normal(size=(16, columns))
    Tfc = rng.normal(size=(fc.size, columns))
    _tangent_evaluations(STATE, Ts, PARAMS, Tp, fc, Tfc, 10)
    times = []
    for _ in range(rounds):
        t = time.perf_counter()
        _tangent_evaluations(STATE, Ts, PARAMS, Tp, fc, Tfc, n)
        times.append((time.perf_counter() - t) / n)
    return min(times), statistics.median(times)


def captured_arguments() -> dict:
    """The arguments of the first sensitivity pass of a default-model fit of the 30 s Beaver swing
    (copies, so that each timed call starts from the same inputs), by kernel name: (the JIT
    dispatcher, the arguments): the trajectory's tangent (the fit's own path), and the complex-step
    propagation and outputs of the same pass with the tangent turned off (the path before it)."""
    from station.model import extended, forcing_tangent
    rig, series = simulate_preset("beaver", 30.0, seed=1, physics=model_physics(MODEL))
    cap: dict = {}
    original = _aot.run

    def spy(dispatcher, *a):
        cap.setdefault(dispatcher.py_func.__name__, (dispatcher, [x.copy() if isinstance(x, np.ndarray) else x
                                                                  for x in a]))
        return original(dispatcher, *a)

    original_each = _aot.run_each

    def spy_each(dispatcher, calls):   # the tangent kernels: their parts' calls
        cap.setdefault(dispatcher.py_func.__name__, (dispatcher, copy.deepcopy(calls)))
        return original_each(dispatcher, calls)

    ready = extended.ExtendedModel._tangent_ready
    try:
        with _aot.jit_only():   # the JIT's kernels compiled / loaded too
            fit(series, rig, model=MODEL)
        # the tangent kernels one call each (one kernel thread: the outputs after the propagation)
        threads = _aot.kernel_threads
        forcing_tangent._run_each, forcing_tangent._run, _aot.kernel_threads = spy_each, spy, lambda: 1
        fit(series, rig, model=MODEL)
        forcing_tangent._run_each, forcing_tangent._run, _aot.kernel_threads = original_each, original, threads
        extended.ExtendedModel._tangent_ready = lambda self, *a: False
        with _aot.jit_only():
            fit(series, rig, model=MODEL)
        propagate._run, extended._run = spy, spy
        fit(series, rig, model=MODEL)
    finally:
        propagate._run = extended._run = forcing_tangent._run = original
        forcing_tangent._run_each = original_each
        extended.ExtendedModel._tangent_ready = ready
    return cap


def per_pass(call, args, threads: int, rounds: int) -> float:
    """The minimum seconds of one call(*args) on `threads` kernel threads (numba's, and the parts
    of an ahead-of-time twin: station._aot.kernel_threads)."""
    before = numba.get_num_threads()
    numba.set_num_threads(threads)
    try:
        times = []
        for _ in range(rounds):
            a = copy.deepcopy(args)
            t = time.perf_counter()
            call(*a)
            times.append(time.perf_counter() - t)
        return min(times)
    finally:
        numba.set_num_threads(before)


def sensitivity_passes(rounds: int) -> str:
    """One sensitivity pass of the default model (ExtendedModel.sensitivities at the start values
    of the 30 s Beaver swing), the outputs computed beside the propagation in a kernel thread (two
    kernel threads: the fit's path) and after it (one kernel thread), median wall times."""
    from station.estimation import Problem
    from station.estimation.start import start_parameters
    from station.model import get_variant
    rig, series = simulate_preset("beaver", 30.0, seed=1, physics=model_physics(MODEL))
    model = get_variant(MODEL)
    prob = Problem(model, series, rig)
    ps = start_parameters(model, rig, series, prob.grid)
    call = (ps.values(), ps.free_names(), prob.t, rig, prob.grid)
    threads = _aot.kernel_threads
    out = {}
    try:
        for k in (2, 1):
            _aot.kernel_threads = lambda k=k: k
            model.sensitivities(*call)
            times = []
            for _ in range(max(5, rounds)):
                t = time.perf_counter()
                model.sensitivities(*call)
                times.append(time.perf_counter() - t)
            out[k] = statistics.median(times)
    finally:
        _aot.kernel_threads = threads
    return (f"  sensitivity pass (trajectory and outputs with their tangents, ExtendedModel.sensitivities): the "
            f"outputs beside the propagation (2 kernel threads) {out[2] * 1e3:.1f} ms, after it (1 kernel thread) "
            f"{out[1] * 1e3:.1f} ms (median of {max(5, rounds)})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=15)
    args = ap.parse_args()
    from threadpoolctl import threadpool_info
    cap = captured_arguments()   # also compiles / loads every kernel
    blas = sorted({i["num_threads"] for i in threadpool_info() if i.get("user_api") == "blas"})
    threads = numba.get_num_threads()
    print(f"machine: {platform.machine()} {os.cpu_count()} cores, {platform.python_implementation()} "
          f"{platform.python_version()}, numpy {np.__version__}, numba {numba.__version__}; BLAS threads {blas}, "
          f"kernel threads {threads}; date {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; "
          f"load average {os.getloadavg()[0]:.2f}")
    for name, dtype in (("real", float), ("complex step", complex)):
        lo, med = per_evaluation(dtype, args.rounds)
        print(f"  exact dynamics, one evaluation ({name}): min {lo * 1e6:.2f} us, median {med * 1e6:.2f} us")
    _, tan = cap["propagate_general_tangent"]
    # the columns (the padding's are zero in every derivative): ddc, Tg, dx0 (., C) of the call
    width = tan[16].shape[1]
    columns = int(np.count_nonzero((np.abs(tan[13]).sum(axis=0) + np.abs(tan[14]).sum(axis=0)
                                    + np.abs(tan[16]).sum(axis=0)) > 0))
    tan[-4], tan[-3] = 0, int(tan[17])   # every step in one call (the fit's ranges are its pipeline's)
    lo, med = per_tangent_evaluation(columns, args.rounds)
    print(f"  exact dynamics with its tangent along {columns} directions, one evaluation: min {lo * 1e6:.2f} us, "
          f"median {med * 1e6:.2f} us (the complex step: {columns + 1} complex evaluations)")
    dispatcher, prop = cap["_propagate3"]
    members, nodes = prop[6].shape[0], prop[11]
    twins = _aot.load()
    passes = [("propagate_general_tangent", f"trajectory tangent pass (1 trajectory, {columns} columns padded to "
                                            f"{width}, {nodes} nodes, one call)", None)]
    _, (obs,) = cap["observe_general_tangent"]
    n_samples = obs[0].shape[0]
    # the outputs' samples in as many ranges as kernel threads (the fit's path after the propagation)
    obs_parts = [tuple(obs[:-2]) + (n_samples * k // threads, n_samples * (k + 1) // threads) for k in range(threads)]
    passes.append(("observe_general_tangent", f"outputs with their tangent pass (1 trajectory, {obs[22].shape[1]} "
                                              f"columns, {n_samples} samples in {threads} parts)", None))
    passes.append(("_propagate3", f"complex-step propagation pass ({members} trajectories, {nodes} nodes)",
                   members * nodes))
    passes.append(("observe_general", f"complex-step outputs pass ({members} trajectories, {nodes} nodes)", None))
    for name, label, steps in passes:
        dispatcher, a = cap[name]
        if name == "observe_general_tangent":
            a = obs_parts
        ways = [("JIT", dispatcher)]
        if twins and twins.get(name) and twins.get(_aot.RELEASES_GIL):
            ways.append(("ahead-of-time twin", lambda *x, d=dispatcher: _aot.run(d, *x)))
        parts = name == "observe_general_tangent"   # a list of calls, the parts
        for way, call in ways:
            if parts:   # the parts one after another (1 thread), or at once in the kernel threads
                serial = lambda *calls, f=call: [f(*c) for c in calls]   # noqa: E731
                at_once = lambda *calls, f=call: _aot._at_once(f, list(calls))   # noqa: E731
            else:
                serial = at_once = call
            one = per_pass(serial, a, 1, max(3, args.rounds // 3))
            line = f"  {label}, {way}: 1 thread {one * 1e3:.1f} ms"
            if steps:
                line += f" ({one / steps * 1e6:.2f} us a member-step)"
            if threads > 1 and name != "propagate_general_tangent":
                many = per_pass(at_once, a, threads, max(3, args.rounds // 3))
                line += f", {threads} threads {many * 1e3:.1f} ms ({one / many:.2f}x)"
            print(line)
    print(sensitivity_passes(args.rounds))
    print(f"  load average {os.getloadavg()[0]:.2f} at the end")


if __name__ == "__main__":
    main()
