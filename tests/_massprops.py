"""An independent computation of a body with a test weight added: full 3 x 3 inertia tensors.

The estimator's tie (station.estimation.calibration.weighted_values) writes the parallel-axis terms
out component by component, for the five parameters a swing measures. This module does the same
physics the other way, so that a test or a benchmark simulating the weighted swing does not share
the estimator's arithmetic: the tensor J = int (|rho|^2 E - rho rho^T) dm of the bare body about its
c.g., Steiner's theorem as a matrix for the body and the point mass about the combined c.g., the
equilibrium attitude from the combined c.g. (it must hang below the knife-edge line through O),
and the tensor and the IMU installation turned into the pitched body axes by an explicit rotation
matrix, found numerically (no closed-form angle).
"""
from __future__ import annotations

import dataclasses

import numpy as np
from scipy.optimize import brentq


def tensor(v: dict) -> np.ndarray:
    """J about the c.g. in F_B [kg m^2] from the model's moments and products (int y z dm convention:
    the tensor's off-diagonal entries are minus the products)."""
    Ix = v.get("Ix_B", v["Iz_B"] - v["Iy_B"])
    Ixy, Ixz, Iyz = v.get("Ixy_B", 0.0), v.get("Ixz_B", 0.0), v["Iyz_B"]
    return np.array([[Ix, -Ixy, -Ixz], [-Ixy, v["Iy_B"], -Iyz], [-Ixz, -Iyz, v["Iz_B"]]])


def steiner(mass: float, d: np.ndarray) -> np.ndarray:
    """The tensor of a point mass at offset d [m] (mass [kg])."""
    d = np.asarray(d, dtype=float)
    return mass * (d @ d * np.eye(3) - np.outer(d, d))


def rotation_y(a: float) -> np.ndarray:
    """Components in axes turned by a [rad] about Y from components in the old axes."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])


def with_weight(values: dict, rig, weight_mass: float, position) -> tuple[dict, object, float]:
    """(the weighted body's parameter values, its rig, the pitch angle [rad]) for a point mass
    `weight_mass` [kg] at `position` [m] from O in F_B of the bare body; `values` the bare truth."""
    m, mw = rig.mass, weight_mass
    c = np.array([0.0, values["e"], values["r"]])
    p = np.asarray(position, dtype=float)
    cg = (m * c + mw * p) / (m + mw)
    J = tensor(values) + steiner(m, c - cg) + steiner(mw, p - cg)
    # the attitude at which the combined c.g. hangs straight below the knife-edge line: x'' = 0
    if abs(cg[0]) < 1e-15:
        alpha = 0.0
    else:
        alpha = brentq(lambda a: (rotation_y(a) @ cg)[0], -1.2, 1.2, xtol=1e-15)
    R = rotation_y(alpha)
    cg2 = R @ cg
    J2 = R @ J @ R.T
    out = dict(values)
    out.update({"r": cg2[2], "e": cg2[1], "Iy_B": J2[1, 1], "Iz_B": J2[2, 2], "Iyz_B": -J2[1, 2],
                "Ix_B": J2[0, 0], "Ixy_B": -J2[0, 1], "Ixz_B": -J2[0, 2]})
    pos = R @ np.array([values["x_M"], values["y_M"], values["z_M"]])
    out.update({"x_M": pos[0], "y_M": pos[1], "z_M": pos[2]})
    # the IMU keeps its place on the body: C_MB'' = C_MB R^T, i.e. the same small rotation rho about
    # a nominal orientation turned with the body
    psi, th, ph = np.radians(rig.imu_orientation_deg)
    c_nom = _r1(ph) @ _r2(th) @ _r3(psi)
    c2 = c_nom @ R.T
    orientation = (np.degrees(np.arctan2(c2[0, 1], c2[0, 0])), np.degrees(np.arcsin(-c2[0, 2])),
                   np.degrees(np.arctan2(c2[1, 2], c2[2, 2])))
    rig_w = dataclasses.replace(rig, mass=m + mw, imu_position=tuple(R @ np.asarray(rig.imu_position)),
                                imu_orientation_deg=tuple(float(a) for a in orientation))
    return out, rig_w, alpha


def _r1(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, s], [0, -s, c]])


def _r2(a):
    return rotation_y(a)


def _r3(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]])
