"""The aircraft's side of the rig (values of the rig file's [aircraft] tables) and what the station
reports per load condition: raw (test weights included, as the paper's Table 1 rows A, B, C),
corrected (test weights removed: B-corrected, C-corrected), and, only when asked, with the
user-given added air inertia removed (an explicit step: never mixed in silently).

Added air mass (the air the aircraft sets moving when it swings) appears in the estimates as
extra apparent inertia. The station does not model it; the user may state its inertia about the
aircraft's c.g. in F_A (e.g. from a calibration swing of a dummy of known inertia, or a handbook
estimate), and `remove_added_air` subtracts it from the converted tensor:

    I_A(air removed) = I_A - I_air                      [kg m^2]   (sigma: the user's sigma added in quadrature)
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import StationError
from . import combine as cb
from .conversion import MassItem, SwingEstimate
from .tensors import COMPONENTS

ATTITUDE_MATCH_DEG = 0.5
"""A recording's stated attitude selects the attachment whose nominal attitude lies within this [deg]."""


@dataclass(frozen=True)
class Attachment:
    """One way the aircraft hangs: a beam position and yaw, and where O then lies in F_A.

    name : e.g. "aft" or "yaw45";  pitch_deg, yaw_deg : its nominal attitude [deg], matching the
    recordings' pitch_attitude_deg / yaw_attitude_deg metadata;  origin : O in F_A [m]
    parts : rig parts hanging in this attachment only (suspension beam, lower links) [F_A]
    """

    name: str
    origin: tuple[float, float, float]
    pitch_deg: float | None = None
    yaw_deg: float | None = None
    parts: tuple[MassItem, ...] = ()


@dataclass(frozen=True)
class AddedAir:
    """The user-given apparent inertia of the air moved with the aircraft, about cga, F_A axes.

    inertia : COMPONENTS [kg m^2];  sigma : their 1-sigma [kg m^2] (0: exact);  source : what it rests on
    """

    inertia: tuple[float, ...]
    sigma: tuple[float, ...] = (0.0,) * 6
    source: str = ""


@dataclass(frozen=True)
class AircraftSetup:
    """The rig file's [aircraft] tables as values (station.io.aircraftfile reads them).

    name : the aircraft's name ("" if not given)
    parts : rig parts hanging in every attachment (suspension frame, ...) [F_A]
    attachments : the beam positions and yaws
    test_weights : {load condition: test weights added for it} [F_A]
    added_air : the added air inertia, or None
    """

    name: str = ""
    parts: tuple[MassItem, ...] = ()
    attachments: tuple[Attachment, ...] = ()
    test_weights: dict[str, tuple[MassItem, ...]] = field(default_factory=dict)
    added_air: AddedAir | None = None

    def attachment(self, pitch_deg: float | None, yaw_deg: float | None, where: str = "the swing") -> Attachment:
        """The attachment for a stated attitude (the only one where one is defined and the attitude is
        not stated); StationError naming what is defined otherwise."""
        if not self.attachments:
            raise StationError(f"{where}: the rig file has no [[aircraft.attachment]] (where O lies in F_A)")
        if pitch_deg is None and yaw_deg is None:
            if len(self.attachments) == 1:
                return self.attachments[0]
            raise StationError(f"{where}: states no pitch or yaw attitude, and the rig file defines "
                               f"{len(self.attachments)} attachments ({_list(self.attachments)}); record or "
                               "import with --pitch-attitude/--yaw-attitude")
        p = 0.0 if pitch_deg is None else pitch_deg
        y = 0.0 if yaw_deg is None else yaw_deg
        for a in self.attachments:
            ap = 0.0 if a.pitch_deg is None else a.pitch_deg
            ay = 0.0 if a.yaw_deg is None else a.yaw_deg
            if abs(ap - p) <= ATTITUDE_MATCH_DEG and abs(_wrap(ay - y)) <= ATTITUDE_MATCH_DEG:
                return a
        raise StationError(f"{where}: no [[aircraft.attachment]] for pitch {p:g} deg, yaw {y:g} deg "
                           f"(defined: {_list(self.attachments)})")

    def hanging(self, attachment: Attachment, load_condition: str, remove_test_weights: bool) -> cb.Hanging:
        """What hangs with the aircraft in this attachment and what is removed."""
        removed = self.parts + attachment.parts
        if remove_test_weights:
            removed = removed + self.test_weights.get(load_condition, ())
        return cb.Hanging(attachment.origin, removed)


def _wrap(deg: float) -> float:
    return (deg + 180.0) % 360.0 - 180.0


def _list(atts: Sequence[Attachment]) -> str:
    return ", ".join(f"{a.name} (pitch {a.pitch_deg if a.pitch_deg is not None else 0:g}, "
                     f"yaw {a.yaw_deg if a.yaw_deg is not None else 0:g} deg)" for a in atts)


@dataclass(frozen=True)
class Scatter:
    """Reproducibility of one parameter over the swings of one configuration (the paper's Fig. 6).

    values, sigma_cr : each swing's estimate and its Cramer-Rao sigma [unit];  mean [unit];
    scatter : standard deviation over the swings (ddof 1; None for one swing) [unit]
    """

    name: str
    unit: str
    swings: tuple[str, ...]
    values: tuple[float, ...]
    sigma_cr: tuple[float | None, ...]
    mean: float
    scatter: float | None

    def to_json(self) -> dict:
        return {"unit": self.unit, "mean": cb._num(self.mean), "scatter": cb._num(self.scatter),
                "swings": [{"name": n, "value": cb._num(v), "sigma": cb._num(s)}
                           for n, v, s in zip(self.swings, self.values, self.sigma_cr)]}


REPRODUCED = (("r", "m"), ("e", "m"), ("Iy_B", "kg m^2"), ("Iz_B", "kg m^2"), ("Iyz_B", "kg m^2"))


def reproducibility(swings: Sequence[SwingEstimate]) -> dict[str, dict[str, Scatter]]:
    """{attachment: {parameter: Scatter}} over the swings of one load condition."""
    out: dict[str, dict[str, Scatter]] = {}
    for att in dict.fromkeys(s.attachment for s in swings):
        group = [s for s in swings if s.attachment == att]
        out[att] = {}
        for name, unit in REPRODUCED:
            v = np.array([s.values[name] for s in group])
            out[att][name] = Scatter(name, unit, tuple(s.name for s in group), tuple(float(x) for x in v),
                                     tuple(s.sigma_cr.get(name) for s in group), float(v.mean()),
                                     float(v.std(ddof=1)) if len(v) > 1 else None)
    return out


@dataclass(frozen=True)
class LoadCondition:
    """The aircraft of one load condition: raw (test weights on), corrected (test weights removed),
    the added air removed (or None), and the reproducibility of the swings."""

    name: str
    raw: cb.Combined
    corrected: cb.Combined
    air_removed: cb.Combined | None
    test_weights: tuple[MassItem, ...]
    reproducibility: dict[str, dict[str, Scatter]]


def load_conditions(swings: Sequence[SwingEstimate], setup: AircraftSetup, remove_added_air: bool = False
                    ) -> dict[str, LoadCondition]:
    """Every load condition's result, in the order the swings name them."""
    if remove_added_air and setup.added_air is None:
        raise StationError("the added air is to be removed, but the rig file has no [aircraft.added_air]")
    out = {}
    for lc in dict.fromkeys(s.load_condition for s in swings):
        group = [s for s in swings if s.load_condition == lc]
        atts = [next(a for a in setup.attachments if a.name == s.attachment) for s in group]
        raw = cb.combine(group, [setup.hanging(a, lc, False) for a in atts])
        corr = cb.combine(group, [setup.hanging(a, lc, True) for a in atts])
        air = remove_air(corr, setup.added_air) if remove_added_air else None
        out[lc] = LoadCondition(lc, raw, corr, air, setup.test_weights.get(lc, ()), reproducibility(group))
    return out


def remove_air(result: cb.Combined, air: AddedAir) -> cb.Combined:
    """result with the added air inertia subtracted (the explicit correction step; module docstring)."""
    inertia = {}
    for k, name in enumerate(COMPONENTS):
        q = result.inertia[name]
        if q.value is None:
            inertia[name] = q
            continue
        inertia[name] = cb.Quantity(q.value - air.inertia[k], math.hypot(q.sigma or 0.0, air.sigma[k]), q.unit)
    cov = result.covariance.copy()
    cov[3:, 3:] += np.diag(np.asarray(air.sigma, dtype=float) ** 2)
    return replace(result, inertia=inertia, covariance=cov)
