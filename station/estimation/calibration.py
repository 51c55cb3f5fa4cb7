"""The rig calibrates itself: a bare swing and a swing with a known test weight determine R_o.

In one swing R_o, r and Iy_B nearly trade (docs/error-budget.md): the pitch and longitudinal-sway
frequencies fix two combinations of three unknowns. A second swing with a test weight of known mass
m_w at a known position p_w = (x_w, y_w, z_w) [m] (from O, in F_B of the bare swing) changes r and
Iy_B by known amounts; fitting both swings jointly with R_o free (the `pendulum-length` variant),
the weighted swing's c.g. and inertia tied to the bare swing's, determines it.

The tie (the weight a point mass; m the bare suspended mass, M = m + m_w; the bare c.g. at
c = (0, e, r) from O, below the knife-edge line at rest):

    c'   = (m c + m_w p_w) / M                                        combined c.g. [m]
    Iy'  = Iy_B + m [c'_x^2 + (r - c'_z)^2] + m_w [(x_w - c'_x)^2 + (z_w - c'_z)^2]
    Iz'  = Iz_B + m [c'_x^2 + (e - c'_y)^2] + m_w [(x_w - c'_x)^2 + (y_w - c'_y)^2]
    Iyz' = Iyz_B + m (e - c'_y)(r - c'_z) + m_w (y_w - c'_y)(z_w - c'_z)   (int y z dm convention)

(parallel axes to the combined c.g.). A weight off the c.g.'s station (x_w != 0) makes the body hang
pitched by alpha = atan(c'_x / c'_z) about the knife-edge line (Y): then r'' = |(c'_x, c'_z)|,
e'' = c'_y and Iy'' = Iy' (a rotation about Y), while Iz'' and Iyz'' take Ix, Ixz and Ixy, which a
bare swing does not measure: the weighted swing keeps its own Iz_B and Iyz_B. The lengths R_o and
R_l (the lateral sway's) are the rig's and shared; everything else (initial state, damping, IMU
orientation and position, biases) is each swing's own.

Pure: series, rigs and numbers in, a Calibration out.
"""
from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace

import numpy as np

from .. import frames
from ..errors import StationError
from ..model import get_variant
from ..params import FREE, Parameter, ParameterSet
from ..rig import Rig
from ..series import ImuSeries
from .problem import Problem, check_series
from .result import FitResult
from .solver import FitOptions, SwingTerm, solve
from .start import start_parameters

TIED_ALWAYS = ("r", "e", "Iy_B")
"""Tied to the bare swing's in every weighted swing."""
TIED_LEVEL = ("Iz_B", "Iyz_B")
"""Tied too when the weight leaves the attitude level (x_w = 0)."""
SHARED_RIG = ("R_o", "R_l")
"""The rig's lengths: one value for both swings."""
LEVEL_TOLERANCE = 1e-9
"""|x_w| [m] below which a weight is taken as on the c.g.'s station (no pitch change)."""


@dataclass(frozen=True)
class Weight:
    """A test weight: mass [kg] at position (x_w, y_w, z_w) [m] from O in F_B of the bare swing."""

    mass: float
    position: tuple[float, float, float]

    def __post_init__(self) -> None:
        if not (math.isfinite(self.mass) and self.mass > 0):
            raise StationError(f"test weight: the mass must be a positive number of kg, found {self.mass!r}")
        if len(self.position) != 3 or not all(math.isfinite(float(v)) for v in self.position):
            raise StationError(f"test weight: the position must be three finite numbers [m], found {self.position!r}")

    @property
    def level(self) -> bool:
        """True if the weight sits on the bare c.g.'s station (x_w = 0): no pitch change."""
        return abs(self.position[0]) <= LEVEL_TOLERANCE

    def __str__(self) -> str:
        x, y, z = self.position
        return f"{self.mass:g} kg at ({x:g}, {y:g}, {z:g}) m"


_WEIGHT = re.compile(r"^\s*([^@]+)@\s*([^,]+),([^,]+),([^,]+)\s*$")


def parse_weight(text: str) -> Weight:
    """A Weight from 'MASS@X,Y,Z' [kg, m], e.g. '50@0,-4.5,0.1'; StationError (one line) if malformed."""
    m = _WEIGHT.match(text)
    try:
        if not m:
            raise ValueError
        mass, *pos = (float(g) for g in m.groups())
    except ValueError:
        raise StationError(f"--weight {text!r}: expected MASS@X,Y,Z (kg at m from O in F_B), e.g. 50@0,-4.5,0.1") \
            from None
    return Weight(mass, tuple(pos))


def weighted_values(values: Mapping[str, complex], mass: float, weight: Weight) -> dict[str, complex]:
    """The weighted swing's r, e, Iy_B (and Iz_B, Iyz_B for a level weight) from the bare swing's
    values [m, kg m^2] and bare mass [kg] (module docstring). Complex values pass through (the
    complex-step derivative of the tie)."""
    m, mw = mass, weight.mass
    M = m + mw
    xw, yw, zw = weight.position
    r, e = values["r"], values["e"]
    cx = mw * xw / M
    cy = (m * e + mw * yw) / M
    cz = (m * r + mw * zw) / M
    out = {"e": cy,
           "Iy_B": values["Iy_B"] + m * (cx ** 2 + (r - cz) ** 2) + mw * ((xw - cx) ** 2 + (zw - cz) ** 2)}
    if weight.level:
        out["r"] = cz
        out["Iz_B"] = values["Iz_B"] + m * (cx ** 2 + (e - cy) ** 2) + mw * ((xw - cx) ** 2 + (yw - cy) ** 2)
        out["Iyz_B"] = values["Iyz_B"] + m * (e - cy) * (r - cz) + mw * (yw - cy) * (zw - cz)
    else:
        out["r"] = np.sqrt(cx ** 2 + cz ** 2)
    return out


def tilt(values: Mapping[str, float], mass: float, weight: Weight) -> float:
    """The pitch change alpha [rad] of the weighted swing (positive: nose down for x_w > 0 ahead)."""
    M = mass + weight.mass
    cx = weight.mass * weight.position[0] / M
    cz = (mass * values["r"] + weight.mass * weight.position[2]) / M
    return math.atan2(cx, cz)


def pitched(rig: Rig, alpha: float) -> Rig:
    """The rig's IMU installation seen from a body pitched by alpha [rad] about the knife-edge line
    (F_B'' = F_B turned by alpha about Y_B through O: C_B''B = R2(alpha), station.frames)."""
    turn = frames._r2(alpha)
    psi, th, ph = np.radians(rig.imu_orientation_deg)
    c = frames.dcm_from_euler(psi, th, ph) @ turn.T
    orientation = tuple(float(np.degrees(a)) for a in frames.euler_from_dcm(c))
    position = tuple(float(x) for x in turn @ np.asarray(rig.imu_position))
    return replace(rig, imu_orientation_deg=orientation, imu_position=position)


@dataclass
class TiedSwingTerm(SwingTerm):
    """A swing whose parameters `tied` are functions of global ones: local = tie(global values).

    The sensitivities follow by the chain rule, the tie's Jacobian by complex step (exact)."""

    tie: Callable[[Mapping[str, complex]], dict[str, complex]] = lambda g: {}
    inputs: tuple[str, ...] = ()
    tied: tuple[str, ...] = ()

    def positions(self, free):
        """None: the tied parameters' sensitivities reach the tie's inputs (no block structure)."""
        return None

    def _local(self, gvals, free):
        vals = {n: gvals[g] for n, g in self.to_global.items() if n not in self.tied}
        vals.update({n: float(np.real(v)) for n, v in self.tie(gvals).items()})
        moving = [g for g in self.inputs if g in free]
        lfree = [n for n, g in self.to_global.items() if n not in self.tied and g in free]
        lfree += [n for n in self.tied if moving]
        jac = {}
        for g in moving:
            h = 1e-20 * max(abs(float(gvals[g])), 1.0)
            z = dict(gvals)
            z[g] = gvals[g] + 1j * h
            jac[g] = {n: float(np.imag(v)) / h for n, v in self.tie(z).items()}
        # S = P S_local: a tied parameter's sensitivity reaches every input it depends on
        P = np.zeros((len(free), len(lfree)))
        for k, n in enumerate(lfree):
            if n in self.tied:
                for g in moving:
                    P[free.index(g), k] += jac[g][n]
            else:
                P[free.index(self.to_global[n]), k] += 1.0
        return vals, lfree, P


@dataclass
class Calibration:
    """A joint fit of a bare and a weighted swing with R_o free.

    R_o, sigma_R_o, sigma_R_o_corrected : the calibrated pendulum length and its Cramer-Rao and
        coloured-residual sigmas [m];  stated_R_o : the rig file's [m]
    bare : the bare swing's fit (its r, e, inertia, R_o, R_l: the joint estimates)
    weighted : the weighted swing's fit, its tied values filled in from the tie
    weight, tilt : the test weight and the pitch change it caused [rad]
    tied : the weighted swing's parameters tied to the bare one's
    rig : the rig with pendulum_length = R_o and its sigma in [uncertainty] (other values kept)
    converged, reason, iterations : the joint solve's
    """

    R_o: float
    sigma_R_o: float
    sigma_R_o_corrected: float
    stated_R_o: float
    bare: FitResult
    weighted: FitResult
    weight: Weight
    tilt: float
    tied: tuple[str, ...]
    rig: Rig
    converged: bool
    reason: str
    iterations: int
    notes: list[str] = field(default_factory=list)


def calibrate(bare: ImuSeries, weighted: ImuSeries, rig: Rig, weight: Weight, *,
              model: str | None = None, weighted_rig: Rig | None = None,
              options: FitOptions | None = None) -> Calibration:
    """Calibrate the pendulum length R_o from a bare and a weighted swing (module docstring).

    rig : the bare swing's rig (its mass is the bare suspended mass)
    weighted_rig : the weighted swing's rig, for its IMU installation and resolutions (default: rig);
        its lengths are taken from `rig` and its mass is rig.mass + weight.mass
    model : the base model (default: the station's default for the rig); `pendulum-length` is added
    """
    from .fitting import _result
    from .workflow import default_model
    base_model = model or default_model(rig)
    name = base_model if "pendulum-length" in base_model.split("+") else base_model + "+pendulum-length"
    mdl = get_variant(name)
    wr = weighted_rig or rig
    rig_w = replace(wr, pendulum_length=rig.pendulum_length, half_separation=rig.half_separation,
                    arm_mass=rig.arm_mass, arm_cg=rig.arm_cg, arm_inertia=rig.arm_inertia,
                    mass=rig.mass + weight.mass, source=wr.source, text=None)
    opts = options or FitOptions()
    notes: list[str] = []
    if weighted_rig is not None and (weighted_rig.pendulum_length, weighted_rig.half_separation) != \
            (rig.pendulum_length, rig.half_separation):
        notes.append("the weighted swing's rig file states other lengths; the bare swing's are used")
    if weighted_rig is not None and abs(weighted_rig.mass - rig_w.mass) > 1e-6 * rig_w.mass \
            and abs(weighted_rig.mass - rig.mass) > 1e-6 * rig.mass:
        notes.append(f"the weighted swing's rig file states mass {weighted_rig.mass:g} kg; "
                     f"{rig_w.mass:g} kg (bare + weight) is used")
    # start values: each swing fitted alone with the base model; a weighted swing that hangs pitched
    # sees its IMU turned and moved by the tilt about the knife-edge line (O stays put)
    from .fitting import fit
    check_series(bare)
    check_series(weighted)
    single_bare = fit(bare, rig, model=base_model, options=opts)
    if not weight.level:
        rig_w = pitched(rig_w, tilt(single_bare.params.values(), rig.mass, weight))
    singles = [single_bare, fit(weighted, rig_w, model=base_model, options=opts)]
    tied = TIED_ALWAYS + (TIED_LEVEL if weight.level else ())
    if not weight.level:
        notes.append(f"the weight is off the c.g.'s station (x_w = {weight.position[0]:g} m): the weighted "
                     "swing hangs pitched and keeps its own Iz_B and Iyz_B")
    items: list[SwingTerm] = []
    gparams: dict[str, Parameter] = {}
    shared = set(SHARED_RIG) | set(TIED_ALWAYS + TIED_LEVEL)
    for k, (s, r, single) in enumerate(((bare, rig, singles[0]), (weighted, rig_w, singles[1]))):
        prob = Problem(mdl, s, r)
        local = mdl.default_parameters(r)
        local = local.with_values({p.name: p.value for p in single.params if p.name in local})
        for p in single.params:
            if p.name in local and local[p.name].status != p.status and p.status != "excluded":
                local = local.with_status(p.name, p.status, p.reason)
        to_global = {}
        for p in local:
            own = k == 1 and p.name in TIED_LEVEL and not weight.level
            g = p.name if (p.name in shared and not own) else f"{p.name}#{k}"
            to_global[p.name] = g
            if g not in gparams:
                gparams[g] = replace(p, name=g)
        if k == 0:
            items.append(SwingTerm(prob, local, to_global))
        else:
            m = rig.mass
            items.append(TiedSwingTerm(prob, local, to_global,
                                       tie=lambda gv, m=m: weighted_values(gv, m, weight),
                                       inputs=TIED_ALWAYS + TIED_LEVEL, tied=tied))
    for n in ("R_o",):
        gparams[n] = replace(gparams[n], status=FREE)
    sol = solve(items, ParameterSet(gparams.values()), opts)
    results = [_result(sw, name, sol, y, v, opts) for sw, y, v in zip(items, sol.outputs, sol.residuals)]
    b, w = results
    gv = {n: sol.params[n].value for n in sol.params.names()}
    w = dataclasses.replace(w, params=w.params.with_values(
        {n: float(np.real(x)) for n, x in weighted_values(gv, rig.mass, weight).items()}))
    R_o = b.params["R_o"].value
    s = b.sigma.get("R_o", math.nan)
    sc = b.sigma_corrected.get("R_o", math.nan)
    unc = dict(rig.uncertainty)
    unc["pendulum_length"] = max(s, sc) if math.isfinite(sc) else s      # the honest of the two
    cal_rig = replace(rig, pendulum_length=R_o, uncertainty=tuple(unc.items()), text=None)
    return Calibration(R_o, s, sc, rig.pendulum_length, b, w, weight, tilt(gv, rig.mass, weight), tied,
                       cal_rig, sol.converged, sol.reason, len(sol.history) - 1, notes)
