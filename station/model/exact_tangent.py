"""The exact dynamics of station.model.exact with their forward-mode tangent, in real arithmetic.

The default model's sensitivities differentiate the exact dynamics by complex step: one complex
evaluation per direction, each repeating the real part's arithmetic and transcendentals. The
forward mode evaluates the real part once and carries the derivatives along C directions at once,
each a row of C numbers that one loop updates:

    value  v = f(a, b)          tangent  Tv[c] = df/da Ta[c] + df/db Tb[c],   c = 0..C-1

The kinematics (O, JO, dJO, R_IB, Jw, dJw and the dependent coordinates) are the generated
functions' tangents (station.model.generated_exact, `*_tangent`, by the chain rule through their
CSE); the rest follows station.model.exact step by step, each value computed as there (real
arithmetic, the same operations: the values are `exact._dynamics`'s for real inputs, bit for bit)
and its tangent beside it. The KKT systems' tangents reuse their factorisation,

    K z = b   =>   K Tz = Tb - TK z,

the same elimination (partial pivoting on the values) applied to the C right-hand sides.

Arguments: the state s (8) and its tangent Ts (8, C), the exact parameters p (16,
exact.EXACT_PARAMETERS) and Tp (16, C), the forcing coefficients fc (exact.N_FORCING) and
Tfc (N_FORCING, C). tests/test_exact_tangent.py holds every tangent equal to the complex step's
derivative along the same direction, column by column.
"""
from __future__ import annotations

import numba
import numpy as np

from .equations import _law, _sign
from .exact import (W_A2, W_B2, W_DJG, W_DJO, W_DJP, W_DJQ, W_DJW, W_I, W_JG, W_JI, W_JO, W_JP, W_JQ, W_JW,
                    W_K, W_KP, W_O, W_PP, W_QP, W_R, W_RHS, W_V, W_W, W_X, W_XD, W_XDD)
from .unmanaged import borrow, view
from .generated_exact import exact_dependent_tangent, exact_kinematics_tangent

# The tangent work arrays (`tangent_work`), each the shape of its value's array in exact._work plus (C,)
(T_X, T_XD, T_XDD, T_R, T_JW, T_DJW, T_W, T_JG, T_DJG, T_JP, T_DJP, T_JQ, T_DJQ, T_PP, T_QP, T_O, T_JO, T_DJO,
 T_K, T_RHS, T_I, T_V, T_A2, T_B2, T_JI, T_KP, T_DEP, T_RHO, T_S, T_S3A, T_S3B) = range(31)

TANGENT_SHAPES = ((6,), (6,), (6,), (3, 3), (3, 6), (3,), (3,), (3, 6), (3,), (3, 6), (3,), (3, 6), (3,), (3,),
                  (3,), (3,), (3, 6), (3,), (8, 8), (8,), (3, 3), (8, 3), (2, 2), (2,), (3, 6), (2,), (2,), (3,),
                  (8,), (3,), (3,))
"""The shapes, without the column axis, of `tangent_work`'s arrays (T_* order)."""


TANGENT_COLUMN_SIZE = sum(int(np.prod(s)) for s in TANGENT_SHAPES)
"""Elements of `tangent_work`'s buffer per column."""

TANGENT_OFFSETS = tuple(int(o) for o in np.cumsum([0] + [int(np.prod(s)) for s in TANGENT_SHAPES])[:-1])
"""Where each of `tangent_work`'s arrays starts in its buffer [elements per column]."""


@numba.njit(cache=True, inline="always")
def _at(buf, k, shape):
    """`tangent_work`'s array k (T_*) of `shape` in its buffer buf."""
    return view(buf, TANGENT_OFFSETS[k] * shape[-1], shape)


@numba.njit(cache=True)
def tangent_work(nc):
    """The tangent work arrays for nc columns (T_* order; shapes TANGENT_SHAPES + (nc,)), zeroed:
    views without a reference count of one buffer, the buffer last in the tuple (as exact._work's)."""
    buf = np.zeros(TANGENT_COLUMN_SIZE * nc)
    return (_at(buf, T_X, (6, nc)),
            _at(buf, T_XD, (6, nc)),
            _at(buf, T_XDD, (6, nc)),
            _at(buf, T_R, (3, 3, nc)),
            _at(buf, T_JW, (3, 6, nc)),
            _at(buf, T_DJW, (3, nc)),
            _at(buf, T_W, (3, nc)),
            _at(buf, T_JG, (3, 6, nc)),
            _at(buf, T_DJG, (3, nc)),
            _at(buf, T_JP, (3, 6, nc)),
            _at(buf, T_DJP, (3, nc)),
            _at(buf, T_JQ, (3, 6, nc)),
            _at(buf, T_DJQ, (3, nc)),
            _at(buf, T_PP, (3, nc)),
            _at(buf, T_QP, (3, nc)),
            _at(buf, T_O, (3, nc)),
            _at(buf, T_JO, (3, 6, nc)),
            _at(buf, T_DJO, (3, nc)),
            _at(buf, T_K, (8, 8, nc)),
            _at(buf, T_RHS, (8, nc)),
            _at(buf, T_I, (3, 3, nc)),
            _at(buf, T_V, (8, 3, nc)),
            _at(buf, T_A2, (2, 2, nc)),
            _at(buf, T_B2, (2, nc)),
            _at(buf, T_JI, (3, 6, nc)),
            _at(buf, T_KP, (2, nc)),
            _at(buf, T_DEP, (2, nc)),
            _at(buf, T_RHO, (3, nc)),
            _at(buf, T_S, (8, nc)),
            _at(buf, T_S3A, (3, nc)),
            _at(buf, T_S3B, (3, nc)),
            buf)


@numba.njit(cache=True, nogil=True)
def solve_tangent(A, b, TA, Tb):
    """`exact._solve` of A z = b (in place: b becomes z, A its factors), and the tangent
    Tb <- A^-1 (Tb - TA z) (C columns) by the same elimination. The value is `_solve`'s bit for bit
    (the same operations; the multipliers are kept below the diagonal, rows swapped with them).
    A singular system gives NaN, its tangent too."""
    n = b.shape[0]
    nc = Tb.shape[1]
    perm = np.empty(n, dtype=np.int64)
    for k in range(n):
        piv = k
        big = abs(A[k, k])
        for i in range(k + 1, n):
            if abs(A[i, k]) > big:
                big = abs(A[i, k])
                piv = i
        perm[k] = piv
        if piv != k:
            for j in range(n):
                tmp = A[k, j]
                A[k, j] = A[piv, j]
                A[piv, j] = tmp
            tmp = b[k]
            b[k] = b[piv]
            b[piv] = tmp
        if A[k, k] == 0.0:
            for i in range(n):
                b[i] = np.nan
                for c in range(nc):
                    Tb[i, c] = np.nan
            return
        inv = 1.0 / A[k, k]
        A[k, k] = inv
        for i in range(k + 1, n):
            f = A[i, k] * inv
            for j in range(k + 1, n):
                A[i, j] -= f * A[k, j]
            b[i] -= f * b[k]
            A[i, k] = f
    for k in range(n - 1, -1, -1):
        acc = b[k]
        for j in range(k + 1, n):
            acc -= A[k, j] * b[j]
        b[k] = acc * A[k, k]
    # the tangent's right-hand sides Tb - TA z, in the original row order, then P, L, U as above
    for i in range(n):
        for j in range(n):
            zj = b[j]
            for c in range(nc):
                Tb[i, c] -= TA[i, j, c] * zj
    for k in range(n):
        piv = perm[k]
        if piv != k:
            for c in range(nc):
                tmp = Tb[k, c]
                Tb[k, c] = Tb[piv, c]
                Tb[piv, c] = tmp
    for k in range(n):
        for i in range(k + 1, n):
            f = A[i, k]
            for c in range(nc):
                Tb[i, c] -= f * Tb[k, c]
    for k in range(n - 1, -1, -1):
        for j in range(k + 1, n):
            a = A[k, j]
            for c in range(nc):
                Tb[k, c] -= a * Tb[j, c]
        inv = A[k, k]
        for c in range(nc):
            Tb[k, c] *= inv


@numba.njit(cache=True, nogil=True)
def _point_jacobian_tangent(rho, Trho, R, TR, JO, TJO, Jw, TJw, J, TJ, Tcr):
    """exact._point_jacobian, J (3,6) = JO - R [rho x] Jw, and its tangent TJ (3,6,C); Tcr (3,C): scratch."""
    nc = TJ.shape[2]
    for k in range(6):
        c0 = rho[1] * Jw[2, k] - rho[2] * Jw[1, k]
        c1 = rho[2] * Jw[0, k] - rho[0] * Jw[2, k]
        c2 = rho[0] * Jw[1, k] - rho[1] * Jw[0, k]
        for i in range(3):
            acc = JO[i, k]
            acc -= R[i, 0] * c0
            acc -= R[i, 1] * c1
            acc -= R[i, 2] * c2
            J[i, k] = acc
        for c in range(nc):
            Tcr[0, c] = Trho[1, c] * Jw[2, k] + rho[1] * TJw[2, k, c] - Trho[2, c] * Jw[1, k] - rho[2] * TJw[1, k, c]
            Tcr[1, c] = Trho[2, c] * Jw[0, k] + rho[2] * TJw[0, k, c] - Trho[0, c] * Jw[2, k] - rho[0] * TJw[2, k, c]
            Tcr[2, c] = Trho[0, c] * Jw[1, k] + rho[0] * TJw[1, k, c] - Trho[1, c] * Jw[0, k] - rho[1] * TJw[0, k, c]
        for i in range(3):
            r0, r1, r2 = R[i, 0], R[i, 1], R[i, 2]
            for c in range(nc):
                TJ[i, k, c] = (TJO[i, k, c] - TR[i, 0, c] * c0 - TR[i, 1, c] * c1 - TR[i, 2, c] * c2
                               - r0 * Tcr[0, c] - r1 * Tcr[1, c] - r2 * Tcr[2, c])


@numba.njit(cache=True, nogil=True)
def _cross_tangent(a, Ta, b, Tb, out):
    """out (3, C) = the tangent of a x b (a, b (3), Ta, Tb (3, C))."""
    for c in range(out.shape[1]):
        out[0, c] = Ta[1, c] * b[2] + a[1] * Tb[2, c] - Ta[2, c] * b[1] - a[2] * Tb[1, c]
    for c in range(out.shape[1]):
        out[1, c] = Ta[2, c] * b[0] + a[2] * Tb[0, c] - Ta[0, c] * b[2] - a[0] * Tb[2, c]
    for c in range(out.shape[1]):
        out[2, c] = Ta[0, c] * b[1] + a[0] * Tb[1, c] - Ta[1, c] * b[0] - a[1] * Tb[0, c]


@numba.njit(cache=True, nogil=True)
def _point_bias_tangent(rho, Trho, R, TR, dJO, TdJO, dJw, TdJw, w, Tw, dJ, TdJ, wr, Twr, Ts1, Ts2):
    """exact._point_bias, dJ (3) = dJO + R (dJw x rho + w x (w x rho)), and its tangent TdJ (3,C);
    wr (3), Twr, Ts1, Ts2 (3,C): scratch."""
    nc = TdJ.shape[1]
    wr0 = w[1] * rho[2] - w[2] * rho[1]
    wr1 = w[2] * rho[0] - w[0] * rho[2]
    wr2 = w[0] * rho[1] - w[1] * rho[0]
    t0 = dJw[1] * rho[2] - dJw[2] * rho[1] + w[1] * wr2 - w[2] * wr1
    t1 = dJw[2] * rho[0] - dJw[0] * rho[2] + w[2] * wr0 - w[0] * wr2
    t2 = dJw[0] * rho[1] - dJw[1] * rho[0] + w[0] * wr1 - w[1] * wr0
    for i in range(3):
        acc = dJO[i]
        acc += R[i, 0] * t0
        acc += R[i, 1] * t1
        acc += R[i, 2] * t2
        dJ[i] = acc
    wr[0] = wr0
    wr[1] = wr1
    wr[2] = wr2
    _cross_tangent(w, Tw, rho, Trho, Twr)
    _cross_tangent(dJw, TdJw, rho, Trho, Ts1)
    _cross_tangent(w, Tw, wr, Twr, Ts2)
    for i in range(3):
        r0, r1, r2 = R[i, 0], R[i, 1], R[i, 2]
        for c in range(nc):
            TdJ[i, c] = (TdJO[i, c] + TR[i, 0, c] * t0 + TR[i, 1, c] * t1 + TR[i, 2, c] * t2
                         + r0 * (Ts1[0, c] + Ts2[0, c]) + r1 * (Ts1[1, c] + Ts2[1, c]) + r2 * (Ts1[2, c] + Ts2[2, c]))


@numba.njit(cache=True, nogil=True)
def state_kinematics_tangent(s, Ts, p, Tp, wk, tk):
    """exact.state_kinematics of the real state s (8) into wk (exact._work, float64), and the
    tangents of everything it fills into tk (`tangent_work`) for Ts (8, C), Tp (16, C)."""
    s, Ts, p, Tp = borrow(s), borrow(Ts), borrow(p), borrow(Tp)
    nc = Ts.shape[1]
    x, xd, R, Jw, dJw, w = wk[W_X], wk[W_XD], wk[W_R], wk[W_JW], wk[W_DJW], wk[W_W]
    JG, dJG, JP, dJP, JQ, dJQ, Pp, Qp = wk[W_JG], wk[W_DJG], wk[W_JP], wk[W_DJP], wk[W_JQ], wk[W_DJQ], wk[W_PP], wk[W_QP]
    O, JO, dJO = wk[W_O], wk[W_JO], wk[W_DJO]
    Tx, Txd, TR, TJw, TdJw, Tw = tk[T_X], tk[T_XD], tk[T_R], tk[T_JW], tk[T_DJW], tk[T_W]
    TJG, TdJG, TJP, TdJP, TJQ, TdJQ, TPp, TQp = tk[T_JG], tk[T_DJG], tk[T_JP], tk[T_DJP], tk[T_JQ], tk[T_DJQ], \
        tk[T_PP], tk[T_QP]
    TO, TJO, TdJO = tk[T_O], tk[T_JO], tk[T_DJO]
    kp = wk[W_KP]
    Tkp = tk[T_KP]
    kp[0] = p[0]
    kp[1] = p[1]
    for c in range(nc):
        Tkp[0, c] = Tp[0, c]
        Tkp[1, c] = Tp[1, c]
    dep = wk[W_B2]
    Tdep = tk[T_DEP]
    exact_dependent_tangent(s, kp, Ts, Tkp, dep, Tdep)   # reads rows 0-3
    x[0] = dep[0]
    x[5] = dep[1]
    for k in range(4):
        x[1 + k] = s[k]
        xd[1 + k] = s[4 + k]
    xd[0] = 0.0
    xd[5] = 0.0
    for c in range(nc):
        Tx[0, c] = Tdep[0, c]
        Tx[5, c] = Tdep[1, c]
        Txd[0, c] = 0.0
        Txd[5, c] = 0.0
        for k in range(4):
            Tx[1 + k, c] = Ts[k, c]
            Txd[1 + k, c] = Ts[4 + k, c]
    rho = wk[W_V][0]
    arm = wk[W_V][1]
    Trho = tk[T_RHO]
    Tsc = tk[T_S3A]
    Tsc2 = tk[T_S3B]
    # at R' = phi' = 0: O, JO, R, Jw and their tangents do not depend on the rates (dJO, dJw follow)
    exact_kinematics_tangent(x, xd, kp, Tx, Txd, Tkp, O, JO, dJO, R, Jw, dJw, TO, TJO, TdJO, TR, TJw, TdJw)
    rho[0] = 0.0
    rho[1] = -p[1]
    rho[2] = 0.0
    for c in range(nc):
        Trho[0, c] = 0.0
        Trho[1, c] = -Tp[1, c]
        Trho[2, c] = 0.0
    _point_jacobian_tangent(rho, Trho, R, TR, JO, TJO, Jw, TJw, JP, TJP, Tsc)
    rho[1] = p[1]
    for c in range(nc):
        Trho[1, c] = Tp[1, c]
    _point_jacobian_tangent(rho, Trho, R, TR, JO, TJO, Jw, TJw, JQ, TJQ, Tsc)
    for i in range(3):
        Pp[i] = O[i] - p[1] * R[i, 1]
        Qp[i] = O[i] + p[1] * R[i, 1]
        for c in range(nc):
            t = Tp[1, c] * R[i, 1] + p[1] * TR[i, 1, c]
            TPp[i, c] = TO[i, c] - t
            TQp[i, c] = TO[i, c] + t
    A2 = wk[W_A2]
    rhs = wk[W_B2]
    TA2 = tk[T_A2]
    Trhs = tk[T_B2]
    Tarm = tk[T_V][0]
    rhs[0] = 0.0
    rhs[1] = 0.0
    for c in range(nc):
        Trhs[0, c] = 0.0
        Trhs[1, c] = 0.0
    for n in range(2):
        J = JP if n == 0 else JQ
        TJ = TJP if n == 0 else TJQ
        for i in range(3):
            arm[i] = (Pp[i] if n == 0 else Qp[i])
        arm[1] += p[1] if n == 0 else -p[1]      # minus the upper hinge (0, -d, 0) or (0, d, 0)
        for i in range(3):
            for c in range(nc):
                Tarm[i, c] = TPp[i, c] if n == 0 else TQp[i, c]
        for c in range(nc):
            Tarm[1, c] += Tp[1, c] if n == 0 else -Tp[1, c]
        for col in range(2):
            k = 0 if col == 0 else 5
            acc = arm[0] * J[0, k]
            for i in range(1, 3):
                acc += arm[i] * J[i, k]
            A2[n, col] = acc
            for c in range(nc):
                t = 0.0
                for i in range(3):
                    t += Tarm[i, c] * J[i, k] + arm[i] * TJ[i, k, c]
                TA2[n, col, c] = t
        for k in range(1, 5):
            acc = arm[0] * J[0, k]
            for i in range(1, 3):
                acc += arm[i] * J[i, k]
            rhs[n] -= acc * xd[k]
            for c in range(nc):
                t = 0.0
                for i in range(3):
                    t += Tarm[i, c] * J[i, k] + arm[i] * TJ[i, k, c]
                Trhs[n, c] -= t * xd[k] + acc * Txd[k, c]
    solve_tangent(A2, rhs, TA2, Trhs)
    xd[0] = rhs[0]
    xd[5] = rhs[1]
    for c in range(nc):
        Txd[0, c] = Trhs[0, c]
        Txd[5, c] = Trhs[1, c]
    exact_kinematics_tangent(x, xd, kp, Tx, Txd, Tkp, O, JO, dJO, R, Jw, dJw, TO, TJO, TdJO, TR, TJw, TdJw)
    for i in range(3):
        w[i] = 0.0
        for k in range(6):
            w[i] += Jw[i, k] * xd[k]
        for c in range(nc):
            t = 0.0
            for k in range(6):
                t += TJw[i, k, c] * xd[k] + Jw[i, k] * Txd[k, c]
            Tw[i, c] = t
    wr = wk[W_V][2]
    Twr = tk[T_V][1]
    rho[0] = 0.0
    rho[1] = -p[1]
    rho[2] = 0.0
    for c in range(nc):
        Trho[0, c] = 0.0
        Trho[1, c] = -Tp[1, c]
        Trho[2, c] = 0.0
    _point_bias_tangent(rho, Trho, R, TR, dJO, TdJO, dJw, TdJw, w, Tw, dJP, TdJP, wr, Twr, Tsc, Tsc2)
    rho[1] = p[1]
    for c in range(nc):
        Trho[1, c] = Tp[1, c]
    _point_bias_tangent(rho, Trho, R, TR, dJO, TdJO, dJw, TdJw, w, Tw, dJQ, TdJQ, wr, Twr, Tsc, Tsc2)
    rho[0] = 0.0
    rho[1] = p[3]
    rho[2] = p[2]
    for c in range(nc):
        Trho[0, c] = 0.0
        Trho[1, c] = Tp[3, c]
        Trho[2, c] = Tp[2, c]
    _point_jacobian_tangent(rho, Trho, R, TR, JO, TJO, Jw, TJw, JG, TJG, Tsc)
    _point_bias_tangent(rho, Trho, R, TR, dJO, TdJO, dJw, TdJw, w, Tw, dJG, TdJG, wr, Twr, Tsc, Tsc2)


@numba.njit(cache=True, nogil=True)
def _law_tangent(v, d, c, Tv, Td, Tc, out):
    """out (C) = the tangent of equations._law(v, d, c) = -(d v|v| + c v)."""
    slope = -(2.0 * d * v * _sign(v) + c)
    q = -(v * v * _sign(v))
    for k in range(out.shape[0]):
        out[k] = slope * Tv[k] + q * Td[k] - v * Tc[k]


@numba.njit(cache=True, nogil=True)
def dynamics_tangent(s, Ts, p, Tp, fc, Tfc, wk, tk):
    """exact._dynamics: the exact accelerations wk's xdd (6) of the real state s (8), the values
    bit for bit, and their tangent tk's T_XDD (6, C) for Ts (8, C), Tp (16, C), Tfc (N_FORCING, C)."""
    s, Ts, p, Tp, fc, Tfc = borrow(s), borrow(Ts), borrow(p), borrow(Tp), borrow(fc), borrow(Tfc)
    nc = Ts.shape[1]
    state_kinematics_tangent(s, Ts, p, Tp, wk, tk)
    xd, xdd, R, Jw, dJw, w = wk[W_XD], wk[W_XDD], wk[W_R], wk[W_JW], wk[W_DJW], wk[W_W]
    JG, dJG, JP, dJP, JQ, dJQ, Pp, Qp = wk[W_JG], wk[W_DJG], wk[W_JP], wk[W_DJP], wk[W_JQ], wk[W_DJQ], wk[W_PP], wk[W_QP]
    Txd, Txdd, TR, TJw, TdJw, Tw = tk[T_XD], tk[T_XDD], tk[T_R], tk[T_JW], tk[T_DJW], tk[T_W]
    TJG, TdJG, TJP, TdJP, TJQ, TdJQ, TPp, TQp = tk[T_JG], tk[T_DJG], tk[T_JP], tk[T_DJP], tk[T_JQ], tk[T_DJQ], \
        tk[T_PP], tk[T_QP]
    g = p[4]
    mk = p[11]
    mg = p[12]
    I = wk[W_I]
    TI = tk[T_I]
    I[0, 0] = p[5]
    I[1, 1] = p[6]
    I[2, 2] = p[7]
    I[0, 1] = I[1, 0] = -p[8]
    I[0, 2] = I[2, 0] = -p[9]
    I[1, 2] = I[2, 1] = -p[10]
    for c in range(nc):
        TI[0, 0, c] = Tp[5, c]
        TI[1, 1, c] = Tp[6, c]
        TI[2, 2, c] = Tp[7, c]
        TI[0, 1, c] = TI[1, 0, c] = -Tp[8, c]
        TI[0, 2, c] = TI[2, 0, c] = -Tp[9, c]
        TI[1, 2, c] = TI[2, 1, c] = -Tp[10, c]
    V = wk[W_V]
    TV = tk[T_V]
    Iw, Ia, gyro, vB, FI, arm = V[0], V[1], V[2], V[3], V[4], V[5]
    TIw, TIa, Tgyro, TvB, TFI, Tarm = TV[0], TV[1], TV[2], TV[3], TV[4], TV[5]
    acc_c = tk[T_S][6]
    acc2_c = tk[T_S][7]
    for i in range(3):
        Iw[i] = 0.0
        Ia[i] = 0.0
        vB[i] = 0.0
    for i in range(3):
        for j in range(3):
            Iw[i] += I[i, j] * w[j]
            Ia[i] += I[i, j] * dJw[j]
    for i in range(3):
        for c in range(nc):
            TIw[i, c] = 0.0
            TIa[i, c] = 0.0
        for j in range(3):
            Iij, wj, aj = I[i, j], w[j], dJw[j]
            for c in range(nc):
                TIw[i, c] += TI[i, j, c] * wj + Iij * Tw[j, c]
                TIa[i, c] += TI[i, j, c] * aj + Iij * TdJw[j, c]
    # I dJw + w x I w
    gyro[0] = Ia[0] + w[1] * Iw[2] - w[2] * Iw[1]
    gyro[1] = Ia[1] + w[2] * Iw[0] - w[0] * Iw[2]
    gyro[2] = Ia[2] + w[0] * Iw[1] - w[1] * Iw[0]
    _cross_tangent(w, Tw, Iw, TIw, Tgyro)
    for k in range(3):
        for c in range(nc):
            Tgyro[k, c] += TIa[k, c]
    # damping of eq. (4) at the c.g., body axes: v_B = R^T (JG x')
    vG = V[6]
    TvG = TV[6]
    for j in range(3):
        acc = 0.0 * g
        for k in range(6):
            acc += JG[j, k] * xd[k]
        vG[j] = acc
        for c in range(nc):
            TvG[j, c] = 0.0
        for k in range(6):
            a, b = xd[k], JG[j, k]
            for c in range(nc):
                TvG[j, c] += TJG[j, k, c] * a + b * Txd[k, c]
    for i in range(3):
        for j in range(3):
            vB[i] += R[j, i] * vG[j]
        for c in range(nc):
            TvB[i, c] = 0.0
        for j in range(3):
            a, b = vG[j], R[j, i]
            for c in range(nc):
                TvB[i, c] += TR[j, i, c] * a + b * TvG[j, c]
    fx = _law(vB[0], fc[0], fc[4])
    fy = _law(vB[1], fc[1], fc[5])
    fn = _law(w[2], fc[2], fc[6])
    fm = _law(w[1], fc[3], fc[7])
    Tf = TV[7]          # the tangents of fx, fy, fn (rows 0-2) ...
    Tfm = tk[T_RHO][0]  # ... and of fm (the point offset's tangent is not needed any more)
    _law_tangent(vB[0], fc[0], fc[4], TvB[0], Tfc[0], Tfc[4], Tf[0])
    _law_tangent(vB[1], fc[1], fc[5], TvB[1], Tfc[1], Tfc[5], Tf[1])
    _law_tangent(w[2], fc[2], fc[6], Tw[2], Tfc[2], Tfc[6], Tf[2])
    _law_tangent(w[1], fc[3], fc[7], Tw[1], Tfc[3], Tfc[7], Tfm)
    for i in range(3):
        FI[i] = R[i, 0] * fx + R[i, 1] * fy
        r0, r1 = R[i, 0], R[i, 1]
        for c in range(nc):
            TFI[i, c] = TR[i, 0, c] * fx + r0 * Tf[0, c] + TR[i, 1, c] * fy + r1 * Tf[1, c]
    K = wk[W_K]
    rhs = wk[W_RHS]
    TK = tk[T_K]
    Trhs = tk[T_RHS]
    for i in range(8):
        rhs[i] = 0.0
        for c in range(nc):
            Trhs[i, c] = 0.0
        for j in range(8):
            K[i, j] = 0.0
            for c in range(nc):
                TK[i, j, c] = 0.0
    # the mass matrix JG^T JG + mk (JP^T JP + JQ^T JQ) + Jw^T I Jw: symmetric, with I Jw once
    IJw = wk[W_JI]
    TIJw = tk[T_JI]
    for i in range(3):
        for k in range(6):
            acc = 0.0 * g
            for j in range(3):
                acc += I[i, j] * Jw[j, k]
            IJw[i, k] = acc
            for c in range(nc):
                TIJw[i, k, c] = 0.0
            for j in range(3):
                a, b = Jw[j, k], I[i, j]
                for c in range(nc):
                    TIJw[i, k, c] += TI[i, j, c] * a + b * TJw[j, k, c]
    for a_ in range(6):
        for b_ in range(a_, 6):
            acc = 0.0 * g
            arms = 0.0 * g
            for i in range(3):
                acc += JG[i, a_] * JG[i, b_] + Jw[i, a_] * IJw[i, b_]
                arms += JP[i, a_] * JP[i, b_] + JQ[i, a_] * JQ[i, b_]
            acc += mk * arms
            K[a_, b_] = acc
            K[b_, a_] = acc
            for c in range(nc):
                acc_c[c] = Tp[11, c] * arms
                acc2_c[c] = 0.0
            for i in range(3):
                ga, gb, wa, jb = JG[i, a_], JG[i, b_], Jw[i, a_], IJw[i, b_]
                pa, pb, qa, qb = JP[i, a_], JP[i, b_], JQ[i, a_], JQ[i, b_]
                for c in range(nc):
                    acc_c[c] += (TJG[i, a_, c] * gb + ga * TJG[i, b_, c] + TJw[i, a_, c] * jb + wa * TIJw[i, b_, c])
                    acc2_c[c] += (TJP[i, a_, c] * pb + pa * TJP[i, b_, c] + TJQ[i, a_, c] * qb + qa * TJQ[i, b_, c])
            for c in range(nc):
                t = acc_c[c] + mk * acc2_c[c]
                TK[a_, b_, c] = t
                TK[b_, a_, c] = t
    for a_ in range(6):
        bias = 0.0 * g
        for i in range(3):
            bias += JG[i, a_] * dJG[i] + Jw[i, a_] * gyro[i] + mk * (JP[i, a_] * dJP[i] + JQ[i, a_] * dJQ[i])
        bias -= g * (JG[2, a_] + mg * (JP[2, a_] + JQ[2, a_]))
        Q = Jw[1, a_] * fm + Jw[2, a_] * fn
        for i in range(3):
            Q += JG[i, a_] * FI[i]
        rhs[a_] = Q - bias
        # its tangent: Trhs = TQ - Tbias
        arm_b = 0.0 * g
        for i in range(3):
            arm_b += JP[i, a_] * dJP[i] + JQ[i, a_] * dJQ[i]
        z = JG[2, a_] + mg * (JP[2, a_] + JQ[2, a_])
        zp = JP[2, a_] + JQ[2, a_]
        w1, w2 = Jw[1, a_], Jw[2, a_]
        for c in range(nc):
            acc_c[c] = (-Tp[11, c] * arm_b + Tp[4, c] * z + g * (TJG[2, a_, c] + Tp[12, c] * zp
                        + mg * (TJP[2, a_, c] + TJQ[2, a_, c]))
                        + TJw[1, a_, c] * fm + w1 * Tfm[c] + TJw[2, a_, c] * fn + w2 * Tf[2, c])
        for i in range(3):
            ga, wa, pa, qa = JG[i, a_], Jw[i, a_], JP[i, a_], JQ[i, a_]
            dg, gy, dp_, dq, fi = dJG[i], gyro[i], dJP[i], dJQ[i], FI[i]
            for c in range(nc):
                acc_c[c] += (TJG[i, a_, c] * (fi - dg) + ga * (TFI[i, c] - TdJG[i, c]) - TJw[i, a_, c] * gy
                             - wa * Tgyro[i, c]
                             - mk * (TJP[i, a_, c] * dp_ + pa * TdJP[i, c] + TJQ[i, a_, c] * dq + qa * TdJQ[i, c]))
        for c in range(nc):
            Trhs[a_, c] = acc_c[c]
    th = np.tanh(xd[2] / fc[9])
    rhs[2] -= p[0] * fc[8] * th
    sech2 = 1.0 - th * th
    for c in range(nc):
        dth = sech2 * (Txd[2, c] / fc[9] - xd[2] * Tfc[9, c] / (fc[9] * fc[9]))
        Trhs[2, c] -= Tp[0, c] * fc[8] * th + p[0] * Tfc[8, c] * th + p[0] * fc[8] * dth
    # constraints
    for n in range(2):
        J = JP if n == 0 else JQ
        dJ = dJP if n == 0 else dJQ
        TJ = TJP if n == 0 else TJQ
        TdJ = TdJP if n == 0 else TdJQ
        for i in range(3):
            arm[i] = (Pp[i] if n == 0 else Qp[i])
        arm[1] += p[1] if n == 0 else -p[1]
        for i in range(3):
            for c in range(nc):
                Tarm[i, c] = TPp[i, c] if n == 0 else TQp[i, c]
        for c in range(nc):
            Tarm[1, c] += Tp[1, c] if n == 0 else -Tp[1, c]
        v2 = 0.0 * g
        ad = 0.0 * g
        for i in range(3):
            vi = 0.0 * g
            for k in range(6):
                vi += J[i, k] * xd[k]
            v2 += vi * vi
            ad += arm[i] * dJ[i]
            # -2 (2 vi Tvi + Tarm dJ + arm TdJ), Tvi = TJ xd + J Txd
            for c in range(nc):
                acc_c[c] = 0.0
            for k in range(6):
                a, b = xd[k], J[i, k]
                for c in range(nc):
                    acc_c[c] += TJ[i, k, c] * a + b * Txd[k, c]
            ai, di = arm[i], dJ[i]
            for c in range(nc):
                Trhs[6 + n, c] -= 2.0 * (2.0 * vi * acc_c[c] + Tarm[i, c] * di + ai * TdJ[i, c])
        for k in range(6):
            acc = 0.0 * g
            for i in range(3):
                acc += 2.0 * arm[i] * J[i, k]
            K[6 + n, k] = acc
            K[k, 6 + n] = acc
            j0, j1, j2 = J[0, k], J[1, k], J[2, k]
            a0, a1, a2 = arm[0], arm[1], arm[2]
            for c in range(nc):
                t = 2.0 * (Tarm[0, c] * j0 + Tarm[1, c] * j1 + Tarm[2, c] * j2
                           + a0 * TJ[0, k, c] + a1 * TJ[1, k, c] + a2 * TJ[2, k, c])
                TK[6 + n, k, c] = t
                TK[k, 6 + n, c] = t
        rhs[6 + n] = -2.0 * (v2 + ad)
    solve_tangent(K, rhs, TK, Trhs)
    for k in range(6):
        xdd[k] = rhs[k]
        for c in range(nc):
            Txdd[k, c] = Trhs[k, c]
