"""The live station: record from a device, find swings, fit each as it ends; replay a recording.

    status.py    the one-line status and the result lines
    pipeline.py  every sample to the recording, the detector and Rerun; a fit per swing
    session.py   run_live (port, reader thread, stopping) and run_replay

Importing this package registers the station's simulator as the swing source of the sim:// device
(drivers.sim.SWING_SOURCE), so `--port sim://beaver` plays a simulated Beaver swing.
"""
from __future__ import annotations

import drivers.sim

from ..io.presets import simulate_preset

if drivers.sim.SWING_SOURCE is None:
    drivers.sim.SWING_SOURCE = simulate_preset
