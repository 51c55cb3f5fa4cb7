"""Exact sensitivities of the linear model by its tangent-linear model, in real arithmetic.

The output-error estimator needs S_k = dy/dp_k for every free parameter. Complex-step through the
whole model (station.model.contract) propagates 1 + n complex trajectories; here the nominal real
trajectory is propagated once together with its tangent matrix dX (8 x C), one column per parameter
that shapes the trajectory, by differentiating the ETD3 recursion of station.model.propagate
(`_propagate3`) exactly:

    x_{n+1}  = Phi x_n + Gam1 w_n + Gam2 a_n + Gam3 b_n
    dx_{n+1} = Phi dx_n + Gam1 dw_n + Gam2 da_n + Gam3 db_n
               + dPhi x_n + dGam1 w_n + dGam2 a_n + dGam3 b_n           (structure columns)
    a_n = (w_{n+1} - w_{n-1})/2,  b_n = w_{n+1} - 2 w_n + w_{n-1}  (ETD2 start: a_0 = w_1 - w_0, b_0 = 0)

with the predictor's and the corrector's w_{n+1} differentiated alike, and the damping law, eq. (4),

    f = -(d v|v| + c v),   df = -(2 d |v| + c) dv - v|v| dd - v dc,   dv = jac dq' + djac q'

(v|v| = v v sign(v) is continuously differentiable, so the derivative is exact at v = 0 too).
dPhi, dGam_k, dA, dM^-1 and djac of the few structure parameters (r, e, Iy_B, Iz_B, Iyz_B, R_l) come
from complex step through station.model.linear.LinearModel.system and propagate.discretise3 on
one member per parameter (Im(.)/h, exact); the initial state enters as unit columns of dX_0. The
output equation (6) is differentiated analytically, including the parameters that only shape it
(IMU orientation correction rho_M by complex step through equations.imu_dcm, position, biases).
Samples off the grid are reached by the cubic Hermite interpolation of `LinearModel.outputs`,
differentiated too: x' = F x + Gm w has the tangent dF x + F dx + dGm w + Gm dw.
"""
from __future__ import annotations

import weakref

import numba
import numpy as np

from .._aot import run as _run
from ..constants import G0
from ..errors import StationError
from .equations import (DAMPING, INITIAL_STATE, OUTPUT_BIAS, OUTPUT_POSITION, OUTPUT_ROTATION,
                        STRUCTURE, TANGENT_MATH, damping_tangent, observe_tangent)
from .contract import batch, complex_step_batch
from .propagate import _etd3_close, discretise3


@numba.njit(cache=True, fastmath=TANGENT_MATH)
def _forcing_add(out, dmat, v, row0):
    """out[:, c] += dmat[c, row0:row0 + n] @ v for the structure columns c < dmat.shape[0]."""
    for c in range(dmat.shape[0]):
        for i in range(out.shape[0]):
            acc = 0.0
            for j in range(dmat.shape[2]):
                acc += dmat[c, row0 + i, j] * v[j]
            out[i, c] += acc


@numba.njit(cache=True, fastmath=TANGENT_MATH)
def _mm_844(out, a, x, b, y, e, z):
    """out (8, C) = a (8, 8) @ x (8, C) + b (8, 4) @ y (4, C) + e (8, 4) @ z (4, C), the ETD3 step's
    Phi dx_n + B0 dw_n + Bm dw_{n-1}: each row's 16 coefficients held, one loop along the columns
    (vectorised; the three products as separate accumulations ran 16 short loops a row: the tangent
    kernel of a 30 s swing took 1.03 ms with them, 0.93 ms with this, on this project's machine)."""
    nc = out.shape[1]
    for i in range(8):
        a0, a1, a2, a3 = a[i, 0], a[i, 1], a[i, 2], a[i, 3]
        a4, a5, a6, a7 = a[i, 4], a[i, 5], a[i, 6], a[i, 7]
        b0, b1, b2, b3 = b[i, 0], b[i, 1], b[i, 2], b[i, 3]
        e0, e1, e2, e3 = e[i, 0], e[i, 1], e[i, 2], e[i, 3]
        for c in range(nc):
            out[i, c] = (((a0 * x[0, c] + a1 * x[1, c]) + (a2 * x[2, c] + a3 * x[3, c]))
                         + ((a4 * x[4, c] + a5 * x[5, c]) + (a6 * x[6, c] + a7 * x[7, c]))
                         + ((b0 * y[0, c] + b1 * y[1, c]) + (b2 * y[2, c] + b3 * y[3, c]))
                         + ((e0 * z[0, c] + e1 * z[1, c]) + (e2 * z[2, c] + e3 * z[3, c])))


@numba.njit(cache=True, fastmath=TANGENT_MATH)
def _mm_4(out, base, row0, b, y):
    """out (n, C) = base[row0:row0 + n] + b[row0:row0 + n] @ y (4, C), b (., 4): the w_{n+1} term."""
    nc = out.shape[1]
    for i in range(out.shape[0]):
        r = row0 + i
        b0, b1, b2, b3 = b[r, 0], b[r, 1], b[r, 2], b[r, 3]
        for c in range(nc):
            out[i, c] = base[r, c] + ((b0 * y[0, c] + b1 * y[1, c]) + (b2 * y[2, c] + b3 * y[3, c]))


@numba.njit(cache=True, inline="always")
def etd3_tangent_start(phi, gam1, x, w, wm, dx, dw, dwm, b0, bm, dphi, db0, dbm, base, dbase, wp, dwp):
    """The ETD3 step's part before the w_{n+1} term, nominal and tangent (`propagate_tangent` and
    forcing_tangent.propagate_general_tangent): base = Phi x_n + Gam1 w_n in
    propagate._propagate3's order (strict arithmetic: the nominal of the complex-step path bit for
    bit); dbase = Phi dx_n + B0 dw_n + Bm dw_{n-1} + dPhi x_n + dB0 w_n + dBm w_{n-1} (b0, bm,
    db0, dbm of the step's kind: ETD2 start or ETD3); the predictor's w_{n+1} ~ 2 w_n - w_{n-1}
    and its tangent in wp, dwp."""
    for i in range(8):
        acc = 0.0
        for j in range(8):
            acc += phi[i, j] * x[j]
        for k in range(4):
            acc += gam1[i, k] * w[k]
        base[i] = acc
    _mm_844(dbase, phi, dx, b0, dw, bm, dwm)   # bm of the ETD2 start is 0
    _forcing_add(dbase, dphi, x, 0)
    _forcing_add(dbase, db0, w, 0)
    _forcing_add(dbase, dbm, wm, 0)
    for k in range(4):
        wp[k] = 2.0 * w[k] - wm[k]
        for c in range(dwp.shape[1]):
            dwp[k, c] = 2.0 * dw[k, c] - dwm[k, c]


@numba.njit(cache=True, inline="always")
def etd3_tangent_close(out, dbase, row0, bp, dbp_, dwp, wp):
    """out (n, C) = dbase[row0:row0 + n] + Bp dw_{n+1} + dBp w_{n+1}: the w_{n+1} term of the
    ETD3 step's tangent (the predictor's rows, or the corrector's)."""
    _mm_4(out, dbase, row0, bp, dwp)
    _forcing_add(out, dbp_, wp, row0)


@numba.njit(cache=True, nogil=True)
def etd3_weights(gam1, gam2, gam3, dgam1, dgam2, dgam3):
    """The ETD3 recursion's weights of w_n, w_{n-1}, w_{n+1}, [ETD2 start, ETD3] (2, 8, 4) each,

        B0 = Gam1 - 2 Gam3,  Bm = Gam3 - Gam2/2,  Bp = Gam2/2 + Gam3   (ETD2: Gam1 - Gam2, 0, Gam2),

    and their derivatives (2, S, 8, 4) along the S structure columns of dgam1..3 (S, 8, 4)."""
    ns = dgam1.shape[0]
    b0 = np.empty((2, 8, 4))  # [ETD2 start, ETD3]
    bm = np.empty((2, 8, 4))
    bp = np.empty((2, 8, 4))
    db0 = np.empty((2, ns, 8, 4))
    dbm = np.empty((2, ns, 8, 4))
    dbp_ = np.empty((2, ns, 8, 4))
    for i in range(8):
        for k in range(4):
            b0[0, i, k] = gam1[i, k] - gam2[i, k]
            bm[0, i, k] = 0.0
            bp[0, i, k] = gam2[i, k]
            b0[1, i, k] = gam1[i, k] - 2.0 * gam3[i, k]
            bm[1, i, k] = gam3[i, k] - 0.5 * gam2[i, k]
            bp[1, i, k] = 0.5 * gam2[i, k] + gam3[i, k]
            for c in range(ns):
                db0[0, c, i, k] = dgam1[c, i, k] - dgam2[c, i, k]
                dbm[0, c, i, k] = 0.0
                dbp_[0, c, i, k] = dgam2[c, i, k]
                db0[1, c, i, k] = dgam1[c, i, k] - 2.0 * dgam3[c, i, k]
                dbm[1, c, i, k] = dgam3[c, i, k] - 0.5 * dgam2[c, i, k]
                dbp_[1, c, i, k] = 0.5 * dgam2[c, i, k] + dgam3[c, i, k]
    return b0, bm, bp, db0, dbm, dbp_


@numba.njit(cache=True, nogil=True)
def propagate_tangent(phi, gam1, gam2, gam3, jac, dc, x0, dphi, dgam1, dgam2, dgam3, djac, ddc, dx0,
                      n_steps, xs, ws, dxs, dws):
    """The ETD3 recursion of `propagate._propagate3` in real arithmetic, with its tangent.

    phi (8,8), gam1..3 (8,4), jac (2,4), dc (8,), x0 (8,): the nominal system;
    dphi (S,8,8), dgam1..3 (S,8,4), djac (S,2,4): their derivatives along the S structure columns,
    which come first among the C columns; ddc (8,C): derivatives of dc; dx0 (8,C): of x0.
    Fills xs (n+1,8), ws (n+1,4) and their tangents dxs (n+1,8,C), dws (n+1,4,C).

    The tangent gathers the ETD3 weights by w_n, w_{n-1}, w_{n+1}:
        dx_{n+1} = Phi dx_n + B0 dw_n + Bm dw_{n-1} + Bp dw_{n+1} + (dPhi x_n + dB0 w_n + ...)
        B0 = Gam1 - 2 Gam3, Bm = Gam3 - Gam2/2, Bp = Gam2/2 + Gam3  (ETD2 start: Gam1 - Gam2, 0, Gam2)
    and the predictor needs only the rate rows 4..7 (the damping reads only q').
    """
    nc = dx0.shape[1]
    x = np.empty(8)
    xp = np.empty(8)
    base = np.empty(8)
    w = np.empty(4)
    wm = np.empty(4)
    wp = np.empty(4)
    dxp = np.zeros((8, nc))
    dbase = np.empty((8, nc))
    dbp = np.empty((4, nc))
    dwp = np.empty((4, nc))
    dvx = np.empty(nc)
    dvy = np.empty(nc)
    b0, bm, bp, db0, dbm, dbp_ = etd3_weights(gam1, gam2, gam3, dgam1, dgam2, dgam3)
    for i in range(8):
        x[i] = x0[i]
        for c in range(nc):
            dxs[0, i, c] = dx0[i, c]
    for n in range(n_steps + 1):
        dx = dxs[n]
        dw = dws[n]
        damping_tangent(x, dx, jac, dc, djac, ddc, w, dw, dvx, dvy)
        for i in range(8):
            xs[n, i] = x[i]
        for k in range(4):
            ws[n, k] = w[k]
        if n == n_steps:
            break
        first = n == 0
        s = 0 if first else 1
        if first:
            for k in range(4):
                wm[k] = w[k]  # ETD2 start
        dwm = dws[n - 1] if n > 0 else dw
        # nominal and tangent but the w_{n+1} term; the predictor's w_{n+1}
        etd3_tangent_start(phi, gam1, x, w, wm, dx, dw, dwm, b0[s], bm[s], dphi, db0[s], dbm[s],
                           base, dbase, wp, dwp)
        _etd3_close(base, gam2, gam3, wm, w, wp, first, xp)
        etd3_tangent_close(dbp, dbase, 4, bp[s], dbp_[s], dwp, wp)
        dxp[4:, :] = dbp
        damping_tangent(xp, dxp, jac, dc, djac, ddc, wp, dwp, dvx, dvy)
        # corrector
        _etd3_close(base, gam2, gam3, wm, w, wp, first, x)
        dxn = dxs[n + 1]
        etd3_tangent_close(dxn, dbase, 0, bp[s], dbp_[s], dwp, wp)
        for k in range(4):
            wm[k] = w[k]
    return xs, ws, dxs, dws


_NODE_MEMO: dict[int, tuple] = {}


def _nodes(grid, t: np.ndarray) -> tuple[np.ndarray | None, bool]:
    """grid.nodes(t) and whether they are consecutive (uniform sampling at the grid step), kept for
    the sample times' array while it lives (an estimator evaluates one swing's times every pass; the
    array, its size and end points must be the same object and values)."""
    key = id(t)
    ends = (t.size, float(t[0]), float(t[-1])) if t.size else (0, 0.0, 0.0)
    hit = _NODE_MEMO.get(key)
    if hit is not None and hit[0]() is t and hit[1] == grid and hit[2] == ends:
        return hit[3], hit[4]
    node = grid.nodes(t)
    consecutive = bool(node is not None and node.size
                       and np.array_equal(node, np.arange(node[0], node[0] + node.size)))
    try:   # the entry leaves with its array
        ref = weakref.ref(t, lambda _, key=key: _NODE_MEMO.pop(key, None))
    except TypeError:
        return node, consecutive
    if len(_NODE_MEMO) >= 64:
        _NODE_MEMO.clear()
    _NODE_MEMO[key] = (ref, grid, ends, node, consecutive)
    return node, consecutive


def tangent_sensitivities(model, values: dict[str, float], free: list[str], t: np.ndarray, rig, grid
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Outputs y0 (N,6) and exact sensitivities S (len(free), N, 6) of the linear model, eq. (6),
    at sample times t (N,) [s] on `grid` (station.model.propagate.Grid); S[k] = dy/d free[k].

    model : a station.model.linear.LinearModel (its system and dcm)
    values : every parameter's value (SI, rad)
    """
    known = set(STRUCTURE + DAMPING + INITIAL_STATE + OUTPUT_POSITION + OUTPUT_ROTATION + OUTPUT_BIAS)
    unknown = [n for n in free if n not in known]
    if unknown:
        raise StationError(f"no tangent sensitivities for parameter(s) {unknown} of model {model.name!r}")
    struct = [n for n in STRUCTURE if n in free]
    damp = [n for n in DAMPING if n in free]
    init = [n for n in INITIAL_STATE if n in free]
    prop = struct + damp + init
    cols = prop + [n for n in free if n not in prop]
    ns, npc, nt = len(struct), len(prop), len(cols)

    # nominal system and the structure derivatives, by complex step on 1 + ns members
    v, hs = complex_step_batch(values, struct)
    sy = model.system(batch(v), rig)
    disc = discretise3(sy.F, sy.Gm, grid.h)

    def nominal(a):
        return np.ascontiguousarray(a[0].real)

    def tangent(a):
        return np.ascontiguousarray(a[1:].imag / hs.reshape((-1,) + (1,) * (a.ndim - 1)))

    phi, gam1, gam2, gam3 = (nominal(a) for a in disc)
    dphi, dgam1, dgam2, dgam3 = (tangent(a) for a in disc)
    F, Gm, A, Minv, jac, dc, x0 = (nominal(a) for a in (sy.F, sy.Gm, sy.A, sy.Minv, sy.jac, sy.dc, sy.x0))
    dF, dGm, dA, dMinv, djac = (tangent(a) for a in (sy.F, sy.Gm, sy.A, sy.Minv, sy.jac))
    ddc = np.zeros((8, npc))
    dx0 = np.zeros((8, npc))
    for c, n in enumerate(prop):
        if n in DAMPING:
            ddc[DAMPING.index(n), c] = 1.0
        elif n in INITIAL_STATE:
            dx0[INITIAL_STATE.index(n), c] = 1.0

    n1 = grid.n_steps + 1
    xs, ws = np.empty((n1, 8)), np.empty((n1, 4))
    dxs, dws = np.empty((n1, 8, npc)), np.empty((n1, 4, npc))
    _run(propagate_tangent, phi, gam1, gam2, gam3, jac, dc, x0, dphi, dgam1, dgam2, dgam3, djac, ddc, dx0,
         int(grid.n_steps), xs, ws, dxs, dws)

    node, consecutive = _nodes(grid, t)
    if consecutive:
        # consecutive nodes (uniform sampling at the grid step): views of the tangent, not copies
        x, dx = xs[node[0]:node[0] + node.size], dxs[node[0]:node[0] + node.size]
        del dws
    elif node is not None:
        x, dx = xs[node], dxs[node]
    else:
        # off the grid: the Hermite step of LinearModel.outputs, with the tangent of eq. (5)
        # x' = F x + Gm w, which is dF x + F dx + dGm w + Gm dw
        xd = xs @ F.T + ws @ Gm.T
        dxd = F @ dxs + Gm @ dws
        if ns:
            dxd[:, :, :ns] += np.einsum("cij,nj->nic", dF, xs) + np.einsum("cij,nj->nic", dGm, ws)
        x, dx = grid.hermite(t, xs, xd), grid.hermite(t, dxs, dxd)

    # output-equation columns
    dpos = np.zeros((3, nt))
    dR_l = np.zeros(nt)
    dbias = np.zeros((6, nt))
    dc_mb = np.zeros((nt, 3, 3))
    rot = [n for n in OUTPUT_ROTATION if n in free]
    vr, hr = complex_step_batch({n: values[n] for n in OUTPUT_ROTATION}, rot)
    cmb = model.dcm(vr, rig)
    for c, n in enumerate(cols):
        if n in OUTPUT_POSITION:
            dpos[OUTPUT_POSITION.index(n), c] = 1.0
        elif n in OUTPUT_BIAS:
            dbias[OUTPUT_BIAS.index(n), c] = 1.0
        elif n in rot:
            k = rot.index(n)
            dc_mb[c] = cmb[k + 1].imag / hr[k]
        elif n == "R_l":
            dR_l[c] = 1.0
    pos = np.array([values[n] for n in OUTPUT_POSITION], dtype=float)
    bias = np.array([values[n] for n in OUTPUT_BIAS], dtype=float)
    y, dy = _run(observe_tangent, np.ascontiguousarray(x), np.ascontiguousarray(dx), A, Minv, jac, dc,
                 dA, dMinv, djac, ddc, pos, float(values["R_l"]), nominal(cmb), bias,
                 float(rig.pendulum_length), G0, dpos, dR_l, dc_mb, dbias,
                 np.array([free.index(n) for n in cols], dtype=np.intp))
    # S (len(free), N, 6) as a view of the channel-first array: Problem.moments' per-channel
    # S_j (n, N) are then contiguous without a copy
    return y, np.moveaxis(dy, 0, 2)


def output_matrix(A, Minv, pos, R_l, c_mb, bias, R_o, g):
    """Eq. (6) of the linear model as one matrix: y = C z (6,) for z = [x; w; 1] (13,), the state
    x (8,), the damping force w (4,) and 1 (gravity and the biases), with, as
    `equations.observe_sample` has them,

        q'' = A q + M^-1 w,   omega_B = (0, theta', psi'),
        f_B = (R_o q''_1 + z_M q''_4 - y_M q''_3 + g theta,  -R_l q''_2 + x_M q''_3,  -x_M q''_4 - g),
        y = [C_MB omega_B; C_MB f_B] + bias.

    Returns C (6, 13)."""
    xm, ym, zm = pos
    Q = np.zeros((4, 13))
    Q[:, :4] = A
    Q[:, 8:12] = Minv
    Ob = np.zeros((3, 13))
    Ob[1, 7] = Ob[2, 6] = 1.0
    Fb = np.empty((3, 13))
    Fb[0] = R_o * Q[0] + zm * Q[3] - ym * Q[2]
    Fb[0, 3] += g
    Fb[1] = -R_l * Q[1] + xm * Q[2]
    Fb[2] = -xm * Q[3]
    Fb[2, 12] -= g
    C = np.empty((6, 13))
    C[:3] = c_mb @ Ob
    C[3:] = c_mb @ Fb
    C[:, 12] += bias
    return C


def free_response(model, values: dict[str, float], t: np.ndarray, rig, grid) -> tuple[np.ndarray, np.ndarray] | None:
    """Outputs y0 (N, 6) and the initial state's sensitivities S (8, N, 6) (S[i] = dy/dx0_i) of the
    linear model with zero damping and zero initial state, the start values' least squares
    (station.estimation.start.initial_state_lsq); None unless the samples are consecutive grid nodes.

    Without damping the force w is 0 and so is its tangent: the ETD3 recursion is x_{n+1} = Phi x_n,
    the state is 0 and its tangent Phi^n, and eq. (6) (`output_matrix`, y = C [x; w; 1]) gives
    y0 = C[:, 12] and S = C[:, :8] Phi^n by doubling (ten products for 600 nodes instead of the
    propagation of 8 columns); the same numbers as the tangent kernel's to rounding
    (tests/test_tangent.py). values : every parameter (the damping and initial state are not read)."""
    node, consecutive = _nodes(grid, t)
    if not consecutive:
        return None
    v = batch(values)
    sy = model.system(v, rig)
    phi = np.ascontiguousarray(discretise3(sy.F, sy.Gm, grid.h)[0][0].real)
    cmb = model.dcm({n: v[n] for n in OUTPUT_ROTATION}, rig)[0].real
    pos = np.array([values[n] for n in OUTPUT_POSITION], dtype=float)
    bias = np.array([values[n] for n in OUTPUT_BIAS], dtype=float)
    C = output_matrix(sy.A[0].real, sy.Minv[0].real, pos, float(values["R_l"]), cmb, bias,
                      float(rig.pendulum_length), G0)
    n_hi = int(node[-1]) + 1
    R = np.empty((n_hi, 6, 8))   # C[:, :8] Phi^n
    R[0] = C[:, :8]
    power, k = phi, 1            # Phi^k
    while k < n_hi:
        m = min(k, n_hi - k)
        R[k:k + m] = (R[:m].reshape(6 * m, 8) @ power).reshape(m, 6, 8)   # C Phi^(j + k), j < m
        k += m
        power = power @ power
    S = np.ascontiguousarray(np.transpose(R[node[0]:], (2, 0, 1)))
    y0 = np.repeat(C[None, :, 12], node.size, axis=0)
    return y0, S

