"""The rig file's optional [aircraft] tables: the aircraft datum, the rig's own parts, test weights,
added air (docs/rig-file.md, "Aircraft"). Read into station.aircraft.setup.AircraftSetup.

    [aircraft]
    name = "DHC-2 Beaver"                  # optional
    [[aircraft.part]]                      # rig parts hanging in every attachment (frame, ...)
    name = "suspension frame"
    mass = 80.0                            # [kg]
    cg = [0.50, 0.0, -1.40]                # c.g. in F_A from the datum [m]
    inertia = [60, 5, 60, 0, 0, 0]         # Ixx Iyy Izz Ixy Ixz Iyz about its c.g., F_A axes [kg m^2]; optional
    [[aircraft.attachment]]                # one per beam position / yaw
    name = "aft"
    pitch_attitude = 5.0                   # nominal [deg]; optional, default 0 (matches the recordings'
    yaw_attitude = 0.0                     #  pitch_attitude_deg / yaw_attitude_deg)
    origin = [0.60, 0.0, -1.20]            # O (the knife edges' midpoint) in F_A [m]
    [[aircraft.attachment.part]]           # rig parts of this attachment only (beam, lower links)
    ...
    [[aircraft.test_weight]]
    load_condition = "B"
    name = "left wing weight"; mass = 50.0; cg = [0.5, -3.0, -0.6]   # inertia optional
    [aircraft.added_air]                   # optional, removed only when asked (station inertia --remove-added-air)
    inertia = [...]; sigma = [...]; source = "..."

Every key is checked (one-line RigFileError naming the key, what was expected and what was found);
unknown keys are errors. This module does not import station.io.rigfile (which calls it).
"""
from __future__ import annotations

import math
import tomllib
from typing import Any

from ..aircraft.conversion import MassItem
from ..aircraft.setup import AddedAir, AircraftSetup, Attachment
from ..errors import RigFileError

_PART_KEYS = ("name", "mass", "cg", "inertia")
_ATTACH_KEYS = ("name", "pitch_attitude", "yaw_attitude", "origin", "part")
_WEIGHT_KEYS = ("load_condition", *_PART_KEYS)
_AIR_KEYS = ("inertia", "sigma", "source")
_TOP = ("name", "part", "attachment", "test_weight", "added_air")
_INERTIA_LABELS = ("Ixx", "Iyy", "Izz", "Ixy", "Ixz", "Iyz")
MAX_POSITION = 1000.0
"""[m] largest |coordinate| of a position in F_A (an airliner spans 80 m)."""


def _shown(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return repr(v)
    if isinstance(v, dict):
        return "a table"
    if isinstance(v, list):
        return "[" + ", ".join(_shown(x) for x in v) + "]"
    return repr(v)


class _Reader:
    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, msg: str) -> RigFileError:
        return RigFileError(f"{self.source}: {msg}")

    def keys(self, t: Any, where: str, allowed: tuple[str, ...]) -> dict:
        if not isinstance(t, dict):
            raise self.fail(f"{where} must be a table, found {_shown(t)}")
        for k in t:
            if k not in allowed:
                raise self.fail(f"unknown key {where} {k} (expected one of: {', '.join(allowed)})")
        return t

    def number(self, t: dict, where: str, key: str, unit: str, what: str, positive: bool = False,
               default: Any = ...) -> Any:
        if key not in t:
            if default is ...:
                raise self.fail(f"{where} {key} is missing (expected {what} [{unit}])")
            return default
        return self._num(t[key], f"{where} {key}", unit, what, positive)

    def _num(self, v: Any, name: str, unit: str, what: str, positive: bool) -> float:
        if not isinstance(v, (int, float)) or isinstance(v, bool):
            raise self.fail(f"{name} must be a number ({what} [{unit}]), found {_shown(v)}")
        x = float(v)
        if not math.isfinite(x):
            raise self.fail(f"{name} must be a finite number [{unit}], found {_shown(v)}")
        if positive and x <= 0:
            raise self.fail(f"{name} must be > 0 {unit}, found {_shown(v)}")
        return x

    def vector(self, t: dict, where: str, key: str, labels: tuple[str, ...], unit: str, what: str,
               default: Any = ..., limit: float | None = None, non_negative: tuple[int, ...] = ()) -> Any:
        name = f"{where} {key}"
        if key not in t:
            if default is ...:
                raise self.fail(f"{name} is missing (expected {what}: an array of {len(labels)} numbers [{unit}])")
            return default
        v = t[key]
        if not isinstance(v, list) or len(v) != len(labels):
            raise self.fail(f"{name} must be an array of {len(labels)} numbers ({', '.join(labels)}) [{unit}], "
                            f"found {_shown(v)}")
        out = tuple(self._num(x, f"{name}[{i}] ({labels[i]})", unit, what, False) for i, x in enumerate(v))
        for i, x in enumerate(out):
            if limit is not None and abs(x) > limit:
                raise self.fail(f"{name}[{i}] ({labels[i]}) must be within [-{limit:g}, {limit:g}] {unit}, "
                                f"found {_shown(v[i])}")
            if i in non_negative and x < 0:
                raise self.fail(f"{name}[{i}] ({labels[i]}) must be >= 0 {unit}, found {_shown(v[i])}")
        return out

    def text(self, t: dict, where: str, key: str, default: Any = ...) -> Any:
        if key not in t:
            if default is ...:
                raise self.fail(f"{where} {key} is missing (expected a name in quotes)")
            return default
        v = t[key]
        if not isinstance(v, str) or not v.strip():
            raise self.fail(f"{where} {key} must be a non-empty string, found {_shown(v)}")
        return v

    def array(self, t: dict, where: str, key: str) -> list:
        v = t.get(key, [])
        if not isinstance(v, list) or not all(isinstance(x, dict) for x in v):
            raise self.fail(f"{where} {key} must be an array of tables [[{where.strip('[]')}.{key}]], "
                            f"found {_shown(v)}")
        return v

    def item(self, t: Any, where: str, keys: tuple[str, ...]) -> MassItem:
        t = self.keys(t, where, keys)
        inertia = self.vector(t, where, "inertia", _INERTIA_LABELS, "kg m^2",
                              "its own inertia about its c.g. in F_A axes", default=(0.0,) * 6,
                              non_negative=(0, 1, 2))
        ixx, iyy, izz = inertia[:3]
        if ixx > iyy + izz + 1e-9 * (ixx + iyy + izz) or iyy > ixx + izz + 1e-9 * (ixx + iyy + izz) \
                or izz > ixx + iyy + 1e-9 * (ixx + iyy + izz):
            raise self.fail(f"{where} inertia must satisfy the triangle inequality of a body's moments "
                            f"(each at most the sum of the other two), found {_shown(t['inertia'])}")
        return MassItem(self.text(t, where, "name"),
                        self.number(t, where, "mass", "kg", "its mass", positive=True),
                        self.vector(t, where, "cg", ("x", "y", "z"), "m", "its c.g. in F_A from the datum",
                                    limit=MAX_POSITION),
                        inertia)


def parse_aircraft(doc: dict, source: str = "<rig>") -> AircraftSetup | None:
    """The [aircraft] tables of a parsed rig file (None if it has none); RigFileError if invalid."""
    if "aircraft" not in doc:
        return None
    r = _Reader(source)
    a = r.keys(doc["aircraft"], "[aircraft]", _TOP)
    parts = tuple(r.item(p, f"[[aircraft.part]] #{i + 1}", _PART_KEYS)
                  for i, p in enumerate(r.array(a, "[aircraft]", "part")))
    atts = []
    for i, t in enumerate(r.array(a, "[aircraft]", "attachment")):
        where = f"[[aircraft.attachment]] #{i + 1}"
        t = r.keys(t, where, _ATTACH_KEYS)
        atts.append(Attachment(
            name=r.text(t, where, "name"),
            origin=r.vector(t, where, "origin", ("x", "y", "z"), "m", "O, the knife edges' midpoint, in F_A",
                            limit=MAX_POSITION),
            pitch_deg=_angle(r, t, where, "pitch_attitude"),
            yaw_deg=_angle(r, t, where, "yaw_attitude"),
            parts=tuple(r.item(p, f"{where} part #{j + 1}", _PART_KEYS)
                        for j, p in enumerate(r.array(t, where, "part")))))
    names = [x.name for x in atts]
    for n in names:
        if names.count(n) > 1:
            raise r.fail(f"[[aircraft.attachment]] name {n!r} is given {names.count(n)} times (names must differ)")
    for i, x in enumerate(atts):
        for y in atts[:i]:
            if (x.pitch_deg or 0.0) == (y.pitch_deg or 0.0) and (x.yaw_deg or 0.0) == (y.yaw_deg or 0.0):
                raise r.fail(f"[[aircraft.attachment]] {x.name!r} and {y.name!r} state the same attitude "
                             f"(pitch {x.pitch_deg or 0.0:g}, yaw {x.yaw_deg or 0.0:g} deg): a recording "
                             "could not tell them apart")
    weights: dict[str, tuple[MassItem, ...]] = {}
    for i, t in enumerate(r.array(a, "[aircraft]", "test_weight")):
        where = f"[[aircraft.test_weight]] #{i + 1}"
        t = r.keys(t, where, _WEIGHT_KEYS)
        lc = r.text(t, where, "load_condition")
        item = r.item({k: v for k, v in t.items() if k != "load_condition"}, where, _PART_KEYS)
        weights[lc] = weights.get(lc, ()) + (item,)
    air = None
    if "added_air" in a:
        t = r.keys(a["added_air"], "[aircraft.added_air]", _AIR_KEYS)
        air = AddedAir(
            inertia=r.vector(t, "[aircraft.added_air]", "inertia", _INERTIA_LABELS, "kg m^2",
                             "the added air's apparent inertia about the aircraft's c.g., F_A axes",
                             non_negative=(0, 1, 2)),
            sigma=r.vector(t, "[aircraft.added_air]", "sigma", _INERTIA_LABELS, "kg m^2",
                           "the 1-sigma of inertia", default=(0.0,) * 6, non_negative=tuple(range(6))),
            source=r.text(t, "[aircraft.added_air]", "source", default=""))
    return AircraftSetup(name=r.text(a, "[aircraft]", "name", default=""), parts=parts, attachments=tuple(atts),
                         test_weights=weights, added_air=air)


def _angle(r: _Reader, t: dict, where: str, key: str) -> float | None:
    v = r.number(t, where, key, "deg", "the nominal attitude", default=None)
    if v is not None and not -360.0 <= v <= 360.0:
        raise r.fail(f"{where} {key} must be within [-360, 360] deg, found {_shown(t[key])}")
    return v


def aircraft_of(text: str | None, source: str = "<rig>") -> AircraftSetup | None:
    """The [aircraft] tables of a rig file's text (a recording's rig.toml), None if it has none."""
    if text is None:
        return None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise RigFileError(f"{source}: not valid TOML: {e}") from None
    return parse_aircraft(doc, source)


def _arr(v) -> str:
    return "[" + ", ".join(repr(float(x)) for x in v) + "]"


def _item_lines(header: str, k: MassItem, extra: str = "") -> list[str]:
    lines = [header, *([extra] if extra else []), f"name = {k.name!r}".replace("'", '"'),
             f"mass = {float(k.mass)!r}", f"cg = {_arr(k.cg)}"]
    if any(k.inertia):
        lines.append(f"inertia = {_arr(k.inertia)}")
    return lines + [""]


def dump_aircraft(setup: AircraftSetup) -> str:
    """The [aircraft] tables' text for a setup (parse_aircraft reads it back to an equal setup); to
    be appended to a rig file (station.io.rigfile.dump_rig)."""
    lines = ["[aircraft]"]
    if setup.name:
        lines.append(f'name = "{setup.name}"')
    lines.append("")
    for k in setup.parts:
        lines += _item_lines("[[aircraft.part]]", k)
    for a in setup.attachments:
        lines += ["[[aircraft.attachment]]", f'name = "{a.name}"']
        if a.pitch_deg is not None:
            lines.append(f"pitch_attitude = {float(a.pitch_deg)!r}")
        if a.yaw_deg is not None:
            lines.append(f"yaw_attitude = {float(a.yaw_deg)!r}")
        lines += [f"origin = {_arr(a.origin)}", ""]
        for k in a.parts:
            lines += _item_lines("[[aircraft.attachment.part]]", k)
    for lc, items in setup.test_weights.items():
        for k in items:
            lines += _item_lines("[[aircraft.test_weight]]", k, f'load_condition = "{lc}"')
    if setup.added_air is not None:
        air = setup.added_air
        lines += ["[aircraft.added_air]", f"inertia = {_arr(air.inertia)}", f"sigma = {_arr(air.sigma)}"]
        if air.source:
            lines.append(f'source = "{air.source}"')
        lines.append("")
    return "\n".join(lines)


_ROUGH_KEYS = ("mass", "cg", "inertia", "imu", "r", "e")


def parse_rough(text: str, source: str = "<aircraft>"):
    """A rough aircraft file for `station plan` (docs/aircraft-inertia.md)::

        [aircraft]
        mass = 1916.0                      # [kg]
        cg = [0.53, 0.0, -0.78]            # in F_A [m]
        inertia = [5400, 6900, 11000, 0, 100, 0]   # Ixx Iyy Izz Ixy Ixz Iyz about the c.g., F_A [kg m^2]
        imu = [1.5, 0.25, -0.5]            # the IMU's position in F_A [m]; optional, default the c.g.
        r = 0.40                           # depth of the suspended c.g. below O [m]; optional, default 0.40
        e = 0.0                            # its lateral offset [m]; optional, default 0

    Returns (station.aircraft.scenario.Aircraft, imu position, r, e); RigFileError (one line) if invalid.
    """
    from ..aircraft.scenario import Aircraft
    r_ = _Reader(source)
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise r_.fail(f"not valid TOML: {e}") from None
    for k in doc:
        if k != "aircraft":
            raise r_.fail(f"unknown {'table [' + k + ']' if isinstance(doc[k], dict) else 'key ' + k} "
                          "(expected one table [aircraft])")
    if "aircraft" not in doc:
        raise r_.fail("missing table [aircraft] (expected keys: " + ", ".join(_ROUGH_KEYS) + ")")
    t = r_.keys(doc["aircraft"], "[aircraft]", _ROUGH_KEYS)
    inertia = r_.vector(t, "[aircraft]", "inertia", _INERTIA_LABELS, "kg m^2",
                        "the rough tensor about the c.g., F_A axes", non_negative=(0, 1, 2))
    cg = r_.vector(t, "[aircraft]", "cg", ("x", "y", "z"), "m", "the c.g. in F_A", limit=MAX_POSITION)
    aircraft = Aircraft(r_.number(t, "[aircraft]", "mass", "kg", "the aircraft's mass", positive=True), cg, inertia)
    imu = r_.vector(t, "[aircraft]", "imu", ("x", "y", "z"), "m", "the IMU's position in F_A", default=cg,
                    limit=MAX_POSITION)
    depth = r_.number(t, "[aircraft]", "r", "m", "the suspended c.g.'s depth below O", positive=True, default=0.40)
    offset = r_.number(t, "[aircraft]", "e", "m", "the suspended c.g.'s lateral offset", default=0.0)
    return aircraft, imu, depth, offset
