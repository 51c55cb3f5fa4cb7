"""What the viewer draws that the fit does not hand over directly: the rig's motion and the swing amplitude.

Pure numpy (no rerun): the sink (station.viz.sink) logs what these functions return.

Body motion from the fitted model's outputs. The output equation, eq. (6), in F_B at first order::

    omega_B = (0, theta', psi')                                   [rad/s]
    f_B     = ( R_o sigma'' + z_M theta'' - y_M psi'' + g theta,
               -R_l tau''  + x_M psi'',  ... )                    [m/s^2]

with omega_B = C_MB^T (y_rates - b_omega) and f_B = C_MB^T (y_forces - b_f) from the model outputs
y_model (N, 6) in F_M. Inverted, with the fitted initial state x_0 = [sigma_0 ... theta_dot_0]::

    theta = theta_0 + int theta' dt,          psi = psi_0 + int psi' dt
    sigma'' = (f_Bx - z_M theta'' + y_M psi'' - g theta) / R_o
    tau''   = -(f_By - x_M psi'') / R_l
    sigma = sigma_0 + sigma_dot_0 (t - t_0) + int int sigma'' dt dt     (tau likewise)

For the linear model this returns its states (to the trapezoid rule's error); for the extended models
the second-order terms left out of eq. (6) above have a mean that the double integrals of sigma and
tau turn into a drift c (t - t_0)^2, so the least-squares c is taken off either when its drift over
the swing exceeds DRIFT_LIMIT of the coordinate's own oscillation (the initial state stays as
fitted): the motion drawn is the estimated one to first order.

Rig pose from the coordinates q = [sigma, tau, psi, theta] (station.model.derive, Fig. 3), F_I
X forward, Y right, Z down, origin midway between the upper hinges P = (0, -d, 0), Q = (0, +d, 0)::

    O    = R_o (sin sigma, -sin tau cos sigma, cos sigma cos tau)     lower knife-edge midpoint
    R_IB = C_BI^T,  C_BI = R1(phi) R2(theta) R3(psi),  phi = sigma psi   (the constraint's 2nd order)
    P'   = O + R_IB (0, -d, 0),   Q' = O + R_IB (0, +d, 0),   G = O + R_IB (0, e, r)

Swing amplitude A(t): the swing detector's number (station.swings), the RMS of the gyro magnitude over
the samples of the last window_s seconds, A(t) = sqrt(mean_i(p_i^2 + q_i^2 + r_i^2)) [rad/s],
computed here per sample so that the viewer shows it as a continuous signal.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from .. import frames
from ..constants import G0
from ..rig import Rig

AMPLITUDE_WINDOW_S = 2.0
"""window_s of station.swings.DetectorOptions [s] (tests/test_viz.py checks they agree)."""
DRIFT_LIMIT = 0.2
"""sigma or tau whose drift c (t - t_0)^2 spans more than this fraction of its oscillation (peak to
peak, drift removed) has the drift taken off [-]."""
COORDINATES = ("sigma", "tau", "psi", "theta")
"""The columns of Motion.q: the generalized coordinates of eq. (3) [rad]."""


@dataclass(frozen=True)
class Motion:
    """The rig's estimated motion over a swing.

    t : (N,) sample times [s]
    q : (N, 4) generalized coordinates sigma, tau, psi, theta [rad]
    detrended : names of the coordinates a drift was taken off (see the module docstring)
    """

    t: np.ndarray
    q: np.ndarray
    detrended: tuple[str, ...] = ()


@dataclass(frozen=True)
class Pose:
    """The rig's pose at each time, in F_I [m].

    origin : (N, 3) O, midpoint of the lower knife edges
    rotation : (N, 3, 3) R_IB, F_B components to F_I components
    lower_left, lower_right : (N, 3) P', Q' (lower ends of the arms)
    cg : (N, 3) the c.g. G
    """

    origin: np.ndarray
    rotation: np.ndarray
    lower_left: np.ndarray
    lower_right: np.ndarray
    cg: np.ndarray


def imu_dcm(values: Mapping[str, float], rig: Rig) -> np.ndarray:
    """C_MB (3, 3): the rig file's nominal IMU orientation with the fitted small rotation rho applied."""
    psi, th, ph = np.radians(rig.imu_orientation_deg)
    rho = np.array([values.get(f"rho_{k}_M", 0.0) for k in "xyz"], dtype=float)
    return np.real(frames.small_rotation(rho) @ frames.dcm_from_euler(psi, th, ph))


def _cumtrapz(y: np.ndarray, t: np.ndarray) -> np.ndarray:
    out = np.zeros_like(y)
    out[1:] = np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(t))
    return out


def _drift_off(u: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, bool]:
    """x minus its least-squares drift c u^2 (a constant bias of the second derivative, the initial
    value and slope kept), when that drift spans more than DRIFT_LIMIT of what is left."""
    if u.size < 4 or not np.any(u):
        return x, False
    u2 = u * u
    c = float(u2 @ x / (u2 @ u2))
    rest = x - c * u2
    if abs(c) * u2[-1] > DRIFT_LIMIT * max(float(np.ptp(rest)), 1e-12):
        return rest, True
    return x, False


def body_motion(t: np.ndarray, y_model: np.ndarray, values: Mapping[str, float], rig: Rig,
                detrend: bool = True) -> Motion:
    """The generalized coordinates of the fitted model's motion (module docstring).

    t : (N,) sample times [s];  y_model : (N, 6) model outputs in F_M [rad/s, m/s^2] (NaN-free)
    values : the fitted parameter values by name (SI); x_M, y_M, z_M default to the rig's IMU
        position, R_l to R_o, biases, rho and the initial state to 0
    detrend : take a drift off (module docstring); False returns the plain integrals
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y_model, dtype=float)
    v = dict(values)

    def get(name: str, default: float = 0.0) -> float:
        return float(v.get(name, default))

    c_mb = imu_dcm(v, rig)
    b = np.array([get(f"bias_{k}") for k in ("p", "q", "r", "ax", "ay", "az")])
    w_b = (y[:, :3] - b[:3]) @ c_mb          # rows: C_MB^T (y - b)
    f_b = (y[:, 3:] - b[3:]) @ c_mb
    x_m, y_m, z_m = (get(n, d) for n, d in zip(("x_M", "y_M", "z_M"), rig.imu_position))
    R_o = get("R_o", rig.pendulum_length)
    R_l = get("R_l", R_o)
    theta = get("theta_0") + _cumtrapz(w_b[:, 1], t)
    psi = get("psi_0") + _cumtrapz(w_b[:, 2], t)
    if t.size > 2:
        theta_dd = np.gradient(w_b[:, 1], t)
        psi_dd = np.gradient(w_b[:, 2], t)
    else:
        theta_dd = psi_dd = np.zeros_like(t)
    sigma_dd = (f_b[:, 0] - z_m * theta_dd + y_m * psi_dd - G0 * theta) / R_o
    tau_dd = -(f_b[:, 1] - x_m * psi_dd) / R_l
    u = t - t[0] if t.size else t
    sigma = get("sigma_0") + get("sigma_dot_0") * u + _cumtrapz(_cumtrapz(sigma_dd, t), t)
    tau = get("tau_0") + get("tau_dot_0") * u + _cumtrapz(_cumtrapz(tau_dd, t), t)
    q = np.column_stack([sigma, tau, psi, theta])
    done = []
    if detrend:
        for k in (0, 1):   # sigma and tau, the double integrals; psi and theta are single ones
            q[:, k], changed = _drift_off(u, q[:, k])
            if changed:
                done.append(COORDINATES[k])
    return Motion(t, q, tuple(done))


def rig_pose(q: np.ndarray, rig: Rig, r: float, e: float) -> Pose:
    """The rig's pose for coordinates q (N, 4) = sigma, tau, psi, theta [rad] (module docstring).

    r : c.g. depth below the lower knife-edge line [m];  e : c.g. offset along Y_B [m]
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    sigma, tau, psi, theta = q.T
    R_o, d = rig.pendulum_length, rig.half_separation
    origin = R_o * np.column_stack([np.sin(sigma), -np.sin(tau) * np.cos(sigma), np.cos(sigma) * np.cos(tau)])
    rotation = np.swapaxes(frames.dcm_from_euler(psi, theta, sigma * psi), -1, -2)
    left = origin + rotation @ np.array([0.0, -d, 0.0])
    right = origin + rotation @ np.array([0.0, d, 0.0])
    cg = origin + rotation @ np.array([0.0, e, r])
    return Pose(origin, rotation, left, right, cg)


class RunningAmplitude:
    """A(t) per sample, carried across batches of samples (module docstring).

    window_s : the RMS window [s];  a step back in time starts afresh
    """

    def __init__(self, window_s: float = AMPLITUDE_WINDOW_S) -> None:
        self.window_s = float(window_s)
        self._t = np.empty(0)
        self._sq = np.empty(0)

    def update(self, t: np.ndarray, rates: np.ndarray) -> np.ndarray:
        """A(t_i) [rad/s] at each new sample; t (N,) [s], rates (N, 3) p, q, r [rad/s] (NaN counts as 0)."""
        t = np.asarray(t, dtype=float)
        sq = np.nansum(np.asarray(rates, dtype=float) ** 2, axis=1)
        if self._t.size and t.size and t[0] < self._t[-1]:
            self._t, self._sq = np.empty(0), np.empty(0)
        all_t = np.concatenate([self._t, t])
        all_sq = np.concatenate([self._sq, sq])
        csum = np.concatenate([[0.0], np.cumsum(all_sq)])
        end = np.arange(self._t.size, all_t.size) + 1          # window (start, end] in samples
        start = np.searchsorted(all_t, t - self.window_s, side="right")
        amp = np.sqrt(np.maximum(csum[end] - csum[start], 0.0) / np.maximum(end - start, 1))
        if all_t.size:
            keep = all_t > all_t[-1] - self.window_s
            self._t, self._sq = all_t[keep], all_sq[keep]
        return amp
