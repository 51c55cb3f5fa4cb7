"""The run-time set-up, once at import: where numba keeps the compiled kernels, BLAS threads, the allocator.

BLAS threads. The station's matrices are small (a batch of 20 x 20 exponentials, 40 x 40
information matrices): with OpenBLAS's default threads one batched `scipy.linalg.expm` of a fit
took 46 ms instead of 1 ms on this project's 2-core machine, and far worse with the other core
busy. So the station limits BLAS to STATION_BLAS_THREADS threads (default 1) through threadpoolctl,
process-wide, when it is imported.

Kernel threads. The propagation and output kernels run their batch members in parallel (numba
prange) on numba's default thread count (the cores). Unlike BLAS's, these threads pay off even
with the other core busy: bench/fit_speed.py on this project's 2-core machine (2026-12-18), the
30 s Beaver fit with one kernel thread / with two: linear model 61 / 44 ms idle, 75 / 67 ms beside
a CPU hog; linear+nonlinear-kinematics 1.88 / 1.45 s idle, 2.23 / 1.85 s beside the hog. So they
are left as they are; STATION_KERNEL_THREADS=N limits them (a user's NUMBA_NUM_THREADS wins), and
the benchmarks print the count.

Allocator. A 30 s fit allocates and frees a few arrays of 0.3-1 MB per evaluation (the tangent
matrix, the sensitivities). glibc serves blocks above its mmap threshold (128 kB at first) with fresh
pages and trims freed memory at the heap's top above its trim threshold, so every evaluation
page-faulted ~2.5 MB anew: 640 faults, 1.5 ms of a 4.4 ms sensitivity pass on this project's
machine (a virtual machine, where a fault is dear). With glibc's mmap threshold at 4 MiB and its
trim threshold at 16 MiB (`tune_allocator`, at import) they come from the heap again: the linear
model's 30 s Beaver fit went from 39 to 31 ms, the same arithmetic. At most 16 MiB freed memory stays
with the process; larger arrays are mapped and returned as before. STATION_MALLOC=default, or the
user's own MALLOC_MMAP_THRESHOLD_ / MALLOC_TRIM_THRESHOLD_, leave glibc's settings alone; other C
libraries are not touched.

Kernel cache. A directory keyed by the compiled sources' content. A cache that cannot be written
(disk full, a file-size limit, a read-only directory) costs a compile in the next process, never the
fit: numba raises the write's OSError out of the compile, so `tolerate_cache_faults` drops it.

numba's own cache is keyed per source file and does not see a change in another file whose
function a kernel calls (a kernel compiled against an old `station.model.forcing` would stay), and
it needs a writable directory beside the package or in HOME. So the station names the directory
itself, once, before any kernel is compiled: <cache home>/station-numba/<hash of station/model/*.py>,
with <cache home> $XDG_CACHE_HOME or ~/.cache, else the system's temporary directory; a user's
NUMBA_CACHE_DIR wins. Infrastructure, not physics: it is the one module below station/ besides the
edges that reads files (their bytes, for the key).
"""
from __future__ import annotations

import hashlib
import os
import sys
import tempfile
from pathlib import Path

_ROOT = Path(__file__).resolve().parent


def source_key() -> str:
    """SHA-256 (16 hex digits) of the compiled model sources."""
    h = hashlib.sha256()
    for f in sorted((_ROOT / "model").rglob("*.py")):
        h.update(f.relative_to(_ROOT).as_posix().encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def _writable(d: Path) -> bool:
    try:
        d.mkdir(parents=True, exist_ok=True)
        probe = d / f".probe-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
        return True
    except OSError:
        return False


def limit_blas() -> None:
    """Limit BLAS to STATION_BLAS_THREADS threads (default 1): the libraries loaded already through
    threadpoolctl, those loaded later (numpy's and scipy's each bring an OpenBLAS) through the
    environment variables they read when they load."""
    try:
        n = max(int(os.environ.get("STATION_BLAS_THREADS", "1")), 1)
    except ValueError:
        n = 1
    for var in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS"):
        os.environ.setdefault(var, str(n))
    from threadpoolctl import threadpool_limits
    threadpool_limits(n, user_api="blas")


MMAP_THRESHOLD = 4 << 20   # [bytes] glibc M_MMAP_THRESHOLD: blocks above it are mapped, not heap
TRIM_THRESHOLD = 16 << 20  # [bytes] glibc M_TRIM_THRESHOLD: free heap top kept below it


def tune_allocator() -> bool:
    """Raise glibc's mmap and trim thresholds (MMAP_THRESHOLD, TRIM_THRESHOLD) so that the fits'
    per-evaluation arrays reuse heap pages instead of faulting fresh ones. True if set; False on
    another C library, with STATION_MALLOC=default, or where the user set glibc's own variables."""
    if os.environ.get("STATION_MALLOC", "").lower() == "default":
        return False
    if any(v in os.environ for v in ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_")):
        return False
    if not sys.platform.startswith("linux"):
        return False
    import ctypes
    try:
        libc = ctypes.CDLL(None)
        mallopt = libc.mallopt
        libc.gnu_get_libc_version   # glibc only: musl's mallopt ignores these
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3
    return bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD))


def limit_kernel_threads() -> int | None:
    """Limit numba's parallel kernels to STATION_KERNEL_THREADS threads if set (before numba loads:
    NUMBA_NUM_THREADS, unless the user set it; after: numba.set_num_threads as well). Returns the
    limit, or None (numba's default)."""
    try:
        n = max(int(os.environ["STATION_KERNEL_THREADS"]), 1)
    except (KeyError, ValueError):
        return None
    if "numba" not in sys.modules:
        os.environ.setdefault("NUMBA_NUM_THREADS", str(n))
    else:
        # numba read NUMBA_NUM_THREADS when it loaded: changing it now makes its next compile fail
        # ("Cannot set NUMBA_NUM_THREADS to a different value once the threads have been launched")
        numba = sys.modules["numba"]
        try:
            numba.set_num_threads(min(n, numba.config.NUMBA_NUM_THREADS))
        except (ValueError, AttributeError):
            pass
    return n


def configure() -> str | None:
    """Set NUMBA_CACHE_DIR (and numba's config if numba is loaded) unless the user set it; returns it."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return os.environ["NUMBA_CACHE_DIR"]
    key = source_key()
    homes = []
    if os.environ.get("XDG_CACHE_HOME"):
        homes.append(Path(os.environ["XDG_CACHE_HOME"]))
    try:
        homes.append(Path.home() / ".cache")
    except (RuntimeError, KeyError):
        pass
    homes.append(Path(tempfile.gettempdir()) / f"station-{os.getuid() if hasattr(os, 'getuid') else 'user'}")
    for home in homes:
        d = home / "station-numba" / key
        if _writable(d):
            os.environ["NUMBA_CACHE_DIR"] = str(d)
            if "numba" in sys.modules:
                sys.modules["numba"].config.CACHE_DIR = str(d)
            return str(d)
    return None


def tolerate_cache_faults() -> None:
    """Make numba's kernel-cache writes best-effort: a failed write (ENOSPC, EFBIG, EROFS, ...) leaves
    the compiled kernel in memory and no file (numba writes each file to a temporary name and renames
    it, so nothing half-written is ever read), instead of failing the compile and with it the fit.
    Seen without it: a recorder under a 200 kB file-size limit on a cold cache could not simulate its
    device ("[Errno 27] File too large") and its fit process died."""
    from numba.core import caching
    original = caching.Cache.save_overload
    if getattr(original, "station_tolerant", False):
        return

    def save_overload(self, sig, data):
        try:
            original(self, sig, data)
        except OSError:
            pass   # the kernel is compiled and in use; only its copy on disk is missing

    save_overload.station_tolerant = True
    caching.Cache.save_overload = save_overload
