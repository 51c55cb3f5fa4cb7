"""Reference frames and rotations, in one place.

Frames: F_I inertial (X forward, Y right, Z down); F_B body axes through the c.g., parallel to F_I at
rest; F_M the IMU's measurement frame. Orientation of F_M relative to F_B: yaw-pitch-roll Euler angles
(psi_M, theta_M, phi_M), i.e. the direction-cosine matrix that takes F_B components to F_M components is

    C_MB = R1(phi_M) R2(theta_M) R3(psi_M)

with the passive elementary rotations R1, R2, R3 below. The estimator does not estimate Euler angles
(they lock at theta_M = +-90 deg, e.g. a drone hung nose-down): it estimates a small rotation vector
rho = (rho_x, rho_y, rho_z) [rad] about F_M's own axes, C_MB = exp(-[rho x]) C_MB(nominal), which is
equally well conditioned at every orientation, and reports Euler angles of the result.

All functions accept complex values (complex-step differentiation) unless stated otherwise.
"""
from __future__ import annotations

import numpy as np


def _r1(a):
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(c), np.zeros_like(c)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, s], -1), np.stack([z, -s, c], -1)], -2)


def _r2(a):
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(c), np.zeros_like(c)
    return np.stack([np.stack([c, z, -s], -1), np.stack([z, o, z], -1), np.stack([s, z, c], -1)], -2)


def _r3(a):
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(c), np.zeros_like(c)
    return np.stack([np.stack([c, s, z], -1), np.stack([-s, c, z], -1), np.stack([z, z, o], -1)], -2)


def dcm_from_euler(psi, theta, phi) -> np.ndarray:
    """C_MB from yaw-pitch-roll Euler angles [rad]; broadcasts, returns (..., 3, 3)."""
    return _r1(phi) @ _r2(theta) @ _r3(psi)


def euler_from_dcm(c: np.ndarray) -> tuple[float, float, float]:
    """(psi, theta, phi) [rad] of a real DCM C_MB. At theta = +-90 deg, phi is set to 0 (gimbal lock)."""
    c = np.asarray(c, dtype=float)
    theta = float(np.arcsin(np.clip(-c[0, 2], -1.0, 1.0)))
    if abs(c[0, 2]) > 1 - 1e-12:
        phi = 0.0
        psi = float(np.arctan2(-c[1, 0], c[1, 1]))
    else:
        psi = float(np.arctan2(c[0, 1], c[0, 0]))
        phi = float(np.arctan2(c[1, 2], c[2, 2]))
    return psi, theta, phi


def skew(v) -> np.ndarray:
    """[v x] for v (..., 3): the matrix with [v x] u = v x u."""
    v = np.asarray(v)
    z = np.zeros_like(v[..., 0])
    return np.stack([
        np.stack([z, -v[..., 2], v[..., 1]], -1),
        np.stack([v[..., 2], z, -v[..., 0]], -1),
        np.stack([-v[..., 1], v[..., 0], z], -1)], -2)


def small_rotation(rho) -> np.ndarray:
    """exp(-[rho x]) for rotation vectors rho (..., 3) [rad]: the passive DCM of a rotation by rho.

    Series to fifth order plus Rodrigues' closed form away from zero would break complex-step
    differentiation at rho = 0, so the Taylor series is summed to machine precision instead
    (|rho| is a small correction, well below 1 rad, in every use here).
    """
    k = -skew(rho)
    out = np.broadcast_to(np.eye(3, dtype=k.dtype), k.shape).copy()
    term = out.copy()
    for n in range(1, 30):
        term = term @ k / n
        out = out + term
        # converged in the real part and, for complex-step arguments, in the imaginary part
        # relative to its own scale (it is ~1e-30 of the real part)
        if np.abs(term.real).max() < 1e-17 and np.abs(term.imag).max() <= 1e-17 * np.abs(out.imag).max():
            break
    return out
