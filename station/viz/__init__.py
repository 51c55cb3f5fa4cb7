"""Rerun: the live view of the station (sink.py: where data go; layout.py: how the viewer shows them)."""
from __future__ import annotations

from .layout import SIGNAL_ENTITIES, build_blueprint
from .sink import CONVERGENCE_PARAMS, MODES, Viz, VizError, open_sink

__all__ = ["CONVERGENCE_PARAMS", "MODES", "SIGNAL_ENTITIES", "Viz", "VizError", "build_blueprint", "open_sink"]
