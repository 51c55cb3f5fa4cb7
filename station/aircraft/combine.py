"""Swings combined into the aircraft's c.g. and full inertia tensor, with sigma and conditioning.

For k swings of one load condition (station.aircraft.conversion gives each swing's equations):

    cga   = (sum_i W_i)^-1 sum_i W_i cga_i ,          W_i = Cov(cga_i)^-1          [m]
    x     = (A^T W A)^+ A^T W z ,                     x = (Ixx, Iyy, Izz, Ixy, Ixz, Iyz)_A    (eq. 10)

with A the 3k x 6 stack of design_rows(C_AB,i), z the stack of right_side(...)_i, W block-diagonal,
W_i the inverse covariance of swing i's equation residual z_i - A_i x (its estimates' covariance,
through the Jacobian of z_i - A_i x at a first solution: the attitude's sigma enters A_i). The
whole map P -> (cga, x), P the stacked estimates of every swing (SWING_NAMES), with the weights
held, is differentiated by central differences, and

    Cov(cga, x) = J Cov(P) J^T ,   Cov(P) = blockdiag(Cov(p_i))        (swings are independent fits)

so every correlation between a swing's estimates (r with Iy_B, e with Iz_B, the attitude with
both) is carried into the result.

Conditioning (docs/aircraft-inertia.md). The columns of the whitened design W^(1/2) A are scaled to
unit length and decomposed (SVD); singular values are reported relative to the largest. A component
is

    "not determined"     if its column is zero, or the directions with relative singular value below
                         NULL_RATIO carry more than NULL_LOADING of it (squared loading): the swings
                         hold no information on it; or its sigma exceeds NONE_FRACTION of the scale
    "poorly determined"  if its sigma exceeds POOR_FRACTION of the scale
    "determined"         otherwise

where the scale of a moment is its own estimate (Ixx for Ixx) and that of a product the geometric
mean of the two moments it couples (sqrt(Ixx Iyy) for Ixy), so that a product near zero is not
"poor" for being small [kg m^2]. The c.g. coordinates use CG_POOR and CG_NONE [m]. Pure: arrays and
dataclasses in and out.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..errors import StationError
from . import conversion as cv
from .tensors import COMPONENTS

CG_NAMES: tuple[str, ...] = ("x", "y", "z")
NULL_RATIO = 1e-8
"""Relative singular value below which a direction of the normalised design is not determined."""
NULL_LOADING = 0.01
"""Squared loading of a component on the undetermined directions above which it is not determined."""
POOR_FRACTION = 0.01
"""sigma above this fraction of the component's scale: poorly determined (1 %: the accuracy of the
best conventional methods, the paper's discussion; a well-chosen set of swings reaches 0.01 %)."""
NONE_FRACTION = 1.0
"""sigma above the scale itself: not determined (the data do not bound it)."""
CG_POOR = 0.01
"""[m] c.g. sigma above which a coordinate is poorly determined."""
CG_NONE = 0.1
"""[m] c.g. sigma above which a coordinate is not determined."""
DETERMINED, POOR, NONE = "determined", "poorly determined", "not determined"

_STEP = {"r": 1e-6, "e": 1e-6, "Iy_B": 1e-3, "Iz_B": 1e-3, "Iyz_B": 1e-3,
         "rho_x_M": 1e-7, "rho_y_M": 1e-7, "rho_z_M": 1e-7}
"""Central-difference steps [SI] of the Jacobian (the map is smooth; the truncation error is ~step^2)."""


@dataclass(frozen=True)
class Quantity:
    """A value with its 1-sigma and unit; value and sigma None where the data do not determine it."""

    value: float | None
    sigma: float | None
    unit: str

    def to_json(self) -> dict:
        return {"value": _num(self.value), "sigma": _num(self.sigma), "unit": self.unit}


@dataclass(frozen=True)
class Hanging:
    """How one swing hung: O's position in F_A [m] for its attachment, and the items to remove."""

    origin: tuple[float, float, float]
    removed: tuple[cv.MassItem, ...] = ()


@dataclass(frozen=True)
class Combined:
    """The aircraft of one load condition, from its swings.

    mass : the aircraft's mass (suspended mass less the removed items) [kg]
    cg : x, y, z of cga in F_A from the datum [m]
    inertia : COMPONENTS about cga, F_A axes [kg m^2]
    conditioning : component (x, y, z, Ixx, ...) -> DETERMINED | POOR | NONE
    covariance : (9, 9) of (x, y, z, Ixx, ..., Iyz), NaN rows where not determined [SI^2]
    singular_values : of the normalised whitened design, relative to the largest [-]
    swings : per swing: name, attachment, attitude, its own cga with sigma
    """

    mass: Quantity
    cg: dict[str, Quantity]
    inertia: dict[str, Quantity]
    conditioning: dict[str, str]
    covariance: np.ndarray
    singular_values: tuple[float, ...]
    swings: tuple["SwingCg", ...] = ()


@dataclass(frozen=True)
class SwingCg:
    """One swing converted alone: its attitude [deg] (psi_A, theta_A, phi_A) and the aircraft's c.g.
    from it (cga in F_A [m], sigma [m])."""

    name: str
    attachment: str
    attitude_deg: tuple[float, float, float]
    cg: tuple[float, float, float]
    cg_sigma: tuple[float, float, float]


def _num(x):
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def _sym_inv(c: np.ndarray) -> np.ndarray:
    """Inverse of a covariance; singular ones (exact equations, fixed inputs) by pseudo-inverse with a
    floor of 1e-12 of the largest variance so that an exact equation weighs heavily, not infinitely."""
    floor = 1e-12 * max(float(np.max(np.abs(np.diag(c)))), 1e-300)
    return np.linalg.pinv(c + floor * np.eye(len(c)))


def _jacobian(f, p: np.ndarray, steps: np.ndarray) -> np.ndarray:
    cols = []
    for j in range(p.size):
        d = np.zeros_like(p)
        d[j] = steps[j]
        cols.append((f(p + d) - f(p - d)) / (2 * steps[j]))
    return np.stack(cols, -1)


def combine(swings: Sequence[cv.SwingEstimate], hangings: Sequence[Hanging]) -> Combined:
    """The aircraft's c.g., mass and tensor from k swings and how each hung (eqs. 9-10, WLS).

    swings : the swings' estimates (one load condition);  hangings : one Hanging per swing
    StationError if no swing is given or the swings' suspended masses differ.
    """
    if not swings:
        raise StationError("no swing to combine")
    if len(hangings) != len(swings):
        raise StationError(f"expected one hanging per swing ({len(swings)}), found {len(hangings)}")
    masses = {s.mass for s in swings}
    if max(masses) - min(masses) > 1e-9 * max(masses):
        raise StationError("the swings of one load condition state different suspended masses: "
                           + ", ".join(f"{s.name} {s.mass:g} kg" for s in swings))
    mass = swings[0].mass
    k = len(swings)
    n = len(cv.SWING_NAMES)
    P0 = np.concatenate([s.vector() for s in swings])
    steps = np.tile([_STEP[nm] for nm in cv.SWING_NAMES], k)
    covP = np.zeros((n * k, n * k))
    for i, s in enumerate(swings):
        covP[i * n:(i + 1) * n, i * n:(i + 1) * n] = s.covariance

    def parts(P):
        out = []
        for i, (s, h) in enumerate(zip(swings, hangings)):
            p = P[i * n:(i + 1) * n]
            c = cv.attitude(p, s.c_nominal)
            m_a, cga = cv.aircraft_cg(p, c, h.origin, mass, h.removed)
            out.append((c, cga, cv.design_rows(c), cv.right_side(p, c, h.origin, mass, h.removed)))
        return out

    m_a = mass - sum(it.mass for it in hangings[0].removed)
    if any(abs((mass - sum(it.mass for it in h.removed)) - m_a) > 1e-9 * mass for h in hangings):
        raise StationError("the items removed differ in mass between the swings of one load condition")
    if m_a <= 0:
        raise StationError(f"the items removed ({mass - m_a:g} kg) weigh as much as the suspended mass "
                           f"({mass:g} kg): nothing is left of the aircraft")

    # per swing: c.g. and its covariance, the weights of the c.g. mean
    per_swing = []
    w_cg = []
    for i, (s, h) in enumerate(zip(swings, hangings)):
        def cg_i(p, s=s, h=h):
            return cv.aircraft_cg(p, cv.attitude(p, s.c_nominal), h.origin, mass, h.removed)[1]
        p_i = P0[i * n:(i + 1) * n]
        J = _jacobian(cg_i, p_i, steps[:n])
        C = J @ s.covariance @ J.T
        w_cg.append(_sym_inv(C))
        per_swing.append(SwingCg(s.name, s.attachment, cv.attitude_deg(cv.attitude(p_i, s.c_nominal)),
                                 tuple(float(v) for v in cg_i(p_i)),
                                 tuple(float(v) for v in np.sqrt(np.maximum(np.diag(C), 0.0)))))
    Wcg_sum_inv = np.linalg.inv(sum(w_cg))

    # weights of the tensor equations: residual covariance at a first, z-weighted solution
    base = parts(P0)
    A = np.concatenate([b[2] for b in base])
    w_eq = []
    for i, s in enumerate(swings):
        def z_i(p, s=s, h=hangings[i]):
            c = cv.attitude(p, s.c_nominal)
            return cv.right_side(p, c, h.origin, mass, h.removed)
        J = _jacobian(z_i, P0[i * n:(i + 1) * n], steps[:n])
        w_eq.append(_sym_inv(J @ s.covariance @ J.T))
    x0 = _wls(A, np.concatenate([b[3] for b in base]), w_eq)[0]
    w_eq = []
    for i, s in enumerate(swings):
        def r_i(p, s=s, h=hangings[i]):
            c = cv.attitude(p, s.c_nominal)
            return cv.right_side(p, c, h.origin, mass, h.removed) - cv.design_rows(c) @ x0
        J = _jacobian(r_i, P0[i * n:(i + 1) * n], steps[:n])
        w_eq.append(_sym_inv(J @ s.covariance @ J.T))

    def solution(P):
        b = parts(P)
        cg = Wcg_sum_inv @ sum(w @ pb[1] for w, pb in zip(w_cg, b))
        x = _wls(np.concatenate([pb[2] for pb in b]), np.concatenate([pb[3] for pb in b]), w_eq)[0]
        return np.concatenate([cg, x])

    out0 = solution(P0)
    _, null_load, rel_sv, zero_col = _wls(A, np.concatenate([b[3] for b in base]), w_eq)
    J = _jacobian(solution, P0, steps)
    cov = J @ covP @ J.T
    sig = np.sqrt(np.maximum(np.diag(cov), 0.0))

    scale = _scales(out0[3:])
    cond: dict[str, str] = {}
    for j, name in enumerate(CG_NAMES):
        cond[name] = NONE if sig[j] > CG_NONE else POOR if sig[j] > CG_POOR else DETERMINED
    for j, name in enumerate(COMPONENTS):
        s = sig[3 + j]
        if zero_col[j] or null_load[j] > NULL_LOADING or s > NONE_FRACTION * scale[j]:
            cond[name] = NONE
        elif s > POOR_FRACTION * scale[j]:
            cond[name] = POOR
        else:
            cond[name] = DETERMINED
    undetermined = [j for j, nm in enumerate(CG_NAMES + COMPONENTS) if cond[nm] == NONE and j >= 3
                    and (zero_col[j - 3] or null_load[j - 3] > NULL_LOADING)]
    cov = cov.copy()
    cov[undetermined, :] = np.nan
    cov[:, undetermined] = np.nan
    q = {}
    for j, name in enumerate(CG_NAMES + COMPONENTS):
        unit = "m" if j < 3 else "kg m^2"
        q[name] = Quantity(None, None, unit) if j in undetermined else Quantity(float(out0[j]), float(sig[j]), unit)
    return Combined(mass=Quantity(float(m_a), None, "kg"), cg={nm: q[nm] for nm in CG_NAMES},
                    inertia={nm: q[nm] for nm in COMPONENTS}, conditioning=cond, covariance=cov,
                    singular_values=tuple(float(v) for v in rel_sv), swings=tuple(per_swing))


def _scales(x: np.ndarray) -> np.ndarray:
    """The conditioning scale of each component (module docstring) [kg m^2]: |Ixx|, |Iyy|, |Izz|,
    sqrt(|Ixx Iyy|), sqrt(|Ixx Izz|), sqrt(|Iyy Izz|)."""
    m = np.abs(np.asarray(x[:3], dtype=float))
    return np.array([m[0], m[1], m[2], np.sqrt(m[0] * m[1]), np.sqrt(m[0] * m[2]), np.sqrt(m[1] * m[2])])


def _wls(A: np.ndarray, z: np.ndarray, w_blocks: Sequence[np.ndarray]):
    """x = (A^T W A)^+ A^T W z with W = blockdiag(w_blocks), the pseudo-inverse taken on the
    column-normalised whitened design (relative singular values below NULL_RATIO dropped).

    Returns x (6,), the squared loading of each component on the dropped directions (6,), the
    relative singular values (descending), and which columns are zero (6,) bool.
    """
    L = [np.linalg.cholesky(w + 1e-300 * np.eye(len(w))) for w in w_blocks]
    Aw = np.concatenate([l.T @ A[3 * i:3 * i + 3] for i, l in enumerate(L)])
    zw = np.concatenate([l.T @ z[3 * i:3 * i + 3] for i, l in enumerate(L)])
    norms = np.linalg.norm(Aw, axis=0)
    zero = norms <= 1e-14 * max(float(norms.max()), 1e-300)
    scale = np.where(zero, 1.0, norms)
    An = Aw / scale
    U, s, Vt = np.linalg.svd(An, full_matrices=False)
    rel = s / s[0] if s[0] > 0 else np.zeros_like(s)
    keep = rel >= NULL_RATIO
    y = (U[:, keep].T @ zw) / s[keep]
    x = (Vt[keep].T @ y) / scale
    x = np.where(zero, 0.0, x)
    dropped = Vt[~keep]
    load = np.sum(dropped ** 2, axis=0) if dropped.size else np.zeros(A.shape[1])
    # fewer equations than unknowns: the missing directions are dropped too
    if An.shape[0] < An.shape[1]:
        V_full = np.linalg.svd(An, full_matrices=True)[2]
        load = np.sum(V_full[An.shape[0]:] ** 2, axis=0) + load
    return x, load, rel, zero
