"""An aircraft of known mass properties hung at a chosen attitude: the swing's truth and rig values.

For simulations (tests, bench/aircraft_inertia.py) and plans (station.aircraft.plan): the inverse
of the conversion. For a nominal pitch theta and yaw psi [deg] the aircraft's attitude in F_B is

    C_AB = R3(psi) R2(theta)          (the assembly pitched about the knife-edge line Y_B, the aircraft
                                       yawed on the beam by psi)

and O is placed so that the c.g. G of everything that hangs lies below it at depth r with lateral
offset e (a pendulum at rest): zeta_O = G_A - C_AB (0, e, r). The swing's r, e, Iy_B, Iz_B, Iyz_B
and Ix_B, Ixy_B, Ixz_B follow from conversion.predicted_swing; the IMU, fixed to the aircraft at
zeta_M in F_A and aligned with F_A, lies at C_AB^T (zeta_M - zeta_O) from O in F_B.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .. import frames
from ..rig import Rig
from . import conversion as cv


@dataclass(frozen=True)
class Aircraft:
    """Known mass properties: mass [kg], c.g. in F_A [m], tensor COMPONENTS about it, F_A [kg m^2]."""

    mass: float
    cg: tuple[float, float, float]
    inertia: tuple[float, float, float, float, float, float]


@dataclass(frozen=True)
class Hung:
    """One attitude: C_AB, O in F_A [m], and the swing's true values (r, e [m], Ix_B .. Iyz_B [kg m^2])."""

    pitch_deg: float
    yaw_deg: float
    c_ab: np.ndarray
    origin: tuple[float, float, float]
    swing: dict[str, float]
    mass: float


def attitude_dcm(pitch_deg: float, yaw_deg: float) -> np.ndarray:
    """C_AB = R3(psi) R2(theta) (module docstring)."""
    return frames.dcm_from_euler(np.radians(yaw_deg), 0.0, 0.0) @ frames.dcm_from_euler(0.0, np.radians(pitch_deg), 0.0)


def hang(aircraft: Aircraft, pitch_deg: float, yaw_deg: float, hanging: tuple[cv.MassItem, ...],
         r: float, e: float) -> Hung:
    """The aircraft with the items `hanging` (rig parts, test weights; F_A) at this attitude, with
    the suspended c.g. at depth r [m] and offset e [m] below O."""
    c = attitude_dcm(pitch_deg, yaw_deg)
    mass = aircraft.mass + sum(k.mass for k in hanging)
    g_a = (aircraft.mass * np.asarray(aircraft.cg, dtype=float)
           + sum((k.mass * np.asarray(k.cg, dtype=float) for k in hanging), np.zeros(3))) / mass
    origin = g_a - c @ np.array([0.0, e, r])
    swing = cv.predicted_swing(aircraft.inertia, aircraft.cg, c, origin, mass, hanging)
    return Hung(pitch_deg, yaw_deg, c, tuple(float(v) for v in origin), swing, mass)


def rig_for(base: Rig, hung: Hung, imu_in_a: tuple[float, float, float],
            position_error: tuple[float, float] = (0.0, 0.0),
            orientation_error_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> tuple[Rig, dict[str, float]]:
    """The rig file of this attitude (base with its mass, IMU position and nominal orientation) and
    the truth's IMU values (x_M, y_M, z_M [m], rho_x_M .. rho_z_M [rad]).

    position_error : what the rig file's x_M, z_M are off by [m] (the fit estimates them; y_M is exact)
    orientation_error_deg : what the rig file's nominal psi_M, theta_M, phi_M are off by [deg]
    """
    pos = hung.c_ab.T @ (np.asarray(imu_in_a, dtype=float) - np.asarray(hung.origin))
    euler = np.degrees(np.array(frames.euler_from_dcm(hung.c_ab)))
    nominal = euler + np.asarray(orientation_error_deg, dtype=float)
    c_nom = frames.dcm_from_euler(*np.radians(nominal))
    rho = _rotation_vector(hung.c_ab @ c_nom.T)
    rig = replace(base, mass=hung.mass, imu_position=(float(pos[0] + position_error[0]), float(pos[1]),
                                                     float(pos[2] + position_error[1])),
                  imu_orientation_deg=tuple(float(v) for v in nominal), source=None, text=None)
    truth = {"x_M": float(pos[0]), "y_M": float(pos[1]), "z_M": float(pos[2]),
             "rho_x_M": float(rho[0]), "rho_y_M": float(rho[1]), "rho_z_M": float(rho[2])}
    return rig, truth


def _rotation_vector(c: np.ndarray) -> np.ndarray:
    """rho [rad] with small_rotation(rho) = c (a passive DCM: c = exp(-[rho x]))."""
    angle = np.arccos(np.clip((np.trace(c) - 1.0) / 2.0, -1.0, 1.0))
    w = np.array([c[2, 1] - c[1, 2], c[0, 2] - c[2, 0], c[1, 0] - c[0, 1]])
    if angle < 1e-12:
        return -0.5 * w
    return -w * angle / (2.0 * np.sin(angle))


def attachment_name(pitch_deg: float, yaw_deg: float) -> str:
    """A label for an attitude, e.g. pitch+5_yaw0."""
    return f"pitch{pitch_deg:+g}_yaw{yaw_deg:g}"


def campaign(aircraft: Aircraft, attitudes, parts: tuple[cv.MassItem, ...],
             test_weights: tuple[cv.MassItem, ...] = (), load_condition: str = "A", r: float = 0.40,
             e: float = 0.025):
    """A test campaign: the aircraft with `parts` (and `test_weights`) hung at each (pitch, yaw) [deg].

    Returns (setup, hungs): the AircraftSetup a rig file would state (attachments with O in F_A;
    parts; the test weights under load_condition) and one Hung per attitude.
    """
    from .setup import AircraftSetup, Attachment
    hungs = [hang(aircraft, p, y, parts + test_weights, r, e) for p, y in attitudes]
    atts = tuple(Attachment(attachment_name(h.pitch_deg, h.yaw_deg), h.origin, h.pitch_deg, h.yaw_deg)
                 for h in hungs)
    setup = AircraftSetup(name="simulated", parts=parts, attachments=atts,
                          test_weights={load_condition: test_weights} if test_weights else {})
    return setup, hungs


def with_items(aircraft: Aircraft, items: tuple[cv.MassItem, ...]) -> Aircraft:
    """The aircraft with the items added to it (what the raw, uncorrected result describes)."""
    from .tensors import components, parallel_axis, tensor
    m = aircraft.mass + sum(k.mass for k in items)
    cg = (aircraft.mass * np.asarray(aircraft.cg) + sum((k.mass * np.asarray(k.cg) for k in items), np.zeros(3))) / m
    t = tensor(np.asarray(aircraft.inertia, dtype=float)) + parallel_axis(aircraft.mass, np.asarray(aircraft.cg) - cg)
    for k in items:
        t = t + tensor(np.asarray(k.inertia, dtype=float)) + parallel_axis(k.mass, np.asarray(k.cg) - cg)
    return Aircraft(float(m), tuple(float(v) for v in cg), tuple(float(v) for v in components(t)))
