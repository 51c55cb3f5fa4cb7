"""The extended family's propagation with its tangent, in real arithmetic: the default model's
trajectory sensitivities without complex step.

station.model.forcing adds to eq. (4)'s damping w the lateral hinges' friction and kappa M r(x),
r the exact remainder; station.model.propagate._propagate3 integrates x' = F x + G n(x) by ETD3
and the complex-step batch differentiates it, one complex trajectory per parameter, each repeating
the exact dynamics' real arithmetic. Here the real trajectory is propagated once with its tangent
matrix dX (8 x C), as station.model.tangent does for the linear model, the forces' tangent now

    dn = dw + d(friction) + dkappa M r + kappa (dM r + M dr),
    dr = dq''_exact - (dA_o q + A_o dq + dM_o^-1 w_o + M_o^-1 dw_o),

dq''_exact the forward-mode tangent of the exact dynamics (station.model.exact_tangent). The
columns are the parameters that shape the trajectory: the system's (eq. (3)'s structure, the
damping, the extensions' force coefficients: their derivatives of Phi, Gam_k, jac, dc and the
coefficient vector g come from complex step through the model's setup, exact) first, then the
initial state's (unit columns of dX_0). The recursion, its order of operations and the remainder's
evaluation once a step at the predicted state are `_propagate3`'s: the values are its real parts'
(tests/test_forcing_tangent.py).

The outputs are then the complex-step batch's (station.model.forcing.observe_general) on the
complex trajectories x + i h_k dX_k: the output equation sees the same complex states as under the
full complex step to first order in h, so the sensitivities agree to rounding, and the costly
part, the 1 + C complex trajectories' exact dynamics, is gone.
"""
from __future__ import annotations

import dataclasses

import numba
import numpy as np

from .._aot import run as _run
from .._aot import run_each as _run_each
from .equations import INITIAL_STATE, damping_tangent, observe_sample, to_imu_axes
from .exact import (W_A2, W_B2, W_DJO, W_DJP, W_DJQ, W_DJW, W_J24, W_JI, W_JO, W_JP, W_JQ, W_JW, W_PP, W_QP, W_R,
                    W_V, W_V4, W_W, W_XD, W_XDD, _work)
from .exact_tangent import (T_A2, T_B2, T_DJO, T_DJP, T_DJQ, T_DJW, T_JI, T_JO, T_JP, T_JQ, T_JW, T_PP, T_QP, T_R,
                            T_RHO, T_S3A, T_S3B, T_V, T_W, T_XD, T_XDD, _point_bias_tangent,
                            _point_jacobian_tangent, dynamics_tangent, solve_tangent, state_kinematics_tangent,
                            tangent_work)
from .forcing import G_AO, G_EPS, G_FC, G_JACO, G_KAPPA, G_M, G_MINVO, G_MU, G_P, G_R_O
from .propagate import _etd3_close, discretise3
from .tangent import etd3_tangent_close, etd3_tangent_start, etd3_weights
from .unmanaged import borrow


@numba.njit(cache=True, nogil=True)
def _friction_tangent(x, Tx, g, Tg, n, Tn):
    """n[1] -= R_o mu_l tanh(tau' / eps), as forcing.general_with, and its tangent in Tn[1]."""
    eps = g[G_EPS]
    th = np.tanh(x[5] / eps)
    ro, mu = g[G_R_O], g[G_MU]
    n[1] -= ro * mu * th
    slope = ro * mu * (1.0 - th * th) / eps
    for c in range(Tx.shape[1]):
        Tn[1, c] -= (Tg[G_R_O, c] * mu + ro * Tg[G_MU, c]) * th + slope * Tx[5, c]


@numba.njit(cache=True, nogil=True)
def _needs_remainder(g, Tg):
    """Whether the remainder enters: kappa != 0, or kappa is a column."""
    if g[G_KAPPA] != 0:
        return True
    for c in range(Tg.shape[1]):
        if Tg[G_KAPPA, c] != 0:
            return True
    return False


@numba.njit(cache=True, nogil=True)
def remainder_tangent(x, Tx, dc, ddc, g, Tg, djac_o, r, Tr, wk, tk, Two, dvx, dvy):
    """forcing._exact_remainder: r (4) = q''_exact(x) - q''_lin,R_o(x), the values bit for bit, and
    its tangent Tr (4, C) for the state tangent Tx (8, C), ddc (8, C) of dc, Tg (G_LEN, C) of g and
    djac_o (C, 2, 4) of jac_o. Two (4, C), dvx, dvy (C): scratch."""
    nc = Tx.shape[1]
    dynamics_tangent(x, Tx, g[G_P:G_FC], Tg[G_P:G_FC], g[G_FC:], Tg[G_FC:], wk, tk)
    xdd = wk[W_XDD]
    Txdd = tk[T_XDD]
    wo = wk[W_V4][0]
    jac_o = wk[W_J24]
    for i in range(2):
        for k in range(4):
            jac_o[i, k] = g[G_JACO + 4 * i + k]
    damping_tangent(x, Tx, jac_o, dc, djac_o, ddc, wo, Two, dvx, dvy)
    _friction_tangent(x, Tx, g, Tg, wo, Two)
    for i in range(4):
        acc = xdd[1 + i]
        for j in range(4):
            acc -= g[G_AO + 4 * i + j] * x[j] + g[G_MINVO + 4 * i + j] * wo[j]
        r[i] = acc
        for c in range(nc):
            Tr[i, c] = Txdd[1 + i, c]
        for j in range(4):
            a, m, xj, wj = g[G_AO + 4 * i + j], g[G_MINVO + 4 * i + j], x[j], wo[j]
            for c in range(nc):
                Tr[i, c] -= Tg[G_AO + 4 * i + j, c] * xj + a * Tx[j, c] + Tg[G_MINVO + 4 * i + j, c] * wj \
                    + m * Two[j, c]


@numba.njit(cache=True, nogil=True)
def general_with_tangent(x, Tx, g, Tg, r, Tr, use, n, Tn):
    """forcing.general_with: the friction at x and kappa M r added to n (4), the values bit for
    bit, and their tangent to Tn (4, C); `use`: the remainder enters (`_needs_remainder`)."""
    _friction_tangent(x, Tx, g, Tg, n, Tn)
    kappa = g[G_KAPPA]
    if not use:
        return
    nc = Tx.shape[1]
    for i in range(4):
        acc = 0.0 * kappa
        for j in range(4):
            acc += g[G_M + 4 * i + j] * r[j]
        if kappa != 0:
            n[i] += kappa * acc
        for c in range(nc):
            t = Tg[G_KAPPA, c] * acc
            for j in range(4):
                t += kappa * (Tg[G_M + 4 * i + j, c] * r[j] + g[G_M + 4 * i + j] * Tr[j, c])
            Tn[i, c] += t


@numba.njit(cache=True, nogil=True)
def propagate_general_tangent(phi, gam1, gam2, gam3, jac, dc, g, x0, dphi, dgam1, dgam2, dgam3, djac, ddc, Tg,
                              djac_o, dx0, n_steps, xs, ws, dxs, dws, lo, hi, rem, Trem):
    """`propagate._propagate3` for one member with the extensions' forces (coefficients g, G_LEN),
    in real arithmetic, with its tangent (station.model.tangent.propagate_tangent's recursion, the
    forces' tangent as in the module docstring).

    phi (8,8), gam1..3 (8,4), jac (2,4), dc (8,), x0 (8,): the nominal system; dphi (S,8,8),
    dgam1..3 (S,8,4), djac (S,2,4): their derivatives along the S system columns, which come first
    among the C columns; ddc (8,C), Tg (G_LEN,C), djac_o (C,2,4), dx0 (8,C): the derivatives of dc,
    g, g's jac_o and x0. Fills xs (n+1,8), ws (n+1,4) and their tangents dxs (n+1,8,C), dws (n+1,4,C).

    The steps lo..hi-1 (all: 0, n_steps): the nodes lo..hi filled, so that a caller may take the
    nodes done while the rest propagates (`trajectory_tangent`'s on_nodes). A range after the
    first starts from the node lo and the force at lo - 1 its predecessor filled and from the
    exact remainder it left in rem (4), Trem (4, C) (its last predictor's; zeros before the first
    range): the operations of one call over every step, so its numbers bit for bit. The node
    hi's force is computed again by the next range (the same numbers).

    The predictor's state tangent is kept whole (the linear kernel needs only its rates): the
    exact remainder reads the whole state.
    """
    nc = dx0.shape[1]
    use = _needs_remainder(g, Tg)
    wk = _work(np.float64)
    tk = tangent_work(nc)
    x = np.empty(8)
    xp = np.empty(8)
    base = np.empty(8)
    w = np.empty(4)
    wm = np.empty(4)
    wp = np.empty(4)
    Two = np.empty((4, nc))
    dxp = np.empty((8, nc))
    dbase = np.empty((8, nc))
    dwp = np.empty((4, nc))
    dvx = np.empty(nc)
    dvy = np.empty(nc)
    b0, bm, bp, db0, dbm, dbp_ = etd3_weights(gam1, gam2, gam3, dgam1, dgam2, dgam3)
    if lo == 0:
        for i in range(8):
            x[i] = x0[i]
            for c in range(nc):
                dxs[0, i, c] = dx0[i, c]
        if use:
            remainder_tangent(x, dxs[0], dc, ddc, g, Tg, djac_o, rem, Trem, wk, tk, Two, dvx, dvy)
    else:   # resumed: the state at node lo, the force before it
        for i in range(8):
            x[i] = xs[lo, i]
        for k in range(4):
            wm[k] = ws[lo - 1, k]
    for n in range(lo, hi + 1):
        dx = dxs[n]
        dw = dws[n]
        damping_tangent(x, dx, jac, dc, djac, ddc, w, dw, dvx, dvy)
        general_with_tangent(x, dx, g, Tg, rem, Trem, use, w, dw)
        for i in range(8):
            xs[n, i] = x[i]
        for k in range(4):
            ws[n, k] = w[k]
        if n == hi:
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
        etd3_tangent_close(dxp, dbase, 0, bp[s], dbp_[s], dwp, wp)
        damping_tangent(xp, dxp, jac, dc, djac, ddc, wp, dwp, dvx, dvy)
        if use:
            remainder_tangent(xp, dxp, dc, ddc, g, Tg, djac_o, rem, Trem, wk, tk, Two, dvx, dvy)
        general_with_tangent(xp, dxp, g, Tg, rem, Trem, use, wp, dwp)
        # corrector
        _etd3_close(base, gam2, gam3, wm, w, wp, first, x)
        dxn = dxs[n + 1]
        etd3_tangent_close(dxn, dbase, 0, bp[s], dbp_[s], dwp, wp)
        for k in range(4):
            wm[k] = w[k]
    return xs, ws, dxs, dws


def column_parts(n_columns: int, parts: int) -> list[list[int]]:
    """The columns 0..n_columns-1 (the system's first) dealt to `parts` parts in turn, so that each
    part holds about as many system columns (the costly ones) as the others."""
    parts = max(1, min(parts, n_columns))
    return [list(range(k, n_columns, parts)) for k in range(parts)]


VECTOR_COLUMNS = 4
"""A part's columns are padded with zero columns to a multiple of this (the doubles of an AVX2
vector): the kernel's column loops then run whole vectors only (measured on the 30 s Beaver
swing's 18 columns, 2026-12-22: 12.0 ms a pass unpadded, 11.3 ms with 20; the numbers bit for
bit the same, the padding's columns zero)."""

RANGES = 8
"""`trajectory_tangent` with on_nodes: the steps in this many ranges, each range's nodes handed on
as it ends (a range costs a kernel call, ~30 us; the last range's outputs are what is left to
do once the propagation ends)."""


def trajectory_tangent(model, values, prop: list[str], rig, grid, parts: int = 1, setup=None, on_nodes=None):
    """The nominal trajectory xs (n+1, 8), forces ws (n+1, 4) of an extended model with forces
    (`model._setup` gives g) and their tangents dxs (n+1, 8, C), dws (n+1, 4, C) along the columns
    `prop`: the system's parameters first, then the initial state's (the order the caller gives).

    parts: the columns' parts propagated at once (by station._aot.run_each: in the kernel
    threads, serially in a joint fit's swing thread): the columns do not mix, so each part
    propagates the nominal trajectory with its own columns (`propagate_general_tangent`), its
    numbers those of the columns propagated together. Default one: the exact remainder's tangent
    costs ~9 us a step whatever the columns (10.6 us with 8 of them, 12.1 with 16), so two parts
    of the 30 s Beaver swing's 18 columns take 19 ms of CPU a pass against one part's 11.3 ms, and
    beside a busy core (the live station's case) the two parts' wall time is that CPU time (the
    default model's fit 170 ms against 130 ms, 2026-12-22).
    on_nodes: with one part, a callable(a, b, xs, ws, dxs, dws) called in this thread after each
    of RANGES ranges of steps with the nodes a..b-1 final (in order, every node once), while the
    rest is still to propagate: a caller computes their outputs meanwhile (the arrays are those
    returned; rows past b-1 are being written).
    setup: (sy, gx, members, h) of a complex-step batch the caller has set up already (the
    model's `_setup` of it; members: the nominal's and each column's batch member; h: their
    steps), so that it is not set up twice; else that of a batch of `prop`'s own."""
    if setup is None:
        from .contract import complex_step_batch
        v, hs = complex_step_batch(values, prop)
        sy, _, gx = model._setup(v, rig)
        members = np.arange(1 + len(prop))
    else:
        sy, gx, members, hs = setup
        sy = type(sy)(*(getattr(sy, f.name)[members] for f in dataclasses.fields(sy)))
        gx = gx[members]
    ns = sum(1 for n in prop if n not in INITIAL_STATE)
    disc = discretise3(sy.F, sy.Gm, grid.h)
    scale = np.asarray(hs, dtype=float).reshape(-1)

    def nominal(a):
        return np.ascontiguousarray(a[0].real)

    def tangent(a):
        return a[1:].imag / scale.reshape((-1,) + (1,) * (a.ndim - 1))

    phi, gam1, gam2, gam3 = (nominal(a) for a in disc)
    dphi, dgam1, dgam2, dgam3 = (tangent(a) for a in disc)
    jac, dc, x0, g = (nominal(a) for a in (sy.jac, sy.dc, sy.x0, gx))
    djac = tangent(sy.jac)
    ddc, dx0, Tg = tangent(sy.dc).T, tangent(sy.x0).T, tangent(gx).T
    n_steps = int(grid.n_steps)
    n1 = n_steps + 1
    nc = len(prop)
    groups = column_parts(nc, parts)
    c = np.ascontiguousarray

    def padded(a, k):   # the part's columns (last axis), then zero columns to a multiple of VECTOR_COLUMNS
        out = np.zeros(a.shape[:-1] + (len(k) + (-len(k)) % VECTOR_COLUMNS,))
        out[..., :len(k)] = a[..., k]
        return out

    calls, out = [], []
    for gr in groups:   # each part's own columns, the system's first (they come first in prop)
        sys_ = [k for k in gr if k < ns]
        Tgk = padded(Tg, gr)
        width = Tgk.shape[1]
        res = (np.empty((n1, 8)), np.empty((n1, 4)), np.empty((n1, 8, width)), np.empty((n1, 4, width)))
        calls.append((phi, gam1, gam2, gam3, jac, dc, g, x0, c(dphi[sys_]), c(dgam1[sys_]), c(dgam2[sys_]),
                      c(dgam3[sys_]), c(djac[sys_]), padded(ddc, gr), Tgk, c(Tgk[G_JACO:G_P].T.reshape(width, 2, 4)),
                      padded(dx0, gr), n_steps) + res)
        out.append(res)
    carry = [(np.zeros(4), np.zeros((4, a[-1].shape[2]))) for a in calls]
    if len(groups) == 1:
        xs, ws, dxk, dwk = out[0]
        dx, dw = dxk[:, :, :nc], dwk[:, :, :nc]   # views: the padding left out
        if on_nodes is None:
            _run(propagate_general_tangent, *calls[0], 0, n_steps, *carry[0])
        else:
            cuts = sorted({n_steps * k // RANGES for k in range(RANGES + 1)}) if n_steps else [0, 0]
            done = 0
            for lo, hi in zip(cuts, cuts[1:]):
                _run(propagate_general_tangent, *calls[0], lo, hi, *carry[0])
                end = n1 if hi == n_steps else hi   # the node hi is final once the next range has begun
                on_nodes(done, end, xs, ws, dx, dw)
                done = end
        return xs, ws, dx, dw
    _run_each(propagate_general_tangent, [a + (0, n_steps) + k for a, k in zip(calls, carry)])
    dx, dw = np.empty((n1, 8, nc)), np.empty((n1, 4, nc))
    for gr, (_, _, dxk, dwk) in zip(groups, out):
        dx[:, :, gr] = dxk[:, :, :len(gr)]
        dw[:, :, gr] = dwk[:, :, :len(gr)]
    xs, ws = out[0][0], out[0][1]
    return xs, ws, dx, dw


# -- the outputs ---------------------------------------------------------------------------------


@numba.njit(cache=True, nogil=True)
def _to_imu_axes_tangent(c_mb, Tc_mb, Tbias, om, Tom, f, Tf, Ty):
    """The tangent Ty (6, C) of equations.to_imu_axes(c_mb, bias, om, f, y)."""
    nc = Ty.shape[1]
    for i in range(3):
        for c in range(nc):
            acc_w = Tbias[i, c]
            acc_f = Tbias[3 + i, c]
            for j in range(3):
                acc_w += Tc_mb[i, j, c] * om[j] + c_mb[i, j] * Tom[j, c]
                acc_f += Tc_mb[i, j, c] * f[j] + c_mb[i, j] * Tf[j, c]
            Ty[i, c] = acc_w
            Ty[3 + i, c] = acc_f


@numba.njit(cache=True, nogil=True)
def _imu_at_tangent(p, Tp, wk, tk, c_mb, Tc_mb, bias, Tbias, y, Ty):
    """exact.imu_at: the IMU outputs y (6) of the body as wk holds it, the values bit for bit, and
    their tangent Ty (6, C) from tk's (state_kinematics_tangent's, with T_XDD filled)."""
    nc = Ty.shape[1]
    xdd, R, Jw, dJw, om, JO, dJO = wk[W_XDD], wk[W_R], wk[W_JW], wk[W_DJW], wk[W_W], wk[W_JO], wk[W_DJO]
    Txdd, TR, TJw, TdJw, Tom, TJO, TdJO = tk[T_XDD], tk[T_R], tk[T_JW], tk[T_DJW], tk[T_W], tk[T_JO], tk[T_DJO]
    V, TV = wk[W_V], tk[T_V]
    rho, dJI, aI, fb, wr = V[0], V[1], V[2], V[3], V[4]
    Trho, TdJI, TaI, Tfb, Twr = tk[T_RHO], TV[1], TV[2], TV[3], TV[4]
    for i in range(3):
        rho[i] = p[13 + i]
        for c in range(nc):
            Trho[i, c] = Tp[13 + i, c]
    JI, TJI = wk[W_JI], tk[T_JI]
    _point_jacobian_tangent(rho, Trho, R, TR, JO, TJO, Jw, TJw, JI, TJI, tk[T_S3A])
    _point_bias_tangent(rho, Trho, R, TR, dJO, TdJO, dJw, TdJw, om, Tom, dJI, TdJI, wr, Twr, tk[T_S3A], tk[T_S3B])
    for i in range(3):
        acc = dJI[i]
        for k in range(6):
            acc += JI[i, k] * xdd[k]
        aI[i] = acc
        for c in range(nc):
            TaI[i, c] = TdJI[i, c]
        for k in range(6):
            a, b = JI[i, k], xdd[k]
            for c in range(nc):
                TaI[i, c] += TJI[i, k, c] * b + a * Txdd[k, c]
    aI[2] -= p[4]
    for c in range(nc):
        TaI[2, c] -= Tp[4, c]
    for i in range(3):
        fb[i] = 0.0
        for c in range(nc):
            Tfb[i, c] = 0.0
    for i in range(3):
        for j in range(3):
            fb[i] += R[j, i] * aI[j]
            r, a = R[j, i], aI[j]
            for c in range(nc):
                Tfb[i, c] += TR[j, i, c] * a + r * TaI[j, c]
    to_imu_axes(c_mb, bias, om, fb, y)
    _to_imu_axes_tangent(c_mb, Tc_mb, Tbias, om, Tom, fb, Tfb, Ty)


@numba.njit(cache=True, nogil=True)
def exact_output_tangent(x, Tx, qdd, Tqdd, g, Tg, c_mb, Tc_mb, bias, Tbias, y, Ty, wk, tk, Tacc, Tv):
    """forcing._exact_output: the exact IMU outputs y (6) of the state x (8) moving with the
    accelerations qdd (4), the values bit for bit, and their tangent Ty (6, C) for Tx (8, C),
    Tqdd (4, C), Tg (G_LEN, C), Tc_mb (3, 3, C), Tbias (6, C). Tacc, Tv (C): scratch."""
    nc = Tx.shape[1]
    p = g[G_P:G_FC]
    Tp = Tg[G_P:G_FC]
    state_kinematics_tangent(x, Tx, p, Tp, wk, tk)
    xd, JP, dJP, JQ, dJQ, Pp, Qp = wk[W_XD], wk[W_JP], wk[W_DJP], wk[W_JQ], wk[W_DJQ], wk[W_PP], wk[W_QP]
    Txd, TJP, TdJP, TJQ, TdJQ, TPp, TQp = tk[T_XD], tk[T_JP], tk[T_DJP], tk[T_JQ], tk[T_DJQ], tk[T_PP], tk[T_QP]
    xdd, Txdd = wk[W_XDD], tk[T_XDD]
    xdd[0] = 0.0
    xdd[5] = 0.0
    for k in range(4):
        xdd[1 + k] = qdd[k]
    for c in range(nc):
        Txdd[0, c] = 0.0
        Txdd[5, c] = 0.0
        for k in range(4):
            Txdd[1 + k, c] = Tqdd[k, c]
    A2, rhs, TA2, Trhs = wk[W_A2], wk[W_B2], tk[T_A2], tk[T_B2]
    arm = wk[W_V][6]
    Tarm = tk[T_V][6]
    for n_ in range(2):
        J = JP if n_ == 0 else JQ
        dJ = dJP if n_ == 0 else dJQ
        TJ = TJP if n_ == 0 else TJQ
        TdJ = TdJP if n_ == 0 else TdJQ
        for i in range(3):
            arm[i] = Pp[i] if n_ == 0 else Qp[i]
            for c in range(nc):
                Tarm[i, c] = TPp[i, c] if n_ == 0 else TQp[i, c]
        arm[1] += p[1] if n_ == 0 else -p[1]
        for c in range(nc):
            Tarm[1, c] += Tp[1, c] if n_ == 0 else -Tp[1, c]
            Tacc[c] = 0.0
        v2 = 0.0 * p[0]
        ad = 0.0 * p[0]
        for i in range(3):
            vi = 0.0 * p[0]
            for k in range(6):
                vi += J[i, k] * xd[k]
            v2 += vi * vi
            ad += arm[i] * dJ[i]
            for c in range(nc):
                Tv[c] = 0.0
            for k in range(6):
                a, b = xd[k], J[i, k]
                for c in range(nc):
                    Tv[c] += TJ[i, k, c] * a + b * Txd[k, c]
            ai, di = arm[i], dJ[i]
            for c in range(nc):
                Tacc[c] += 2.0 * vi * Tv[c] + Tarm[i, c] * di + ai * TdJ[i, c]
        acc = v2 + ad
        for k in range(1, 5):
            for i in range(3):
                acc += arm[i] * J[i, k] * xdd[k]
                ai, jik, xk = arm[i], J[i, k], xdd[k]
                for c in range(nc):
                    Tacc[c] += (Tarm[i, c] * jik + ai * TJ[i, k, c]) * xk + ai * jik * Txdd[k, c]
        rhs[n_] = -acc
        for c in range(nc):
            Trhs[n_, c] = -Tacc[c]
        for col in range(2):
            k = 0 if col == 0 else 5
            s_ = 0.0 * p[0]
            for i in range(3):
                s_ += arm[i] * J[i, k]
            A2[n_, col] = s_
            for c in range(nc):
                TA2[n_, col, c] = (Tarm[0, c] * J[0, k] + arm[0] * TJ[0, k, c] + Tarm[1, c] * J[1, k]
                                   + arm[1] * TJ[1, k, c] + Tarm[2, c] * J[2, k] + arm[2] * TJ[2, k, c])
    solve_tangent(A2, rhs, TA2, Trhs)
    xdd[0] = rhs[0]
    xdd[5] = rhs[1]
    for c in range(nc):
        Txdd[0, c] = Trhs[0, c]
        Txdd[5, c] = Trhs[1, c]
    _imu_at_tangent(p, Tp, wk, tk, c_mb, Tc_mb, bias, Tbias, y, Ty)


@numba.njit(cache=True, nogil=True)
def observe_general_tangent(xs, ws, Txs, Tws, A, TA, Minv, TMinv, pos, Tpos, R_l, TR_l, c_mb, Tc_mb, bias, Tbias,
                            R_o, TR_o, grav, g, Tg, y, Ty, lo, hi):
    """`forcing.observe_general` for one member (real) with its tangent: the outputs y (N, 6) of
    the states xs (N, 8) with their forces ws (N, 4) (the propagation's), the values bit for bit,
    and their tangent Ty (6, C, N) (channel first) for the state tangents Txs (N, 8, C), Tws
    (N, 4, C) and the member's own quantities' TA, TMinv (4, 4, C), Tpos (3, C), TR_l (C), Tc_mb
    (3, 3, C), Tbias (6, C), TR_o (C), Tg (G_LEN, C): eq. (6) with the lateral length R_l, plus
    kappa (y_exact - y_lin,R_o) (forcing's module docstring).

    lo, hi: the samples lo..hi-1 (all: 0, N), filled only there, so that disjoint ranges may run
    at once (`observe_tangent`: in the kernel threads by station._aot.run_each)."""
    n_s = xs.shape[0]
    nc = Txs.shape[2]
    kappa = g[G_KAPPA]
    use = _needs_remainder(g, Tg)
    xs_, ws_, Txs_, Tws_, y_, Ty_ = borrow(xs), borrow(ws), borrow(Txs), borrow(Tws), borrow(y), borrow(Ty)
    A_, TA_, Minv_, TMinv_, pos_, Tpos_ = borrow(A), borrow(TA), borrow(Minv), borrow(TMinv), borrow(pos), borrow(Tpos)
    TR_l_, c_mb_, Tc_mb_, bias_, Tbias_, TR_o_ = borrow(TR_l), borrow(c_mb), borrow(Tc_mb), borrow(bias), \
        borrow(Tbias), borrow(TR_o)
    g_, Tg_ = borrow(g), borrow(Tg)
    xm, ym, zm = pos[0], pos[1], pos[2]
    if hi > lo:
        wk = _work(np.float64)
        tk = tangent_work(nc)
        qdd = np.empty(4)
        ob = np.empty(3)
        fb = np.empty(3)
        ye = np.empty(6)
        Tqdd = np.empty((4, nc))
        Tob = np.zeros((3, nc))
        Tfb = np.empty((3, nc))
        Tyl = np.empty((6, nc))
        Tye = np.empty((6, nc))
        Tacc = np.empty(nc)
        Tv = np.empty(nc)
        Tdl = np.empty(nc)
        for n in range(lo, min(hi, n_s)):
            x, w, Tx, Tw, yn = xs_[n], ws_[n], Txs_[n], Tws_[n], y_[n]
            observe_sample(x, w, A_, Minv_, pos_, R_l, c_mb_, bias_, R_o, grav, qdd, ob, fb, yn)
            for i in range(4):
                for c in range(nc):
                    Tqdd[i, c] = 0.0
                for j in range(4):
                    a, m, xj, wj = A_[i, j], Minv_[i, j], x[j], w[j]
                    for c in range(nc):
                        Tqdd[i, c] += TA_[i, j, c] * xj + a * Tx[j, c] + TMinv_[i, j, c] * wj + m * Tw[j, c]
            for c in range(nc):
                Tob[1, c] = Tx[7, c]
                Tob[2, c] = Tx[6, c]
                Tfb[0, c] = (TR_o_[c] * qdd[0] + R_o * Tqdd[0, c] + Tpos_[2, c] * qdd[3] + zm * Tqdd[3, c]
                             - Tpos_[1, c] * qdd[2] - ym * Tqdd[2, c] + grav * Tx[3, c])
                Tfb[1, c] = -TR_l_[c] * qdd[1] - R_l * Tqdd[1, c] + Tpos_[0, c] * qdd[2] + xm * Tqdd[2, c]
                Tfb[2, c] = -Tpos_[0, c] * qdd[3] - xm * Tqdd[3, c]
            _to_imu_axes_tangent(c_mb_, Tc_mb_, Tbias_, ob, Tob, fb, Tfb, Tyl)
            if use:
                exact_output_tangent(x, Tx, qdd, Tqdd, g_, Tg_, c_mb_, Tc_mb_, bias_, Tbias_, ye, Tye, wk, tk, Tacc, Tv)
                # y_exact - y_lin,R_o: the lateral term of eq. (6) with R_o in place of R_l
                dl = (R_o - R_l) * qdd[1]
                for c in range(nc):
                    Tdl[c] = (TR_o_[c] - TR_l_[c]) * qdd[1] + (R_o - R_l) * Tqdd[1, c]
                for i in range(3):
                    for c in range(nc):
                        Tyl[i, c] += Tg_[G_KAPPA, c] * (ye[i] - yn[i]) + kappa * (Tye[i, c] - Tyl[i, c])
                        Tyl[3 + i, c] += (Tg_[G_KAPPA, c] * (ye[3 + i] - yn[3 + i] + c_mb_[i, 1] * dl)
                                          + kappa * (Tye[3 + i, c] - Tyl[3 + i, c] + Tc_mb_[i, 1, c] * dl
                                                     + c_mb_[i, 1] * Tdl[c]))
                    if kappa != 0:
                        yn[i] += kappa * (ye[i] - yn[i])
                        yn[3 + i] += kappa * (ye[3 + i] - yn[3 + i] + c_mb_[i, 1] * dl)
            for i in range(6):
                for c in range(nc):
                    Ty_[i, c, n] = Tyl[i, c]
    return y, Ty


def observe_tangent(xs, ws, Txs, Tws, member_args: tuple, y: np.ndarray, Ty: np.ndarray, parts: int | None = None):
    """`observe_general_tangent` of every sample, the samples in `parts` ranges at once (default the
    kernel threads, one in a joint fit's swing thread); member_args: its arguments A .. Tg."""
    from .. import _aot
    n = xs.shape[0]
    if parts is None:
        parts = 1 if _aot.in_swing_thread() else _aot.kernel_threads()
    parts = max(1, min(parts, n))
    cuts = [n * k // parts for k in range(parts + 1)]
    _run_each(observe_general_tangent, [(xs, ws, Txs, Tws) + tuple(member_args) + (y, Ty, a, b)
                                        for a, b in zip(cuts, cuts[1:])])
    return y, Ty
