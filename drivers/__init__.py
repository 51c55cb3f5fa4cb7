"""Drivers: decoders that turn device bytes into `ImuSample`s, and the transport that owns the port.

    sample.py       ImuSample, DecoderStats (the filter delay is removed here, once)
    lineproto.py    station line protocol v1 (docs/line-protocol.md)
    mavlink.py      MAVLink HIGHRES_IMU / SCALED_IMU
    sim.py          the sim:// pyserial URL handler: a simulated device speaking the line protocol
    serial_port.py  open_port, Reader (a thread feeding a decoder), make_decoder

Importing this package registers sim:// with pyserial (`serial.serial_for_url("sim://beaver")`).
The same modules are importable as `station.drivers` (station/drivers/__init__.py), the name that
cannot clash with another distribution's top-level `drivers`.
"""
from __future__ import annotations

import serial

STATION_DRIVERS = True
"""Marks this package as the station's drivers (station.drivers checks it: `drivers` is a common name)."""

if "drivers" not in serial.protocol_handler_packages:
    serial.protocol_handler_packages.append("drivers")
