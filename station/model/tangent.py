"""Exact sensitivities of the linear model by its tangent-linear model, in real arithmetic.

The output-error estimator needs S_k = dy/dp_k for every free parameter. Complex-step through the
whole model (station.estimate) propagates 1 + n complex trajectories; here the nominal real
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
from complex step through station.model.variants.LinearModel.system and propagate.discretise3 on
one member per parameter (Im(.)/h, exact); the initial state enters as unit columns of dX_0. The
output equation (6) is differentiated analytically, including the parameters that only shape it
(IMU orientation correction rho_M by complex step through frames.small_rotation, position, biases).
Samples off the grid are reached by the cubic Hermite interpolation of `LinearModel.outputs`,
differentiated too: x' = F x + Gm w has the tangent dF x + F dx + dGm w + Gm dw.
"""
from __future__ import annotations

import numba
import numpy as np

from .propagate import _etd3_close, discretise3

CS_STEP = 1e-30  # complex step of the structure derivatives, times max(1, |p|)


@numba.njit(cache=True)
def _damping_tangent(x, dx, jac, dc, djac, ddc, w, dw, dvx, dvy):
    """Damping force w (4,) of `propagate._damping` for the real state x (8,), and its tangent
    dw (4, C) for state tangents dx (8, C) (only rows 4..7, the rates, are read).

    Columns c < djac.shape[0] are structure columns and also carry djac[c] (2, 4); every column c
    carries ddc[:, c] (8,), the derivative of the damping coefficients dc. dvx, dvy (C,): scratch.
    """
    vx = 0.0
    vy = 0.0
    for k in range(4):
        vx += jac[0, k] * x[4 + k]
        vy += jac[1, k] * x[4 + k]
    sx = 1.0 if vx >= 0 else -1.0
    sy = 1.0 if vy >= 0 else -1.0
    pr = x[6]
    qr = x[7]
    sp = 1.0 if pr >= 0 else -1.0
    sq = 1.0 if qr >= 0 else -1.0
    ax = vx * vx * sx
    ay = vy * vy * sy
    an = pr * pr * sp
    am = qr * qr * sq
    fx = -(dc[0] * ax + dc[4] * vx)
    fy = -(dc[1] * ay + dc[5] * vy)
    fn = -(dc[2] * an + dc[6] * pr)
    fm = -(dc[3] * am + dc[7] * qr)
    for k in range(4):
        w[k] = jac[0, k] * fx + jac[1, k] * fy
    w[2] += fn
    w[3] += fm
    # d f / d v  (d(v|v|)/dv = 2|v|)
    gx = -(2.0 * dc[0] * vx * sx + dc[4])
    gy = -(2.0 * dc[1] * vy * sy + dc[5])
    gn = -(2.0 * dc[2] * pr * sp + dc[6])
    gm = -(2.0 * dc[3] * qr * sq + dc[7])
    nc = dx.shape[1]
    ns = djac.shape[0]
    j00, j01, j02, j03 = jac[0, 0], jac[0, 1], jac[0, 2], jac[0, 3]
    j10, j11, j12, j13 = jac[1, 0], jac[1, 1], jac[1, 2], jac[1, 3]
    for c in range(nc):
        dvx[c] = j00 * dx[4, c] + j01 * dx[5, c] + j02 * dx[6, c] + j03 * dx[7, c]
        dvy[c] = j10 * dx[4, c] + j11 * dx[5, c] + j12 * dx[6, c] + j13 * dx[7, c]
    for c in range(ns):
        for k in range(4):
            dvx[c] += djac[c, 0, k] * x[4 + k]
            dvy[c] += djac[c, 1, k] * x[4 + k]
    for c in range(nc):
        dfx = gx * dvx[c] - (ddc[0, c] * ax + ddc[4, c] * vx)
        dfy = gy * dvy[c] - (ddc[1, c] * ay + ddc[5, c] * vy)
        dfn = gn * dx[6, c] - (ddc[2, c] * an + ddc[6, c] * pr)
        dfm = gm * dx[7, c] - (ddc[3, c] * am + ddc[7, c] * qr)
        dw[0, c] = j00 * dfx + j10 * dfy
        dw[1, c] = j01 * dfx + j11 * dfy
        dw[2, c] = j02 * dfx + j12 * dfy + dfn
        dw[3, c] = j03 * dfx + j13 * dfy + dfm
    for c in range(ns):
        for k in range(4):
            dw[k, c] += djac[c, 0, k] * fx + djac[c, 1, k] * fy


@numba.njit(cache=True)
def _matmul_add(out, a, b, row0):
    """out (n, C) += a[row0:row0 + n] @ b (m, C); the inner loop runs along the columns."""
    for i in range(out.shape[0]):
        for j in range(a.shape[1]):
            aij = a[row0 + i, j]
            if aij != 0.0:
                for c in range(b.shape[1]):
                    out[i, c] += aij * b[j, c]


@numba.njit(cache=True)
def _forcing_add(out, dmat, v, row0):
    """out[:, c] += dmat[c, row0:row0 + n] @ v for the structure columns c < dmat.shape[0]."""
    for c in range(dmat.shape[0]):
        for i in range(out.shape[0]):
            acc = 0.0
            for j in range(dmat.shape[2]):
                acc += dmat[c, row0 + i, j] * v[j]
            out[i, c] += acc


@numba.njit(cache=True)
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
    ns = dphi.shape[0]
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
    for i in range(8):
        x[i] = x0[i]
        for c in range(nc):
            dxs[0, i, c] = dx0[i, c]
    for n in range(n_steps + 1):
        dx = dxs[n]
        dw = dws[n]
        _damping_tangent(x, dx, jac, dc, djac, ddc, w, dw, dvx, dvy)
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
        # nominal, in propagate._propagate3's order
        for i in range(8):
            acc = 0.0
            for j in range(8):
                acc += phi[i, j] * x[j]
            for k in range(4):
                acc += gam1[i, k] * w[k]
            base[i] = acc
        # tangent: everything but the w_{n+1} term
        dbase[:, :] = 0.0
        _matmul_add(dbase, phi, dx, 0)
        _matmul_add(dbase, b0[s], dw, 0)
        if not first:
            _matmul_add(dbase, bm[s], dwm, 0)
        _forcing_add(dbase, dphi, x, 0)
        _forcing_add(dbase, db0[s], w, 0)
        _forcing_add(dbase, dbm[s], wm, 0)
        # predictor: w_{n+1} ~ 2 w_n - w_{n-1}
        for k in range(4):
            wp[k] = 2.0 * w[k] - wm[k]
            for c in range(nc):
                dwp[k, c] = 2.0 * dw[k, c] - dwm[k, c]
        _etd3_close(base, gam2, gam3, wm, w, wp, first, xp)
        dbp[:, :] = dbase[4:, :]
        _matmul_add(dbp, bp[s], dwp, 4)
        _forcing_add(dbp, dbp_[s], wp, 4)
        dxp[4:, :] = dbp
        _damping_tangent(xp, dxp, jac, dc, djac, ddc, wp, dwp, dvx, dvy)
        # corrector
        _etd3_close(base, gam2, gam3, wm, w, wp, first, x)
        dxn = dxs[n + 1]
        dxn[:, :] = dbase
        _matmul_add(dxn, bp[s], dwp, 0)
        _forcing_add(dxn, dbp_[s], wp, 0)
        for k in range(4):
            wm[k] = w[k]
    return xs, ws, dxs, dws


@numba.njit(cache=True)
def observe_tangent(x, dx, A, Minv, jac, dc, dA, dMinv, djac, ddc, pos, R_l, c_mb, bias, R_o, g,
                    dpos, dR_l, dc_mb, dbias):
    """Output equation (6), as `propagate.observe_kernel`, and its tangent, at the samples.

    x (N,8) and dx (N,8,P): states and their tangents along the P propagated columns (structure
    columns first, S = dA.shape[0] of them, with dA, dMinv, djac (S,...)); ddc (8,P).
    The T >= P output columns carry dpos (3,T), dR_l (T,), dc_mb (T,3,3), dbias (6,T) (the
    columns c >= P have dx = 0). Returns y (N,6) and dy (N,6,T) in F_M [rad/s, m/s^2].
    """
    n_s = x.shape[0]
    npc = dx.shape[2]
    ns = dA.shape[0]
    nt = dR_l.shape[0]
    y = np.empty((n_s, 6))
    dy = np.empty((n_s, 6, nt))
    w = np.empty(4)
    dw = np.empty((4, npc))
    dvx = np.empty(npc)
    dvy = np.empty(npc)
    qdd = np.empty(4)
    dqdd = np.zeros((4, nt))
    ob = np.empty(3)
    fb = np.empty(3)
    dob = np.zeros((3, nt))
    dfb = np.empty((3, nt))
    xm, ym, zm = pos[0], pos[1], pos[2]
    for n in range(n_s):
        xn = x[n]
        dxn = dx[n]
        _damping_tangent(xn, dxn, jac, dc, djac, ddc, w, dw, dvx, dvy)
        for i in range(4):
            acc = 0.0
            for j in range(4):
                acc += A[i, j] * xn[j] + Minv[i, j] * w[j]
            qdd[i] = acc
            for c in range(npc):
                dqdd[i, c] = 0.0
        for i in range(4):
            for j in range(4):
                aij = A[i, j]
                mij = Minv[i, j]
                for c in range(npc):
                    dqdd[i, c] += aij * dxn[j, c] + mij * dw[j, c]
        for c in range(ns):
            for i in range(4):
                acc = 0.0
                for j in range(4):
                    acc += dA[c, i, j] * xn[j] + dMinv[c, i, j] * w[j]
                dqdd[i, c] += acc
        ob[0] = 0.0
        ob[1] = xn[7]
        ob[2] = xn[6]
        fb[0] = R_o * qdd[0] + zm * qdd[3] - ym * qdd[2] + g * xn[3]
        fb[1] = -R_l * qdd[1] + xm * qdd[2]
        fb[2] = -xm * qdd[3] - g
        for c in range(npc):
            dob[1, c] = dxn[7, c]
            dob[2, c] = dxn[6, c]
        for c in range(nt):
            dfb[0, c] = (R_o * dqdd[0, c] + zm * dqdd[3, c] - ym * dqdd[2, c] + g * (dxn[3, c] if c < npc else 0.0)
                         + dpos[2, c] * qdd[3] - dpos[1, c] * qdd[2])
            dfb[1, c] = -R_l * dqdd[1, c] - dR_l[c] * qdd[1] + xm * dqdd[2, c] + dpos[0, c] * qdd[2]
            dfb[2, c] = -xm * dqdd[3, c] - dpos[0, c] * qdd[3]
        for i in range(3):
            acc_w = bias[i]
            acc_f = bias[3 + i]
            for j in range(3):
                acc_w += c_mb[i, j] * ob[j]
                acc_f += c_mb[i, j] * fb[j]
            y[n, i] = acc_w
            y[n, 3 + i] = acc_f
            for c in range(nt):
                dw_ = dbias[i, c]
                df_ = dbias[3 + i, c]
                for j in range(3):
                    dw_ += c_mb[i, j] * dob[j, c] + dc_mb[c, i, j] * ob[j]
                    df_ += c_mb[i, j] * dfb[j, c] + dc_mb[c, i, j] * fb[j]
                dy[n, i, c] = dw_
                dy[n, 3 + i, c] = df_
    return y, dy


OUTPUT_POSITION = ("x_M", "y_M", "z_M")
OUTPUT_ROTATION = ("rho_x_M", "rho_y_M", "rho_z_M")
OUTPUT_BIAS = tuple(f"bias_{k}" for k in ("p", "q", "r", "ax", "ay", "az"))


def sensitivities(model, values: dict[str, float], free: list[str], t: np.ndarray, rig, grid
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Outputs y0 (N,6) and exact sensitivities S (len(free), N, 6) of the linear model, eq. (6),
    at sample times t (N,) [s] on `grid` (station.model.variants.Grid); S[k] = dy/d free[k].

    model : a station.model.variants.LinearModel (its system, dcm and name groups)
    values : every parameter's value (SI, rad)
    """
    from .variants import DAMPING, G0, INITIAL_STATE, STRUCTURE, batch

    known = set(STRUCTURE + DAMPING + INITIAL_STATE + OUTPUT_POSITION + OUTPUT_ROTATION + OUTPUT_BIAS)
    unknown = [n for n in free if n not in known]
    if unknown:
        from ..errors import StationError
        raise StationError(f"no tangent sensitivities for parameter(s) {unknown} of model {model.name!r}")
    struct = [n for n in STRUCTURE if n in free]
    damp = [n for n in DAMPING if n in free]
    init = [n for n in INITIAL_STATE if n in free]
    prop = struct + damp + init
    cols = prop + [n for n in free if n not in prop]
    ns, npc, nt = len(struct), len(prop), len(cols)

    # nominal system and the structure derivatives, by complex step on 1 + ns members
    hs = np.array([CS_STEP * max(1.0, abs(values[n])) for n in struct])
    v = {k: np.full(1 + ns, x, dtype=np.complex128) for k, x in values.items()}
    for k, n in enumerate(struct):
        v[n][k + 1] += 1j * hs[k]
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
    propagate_tangent(phi, gam1, gam2, gam3, jac, dc, x0, dphi, dgam1, dgam2, dgam3, djac, ddc, dx0,
                      int(grid.n_steps), xs, ws, dxs, dws)

    u = (t - grid.t0) / grid.h
    node = np.rint(u).astype(int)
    if np.all(np.abs(u - node) < 1e-9):
        node = np.clip(node, 0, grid.n_steps)
        x, dx = xs[node], dxs[node]
    else:
        x, dx = _hermite(u, grid, xs, ws, dxs, dws, F, Gm, dF, dGm)

    # output-equation columns
    dpos = np.zeros((3, nt))
    dR_l = np.zeros(nt)
    dbias = np.zeros((6, nt))
    dc_mb = np.zeros((nt, 3, 3))
    rot = [n for n in OUTPUT_ROTATION if n in free]
    hr = np.array([CS_STEP * max(1.0, abs(values[n])) for n in rot])
    vr = {n: np.full(1 + len(rot), values[n], dtype=np.complex128) for n in OUTPUT_ROTATION}
    for k, n in enumerate(rot):
        vr[n][k + 1] += 1j * hr[k]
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
    y, dy = observe_tangent(np.ascontiguousarray(x), np.ascontiguousarray(dx), A, Minv, jac, dc,
                            dA, dMinv, djac, ddc, pos, float(values["R_l"]), nominal(cmb), bias,
                            float(rig.pendulum_length), G0, dpos, dR_l, dc_mb, dbias)
    order = [cols.index(n) for n in free]
    return y, np.ascontiguousarray(np.moveaxis(dy, 2, 0)[order])


def _hermite(u, grid, xs, ws, dxs, dws, F, Gm, dF, dGm):
    """States x (N,8) and tangents dx (N,8,P) at fractional grid positions u (N,), by the cubic
    Hermite interpolation of `LinearModel.outputs` and its derivative along every column."""
    ns = dF.shape[0]
    xd = xs @ F.T + ws @ Gm.T
    dxd = F @ dxs + Gm @ dws
    if ns:
        dxd[:, :, :ns] += np.einsum("cij,nj->nic", dF, xs) + np.einsum("cij,nj->nic", dGm, ws)
    idx = np.clip(np.floor(u).astype(int), 0, max(grid.n_steps - 1, 0))
    s = np.clip(u - idx, 0.0, 1.0)
    h00 = 2 * s ** 3 - 3 * s ** 2 + 1
    h10 = s ** 3 - 2 * s ** 2 + s
    h01 = -2 * s ** 3 + 3 * s ** 2
    h11 = s ** 3 - s ** 2
    nxt = np.minimum(idx + 1, grid.n_steps)
    h = grid.h

    def interp(z, zd):
        e = (slice(None),) + (None,) * (z.ndim - 1)
        return (h00[e] * z[idx] + h10[e] * h * zd[idx] + h01[e] * z[nxt] + h11[e] * h * zd[nxt])

    return interp(xs, xd), interp(dxs, dxd)
