"""pyserial finds a URL handler as `<package>.protocol_<scheme>`; this is sim://'s (see drivers.sim)."""
from __future__ import annotations

from drivers.sim import Serial

__all__ = ["Serial"]
