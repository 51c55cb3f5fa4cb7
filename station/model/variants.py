"""Named model variants of the suspended body and its IMU.

`linear` is the paper's model: the linearised four-degree-of-freedom equations of motion, eq. (3),
derived in station.model.derive (M q'' + K q = w, q = [sigma tau psi theta]); the aerodynamic damping
of eq. (4), quadratic, with optional linear (viscous) terms; the state space of eq. (5); and the
output equation, eq. (6): rates and specific forces at the IMU's position and orientation,

    omega_B = (0, theta', psi')                                   [rad/s]
    f_B     = ( R_o sigma'' + z_M theta'' - y_M psi'' + g theta,
               -R_l tau''  + x_M psi'',
               -x_M theta'' - g )                                  [m/s^2]
    y       = [C_MB omega_B + b_omega ;  C_MB f_B + b_f]

i.e. the acceleration of the IMU point O + rho_M (O's acceleration plus alpha x rho_M) minus gravity,
in F_M. The lateral sway uses its own effective length R_l (the paper's R_l) in place of R_o.

A variant is a small object: its parameters (with default statuses) and `outputs`, mapping parameter
values (complex arrays of one batch dimension, for complex-step sensitivities) and sample times to
the six outputs. The estimator takes any registered variant.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import frames
from ..params import EXCLUDED, FIXED, FREE, Parameter, ParameterSet
from ..rig import Rig
from . import generated
from .propagate import observe_kernel, propagate, unique_rows

G0 = 9.80665  # standard gravity [m/s^2]

STATES = ("sigma", "tau", "psi", "theta")
INERTIA = ("r", "e", "Iy_B", "Iz_B", "Iyz_B")
INITIAL_STATE = tuple(f"{s}_0" for s in STATES) + tuple(f"{s}_dot_0" for s in STATES)
DAMPING = ("dX", "dY", "dN", "dM", "cX", "cY", "cN", "cM")
STRUCTURE = ("r", "e", "Iy_B", "Iz_B", "Iyz_B", "R_l")  # shape F and G of eq. (5)
DYNAMICS = STRUCTURE + DAMPING + INITIAL_STATE          # shape the trajectory; the rest only the outputs


@dataclass(frozen=True)
class Grid:
    """The uniform integration grid: t0 [s], step h [s], n_steps."""

    t0: float
    h: float
    n_steps: int

    @classmethod
    def for_times(cls, t: np.ndarray, max_step: float = 0.05) -> "Grid":
        """A grid covering t whose step divides the median sample interval and is at most max_step [s].

        Uniformly sampled data then fall on grid nodes exactly; other samples are reached by cubic
        Hermite interpolation of the state (error ~ (omega h)^4 / 384). With the ETD3 integrator the
        discretisation error at h = 0.05 s is below 0.5 % of the resolution (station.model.propagate).
        """
        dt = np.diff(t)
        med = float(np.median(dt)) if dt.size else max_step
        h = med / max(1, int(np.ceil(med / max_step - 1e-9)))
        n = int(np.ceil((t[-1] - t[0]) / h - 1e-9)) + 1
        return cls(float(t[0]), h, max(n, 1))


def _p(name, value, unit, description, status=FREE, reason="", bounds=(-np.inf, np.inf)):
    return Parameter(name, float(value), unit, status, reason, bounds, description)


class LinearModel:
    """The paper's linear model, eqs. (3)-(6), with quadratic damping, eq. (4)."""

    name = "linear"
    states = STATES

    def default_parameters(self, rig: Rig, start: dict[str, float] | None = None) -> ParameterSet:
        """Parameters with the paper's default statuses; start values from `start` where given.

        Defaults follow the paper's identifiability study: y_M is fixed (measured; it is strongly
        correlated with e) and the accelerometer biases are excluded (correlated with gravity's share
        of the specific forces, they would spoil theta_M and phi_M).
        """
        s = dict(start or {})
        R_o = rig.pendulum_length
        m = rig.mass
        x, y, z = rig.imu_position
        k_default = 0.25 * R_o ** 2
        ps = [
            _p("r", s.get("r", 0.2 * R_o), "m", "c.g. distance below the lower knife-edge line"),
            _p("e", s.get("e", 0.0), "m", "c.g. distance from the rig's plane of symmetry (along Y_B)"),
            _p("Iy_B", s.get("Iy_B", m * k_default), "kg m^2", "pitch moment of inertia about the c.g., F_B",
               bounds=(0.0, np.inf)),
            _p("Iz_B", s.get("Iz_B", m * k_default), "kg m^2", "yaw moment of inertia about the c.g., F_B",
               bounds=(0.0, np.inf)),
            _p("Iyz_B", s.get("Iyz_B", 0.0), "kg m^2", "product of inertia  int y z dm, F_B"),
            _p("R_l", s.get("R_l", R_o), "m", "effective pendulum length of the lateral sway", bounds=(1e-6, np.inf)),
            _p("dX", s.get("dX", 0.0), "1/m", "quadratic damping of the c.g. velocity along X_B, d_X/m"),
            _p("dY", s.get("dY", 0.0), "1/m", "quadratic damping of the c.g. velocity along Y_B, d_Y/m"),
            _p("dN", s.get("dN", 0.0), "m^2", "quadratic yaw damping, d_N/m"),
            _p("dM", s.get("dM", 0.0), "m^2", "quadratic pitch damping, d_M/m"),
        ]
        lin_reason = "eq. (4) is quadratic; free it for viscous damping"
        ps += [
            _p("cX", s.get("cX", 0.0), "1/s", "linear damping along X_B per unit mass", EXCLUDED, lin_reason),
            _p("cY", s.get("cY", 0.0), "1/s", "linear damping along Y_B per unit mass", EXCLUDED, lin_reason),
            _p("cN", s.get("cN", 0.0), "m^2/s", "linear yaw damping per unit mass", EXCLUDED, lin_reason),
            _p("cM", s.get("cM", 0.0), "m^2/s", "linear pitch damping per unit mass", EXCLUDED, lin_reason),
        ]
        for n in INITIAL_STATE:
            unit = "rad/s" if "_dot_" in n else "rad"
            ps.append(_p(n, s.get(n, 0.0), unit, f"initial state {n.replace('_0', '')} at the first sample"))
        ps += [
            _p("rho_x_M", s.get("rho_x_M", 0.0), "rad", "IMU orientation correction about X_M"),
            _p("rho_y_M", s.get("rho_y_M", 0.0), "rad", "IMU orientation correction about Y_M"),
            _p("rho_z_M", s.get("rho_z_M", 0.0), "rad", "IMU orientation correction about Z_M"),
            _p("x_M", s.get("x_M", x), "m", "IMU position from O along X_B"),
            _p("y_M", s.get("y_M", y), "m", "IMU position from O along Y_B", FIXED,
               "measured; strongly correlated with e (paper)"),
            _p("z_M", s.get("z_M", z), "m", "IMU position from O along Z_B"),
            _p("bias_p", s.get("bias_p", 0.0), "rad/s", "rate-gyro bias, p"),
            _p("bias_q", s.get("bias_q", 0.0), "rad/s", "rate-gyro bias, q"),
            _p("bias_r", s.get("bias_r", 0.0), "rad/s", "rate-gyro bias, r"),
        ]
        acc_reason = "correlated with gravity's share of the specific forces (paper)"
        for c in ("ax", "ay", "az"):
            ps.append(_p(f"bias_{c}", s.get(f"bias_{c}", 0.0), "m/s^2", f"accelerometer bias, {c}",
                         EXCLUDED, acc_reason))
        return ParameterSet(ps)

    # -- the model -----------------------------------------------------------------------------
    def matrices(self, v: dict[str, np.ndarray], rig: Rig):
        """M, K (B,4,4), and the damping kinematics jac (B,2,4), for a batch of parameter values.

        Eq. (3) from station.model.generated (derived, not typed); the lateral sway's effective
        length R_l replaces R_o in its decoupled equation.
        """
        R_o, d, m = rig.pendulum_length, rig.half_separation, rig.mass
        struct = np.stack([v[n] for n in STRUCTURE], -1)
        first, inverse = unique_rows(struct)
        k = first.size
        M = np.empty((k, 4, 4), dtype=np.complex128)
        K = np.empty((k, 4, 4), dtype=np.complex128)
        jac = np.empty((k, 2, 4), dtype=np.complex128)
        for i, b in enumerate(first):
            r, e, R_l = v["r"][b], v["e"][b], v["R_l"][b]
            M[i], K[i] = generated.linear_mass_stiffness(
                R_o, d, r, e, v["Iy_B"][b] / m, v["Iz_B"][b] / m, v["Iyz_B"][b] / m, G0)
            J = generated.cg_velocity_jacobian(R_o, r, e)
            jac[i] = J[:2]
            M[i, 1, 1] = R_l ** 2
            K[i, 1, 1] = G0 * R_l
            jac[i, 1, 1] = J[1, 1] * R_l / R_o
        return M[inverse], K[inverse], jac[inverse]

    def system(self, v: dict[str, np.ndarray], rig: Rig) -> "System":
        """The state-space pieces of eq. (5) for a batch of parameter values (B,)."""
        M, K, jac = self.matrices(v, rig)
        nb = M.shape[0]
        Minv = np.linalg.inv(M)
        A = -Minv @ K
        F = np.zeros((nb, 8, 8), dtype=np.complex128)
        F[:, :4, 4:] = np.eye(4)
        F[:, 4:, :4] = A
        Gm = np.zeros((nb, 8, 4), dtype=np.complex128)
        Gm[:, 4:, :] = Minv
        dc = np.stack([v[n] for n in DAMPING], -1)
        x0 = np.stack([v[n] for n in INITIAL_STATE], -1)
        return System(F, Gm, A, Minv, jac, dc, x0)

    def outputs(self, v: dict[str, np.ndarray], t: np.ndarray, rig: Rig,
                grid: Grid | None = None) -> np.ndarray:
        """Model outputs y (B, N, 6) in F_M [rad/s, m/s^2] at sample times t (N,) [s].

        v maps every parameter name to a (B,) array (complex for complex-step sensitivities).
        """
        grid = grid or Grid.for_times(t)
        v = batch(v)
        sy = self.system(v, rig)
        xs, ws, member = propagate(sy.F, sy.Gm, sy.jac, sy.dc, sy.x0, grid.h, grid.n_steps,
                           structure=np.stack([v[n] for n in STRUCTURE], -1),
                           dynamics=np.stack([v[n] for n in DYNAMICS], -1))
        u = (t - grid.t0) / grid.h
        node = np.rint(u).astype(int)
        if np.all(np.abs(u - node) < 1e-9):
            x = xs[:, np.clip(node, 0, grid.n_steps)]  # samples on grid nodes
        else:
            # cubic Hermite interpolation of the state to the sample times
            xs, ws = xs[member], ws[member]
            xd = xs @ np.swapaxes(sy.F, 1, 2) + ws @ np.swapaxes(sy.Gm, 1, 2)
            idx = np.clip(np.floor(u).astype(int), 0, max(grid.n_steps - 1, 0))
            s = np.clip(u - idx, 0.0, 1.0)[None, :, None]
            h00 = 2 * s ** 3 - 3 * s ** 2 + 1
            h10 = s ** 3 - 2 * s ** 2 + s
            h01 = -2 * s ** 3 + 3 * s ** 2
            h11 = s ** 3 - s ** 2
            nxt = np.minimum(idx + 1, grid.n_steps)
            x = (h00 * xs[:, idx] + h10 * grid.h * xd[:, idx]
                 + h01 * xs[:, nxt] + h11 * grid.h * xd[:, nxt])
            member = np.arange(member.size)
        c = np.ascontiguousarray
        pos = np.stack([v["x_M"], v["y_M"], v["z_M"]], -1)
        bias = np.stack([v[f"bias_{k}"] for k in ("p", "q", "r", "ax", "ay", "az")], -1)
        return observe_kernel(c(x), member, c(sy.A), c(sy.Minv), c(sy.jac), c(sy.dc, dtype=np.complex128),
                              c(pos), c(v["R_l"]), c(self.dcm(v, rig)), c(bias),
                              float(rig.pendulum_length), G0)

    def sensitivities(self, values: dict[str, float], free: list[str], t: np.ndarray, rig: Rig,
                      grid: Grid | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Outputs y0 (N,6) in F_M [rad/s, m/s^2] and exact sensitivities S (len(free), N, 6),
        S[k] = dy0/d free[k], at sample times t (N,) [s], from real parameter values.

        The tangent-linear model of `outputs` (station.model.tangent): one real trajectory and its
        tangent matrix instead of a complex-step batch of 1 + len(free) trajectories.
        """
        from .tangent import sensitivities  # tangent.py reads this module's name groups
        return sensitivities(self, values, free, t, rig, grid or Grid.for_times(t))

    def observe(self, v: dict[str, np.ndarray], sy: "System", x: np.ndarray, rig: Rig) -> np.ndarray:
        """Output equation (6): y (B, N, 6) in F_M from states x (B, N, 8).

        The numpy reference, used by the simulator; `outputs` uses its compiled twin
        (propagate.observe_kernel), and tests/test_model.py holds the two equal.
        """
        w = damping_forces(x, sy.jac, sy.dc)
        q, qd = x[..., :4], x[..., 4:]
        qdd = q @ np.swapaxes(sy.A, 1, 2) + w @ np.swapaxes(sy.Minv, 1, 2)
        R_o = rig.pendulum_length
        xm, ym, zm = (v[n][:, None] for n in ("x_M", "y_M", "z_M"))
        R_l = v["R_l"][:, None]
        sdd, tdd, pdd, thdd = (qdd[..., i] for i in range(4))
        omega_b = np.stack([np.zeros_like(qd[..., 0]), qd[..., 3], qd[..., 2]], -1)
        f_b = np.stack([
            R_o * sdd + zm * thdd - ym * pdd + G0 * q[..., 3],
            -R_l * tdd + xm * pdd,
            -xm * thdd - G0 * np.ones_like(thdd)], -1)
        c_mb = self.dcm(v, rig)
        c_bm = np.swapaxes(c_mb, 1, 2)
        om = omega_b @ c_bm
        fm = f_b @ c_bm
        bias_w = np.stack([v["bias_p"], v["bias_q"], v["bias_r"]], -1)[:, None, :]
        bias_f = np.stack([v["bias_ax"], v["bias_ay"], v["bias_az"]], -1)[:, None, :]
        return np.concatenate([om + bias_w, fm + bias_f], -1)

    def dcm(self, v: dict[str, np.ndarray], rig: Rig) -> np.ndarray:
        """C_MB (B,3,3): the small-rotation correction applied to the rig file's nominal orientation."""
        psi, th, ph = np.radians(rig.imu_orientation_deg)
        nominal = frames.dcm_from_euler(psi, th, ph)
        rho = np.stack([v["rho_x_M"], v["rho_y_M"], v["rho_z_M"]], -1)
        return frames.small_rotation(rho) @ nominal


@dataclass(frozen=True)
class System:
    """Eq. (5) for a batch B: x' = F x + Gm w(x); A = -M^-1 K, Minv = M^-1, damping jac and dc, x0."""

    F: np.ndarray
    Gm: np.ndarray
    A: np.ndarray
    Minv: np.ndarray
    jac: np.ndarray
    dc: np.ndarray
    x0: np.ndarray


def batch(v: dict) -> dict[str, np.ndarray]:
    """Parameter values as complex (B,) arrays of one common batch size."""
    out = {}
    for k, x in v.items():
        a = x if isinstance(x, np.ndarray) and x.dtype == np.complex128 and x.ndim == 1 else \
            np.atleast_1d(np.asarray(x, dtype=np.complex128))
        out[k] = a
    nb = max(a.size for a in out.values())
    return {k: a if a.size == nb else np.broadcast_to(a, (nb,)) for k, a in out.items()}


def damping_forces(x: np.ndarray, jac: np.ndarray, dc: np.ndarray) -> np.ndarray:
    """Vectorised eq. (4): w (B, N, 4) from states x (B, N, 8); same law as propagate._damping."""
    qd = x[..., 4:]
    vx = (qd @ jac[:, 0, :, None])[..., 0]
    vy = (qd @ jac[:, 1, :, None])[..., 0]
    sgn = lambda a: np.where(a.real >= 0, 1.0, -1.0)  # noqa: E731 - sign of the real part, complex-step safe
    d = [dc[:, i][:, None] for i in range(8)]
    fx = -(d[0] * vx * vx * sgn(vx) + d[4] * vx)
    fy = -(d[1] * vy * vy * sgn(vy) + d[5] * vy)
    pr, qr = qd[..., 2], qd[..., 3]
    fn = -(d[2] * pr * pr * sgn(pr) + d[6] * pr)
    fm = -(d[3] * qr * qr * sgn(qr) + d[7] * qr)
    w = jac[:, 0][:, None, :] * fx[..., None] + jac[:, 1][:, None, :] * fy[..., None]
    w[..., 2] += fn
    w[..., 3] += fm
    return w


VARIANTS = {"linear": LinearModel}


def get_variant(name: str):
    """The model variant registered under `name` (an instance)."""
    try:
        return VARIANTS[name]()
    except KeyError:
        from ..errors import StationError
        raise StationError(f"unknown model variant {name!r} (expected one of: {', '.join(VARIANTS)})") from None
