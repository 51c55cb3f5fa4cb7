"""Planning a test: the sigma a proposed set of swings will give, before the aircraft is hung.

For each proposed attitude the rough aircraft (mass, c.g., tensor: a guess is enough) is hung
(station.aircraft.scenario) and the swing's Cramer-Rao covariance predicted from the information
matrix at the expected values, with the push of a typical swing and white noise of one resolution
plus quantisation on every channel (the instrument of station.simulation.instrument):

    M = sum_j S_j^T S_j / R_j ,   R_j = res_j^2 (1 + 1/12) ,   Cov(p) = M^+        (paper: the information matrix)

S the default model's sensitivities (station.estimation.problem), on the swing's sample times.
The swings' predicted covariances then go through the conversion (station.aircraft.combine) like
measured ones, so the plan's sigma and conditioning are what `station inertia` would report for
swings that match the prediction; bench/aircraft_plan.py compares them with Monte-Carlo fits.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np

from ..estimation import Problem, default_model
from ..estimation.problem import information
from ..model import get_variant
from ..params import FREE
from ..rig import Rig
from ..series import ImuSeries
from . import combine as cb
from . import conversion as cv
from . import scenario as sc
from .swing import estimate

QUANTISATION = 1.0 / 12.0
"""Variance of rounding to the resolution, in resolution^2."""


@dataclass(frozen=True)
class Plan:
    """A proposed set of swings and what it will give: the attitudes [deg] (pitch, yaw), the
    predicted result (sigma and conditioning; values are the rough aircraft's), and the swings'
    predicted sigma of r, e, Iy_B, Iz_B, Iyz_B."""

    attitudes: tuple[tuple[float, float], ...]
    result: cb.Combined
    swing_sigma: tuple[dict[str, float], ...]

    @property
    def undetermined(self) -> list[str]:
        return [k for k, v in self.result.conditioning.items() if v != cb.DETERMINED]


def swing_values(base: Rig, hung: sc.Hung, push: Mapping[str, float], imu_in_a) -> tuple[Rig, dict[str, float]]:
    """The rig of one attitude and every model parameter's expected value (the push's initial
    state and damping, the hung swing's inertia and roll terms, the IMU's position)."""
    rig, imu = sc.rig_for(base, hung, imu_in_a)
    values = dict(push)
    values.update({k: hung.swing[k] for k in ("r", "e", "Iy_B", "Iz_B", "Iyz_B", "Ixy_B", "Ixz_B")})
    values["dIx_B"] = hung.swing["Ix_B"] - (hung.swing["Iz_B"] - hung.swing["Iy_B"])
    values.update(imu)
    return rig, values


def predicted_covariance(rig: Rig, values: Mapping[str, float], seconds: float, rate: float,
                         model: str | None = None) -> tuple[dict[tuple[str, str], float], dict[str, float]]:
    """The Cramer-Rao covariance {(a, b): cov} of SWING_NAMES for a swing of `seconds` [s] sampled
    at `rate` [1/s] with these expected values, and the free parameters' sigma by name."""
    mdl = get_variant(model or default_model(rig))
    ps = mdl.default_parameters(rig)
    ps = ps.with_values({k: v for k, v in values.items() if k in ps})
    free = [p.name for p in ps if p.status == FREE]
    t = np.arange(int(round(seconds * rate))) / rate
    prob = Problem(mdl, ImuSeries(t, np.zeros((t.size, 6))), rig)
    _, S = prob.evaluate(ps, free)
    res = np.asarray(rig.resolution, dtype=float)
    R = res ** 2 * (1.0 + QUANTISATION)
    M, _ = information(S, np.zeros((t.size, 6)), R, prob.mask)
    d = np.sqrt(np.maximum(np.diag(M), 1e-300))
    cov = np.linalg.pinv(M / np.outer(d, d), rcond=1e-12) / np.outer(d, d)
    idx = {n: i for i, n in enumerate(free)}
    out = {(a, b): float(cov[idx[a], idx[b]]) for a in cv.SWING_NAMES for b in cv.SWING_NAMES
           if a in idx and b in idx}
    return out, {n: float(np.sqrt(max(cov[i, i], 0.0))) for n, i in idx.items()}


def plan(aircraft: sc.Aircraft, attitudes: Sequence[tuple[float, float]], base: Rig, parts: tuple[cv.MassItem, ...],
         push: Mapping[str, float], imu_in_a=(0.0, 0.0, 0.0), r: float = 0.40, e: float = 0.0,
         seconds: float = 30.0, rate: float = 20.0, repeats: int = 1) -> Plan:
    """The predicted result of `repeats` swings at each (pitch, yaw) [deg] (module docstring).

    aircraft : the rough mass properties;  base : the rig file (lengths, arms, resolution, IMU);
    parts : rig parts hanging with it [F_A];  push : the typical swing's initial state and damping
    (the model's names);  imu_in_a : the IMU's position in F_A [m];  r, e : the suspended c.g.'s depth
    and lateral offset below O [m]
    """
    swings, hangings, sigmas = [], [], []
    for p, y in attitudes:
        h = sc.hang(aircraft, p, y, parts, r, e)
        rig, values = swing_values(base, h, push, imu_in_a)
        cov, sig = predicted_covariance(rig, values, seconds, rate)
        cov = {k: v / repeats for k, v in cov.items()}
        sigmas.append({n: sig[n] / np.sqrt(repeats) for n in cv.SWING_NAMES[:5] if n in sig})
        swings.append(estimate(name=sc.attachment_name(p, y), load_condition="plan", attachment=sc.attachment_name(p, y),
                               mass=h.mass, values={**{n: values.get(n, 0.0) for n in cv.SWING_NAMES}},
                               covariance=cov, c_nominal=h.c_ab @ np.eye(3)))
        hangings.append(cb.Hanging(h.origin, parts))
    # the rig file's nominal orientation is the attitude itself: rho = 0 at the expected values
    swings = [replace(s, values={**s.values, "rho_x_M": 0.0, "rho_y_M": 0.0, "rho_z_M": 0.0}) for s in swings]
    return Plan(tuple((float(p), float(y)) for p, y in attitudes), cb.combine(swings, hangings), tuple(sigmas))


CANDIDATES: tuple[tuple[tuple[float, float], ...], ...] = (
    ((0.0, 0.0), (0.0, 45.0), (0.0, 90.0)),
    ((-5.0, 0.0), (0.0, 0.0), (5.0, 0.0), (0.0, 45.0), (0.0, 90.0)),
    ((0.0, 0.0), (0.0, 30.0), (0.0, 60.0), (0.0, 90.0)),
)
"""Sets a plan suggests when the proposed one leaves a component undetermined: yaw attitudes (the
paper's suggestion 3: 0, 45, 90 deg), with the proposed pitch attitudes or alone."""


def suggest(proposed: Plan, make) -> Plan | None:
    """The first candidate set (CANDIDATES, with the proposed attitudes added) that determines every
    component, or None. make : attitudes -> Plan (plan() with the same aircraft and rig)."""
    for cand in CANDIDATES:
        atts = tuple(dict.fromkeys((*proposed.attitudes, *cand)))
        if set(atts) == set(proposed.attitudes):
            continue
        p = make(atts)
        if not p.undetermined:
            return p
    return None
