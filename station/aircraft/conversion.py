"""One swing's estimates converted to the aircraft alone, in its datum frame F_A (paper eqs. 9-10).

Frames (station.frames, docs/aircraft-inertia.md)::

    F_B  body axes of everything that hangs, through its c.g. G, parallel to F_I at rest
         (X forward, Y along the knife-edge line, Z down); O, the knife edges' midpoint, lies at
         (0, -e, -r) from G: G = O + (0, e, r) in F_B
    F_A  the aircraft's datum frame (origin the datum, X forward, Y right, Z down)
    F_M  the IMU's frame; as in the paper F_M is aligned with F_A (C_MA = 1), so the aircraft's
         attitude in F_B is the IMU's estimated orientation:
             C_AB = C_MB = small_rotation(rho) C_MB(nominal)        (station.frames)

          X_A  (aircraft datum, pitched by theta_A and yawed by psi_A relative to F_B)
           \\
    P' ---- O ---- Q'          knife edges (Y_B along P'Q')
            :
            : r                  G = O + (0, e, r) in F_B: everything that hangs
            G ......... cga      cga: the aircraft alone (rig parts, test weights removed)

The swing estimates r, e [m] and Iy_B, Iz_B, Iyz_B [kg m^2] about G in F_B, of the suspended mass
m (aircraft + rig parts hanging with it + test weights). With O's position zeta_O in F_A for the
swing's attachment (beam position and yaw), and removed items k (mass m_k, c.g. zeta_k in F_A, own
tensor I_k about its c.g. in F_A axes):

    G_A   = zeta_O + C_AB (0, e, r)                                        [m]
    m_a   = m - sum_k m_k                                                  [kg]
    cga   = (m G_A - sum_k m_k zeta_k) / m_a                               [m]   (c.g. of the aircraft, F_A)
    I_exp = C_AB^T [ sum_k (I_k + m_k S(zeta_k - G_A)) + m_a S(cga - G_A) ] C_AB       (about G, F_B)

and eq. (9), C_AB^T I_A C_AB = I_B - I_exp, gives three linear equations per swing in the six
unknown components of I_A (the aircraft's tensor about cga in F_A axes) - its yy, zz and yz elements:

    [C^T I_A C]_yy = Iy_B - I_exp,yy,   [C^T I_A C]_zz = Iz_B - I_exp,zz,   -[C^T I_A C]_yz = Iyz_B + I_exp,yz

For a pitch rotation alone (C = R2(theta_A)) these are the paper's eq. (10); a yaw rotation puts
Ix_A into the pitch equation with cos^2 psi_A weight, which is why yaw attitudes determine it
(the paper's suggestion 3). Combining swings: station.aircraft.combine.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import frames
from . import tensors

SWING_NAMES: tuple[str, ...] = ("r", "e", "Iy_B", "Iz_B", "Iyz_B", "rho_x_M", "rho_y_M", "rho_z_M")
"""The estimates of one swing the conversion reads, in this order: m, m, kg m^2 x3, rad x3."""
SWING_UNITS: tuple[str, ...] = ("m", "m", "kg m^2", "kg m^2", "kg m^2", "rad", "rad", "rad")


@dataclass(frozen=True)
class MassItem:
    """A rigid item hanging with the aircraft that is not the aircraft: a rig part (suspension beam,
    frame, lower links), a test weight, ...

    name : what it is, for messages
    mass : [kg]
    cg : its c.g. in F_A from the aircraft datum [m]
    inertia : its own (Ixx, Iyy, Izz, Ixy, Ixz, Iyz) about its c.g., F_A axes [kg m^2] (0: a point mass)
    """

    name: str
    mass: float
    cg: tuple[float, float, float]
    inertia: tuple[float, float, float, float, float, float] = (0.0,) * 6


@dataclass(frozen=True)
class SwingEstimate:
    """What the conversion takes from one fitted swing (pure values; station.aircraft.swing builds it
    from a FitResult).

    name : the swing's label (the recording), for tables
    load_condition : e.g. "A"
    attachment : the name of the attachment (beam position and yaw) it hung at
    mass : m, the suspended mass of the swing's rig file [kg]
    values : SWING_NAMES -> value [m, kg m^2, rad]
    covariance : (8, 8) covariance of values in SWING_NAMES order (fixed ones: 0 rows) [SI^2]
    c_nominal : (3, 3) the rig file's nominal C_MB (imu orientation) the rho correction applies to
    sigma_cr : Cramer-Rao sigma of each free inertia parameter (the fit's own, noise only) [SI]
    nominal_deg : (pitch, yaw) attitude the recording's metadata state [deg]; None where not stated
    """

    name: str
    load_condition: str
    attachment: str
    mass: float
    values: dict[str, float]
    covariance: np.ndarray
    c_nominal: np.ndarray
    sigma_cr: dict[str, float] = field(default_factory=dict)
    nominal_deg: tuple[float | None, float | None] = (None, None)

    def vector(self) -> np.ndarray:
        """values in SWING_NAMES order."""
        return np.array([self.values[n] for n in SWING_NAMES], dtype=float)


def attitude(p, c_nominal) -> np.ndarray:
    """C_AB (3, 3) of the aircraft in F_B for the swing vector p (SWING_NAMES order) and the nominal
    C_MB: small_rotation(rho) C_MB(nominal), F_M aligned with F_A."""
    return frames.small_rotation(np.asarray(p)[5:8]) @ np.asarray(c_nominal)


def attitude_deg(c_ab) -> tuple[float, float, float]:
    """(psi_A, theta_A, phi_A) [deg]: yaw, pitch, roll of F_A in F_B."""
    return tuple(float(np.degrees(a)) for a in frames.euler_from_dcm(np.real(c_ab)))


def system_cg(p, c_ab, origin) -> np.ndarray:
    """G_A = zeta_O + C_AB (0, e, r): the c.g. of everything that hangs, in F_A from the datum [m]."""
    p = np.asarray(p)
    g_b = np.stack([0.0 * p[0], p[1], p[0]])
    return np.asarray(origin) + np.asarray(c_ab) @ g_b


def aircraft_cg(p, c_ab, origin, mass: float, removed) -> tuple[float, np.ndarray]:
    """(m_a [kg], cga [m] in F_A): the aircraft's mass and c.g. with the items `removed` taken off.

    p : swing vector (SWING_NAMES);  mass : m, the suspended mass [kg];  removed : MassItems
    """
    g_a = system_cg(p, c_ab, origin)
    m_a = mass - sum(k.mass for k in removed)
    moment = mass * g_a - sum((k.mass * np.asarray(k.cg, dtype=float) for k in removed), np.zeros(3))
    return m_a, moment / m_a


def removed_tensor(p, c_ab, origin, mass: float, removed) -> np.ndarray:
    """I_exp (3, 3) [kg m^2] about G in F_B: what the removed items add to the swing's tensor, and the
    aircraft's own parallel-axis term m_a S(cga - G) (so that I_B - I_exp is the aircraft about cga)."""
    g_a = system_cg(p, c_ab, origin)
    m_a, cga = aircraft_cg(p, c_ab, origin, mass, removed)
    t = tensors.parallel_axis(m_a, cga - g_a)
    for k in removed:
        t = t + tensors.tensor(np.asarray(k.inertia, dtype=float)) \
            + tensors.parallel_axis(k.mass, np.asarray(k.cg, dtype=float) - g_a)
    c = np.asarray(c_ab)
    return c.T @ t @ c


def design_rows(c_ab) -> np.ndarray:
    """(3, 6): the rows of eq. (9) for one swing, A x = (Iy, Iz, Iyz) in F_B of the tensor with
    components x (COMPONENTS order) in F_A, for the attitude C_AB."""
    c = np.asarray(c_ab)
    rows = np.empty((3, 6), dtype=c.dtype)
    for k in range(6):
        unit = np.zeros(6)
        unit[k] = 1.0
        t_b = c.T @ tensors.tensor(unit) @ c
        rows[:, k] = (t_b[1, 1], t_b[2, 2], -t_b[1, 2])
    return rows


def right_side(p, c_ab, origin, mass: float, removed) -> np.ndarray:
    """(Iy_B, Iz_B, Iyz_B) - the same components of I_exp [kg m^2]: eq. (9)'s right side."""
    p = np.asarray(p)
    t = removed_tensor(p, c_ab, origin, mass, removed)
    return np.stack([p[2] - t[1, 1], p[3] - t[2, 2], p[4] + t[1, 2]])


def predicted_swing(inertia_a, cga, c_ab, origin, mass: float, removed) -> dict[str, float]:
    """The inverse map, for simulations and plans: the swing's r, e [m], Iy_B, Iz_B, Iyz_B and
    Ix_B, Ixy_B, Ixz_B [kg m^2] in F_B of an aircraft (tensor components inertia_a about its c.g.
    cga [m], F_A) hung at attitude C_AB from O at `origin`, with the items `removed` hanging too.
    Requires G to lie below O (its F_B x from O is returned as `x_G`, which must be ~0 for a
    consistent attitude; station.aircraft.scenario.hang chooses origins that make it so)."""
    c = np.asarray(c_ab, dtype=float)
    m_a = mass - sum(k.mass for k in removed)
    g_a = (m_a * np.asarray(cga, dtype=float) + sum((k.mass * np.asarray(k.cg, dtype=float) for k in removed),
                                                   np.zeros(3))) / mass
    t = tensors.tensor(np.asarray(inertia_a, dtype=float)) + tensors.parallel_axis(m_a, np.asarray(cga) - g_a)
    for k in removed:
        t = t + tensors.tensor(np.asarray(k.inertia, dtype=float)) \
            + tensors.parallel_axis(k.mass, np.asarray(k.cg, dtype=float) - g_a)
    t_b = c.T @ t @ c
    comp = tensors.components(t_b)
    g_from_o = c.T @ (g_a - np.asarray(origin, dtype=float))
    return {"x_G": float(g_from_o[0]), "e": float(g_from_o[1]), "r": float(g_from_o[2]),
            "Ix_B": float(comp[0]), "Iy_B": float(comp[1]), "Iz_B": float(comp[2]),
            "Ixy_B": float(comp[3]), "Ixz_B": float(comp[4]), "Iyz_B": float(comp[5])}


ROLL_TERMS: tuple[str, ...] = ("dIx_B", "Ixy_B", "Ixz_B")
"""The exact model's roll-inertia parameters (station.model.hypotheses.nonlinear_kinematics): fixed,
flat-body by default; the conversion's tensor gives their values."""


def roll_terms(inertia_a, p, c_nominal, origin, mass: float, removed) -> dict[str, float]:
    """The roll terms of the swing's F_B tensor implied by the aircraft's tensor inertia_a (COMPONENTS
    about cga, F_A) [kg m^2]: Ix_B - (Iz_B - Iy_B) (with the swing's own Iy_B, Iz_B), Ixy_B, Ixz_B.

    The swing's whole tensor about G in F_B is C_AB^T I_A C_AB + I_exp (eq. 9 read backwards); a
    swing fitted with the flat-body default (Ix_B = Iz_B - Iy_B, Ixy_B = Ixz_B = 0, which enter the
    exact model at third order) is biased where the true values differ much - e.g. an aircraft
    hung yawed 90 deg, whose pitch axis is its roll axis - and is refitted with these
    (station.aircraft.workflow).
    """
    p = np.asarray(p, dtype=float)
    c = attitude(p, c_nominal)
    t_b = c.T @ tensors.tensor(np.asarray(inertia_a, dtype=float)) @ c + removed_tensor(p, c, origin, mass, removed)
    comp = tensors.components(t_b)
    return {"dIx_B": float(comp[0] - (p[3] - p[2])), "Ixy_B": float(comp[3]), "Ixz_B": float(comp[4])}
