"""Reference kinematics of the rig's IMU, built with sympy from station.model.derive's own frames.

Independent of station/model/equations.py and linear.py: used by tests/test_equations.py to check
the damping law, eq. (4), and the output equation, eq. (6), against the derivation's geometry.

The IMU point is M = O + R_IB rho_M, rho_M = (x_M, y_M, z_M) in F_B axes from O (the midpoint of the
lower hinges P'Q'). Its specific force f = a_M - g e_z (F_I: Z down, gravity along +Z_I), expressed in
F_B, and the body rates omega_B (F_B's angular velocity in F_I, in F_B components) are built

  * exactly, as functions of all six coordinates x = [R, sigma, tau, psi, theta, phi] and their first
    and second time derivatives (`Reference.exact`), and
  * to first order in (q, q', q'') about rest, q = [sigma, tau, psi, theta], after the dependent R and
    phi are replaced by the derivation's second-order series (`Reference.linear`):
        y_B = y_rest + H_q q + H_qd q' + H_qdd q''.

The c.g. velocity in F_B and the body rates at first order, V_cg = J_cg q', omega_B = J_w q', come out
of the same pipeline (the point G = O + R_IB (0, e, r)).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import sympy as sp
from sympy.physics import mechanics as me

from station.model import derive as dv

T = me.dynamicsymbols._t
X, XD = dv.X_SYMBOLS, dv.XD_SYMBOLS
XDD: tuple[sp.Symbol, ...] = sp.symbols(" ".join(n + "_dd" for n in dv.COORDINATE_NAMES), real=True)
POS = sp.symbols("x_M y_M z_M", real=True)
GEOMETRY = (dv.R_o, dv.d, dv.r, dv.e, dv.g)
INERTIA_M = (dv.Iy_m, dv.Iz_m, dv.Iyz_m)
IND = [dv.COORDINATE_NAMES.index(n) for n in dv.INDEPENDENT]
DEP = [dv.COORDINATE_NAMES.index(n) for n in dv.DEPENDENT]
Q, QD, QDD = ([s[i] for i in IND] for s in (X, XD, XDD))


def _plain(kin: dv.Kinematics, expr):
    """Coordinates x(t), x'(t), x''(t) as the plain symbols X, XD, XDD (highest derivative first)."""
    expr = sp.sympify(expr)
    expr = expr.xreplace({c.diff(T, 2): s for c, s in zip(kin.coordinates, XDD)})
    expr = expr.xreplace({c.diff(T): s for c, s in zip(kin.coordinates, XD)})
    return expr.xreplace(dict(zip(kin.coordinates, X)))


def _dependent_series(kin: dv.Kinematics, dependent: dict[str, sp.Expr]) -> dict[sp.Symbol, sp.Expr]:
    """{R, R', R'', phi, phi', phi''} (plain symbols) -> the series in q and its time derivatives."""
    to_time = {X[i]: kin.coordinates[i] for i in IND}
    out = {}
    for name, i in zip(dv.DEPENDENT, DEP):
        series_t = dependent[name].xreplace(to_time)
        for sym, k in ((X[i], 0), (XD[i], 1), (XDD[i], 2)):
            out[sym] = sp.expand(_plain(kin, series_t.diff(T, k) if k else series_t))
    return out


@dataclass(frozen=True)
class Reference:
    """Lambdified reference kinematics (see the module docstring).

    exact(x6, xd6, xdd6, pos, geom) -> (6,) [p, q, r, f_x, f_y, f_z] in F_B, exact kinematics
    linear(pos, geom) -> (y_rest (6,), H_q, H_qd, H_qdd (6, 4)), first order in q, q', q''
    j_cg(geom), j_w(geom) -> (3, 4): V_cg = J_cg q', omega_B = J_w q' in F_B at first order
    constraints(x6, geom) -> (2,): f_1, f_2 of eq. (2) [m^2]
    constraint_jacobian(x6, geom) -> (2, 6); constraint_hessian(x6, geom) -> (2, 6, 6)
    mass_stiffness(geom, inertia_m) -> (M, K) of eq. (3) from derive.derive()
    dependent_series(q4, geom) -> (R, phi) from derive.derive()'s second-order series
    derived_j_cg(geom), derived_j_w(geom): derive.derive()'s own J_cg, J_w, for cross-checking
    """

    exact: Callable
    linear: Callable
    j_cg: Callable
    j_w: Callable
    constraints: Callable
    constraint_jacobian: Callable
    constraint_hessian: Callable
    mass_stiffness: Callable
    dependent_series: Callable
    derived_j_cg: Callable
    derived_j_w: Callable


def build() -> Reference:
    """Derive and lambdify everything once (a few seconds)."""
    lin = dv.derive()
    kin = dv.rig_kinematics()
    N, B = kin.inertial, kin.body
    imu = kin.points["O"].locatenew("M", POS[0] * B.x + POS[1] * B.y + POS[2] * B.z)
    pos_imu = imu.pos_from(kin.points["origin"])
    acc = pos_imu.dt(N).dt(N)                       # second time derivative in F_I
    specific = acc - dv.g * N.z                     # f = a - g e_z  (Z down)
    f_b = specific.to_matrix(B)                     # F_B components
    w_b = B.ang_vel_in(N).to_matrix(B)
    out_exact = _plain(kin, sp.Matrix.vstack(w_b, f_b))
    v_g = _plain(kin, kin.velocity("G").to_matrix(B))

    series = _dependent_series(kin, lin.dependent)
    rest = {s: 0 for s in (*X, *XD, *XDD)}
    out_series = out_exact.xreplace(series)
    y_rest = out_series.xreplace(rest)
    h_q, h_qd, h_qdd = (out_series.jacobian(v).xreplace(rest) for v in (Q, QD, QDD))
    vg_series = v_g.xreplace(series)
    j_cg = vg_series.jacobian(QD).xreplace(rest)
    j_w = _plain(kin, w_b).xreplace(series).jacobian(QD).xreplace(rest)
    # Velocities must be linear in the rates at first order: no q-dependence survives at rest.
    assert vg_series.jacobian(Q).xreplace(rest) == sp.zeros(3, 4)

    fcon = sp.Matrix(dv.nonlinear_model().constraints)
    fjac = fcon.jacobian(X)
    fhess = sp.Matrix.vstack(*(sp.hessian(fk, X) for fk in fcon))    # (12, 6)

    geom = GEOMETRY
    args_exact = (X, XD, XDD, POS, geom)
    lam = dict(modules="numpy", cse=True)
    exact = sp.lambdify(args_exact, out_exact, **lam)
    linear = sp.lambdify((POS, geom), (y_rest, h_q, h_qd, h_qdd), **lam)
    f_jcg = sp.lambdify((geom,), j_cg, **lam)
    f_jw = sp.lambdify((geom,), j_w, **lam)
    cons = sp.lambdify((X, geom), fcon, **lam)
    cjac = sp.lambdify((X, geom), fjac, **lam)
    chess = sp.lambdify((X, geom), fhess, **lam)
    mk = sp.lambdify((geom, INERTIA_M), (lin.mass, lin.stiffness), **lam)
    dep = sp.lambdify((Q, geom), (lin.dependent["R"], lin.dependent["phi"]), **lam)
    d_jcg = sp.lambdify((geom,), lin.cg_velocity, **lam)
    d_jw = sp.lambdify((geom,), lin.rate_jacobian, **lam)

    def as_float(f):
        return lambda *a: np.array(f(*a), dtype=float)

    def linear_float(pos, g):
        return tuple(np.array(a, dtype=float) for a in linear(pos, g))

    def mass_stiffness(g, im):
        m_, k_ = mk(g, im)
        return np.array(m_, dtype=float), np.array(k_, dtype=float)

    return Reference(
        exact=lambda *a: np.array(exact(*a), dtype=float).ravel(),
        linear=linear_float,
        j_cg=as_float(f_jcg), j_w=as_float(f_jw),
        constraints=lambda *a: np.array(cons(*a), dtype=float).ravel(),
        constraint_jacobian=as_float(cjac),
        constraint_hessian=lambda *a: np.array(chess(*a), dtype=float).reshape(2, 6, 6),
        mass_stiffness=mass_stiffness,
        dependent_series=lambda *a: tuple(float(v) for v in dep(*a)),
        derived_j_cg=as_float(d_jcg), derived_j_w=as_float(d_jw),
    )


def solve_dependent(ref: Reference, q, qd, qdd, geom, iterations: int = 50):
    """Exact x, x', x'' (6,) with R, phi from the arm constraints f_1 = f_2 = 0 (Newton), and their
    rates from differentiating the constraints: J x' = 0, J x'' + x'^T H x' = 0."""
    x = np.zeros(6)
    x[IND] = q
    x[DEP] = ref.dependent_series(q, geom)             # start from the series
    for _ in range(iterations):
        f = ref.constraints(x, geom)
        step = np.linalg.solve(ref.constraint_jacobian(x, geom)[:, DEP], -f)
        x[DEP] += step
        if np.abs(step).max() < 1e-17:
            break
    jac = ref.constraint_jacobian(x, geom)
    xd = np.zeros(6)
    xd[IND] = qd
    xd[DEP] = np.linalg.solve(jac[:, DEP], -jac[:, IND] @ xd[IND])
    hess = ref.constraint_hessian(x, geom)
    xdd = np.zeros(6)
    xdd[IND] = qdd
    quad = np.einsum("i,kij,j->k", xd, hess, xd)
    xdd[DEP] = np.linalg.solve(jac[:, DEP], -jac[:, IND] @ xdd[IND] - quad)
    return x, xd, xdd
