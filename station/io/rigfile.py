"""Rig files: read, check and write the TOML form of station.rig.Rig (docs/rig-file.md).

A rig file is TOML, version 1::

    version = 1
    [rig]
    pendulum_length = 2.5          # R_o [m]
    half_separation = 1.0          # d [m]
    arm_mass = 15.0                # each arm [kg]; optional
    [body]
    mass = 2116.0                  # m [kg]
    [imu]
    position = [0.95, 0.25, 0.30]  # F_M origin from O, F_B axes [m]
    orientation = [0.0, 0.0, 0.0]  # psi_M, theta_M, phi_M [deg]; optional
    filter_delay = 0.05            # [s]; optional
    resolution = [...]             # p q r [rad/s], ax ay az [m/s^2]; optional

Every key is checked; unknown keys and tables are errors so that a typo cannot pass silently.
The built-in rigs (presets) are station/presets/<name>.toml (station.io.presets).
"""
from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any, Callable

from ..errors import RigFileError
from .files import open_input
from ..rig import (DEFAULT_FILTER_DELAY, DEFAULT_ORIENTATION_DEG, DEFAULT_RESOLUTION, ORIENTATION_RANGE_DEG,
                   Rig)

FORMAT_VERSION = 1


# --- validation -------------------------------------------------------------------------------

def _show(value: Any) -> str:
    """A found value as the user would have typed it in TOML."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, float):
        return "nan" if math.isnan(value) else repr(value)
    if isinstance(value, list):
        return "[" + ", ".join(_show(v) for v in value) + "]"
    if isinstance(value, dict):
        return "a table"
    return str(value)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


class _Checker:
    """Reads and checks one rig file's parsed TOML, raising one-line RigFileErrors."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, message: str) -> RigFileError:
        return RigFileError(f"{self.source}: {message}")

    def table(self, doc: dict, name: str, keys: tuple[str, ...]) -> dict:
        if name not in doc:
            raise self.fail(f"missing table [{name}] (expected keys: {', '.join(keys)})")
        table = doc[name]
        if not isinstance(table, dict):
            raise self.fail(f"{name} must be a table [{name}], found {_show(table)}")
        for key in table:
            if key not in keys:
                raise self.fail(f"unknown key [{name}] {key} (expected one of: {', '.join(keys)})")
        return table

    def number(self, table: dict, where: str, key: str, unit: str, what: str,
               check: tuple[str, Callable[[float], bool]], default: Any = ...) -> Any:
        name = f"[{where}] {key}"
        if key not in table:
            if default is ...:
                raise self.fail(f"{name} is missing (expected {what} [{unit}])")
            return default
        return self._value(table[key], name, unit, what, check)

    def _value(self, value: Any, name: str, unit: str, what: str,
               check: tuple[str, Callable[[float], bool]]) -> float:
        if not _is_number(value):
            raise self.fail(f"{name} must be a number ({what} [{unit}]), found {_show(value)}")
        number = float(value)
        if not math.isfinite(number):
            raise self.fail(f"{name} must be a finite number [{unit}], found {_show(value)}")
        condition, ok = check
        if not ok(number):
            raise self.fail(f"{name} must be {condition} {unit}, found {_show(value)}")
        return number

    def vector(self, table: dict, where: str, key: str, units: tuple[str, ...], what: str,
               check: tuple[str, Callable[[float], bool]], labels: tuple[str, ...],
               default: Any = ...) -> Any:
        name = f"[{where}] {key}"
        n = len(labels)
        unit_text = units[0] if len(set(units)) == 1 else ", ".join(units)
        if key not in table:
            if default is ...:
                raise self.fail(f"{name} is missing (expected {what}: an array of {n} numbers [{unit_text}])")
            return default
        value = table[key]
        if not isinstance(value, list) or len(value) != n:
            raise self.fail(f"{name} must be an array of {n} numbers ({', '.join(labels)}) "
                            f"[{unit_text}], found {_show(value)}")
        return tuple(self._value(v, f"{name}[{i}] ({labels[i]})", units[i], what, check)
                     for i, v in enumerate(value))


_POSITIVE = ("> 0", lambda v: v > 0)
_NON_NEGATIVE = (">= 0", lambda v: v >= 0)
_ANY = ("finite", lambda v: True)
_ANGLE = (f"within [{ORIENTATION_RANGE_DEG[0]:g}, {ORIENTATION_RANGE_DEG[1]:g}]",
          lambda v: ORIENTATION_RANGE_DEG[0] <= v <= ORIENTATION_RANGE_DEG[1])

_TABLES: dict[str, tuple[str, ...]] = {
    "rig": ("pendulum_length", "half_separation", "arm_mass", "arm_cg", "arm_inertia"),
    "body": ("mass",),
    "imu": ("position", "orientation", "filter_delay", "resolution"),
}
_TOP_KEYS = ("version", *_TABLES)
_RESOLUTION_LABELS = ("p", "q", "r", "ax", "ay", "az")
_RESOLUTION_UNITS = ("rad/s",) * 3 + ("m/s^2",) * 3


def parse_rig(text: str, source: str = "<rig>") -> Rig:
    """A Rig from the text of a version-1 rig file.

    text : the TOML text
    source : name of the file, used in error messages
    Raises RigFileError (one line: file, key, expected, found) for any invalid, missing or unknown key.
    """
    c = _Checker(source)
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise c.fail(f"not valid TOML: {e}") from None
    for key, value in doc.items():
        if key not in _TOP_KEYS:
            found = f"table [{key}]" if isinstance(value, dict) else f"key {key}"
            raise c.fail(f"unknown {found} (expected one of: version, "
                         f"{', '.join('[' + t + ']' for t in _TABLES)})")
    if "version" in doc:
        version = doc["version"]
        if not _is_number(version) or version != FORMAT_VERSION:
            raise c.fail(f"version must be {FORMAT_VERSION}, found {_show(version)}")
    rig_t = c.table(doc, "rig", _TABLES["rig"])
    body_t = c.table(doc, "body", _TABLES["body"])
    imu_t = c.table(doc, "imu", _TABLES["imu"])
    return Rig(
        pendulum_length=c.number(rig_t, "rig", "pendulum_length", "m", "the arm length R_o", _POSITIVE),
        half_separation=c.number(rig_t, "rig", "half_separation", "m",
                                 "half the distance d between the arms", _POSITIVE),
        arm_mass=c.number(rig_t, "rig", "arm_mass", "kg", "the mass of each arm", _NON_NEGATIVE,
                          default=None),
        arm_cg=c.number(rig_t, "rig", "arm_cg", "m", "each arm's c.g. below its upper hinge", _POSITIVE,
                        default=None),
        arm_inertia=c.number(rig_t, "rig", "arm_inertia", "kg m^2",
                             "each arm's inertia about its c.g., perpendicular to it", _NON_NEGATIVE,
                             default=None),
        mass=c.number(body_t, "body", "mass", "kg", "the total suspended mass", _POSITIVE),
        imu_position=c.vector(imu_t, "imu", "position", ("m",) * 3, "the IMU position from O in F_B",
                              _ANY, ("x", "y", "z")),
        imu_orientation_deg=c.vector(imu_t, "imu", "orientation", ("deg",) * 3,
                                     "the IMU yaw, pitch, roll in F_B", _ANGLE,
                                     ("psi", "theta", "phi"), default=DEFAULT_ORIENTATION_DEG),
        filter_delay=c.number(imu_t, "imu", "filter_delay", "s", "the anti-aliasing filter delay",
                              _NON_NEGATIVE, default=DEFAULT_FILTER_DELAY),
        resolution=c.vector(imu_t, "imu", "resolution", _RESOLUTION_UNITS, "the channel resolutions",
                            _POSITIVE, _RESOLUTION_LABELS, default=DEFAULT_RESOLUTION),
        source=source,
        text=text,
    )


def load_rig(path: str | Path) -> Rig:
    """A Rig read from a rig file; RigFileError if the file is missing, unreadable or invalid."""
    source = str(path)
    with open_input(path, RigFileError, "rig file", "a rig file (.toml)") as f:
        data = f.read()
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise RigFileError(f"{source}: not valid TOML: not UTF-8 text (byte {e.start})") from None
    return parse_rig(text, source)


def _toml_float(value: float) -> str:
    # repr is the shortest text that reads back to the same float, and is valid TOML for finite values
    return repr(float(value))


def _toml_array(values: tuple[float, ...]) -> str:
    return "[" + ", ".join(_toml_float(v) for v in values) + "]"


def dump_rig(rig: Rig) -> str:
    """The text of a version-1 rig file that parse_rig reads back to an equal Rig."""
    lines = [
        "# station rig file",
        f"version = {FORMAT_VERSION}",
        "",
        "[rig]",
        f"pendulum_length = {_toml_float(rig.pendulum_length)}  # R_o [m]",
        f"half_separation = {_toml_float(rig.half_separation)}  # d [m]",
    ]
    if rig.arm_mass is not None:
        lines.append(f"arm_mass = {_toml_float(rig.arm_mass)}  # each arm [kg]")
    if rig.arm_cg is not None:
        lines.append(f"arm_cg = {_toml_float(rig.arm_cg)}  # each arm's c.g. below its upper hinge [m]")
    if rig.arm_inertia is not None:
        lines.append(f"arm_inertia = {_toml_float(rig.arm_inertia)}  # about the arm's c.g. [kg m^2]")
    lines += [
        "",
        "[body]",
        f"mass = {_toml_float(rig.mass)}  # total suspended mass [kg]",
        "",
        "[imu]",
        f"position = {_toml_array(rig.imu_position)}  # from O in F_B [m]",
        f"orientation = {_toml_array(rig.imu_orientation_deg)}  # psi_M, theta_M, phi_M [deg]",
        f"filter_delay = {_toml_float(rig.filter_delay)}  # [s]",
        f"resolution = {_toml_array(rig.resolution)}  # p q r [rad/s], ax ay az [m/s^2]",
        "",
    ]
    return "\n".join(lines)
