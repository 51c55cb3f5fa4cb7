"""Ahead-of-time compiled twins of the fits' kernels, for a fresh process's first fit.

A process's first call of any numba kernel pays numba's own initialisation before the kernel's
code is loaded from the cache: its typing and target registries, the runtime's functions, the
import of its implementation modules (~160 ms on this project's 2-core machine on 2026-12-18,
~300-700 ms on 2026-12-22), whatever the kernel, and then the kernel's load (~0.3 s for the
default model's two large ones). A kernel cache cannot hold that. `station compile` therefore also
builds the kernels the fits run (KERNELS: the linear model's tangent-linear propagation and
outputs, eq. (5)'s discretisation and the IMU's direction cosines, which are also every model's
start values; the default model's trajectory tangent and its complex-step propagation and outputs
through the exact kinematics) into one CPython extension module by numba's ahead-of-time compiler
(numba.pycc, which links numba's runtime into the module: loading it takes a few ms and none of numba's
initialisation). The same numba functions, the same signatures the JIT compiled, the host's CPU
and ISA features: the numbers are the JIT's (tests/test_aot.py). A record beside the module holds
its SHA-256 (an altered or truncated file is never loaded) and each twin's signature: a twin does
not check its arguments' dtypes, so `run` passes it only arguments of exactly that signature,
anything else to the JIT.

Threads. numba.pycc compiles its exports with default flags, whose wrappers hold the GIL; the
build compiles them as the JIT's nogil kernels are, releasing it around the call (the record says
so: `releases_gil`). numba.pycc has no parallel target either: the parallel kernels (numba
prange over independent batch members, or tasks) are compiled serially, and `run` divides their
work (SPLITS) into kernel_threads() parts that run at once, one in the calling thread, the others
in a small pool: the same iterations, the JIT's numbers bit for bit, about its speed (a pass of the
default 30 s fit's propagation: 40-62 ms either way, noisy machine). A joint fit's swing threads
(station.estimation.solver.each_swing, `threads`) run each twin serially in themselves; with a
module built before the twins released the GIL they take the JIT kernels instead.

The module lives in the kernel cache (station._runtime: a directory keyed by the model sources),
its name keyed by the numba version, the Python ABI and the host CPU, so a change of any of them
finds no module and the JIT kernels serve until `station compile` builds it again. Where numba's
ahead-of-time compiler or a C compiler is missing, the build fails with a one-line reason and the
JIT kernels serve: nothing else depends on it.
"""
from __future__ import annotations

import concurrent.futures
import contextlib
import functools
import hashlib
import importlib
import importlib.machinery
import importlib.util
import inspect
import json
import os
import sys
import threading
from pathlib import Path

import numpy as np

KERNELS: tuple[tuple[str, str], ...] = (
    ("station.model.tangent", "propagate_tangent"),
    ("station.model.equations", "observe_tangent"),
    ("station.model.propagate", "_second_order_phi"),
    ("station.model.equations", "imu_dcm"),
    ("station.model.propagate", "_propagate3"),
    ("station.model.forcing", "observe_general"),
    ("station.model.forcing_tangent", "propagate_general_tangent"),
    ("station.model.forcing_tangent", "observe_general_tangent"),
)
"""(module, function) of the kernels with an ahead-of-time twin: the four a linear-model fit runs,
then the default model's: its propagation and outputs in complex arithmetic (the outputs alone,
and the complex step where the tangent does not serve) and its trajectory's and outputs' tangents
(the sensitivities)."""

DEFAULT_MODEL_KERNELS = frozenset(fn for _, fn in KERNELS[4:])
"""The default model's kernels: where no fit by it ran before a build, the JIT serves them."""

SPLITS: dict[str, tuple] = {
    # the ETD3 recursion's batch members: every per-member array sliced along its first axis
    "_propagate3": ("rows", ("phi", "gam1", "gam2", "gam3", "jac", "dc", "cx", "cwm", "crem", "xs", "ws", "gx"),
                    ("xs", "ws")),
    # the outputs' tasks lo..hi-1, written into y
    "observe_general": ("range", ("lo", "hi"), "y"),
}
"""The parallel kernels (numba prange) whose twin, compiled serially, runs in parts at once in
threads (`_in_parts`): how their work divides (the kernel's arguments by name) and what the
kernel returns. The parts are the kernel's own independent iterations, so the result is the
JIT's bit for bit."""


@functools.lru_cache(maxsize=None)
def _split(name: str) -> tuple:
    """SPLITS[name] with the argument names as positions in the kernel's signature."""
    kind, at, ret = SPLITS[name]
    module = next(mod for mod, fn in KERNELS if fn == name)
    dispatcher = getattr(importlib.import_module(module), name)
    params = list(inspect.signature(dispatcher.py_func).parameters)
    place = params.index
    return kind, tuple(map(place, at)), tuple(map(place, ret)) if isinstance(ret, tuple) else place(ret)


RELEASES_GIL = "releases_gil"
"""The key, among a loaded module's kernels, of whether its twins release the GIL."""

_local = threading.local()
_parallel_jit = threading.Lock()   # `run`: a swing thread's parallel JIT kernels, one at a time
_module = None       # the loaded module, False once looked for and not found
_lock = threading.Lock()


class BuildError(Exception):
    """The ahead-of-time module could not be built (the reason, in one line)."""


def _host() -> tuple[str, str]:
    """The host CPU's name and features, as numba's JIT targets them."""
    import llvmlite.binding as llvm
    return llvm.get_host_cpu_name(), llvm.get_host_cpu_features().flatten()


@functools.lru_cache(maxsize=1)
def module_name() -> str:
    """The module's name: keyed by numba's version, the Python ABI and the host CPU."""
    import numba
    name, features = _host()
    h = hashlib.sha256("\n".join((numba.__version__, sys.implementation.cache_tag or "", name, features)).encode())
    return f"station_aot_{h.hexdigest()[:16]}"


def _path(directory: Path) -> Path:
    return directory / (module_name() + importlib.machinery.EXTENSION_SUFFIXES[0])


def _directory() -> Path | None:
    d = os.environ.get("NUMBA_CACHE_DIR")
    return Path(d) if d else None


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _describe(t) -> list | None:
    """A numba argument type as the twin's strict argument check takes it (`_matches`): ["array",
    dtype, ndim, readonly] for a C-contiguous aligned array, ["scalar", name] for float64, int64 and
    complex128, None for anything else (that signature gets no twin)."""
    from numba.core import types
    if isinstance(t, types.Array):
        if t.layout != "C" or not t.aligned:
            return None
        return ["array", str(t.dtype), int(t.ndim), not t.mutable]
    if t in (types.float64, types.int64, types.complex128, types.boolean):
        return ["scalar", "bool" if t == types.boolean else str(t)]
    return None


_SCALARS = {"float64": (float, np.floating), "int64": (int, np.integer), "complex128": (complex, np.complexfloating),
            "bool": (bool, np.bool_)}
_DTYPES = {name: np.dtype(name) for name in ("float64", "int64", "complex128", "int32", "float32", "complex64",
                                              "bool", "uint8", "intp")}


def _matches(args: tuple, desc: list) -> bool:
    """Whether args are exactly of the twin's signature: a twin does not check its arguments'
    dtypes (a complex array passed for a real one is read as the wrong numbers, or crashes), so
    nothing else is ever passed to it. (A dtype is compared as a dtype, not by its name: numpy's
    `dtype.name` is Python code, and a linear fit checks ~400 arguments.)"""
    if len(args) != len(desc):
        return False
    for a, d in zip(args, desc):
        if d[0] == "array":
            if not isinstance(a, np.ndarray) or a.ndim != d[2]:
                return False
            dt = _DTYPES.get(d[1])
            if not (a.dtype == dt if dt is not None else a.dtype.name == d[1]):
                return False
            f = a.flags
            if not (f.c_contiguous and f.aligned and (d[3] or f.writeable)):
                return False
        elif d[1] == "bool":
            if not isinstance(a, (bool, np.bool_)):
                return False
        elif isinstance(a, (bool, np.bool_)) or not isinstance(a, _SCALARS[d[1]]) or isinstance(a, np.ndarray):
            return False
    return True


def _load_from(path: Path) -> dict | None:
    """The twins of the extension module at `path`, {kernel: [(function, signature), ...]}, if its
    SHA-256 is the one its record (beside it, written at build) holds: a truncated or altered file
    is never loaded. None otherwise."""
    try:
        record = json.loads(path.with_suffix(".json").read_text())
        if record.get("sha256") != _digest(path):
            return None
        spec = importlib.util.spec_from_file_location(module_name(), path)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        twins = {fn: [(getattr(mod, name), desc) for name, desc in record["twins"].get(fn, [])]
                 for _, fn in KERNELS}
        twins[RELEASES_GIL] = record.get("releases_gil") is True
        return twins
    except (ImportError, OSError, ValueError, KeyError, TypeError, AttributeError):
        return None


def build(directory: Path | None = None) -> Path:
    """Build the ahead-of-time module into `directory` (default: the kernel cache) from the JIT
    kernels' own signatures (so the JIT must have compiled them: `station compile` runs a linear
    fit first); a module already there that loads is kept. Returns its path; BuildError with the
    reason where it cannot. Written to a temporary name and renamed, with its SHA-256 beside it:
    a build that fails or is interrupted leaves nothing that would be loaded."""
    directory = directory or _directory()
    if directory is None:
        raise BuildError("no kernel cache directory (NUMBA_CACHE_DIR) to build into")
    directory = Path(directory)
    path = _path(directory)
    if path.is_file() and _load_from(path) is not None:
        return path
    import tempfile
    import warnings
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")   # numba.pycc's pending deprecation
            from numba.pycc import CC
    except ImportError as exc:
        raise BuildError(f"numba's ahead-of-time compiler is not available ({exc})") from None
    cc = CC(module_name(), source_module=sys.modules[__name__])
    cc.target_cpu = _host()[0]
    twins: dict[str, list] = {}
    for mod, fn in KERNELS:
        disp = getattr(importlib.import_module(mod), fn)
        if not disp.signatures:
            if fn in DEFAULT_MODEL_KERNELS:
                continue   # the default model's kernels, where no fit by it ran: the JIT serves them
            raise BuildError(f"kernel {fn} is not compiled yet (run a linear fit first)")
        for k, sig in enumerate(disp.signatures):   # every signature the JIT compiled: fn__0, fn__1, ...
            desc = [_describe(t) for t in sig]
            if any(d is None for d in desc):
                continue
            cc.export(f"{fn}__{k}", disp.overloads[sig].signature)(disp.py_func)
            twins.setdefault(fn, []).append([f"{fn}__{k}", desc])
    try:
        directory.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=directory, prefix=".aot-") as tmp:
            cc.output_dir = tmp
            # the host's own ISA features, as the JIT has them (numba's ahead-of-time codegen takes
            # the CPU model's, which a virtual machine may not all offer): the same code, no
            # instruction the host lacks
            from numba.core import codegen
            model_features = codegen.AOTCPUCodegen._customize_tm_features
            codegen.AOTCPUCodegen._customize_tm_features = lambda self: _host()[1]
            # and wrappers that release the GIL around the call, as the JIT's nogil kernels do
            # (numba.pycc compiles its exports with default flags, which hold it)
            from numba.pycc import compiler as pycc_compiler
            plain_flags = pycc_compiler.Flags

            class NoGilFlags(plain_flags):
                def __init__(self, *args, **kwargs):
                    super().__init__(*args, **kwargs)
                    self.release_gil = True

            pycc_compiler.Flags = NoGilFlags
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    cc.compile()
            finally:
                codegen.AOTCPUCodegen._customize_tm_features = model_features
                pycc_compiler.Flags = plain_flags
            built = Path(tmp) / path.name
            record = path.with_suffix(".json")
            Path(tmp, record.name).write_text(json.dumps({"sha256": _digest(built), "twins": twins,
                                                          "releases_gil": True}) + "\n")
            os.replace(Path(tmp, record.name), record)
            os.replace(built, path)
    except Exception as exc:   # no C compiler or Python headers, a full disk: the toolchain's own words
        text = str(exc).strip()
        raise BuildError("the ahead-of-time build failed: "
                         + (text.splitlines()[-1] if text else type(exc).__name__)) from None
    global _module
    with _lock:
        _module = None   # look again
    return path


def load() -> dict | None:
    """The ahead-of-time module's twins by kernel name (`_load_from`) if one was built for these
    sources, numba and CPU, else None (also with STATION_AOT=0)."""
    global _module
    if _module is None:
        with _lock:
            if _module is None:
                d = _directory()
                mod = None
                if d is not None and os.environ.get("STATION_AOT", "1") != "0" and _path(d).is_file():
                    mod = _load_from(_path(d))
                _module = False if mod is None else mod
    return _module or None


def releases_gil() -> bool:
    """Whether the loaded module's twins release the GIL while they run (every module this
    version builds; one built before holds it): a swing thread may then take them."""
    twins = load()
    return bool(twins and twins.get(RELEASES_GIL))


def jit_loaded() -> bool:
    """Whether every kernel a linear-model fit runs (the first four of KERNELS) has a JIT
    specialisation in this process (numba initialised and the kernels loaded: a swing thread that
    must take the JIT starts at no cost)."""
    for mod, fn in KERNELS[:4]:
        disp = getattr(sys.modules.get(mod), fn, None)
        if disp is None or not disp.signatures:
            return False
    return True


class threads:
    """Context: the calling thread overlaps its kernels with other threads' (a swing thread): it
    runs every kernel serially in itself, by the twins where they release the GIL, else by the JIT
    (whose kernels release it)."""

    mode = "swing"

    def __enter__(self):
        self._before = getattr(_local, "mode", None)
        _local.mode = self.mode
        return self

    def __exit__(self, *exc):
        _local.mode = self._before
        return False


class jit_only(threads):
    """Context: every kernel the calling thread runs is the JIT's (`station compile` compiles and
    caches them so, and builds the twins from their signatures)."""

    mode = "jit"


def in_swing_thread() -> bool:
    """Whether the calling thread is a joint fit's swing thread (`threads`): its kernels run
    serially in it, so a kernel's work is not worth dividing there."""
    return getattr(_local, "mode", None) == "swing"


def kernel_threads() -> int:
    """The threads a parallel kernel's twin runs in (`_in_parts`): numba's kernel threads
    (numba.get_num_threads once its threading layer runs, else NUMBA_NUM_THREADS, which
    station._runtime sets from STATION_KERNEL_THREADS), without starting numba's threads, and at
    most the CPUs this process may run on (numba counts the machine's: a container limited to 2
    of 64 would otherwise split a kernel 64 ways)."""
    import numba
    par = sys.modules.get("numba.np.ufunc.parallel")
    if par is not None and getattr(par, "_is_initialized", False):
        n = int(numba.get_num_threads())
    else:
        n = int(numba.config.NUMBA_NUM_THREADS)
    if hasattr(os, "sched_getaffinity"):
        n = min(n, len(os.sched_getaffinity(0)))
    return max(n, 1)


def _parts(name: str, args: tuple, k: int) -> list[tuple]:
    """args of kernel `name` as up to k argument tuples of disjoint work (SPLITS): its batch rows
    lo..hi-1 sliced, or its task range cut."""
    kind, at, _ = _split(name)
    lo, hi = (0, args[at[0]].shape[0]) if kind == "rows" else (int(args[at[0]]), int(args[at[1]]))
    cuts = [lo + (hi - lo) * i // k for i in range(k + 1)]
    out = []
    for a, b in zip(cuts, cuts[1:]):
        if b > a:
            part = list(args)
            if kind == "rows":
                for i in at:
                    part[i] = args[i][a:b]
            else:
                part[at[0]], part[at[1]] = a, b
            out.append(tuple(part))
    return out


_pool = None   # (pid, workers, ThreadPoolExecutor) of `_in_parts`


def _kernel_pool(workers: int):
    """The process's pool of at least `workers` kernel threads (a new one, the old one's idle
    threads ending, where it has too few, as after more kernel threads were set)."""
    global _pool
    from concurrent.futures import ThreadPoolExecutor
    with _lock:
        if _pool is None or _pool[0] != os.getpid() or _pool[1] < workers:
            if _pool is not None and _pool[0] == os.getpid():
                _pool[2].shutdown(wait=False)
            _pool = (os.getpid(), workers, ThreadPoolExecutor(max_workers=workers, thread_name_prefix="station-kernel"))
        return _pool[2]


def kernel_pool(workers: int):
    """The process's pool of at least `workers` kernel threads (a concurrent.futures executor),
    for a caller that hands kernels to it itself (tasks in the caller's `current_mode`)."""
    return _kernel_pool(workers)


def current_mode():
    """The calling thread's kernel mode (`jit_only`, `threads`; None: neither), for its work in
    another thread (`in_mode`)."""
    return getattr(_local, "mode", None)


@contextlib.contextmanager
def in_mode(mode):
    """The calling thread in kernel mode `mode` (`current_mode` of another thread) meanwhile."""
    before = getattr(_local, "mode", None)
    _local.mode = mode
    try:
        yield
    finally:
        _local.mode = before


def _at_once(fn, calls: list[tuple]) -> None:
    """fn(*args) for every args of `calls` at once, one in this thread and the others in the kernel
    pool; all have ended when this returns (each writes into the caller's arrays)."""
    if len(calls) > 1:
        pool = _kernel_pool(len(calls) - 1)
        futures = [pool.submit(fn, *a) for a in calls[1:]]
        try:
            fn(*calls[0])
        finally:
            # every call ended before anything leaves, an error of one of them included: none
            # may go on writing into the caller's arrays
            concurrent.futures.wait(futures)
        for f in futures:
            f.result()   # a part's error, as itself
    elif calls:
        fn(*calls[0])


def _in_parts(twin, name: str, args: tuple):
    """The serial twin of a parallel kernel over its work in kernel_threads() parts at once, one in
    this thread and the others in a pool (a twin releases the GIL); returns what the kernel does."""
    _at_once(twin, _parts(name, args, kernel_threads()))
    ret = _split(name)[2]
    return tuple(args[i] for i in ret) if isinstance(ret, tuple) else args[ret]


def run_each(dispatcher, calls: list[tuple]) -> None:
    """`run(dispatcher, *args)` for every args of `calls`, at once in the kernel pool (the caller
    divides a serial kernel's work into independent calls: each its twin or the JIT, both
    releasing the GIL); in a swing thread (`threads`) one after another. Every call runs in the
    calling thread's mode (`jit_only`, `threads`)."""
    mode = getattr(_local, "mode", None)
    if mode == "swing" or len(calls) < 2:
        for a in calls:
            run(dispatcher, *a)
        return

    def call(*a):
        with in_mode(mode):
            run(dispatcher, *a)

    _at_once(call, calls)


def run(dispatcher, *args):
    """dispatcher(*args) for the numba dispatcher of one of KERNELS, by its ahead-of-time twin where
    the module is loaded and the arguments are exactly of a twin's signature (`_matches`), else by
    the dispatcher (the JIT). A parallel kernel's twin runs in parts in threads (`_in_parts`); in a
    swing thread (`threads`) every twin runs serially, and only where the twins release the GIL."""
    mode = getattr(_local, "mode", None)
    swing = mode == "swing"
    twins = None if mode == "jit" else load()
    name = dispatcher.py_func.__name__
    if twins is not None and (not swing or twins.get(RELEASES_GIL)):
        for twin, desc in twins.get(name, ()):
            if _matches(args, desc):
                if name in SPLITS and twins.get(RELEASES_GIL) and not swing:
                    return _in_parts(twin, name, args)
                return twin(*args)
    if swing and name in SPLITS:
        # a parallel kernel by the JIT in a swing thread: one at a time (numba's workqueue
        # threading layer forbids concurrent parallel launches; the swings' other work overlaps)
        with _parallel_jit:
            return dispatcher(*args)
    return dispatcher(*args)
