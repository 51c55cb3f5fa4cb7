"""Extensions of the paper's model, each a named physical hypothesis, and the variant that combines them.

`get_variant("linear+arm-dynamics+nonlinear-kinematics")` is the linear variant (eqs. (3)-(6))
with those extensions (station.model.hypotheses, one module each). An extension declares

    parameters(rig)   its own parameters (name, unit, default status, start value), and any of the
                      base's whose status it changes (viscous damping, accelerometer biases)
    tested            the parameters the diagnosis frees from their null values to test it
    null(rig)         those null values: there the extension is the base model exactly
    kind              where it acts: "structure" (M, K of eq. (3)), "forcing" (generalized forces,
                      station.model.forcing), "output" (eq. (6)'s outputs), "timing" (the samples'
                      times), or "status" (only parameter statuses)

and, for outputs and timing, the map it applies (`scale_outputs`, `model_times`). The variant's
outputs are complex-step safe throughout, so the contract's complex step gives its exact
sensitivities (a variant with status-only extensions keeps the linear tangent-linear derivative);
with the extensions' forces (the default model) the forward-mode tangent of station.model.
forcing_tangent gives the same numbers in real arithmetic, where the samples lie on the grid and
no timing extension moves them (`ExtendedModel._tangent_ready`).
"""
from __future__ import annotations

import concurrent.futures
from collections.abc import Mapping, Sequence

import numpy as np

from .. import _aot
from .._aot import run as _run
from ..constants import G0
from ..errors import StationError
from ..params import Parameter, ParameterSet
from ..rig import Rig
from . import forcing, forcing_tangent
from .contract import MEMBER_BYTES, STEP_BYTES, Variant, batch, complex_step_batch
from .equations import DAMPING, DYNAMICS, INITIAL_STATE, STRUCTURE, observe
from .exact import TAU_EPS, arm_ratios
from .linear import LinearModel
from .propagate import Grid, propagate
from .tangent import _nodes as grid_nodes

KINDS = ("structure", "forcing", "output", "timing", "status")



def _p(name, value, unit, description, status="free", reason="", bounds=(-np.inf, np.inf)):
    return Parameter(name, float(value), unit, status, reason, bounds, description)


class Extension:
    """A named physical hypothesis extending the linear model (see the module docstring)."""

    name: str = ""
    description: str = ""
    kind: str = "status"
    tested: tuple[str, ...] = ()

    def parameters(self, rig: Rig) -> list[Parameter]:
        return []

    def null(self, rig: Rig) -> dict[str, float]:
        """Values of `tested` at which the extension vanishes."""
        return {n: 0.0 for n in self.tested}

    def start_points(self, rig: Rig, series, base_values: Mapping[str, float]) -> list[tuple[dict[str, float], Rig, object]]:
        """Other places to start a refit than the current fit: (values of the tested parameters, the
        rig and the series to find the other start values from). For hypotheses that move the fit
        far (a wrong pendulum length or clock: the base fit lands in another valley)."""
        return []

    def scale_outputs(self, v: Mapping[str, np.ndarray], y: np.ndarray, bias: np.ndarray) -> np.ndarray:
        """Outputs y (B, N, 6) as the instrument reports them (kind "output")."""
        return y

    def model_times(self, v: Mapping[str, np.ndarray], tg: np.ndarray, ta: np.ndarray,
                    t0: float) -> tuple[np.ndarray, np.ndarray]:
        """The (gyro, accelerometer) model times (B, N) [s] of samples whose times so far are tg, ta
        (B, N); t0 the first sample's time [s] (kind "timing")."""
        raise NotImplementedError


def scale_channels(v: Mapping[str, np.ndarray], y: np.ndarray, bias: np.ndarray, channels: Sequence[str],
                   first: int) -> np.ndarray:
    """y (B, N, 6) with channels first.. scaled by (1 + k_<channel>) about their biases: a sensor
    whose scale is off measures (1 + k) times the true signal, plus its bias."""
    for j, c in enumerate(channels, start=first):
        k = v[f"k_{c}"][:, None]
        y[..., j] = (1 + k) * (y[..., j] - bias[:, None, j]) + bias[:, None, j]
    return y


EXTENSIONS: dict[str, type[Extension]] = {}
"""Every registered extension by name (filled by station.model.hypotheses)."""


def register(cls: type[Extension]) -> type[Extension]:
    """Class decorator: register an extension under its name."""
    if cls.kind not in KINDS:
        raise ValueError(f"extension {cls.name}: kind must be one of {KINDS}, found {cls.kind!r}")
    EXTENSIONS[cls.name] = cls
    return cls


class ExtendedModel(LinearModel):
    """The linear model with extensions (in registry order); `name` is "linear+a+b"."""

    def __init__(self, extensions: Sequence[Extension]):
        order = list(EXTENSIONS)
        self.extensions = tuple(sorted(extensions, key=lambda e: order.index(e.name)))
        self.name = "+".join(("linear",) + tuple(e.name for e in self.extensions))
        self.description = "the linear model with " + ", ".join(e.name for e in self.extensions)
        kinds = {e.kind for e in self.extensions}
        self._general = bool(kinds & {"structure", "forcing", "output", "timing"})
        self._forcing = "forcing" in kinds
        self._timing = [e for e in self.extensions if e.kind == "timing"]
        self._output = [e for e in self.extensions if e.kind == "output"]

    # -- parameters ------------------------------------------------------------------------------
    def default_parameters(self, rig: Rig) -> ParameterSet:
        ps = {p.name: p for p in super().default_parameters(rig)}
        for ext in self.extensions:
            for p in ext.parameters(rig):
                ps[p.name] = p
        return ParameterSet(ps.values())

    def structure_names(self, v) -> tuple[str, ...]:
        return STRUCTURE + tuple(n for n in ("R_o", "arm_mass") if n in v)

    def dynamics_names(self, v) -> tuple[str, ...]:
        extra = ("R_o", "arm_mass", "kappa_nl", "mu_l", "dIx_B", "Ixy_B", "Ixz_B")
        return DYNAMICS + tuple(n for n in extra if n in v)

    # -- eq. (3) with the structure extensions ---------------------------------------------------
    def arm_geometry(self, v, b, rig: Rig):
        """R_o from the parameter R_o (pendulum-length) if present; the arms' dynamics from arm_mass
        (arm-dynamics) with the rig file's arm c.g. and inertia; for batch members b (an index array)."""
        if not ({"R_o", "arm_mass"} & set(v)):
            return super().arm_geometry(v, b, rig)
        R_o = v["R_o"][b] if "R_o" in v else rig.pendulum_length
        arms = arm_ratios(rig.mass, R_o, v["arm_mass"][b], rig.arm_cg, rig.arm_inertia) if "arm_mass" in v \
            else (0.0, 0.0)
        return R_o, arms

    # -- outputs -----------------------------------------------------------------------------------
    def _exact_parameters(self, v, rig: Rig, R_o) -> np.ndarray:
        """(B, 16) station.model.exact parameter vectors of the batch (complex)."""
        m = rig.mass
        nb = R_o.shape[0]
        one = np.ones(nb, dtype=np.complex128)
        Iy, Iz = v["Iy_B"], v["Iz_B"]
        Ix = Iz - Iy + (v["dIx_B"] if "dIx_B" in v else 0.0)
        if "arm_mass" in v:
            mk, mg = arm_ratios(m, R_o, v["arm_mass"], rig.arm_cg, rig.arm_inertia)
        else:
            mk = mg = 0.0 * one
        cols = [R_o, rig.half_separation * one, v["r"], v["e"], G0 * one, Ix / m, Iy / m, Iz / m,
                (v["Ixy_B"] if "Ixy_B" in v else 0.0 * one) / m, (v["Ixz_B"] if "Ixz_B" in v else 0.0 * one) / m,
                v["Iyz_B"] / m, mk * one, mg * one, v["x_M"], v["y_M"], v["z_M"]]
        return np.stack([np.broadcast_to(c, (nb,)) for c in cols], -1).astype(np.complex128)

    def outputs(self, values: Mapping[str, np.ndarray], t: np.ndarray, rig: Rig,
                grid: Grid | None = None) -> np.ndarray:
        if not self._general:
            return super().outputs(values, t, rig, grid)
        grid = grid or Grid.for_times(t)
        v = batch(values)
        nb = next(iter(v.values())).shape[0]
        sy, R_o, gx = self._setup(v, rig)
        if self._timing:
            span = float(t[-1] - t[0])
            grid = Grid(grid.t0, grid.h, grid.n_steps + int(np.ceil(0.1 * span / grid.h)) + 2)
        xs, ws, member = propagate(sy.F, sy.Gm, sy.jac, sy.dc, sy.x0, grid.h, grid.n_steps,
                                   structure=np.stack([v[n] for n in self.structure_names(v)], -1),
                                   dynamics=np.stack([v[n] for n in self.dynamics_names(v)], -1), gx=gx)
        bias = np.stack([v[f"bias_{k}"] for k in ("p", "q", "r", "ax", "ay", "az")], -1)
        if self._timing:
            tg = np.broadcast_to(t.astype(np.complex128), (nb, t.size)).copy()
            ta = tg.copy()
            for ext in self._timing:
                tg, ta = ext.model_times(v, tg, ta, grid.t0)
            xs, ws = xs[member], ws[member]
            xd = xs @ np.swapaxes(sy.F, 1, 2) + ws @ np.swapaxes(sy.Gm, 1, 2)   # eq. (5)
            members = np.arange(nb)
            yg = self._observe_any(v, sy, _hermite_members(grid, tg, xs, xd), None, members, rig, R_o, gx, bias)
            ya = self._observe_any(v, sy, _hermite_members(grid, ta, xs, xd), None, members, rig, R_o, gx, bias)
            y = np.concatenate([yg[..., :3], ya[..., 3:]], -1)
        else:
            node = grid.nodes(t)
            if node is not None and node.size and np.array_equal(node, np.arange(node[0], node[0] + node.size)):
                # consecutive nodes (uniform sampling at the grid step): views, not copies
                x, n_at = xs[:, node[0]:node[0] + node.size], ws[:, node[0]:node[0] + node.size]
            elif node is not None:
                x, n_at = xs[:, node], ws[:, node]   # the forces at the nodes are the propagation's
            else:
                xs, ws = xs[member], ws[member]
                xd = xs @ np.swapaxes(sy.F, 1, 2) + ws @ np.swapaxes(sy.Gm, 1, 2)
                x, n_at = grid.hermite(t, xs, xd, axis=1), None
                member = np.arange(member.size)
            y = self._observe_any(v, sy, np.ascontiguousarray(x), n_at, member, rig, R_o, gx, bias)
        for ext in self._output:
            y = ext.scale_outputs(v, y, bias)
        return y

    def _setup(self, v, rig: Rig):
        """Eq. (5)'s system of batch v, the pendulum lengths R_o (B,) [m] and the extensions' force
        coefficients gx (B, G_LEN) (None without forcing extensions, R_o or arm_mass)."""
        nb = next(iter(v.values())).shape[0]
        sy = self.system(v, rig)
        R_o = np.broadcast_to(v["R_o"] if "R_o" in v else np.full(nb, rig.pendulum_length, complex), (nb,))
        gx = None
        if self._forcing or "R_o" in v or "arm_mass" in v:
            M, _, _ = self.matrices(v, rig)
            vo = dict(v, R_l=R_o)
            Mo, Ko, jac_o = self.matrices(vo, rig)
            Minv_o = np.linalg.inv(Mo)
            kappa = np.broadcast_to(v.get("kappa_nl", np.zeros(nb, complex)), (nb,))
            mu = np.broadcast_to(v.get("mu_l", np.zeros(nb, complex)), (nb,))
            fc = np.concatenate([np.stack([v[n] for n in DAMPING], -1), mu[:, None],
                                 np.full((nb, 1), TAU_EPS)], -1)
            gx = forcing.pack(R_o, mu, kappa, M, -Minv_o @ Ko, Minv_o, jac_o,
                              self._exact_parameters(v, rig, R_o), fc)
        return sy, R_o, gx

    def _streamable(self) -> bool:
        """Timing extensions need the whole trajectory for their model times: not in pieces."""
        return not self._timing

    def _observe_any(self, v, sy, xs, ns, member, rig, R_o, gx, bias):
        """Eq. (6), with the extensions' forces and exact remainder if gx; ns: the forces at xs if known."""
        if gx is None:
            return self._observe(v, sy, xs, member, rig)
        c = np.ascontiguousarray
        cc = np.complex128
        pos = np.stack([v["x_M"], v["y_M"], v["z_M"]], -1)
        ns = np.zeros((0, 0, 4), dtype=cc) if ns is None else c(ns, dtype=cc)
        member = np.asarray(member)
        order, starts = forcing.member_groups(member)
        y = np.empty((member.shape[0], xs.shape[1], 6), dtype=cc)
        return _run(forcing.observe_general, c(xs, dtype=cc), ns, member, c(sy.A, dtype=cc), c(sy.Minv, dtype=cc),
                    c(sy.jac, dtype=cc), c(sy.dc, dtype=cc), c(pos, dtype=cc), c(v["R_l"], dtype=cc),
                    c(self.dcm(v, rig), dtype=cc), c(bias, dtype=cc), c(R_o, dtype=cc), G0, c(gx, dtype=cc),
                    order, starts, y, 0, forcing.observe_tasks(starts))

    def start_model(self) -> LinearModel:
        return LinearModel()

    def _tangent_ready(self, values, free, t, grid: Grid) -> bool:
        """Whether `sensitivities` takes the trajectory's tangent (station.model.forcing_tangent):
        the model has the extensions' forces, no timing extension, samples on the grid's nodes, and
        the tangent of the whole record within the linear model's WHOLE_BYTES."""
        forces = self._forcing or "R_o" in values or "arm_mass" in values
        return (self._general and forces and not self._timing and self._tangent_path(len(free), t.size)
                and grid.nodes(t) is not None)

    def _tangent_sensitivities(self, values, free, t, rig, grid: Grid):
        """y0 (N, 6) and S (len(free), N, 6) in real arithmetic: the trajectory and its tangent along
        the parameters that shape it (forcing_tangent.trajectory_tangent), then the outputs and their
        tangent along every free parameter (forcing_tangent.observe_general_tangent). The member's
        own quantities' derivatives (eq. (3)'s A and M^-1, the IMU's orientation, the coefficient
        vector g, ...) by complex step through `_setup` (exact, and no trajectory in it).

        With samples on consecutive nodes and more than one kernel thread (not in a joint fit's
        swing thread), the outputs of the nodes propagated so far are computed in a kernel thread
        while the propagation goes on (`_pipelined`); else after it, their samples divided among
        the kernel threads (forcing_tangent.observe_tangent). The numbers are the same either way,
        bit for bit."""
        free = list(free)
        dyn = set(self.dynamics_names(values))
        prop = [n for n in free if n in dyn and n not in INITIAL_STATE] + [n for n in free if n in INITIAL_STATE]
        v, h = complex_step_batch(values, free)
        sy, R_o, gx = self._setup(v, rig)
        cols = [free.index(k) for k in prop]
        setup = (sy, gx, np.array([0] + [1 + c for c in cols]), h[cols])
        n = len(free)
        c = np.ascontiguousarray

        def nominal(a):
            return c(np.real(a[0]))

        def tangent(a):   # the column axis last
            return c(np.moveaxis(np.imag(a[1:]) / h.reshape((-1,) + (1,) * (a.ndim - 1)), 0, -1))

        pos = np.stack([v["x_M"], v["y_M"], v["z_M"]], -1)
        bias = np.stack([v[f"bias_{k}"] for k in ("p", "q", "r", "ax", "ay", "az")], -1)
        R_l = np.broadcast_to(v["R_l"], (n + 1,))
        c_mb = self.dcm(v, rig)
        member_args = (nominal(sy.A), tangent(sy.A), nominal(sy.Minv), tangent(sy.Minv), nominal(pos), tangent(pos),
                       float(R_l[0].real), tangent(R_l), nominal(c_mb), tangent(c_mb), nominal(bias), tangent(bias),
                       float(R_o[0].real), tangent(R_o), G0, nominal(gx), tangent(gx))
        y = np.empty((t.size, 6))
        Ty = np.empty((6, n, t.size))
        Txs = np.zeros((t.size, 8, n))
        Tws = np.zeros((t.size, 4, n))
        node, consecutive = grid_nodes(grid, t)
        if consecutive and not _aot.in_swing_thread() and _aot.kernel_threads() > 1:
            self._pipelined(values, prop, rig, grid, setup, int(node[0]), cols, member_args, Txs, Tws, y, Ty)
        else:
            xs, ws, dxs, dws = forcing_tangent.trajectory_tangent(self, values, prop, rig, grid, setup=setup)
            if consecutive:
                sl = slice(int(node[0]), int(node[0]) + node.size)
                xs, ws, dxs, dws = xs[sl], ws[sl], dxs[sl], dws[sl]
            else:
                xs, ws, dxs, dws = xs[node], ws[node], dxs[node], dws[node]
            Txs[:, :, cols] = dxs
            Tws[:, :, cols] = dws
            del dxs, dws
            forcing_tangent.observe_tangent(c(xs), c(ws), Txs, Tws, member_args, y, Ty)
        S = np.moveaxis(Ty, 0, 2)   # (n, N, 6), a view of the channel-first array (as the linear tangent's)
        if self._output:
            # the output extensions' maps (complex-step safe) on y + i h S, member by member
            yc = np.empty((n + 1, t.size, 6), dtype=np.complex128)
            yc[:] = y
            yc[1:] += 1j * h[:, None, None] * S
            for ext in self._output:
                yc = ext.scale_outputs(v, yc, bias)
            return np.real(yc[0]).copy(), np.imag(yc[1:]) / h[:, None, None]
        return y, S

    def _pipelined(self, values, prop, rig, grid, setup, n0, cols, member_args, Txs, Tws, y, Ty):
        """The trajectory's tangent (one part, forcing_tangent.trajectory_tangent) with the outputs
        of each range of nodes as it ends, in a kernel thread while this one propagates the next
        (the propagation ~11 ms a pass of the 30 s Beaver swing, the outputs ~8 ms of CPU: beside
        each other rather than after). The last range's outputs in two halves, one here. The
        samples are the nodes n0, n0 + 1, ...: y (N, 6), Ty (6, n, N), Txs (N, 8, n), Tws (N, 4, n)
        filled, the columns `cols` of Txs, Tws the trajectory's."""
        N = y.shape[0]
        mode = _aot.current_mode()
        pool = _aot.kernel_pool(1)
        pending = []

        def observe(a, b, xs, ws, dx, dw):   # the samples a..b-1
            with _aot.in_mode(mode):
                Txs[a:b][:, :, cols] = dx[n0 + a:n0 + b]
                Tws[a:b][:, :, cols] = dw[n0 + a:n0 + b]
                _run(forcing_tangent.observe_general_tangent, xs[n0:n0 + N], ws[n0:n0 + N], Txs, Tws,
                     *member_args, y, Ty, a, b)

        def on_nodes(a, b, xs, ws, dx, dw):
            a, b = max(a - n0, 0), min(b - n0, N)
            if b <= a:
                return
            if b < N:
                pending.append(pool.submit(observe, a, b, xs, ws, dx, dw))
                return
            half = (a + b) // 2   # the last range: the propagation is done, both threads observe
            pending.append(pool.submit(observe, a, half, xs, ws, dx, dw))
            observe(half, b, xs, ws, dx, dw)

        try:
            forcing_tangent.trajectory_tangent(self, values, prop, rig, grid, setup=setup, on_nodes=on_nodes)
        finally:
            # every range ended before anything leaves, an error of one of them included: no
            # kernel thread may go on writing into arrays the caller lets go
            concurrent.futures.wait(pending)
        for f in pending:
            f.result()   # the first range's error, as itself

    def sensitivities(self, values, free, t, rig, grid=None):
        """Outputs y0 (N, 6) and S (len(free), N, 6), S[k] = dy0 / d free[k]: by the trajectory's
        tangent where `_tangent_ready`, else the contract's complex step (station.model.contract), a
        group of members at a time (STEP_BYTES), S[k] = Im y(p + i h_k e_k) / h_k."""
        if not self._general:
            return super().sensitivities(values, free, t, rig, grid)
        grid = grid or Grid.for_times(t)
        if self._tangent_ready(values, free, t, grid):
            return self._tangent_sensitivities(values, free, t, rig, grid)
        return self._complex_step_sensitivities(values, free, t, rig, grid)

    def _complex_step_sensitivities(self, values, free, t, rig, grid: Grid):
        """`sensitivities` by the contract's complex step, a group of members at a time (STEP_BYTES)."""
        v, h = complex_step_batch(values, list(free))
        S = np.empty((len(free), t.size, 6))
        y0 = None
        group = max(1, int(STEP_BYTES // (MEMBER_BYTES * max(t.size, grid.n_steps + 1))))
        for a in range(0, 1 + len(free), group):
            y = self.outputs({k: x[a:a + group] for k, x in v.items()}, t, rig, grid)
            for i in range(y.shape[0]):
                if a + i == 0:
                    y0 = np.real(y[0]).copy()
                else:
                    S[a + i - 1] = np.imag(y[i]) / h[a + i - 1]
            del y
        return y0, S

    def concurrent_sensitivities(self, n_free: int, n_samples: int) -> bool:
        """With extensions beyond statuses: where the ahead-of-time twins release the GIL, a swing
        thread runs each of the model's kernels serially by its twin (station._aot.run; a parallel
        kernel that falls to the JIT there runs one at a time), so that swings overlap."""
        if not self._general:
            return super().concurrent_sensitivities(n_free, n_samples)
        return _aot.releases_gil()

    def sensitivity_blocks(self, values, free, t, rig, grid=None, block=None):
        """`sensitivities` a block of samples at a time: by the trajectory's tangent at once where
        `_tangent_ready` (a 30 s swing's by far), else the contract's complex step a block at a time
        (LinearModel.output_blocks), STEP_BYTES of temporaries per block, so that no array spans a
        long record; a variant with status-only extensions as the linear model."""
        if not self._general:
            yield from super().sensitivity_blocks(values, free, t, rig, grid, block)
            return
        grid = grid or Grid.for_times(t)
        if self._tangent_ready(values, free, t, grid):
            yield from Variant.sensitivity_blocks(self, values, free, t, rig, grid, block)
            return
        yield from self._complex_step_blocks(values, free, t, rig, grid or Grid.for_times(t), block, STEP_BYTES)

    def trajectory(self, values, rig):
        if self._general:
            raise StationError(f"model {self.name}: simulate it with station.simulation.exact (effects), "
                               "not by its estimator equations")
        return super().trajectory(values, rig)


def _hermite_members(grid: Grid, tm: np.ndarray, xs: np.ndarray, xd: np.ndarray) -> np.ndarray:
    """States (B, N, 8) at member-wise (complex) times tm (B, N) [s] by the cubic Hermite step of
    station.model.propagate.Grid, extrapolating up to a step beyond the grid's ends."""
    u = (tm - grid.t0) / grid.h
    idx = np.clip(np.floor(u.real).astype(int), 0, max(grid.n_steps - 1, 0))
    s = (u - idx)[..., None]
    h00 = 2 * s ** 3 - 3 * s ** 2 + 1
    h10 = s ** 3 - 2 * s ** 2 + s
    h01 = -2 * s ** 3 + 3 * s ** 2
    h11 = s ** 3 - s ** 2
    b = np.arange(tm.shape[0])[:, None]
    nxt = np.minimum(idx + 1, grid.n_steps)
    return np.ascontiguousarray(h00 * xs[b, idx] + h10 * grid.h * xd[b, idx]
                                + h01 * xs[b, nxt] + h11 * grid.h * xd[b, nxt])
