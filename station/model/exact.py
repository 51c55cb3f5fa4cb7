"""The rig's exact dynamics and IMU outputs, from the derived kinematics, by Kane's form of eq. (1).

The state is the estimator's, s = [sigma tau psi theta sigma' tau' psi' theta'] (the independent
coordinates q and their rates). At every evaluation the dependent coordinates R, phi are the arm
constraints' exact closed-form solution and their rates follow from A(x) x' = 0, so the arms keep
their length exactly (no drift). With x = [R sigma tau psi theta phi], the generated kinematics
(station.model.generated_exact, derived in station.model.derive.body_kinematics) give O's position,
v_O = JO x', a_O = JO x'' + dJO, the rotation R_IB, omega_B = Jw x', alpha_B = Jw x'' + dJw; a body
point rho (F_B, from O) then has

    J_rho = JO - R_IB [rho x] Jw,      dJ_rho = dJO + R_IB (dJw x rho + omega x (omega x rho))

Lagrange's equations with the arm constraints (eq. (1) with its multipliers), per unit aircraft
mass, in Kane's form (the generalized inertia forces of each body):

    M x'' + b = Q + A^T lambda,     A x'' + a = 0
    M = J_G^T J_G + Jw^T I Jw + mk (J_P'^T J_P' + J_Q'^T J_Q')
    b = J_G^T dJ_G + Jw^T (I dJw + omega x I omega) + mk (J_P'^T dJ_P' + J_Q'^T dJ_Q')
        - g (J_G + mg (J_P' + J_Q'))^T e_z                               (gravity along +Z_I)
    A_i = 2 (P'_i - P_i)^T J_P'_i,   a_i = 2 (|v_P'_i|^2 + (P'_i - P_i)^T dJ_P'_i)

(tests/test_exact.py holds M and b equal to the Lagrangian's, station.model.derive.exact_equations).
The generalized forces per unit mass are Q = J_G^T R_IB F_B + Jw^T M_B (virtual power of the damping
of eq. (4) at the c.g., with the exact c.g. velocity and body rates in F_B, the same law as
station.model.equations) plus a Coulomb friction in the lateral hinges on the tau coordinate,
Q_tau = -R_o mu_l tanh(tau' / TAU_EPS). The KKT system is solved for x''. The IMU's specific force
in F_B is R_IB^T (J_I x'' + dJ_I) - g R_IB^T e_z, its rates omega_B; in F_M, C_MB times them plus biases.

Every function is compiled and generic in the number type: the simulator integrates it in real
arithmetic, the estimator's `nonlinear-kinematics` variant differentiates it by complex step.

Parameters p (EXACT_PARAMETERS): R_o, d [m], r, e [m], g [m/s^2], Ix..Iyz per unit aircraft mass
[m^2], the arms' kinetic and gravitational mass ratios mk, mg [-] at each lower hinge (a pinned arm
of mass m_a, c.g. c below the upper hinge and inertia I_P about it: mk = I_P / (m R_o^2),
mg = m_a c / (m R_o); a uniform rod: mk = m_a / (3 m), mg = m_a / (2 m)), and the IMU position
x_M, y_M, z_M from O in F_B [m].
"""
from __future__ import annotations

import numba
import numpy as np

from .complexstep import ctanh
from .equations import _law, to_imu_axes
from .generated_exact import exact_dependent, exact_kinematics
from .unmanaged import borrow, view

EXACT_PARAMETERS: tuple[str, ...] = ("R_o", "d", "r", "e", "g", "Ix_m", "Iy_m", "Iz_m", "Ixy_m", "Ixz_m", "Iyz_m",
                                     "mk", "mg", "x_M", "y_M", "z_M")
"""The order of the parameter vector p (see the module docstring)."""

TAU_EPS = 1e-3
"""[rad/s] the lateral hinges' Coulomb friction is -mu_l R_o tanh(tau' / TAU_EPS): the sign of dry
friction smoothed over a rate below a lateral sway's (a 2 mrad sway moves tau at ~4e-3 rad/s), so
that the estimator's 0.05 s step resolves its turns (1e-4 rad/s left errors of a resolution)."""

N_FORCING = 10
"""Length of the forcing coefficient vector fc: the damping coefficients of eq. (4) in the order of
station.model.equations.DAMPING (dX dY dN dM cX cY cN cM), then mu_l [m/s^2], then TAU_EPS [rad/s]
(a constant, carried in the vector: numba's cache would keep a compiled global's old value)."""


def forcing_vector(damping=None, mu_l=0.0) -> np.ndarray:
    """fc (N_FORCING,): eq. (4)'s coefficients `damping` (8, DAMPING order; default none), the
    lateral hinges' friction mu_l [m/s^2] and TAU_EPS."""
    fc = np.zeros(N_FORCING, dtype=np.result_type(float, *([] if damping is None else [np.asarray(damping)])))
    if damping is not None:
        fc[:8] = damping
    fc[8] = mu_l
    fc[9] = TAU_EPS
    return fc


def arm_ratios(m: float, R_o: float, arm_mass: float, arm_cg: float | None = None,
               arm_inertia: float | None = None) -> tuple[float, float]:
    """(mk, mg) [-] of two pinned arms of mass arm_mass [kg] each, c.g. arm_cg [m] below the upper
    hinge (default R_o / 2) and inertia arm_inertia [kg m^2] about that c.g. perpendicular to the arm
    (default that of a uniform rod, arm_mass R_o^2 / 12), for a suspended mass m [kg]."""
    c = R_o / 2 if arm_cg is None else arm_cg
    i_cg = arm_mass * R_o ** 2 / 12 if arm_inertia is None else arm_inertia
    return (i_cg + arm_mass * c ** 2) / (m * R_o ** 2), arm_mass * c / (m * R_o)


@numba.njit(cache=True)
def _solve(Amat, bvec):
    """Gaussian elimination with partial pivoting (on the real part): Amat x = bvec, in place.

    Each pivot is inverted once and multiplied (a complex division costs ~6 times a product: the
    complex-step 8 x 8 solve went from ~1.2 to ~0.8 us on 2026-12-22's machine); Amat's diagonal
    is left holding the pivots' inverses. A singular system (an exactly zero pivot) gives NaN."""
    n = bvec.shape[0]
    for k in range(n):
        piv = k
        big = abs(Amat[k, k].real)
        for i in range(k + 1, n):
            if abs(Amat[i, k].real) > big:
                big = abs(Amat[i, k].real)
                piv = i
        if piv != k:
            for j in range(n):
                tmp = Amat[k, j]
                Amat[k, j] = Amat[piv, j]
                Amat[piv, j] = tmp
            tmp = bvec[k]
            bvec[k] = bvec[piv]
            bvec[piv] = tmp
        if Amat[k, k].real == 0.0 and Amat[k, k].imag == 0.0:
            # singular (a trial state far outside the rig's range, say): no solution, NaN, which
            # the fit rejects like any other non-finite output (a complex division would raise)
            for i in range(n):
                bvec[i] = np.nan
            return bvec
        inv = 1.0 / Amat[k, k]
        Amat[k, k] = inv
        for i in range(k + 1, n):
            f = Amat[i, k] * inv
            for j in range(k + 1, n):
                Amat[i, j] -= f * Amat[k, j]
            bvec[i] -= f * bvec[k]
    for k in range(n - 1, -1, -1):
        acc = bvec[k]
        for j in range(k + 1, n):
            acc -= Amat[k, j] * bvec[j]
        bvec[k] = acc * Amat[k, k]
    return bvec


@numba.njit(cache=True)
def _point(rho, R, JO, dJO, Jw, dJw, w, J, dJ):
    """J (3,6) and dJ (3) of the body point rho (3, F_B from O): v = J x', a = J x'' + dJ, in F_I
    (`_point_jacobian` and `_point_bias`)."""
    _point_jacobian(rho, R, JO, Jw, J)
    _point_bias(rho, R, dJO, dJw, w, dJ)


@numba.njit(cache=True)
def _point_jacobian(rho, R, JO, Jw, J):
    """J (3,6) = JO - R [rho x] Jw of the body point rho (3, F_B from O), in scalars (no work arrays:
    this runs five times a step). Independent of the rates x'."""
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


@numba.njit(cache=True)
def _point_bias(rho, R, dJO, dJw, w, dJ):
    """dJ (3) = dJO + R (dJw x rho + w x (w x rho)) of the body point rho (3, F_B from O), in scalars."""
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


# The work arrays (`_work`): what state_kinematics fills, then scratch of _dynamics, imu_at and the
# callers in station.model.forcing. Indices into the tuple:
W_X, W_XD, W_XDD, W_R, W_JW, W_DJW, W_W, W_JG, W_DJG, W_JP, W_DJP, W_JQ, W_DJQ, W_PP, W_QP = range(15)
W_O, W_JO, W_DJO, W_K, W_RHS, W_I, W_V, W_A2, W_B2, W_JI, W_KP, W_V4, W_J24 = range(15, 28)


WORK_SHAPES = ((6,), (6,), (6,), (3, 3), (3, 6), (3,), (3,), (3, 6), (3,), (3, 6), (3,), (3, 6), (3,), (3,), (3,),
               (3,), (3, 6), (3,), (8, 8), (8,), (3, 3), (8, 3), (2, 2), (2,), (3, 6), (2,), (2, 4), (2, 4))
"""The shapes of `_work`'s arrays, in W_* order."""

WORK_SIZE = sum(int(np.prod(s)) for s in WORK_SHAPES)
"""The number of elements of `_work`'s buffer."""

W_BUF = len(WORK_SHAPES)
"""Index of the buffer itself in `_work`'s tuple (it holds the memory of the arrays before it)."""

WORK_OFFSETS = tuple(int(o) for o in np.cumsum([0] + [int(np.prod(s)) for s in WORK_SHAPES])[:-1])
"""Where each of `_work`'s arrays starts in its buffer [elements]."""


@numba.njit(cache=True, inline="always")
def _at(buf, k):
    """`_work`'s array k (W_*) in its buffer buf."""
    return view(buf, WORK_OFFSETS[k], WORK_SHAPES[k])


@numba.njit(cache=True)
def _work(dt):
    """The work arrays of the exact kinematics, dynamics and outputs, of number type dt: allocated
    once per trajectory and reused at every step (numba puts every array on the heap, and the ~50
    small arrays a step allocated cost more than their arithmetic). The first 15 are what
    state_kinematics fills (x, xd, xdd, R, Jw, dJw, w, JG, dJG, JP, dJP, JQ, dJQ, P', Q'); then O, JO,
    dJO of the body origin, and scratch (W_* above; shapes WORK_SHAPES).

    The arrays are views of one buffer without a reference count (station.model.unmanaged), the
    buffer last in the tuple (W_BUF): a function that owns the tuple passes it on and reads its
    arrays through it, never keeping one past the tuple's last use."""
    buf = np.empty(WORK_SIZE, dtype=dt)
    return (_at(buf, W_X), _at(buf, W_XD), _at(buf, W_XDD), _at(buf, W_R), _at(buf, W_JW), _at(buf, W_DJW),
            _at(buf, W_W), _at(buf, W_JG), _at(buf, W_DJG), _at(buf, W_JP), _at(buf, W_DJP), _at(buf, W_JQ),
            _at(buf, W_DJQ), _at(buf, W_PP), _at(buf, W_QP), _at(buf, W_O), _at(buf, W_JO), _at(buf, W_DJO),
            _at(buf, W_K), _at(buf, W_RHS), _at(buf, W_I), _at(buf, W_V), _at(buf, W_A2), _at(buf, W_B2),
            _at(buf, W_JI), _at(buf, W_KP), _at(buf, W_V4), _at(buf, W_J24), buf)


@numba.njit(cache=True)
def state_kinematics(s, p, wk):
    """Fill wk's x, xd (6) from the state s (8) (R, phi exact; R', phi' from A x' = 0), and the
    rotation, rates and the points G, P', Q' there: Jacobians and bias accelerations in F_I,
    positions of P', Q', and the body origin's O, JO, dJO (wk: `_work`)."""
    s = borrow(s)
    p = borrow(p)
    x, xd, R, Jw, dJw, w = wk[W_X], wk[W_XD], wk[W_R], wk[W_JW], wk[W_DJW], wk[W_W]
    JG, dJG, JP, dJP, JQ, dJQ, Pp, Qp = wk[W_JG], wk[W_DJG], wk[W_JP], wk[W_DJP], wk[W_JQ], wk[W_DJQ], wk[W_PP], wk[W_QP]
    O, JO, dJO = wk[W_O], wk[W_JO], wk[W_DJO]
    kp = wk[W_KP]
    kp[0] = p[0]
    kp[1] = p[1]
    dep = wk[W_B2]
    exact_dependent(s[:4], kp, dep)
    x[0] = dep[0]
    x[5] = dep[1]
    for k in range(4):
        x[1 + k] = s[k]
        xd[1 + k] = s[4 + k]
    xd[0] = 0.0
    xd[5] = 0.0
    rho = wk[W_V][0]
    arm = wk[W_V][1]
    # at R' = phi' = 0 first: the rotation, positions and Jacobians (independent of x') give the
    # constraints' A; A x' = 0 then gives R', phi', and a second call the bias accelerations at the
    # full x' (its O, JO, R, Jw are the first's again, number for number)
    exact_kinematics(x, xd, kp, O, JO, dJO, R, Jw, dJw)
    rho[0] = 0.0
    rho[1] = -p[1]
    rho[2] = 0.0
    _point_jacobian(rho, R, JO, Jw, JP)
    rho[1] = p[1]
    _point_jacobian(rho, R, JO, Jw, JQ)
    for i in range(3):
        Pp[i] = O[i] - p[1] * R[i, 1]
        Qp[i] = O[i] + p[1] * R[i, 1]
    A2 = wk[W_A2]
    rhs = wk[W_B2]
    rhs[0] = 0.0
    rhs[1] = 0.0
    for n in range(2):
        J = JP if n == 0 else JQ
        for i in range(3):
            arm[i] = (Pp[i] if n == 0 else Qp[i])
        arm[1] += p[1] if n == 0 else -p[1]      # minus the upper hinge (0, -d, 0) or (0, d, 0)
        for col in range(2):
            k = 0 if col == 0 else 5
            acc = arm[0] * J[0, k]
            for i in range(1, 3):
                acc += arm[i] * J[i, k]
            A2[n, col] = acc
        for k in range(1, 5):
            acc = arm[0] * J[0, k]
            for i in range(1, 3):
                acc += arm[i] * J[i, k]
            rhs[n] -= acc * xd[k]
    _solve(A2, rhs)
    xd[0] = rhs[0]
    xd[5] = rhs[1]
    exact_kinematics(x, xd, kp, O, JO, dJO, R, Jw, dJw)
    for i in range(3):
        w[i] = 0.0
        for k in range(6):
            w[i] += Jw[i, k] * xd[k]
    rho[1] = -p[1]
    _point_bias(rho, R, dJO, dJw, w, dJP)
    rho[1] = p[1]
    _point_bias(rho, R, dJO, dJw, w, dJQ)
    rho[0] = 0.0
    rho[1] = p[3]
    rho[2] = p[2]
    _point(rho, R, JO, dJO, Jw, dJw, w, JG, dJG)


@numba.njit(cache=True)
def _dynamics(s, p, fc, wk):
    """The exact accelerations wk's xdd (6) at the state s (8), from the kinematics (state_kinematics)."""
    s = borrow(s)
    p = borrow(p)
    fc = borrow(fc)
    state_kinematics(s, p, wk)
    xd, xdd, R, Jw, dJw, w = wk[W_XD], wk[W_XDD], wk[W_R], wk[W_JW], wk[W_DJW], wk[W_W]
    JG, dJG, JP, dJP, JQ, dJQ, Pp, Qp = wk[W_JG], wk[W_DJG], wk[W_JP], wk[W_DJP], wk[W_JQ], wk[W_DJQ], wk[W_PP], wk[W_QP]
    g = p[4]
    mk = p[11]
    mg = p[12]
    I = wk[W_I]
    I[0, 0] = p[5]
    I[1, 1] = p[6]
    I[2, 2] = p[7]
    I[0, 1] = I[1, 0] = -p[8]
    I[0, 2] = I[2, 0] = -p[9]
    I[1, 2] = I[2, 1] = -p[10]
    Iw, Ia, gyro, vB, FI, arm = wk[W_V][0], wk[W_V][1], wk[W_V][2], wk[W_V][3], wk[W_V][4], wk[W_V][5]
    for i in range(3):
        Iw[i] = 0.0
        Ia[i] = 0.0
        vB[i] = 0.0
    for i in range(3):
        for j in range(3):
            Iw[i] += I[i, j] * w[j]
            Ia[i] += I[i, j] * dJw[j]
    # I dJw + w x I w
    gyro[0] = Ia[0] + w[1] * Iw[2] - w[2] * Iw[1]
    gyro[1] = Ia[1] + w[2] * Iw[0] - w[0] * Iw[2]
    gyro[2] = Ia[2] + w[0] * Iw[1] - w[1] * Iw[0]
    # damping of eq. (4) at the c.g., body axes: v_B = R^T (JG x')
    vG = wk[W_V][6]
    for j in range(3):
        acc = 0.0 * g
        for k in range(6):
            acc += JG[j, k] * xd[k]
        vG[j] = acc
    for i in range(3):
        for j in range(3):
            vB[i] += R[j, i] * vG[j]
    fx = _law(vB[0], fc[0], fc[4])
    fy = _law(vB[1], fc[1], fc[5])
    fn = _law(w[2], fc[2], fc[6])
    fm = _law(w[1], fc[3], fc[7])
    for i in range(3):
        FI[i] = R[i, 0] * fx + R[i, 1] * fy
    K = wk[W_K]
    rhs = wk[W_RHS]
    for i in range(8):
        rhs[i] = 0.0
        for j in range(8):
            K[i, j] = 0.0
    # the mass matrix JG^T JG + mk (JP^T JP + JQ^T JQ) + Jw^T I Jw: symmetric, with I Jw once
    IJw = wk[W_JI]
    for i in range(3):
        for c in range(6):
            acc = 0.0 * g
            for j in range(3):
                acc += I[i, j] * Jw[j, c]
            IJw[i, c] = acc
    for a_ in range(6):
        for c in range(a_, 6):
            acc = 0.0 * g
            arms = 0.0 * g
            for i in range(3):
                acc += JG[i, a_] * JG[i, c] + Jw[i, a_] * IJw[i, c]
                arms += JP[i, a_] * JP[i, c] + JQ[i, a_] * JQ[i, c]
            acc += mk * arms
            K[a_, c] = acc
            K[c, a_] = acc
    for a_ in range(6):
        bias = 0.0 * g
        for i in range(3):
            bias += JG[i, a_] * dJG[i] + Jw[i, a_] * gyro[i] + mk * (JP[i, a_] * dJP[i] + JQ[i, a_] * dJQ[i])
        bias -= g * (JG[2, a_] + mg * (JP[2, a_] + JQ[2, a_]))
        Q = Jw[1, a_] * fm + Jw[2, a_] * fn
        for i in range(3):
            Q += JG[i, a_] * FI[i]
        rhs[a_] = Q - bias
    rhs[2] -= p[0] * fc[8] * ctanh(xd[2] / fc[9])
    # constraints
    for n in range(2):
        J = JP if n == 0 else JQ
        dJ = dJP if n == 0 else dJQ
        for i in range(3):
            arm[i] = (Pp[i] if n == 0 else Qp[i])
        arm[1] += p[1] if n == 0 else -p[1]
        v2 = 0.0 * g
        ad = 0.0 * g
        for i in range(3):
            vi = 0.0 * g
            for k in range(6):
                vi += J[i, k] * xd[k]
            v2 += vi * vi
            ad += arm[i] * dJ[i]
        for k in range(6):
            acc = 0.0 * g
            for i in range(3):
                acc += 2.0 * arm[i] * J[i, k]
            K[6 + n, k] = acc
            K[k, 6 + n] = acc
        rhs[6 + n] = -2.0 * (v2 + ad)
    _solve(K, rhs)
    for k in range(6):
        xdd[k] = rhs[k]


@numba.njit(cache=True)
def accelerations(s, p, fc, xdd):
    """The exact accelerations xdd (6) [x''] of the state s (8) (q'' = xdd[1:5]); fills xdd."""
    wk = _work(s.dtype)
    _dynamics(s, p, fc, wk)
    for k in range(6):
        xdd[k] = wk[W_XDD][k]


@numba.njit(cache=True)
def rhs(s, p, fc):
    """ds/dt (8) of the state s (8): [q', q''] with the exact q''."""
    wk = _work(s.dtype)
    _dynamics(s, p, fc, wk)
    out = np.empty(8, dtype=s.dtype)
    for k in range(4):
        out[k] = s[4 + k]
        out[4 + k] = wk[W_XDD][1 + k]   # through wk: its arrays live as long as it (station.model.unmanaged)
    return out


@numba.njit(cache=True)
def imu_outputs(s, p, fc, c_mb, bias, y):
    """The six IMU outputs y (6) in F_M of the state s (8): rates C_MB omega_B, specific forces
    C_MB (R_IB^T (J_I x'' + dJ_I) - g R_IB^T e_z), plus bias (6); fills y."""
    _imu_outputs(s, p, fc, c_mb, bias, y, _work(s.dtype))


@numba.njit(cache=True)
def _imu_outputs(s, p, fc, c_mb, bias, y, wk):
    """imu_outputs with the work arrays wk (`_work`) given."""
    _dynamics(s, p, fc, wk)
    imu_at(p, wk, c_mb, bias, y)


@numba.njit(cache=True)
def imu_at(p, wk, c_mb, bias, y):
    """The IMU outputs y (6) in F_M of the body at wk's x, xd, xdd (6 each) with rotation R, rate
    Jacobian Jw and bias dJw, rates w and the origin's O, JO, dJO (as state_kinematics left them):
    C_MB omega_B and C_MB (R_IB^T (J_I x'' + dJ_I) - g R_IB^T e_z), plus bias (6)."""
    xdd, R, Jw, dJw, w = wk[W_XDD], wk[W_R], wk[W_JW], wk[W_DJW], wk[W_W]
    JO, dJO = wk[W_JO], wk[W_DJO]
    rho, dJI, aI, fb = wk[W_V][0], wk[W_V][1], wk[W_V][2], wk[W_V][3]
    rho[0] = p[13]
    rho[1] = p[14]
    rho[2] = p[15]
    JI = wk[W_JI]
    _point(rho, R, JO, dJO, Jw, dJw, w, JI, dJI)
    for i in range(3):
        acc = dJI[i]
        for k in range(6):
            acc += JI[i, k] * xdd[k]
        aI[i] = acc
    aI[2] -= p[4]
    for i in range(3):
        fb[i] = 0.0
    for i in range(3):
        for j in range(3):
            fb[i] += R[j, i] * aI[j]
    to_imu_axes(c_mb, bias, w, fb, y)


@numba.njit(cache=True)
def observe_states(states, p, fc, c_mb, bias):
    """IMU outputs (N, 6) in F_M for states (N, 8)."""
    n = states.shape[0]
    y = np.empty((n, 6), dtype=states.dtype)
    wk = _work(states.dtype)
    for i in range(n):
        _imu_outputs(states[i], p, fc, c_mb, bias, y[i], wk)
    return y


__all__ = ["EXACT_PARAMETERS", "N_FORCING", "TAU_EPS", "accelerations", "arm_ratios", "forcing_vector", "imu_outputs",
           "observe_states", "rhs", "state_kinematics"]
