"""The run-time set-up (station._runtime): kernel threads whatever the import order, the kernel
cache, the allocator."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_kernel_threads_limited_after_numba_loaded_and_a_fresh_compile_still_works(tmp_path):
    """A script that imports numba before the station, with STATION_KERNEL_THREADS=1: the station
    must not change NUMBA_NUM_THREADS under a loaded numba (its next compile then raised "Cannot set
    NUMBA_NUM_THREADS to a different value once the threads have been launched"), and the kernels
    run on one thread."""
    body = ("import numba\n"
            "import station.model\n"
            "@numba.njit(parallel=True)\n"
            "def total(x):\n"
            "    s = 0.0\n"
            "    for i in numba.prange(x.size):\n"
            "        s += x[i]\n"
            "    return s\n"
            "import numpy as np\n"
            "print('value', total(np.ones(10)), 'threads', numba.get_num_threads())\n"
            "@numba.njit\n"
            "def later(x):\n"
            "    return x + 1.0\n"
            "print('later', later(1.0))\n")
    env = dict(os.environ, STATION_KERNEL_THREADS="1", NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    env.pop("NUMBA_NUM_THREADS", None)
    proc = subprocess.run([sys.executable, "-c", body], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr[-600:]
    lines = proc.stdout.strip().splitlines()
    assert lines[-2] == "value 10.0 threads 1", lines
    assert lines[-1] == "later 2.0", lines


THREADS_FIT = r"""
import json, pickle, sys
import numba
from station.estimation import fit
with open(sys.argv[1], "rb") as f:
    rig, series = pickle.load(f)
r = fit(series, rig, model="linear+nonlinear-kinematics+arm-dynamics")
print(json.dumps([numba.get_num_threads(), {n: [r.params[n].value, r.sigma[n], r.sigma_corrected[n]]
                                             for n in r.sigma}]))
"""


def test_the_numbers_do_not_depend_on_the_kernel_threads(tmp_path):
    """The default model's fit (its propagation and outputs kernels run their members and samples in
    parallel) on one kernel thread and on two: the same estimates and sigmas, float for float (each
    member and sample is computed alone, whatever thread takes it). The test workers run their
    kernels on one thread (tests/conftest.py) on this ground."""
    import json
    import pickle
    from station.io.presets import simulate_preset
    swing = tmp_path / "swing.pkl"
    swing.write_bytes(pickle.dumps(simulate_preset("beaver", 30.0, seed=2, physics="exact")))
    out = []
    for threads in ("1", "2"):
        env = dict(os.environ, STATION_KERNEL_THREADS=threads)
        env.pop("NUMBA_NUM_THREADS", None)
        proc = subprocess.run([sys.executable, "-c", THREADS_FIT, str(swing)], cwd=ROOT, env=env,
                              capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, proc.stderr[-600:]
        out.append(json.loads(proc.stdout.strip().splitlines()[-1]))
    assert [o[0] for o in out] == [1, min(2, os.cpu_count() or 1)]
    assert out[0][1] == out[1][1]


def _station(args, env, cwd):
    return subprocess.run([sys.executable, "-m", "station.cli", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=600)


def test_a_first_run_on_an_empty_kernel_cache_says_it_compiles(tmp_path):
    """A fitting command on an empty kernel cache says, before it starts, that it compiles once and
    that `station compile` does it ahead; with kernels in the cache, or for a command that compiles
    nothing, it says nothing of it."""
    empty = tmp_path / "empty"
    env = dict(os.environ, NUMBA_CACHE_DIR=str(empty))
    proc = _station(["fit", str(tmp_path / "none.mcap")], env, tmp_path)
    assert proc.returncode == 2
    assert proc.stderr.splitlines()[0].startswith("compiling the station's kernels (once"), proc.stderr
    assert "station compile" in proc.stderr.splitlines()[0]
    assert len(proc.stderr.strip().splitlines()) == 2   # the note, then the one-line error
    proc = _station(["list", str(tmp_path)], env, tmp_path)
    assert "compiling" not in proc.stderr
    full = tmp_path / "full" / "model_x"
    full.mkdir(parents=True)
    (full / "kernel.nbc").write_bytes(b"")
    proc = _station(["fit", str(tmp_path / "none.mcap")], dict(os.environ, NUMBA_CACHE_DIR=str(full.parent)),
                    tmp_path)
    assert proc.returncode == 2 and "compiling" not in proc.stderr, proc.stderr


def test_station_compile_runs_every_step_and_leaves_kernels_in_the_cache(tmp_path):
    """`station compile` (the README's install step) on the station's own cache: every step, the
    cache it filled named, and kernels in it (a warm cache makes this quick; bench/first_fit.py
    measures it on an empty one)."""
    proc = _station(["compile"], dict(os.environ), tmp_path)
    assert proc.returncode == 0, proc.stderr[-400:]
    lines = proc.stdout.splitlines()
    assert lines[0].startswith("kernel cache: ")
    assert [ln.split("]")[0].strip() for ln in lines[1:7]] == ["[1/6", "[2/6", "[3/6", "[4/6", "[5/6", "[6/6"]
    assert "ahead of time" in lines[5] and "not built" not in lines[5] and "bytecode" in lines[6]
    assert lines[-1].startswith("kernels compiled and cached in ")
    cache = Path(lines[0].split(": ", 1)[1])
    assert any(cache.rglob("*.nbc"))
    assert list(cache.glob("station_aot_*.json"))   # the ahead-of-time twins and their record


def test_station_compile_says_when_the_cache_kept_nothing(monkeypatch, capsys):
    """A cache that keeps nothing (a read-only directory, a full disk: numba's writes fail quietly,
    station._runtime): `station compile` still compiles, exits 0 (the station works, compiling in
    each process) and says in one line that the kernels were not kept and what to do."""
    from station.cli import compile_cmd, main
    monkeypatch.setattr(compile_cmd, "cache_is_empty", lambda: True)
    assert main(["compile"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("warning: kernels compiled in ")
    assert "could not keep them" in err[0] and "NUMBA_CACHE_DIR" in err[0]


def test_load_kernels_loads_what_a_fit_runs(tmp_path):
    """station.estimation.load_kernels (the live fit process's warm-up) leaves the propagation,
    output and tangent kernels loaded in a new process, and the fit that follows runs no kernel
    that was not (every dispatcher's signatures are the same after the fit as before it). The
    kernels are those of the JIT with STATION_AOT=0, else their ahead-of-time twins (station._aot:
    the linear model's tangent kernels and the default model's propagation and outputs, complex
    and with their tangents), which need no loading: their JIT dispatchers stay uncompiled."""
    body = ("import numba, json\n"
            "from station.estimation import fit, load_kernels\n"
            "from station.io.presets import load_preset, preset_truth\n"
            "from station.simulation.exact import simulate_exact\n"
            "from station.model import propagate, forcing, forcing_tangent, tangent, equations\n"
            "rig = load_preset('beaver')\n"
            "s = simulate_exact(rig, preset_truth('beaver'), {'arm-dynamics': None}, seed=1, seconds=10.0)\n"
            "model = 'linear+nonlinear-kinematics+arm-dynamics'\n"
            "kernels = {'_propagate3': propagate._propagate3, 'observe_general': forcing.observe_general,\n"
            "           'propagate_tangent': tangent.propagate_tangent, 'observe_tangent': equations.observe_tangent,\n"
            "           'propagate_general_tangent': forcing_tangent.propagate_general_tangent,\n"
            "           'observe_general_tangent': forcing_tangent.observe_general_tangent}\n"
            "def sigs():\n"
            "    return {k: len(f.signatures) for k, f in kernels.items()}\n"
            "before = sigs()\n"
            "load_kernels(rig, model)\n"
            "loaded = sigs()\n"
            "fit(s, rig, model=model)\n"
            "from station import _aot\n"
            "print(json.dumps([before, loaded, sigs(), _aot.load() is not None]))\n")
    import json
    from station import _aot
    for aot in ("0", "1"):
        proc = subprocess.run([sys.executable, "-c", body], cwd=ROOT, capture_output=True, text=True, timeout=600,
                              env=dict(os.environ, STATION_AOT=aot))
        assert proc.returncode == 0, proc.stderr[-600:]
        before, loaded, after, twins = json.loads(proc.stdout.strip().splitlines()[-1])
        assert twins == (aot == "1") or (aot == "1" and not _aot._path(_aot._directory()).is_file())
        assert all(n == 0 for n in before.values()), before
        served = set(before) if twins else set()   # by the twins
        assert all(n >= 1 for k, n in loaded.items() if k not in served), loaded
        assert all(loaded[k] == 0 for k in served), loaded
        assert after == loaded


CHURN = ("import resource, numpy as np, station\n"
         "def churn():\n"
         "    a = resource.getrusage(resource.RUSAGE_SELF).ru_minflt\n"
         "    for _ in range(50):\n"
         "        xs = [np.ones(96_000) for _ in range(4)]   # 4 x 0.77 MB, as a sensitivity pass's arrays\n"
         "        del xs\n"
         "    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - a\n"
         "churn()\n"
         "print(churn())\n")


@pytest.mark.skipif(not (sys.platform.startswith("linux") and hasattr(os, "confstr")
                         and "glibc" in (os.confstr("CS_GNU_LIBC_VERSION") or "")),
                    reason="the allocator tuning is glibc's")
def test_the_fits_array_churn_reuses_heap_pages_after_import():
    """A fit's evaluations allocate and free a few arrays of ~0.75 MB each. After `import station`
    (station._runtime.tune_allocator) they reuse heap pages; with glibc's defaults
    (STATION_MALLOC=default) every round page-faults them afresh (~190 faults a 0.77 MB array)."""
    def faults(setting: str) -> int:
        env = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_")}
        env["STATION_MALLOC"] = setting
        proc = subprocess.run([sys.executable, "-c", CHURN], cwd=ROOT, env=env, capture_output=True, text=True,
                              timeout=120)
        assert proc.returncode == 0, proc.stderr[-600:]
        return int(proc.stdout.split()[-1])

    tuned, default = faults(""), faults("default")
    assert default > 50 * 4 * 100, default      # the default faults most of every array's pages
    assert tuned < 0.05 * default, (tuned, default)

