"""Inertia tensors and their transforms between frames (pure numpy).

Convention (as station.model.derive and the paper): the moments and products of inertia of a body
about a point, in a frame's axes, are

    Ixx = int (y^2 + z^2) dm,  ...,   Ixy = int x y dm,  Ixz = int x z dm,  Iyz = int y z dm

and the tensor is

        [  Ixx  -Ixy  -Ixz ]
    I = [ -Ixy   Iyy  -Iyz ]            [kg m^2]
        [ -Ixz  -Iyz   Izz ]

A direction-cosine matrix C_AB takes F_B components to F_A components (v_A = C_AB v_B), so a
tensor changes frame as I_A = C_AB I_B C_AB^T; the paper's eq. (9), J_theta^T I_A J_theta, is this
with J_theta = C_AB for a pitch rotation. The parallel-axis (Huygens-Steiner) term of a mass m whose
c.g. lies at d from the reference point is

    m S(d),   S(d) = |d|^2 1 - d d^T                [kg m^2]

All functions broadcast over leading axes and accept complex values.
"""
from __future__ import annotations

import numpy as np

COMPONENTS: tuple[str, ...] = ("Ixx", "Iyy", "Izz", "Ixy", "Ixz", "Iyz")
"""The six independent components of an inertia tensor, in this order everywhere [kg m^2]."""


def tensor(components) -> np.ndarray:
    """The tensor (..., 3, 3) of components (..., 6) = (Ixx, Iyy, Izz, Ixy, Ixz, Iyz) [kg m^2]."""
    c = np.asarray(components)
    ixx, iyy, izz, ixy, ixz, iyz = (c[..., k] for k in range(6))
    return np.stack([np.stack([ixx, -ixy, -ixz], -1),
                     np.stack([-ixy, iyy, -iyz], -1),
                     np.stack([-ixz, -iyz, izz], -1)], -2)


def components(t) -> np.ndarray:
    """(Ixx, Iyy, Izz, Ixy, Ixz, Iyz) (..., 6) [kg m^2] of a tensor (..., 3, 3) (its symmetric part)."""
    t = np.asarray(t)
    s = 0.5 * (t + np.swapaxes(t, -1, -2))
    return np.stack([s[..., 0, 0], s[..., 1, 1], s[..., 2, 2], -s[..., 0, 1], -s[..., 0, 2], -s[..., 1, 2]], -1)


def parallel_axis(mass, d) -> np.ndarray:
    """m S(d) = m (|d|^2 1 - d d^T) (..., 3, 3) [kg m^2]: what a mass m [kg] at d (..., 3) [m] from the
    reference point adds to the tensor about that point, beyond its own tensor about its c.g."""
    d = np.asarray(d)
    m = np.asarray(mass)[..., None, None]
    dd = d[..., :, None] * d[..., None, :]
    eye = np.broadcast_to(np.eye(3), dd.shape)
    return m * (np.sum(d * d, -1)[..., None, None] * eye - dd)


def rotate(c_ab, t_b) -> np.ndarray:
    """I_A = C_AB I_B C_AB^T: the tensor t_b (..., 3, 3) in F_B axes, expressed in F_A axes."""
    c = np.asarray(c_ab)
    return c @ np.asarray(t_b) @ np.swapaxes(c, -1, -2)


def principal_moments(components_) -> np.ndarray:
    """The principal moments (..., 3) [kg m^2], ascending, of real components (..., 6)."""
    return np.linalg.eigvalsh(tensor(np.asarray(components_, dtype=float)))
