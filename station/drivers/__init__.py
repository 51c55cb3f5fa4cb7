"""The station's drivers under an unambiguous name: `station.drivers` is the project's `drivers/` folder.

The folder keeps its top-level import name `drivers` (every existing `import drivers...` works), but
`drivers` is a common name another installed distribution may also claim. New code imports
`station.drivers` (and `station.drivers.lineproto`, ...): these are the very same module objects,
checked to be this project's (the `drivers` package beside `station/`, or one carrying its marker),
so a foreign `drivers` on sys.path gives one clear ImportError instead of the wrong code.
"""
from __future__ import annotations

import importlib
import sys

import drivers as _drivers

SUBMODULES = ("counters", "lineproto", "mavlink", "protocol_sim", "ptydevice", "sample", "serial_port", "sim")

if getattr(_drivers, "STATION_DRIVERS", False) is not True:
    raise ImportError(f"the top-level package 'drivers' found at {getattr(_drivers, '__file__', '?')} is not the "
                      "station's (no STATION_DRIVERS marker): another distribution installs a 'drivers' package; "
                      "uninstall it or run the station in its own virtual environment")

for _name in SUBMODULES:
    sys.modules[f"{__name__}.{_name}"] = importlib.import_module(f"drivers.{_name}")
    globals()[_name] = sys.modules[f"{__name__}.{_name}"]

__all__ = list(SUBMODULES)
