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
`load_rig` (and the reader of a recording's rig.toml) also keeps every value within the plausible
ranges of station.rig.PLAUSIBLE (`check_plausible`); `parse_rig` alone checks signs and finiteness.
The built-in rigs (presets) are station/presets/<name>.toml (station.io.presets).
"""
from __future__ import annotations

import difflib
import math
import tomllib
from pathlib import Path
from typing import Any, Callable

from ..errors import RigFileError
from .aircraftfile import parse_aircraft
from .files import open_input
from ..rig import (DEFAULT_FILTER_DELAY, DEFAULT_ORIENTATION_DEG, DEFAULT_RESOLUTION, ORIENTATION_RANGE_DEG,
                   PLAUSIBLE, Rig)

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
        self.errors: list[str] = []   # every error found so far (a file reports all, not the first)
        self.unknown: dict[str, list[str]] = {}   # table -> its unknown keys (typos)

    def fail(self, message: str) -> RigFileError:
        return RigFileError(f"{self.source}: {message}")

    def collect(self, call: Callable[..., Any], *args: Any, **kw: Any) -> Any:
        """call(*args, **kw), or None with its error kept in `errors`."""
        try:
            return call(*args, **kw)
        except RigFileError as e:
            self.errors.append(str(e).removeprefix(f"{self.source}: "))
            return None

    def _misspelt(self, table: str, key: str) -> bool:
        """Whether a missing key is explained by an unknown key of its table that is a typo of it (the
        unknown key is reported; "missing" would say the same thing twice)."""
        return bool(difflib.get_close_matches(key, self.unknown.get(table, []), n=1, cutoff=0.8))

    def raise_errors(self) -> None:
        """RigFileError, one line, with every error found: "<file>: E" or "<file>: N errors: E1; E2; ..."."""
        if len(self.errors) == 1:
            raise self.fail(self.errors[0])
        if self.errors:
            raise self.fail(f"{len(self.errors)} errors: " + "; ".join(self.errors))

    def table(self, doc: dict, name: str, keys: tuple[str, ...]) -> dict:
        if name not in doc:
            raise self.fail(f"missing table [{name}] (expected keys: {', '.join(keys)})")
        table = doc[name]
        if not isinstance(table, dict):
            raise self.fail(f"{name} must be a table [{name}], found {_show(table)}")
        for key in table:
            if key not in keys:
                self.errors.append(f"unknown key [{name}] {key} (expected one of: {', '.join(keys)})")
                self.unknown.setdefault(name, []).append(key)
        return table

    def number(self, table: dict, where: str, key: str, unit: str, what: str,
               check: tuple[str, Callable[[float], bool]], default: Any = ...) -> Any:
        name = f"[{where}] {key}"
        if key not in table:
            if default is ... and not self._misspelt(where, key):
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
            if default is ... and not self._misspelt(where, key):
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
_UNCERTAIN_KEYS = ("pendulum_length", "half_separation", "mass", "arm_mass", "arm_cg", "arm_inertia",
                   "filter_delay", "imu")
_TOP_KEYS = ("version", *_TABLES, "uncertainty", "aircraft")   # [aircraft]: station.io.aircraftfile
_RESOLUTION_LABELS = ("p", "q", "r", "ax", "ay", "az")
_RESOLUTION_UNITS = ("rad/s",) * 3 + ("m/s^2",) * 3


def parse_rig(text: str, source: str = "<rig>") -> Rig:
    """A Rig from the text of a version-1 rig file.

    text : the TOML text
    source : name of the file, used in error messages
    Raises RigFileError (one line: file, key, expected, found) for any invalid, missing or unknown key;
    a file with several errors gets them all in that line ("<file>: N errors: E1; E2; ...").
    """
    c = _Checker(source)
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise c.fail(f"not valid TOML: {e}") from None
    for key, value in doc.items():
        if key not in _TOP_KEYS:
            found = f"table [{key}]" if isinstance(value, dict) else f"key {key}"
            c.errors.append(f"unknown {found} (expected one of: version, "
                            f"{', '.join('[' + t + ']' for t in (*_TABLES, 'uncertainty'))})")
    if "version" in doc:
        version = doc["version"]
        if not _is_number(version) or version != FORMAT_VERSION:
            c.errors.append(f"version must be {FORMAT_VERSION}, found {_show(version)}")
    rig_t = c.collect(c.table, doc, "rig", _TABLES["rig"])
    body_t = c.collect(c.table, doc, "body", _TABLES["body"])
    imu_t = c.collect(c.table, doc, "imu", _TABLES["imu"])
    uncertainty = c.collect(_uncertainty, c, doc)

    def get(table: dict | None, check: Callable[..., Any], *args: Any, **kw: Any) -> Any:
        # a key of a missing table is not reported again
        return None if table is None else c.collect(check, table, *args, **kw)

    c.collect(parse_aircraft, doc, source)   # checked here; station.io.aircraftfile.aircraft_of reads it from text
    values = dict(
        pendulum_length=get(rig_t, c.number, "rig", "pendulum_length", "m", "the arm length R_o", _POSITIVE),
        half_separation=get(rig_t, c.number, "rig", "half_separation", "m",
                            "half the distance d between the arms", _POSITIVE),
        arm_mass=get(rig_t, c.number, "rig", "arm_mass", "kg", "the mass of each arm", _NON_NEGATIVE,
                     default=None),
        arm_cg=get(rig_t, c.number, "rig", "arm_cg", "m", "each arm's c.g. below its upper hinge", _POSITIVE,
                   default=None),
        arm_inertia=get(rig_t, c.number, "rig", "arm_inertia", "kg m^2",
                        "each arm's inertia about its c.g., perpendicular to it", _NON_NEGATIVE,
                        default=None),
        mass=get(body_t, c.number, "body", "mass", "kg", "the total suspended mass", _POSITIVE),
        imu_position=get(imu_t, c.vector, "imu", "position", ("m",) * 3, "the IMU position from O in F_B",
                         _ANY, ("x", "y", "z")),
        imu_orientation_deg=get(imu_t, c.vector, "imu", "orientation", ("deg",) * 3,
                                "the IMU yaw, pitch, roll in F_B", _ANGLE,
                                ("psi", "theta", "phi"), default=DEFAULT_ORIENTATION_DEG),
        filter_delay=get(imu_t, c.number, "imu", "filter_delay", "s", "the anti-aliasing filter delay",
                         _NON_NEGATIVE, default=DEFAULT_FILTER_DELAY),
        resolution=get(imu_t, c.vector, "imu", "resolution", _RESOLUTION_UNITS, "the channel resolutions",
                       _POSITIVE, _RESOLUTION_LABELS, default=DEFAULT_RESOLUTION),
        uncertainty=uncertainty,
        source=source,
        text=text,
    )
    c.raise_errors()
    return Rig(**values)


def _uncertainty(c: _Checker, doc: dict) -> tuple[tuple[str, float], ...]:
    """The optional [uncertainty] table: a 1-sigma value (>= 0) for measured keys, same names and
    units as where they are given; `imu.position` is an array of three. Zero or absent: exact."""
    if "uncertainty" not in doc:
        return ()
    t = c.table(doc, "uncertainty", _UNCERTAIN_KEYS)
    given = {k: _UNIT[k] for k in _UNCERTAIN_KEYS if k in t and k != "imu"}
    out: dict[str, float] = {}
    for key, unit in given.items():
        out[key] = c.number(t, "uncertainty", key, unit, f"the 1-sigma uncertainty of {key}", _NON_NEGATIVE)
    if "imu" in t:
        imu = t["imu"]
        if not isinstance(imu, dict):
            raise c.fail(f"[uncertainty] imu must be a table (imu.position = [x, y, z]), found {_show(imu)}")
        for key in imu:
            if key != "position":
                raise c.fail(f"unknown key [uncertainty] imu.{key} (expected: imu.position)")
        pos = c.vector({"imu.position": imu["position"]} if "position" in imu else {}, "uncertainty",
                       "imu.position", ("m",) * 3,
                       "the 1-sigma uncertainty of the IMU position", _NON_NEGATIVE, ("x", "y", "z"))
        for axis, v in zip("xyz", pos):
            out[f"imu.position.{axis}"] = v
    return tuple((k, v) for k, v in out.items() if v > 0.0)


_UNIT = {"pendulum_length": "m", "half_separation": "m", "mass": "kg", "arm_mass": "kg", "arm_cg": "m",
         "arm_inertia": "kg m^2", "filter_delay": "s"}


_PLAUSIBLE_KEYS: tuple[tuple[str, str, str, tuple[str, ...]], ...] = (
    # Rig attribute, file key, unit, PLAUSIBLE entry per element
    ("pendulum_length", "[rig] pendulum_length", "m", ("pendulum_length",)),
    ("half_separation", "[rig] half_separation", "m", ("half_separation",)),
    ("arm_mass", "[rig] arm_mass", "kg", ("arm_mass",)),
    ("arm_cg", "[rig] arm_cg", "m", ("arm_cg",)),
    ("arm_inertia", "[rig] arm_inertia", "kg m^2", ("arm_inertia",)),
    ("mass", "[body] mass", "kg", ("mass",)),
    ("imu_position", "[imu] position", "m", ("imu_position",) * 3),
    ("filter_delay", "[imu] filter_delay", "s", ("filter_delay",)),
    ("resolution", "[imu] resolution", "", ("resolution_gyro",) * 3 + ("resolution_accel",) * 3),
)


ARM_MASS_RATIO = 10.0
"""Each arm may weigh at most this many times the suspended mass."""


def check_plausible(rig: Rig, source: str | None = None) -> Rig:
    """rig itself if every value lies in its plausible range (station.rig.PLAUSIBLE), else a
    one-line RigFileError naming the key, the range and the value found.

    parse_rig checks signs and finiteness only; this keeps the values a file may carry within what
    a pendulum rig can be, so that no rig reaches the physics and overflows or degenerates there.
    source : the name for messages (default: rig.source)
    """
    where = source or rig.source or "<rig>"
    for attr, key, unit, ranges in _PLAUSIBLE_KEYS:
        value = getattr(rig, attr)
        if value is None:
            continue
        values = value if isinstance(value, tuple) else (value,)
        for i, (v, name) in enumerate(zip(values, ranges)):
            lo, hi = PLAUSIBLE[name]
            if lo <= v <= hi:
                continue
            label = key
            u = unit
            if len(values) > 1:
                labels = _RESOLUTION_LABELS if attr == "resolution" else ("x", "y", "z")
                label = f"{key}[{i}] ({labels[i]})"
                u = unit or _RESOLUTION_UNITS[i]
            raise RigFileError(f"{where}: {label} must be within [{lo:g}, {hi:g}] {u} for a plausible "
                               f"rig (docs/rig-file.md), found {_show(float(v))}")
    if rig.arm_mass is not None and rig.arm_mass > ARM_MASS_RATIO * rig.mass:
        raise RigFileError(f"{where}: [rig] arm_mass must be at most {ARM_MASS_RATIO:g} times [body] mass "
                           f"({ARM_MASS_RATIO * rig.mass:g} kg): arms that outweigh the body that much leave "
                           f"nothing of it to measure, found {_show(rig.arm_mass)}")
    for key, sigma in rig.uncertainty:
        _check_uncertainty(rig, where, key, sigma)
    if rig.arm_cg is not None and rig.arm_cg > rig.pendulum_length:
        raise RigFileError(f"{where}: [rig] arm_cg must be at most [rig] pendulum_length "
                           f"({rig.pendulum_length:g} m): the c.g. of an arm lies on it, found {_show(rig.arm_cg)}")
    return rig


UNCERTAINTY_FRACTION = 0.2
"""A stated 1-sigma may be at most this fraction of its value (R_o, d, m, the arms' values): the error
budget moves each input by +-1 sigma, which must leave a rig."""
UNCERTAINTY_ABSOLUTE = {"filter_delay": 0.05, "imu.position.x": 0.5, "imu.position.y": 0.5,
                        "imu.position.z": 0.5}
"""Largest stated 1-sigma of the inputs whose value may be zero [s, m]."""


def _check_uncertainty(rig: Rig, where: str, key: str, sigma: float) -> None:
    name = f"[uncertainty] {key}"
    if key in UNCERTAINTY_ABSOLUTE:
        limit = UNCERTAINTY_ABSOLUTE[key]
        if sigma > limit:
            raise RigFileError(f"{where}: {name} must be at most {limit:g} {_UNIT.get(key, 'm')}, found "
                               f"{_show(sigma)}")
        return
    value = getattr(rig, key)
    if value is None:
        raise RigFileError(f"{where}: {name} is given but [rig] {key} is not: state the value with its "
                           "uncertainty")
    if sigma > UNCERTAINTY_FRACTION * value:
        raise RigFileError(f"{where}: {name} must be at most {UNCERTAINTY_FRACTION:g} times the value "
                           f"({UNCERTAINTY_FRACTION * value:g} {_UNIT[key]}), found {_show(sigma)}")


def load_rig(path: str | Path) -> Rig:
    """A Rig read from a rig file; RigFileError if the file is missing, unreadable, invalid, or holds
    a value outside its plausible range (check_plausible)."""
    source = str(path)
    with open_input(path, RigFileError, "rig file", "a rig file (.toml)") as f:
        data = f.read()
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise RigFileError(f"{source}: not valid TOML: not UTF-8 text (byte {e.start})") from None
    return check_plausible(parse_rig(text, source))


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
    if rig.uncertainty:
        unc = dict(rig.uncertainty)
        lines.append("[uncertainty]  # 1-sigma of the measured values, same units")
        for key, value in unc.items():
            if not key.startswith("imu.position."):
                lines.append(f"{key} = {_toml_float(value)}")
        if any(k.startswith("imu.position.") for k in unc):
            pos = tuple(unc.get(f"imu.position.{a}", 0.0) for a in "xyz")
            lines.append(f"imu.position = {_toml_array(pos)}")
        lines.append("")
    return "\n".join(lines)
