"""The bifilar rig as an independent MuJoCo multibody model, for tests/test_mujoco.py.

None of the station's dynamics is used here: MuJoCo forms its own equations of motion from the
bodies, joints and the loop-closing equality constraint below. The station only supplies the
parameter vector p (station.simulation.exact.exact_parameters: R_o, d, r, e, g, inertia per unit
mass, IMU position) and turns its state s = [sigma tau psi theta, rates] into MuJoCo's initial pose
and velocities (the lower hinges P', Q' and their velocities, R_IB, omega_B), through
station.model.exact.state_kinematics.

MuJoCo's world frame is F_I itself (X forward, Y right, Z down) with gravity (0, 0, +g):

    world
    |- arm_p    ball joint at P = (0, -d, 0); the arm along +Z of its frame, length R_o
    |  `- plane ball joint at the lower end P' of arm_p; its frame is F_B with origin at P',
    |           so O = (0, d, 0), G = (0, d + e, r), the IMU at (x_M, y_M + d, z_M) in it
    `- arm_q    ball joint at Q = (0, +d, 0); the arm along +Z, length R_o
    equality: connect (site at arm_q's lower end, site Q' of the plane): the one loop closure

A tree through one arm and one equality constraint through the other: the P' hinge is a joint
(exact) and only Q' is held by MuJoCo's constraint solver. A connect constraint rather than a tendon
of fixed length: MuJoCo adds the J'v term to the constraint's bias only for connect and weld
constraints, and a tendon equality without it lags behind by a velocity-dependent bias that only the
stabilizing spring removes (measured: up to 0.8 resolution in the first milliseconds of the large
swing). The plane's IMU site has the orientation of F_M (C_MB), so MuJoCo's gyro and accelerometer
give C_MB omega_B and the specific force C_MB (a - g) directly.

Each arm is a body with its mass at a c.g. on its axis, a transverse inertia about that c.g., and an
inertia about its own axis that is physically immaterial: a body of axial symmetry acted on only by
forces through its axis (the two hinges, gravity) keeps a zero spin, by Euler's equations. It is set
equal to the transverse one because a small one makes MuJoCo's Newton solver stall (the spin of
arm_p and the counter-rotation of the plane's ball joint is then a near-null direction of the mass
matrix); tests/test_mujoco.py shows another value gives the same outputs.

The constraint (see `Settings`) is made effectively hard and stabilized by a soft critically damped
spring: solref in MuJoCo's direct form (-stiffness, -damping), solimp at MuJoCo's maximum impedance
0.9999, and the regularizer R = (1 - d)/d diagApprox shrunk by scaling mjModel.body_invweight0, the
"end-effector" inverse inertias MuJoCo builds diagApprox from. Unscaled, diagApprox is set by the
arms' transverse inverse inertia (an average over directions), while the weight of the aircraft is
carried along the arms, where the inverse inertia in constraint space is the aircraft's, orders of
magnitude smaller: the connect constraint is then compliant along the arm (a 1e-3 kg arm: 0.2 mm
of stretch). Shrunk too far, the Newton solver's Hessian M + J^T R^-1 J becomes too ill-conditioned
to converge; 1e-9 works from tiny to 15 kg arms.
"""
from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from station.model.exact import _work, state_kinematics


@dataclass(frozen=True)
class Settings:
    """MuJoCo's integration and constraint settings."""

    timestep: float = 1.0 / 1600.0     # [s] (the station's exact simulator: RK4 at 1/1600 s too)
    integrator: str = "RK4"
    stiffness: float = 4.0e3           # solref = (-stiffness, -damping): the constraint's stabilizing
    damping: float = 2.0 * np.sqrt(4.0e3)  # spring-damper [1/s^2], [1/s], critically damped (16 ms)
    impedance: float = 0.9999          # solimp d0 = d_width (MuJoCo's maximum, mjMAXIMP)
    invweight_scale: float = 1e-9      # mjModel.body_invweight0 times this: the regularizer R


@dataclass(frozen=True)
class Arm:
    """Each arm: mass [kg], c.g. below its upper hinge [m], inertia about the c.g. perpendicular
    to the arm and about its axis [kg m^2]."""

    mass: float
    cg: float
    inertia: float
    axial: float


def uniform_rod(mass: float, length: float, axial: float | None = None) -> Arm:
    """A uniform slender rod pinned at one end (axial inertia: that of `Arm`'s docstring)."""
    i_t = mass * length ** 2 / 12.0
    return Arm(mass, length / 2.0, i_t, i_t if axial is None else axial)


def _num(v: float) -> str:
    return repr(float(v))


def _quat_of(Rm: np.ndarray) -> np.ndarray:
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(Rm, dtype=float).ravel())
    return q


def mjcf(p: np.ndarray, m: float, arm: Arm, c_mb: np.ndarray, settings: Settings = Settings()) -> str:
    """The MJCF text of the rig for the station's parameter vector p (station.model.exact), the
    aircraft mass m [kg], the arms, and the IMU orientation C_MB (F_B to F_M)."""
    R_o, d, r, e, g = p[0], p[1], p[2], p[3], p[4]
    Ix, Iy, Iz, Ixy, Ixz, Iyz = (m * v for v in p[5:11])
    xM, yM, zM = p[13], p[14], p[15]
    n = _num
    s = settings
    q_site = _quat_of(np.asarray(c_mb).T)       # the site's axes (F_M) in the plane's frame (F_B)
    arm_inertial = (f'<inertial pos="0 0 {n(arm.cg)}" mass="{n(arm.mass)}" '
                    f'diaginertia="{n(arm.inertia)} {n(arm.inertia)} {n(arm.axial)}"/>')
    return f"""
<mujoco model="bifilar">
  <compiler angle="radian"/>
  <option timestep="{n(s.timestep)}" integrator="{s.integrator}" gravity="0 0 {n(g)}"
          solver="Newton" iterations="50" tolerance="1e-15" ls_tolerance="1e-15">
    <flag contact="disable" refsafe="disable"/>
  </option>
  <worldbody>
    <body name="arm_p" pos="0 {n(-d)} 0">
      <joint name="hinge_p" type="ball"/>
      {arm_inertial}
      <body name="plane" pos="0 0 {n(R_o)}">
        <joint name="hinge_p_low" type="ball"/>
        <inertial pos="0 {n(d + e)} {n(r)}" mass="{n(m)}"
                  fullinertia="{n(Ix)} {n(Iy)} {n(Iz)} {n(-Ixy)} {n(-Ixz)} {n(-Iyz)}"/>
        <site name="imu" pos="{n(xM)} {n(yM + d)} {n(zM)}" quat="{' '.join(n(v) for v in q_site)}"/>
        <site name="q_low" pos="0 {n(2 * d)} 0"/>
      </body>
    </body>
    <body name="arm_q" pos="0 {n(d)} 0">
      <joint name="hinge_q" type="ball"/>
      {arm_inertial}
      <site name="q_arm" pos="0 0 {n(R_o)}"/>
    </body>
  </worldbody>
  <equality>
    <connect site1="q_arm" site2="q_low" solref="{n(-s.stiffness)} {n(-s.damping)}"
             solimp="{n(s.impedance)} {n(s.impedance)} 0.001 0.5 2"/>
  </equality>
  <sensor>
    <gyro name="gyro" site="imu"/>
    <accelerometer name="accel" site="imu"/>
  </sensor>
</mujoco>
"""


def _arm_rotation(u: np.ndarray) -> np.ndarray:
    """The rotation without twist (about the axis Z x u) that turns +Z into the unit vector u."""
    z = np.array([0.0, 0.0, 1.0])
    k = np.cross(z, u)
    s, c = np.linalg.norm(k), float(z @ u)
    if s < 1e-300:
        return np.eye(3)
    k = k / s
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + s * K + (1.0 - c) * K @ K


def initial_state(model: mujoco.MjModel, s0: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """MuJoCo's (qpos, qvel) at the station's state s0 (8): the arms along P' - P and Q' - Q, not
    spinning about their own axes, the plane at R_IB with the rates omega_B."""
    wk = _work(np.dtype(float))
    state_kinematics(np.asarray(s0, float), p, wk)
    x, xd, _, R, Jw, dJw, w, JG, dJG, JP, dJP, JQ, dJQ, Pp, Qp = wk[:15]
    R_o, d = p[0], p[1]
    vP, vQ = JP @ xd, JQ @ xd                      # velocities of P', Q' in F_I
    uP = (Pp - np.array([0.0, -d, 0.0])) / R_o
    uQ = (Qp - np.array([0.0, d, 0.0])) / R_o
    RP, RQ = _arm_rotation(uP), _arm_rotation(uQ)
    wP = np.cross(uP, vP) / R_o                    # arm rates in F_I, perpendicular to the arms
    wQ = np.cross(uQ, vQ) / R_o
    qpos = np.zeros(model.nq)
    qvel = np.zeros(model.nv)
    jp, jpl, jq = (model.joint(name) for name in ("hinge_p", "hinge_p_low", "hinge_q"))
    qpos[jp.qposadr[0]:jp.qposadr[0] + 4] = _quat_of(RP)
    qpos[jpl.qposadr[0]:jpl.qposadr[0] + 4] = _quat_of(RP.T @ R)
    qpos[jq.qposadr[0]:jq.qposadr[0] + 4] = _quat_of(RQ)
    # ball joints: the child's angular velocity relative to its parent, in the child's frame
    qvel[jp.dofadr[0]:jp.dofadr[0] + 3] = RP.T @ wP
    qvel[jpl.dofadr[0]:jpl.dofadr[0] + 3] = w - R.T @ wP
    qvel[jq.dofadr[0]:jq.dofadr[0] + 3] = RQ.T @ wQ
    return qpos, qvel


@dataclass(frozen=True)
class Run:
    t: np.ndarray          # (K,) [s]
    y: np.ndarray          # (K, 6) gyro [rad/s] and accelerometer [m/s^2], F_M
    gap: np.ndarray        # (K,) |Q' - arm_q's lower end| [m]: MuJoCo's constraint error
    warnings: int          # MuJoCo's warnings (instability, solver) over the run


def simulate(p: np.ndarray, m: float, arm: Arm, c_mb: np.ndarray, s0: np.ndarray, t_end: float,
             rate: float, settings: Settings = Settings()) -> Run:
    """MuJoCo's swing from the station's state s0 at t = 0, its sensors at the instants k / rate
    (k = 0 .. t_end rate), each from mj_forward at the state MuJoCo reached then."""
    model = mujoco.MjModel.from_xml_string(mjcf(p, m, arm, c_mb, settings))
    model.body_invweight0[:] *= settings.invweight_scale
    data = mujoco.MjData(model)
    data.qpos[:], data.qvel[:] = initial_state(model, s0, p)
    per = int(round(1.0 / (rate * settings.timestep)))
    if abs(per * settings.timestep * rate - 1.0) > 1e-9:
        raise ValueError("the timestep must divide the sample interval")
    n = int(round(t_end * rate)) + 1
    t, gap, y = np.empty(n), np.empty(n), np.empty((n, 6))
    sa, sb = model.site("q_arm").id, model.site("q_low").id
    for k in range(n):
        if k:
            mujoco.mj_step(model, data, per)
        mujoco.mj_forward(model, data)
        t[k] = data.time
        y[k] = data.sensordata
        gap[k] = np.linalg.norm(data.site_xpos[sa] - data.site_xpos[sb])
    return Run(t, y, gap, int(sum(w.number for w in data.warning)))
