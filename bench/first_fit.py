"""Benchmark: the first fit after a fresh install, with and without `station compile` ahead of it.

Every case runs in new processes on a new, empty kernel cache (NUMBA_CACHE_DIR in a temporary
directory), as a fresh install has:

    compile      `station compile` (the README's first command runs it): wall and CPU [s]
    first fit    a new interpreter's first fit of a 30 s Beaver swing after it (the physics the model
                 describes: the exact physics with the arms for the default model), CPU and wall [s],
                 against the same process's next (warm) fit, and the cache's file count before and
                 after (unchanged: the fit compiled nothing)
    demo         `station demo --rerun off` after it: wall and CPU [s]
    cold         (--cold) the first fit on an empty cache, no compile step: what it costs without

CPU is the process's own (all its threads, time.process_time) or, for commands, the children's
rusage. Prints the machine, BLAS and kernel threads, load and date. Goal (issue 9): the first
fit after a fresh install at most 2 s of CPU.

    python bench/first_fit.py [--model NAME] [--cold]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STATION = [sys.executable, "-m", "station.cli"]

FIRST = r"""
import json, sys, time
c0, t0 = time.process_time(), time.perf_counter()
from station.estimation import fit
from station.io.presets import model_physics, simulate_preset
rig, s = simulate_preset("beaver", 30.0, seed=1, physics=model_physics(sys.argv[1]))   # the model's own physics
c1, t1 = time.process_time(), time.perf_counter()
fit(s, rig, model=sys.argv[1])
c2, t2 = time.process_time(), time.perf_counter()
fit(s, rig, model=sys.argv[1])
c3, t3 = time.process_time(), time.perf_counter()
print(json.dumps(dict(setup_cpu=c1 - c0, first_cpu=c2 - c1, first_wall=t2 - t1, warm_cpu=c3 - c2,
                      warm_wall=t3 - t2)))
"""


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _run(cmd, env, cwd) -> tuple[float, float, str]:
    """Wall [s], children's CPU [s] and stdout of a command (it must succeed)."""
    c0, t0 = _children_cpu(), time.perf_counter()
    out = subprocess.run(cmd, env=env, cwd=cwd, capture_output=True, text=True)
    wall, cpu = time.perf_counter() - t0, _children_cpu() - c0
    if out.returncode not in (0, 4):   # demo exits 0; a fit may exit 4 on the linear model
        raise SystemExit(f"{' '.join(map(str, cmd))} failed ({out.returncode}): {out.stderr[-400:]}")
    return wall, cpu, out.stdout


def _files(cache: Path) -> int:
    return sum(1 for p in cache.rglob("*") if p.is_file())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="linear+nonlinear-kinematics+arm-dynamics",
                    help="the model of the first fit (default: the demo's default model)")
    ap.add_argument("--cold", action="store_true", help="also the first fit with no compile step (a minute)")
    args = ap.parse_args()
    from threadpoolctl import threadpool_info
    import numba
    import numpy as np
    import station  # noqa: F401  (sets BLAS threads)
    blas = sorted({i["num_threads"] for i in threadpool_info() if i.get("user_api") == "blas"})
    print(f"machine: {platform.machine()} {os.cpu_count()} cores, {platform.python_implementation()} "
          f"{platform.python_version()}, numpy {np.__version__}, numba {numba.__version__}; BLAS threads {blas}, "
          f"kernel threads {numba.get_num_threads()}; date {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; "
          f"load average {os.getloadavg()[0]:.2f}")
    with tempfile.TemporaryDirectory() as tmp:
        cache = Path(tmp) / "kernels"
        env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
        wall, cpu, out = _run(STATION + ["compile"], env, ROOT)
        print(f"station compile (empty cache): {wall:.1f} s wall, {cpu:.1f} s CPU, {_files(cache)} cache files")
        before = _files(cache)
        wall, cpu, out = _run([sys.executable, "-c", FIRST, args.model], env, ROOT)
        r = json.loads(out.strip().splitlines()[-1])
        print(f"first fit after it ({args.model}, 30 s swing, new process): {r['first_cpu']:.2f} s CPU, "
              f"{r['first_wall']:.2f} s wall; the next fit {r['warm_cpu']:.2f} s CPU, {r['warm_wall']:.2f} s wall: "
              f"+{(r['first_cpu'] - r['warm_cpu']):.2f} s CPU to load the kernels; cache files {before} -> "
              f"{_files(cache)}  (goal: first fit <= 2 s CPU; load average {os.getloadavg()[0]:.2f})")
        with tempfile.TemporaryDirectory() as work:
            wall, cpu, out = _run(STATION + ["demo", "--rerun", "off"], env, work)
        print(f"station demo --rerun off after it: {wall:.1f} s wall, {cpu:.1f} s CPU (simulation, fit, output); "
              f"cache files {_files(cache)}")
        if args.cold:
            cold = Path(tmp) / "cold"
            env_cold = dict(os.environ, NUMBA_CACHE_DIR=str(cold))
            wall, cpu, out = _run([sys.executable, "-c", FIRST, args.model], env_cold, ROOT)
            r = json.loads(out.strip().splitlines()[-1])
            print(f"without the compile step: first fit {r['first_cpu']:.1f} s CPU, {r['first_wall']:.1f} s wall "
                  f"(simulation's compile before it: {r['setup_cpu']:.1f} s CPU)")


if __name__ == "__main__":
    main()
