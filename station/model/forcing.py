"""Generalized forces beyond eq. (4): Coulomb friction of the lateral hinges and the exact nonlinear terms.

The linear family integrates x' = F x + G n(x) (eq. (5)) with n the generalized force per unit
mass. For the paper's model n = w, the damping of eq. (4) (station.model.equations.damping). The
extensions add, per batch member, with the coefficient vector g (layout GENERAL below):

    lateral-friction      n_tau += -R_o mu_l tanh(tau' / TAU_EPS)              (station.model.exact)
    nonlinear-kinematics  n += kappa M r(x),  r = q''_exact(x) - q''_lin,R_o(x)

r is the part of the exact accelerations (station.model.exact, with the damping of eq. (4) and the
friction in their exact kinematic form) that the linearisation about rest leaves out:
q''_lin,R_o = A_o q + M_o^-1 w_o is eq. (3) of the same rig with the lateral length R_o (ball
hinges) and w_o the damping and friction as above, so that at kappa = 1 the model is linear part +
exact remainder, and with R_l = R_o exactly the exact dynamics. The outputs get the
same treatment: y = y_lin + kappa (y_exact - y_lin,R_o), eq. (6) plus the exact output's remainder.
kappa = 0 is the linear model (its own arithmetic: the branch is not taken).
"""
from __future__ import annotations

import numba
import numpy as np

from .complexstep import ctanh
from .equations import damping, observe_sample
from .exact import (N_FORCING, TAU_EPS, W_A2, W_B2, W_DJP, W_DJQ, W_J24, W_JP, W_JQ, W_PP, W_QP, W_V, W_V4,
                    W_XD, W_XDD, _dynamics, _solve, _work, imu_at, state_kinematics)
from .unmanaged import borrow

# layout of the per-member coefficient vector g (constants travel in it, not as compiled globals:
# numba's cache would keep another module's old value)
G_R_O, G_MU, G_KAPPA, G_EPS = 0, 1, 2, 3
G_M = 4                  # M (4x4), row-major, the model's mass matrix of eq. (3)
G_AO = G_M + 16          # A_o = -M_o^-1 K_o (4x4)
G_MINVO = G_AO + 16      # M_o^-1 (4x4)
G_JACO = G_MINVO + 16    # jac_o (2x4)
G_P = G_JACO + 8         # exact parameters (16), station.model.exact.EXACT_PARAMETERS
G_FC = G_P + 16          # exact forcing coefficients (N_FORCING): eq. (4)'s, then mu_l
G_LEN = G_FC + N_FORCING
"""Length of g."""


def pack(R_o, mu, kappa, M, A_o, Minv_o, jac_o, p, fc) -> np.ndarray:
    """The coefficient vectors g (B, G_LEN) of a batch (complex): R_o [m], mu_l [m/s^2], kappa [-]
    (B,); M, A_o, Minv_o (B,4,4); jac_o (B,2,4); p (B,16); fc (B,N_FORCING)."""
    nb = M.shape[0]
    g = np.zeros((nb, G_LEN), dtype=np.complex128)
    g[:, G_R_O] = R_o
    g[:, G_MU] = mu
    g[:, G_KAPPA] = kappa
    g[:, G_EPS] = TAU_EPS
    g[:, G_M:G_AO] = M.reshape(nb, 16)
    g[:, G_AO:G_MINVO] = A_o.reshape(nb, 16)
    g[:, G_MINVO:G_JACO] = Minv_o.reshape(nb, 16)
    g[:, G_JACO:G_P] = jac_o.reshape(nb, 8)
    g[:, G_P:G_FC] = p
    g[:, G_FC:] = fc
    return g


@numba.njit(cache=True)
def _exact_remainder(x, jac, dc, g, r, wk):
    """r (4) = q''_exact(x) - q''_lin,R_o(x); wk's xdd (6): the exact x'' (filled; wk: exact._work)."""
    p = g[G_P:G_FC]
    fc = g[G_FC:]
    _dynamics(x, p, fc, wk)
    xdd = wk[W_XDD]
    wo = wk[W_V4][0]
    jac_o = wk[W_J24]
    for i in range(2):
        for k in range(4):
            jac_o[i, k] = g[G_JACO + 4 * i + k]
    damping(x, jac_o, dc, wo)
    wo[1] -= g[G_R_O] * g[G_MU] * ctanh(x[5] / g[G_EPS])   # the friction as the linear model has it
    for i in range(4):
        acc = xdd[1 + i]
        for j in range(4):
            acc -= g[G_AO + 4 * i + j] * x[j] + g[G_MINVO + 4 * i + j] * wo[j]
        r[i] = acc


@numba.njit(cache=True, nogil=True)
def remainder(x, jac, dc, g, r, wk):
    """r (4) = q''_exact(x) - q''_lin,R_o(x) if kappa != 0 (else zeros): the exact remainder
    (wk: the work arrays of station.model.exact._work, reused from step to step)."""
    if g[G_KAPPA] != 0:
        _exact_remainder(x, jac, dc, g, r, wk)
    else:
        for i in range(4):
            r[i] = 0.0


@numba.njit(cache=True, nogil=True)
def general_with(x, g, r, n):
    """Add the friction at x (8) and kappa M r (the remainder r given) to n (4)."""
    n[1] -= g[G_R_O] * g[G_MU] * ctanh(x[5] / g[G_EPS])
    kappa = g[G_KAPPA]
    if kappa != 0:
        for i in range(4):
            acc = 0.0 * kappa
            for j in range(4):
                acc += g[G_M + 4 * i + j] * r[j]
            n[i] += kappa * acc


@numba.njit(cache=True, nogil=True)
def general(x, jac, dc, g, n, wk):
    """Add the extensions' generalized forces to n (4), which holds eq. (4)'s damping of x (8)."""
    r = wk[W_V4][1]
    remainder(x, jac, dc, g, r, wk)
    general_with(x, g, r, n)


@numba.njit(cache=True)
def _exact_output(x, qdd, g, c_mb, bias, y, wk):
    """The exact IMU outputs y (6) of the state x (8) moving with the accelerations qdd (4)."""
    p = g[G_P:G_FC]
    # the kinematics, then the dependent accelerations from A x'' + a = 0
    state_kinematics(x, p, wk)
    xd, JP, dJP, JQ, dJQ, Pp, Qp = wk[W_XD], wk[W_JP], wk[W_DJP], wk[W_JQ], wk[W_DJQ], wk[W_PP], wk[W_QP]
    xdd = wk[W_XDD]
    xdd[0] = 0.0
    xdd[5] = 0.0
    for k in range(4):
        xdd[1 + k] = qdd[k]
    A2 = wk[W_A2]
    rhs = wk[W_B2]
    arm = wk[W_V][6]
    for n_ in range(2):
        J = JP if n_ == 0 else JQ
        dJ = dJP if n_ == 0 else dJQ
        for i in range(3):
            arm[i] = Pp[i] if n_ == 0 else Qp[i]
        arm[1] += p[1] if n_ == 0 else -p[1]
        v2 = 0.0 * p[0]
        ad = 0.0 * p[0]
        for i in range(3):
            vi = 0.0 * p[0]
            for k in range(6):
                vi += J[i, k] * xd[k]
            v2 += vi * vi
            ad += arm[i] * dJ[i]
        acc = v2 + ad
        for k in range(1, 5):
            for i in range(3):
                acc += arm[i] * J[i, k] * xdd[k]
        rhs[n_] = -acc
        for col in range(2):
            k = 0 if col == 0 else 5
            s_ = 0.0 * p[0]
            for i in range(3):
                s_ += arm[i] * J[i, k]
            A2[n_, col] = s_
    _solve(A2, rhs)
    xdd[0] = rhs[0]
    xdd[5] = rhs[1]
    imu_at(p, wk, c_mb, bias, y)


def member_groups(member: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The batch members ordered by trajectory (B,) and each trajectory's first place in that order
    (K + 1,): observe_general works a trajectory at a time, its members together."""
    order = np.argsort(member, kind="stable").astype(np.int64)
    starts = np.searchsorted(member[order], np.arange(int(member.max(initial=-1)) + 2)).astype(np.int64)
    return order, starts


OBSERVE_PARTS = 2
"""`observe_general` takes each trajectory's samples in this many parts (balance between the threads)."""


def observe_tasks(starts: np.ndarray) -> int:
    """The number of `observe_general`'s tasks for the groups `starts` (member_groups)."""
    return (starts.shape[0] - 1) * OBSERVE_PARTS


@numba.njit(cache=True, nogil=True, parallel=True)
def observe_general(xs, ns, member, A, Minv, jac, dc, pos, R_l, c_mb, bias, R_o, grav, g, order, starts, y, lo, hi):
    """Eq. (6) with the extensions' forces and the exact output remainder, for states xs (K, N, 8);
    batch member b reads trajectory member[b]; per member as station.model.equations.observe, and g
    (B, G_LEN). ns (K, N, 4): the generalized forces at the states if known (from the propagation),
    else an array of shape (0, 0, 4): they are computed. Fills y (B, N, 6) in F_M [rad/s, m/s^2]
    and returns it.

    lo, hi: the tasks lo..hi-1 of `observe_tasks(starts)` (all: 0, observe_tasks(starts)), each a
    trajectory's part of the samples. A subset fills only its tasks' samples of y, so that disjoint
    ranges may run at once (station._aot runs its serial twin that way, in threads).

    order, starts (member_groups): the members a trajectory at a time. Members of one trajectory
    that differ only in the output's own parameters (IMU position and orientation, biases) share
    the exact kinematics of each sample (state_kinematics and the dependent accelerations, the
    costly part): only the IMU's own point (exact.imu_at) is evaluated per member. Shared only when
    the kinematics' inputs are equal (state, R_o, d, r, e and q''), so the result is, bit for bit,
    every member evaluated alone."""
    n_s = xs.shape[1]
    dt = xs.dtype
    # the threads read and write these through views without a reference count (station.model.unmanaged)
    xs_, ns_, member_, A_, Minv_, jac_, dc_ = borrow(xs), borrow(ns), borrow(member), borrow(A), borrow(Minv), \
        borrow(jac), borrow(dc)
    pos_, R_l_, c_mb_, bias_, R_o_, g_ = borrow(pos), borrow(R_l), borrow(c_mb), borrow(bias), borrow(R_o), borrow(g)
    order_, starts_, y_ = borrow(order), borrow(starts), borrow(y)
    known = ns.shape[0] > 0
    n_groups = starts.shape[0] - 1
    # each trajectory's samples in OBSERVE_PARTS parts, the parts of every trajectory in turn: the
    # static blocks of the threads then share the first trajectory's extra members too (samples are
    # independent, so the result is the same bit for bit)
    part = (n_s + OBSERVE_PARTS - 1) // OBSERVE_PARTS
    for task in numba.prange(lo, hi):
        gi = task % n_groups
        n0 = (task // n_groups) * part
        w = np.empty(4, dtype=dt)
        qdd = np.empty(4, dtype=dt)
        q0 = np.empty(4, dtype=dt)
        ob = np.empty(3, dtype=dt)
        fb = np.empty(3, dtype=dt)
        ye = np.empty(6, dtype=dt)
        wk = _work(dt)
        for n in range(n0, min(n0 + part, n_s)):
            have = -1   # the member whose kinematics wk holds at this sample
            for j in range(starts_[gi], starts_[gi + 1]):
                b = order_[j]
                x = xs_[member_[b], n]
                if known:
                    for k in range(4):
                        w[k] = ns_[member_[b], n, k]
                else:
                    damping(x, jac_[b], dc_[b], w)
                    general(x, jac_[b], dc_[b], g_[b], w, wk)   # overwrites wk's kinematics
                    have = -1
                observe_sample(x, w, A_[b], Minv_[b], pos_[b], R_l_[b], c_mb_[b], bias_[b], R_o_[b], grav, qdd, ob, fb,
                               y_[b, n])
                kappa = g_[b, G_KAPPA]
                if kappa != 0:
                    same = have >= 0
                    if same:
                        for k in range(4):
                            if g_[b, G_P + k] != g_[have, G_P + k] or qdd[k] != q0[k]:
                                same = False
                    if same:
                        imu_at(g_[b, G_P:G_FC], wk, c_mb_[b], bias_[b], ye)
                    else:
                        _exact_output(x, qdd, g_[b], c_mb_[b], bias_[b], ye, wk)
                        if known:
                            have = b
                            for k in range(4):
                                q0[k] = qdd[k]
                    # y_exact - y_lin,R_o: the lateral term of eq. (6) with R_o in place of R_l
                    dl = (R_o_[b] - R_l_[b]) * qdd[1]
                    for i in range(3):
                        y_[b, n, i] += kappa * (ye[i] - y_[b, n, i])
                        y_[b, n, 3 + i] += kappa * (ye[3 + i] - y_[b, n, 3 + i] + c_mb_[b, i, 1] * dl)
    return y
