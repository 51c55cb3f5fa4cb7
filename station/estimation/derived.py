"""Quantities derived from a fit's estimates: the IMU orientation angles with their sigma.

The estimator fits a small rotation rho = (rho_x_M, rho_y_M, rho_z_M) [rad] of F_M about its own
axes, applied to the rig file's nominal orientation (station.frames)::

    C_MB = small_rotation(rho) @ dcm_from_euler(radians(rig.imu_orientation_deg))
    (psi_M, theta_M, phi_M) = euler_from_dcm(C_MB)                                     [deg]

with their sigma propagated from the rho covariance through the numerical Jacobian of that map
(first order; at theta_M = +-90 deg they are undefined, and the rho sigmas, which stay well
conditioned there, are the ones to read).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from .. import frames
from ..rig import Rig
from .result import FitResult

RHO_NAMES = ("rho_x_M", "rho_y_M", "rho_z_M")
ANGLE_NAMES = ("psi_M", "theta_M", "phi_M")
DERIVED = "derived"
_JACOBIAN_STEP = 1e-6  # [rad] central-difference step in rho


def finite_or_none(x: Any) -> float | None:
    """A float for JSON, None for a missing or non-finite value."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def imu_angles(rho: Sequence[float], rig: Rig) -> np.ndarray:
    """(psi_M, theta_M, phi_M) [deg] of F_M in F_B for the small rotation rho [rad] about F_M's axes."""
    c_nom = frames.dcm_from_euler(*np.radians(rig.imu_orientation_deg))
    c_mb = frames.small_rotation(np.asarray(rho, dtype=float)) @ c_nom
    return np.degrees(np.array(frames.euler_from_dcm(c_mb)))


def _angle_jacobian(rho: np.ndarray, rig: Rig) -> np.ndarray:
    """d(psi, theta, phi)/d(rho) [deg/rad], central differences."""
    jac = np.empty((3, 3))
    for k in range(3):
        d = np.zeros(3)
        d[k] = _JACOBIAN_STEP
        diff = imu_angles(rho + d, rig) - imu_angles(rho - d, rig)
        diff = (diff + 180.0) % 360.0 - 180.0   # across the +-180 deg cut
        jac[:, k] = diff / (2 * _JACOBIAN_STEP)
    return jac


def derived_angles(result: FitResult, rig: Rig) -> dict[str, dict[str, Any]]:
    """psi_M, theta_M, phi_M [deg] with sigma, from the fit's rho_x_M, rho_y_M, rho_z_M [rad].

    sigma propagates the Cramer-Rao covariance of the free rho components (fixed or excluded ones
    count as exact); sigma_corrected propagates the same correlations scaled by the corrected sigmas
    (the estimator reports corrected standard deviations, not a corrected covariance).
    """
    ps = result.params
    if not all(n in ps for n in RHO_NAMES):
        return {}
    rho = np.array([ps[n].value for n in RHO_NAMES])
    angles = imu_angles(rho, rig)
    jac = _angle_jacobian(rho, rig)
    names = result.covariance.names
    cov = np.zeros((3, 3))
    cov_c = np.zeros((3, 3))
    for a, na in enumerate(RHO_NAMES):
        for b, nb in enumerate(RHO_NAMES):
            if na in names and nb in names:
                cov[a, b] = result.covariance[na, nb]
                cov_c[a, b] = result.correlation[na, nb] * result.sigma_corrected.get(na, math.nan) \
                    * result.sigma_corrected.get(nb, math.nan)
    sig = np.sqrt(np.maximum(np.diag(jac @ cov @ jac.T), 0.0))
    with np.errstate(invalid="ignore"):
        sig_c = np.sqrt(np.maximum(np.diag(jac @ cov_c @ jac.T), 0.0))
    return {name: {"value": finite_or_none(angles[i]), "sigma": finite_or_none(sig[i]), "sigma_corrected": finite_or_none(sig_c[i]),
                   "unit": "deg", "status": DERIVED}
            for i, name in enumerate(ANGLE_NAMES)}
