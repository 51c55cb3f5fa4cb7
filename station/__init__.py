"""station: aircraft mass properties from one swing in a bifilar pendulum rig."""
from __future__ import annotations

__version__ = "0.1.0"

from ._runtime import configure as _configure_cache
from ._runtime import limit_blas as _limit_blas
from ._runtime import limit_kernel_threads as _limit_kernel_threads
from ._runtime import tune_allocator as _tune_allocator

_configure_cache()
_limit_blas()
_limit_kernel_threads()
_tune_allocator()
