"""`linear`: the paper's model, eqs. (3)-(6), as a model variant (station.model.contract).

The linearised four-degree-of-freedom equations of motion, eq. (3), derived in station.model.derive
(M q'' + K q = w, q = [sigma tau psi theta]); the aerodynamic damping of eq. (4), quadratic, with
optional linear (viscous) terms; the state space of eq. (5); and the output equation, eq. (6)
(station.model.equations holds (4) and (6), each once, with their derivatives). The lateral sway
uses its own effective length R_l (the paper's R_l) in place of R_o. Exact sensitivities come from
the tangent-linear model of the discrete recursion (station.model.tangent).
"""
from __future__ import annotations

import functools
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from .. import frames
from .._aot import run as _run
from ..constants import G0
from ..params import EXCLUDED, FIXED, FREE, Parameter, ParameterSet
from ..rig import Rig
from . import generated
from .contract import MEMBER_BYTES, STEP_BYTES, WHOLE_BYTES, Trajectory, Variant, batch, complex_step_batch
from .equations import DAMPING, DYNAMICS, INITIAL_STATE, STATES, STRUCTURE, damping_forces, imu_dcm, observe
from .propagate import Grid, Propagation, propagate, unique_rows
from .tangent import free_response, tangent_sensitivities


def _p(name, value, unit, description, status=FREE, reason="", bounds=(-np.inf, np.inf)):
    return Parameter(name, float(value), unit, status, reason, bounds, description)


class LinearModel(Variant):
    """The paper's linear model, eqs. (3)-(6), with quadratic damping, eq. (4)."""

    name = "linear"
    description = "the paper's linearised model, eqs. (3)-(6), quadratic damping (4)"
    states = STATES + tuple(f"{s}_dot" for s in STATES)

    def default_parameters(self, rig: Rig) -> ParameterSet:
        """Parameters with the paper's default statuses; start values from the rig.

        Defaults follow the paper's identifiability study: y_M is fixed (measured; it is strongly
        correlated with e) and the accelerometer biases are excluded (correlated with gravity's share
        of the specific forces, they would spoil theta_M and phi_M).
        """
        R_o = rig.pendulum_length
        m = rig.mass
        x, y, z = rig.imu_position
        k_default = 0.25 * R_o ** 2
        ps = [
            _p("r", 0.2 * R_o, "m", "c.g. distance below the lower knife-edge line"),
            _p("e", 0.0, "m", "c.g. distance from the rig's plane of symmetry (along Y_B)"),
            _p("Iy_B", m * k_default, "kg m^2", "pitch moment of inertia about the c.g., F_B",
               bounds=(0.0, np.inf)),
            _p("Iz_B", m * k_default, "kg m^2", "yaw moment of inertia about the c.g., F_B",
               bounds=(0.0, np.inf)),
            _p("Iyz_B", 0.0, "kg m^2", "product of inertia  int y z dm, F_B"),
            _p("R_l", R_o, "m", "effective pendulum length of the lateral sway", bounds=(1e-6, np.inf)),
            _p("dX", 0.0, "1/m", "quadratic damping of the c.g. velocity along X_B, d_X/m"),
            _p("dY", 0.0, "1/m", "quadratic damping of the c.g. velocity along Y_B, d_Y/m"),
            _p("dN", 0.0, "m^2", "quadratic yaw damping, d_N/m"),
            _p("dM", 0.0, "m^2", "quadratic pitch damping, d_M/m"),
        ]
        lin_reason = "eq. (4) is quadratic; free it for viscous damping"
        ps += [
            _p("cX", 0.0, "1/s", "linear damping along X_B per unit mass", EXCLUDED, lin_reason),
            _p("cY", 0.0, "1/s", "linear damping along Y_B per unit mass", EXCLUDED, lin_reason),
            _p("cN", 0.0, "m^2/s", "linear yaw damping per unit mass", EXCLUDED, lin_reason),
            _p("cM", 0.0, "m^2/s", "linear pitch damping per unit mass", EXCLUDED, lin_reason),
        ]
        for n in INITIAL_STATE:
            unit = "rad/s" if "_dot_" in n else "rad"
            ps.append(_p(n, 0.0, unit, f"initial state {n.replace('_0', '')} at the first sample"))
        ps += [
            _p("rho_x_M", 0.0, "rad", "IMU orientation correction about X_M"),
            _p("rho_y_M", 0.0, "rad", "IMU orientation correction about Y_M"),
            _p("rho_z_M", 0.0, "rad", "IMU orientation correction about Z_M"),
            _p("x_M", x, "m", "IMU position from O along X_B"),
            _p("y_M", y, "m", "IMU position from O along Y_B", FIXED,
               "measured; strongly correlated with e (paper)"),
            _p("z_M", z, "m", "IMU position from O along Z_B"),
            _p("bias_p", 0.0, "rad/s", "rate-gyro bias, p"),
            _p("bias_q", 0.0, "rad/s", "rate-gyro bias, q"),
            _p("bias_r", 0.0, "rad/s", "rate-gyro bias, r"),
        ]
        acc_reason = "correlated with gravity's share of the specific forces (paper)"
        for c in ("ax", "ay", "az"):
            ps.append(_p(f"bias_{c}", 0.0, "m/s^2", f"accelerometer bias, {c}",
                         EXCLUDED, acc_reason))
        return ParameterSet(ps)

    # -- the model -----------------------------------------------------------------------------
    def matrices(self, v: dict[str, np.ndarray], rig: Rig):
        """M, K (B,4,4), and the damping kinematics jac (B,2,4), for a batch of parameter values.

        Eq. (3) from station.model.generated (derived, not typed); the lateral sway's effective
        length R_l replaces R_o in its decoupled equation.
        """
        d, m = rig.half_separation, rig.mass
        struct = np.stack([v[n] for n in self.structure_names(v)], -1)
        first, inverse = unique_rows(struct)
        # the distinct members at once: the generated functions take (k,) arrays
        r, e, R_l = v["r"][first], v["e"][first], v["R_l"][first]
        R_o, arms = self.arm_geometry(v, first, rig)
        per_unit = (R_o, d, r, e, v["Iy_B"][first] / m, v["Iz_B"][first] / m, v["Iyz_B"][first] / m, G0)
        J = generated.cg_velocity_jacobian(R_o, r, e)
        jac = np.array(J[:, :2], dtype=np.complex128)   # a copy
        jac[:, 1, 1] = J[:, 1, 1] * R_l / R_o
        c = np.complex128
        if arms is None:
            M, K = (a.astype(c, copy=False) for a in generated.linear_mass_stiffness(*per_unit))
            M[:, 1, 1] = R_l ** 2
            K[:, 1, 1] = G0 * R_l
        else:
            M, K = (a.astype(c, copy=False) for a in generated.arms_mass_stiffness(*per_unit, *arms))
            # the lateral sway's effective length: R_l in place of R_o (the arms' share scales alike)
            M[:, 1, 1] *= (R_l / R_o) ** 2
            K[:, 1, 1] *= R_l / R_o
        return M[inverse], K[inverse], jac[inverse]

    def structure_names(self, v) -> tuple[str, ...]:
        """The parameters that shape M, K and jac (eq. (3) and (4))."""
        return STRUCTURE

    def arm_geometry(self, v, b, rig: Rig):
        """(R_o [m], arms) of batch members b (an index array): the rig file's arm length, and the
        arms' (mk, mg) or None for massless arms (the paper's model; station.model.extended overrides it)."""
        return rig.pendulum_length, None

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

    def outputs(self, values: Mapping[str, np.ndarray], t: np.ndarray, rig: Rig,
                grid: Grid | None = None) -> np.ndarray:
        """Model outputs y (B, N, 6) in F_M [rad/s, m/s^2] at sample times t (N,) [s].

        values maps every parameter name to a (B,) array (complex for complex-step sensitivities).
        """
        grid = grid or Grid.for_times(t)
        v = batch(values)
        sy = self.system(v, rig)
        xs, ws, member = propagate(sy.F, sy.Gm, sy.jac, sy.dc, sy.x0, grid.h, grid.n_steps,
                                   structure=np.stack([v[n] for n in STRUCTURE], -1),
                                   dynamics=np.stack([v[n] for n in DYNAMICS], -1))
        node = grid.nodes(t)
        if node is not None:
            x = xs[:, node]  # samples on grid nodes
        else:
            xs, ws = xs[member], ws[member]
            xd = xs @ np.swapaxes(sy.F, 1, 2) + ws @ np.swapaxes(sy.Gm, 1, 2)   # eq. (5)
            x = grid.hermite(t, xs, xd, axis=1)
            member = np.arange(member.size)
        return self._observe(v, sy, np.ascontiguousarray(x), member, rig)

    _output: tuple = ()   # extensions that map the outputs (station.model.extended)

    def dynamics_names(self, v) -> tuple[str, ...]:
        return DYNAMICS

    def _setup(self, v, rig: Rig):
        """Eq. (5)'s system of batch v; no pendulum lengths or extension forces (the extended family's)."""
        return self.system(v, rig), None, None

    def _observe_any(self, v, sy, xs, ns, member, rig, R_o, gx, bias):
        return self._observe(v, sy, xs, member, rig)

    def _streamable(self) -> bool:
        return True

    def output_blocks(self, values: Mapping[str, np.ndarray], t: np.ndarray, rig: Rig, grid: Grid,
                      block: int) -> Iterator[tuple[int, int, np.ndarray]] | None:
        """The outputs of `outputs` a block of samples at a time: (a, b, y (B, b - a, 6)) for the
        samples a..b-1, the trajectories propagated piece by piece (station.model.propagate.Propagation),
        so no array spans the record. The same arithmetic member by member as `outputs`.

        None where the record cannot be taken in pieces: samples between grid nodes, or a timing
        extension (their model times need the whole trajectory); `outputs` then does it at once.
        """
        if not self._streamable():
            return None
        node = grid.nodes(t)
        if node is None or (node.size > 1 and not np.all(np.diff(node) > 0)):
            return None
        return self._blocks(batch(values), node, rig, grid, max(int(block), 1))

    def _blocks(self, v, node: np.ndarray, rig: Rig, grid: Grid, block: int):
        sy, R_o, gx = self._setup(v, rig)
        prop = Propagation(sy.F, sy.Gm, sy.jac, sy.dc, sy.x0, grid.h,
                           structure=np.stack([v[n] for n in self.structure_names(v)], -1),
                           dynamics=np.stack([v[n] for n in self.dynamics_names(v)], -1), gx=gx)
        bias = np.stack([v[f"bias_{k}"] for k in ("p", "q", "r", "ax", "ay", "az")], -1)
        N = node.size
        for a in range(0, N, block):
            b = min(a + block, N)
            upto = int(node[b - 1]) + 1   # nodes prop.node .. upto - 1 are this block's
            xs, ws = prop.advance(upto - prop.node, last=b == N)
            first = upto - xs.shape[1]
            idx = node[a:b] - first
            if idx.size == xs.shape[1]:
                x, n_at = xs, ws   # every node a sample (uniform sampling at the grid step)
            else:
                x, n_at = xs[:, idx], ws[:, idx]
            del xs, ws
            y = self._observe_any(v, sy, np.ascontiguousarray(x), n_at, prop.members, rig, R_o, gx, bias)
            for ext in self._output:
                y = ext.scale_outputs(v, y, bias)
            yield a, b, y

    def _complex_step_blocks(self, values, free, t, rig, grid: Grid, block, budget: float):
        """(a, b, y0, S) by complex step through `output_blocks`, `budget` bytes of temporaries per
        block; where the record cannot be taken in pieces, the contract's at once."""
        v, h = complex_step_batch(values, list(free))
        if block is None:
            block = max(1, int(budget // (MEMBER_BYTES * (1 + len(free)))))
        blocks = self.output_blocks(v, t, rig, grid, block)
        if blocks is None:
            yield from Variant.sensitivity_blocks(self, values, free, t, rig, grid, block)
            return
        for a, b, y in blocks:
            yield a, b, np.real(y[0]), np.imag(y[1:]) / h[:, None, None]

    def concurrent_sensitivities(self, n_free: int, n_samples: int) -> bool:
        """True on the tangent-linear path (`sensitivity_blocks`): its kernels are serial and release
        the GIL."""
        return self._tangent_path(n_free, n_samples)

    @staticmethod
    def _tangent_path(n_free: int, n_samples: int) -> bool:
        return n_free * n_samples * 48 <= WHOLE_BYTES

    def sensitivity_blocks(self, values, free, t, rig, grid=None, block=None):
        """The tangent-linear sensitivities while S takes at most WHOLE_BYTES (a 30 s swing's by far),
        a longer record's by complex step a block at a time (no array spans the record)."""
        grid = grid or Grid.for_times(t)
        if self._tangent_path(len(free), t.size):
            yield from super().sensitivity_blocks(values, free, t, rig, grid, block)
            return
        yield from self._complex_step_blocks(values, free, t, rig, grid, block, STEP_BYTES)

    def _observe(self, v, sy: "System", xs: np.ndarray, member: np.ndarray, rig: Rig) -> np.ndarray:
        """Eq. (6) (station.model.equations.observe) for states xs (K, N, 8) of batch v."""
        c = np.ascontiguousarray
        dt = xs.dtype
        pos = np.stack([v["x_M"], v["y_M"], v["z_M"]], -1)
        bias = np.stack([v[f"bias_{k}"] for k in ("p", "q", "r", "ax", "ay", "az")], -1)
        return observe(xs, member, c(sy.A, dtype=dt), c(sy.Minv, dtype=dt), c(sy.jac, dtype=dt),
                       c(sy.dc, dtype=dt), c(pos, dtype=dt), c(v["R_l"], dtype=dt),
                       c(self.dcm(v, rig), dtype=dt), c(bias, dtype=dt),
                       np.full(member.size, rig.pendulum_length, dtype=dt), G0)

    def sensitivities(self, values: Mapping[str, float], free: Sequence[str], t: np.ndarray, rig: Rig,
                      grid: Grid | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Outputs y0 (N,6) in F_M [rad/s, m/s^2] and exact sensitivities S (len(free), N, 6),
        S[k] = dy0/d free[k], at sample times t (N,) [s], from real parameter values.

        The tangent-linear model of `outputs` (station.model.tangent): one real trajectory and its
        tangent matrix instead of a complex-step batch of 1 + len(free) trajectories.
        """
        return tangent_sensitivities(self, values, list(free), t, rig, grid or Grid.for_times(t))

    def free_response(self, values: Mapping[str, float], t: np.ndarray, rig: Rig, grid: Grid | None = None):
        """The free response of station.model.tangent.free_response (y0 (N, 6), S (8, N, 6): the
        outputs are C Phi^n x0 without damping) for the linear model itself, samples on consecutive
        grid nodes and S within WHOLE_BYTES; None otherwise (an extension's outputs are its own)."""
        if type(self) is not LinearModel or not self._tangent_path(8, t.size):
            return None
        return free_response(self, values, t, rig, grid or Grid.for_times(t))

    def trajectory(self, values: Mapping[str, float], rig: Rig) -> Trajectory:
        """Eq. (5) with the damping of eq. (4), and eq. (6), for one real parameter vector."""
        v = batch(values)
        sy = self.system(v, rig)
        F, Gm, jac, dc = (np.ascontiguousarray(np.real(a[:1])) for a in (sy.F, sy.Gm, sy.jac, sy.dc))
        real = System(*(np.real(a[:1]) for a in (sy.F, sy.Gm, sy.A, sy.Minv, sy.jac, sy.dc, sy.x0)))
        vr = {k: np.real(a[:1]) for k, a in v.items()}

        def rhs(_t, x):
            w = damping_forces(x[None, None, :], jac, dc)[0, 0]
            return F[0] @ x + Gm[0] @ w

        def observe_states(x):
            xs = np.ascontiguousarray(np.asarray(x, dtype=float)[None])
            return self._observe(vr, real, xs, np.zeros(1, dtype=np.intp), rig)[0]

        return Trajectory(rhs, observe_states, np.real(sy.x0[0]))

    def dcm(self, v: dict[str, np.ndarray], rig: Rig) -> np.ndarray:
        """C_MB (B,3,3): the small-rotation correction applied to the rig file's nominal orientation."""
        rho = np.stack([v["rho_x_M"], v["rho_y_M"], v["rho_z_M"]], -1)
        kind = np.complex128 if np.iscomplexobj(rho) else np.float64
        return _run(imu_dcm, np.ascontiguousarray(rho, dtype=kind),
                    _nominal_dcm(tuple(float(a) for a in rig.imu_orientation_deg), kind))


@functools.lru_cache(maxsize=64)
def _nominal_dcm(orientation_deg: tuple[float, float, float], kind: type) -> np.ndarray:
    """The rig file's nominal C_MB (3, 3) for its IMU orientation (psi, theta, phi) [deg], of number
    type `kind` (imu_dcm's rho's); read-only, shared."""
    c = np.ascontiguousarray(frames.dcm_from_euler(*np.radians(orientation_deg)), dtype=kind)
    c.setflags(write=False)
    return c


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
