"""The rig's damping law, eq. (4), and output equation, eq. (6): each written once, its derivative beside it.

Every propagation and observation of the linear family calls these compiled functions: the
estimator's complex-step batches (complex128), its tangent-linear sensitivities (float64, with the
derivatives beside the values) and the simulator (float64). They are generic in the number type, so
one text serves both arithmetics.

Damping, eq. (4), with optional linear (viscous) terms, per unit aircraft mass::

    f(v) = -(d v|v| + c v),      df/dv = -(2 d |v| + c),   df/dd = -v|v|,   df/dc = -v
    V_X, V_Y = jac q'            c.g. velocity along X_B, Y_B (first order) [m/s]
    w = jac^T [f_X(V_X), f_Y(V_Y)] + [0, 0, f_N(psi'), f_M(theta')]       generalized forces

(v|v| = v v sign(v) is continuously differentiable, so the derivative is exact at v = 0 too; the
sign is that of the real part, so complex steps pass through).

Output, eq. (6): rates and specific forces at the IMU, in F_M::

    omega_B = (0, theta', psi')                                    [rad/s]
    f_B     = ( R_o sigma'' + z_M theta'' - y_M psi'' + g theta,
               -R_l tau''  + x_M psi'',
               -x_M theta'' - g )                                   [m/s^2]
    y       = [C_MB omega_B + b_omega ;  C_MB f_B + b_f],   q'' = A q + M^-1 w

i.e. the acceleration of the IMU point O + rho_M (O's acceleration plus alpha x rho_M) minus gravity,
in F_M, at first order; the lateral sway uses its effective length R_l.
"""
from __future__ import annotations

import numba
import numpy as np

# --------------------------------------------------------------------------- names of eqs. (3)-(6)

STATES: tuple[str, ...] = ("sigma", "tau", "psi", "theta")
"""Generalized coordinates q of eq. (3) [rad]; the state of eq. (5) is x = [q, q']."""
INITIAL_STATE: tuple[str, ...] = tuple(f"{s}_0" for s in STATES) + tuple(f"{s}_dot_0" for s in STATES)
DAMPING: tuple[str, ...] = ("dX", "dY", "dN", "dM", "cX", "cY", "cN", "cM")
"""Coefficients of eq. (4) in the order the kernels read them: quadratic d_X/m, d_Y/m [1/m],
d_N/m, d_M/m [m^2]; linear c_X, c_Y [1/s], c_N, c_M [m^2/s]."""
STRUCTURE: tuple[str, ...] = ("r", "e", "Iy_B", "Iz_B", "Iyz_B", "R_l")
"""The parameters that shape F and G of eq. (5)."""
DYNAMICS: tuple[str, ...] = STRUCTURE + DAMPING + INITIAL_STATE
"""Every parameter that shapes the trajectory; the others shape only the outputs."""
OUTPUT_POSITION: tuple[str, ...] = ("x_M", "y_M", "z_M")
OUTPUT_ROTATION: tuple[str, ...] = ("rho_x_M", "rho_y_M", "rho_z_M")
OUTPUT_BIAS: tuple[str, ...] = tuple(f"bias_{k}" for k in ("p", "q", "r", "ax", "ay", "az"))


TANGENT_MATH = {"contract", "reassoc", "nsz", "arcp"}
"""LLVM fast-math flags of the tangent columns' products (`_qdd_tangent` here, `_mm_844`, `_mm_4`
and `_forcing_add` of station.model.tangent: fused multiply-adds, reassociated and vectorised sums;
never 'nnan'/'ninf', so a diverging fit still sees its NaN and inf). Only these helpers carry them:
`propagate_tangent` and `observe_tangent`, which also compute the nominal trajectory and outputs,
are strict, so y0 is the complex-step path's bit for bit (tests/test_tangent.py) and S differs
from strict arithmetic's by rounding. The tangent kernel went from 1.20 to 0.96 ms for a 30 s swing
on this project's machine; the whole kernel under the flags gained no more and moved y0 by 1.8e-15."""


# --------------------------------------------------------------------------- eq. (4)

@numba.njit(cache=True)
def _sign(v):
    """Sign of the real part: +1 at 0 (complex-step safe)."""
    return 1.0 if v.real >= 0 else -1.0


@numba.njit(cache=True)
def _law(v, d, c):
    """f(v) = -(d v|v| + c v): the damping force per unit mass of one velocity component."""
    return -(d * (v * v * _sign(v)) + c * v)


@numba.njit(cache=True)
def _law_slope(v, d, c):
    """df/dv = -(2 d |v| + c)."""
    return -(2.0 * d * v * _sign(v) + c)


@numba.njit(cache=True)
def _forces(x, jac, dc):
    """(V_X, V_Y, f_X, f_Y, f_N, f_M) for the state x (8,): c.g. velocities and damping forces."""
    vx = jac[0, 0] * x[4]
    vy = jac[1, 0] * x[4]
    for k in range(1, 4):
        vx += jac[0, k] * x[4 + k]
        vy += jac[1, k] * x[4 + k]
    return (vx, vy, _law(vx, dc[0], dc[4]), _law(vy, dc[1], dc[5]),
            _law(x[6], dc[2], dc[6]), _law(x[7], dc[3], dc[7]))


@numba.njit(cache=True)
def damping(x, jac, dc, w):
    """Eq. (4): the generalized damping force per unit mass w (4,) for the state x (8,).

    jac (2, 4): rows map q' to the c.g. velocity along X_B and Y_B [m/s]
    dc (8,): coefficients in the order of DAMPING
    """
    _, _, fx, fy, fn, fm = _forces(x, jac, dc)
    for k in range(4):
        w[k] = jac[0, k] * fx + jac[1, k] * fy
    w[2] += fn
    w[3] += fm


@numba.njit(cache=True)
def damping_tangent(x, dx, jac, dc, djac, ddc, w, dw, dvx, dvy):
    """`damping` for the real state x (8,) and its tangent dw (4, C) for state tangents dx (8, C)
    (only rows 4..7, the rates, are read).

    Columns c < djac.shape[0] are structure columns and also carry djac[c] (2, 4); every column c
    carries ddc[:, c] (8,), the derivative of the damping coefficients dc. dvx, dvy (C,): scratch.
    """
    damping(x, jac, dc, w)
    vx, vy, fx, fy, fn, fm = _forces(x, jac, dc)
    pr = x[6]
    qr = x[7]
    ax = vx * vx * _sign(vx)
    ay = vy * vy * _sign(vy)
    an = pr * pr * _sign(pr)
    am = qr * qr * _sign(qr)
    gx = _law_slope(vx, dc[0], dc[4])
    gy = _law_slope(vy, dc[1], dc[5])
    gn = _law_slope(pr, dc[2], dc[6])
    gm = _law_slope(qr, dc[3], dc[7])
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
def damping_forces(xs, jac, dc):
    """Eq. (4) along trajectories: w (B, N, 4) for states xs (B, N, 8), jac (B, 2, 4), dc (B, 8)."""
    nb, n = xs.shape[0], xs.shape[1]
    w = np.empty((nb, n, 4), dtype=xs.dtype)
    for b in range(nb):
        for i in range(n):
            damping(xs[b, i], jac[b], dc[b], w[b, i])
    return w


# --------------------------------------------------------------------------- eq. (6)

@numba.njit(cache=True)
def observe_sample(x, w, A, Minv, pos, R_l, c_mb, bias, R_o, g, qdd, ob, fb, y):
    """Eq. (6) at one sample: y (6,) in F_M from the state x (8,) and damping force w (4,).

    A = -M^-1 K, Minv = M^-1 (4, 4); pos = (x_M, y_M, z_M) [m]; c_mb (3, 3); bias (6,);
    qdd (4,), ob (3,), fb (3,): filled with q'', omega_B and f_B (scratch the tangent reads).
    """
    xm, ym, zm = pos[0], pos[1], pos[2]
    for i in range(4):
        acc = A[i, 0] * x[0] + Minv[i, 0] * w[0]
        for j in range(1, 4):
            acc += A[i, j] * x[j] + Minv[i, j] * w[j]
        qdd[i] = acc
    ob[0] = 0.0
    ob[1] = x[7]
    ob[2] = x[6]
    fb[0] = R_o * qdd[0] + zm * qdd[3] - ym * qdd[2] + g * x[3]
    fb[1] = -R_l * qdd[1] + xm * qdd[2]
    fb[2] = -xm * qdd[3] - g
    to_imu_axes(c_mb, bias, ob, fb, y)


@numba.njit(cache=True)
def imu_dcm(rho, nominal):
    """C_MB = exp(-[rho x]) C_MB(nominal) (B, 3, 3) for rotation vectors rho (B, 3) [rad], complex
    (complex-step members) or real: station.frames.small_rotation's Taylor series, summed member by
    member to the same precision, compiled (the estimator evaluates it once per pass, its numpy form
    took 0.4 ms of a 3.4 ms sensitivity pass). nominal (3, 3): the rig file's orientation. The numpy
    form stays the reference for the recorder, the viewer and the reports, which load no numba;
    tests/test_equations.py holds the two to rounding, complex steps included."""
    nb = rho.shape[0]
    out = np.empty((nb, 3, 3), dtype=rho.dtype)
    k = np.empty((3, 3), dtype=rho.dtype)
    term = np.empty((3, 3), dtype=rho.dtype)
    nxt = np.empty((3, 3), dtype=rho.dtype)
    ser = np.empty((3, 3), dtype=rho.dtype)
    for b in range(nb):
        rx, ry, rz = rho[b, 0], rho[b, 1], rho[b, 2]
        # k = -[rho x]
        k[0, 0] = 0.0
        k[0, 1] = rz
        k[0, 2] = -ry
        k[1, 0] = -rz
        k[1, 1] = 0.0
        k[1, 2] = rx
        k[2, 0] = ry
        k[2, 1] = -rx
        k[2, 2] = 0.0
        for i in range(3):
            for j in range(3):
                term[i, j] = 1.0 if i == j else 0.0
                ser[i, j] = term[i, j]
        for n in range(1, 30):
            big_re = 0.0
            big_im = 0.0
            out_im = 0.0
            for i in range(3):
                for j in range(3):
                    acc = term[i, 0] * k[0, j]
                    for m in range(1, 3):
                        acc += term[i, m] * k[m, j]
                    nxt[i, j] = acc / n
            for i in range(3):
                for j in range(3):
                    term[i, j] = nxt[i, j]
                    ser[i, j] = ser[i, j] + term[i, j]
                    big_re = max(big_re, abs(term[i, j].real))
                    big_im = max(big_im, abs(term[i, j].imag))
                    out_im = max(out_im, abs(ser[i, j].imag))
            if big_re < 1e-17 and big_im <= 1e-17 * out_im:
                break
        for i in range(3):
            for j in range(3):
                acc = ser[i, 0] * nominal[0, j]
                for m in range(1, 3):
                    acc += ser[i, m] * nominal[m, j]
                out[b, i, j] = acc
    return out


@numba.njit(cache=True)
def to_imu_axes(c_mb, bias, omega, f, y):
    """The last step of eq. (6), shared with the exact model: y = [C_MB omega_B; C_MB f_B] + bias.

    c_mb (3, 3) F_B -> F_M; bias (6,) [rad/s, m/s^2]; omega (3,) body rates [rad/s] and f (3,)
    specific force [m/s^2] in F_B; y (6,) filled in F_M.
    """
    for i in range(3):
        acc_w = bias[i]
        acc_f = bias[3 + i]
        for j in range(3):
            acc_w += c_mb[i, j] * omega[j]
            acc_f += c_mb[i, j] * f[j]
        y[i] = acc_w
        y[3 + i] = acc_f


@numba.njit(cache=True)
def observe(xs, member, A, Minv, jac, dc, pos, R_l, c_mb, bias, R_o, g):
    """Eq. (6) for states xs (K, N, 8); batch member b reads trajectory member[b].

    Per member b: A, Minv (B,4,4), jac (B,2,4), dc (B,8), pos (B,3), R_l (B,), c_mb (B,3,3),
    bias (B,6), R_o (B,). Returns y (B, N, 6) in F_M [rad/s, m/s^2], of xs's number type.
    """
    nb = member.shape[0]
    n_s = xs.shape[1]
    y = np.empty((nb, n_s, 6), dtype=xs.dtype)
    w = np.empty(4, dtype=xs.dtype)
    qdd = np.empty(4, dtype=xs.dtype)
    ob = np.empty(3, dtype=xs.dtype)
    fb = np.empty(3, dtype=xs.dtype)
    for b in range(nb):
        for n in range(n_s):
            x = xs[member[b], n]
            damping(x, jac[b], dc[b], w)
            observe_sample(x, w, A[b], Minv[b], pos[b], R_l[b], c_mb[b], bias[b], R_o[b], g, qdd, ob, fb, y[b, n])
    return y


@numba.njit(cache=True, fastmath=TANGENT_MATH)
def _qdd_tangent(dqdd, A, Minv, dx, dw):
    """dqdd[:, c] = A dx[:4, c] + M^-1 dw[:, c] for the C = dw.shape[1] propagated columns (the
    tangent of q'' = A q + M^-1 w): each row's eight coefficients held, one loop along the columns."""
    nc = dw.shape[1]
    for i in range(4):
        a0, a1, a2, a3 = A[i, 0], A[i, 1], A[i, 2], A[i, 3]
        m0, m1, m2, m3 = Minv[i, 0], Minv[i, 1], Minv[i, 2], Minv[i, 3]
        for c in range(nc):
            dqdd[i, c] = (((a0 * dx[0, c] + a1 * dx[1, c]) + (a2 * dx[2, c] + a3 * dx[3, c]))
                          + ((m0 * dw[0, c] + m1 * dw[1, c]) + (m2 * dw[2, c] + m3 * dw[3, c])))


@numba.njit(cache=True, nogil=True)
def observe_tangent(x, dx, A, Minv, jac, dc, dA, dMinv, djac, ddc, pos, R_l, c_mb, bias, R_o, g,
                    dpos, dR_l, dc_mb, dbias, dest):
    """Eq. (6) at the samples, as `observe`, and its tangent.

    x (N,8) and dx (N,8,P): states and their tangents along the P propagated columns (structure
    columns first, S = dA.shape[0] of them, with dA, dMinv, djac (S,...)); ddc (8,P).
    The T >= P output columns carry dpos (3,T), dR_l (T,), dc_mb (T,3,3), dbias (6,T) (the
    columns c >= P have dx = 0). Returns y (N,6) and dy (6,T,N) in F_M [rad/s, m/s^2], channel
    first (each channel's sensitivities contiguous, as the moments and the coloured term take
    them), column c's derivative in dy[:, dest[c]] (dest (T,): the caller's order of the parameters).
    """
    n_s = x.shape[0]
    npc = dx.shape[2]
    ns = dA.shape[0]
    nt = dR_l.shape[0]
    y = np.empty((n_s, 6))
    dy = np.empty((6, nt, n_s))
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
    rot = np.zeros(nt, dtype=np.bool_)
    for c in range(nt):
        for i in range(3):
            for j in range(3):
                if dc_mb[c, i, j] != 0.0:
                    rot[c] = True
    for n in range(n_s):
        xn = x[n]
        dxn = dx[n]
        damping_tangent(xn, dxn, jac, dc, djac, ddc, w, dw, dvx, dvy)
        observe_sample(xn, w, A, Minv, pos, R_l, c_mb, bias, R_o, g, qdd, ob, fb, y[n])
        _qdd_tangent(dqdd, A, Minv, dxn, dw)
        for c in range(ns):
            for i in range(4):
                acc = 0.0
                for j in range(4):
                    acc += dA[c, i, j] * xn[j] + dMinv[c, i, j] * w[j]
                dqdd[i, c] += acc
        for c in range(npc):
            dob[1, c] = dxn[7, c]
            dob[2, c] = dxn[6, c]
        for c in range(nt):
            dfb[0, c] = (R_o * dqdd[0, c] + zm * dqdd[3, c] - ym * dqdd[2, c] + g * (dxn[3, c] if c < npc else 0.0)
                         + dpos[2, c] * qdd[3] - dpos[1, c] * qdd[2])
            dfb[1, c] = -R_l * dqdd[1, c] - dR_l[c] * qdd[1] + xm * dqdd[2, c] + dpos[0, c] * qdd[2]
            dfb[2, c] = -xm * dqdd[3, c] - dpos[0, c] * qdd[3]
        for c in range(nt):
            d = dest[c]
            for i in range(3):
                dw_ = dbias[i, c]
                df_ = dbias[3 + i, c]
                if rot[c]:   # an orientation column: C_MB's own derivative too
                    for j in range(3):
                        dw_ += c_mb[i, j] * dob[j, c] + dc_mb[c, i, j] * ob[j]
                        df_ += c_mb[i, j] * dfb[j, c] + dc_mb[c, i, j] * fb[j]
                else:        # dc_mb[c] = 0: the same sums without its zero terms
                    for j in range(1, 3):
                        dw_ += c_mb[i, j] * dob[j, c]
                    for j in range(3):
                        df_ += c_mb[i, j] * dfb[j, c]
                dy[i, d, n] = dw_
                dy[3 + i, d, n] = df_
    return y, dy
