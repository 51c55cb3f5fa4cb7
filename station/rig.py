"""The rig: geometry of the bifilar pendulum, the suspended mass and the IMU installation.

Geometry (F_I: X forward, Y right, Z down; origin midway between the upper suspension points)::

          P (0,-d,0)        Q (0,+d,0)        upper hinges
           |                  |
           | R_o              | R_o           pendulum arms
           |                  |
          P'--------O--------Q'               lower knife edges, O their midpoint
                    :
                    : r       c.g. at (0, e, r) from O at rest (Z down)
                    *

This module is the pure value; rig files (TOML, version 1) are read, checked and written by
station.io.rigfile (docs/rig-file.md).
"""
from __future__ import annotations

from dataclasses import dataclass, field

DEFAULT_ORIENTATION_DEG: tuple[float, float, float] = (0.0, 0.0, 0.0)
DEFAULT_FILTER_DELAY = 0.05
DEFAULT_RESOLUTION: tuple[float, float, float, float, float, float] = (
    1.745e-5, 1.745e-5, 1.745e-5, 0.002, 0.001, 0.003)
ORIENTATION_RANGE_DEG = (-180.0, 360.0)

PLAUSIBLE: dict[str, tuple[float, float]] = {
    "pendulum_length": (0.01, 100.0),     # [m]
    "half_separation": (0.001, 100.0),    # [m]
    "arm_mass": (0.0, 1e5),               # [kg]
    "arm_cg": (1e-3, 100.0),              # [m]
    "arm_inertia": (0.0, 1e6),            # [kg m^2]
    "mass": (1e-3, 1e6),                  # [kg]
    "imu_position": (-100.0, 100.0),      # [m], each axis
    "filter_delay": (0.0, 1.0),           # [s]
    "resolution_gyro": (1e-9, 1.0),       # [rad/s]
    "resolution_accel": (1e-9, 10.0),     # [m/s^2]
}
"""Inclusive [low, high] of every rig value the station accepts from a rig file: from a 1 g micro
drone on 1 cm of thread to an airliner (A380: 575 t, 80 m span) in a hangar; outside them the
physics overflows or degenerates (docs/rig-file.md)."""


@dataclass(frozen=True)
class Rig:
    """A rig file's content, SI units, angles in degrees as in the file.

    pendulum_length : R_o, length of each arm between hinge lines [m]
    half_separation : d, half the distance between the two arms [m]
    arm_mass : mass of each arm [kg]; None if not given
    arm_cg : distance of each arm's c.g. below its upper hinge [m]; None: R_o / 2 (a uniform rod)
    arm_inertia : each arm's moment of inertia about its c.g., perpendicular to it [kg m^2];
        None: that of a uniform rod, arm_mass R_o^2 / 12
    mass : m, total suspended mass (aircraft and the rig parts fixed to it) [kg]
    imu_position : (x_M, y_M, z_M) of F_M's origin from O, in F_B axes [m]
    imu_orientation_deg : nominal (psi_M, theta_M, phi_M), yaw-pitch-roll of F_M relative to F_B [deg]
    filter_delay : group delay of the anti-aliasing filters [s]
    resolution : (p, q, r [rad/s], ax, ay, az [m/s^2]) resolution of each channel
    uncertainty : ((SOURCE, sigma), ...) the stated 1-sigma uncertainty of measured values
        (UNCERTAIN names and units; the rig file's [uncertainty] table); () if none is stated
    source : path the rig was read from, for messages; None if built in code
    text : the TOML text the rig was parsed from; None if built in code

    source and text are provenance, not value: two rigs with the same numbers compare equal.
    """

    pendulum_length: float
    half_separation: float
    mass: float
    imu_position: tuple[float, float, float]
    imu_orientation_deg: tuple[float, float, float] = DEFAULT_ORIENTATION_DEG
    filter_delay: float = DEFAULT_FILTER_DELAY
    resolution: tuple[float, float, float, float, float, float] = DEFAULT_RESOLUTION
    arm_mass: float | None = None
    arm_cg: float | None = None
    arm_inertia: float | None = None
    uncertainty: tuple[tuple[str, float], ...] = ()
    source: str | None = field(default=None, compare=False)
    text: str | None = field(default=None, compare=False, repr=False)


UNCERTAIN: dict[str, tuple[str, str]] = {
    "pendulum_length": ("m", "R_o, the arms' length between the hinge lines"),
    "half_separation": ("m", "d, half the distance between the arms"),
    "mass": ("kg", "m, the suspended mass"),
    "imu.position.x": ("m", "x_M, the IMU's position along X_B"),
    "imu.position.y": ("m", "y_M, the IMU's position along Y_B"),
    "imu.position.z": ("m", "z_M, the IMU's position along Z_B"),
    "arm_mass": ("kg", "each arm's mass"),
    "arm_cg": ("m", "each arm's c.g. below its upper hinge"),
    "arm_inertia": ("kg m^2", "each arm's moment of inertia about its c.g."),
    "filter_delay": ("s", "the anti-aliasing filters' group delay"),
}
"""The measured inputs whose 1-sigma uncertainty a rig file may state ([uncertainty] table, with the
rig file's own key names: `imu.position` is one list of three), with their units
(station.estimation.budget)."""
