"""station: aircraft mass properties from one swing in a bifilar pendulum rig."""
from __future__ import annotations

__version__ = "0.1.0"

from ._cache import configure as _configure_cache

_configure_cache()
