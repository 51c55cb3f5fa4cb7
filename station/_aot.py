"""Ahead-of-time compiled twins of the linear fit's serial kernels, for a fresh process's first fit.

A process's first call of any numba kernel pays numba's own initialisation before the kernel's
code is loaded from the cache: its typing and target registries, the runtime's functions, the
import of its implementation modules (~160 ms on this project's 2-core machine on 2026-12-18,
~300 ms on 2026-12-22), whatever the kernel. A kernel cache cannot hold that. `station compile`
therefore also builds the four kernels of the linear model's tangent-linear fit (KERNELS: the
propagation and the outputs with their tangents, eq. (5)'s discretisation, the IMU's direction
cosines), which are also every model's start values, into one CPython extension module by
numba's ahead-of-time compiler (numba.pycc, which links numba's runtime into the module: loading
it takes ~2 ms and none of numba's initialisation). The same numba functions, the same signatures
the JIT compiled, the host's CPU and ISA features: the numbers are the JIT's (tests/test_aot.py).
A record beside the module holds its SHA-256 (an altered or truncated file is never loaded) and
each twin's signature: a twin does not check its arguments' dtypes, so `run` passes it only
arguments of exactly that signature, anything else to the JIT.

The module lives in the kernel cache (station._runtime: a directory keyed by the model sources),
its name keyed by the numba version, the Python ABI and the host CPU, so a change of any of them
finds no module and the JIT kernels serve until `station compile` builds it again. Where numba's
ahead-of-time compiler or a C compiler is missing, the build fails with a one-line reason and the
JIT kernels serve: nothing else depends on it.

An ahead-of-time function holds the GIL while it runs (numba.pycc has no nogil), so a joint
fit's swing threads (station.estimation.solver.each_swing), which overlap their kernels, take the
JIT kernels (`threads`): the ahead-of-time ones serve the process's other threads.
"""
from __future__ import annotations

import functools
import hashlib
import importlib
import importlib.machinery
import importlib.util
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
)
"""(module, function) of the kernels with an ahead-of-time twin: those a linear-model fit runs."""

_local = threading.local()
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
    if t in (types.float64, types.int64, types.complex128):
        return ["scalar", str(t)]
    return None


_SCALARS = {"float64": (float, np.floating), "int64": (int, np.integer), "complex128": (complex, np.complexfloating)}


def _matches(args: tuple, desc: list) -> bool:
    """Whether args are exactly of the twin's signature: a twin does not check its arguments'
    dtypes (a complex array passed for a real one is read as the wrong numbers, or crashes), so
    nothing else is ever passed to it."""
    if len(args) != len(desc):
        return False
    for a, d in zip(args, desc):
        if d[0] == "array":
            if not (isinstance(a, np.ndarray) and a.dtype.name == d[1] and a.ndim == d[2]
                    and a.flags.c_contiguous and a.flags.aligned and (d[3] or a.flags.writeable)):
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
        return {fn: [(getattr(mod, name), desc) for name, desc in record["twins"].get(fn, [])]
                for _, fn in KERNELS}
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
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    cc.compile()
            finally:
                codegen.AOTCPUCodegen._customize_tm_features = model_features
            built = Path(tmp) / path.name
            record = path.with_suffix(".json")
            Path(tmp, record.name).write_text(json.dumps({"sha256": _digest(built), "twins": twins}) + "\n")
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


def jit_loaded() -> bool:
    """Whether every kernel of KERNELS has a JIT specialisation in this process (numba initialised
    and the kernels loaded: a swing thread starts at no cost)."""
    for mod, fn in KERNELS:
        disp = getattr(sys.modules.get(mod), fn, None)
        if disp is None or not disp.signatures:
            return False
    return True


class threads:
    """Context: the calling thread overlaps its kernels with other threads' (a swing thread), so it
    takes the JIT kernels, which release the GIL."""

    def __enter__(self):
        self._before = getattr(_local, "jit", False)
        _local.jit = True
        return self

    def __exit__(self, *exc):
        _local.jit = self._before
        return False


def run(dispatcher, *args):
    """dispatcher(*args) for the numba dispatcher of one of KERNELS, by its ahead-of-time twin where
    the module is loaded, this thread is not a swing thread and the arguments are exactly of a
    twin's signature (`_matches`), else by the dispatcher (the JIT)."""
    if not getattr(_local, "jit", False):
        twins = load()
        for twin, desc in () if twins is None else twins.get(dispatcher.py_func.__name__, ()):
            if _matches(args, desc):
                return twin(*args)
    return dispatcher(*args)
