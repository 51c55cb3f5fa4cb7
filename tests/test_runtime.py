"""The run-time set-up (station._runtime): kernel threads whatever the import order."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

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
