"""station._aot: the linear fit's kernels ahead of time. A fresh process's fit by the twins is the JIT's
number for number without numba's first-use initialisation; only arguments of a twin's exact
signature ever reach it; an altered module is never loaded; a failed build says why in one line."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from station import _aot
from station.model.equations import imu_dcm

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def module_path() -> Path:
    """The ahead-of-time module in this process's kernel cache, built here if `station compile` has
    not (it needs the JIT kernels compiled first: one short linear fit)."""
    d = _aot._directory()
    assert d is not None
    path = _aot._path(d)
    if _aot._load_from(path) is None:
        from station.estimation import FitOptions, fit
        from station.io.presets import simulate_preset
        with _aot.jit_only():
            rig, series = simulate_preset("beaver", 8.0, seed=0, physics="linear")
            fit(series, rig, model="linear")
            fit(series, rig, model=DEFAULT, options=FitOptions(max_iterations=1))
            imu_dcm(np.zeros((1, 3)), np.eye(3))   # the real signature too, as `station compile` leaves it
        _aot.build()
    return path


DEFAULT = "linear+nonlinear-kinematics+arm-dynamics"


FIT = r"""
import json, pickle, sys
from station.estimation import fit
with open(sys.argv[1], "rb") as f:
    rig, series = pickle.load(f)   # read, as `station fit` reads its recording: no kernel has run yet
r = fit(series, rig, model=sys.argv[2])
from station import _aot
print(json.dumps(dict(values={n: r.params[n].value for n in r.sigma}, sigma=r.sigma,
                      corrected=r.sigma_corrected, twins=_aot.load() is not None,
                      numba_initialised="numba.np.arraymath" in sys.modules)))
"""


def _fit(swing: Path, env: dict, model: str = "linear") -> dict:
    proc = subprocess.run([sys.executable, "-c", FIT, str(swing), model], cwd=ROOT, capture_output=True,
                          text=True, timeout=600, env=dict(os.environ, **env))
    assert proc.returncode == 0, proc.stderr[-800:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("model", ["linear", DEFAULT])
def test_a_fresh_process_fits_by_the_twins_as_the_jit_does_without_initialising_numba(module_path, tmp_path,
                                                                                      model):
    """Two fresh processes fit the same 30 s swing, one by the twins, one with STATION_AOT=0 (the
    JIT): the estimates, Cramer-Rao and corrected sigmas are equal float for float, and the
    process with the twins never initialised numba's implementation (numba.np.arraymath, which its
    first JIT call imports, was never imported): the first-use cost was not paid, not hidden. For
    the linear model (its tangent kernels) and the default one (the exact kinematics' complex-step
    propagation and outputs, whose serial twins run in parts in threads)."""
    import pickle
    from station.io.presets import model_physics, simulate_preset
    swing = tmp_path / "swing.pkl"
    swing.write_bytes(pickle.dumps(simulate_preset("beaver", 30.0, seed=3, physics=model_physics(model))))
    twins = _fit(swing, {}, model)
    jit = _fit(swing, {"STATION_AOT": "0"}, model)
    assert twins["twins"] and not jit["twins"]
    assert not twins["numba_initialised"] and jit["numba_initialised"]
    for key in ("values", "sigma", "corrected"):
        assert twins[key] == jit[key], key


def test_only_arguments_of_a_twin_s_exact_signature_reach_it(module_path, monkeypatch):
    """A twin does not check its arguments' dtypes (a complex array read as real numbers, or a
    crash), so `run` passes it only exact matches: a float32, a non-contiguous or a read-only array
    where a writable one is compiled, a bool for an int, go to the JIT; in a swing thread
    (`threads`) every call does; the right arguments go to the twin."""
    calls = []

    def twin(*args):
        calls.append("twin")
        return "twin"

    desc = [["array", "float64", 2, False], ["scalar", "int64"], ["array", "complex128", 1, True]]
    monkeypatch.setattr(_aot, "_module", {"imu_dcm": [(twin, desc)]})

    class Dispatcher:
        py_func = imu_dcm.py_func

        def __call__(self, *args):
            calls.append("jit")
            return "jit"

    jit = Dispatcher()
    ro = np.zeros(3, complex)
    ro.setflags(write=False)
    good = (np.zeros((2, 2)), 3, ro)
    assert _aot.run(jit, *good) == "twin"
    assert _aot.run(jit, np.zeros((2, 2)), 3, np.zeros(3, complex)) == "twin"   # writable for read-only: fine
    wrong = [(np.zeros((2, 2), np.float32), 3, ro), (np.zeros((2, 4))[:, ::2], 3, ro), (np.zeros(4), 3, ro),
             (np.zeros((2, 2), complex), 3, ro), (np.zeros((2, 2)), True, ro), (np.zeros((2, 2)), 3.0, ro),
             (np.zeros((2, 2)), 3, np.zeros(3)), (np.zeros((2, 2)), 3), (list(np.zeros((2, 2))), 3, ro)]
    frozen = np.zeros((2, 2))
    frozen.setflags(write=False)
    wrong.append((frozen, 3, ro))   # read-only where the twin writes
    for args in wrong:
        assert _aot.run(jit, *args) == "jit", args
    with _aot.threads():
        assert _aot.run(jit, *good) == "jit"
    assert _aot.run(jit, *good) == "twin"   # the context ends with its block


def test_the_real_module_sends_a_mismatched_call_to_the_jit(module_path):
    """The module's imu_dcm twins (complex and real C_MB, as `station compile` leaves them): complex
    and real rotations give the JIT's matrices; a Fortran-ordered vector goes to the JIT and gives
    the same (before the check, passing a complex array to the real twin crashed the process)."""
    twins = _aot.load()
    assert twins is not None and len(twins["imu_dcm"]) >= 1
    rho = np.array([[1e-3, -2e-3, 3e-3], [0.1, 0.2, -0.3]])
    for kind in (np.complex128, np.float64):
        nominal = np.eye(3, dtype=kind)
        nominal.setflags(write=False)
        r = np.ascontiguousarray(rho, dtype=kind)
        assert np.array_equal(_aot.run(imu_dcm, r, nominal), imu_dcm(r, nominal))
    f = np.asfortranarray(rho.astype(complex))
    nominal = np.eye(3, dtype=complex)
    nominal.setflags(write=False)
    assert np.array_equal(_aot.run(imu_dcm, f, nominal), imu_dcm(np.ascontiguousarray(f), nominal))


def test_an_altered_or_incomplete_module_is_never_loaded(module_path, tmp_path):
    """The module copied with its record loads; with one bit flipped, cut short, or without its
    record, `_load_from` refuses it (None: the JIT serves) and never imports it."""
    record = module_path.with_suffix(".json")
    copy = tmp_path / module_path.name
    shutil.copy(module_path, copy)
    shutil.copy(record, copy.with_suffix(".json"))
    assert _aot._load_from(copy) is not None
    data = bytearray(copy.read_bytes())
    data[len(data) // 2] ^= 0x10
    flipped = tmp_path / "flipped" / module_path.name
    flipped.parent.mkdir()
    flipped.write_bytes(bytes(data))
    shutil.copy(record, flipped.with_suffix(".json"))
    assert _aot._load_from(flipped) is None
    short = tmp_path / "short" / module_path.name
    short.parent.mkdir()
    short.write_bytes(module_path.read_bytes()[:4096])
    shutil.copy(record, short.with_suffix(".json"))
    assert _aot._load_from(short) is None
    alone = tmp_path / "alone" / module_path.name
    alone.parent.mkdir()
    shutil.copy(module_path, alone)
    assert _aot._load_from(alone) is None


def test_a_failed_build_says_why_in_one_line_and_station_compile_still_succeeds(monkeypatch, capsys, tmp_path):
    """A build whose C toolchain fails (here its compile step raises as a missing compiler does)
    raises BuildError with the toolchain's last line and leaves nothing in the directory that would
    be loaded; `station compile` then warns in one line and exits 0 (the JIT kernels serve)."""
    import warnings
    from station.estimation import fit
    from station.io.presets import simulate_preset
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")   # numba.pycc's pending deprecation
        from numba.pycc import CC
    rig, series = simulate_preset("beaver", 8.0, seed=0, physics="linear")
    with _aot.jit_only():   # the JIT kernels compiled in this process: the build's signatures
        fit(series, rig, model="linear")

    def broken(self):
        raise OSError("command 'gcc' failed: No such file or directory")

    monkeypatch.setattr(CC, "compile", broken)
    monkeypatch.setattr(_aot, "_path", lambda d: Path(d) / "missing.so")
    with pytest.raises(_aot.BuildError, match="No such file or directory"):
        _aot.build(tmp_path)
    assert not any(p.suffix in (".so", ".json") for p in tmp_path.rglob("*"))
    from station.cli import main
    assert main(["compile"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("warning: the ahead-of-time build failed: ")


def _fresh(args: tuple) -> tuple:
    """args with every array copied (a kernel writes into its own)."""
    return tuple(a.copy() if isinstance(a, np.ndarray) else a for a in args)


@pytest.fixture(scope="module")
def parallel_calls(module_path) -> dict:
    """The arguments of the default model's kernels in a short fit of it ({kernel name:
    (dispatcher, arguments)}, copies taken before the call): its trajectory tangent and outputs,
    and, in a second fit with the tangent turned off, its complex-step propagation and outputs."""
    from station.estimation import FitOptions, fit
    from station.io.presets import simulate_preset
    from station.model import extended, forcing_tangent, propagate
    rig, series = simulate_preset("beaver", 10.0, seed=2, physics="exact")
    calls = {}
    original = _aot.run

    def spy(dispatcher, *args):
        calls.setdefault(dispatcher.py_func.__name__, (dispatcher, _fresh(args)))
        return original(dispatcher, *args)

    original_each = _aot.run_each

    def spy_each(dispatcher, calls_):
        calls.setdefault(dispatcher.py_func.__name__, (dispatcher, _fresh(calls_[0])))
        return original_each(dispatcher, calls_)

    mp = pytest.MonkeyPatch()
    mp.setattr(propagate, "_run", spy)
    mp.setattr(extended, "_run", spy)
    mp.setattr(forcing_tangent, "_run", spy)
    mp.setattr(forcing_tangent, "_run_each", spy_each)
    try:
        fit(series, rig, model=DEFAULT, options=FitOptions(max_iterations=1))
        mp.setattr(extended.ExtendedModel, "_tangent_ready", lambda self, *a: False)
        fit(series, rig, model=DEFAULT, options=FitOptions(max_iterations=1))
    finally:
        mp.undo()
    assert set(calls) >= set(_aot.SPLITS) | _aot.DEFAULT_MODEL_KERNELS
    return calls


@pytest.mark.parametrize("name", sorted(_aot.SPLITS))
@pytest.mark.parametrize("parts", [1, 2, 3, 7])
def test_a_parallel_kernel_s_twin_in_parts_gives_the_jit_s_numbers(parallel_calls, name, parts, monkeypatch):
    """The propagation's members and the outputs' tasks split into 1, 2, 3 or 7 parts (more than
    the members of a trajectory group) cover the work once: the twin run so, in threads, gives the
    JIT's parallel kernel's arrays bit for bit, the carried state of a resumable propagation too."""
    twins = _aot.load()
    assert twins is not None and twins.get(name), "the module has no twin of " + name
    dispatcher, args = parallel_calls[name]
    expected_args = _fresh(args)
    expected = dispatcher(*expected_args)
    monkeypatch.setattr(_aot, "kernel_threads", lambda: parts)
    got_args = _fresh(args)
    got = _aot.run(dispatcher, *got_args)
    expected = expected if isinstance(expected, tuple) else (expected,)
    got = got if isinstance(got, tuple) else (got,)
    assert len(got) == len(expected)
    for a, b in zip(got, expected):
        assert np.array_equal(a, b)
    for a, b in zip(got_args, expected_args):   # every output and carried array
        if isinstance(a, np.ndarray):
            assert np.array_equal(a, b)
    assert len(_aot._parts(name, args, parts)) == min(parts, len(_aot._parts(name, args, 10 ** 6)))


def test_the_twins_release_the_gil_while_they_run(parallel_calls):
    """A twin runs in another thread while this one keeps counting: this thread's steps fall inside
    the middle half of the twin's run (a twin that held the GIL would leave none there: this
    thread could run no Python until it returned)."""
    import threading
    import time
    twins = _aot.load()
    assert twins is not None and twins.get(_aot.RELEASES_GIL)
    _, args = parallel_calls["_propagate3"]
    twin = twins["_propagate3"][0][0]
    spans, steps, done = [], [], threading.Event()

    def work():
        for _ in range(5):
            a = _fresh(args)
            t0 = time.perf_counter()
            twin(*a)
            spans.append((t0, time.perf_counter()))
        done.set()

    worker = threading.Thread(target=work)
    worker.start()
    while not done.is_set():
        steps.append(time.perf_counter())
    worker.join()
    steps = np.array(steps)
    inside = sum(int(np.count_nonzero((steps > a + (b - a) / 4) & (steps < b - (b - a) / 4))) for a, b in spans)
    assert inside > 0


def test_a_twin_s_parts_follow_the_kernel_threads_and_the_cpus_this_process_may_use(monkeypatch):
    """kernel_threads: numba's thread count (STATION_KERNEL_THREADS through NUMBA_NUM_THREADS), at
    most the CPUs of this process's affinity, at least one."""
    import numba
    import os as _os
    monkeypatch.setattr(numba.config, "NUMBA_NUM_THREADS", 64)
    monkeypatch.setitem(sys.modules, "numba.np.ufunc.parallel", None)   # numba's threads not started
    if hasattr(_os, "sched_getaffinity"):
        monkeypatch.setattr(_os, "sched_getaffinity", lambda pid: {0, 1})
        assert _aot.kernel_threads() == 2
    monkeypatch.setattr(numba.config, "NUMBA_NUM_THREADS", 1)
    assert _aot.kernel_threads() == 1


def test_a_part_s_error_reaches_the_caller_once_every_part_ended():
    """`_at_once` (a kernel's parts in the kernel pool): an error of one part reaches the caller as
    itself, and only once every other part has ended (none goes on writing into the caller's
    arrays)."""
    from conftest import assert_error_waits_for_every_part
    assert_error_waits_for_every_part(lambda part, ks: _aot._at_once(part, [(k,) for k in ks]),
                                      ArithmeticError("part 1"))
