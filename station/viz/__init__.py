"""Rerun: the live view of the station (sink.py: where data go; layout.py: how the viewer shows them;
motion.py: the rig's estimated motion and the swing amplitude drawn)."""
from __future__ import annotations

from .layout import SIGNAL_ENTITIES, build_blueprint
from .sink import MODES, Viz, VizError, open_sink, show_fit

__all__ = ["MODES", "SIGNAL_ENTITIES", "Viz", "VizError", "build_blueprint", "open_sink", "show_fit"]
