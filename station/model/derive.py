r"""Derive the bifilar rig's equations of motion with sympy and write station/model/generated.py.

A development-time tool: it imports sympy, and the estimator never imports it at run time.
``python -m station.model.derive`` rebuilds ``generated.py`` (plain numpy) from what is derived here.

Geometry (the paper's Fig. 3). F_I: origin midway between the upper hinges P and Q, X forward,
Y right, Z down, gravity g along +Z. Rear view (looking forward, along +X), system at rest::

        P = (0, -d, 0)         origin of F_I        Q = (0, +d, 0)
    ========o--------------------+--------------------o========  ---> Y_I (right)
            |                    |                    |
            |  arm, length R_o   |                    |  arm, length R_o
            |  ball hinges at    |                    |  ball hinges at
            |  both ends         |                    |  both ends
            |                    |                    |
      P'    o--------------------O--------------------o    Q'     lower hinges, on the body;
                                 |<-- e -->|                      O their midpoint, (0, 0, R_o)
                                 |         |
                                 r         |
                                 |         |
                                 +---------G   c.g. = O + R_IB (0, e, r)   (r > 0: below P'Q')
                                 |
                                 v Z_I (down)

Side view from the right (looking along -Y): longitudinal sway sigma, pitch theta::

        P, Q  o-----------------------------> X_I (forward)
              |`.
              |  `.   R_o + R
              |s   `.
              |      `.
              v        O      P'Q' line, on the body
             Z_I       :
                       : r    (F_B through G, parallel to F_I at rest; theta about Y_B)
                       G

    O = (R_o + R) (sin sigma, -sin tau cos sigma, cos sigma cos tau)          [m, in F_I]

Coordinates and constraints. The body has the six coordinates of the paper's eq. (1),
x = [R, sigma, tau, psi, theta, phi], perturbations from rest: O's distance from the origin of F_I
is R_o + R, and sigma, tau are the spherical angles above (positive tau moves the body to -Y, as
eq. (3)'s -R_o Y term requires); psi, theta, phi are yaw-pitch-roll Euler angles of F_B,
R_IB = Rz(psi) Ry(theta) Rx(phi). The arms of constant length are the two holonomic constraints
of eq. (2),

    f_1 = |P' - P|^2 - R_o^2 = 0,        f_2 = |Q' - Q|^2 - R_o^2 = 0,

which make R and phi dependent on q = [sigma, tau, psi, theta]. To second order

    R   = -d^2 psi^2 / (2 R_o)       (the "forcing-up effect" of a yaw: R <= 0)
    phi = sigma psi

found here by solving f_1 = f_2 = 0 as a series, not assumed.

Method. T (rigid body: translation of G plus rotation, inertia tensor about G in F_B
[[Ix, -Ixy, -Ixz], [-Ixy, Iy, -Iyz], [-Ixz, -Iyz, Iz]], Iyz = int y z dm as in the paper) and
V = -m g Z_G are built with sympy.physics.mechanics. The dependent coordinates are eliminated
with the constraints solved to second order, T and V are expanded to second order in q, q', and
Lagrange's equations of that quadratic Lagrangian, divided by m, give eq. (3):

    M q'' + K q = F w / m,    w = [X, Y, M, N]: X, Y at G along X_B, Y_B; M, N about Y_B, Z_B

This is equivalent to eq. (1) with its Lagrange multipliers (tests/test_derive.py checks it
against sympy's LagrangesMethod + Linearizer, which takes ~40 s instead of ~1 s). The c.g.
velocity in F_B at first order, V_cg = J_cg q', feeds the damping model of eq. (4).

Extra bodies. ``derive(extra_bodies=...)`` adds the energies of further bodies: each is an object
with a ``name`` and an ``energies(kinematics) -> (T, V)`` method. ``ARMS`` models each pendulum arm
as a uniform slender rod of mass m_a from P to P' (from Q to Q'), exact for any motion:

    T_rod = m_a/6 (|v_A|^2 + v_A . v_B + |v_B|^2),     V_rod = -m_a g (Z_A + Z_B) / 2

(the paper's suggestion 1 of its Discussion: include the dynamics of the pendulum arms).
Generalized forces of further loads follow from the first-order Jacobians in ``LinearModel``
(virtual power: Q = J_cg^T F_B + J_w^T M_B).
"""
from __future__ import annotations

import hashlib
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, Sequence

import sympy as sp
from sympy.physics import mechanics as me

GENERATED_PATH = Path(__file__).with_name("generated.py")

# Symbols: rig geometry [m], gravity [m/s^2], mass [kg], inertia about the c.g. in F_B [kg m^2].
R_o, d, r, e, g, m = sp.symbols("R_o d r e g m", real=True)
Ix, Iy, Iz, Ixy, Ixz, Iyz = sp.symbols("Ix Iy Iz Ixy Ixz Iyz", real=True)
m_a = sp.Symbol("m_a", real=True)  # mass of one pendulum arm [kg]
# Inertia per unit mass [m^2] and arm mass ratio m_a/m [-]: the parameters of the generated code.
Iy_m, Iz_m, Iyz_m = sp.symbols("Iy_m Iz_m Iyz_m", real=True)
Ix_m, Ixy_m, Ixz_m = sp.symbols("Ix_m Ixy_m Ixz_m", real=True)
arm_mass_ratio = sp.Symbol("arm_mass_ratio", real=True)
# Each arm as seen from the body (a rod pinned at its upper hinge, no inertia about its own axis):
# kinetic energy mk m |v_low|^2 / 2, potential -mg m g Z_low, per lower hinge; mk = I_P / (m R_o^2),
# mg = m_arm c / (m R_o) with I_P the arm's inertia about the upper hinge and c its c.g. from there.
mk, mg = sp.symbols("mk mg", real=True)
xM, yM, zM = sp.symbols("x_M y_M z_M", real=True)   # IMU position from O in F_B [m]

COORDINATE_NAMES = ("R", "sigma", "tau", "psi", "theta", "phi")
INDEPENDENT = ("sigma", "tau", "psi", "theta")
DEPENDENT = ("R", "phi")
X_SYMBOLS: tuple[sp.Symbol, ...] = sp.symbols(" ".join(COORDINATE_NAMES), real=True)
XD_SYMBOLS: tuple[sp.Symbol, ...] = sp.symbols(" ".join(n + "_d" for n in COORDINATE_NAMES), real=True)
XDD_SYMBOLS: tuple[sp.Symbol, ...] = sp.symbols(" ".join(n + "_dd" for n in COORDINATE_NAMES), real=True)
GENERATED_EXACT_PATH = Path(__file__).with_name("generated_exact.py")


@dataclass(frozen=True)
class Kinematics:
    """The rig as sympy.physics.mechanics objects, coordinates as dynamicsymbols of time.

    inertial : F_I;  body : F_B
    points : "origin", "P", "Q" (upper hinges), "P'", "Q'" (lower hinges), "O", "G" (c.g.),
        each with its position from "origin" and its velocity in F_I set
    coordinates : the dynamicsymbols R, sigma, tau, psi, theta, phi [m, rad]
    """

    inertial: me.ReferenceFrame
    body: me.ReferenceFrame
    points: dict[str, me.Point]
    coordinates: tuple[sp.Expr, ...]

    def position(self, point: str) -> me.Vector:
        """Position of a named point from the origin of F_I [m]."""
        return self.points[point].pos_from(self.points["origin"])

    def height_down(self, point: str) -> sp.Expr:
        """Z_I coordinate of a named point (positive down) [m]."""
        return self.position(point).dot(self.inertial.z)

    def velocity(self, point: str) -> me.Vector:
        """Velocity of a named point in F_I [m/s]."""
        return self.points[point].vel(self.inertial)

    def plain(self, expr: sp.Expr) -> sp.Expr:
        """expr with the coordinates and their rates as the plain symbols X_SYMBOLS, XD_SYMBOLS."""
        t = me.dynamicsymbols._t
        # Accelerations, then rates, so that x(t) -> x does not turn dx/dt into d(x)/dt = 0.
        accelerations = {c.diff(t, 2): s for c, s in zip(self.coordinates, XDD_SYMBOLS)}
        rates = {c.diff(t): s for c, s in zip(self.coordinates, XD_SYMBOLS)}
        return (sp.sympify(expr).xreplace(accelerations).xreplace(rates)
                .xreplace(dict(zip(self.coordinates, X_SYMBOLS))))


class ExtraBody(Protocol):
    """A body added to the suspended aircraft: its kinetic and potential energy [J]."""

    name: str

    def energies(self, kin: Kinematics) -> tuple[sp.Expr, sp.Expr]: ...


@dataclass(frozen=True)
class SlenderRod:
    """Uniform slender rod between two named points (no inertia about its own axis).

    Its points move as x(s) = A + s (B - A), s in [0, 1], so integrating over the length gives
    T = mass/6 (|v_A|^2 + v_A.v_B + |v_B|^2) and V = -mass g (Z_A + Z_B)/2 exactly.
    """

    name: str
    end_a: str
    end_b: str
    mass: sp.Expr

    def energies(self, kin: Kinematics) -> tuple[sp.Expr, sp.Expr]:
        va, vb = kin.velocity(self.end_a), kin.velocity(self.end_b)
        kinetic = self.mass / 6 * (va.dot(va) + va.dot(vb) + vb.dot(vb))
        potential = -self.mass * g * (kin.height_down(self.end_a) + kin.height_down(self.end_b)) / 2
        return kinetic, potential


ARMS: tuple[SlenderRod, ...] = (SlenderRod("arm P-P'", "P", "P'", m_a), SlenderRod("arm Q-Q'", "Q", "Q'", m_a))


@dataclass(frozen=True)
class PinnedArm:
    """An arm pinned at its upper hinge (fixed), seen by the body through its lower hinge `low`.

    Its velocity field is omega x (point - P) with |omega_perp| = |v_low| / R_o (the arm keeps its
    length), so exactly T = I_P |v_low|^2 / (2 R_o^2) and V = -m_arm g (c / R_o) Z_low: a kinetic mass
    mk m = I_P / R_o^2 and a gravitational mass mg m = m_arm c / R_o at the lower hinge (a uniform
    rod: mk = m_arm / (3 m), mg = m_arm / (2 m)). No inertia about the arm's own axis (its spin is free).
    """

    name: str
    low: str

    def energies(self, kin: Kinematics) -> tuple[sp.Expr, sp.Expr]:
        v = kin.velocity(self.low)
        return mk * m * v.dot(v) / 2, -mg * m * g * kin.height_down(self.low)


PINNED_ARMS: tuple[PinnedArm, ...] = (PinnedArm("arm P-P'", "P'"), PinnedArm("arm Q-Q'", "Q'"))


def rig_kinematics() -> Kinematics:
    """Frames and points of the rig (module docstring sketch), coordinates as dynamicsymbols."""
    coords = me.dynamicsymbols(" ".join(COORDINATE_NAMES))
    R, sigma, tau, psi, theta, phi = coords
    N = me.ReferenceFrame("N")
    B = me.ReferenceFrame("B")
    B.orient_body_fixed(N, (psi, theta, phi), "ZYX")  # N.dcm(B) = Rz(psi) Ry(theta) Rx(phi)
    origin = me.Point("origin")
    origin.set_vel(N, 0)
    pts = {"origin": origin}
    pts["P"] = origin.locatenew("P", -d * N.y)
    pts["Q"] = origin.locatenew("Q", d * N.y)
    o_dir = sp.sin(sigma) * N.x - sp.sin(tau) * sp.cos(sigma) * N.y + sp.cos(sigma) * sp.cos(tau) * N.z
    pts["O"] = origin.locatenew("O", (R_o + R) * o_dir)
    pts["P'"] = pts["O"].locatenew("P'", -d * B.y)
    pts["Q'"] = pts["O"].locatenew("Q'", d * B.y)
    pts["G"] = pts["O"].locatenew("G", e * B.y + r * B.z)
    for name, pt in pts.items():
        if name != "origin":
            pt.set_vel(N, pt.pos_from(origin).dt(N))
    return Kinematics(N, B, pts, tuple(coords))


@dataclass(frozen=True)
class NonlinearModel:
    """Exact energies and constraints in plain symbols (no functions of time).

    coordinates : x = [R, sigma, tau, psi, theta, phi] [m, rad];  speeds : their rates [m/s, rad/s]
    kinetic, potential : T(x, x') and V(x) [J]; V = -m g Z_G (+ extra bodies), zero at Z_I = 0
    constraints : (f_1, f_2) of eq. (2), zero when the arms have length R_o [m^2]
    """

    coordinates: tuple[sp.Symbol, ...]
    speeds: tuple[sp.Symbol, ...]
    kinetic: sp.Expr
    potential: sp.Expr
    constraints: tuple[sp.Expr, ...]


def aircraft_body(kin: Kinematics) -> me.RigidBody:
    """The aircraft as a rigid body at G, potential energy -m g Z_G set (Z down)."""
    inertia = me.inertia(kin.body, Ix, Iy, Iz, ixy=-Ixy, iyz=-Iyz, izx=-Ixz)
    body = me.RigidBody("aircraft", kin.points["G"], kin.body, m, (inertia, kin.points["G"]))
    body.potential_energy = -m * g * kin.height_down("G")
    return body


def arm_constraints(kin: Kinematics) -> tuple[sp.Expr, sp.Expr]:
    """f_1, f_2 of eq. (2): |P' - P|^2 - R_o^2 and |Q' - Q|^2 - R_o^2 [m^2]."""
    arms = (kin.points[low].pos_from(kin.points[up]) for up, low in (("P", "P'"), ("Q", "Q'")))
    f_1, f_2 = (arm.dot(arm) - R_o**2 for arm in arms)
    return f_1, f_2


def nonlinear_model(extra_bodies: Sequence[ExtraBody] = ()) -> NonlinearModel:
    """Exact T, V and constraints of the aircraft (a rigid body) plus any extra bodies."""
    kin = rig_kinematics()
    aircraft = aircraft_body(kin)
    kinetic, potential = aircraft.kinetic_energy(kin.inertial), aircraft.potential_energy
    for body in extra_bodies:
        t_body, v_body = body.energies(kin)
        kinetic, potential = kinetic + t_body, potential + v_body
    return NonlinearModel(X_SYMBOLS, XD_SYMBOLS, kin.plain(kinetic), kin.plain(potential),
                          tuple(kin.plain(f) for f in arm_constraints(kin)))


@dataclass(frozen=True)
class LinearModel:
    """Eq. (3) derived: M q'' + K q = F w / m for q = [sigma, tau, psi, theta], per unit aircraft mass.

    mass : M (4x4) [m^2];  stiffness : K (4x4), g included [m^2/s^2]
    forces : F (4x4), Q = F [X, Y, M, N] with X, Y [N] at G along X_B, Y_B, M, N [N m] about Y_B, Z_B
    cg_velocity : J_cg (3x4), V_cg in F_B = J_cg q' at first order [m]
    rate_jacobian : J_w (3x4), body rates [p, q, r] in F_B = J_w q' at first order [-]
    dependent : {"R": ..., "phi": ...} second-order series of the dependent coordinates [m, rad]
    independent : the symbols of q
    """

    mass: sp.Matrix
    stiffness: sp.Matrix
    forces: sp.Matrix
    cg_velocity: sp.Matrix
    rate_jacobian: sp.Matrix
    dependent: dict[str, sp.Expr]
    independent: tuple[sp.Symbol, ...]


def _hessian_at_rest(expr: sp.Expr, variables: Sequence[sp.Symbol], rest: dict) -> sp.Matrix:
    return sp.Matrix(len(variables), len(variables),
                     lambda i, j: sp.diff(expr, variables[i], variables[j]).xreplace(rest))


def _scatter(rows: dict[int, sp.Expr]) -> sp.Matrix:
    """6x1 column over x with the given rows filled (expanded), zero elsewhere."""
    return sp.Matrix([sp.expand(rows.get(i, 0)) for i in range(len(COORDINATE_NAMES))])


def derive(extra_bodies: Sequence[ExtraBody] = ()) -> LinearModel:
    """Linearise the rig about rest in q = [sigma, tau, psi, theta]: eq. (3), per unit mass.

    With x(eps) = eps x1 + eps^2 x2 (x1 = q on the independent rows, x2 = 0 there), the
    constraints f(x) = 0 give order by order
        J x1 = 0                          -> x1 on the dependent rows (here 0)
        J x2 + 1/2 x1^T H_f x1 = 0        -> x2 on the dependent rows: R and phi to second order
    and V(x(eps)) = V0 + eps grad V . x1 + eps^2 (1/2 x1^T H_V x1 + grad V . x2) + ...
    The eps term must vanish (rest is an equilibrium): checked. T is a quadratic form in the rates,
    so to second order T = 1/2 x1'^T (d^2T/dx'^2 at rest) x1'.
    """
    nl = nonlinear_model(extra_bodies)
    x, xd = nl.coordinates, nl.speeds
    rest = {s: 0 for s in (*x, *xd)}
    ind = [COORDINATE_NAMES.index(n) for n in INDEPENDENT]
    dep = [COORDINATE_NAMES.index(n) for n in DEPENDENT]
    q = tuple(x[i] for i in ind)
    f = sp.Matrix(nl.constraints)

    jac = f.jacobian(x).xreplace(rest)
    j_dep, j_ind = jac[:, dep], jac[:, ind]
    if j_dep.det() == 0:
        raise ValueError("constraints do not determine R and phi at rest: dependent Jacobian singular")
    x1 = _scatter({**dict(zip(ind, q)), **dict(zip(dep, -j_dep.LUsolve(j_ind * sp.Matrix(q))))})
    second = sp.Matrix([(x1.T * _hessian_at_rest(fk, x, rest) * x1)[0] / 2 for fk in f])
    x2 = _scatter(dict(zip(dep, -j_dep.LUsolve(second))))
    dependent = {n: sp.factor(x1[i] + x2[i]) for n, i in zip(DEPENDENT, dep)}

    grad_v = sp.Matrix([nl.potential]).jacobian(x).xreplace(rest)
    first = sp.expand((grad_v * x1)[0])
    if first != 0:
        raise ValueError(f"rest is not an equilibrium: first-order potential {first}")
    v2 = sp.expand((x1.T * _hessian_at_rest(nl.potential, x, rest) * x1)[0] / 2 + (grad_v * x2)[0])

    # Rates at first order: x1' = C q' with C = dx1/dq.
    c = x1.jacobian(q)
    kinetic0 = sp.expand(nl.kinetic.xreplace({s: 0 for s in x}))
    m_full = sp.hessian(kinetic0, xd)
    mass = sp.simplify(c.T * m_full * c / m)
    stiffness = sp.simplify(sp.hessian(v2, q) / m)

    kin = rig_kinematics()

    def body_components(vec: me.Vector) -> sp.Matrix:
        comps = kin.plain(vec.to_matrix(kin.body))
        return (comps.jacobian(xd).xreplace(rest) * c).applyfunc(sp.simplify)

    cg_velocity = body_components(kin.velocity("G"))
    rate_jacobian = body_components(kin.body.ang_vel_in(kin.inertial))
    # Virtual power of X B.x + Y B.y at G and M B.y + N B.z on the body.
    forces = sp.Matrix.hstack(cg_velocity.T[:, 0], cg_velocity.T[:, 1],
                              rate_jacobian.T[:, 1], rate_jacobian.T[:, 2])

    # Per unit aircraft mass: Ix, Ixy, Ixz (roll) must drop out, m must cancel.
    per_unit = {Iy: Iy_m * m, Iz: Iz_m * m, Iyz: Iyz_m * m, m_a: arm_mass_ratio * m}
    mass = mass.xreplace(per_unit).applyfunc(sp.simplify)
    stiffness = stiffness.xreplace(per_unit).applyfunc(sp.simplify)
    leftover = (mass.free_symbols | stiffness.free_symbols) & {m, Ix, Ixy, Ixz, Iy, Iz, Iyz, m_a}
    if leftover:
        raise ValueError(f"linear equations still depend on {sorted(map(str, leftover))}; expected none")
    return LinearModel(mass, stiffness, forces, cg_velocity, rate_jacobian, dependent, q)


# --------------------------------------------------------------------------- exact equations

EXACT_PARAMETERS: tuple[sp.Symbol, ...] = (R_o, d, r, e, g, Ix_m, Iy_m, Iz_m, Ixy_m, Ixz_m, Iyz_m, mk, mg,
                                           xM, yM, zM)
"""The parameter vector p of the generated exact equations, per unit aircraft mass where it is a
mass property: R_o, d, r, e [m], g [m/s^2], Ix..Iyz / m [m^2], mk, mg [-], x_M, y_M, z_M [m]."""


@dataclass(frozen=True)
class ExactEquations:
    """The rig's exact equations of motion in the six coordinates x = [R, sigma, tau, psi, theta, phi],
    from the Lagrangian of the aircraft and the pinned arms with the arm constraints f(x) = 0 (eq. (1)
    with its multipliers), per unit aircraft mass, with no truncation:

        M(x) x'' + b(x, x') = Q + A(x)^T lambda,      A(x) x'' + a(x, x') = 0

    mass : M (6x6) [m^2 or m, per row]; bias : b = d/dt(dT/dx')|_{x''=0} - dT/dx + dV/dx (6)
    constraints : f (2) [m^2]; constraint_jacobian : A = df/dx (2x6); constraint_bias : a = (dA/dt) x' (2)
    cg_velocity : J (3x6), the c.g. velocity in F_B is J x' [m/s] (exact, for the damping of eq. (4))
    rates : W (3x6), the body rates omega_B = W x' [rad/s] (and the gyros' signal)
    imu : (Ji (3x6), ci (3)): the specific force at the IMU in F_B is Ji x'' + ci [m/s^2]
    dependent : (R, phi) in closed form of q = [sigma, tau, psi, theta] (the constraints solved exactly)
    Q (generalized forces per unit mass) is built by the caller from J and W by virtual power.
    """

    mass: sp.Matrix
    bias: sp.Matrix
    constraints: sp.Matrix
    constraint_jacobian: sp.Matrix
    constraint_bias: sp.Matrix
    cg_velocity: sp.Matrix
    rates: sp.Matrix
    imu: tuple[sp.Matrix, sp.Matrix]
    dependent: tuple[sp.Expr, sp.Expr]


def exact_equations() -> ExactEquations:
    """Derive the exact equations of the aircraft on two pinned arms (mk, mg; massless for mk = mg = 0).

    T and V are those of `nonlinear_model(PINNED_ARMS)`; with p = dT/dx', Lagrange's equations give
    M = dp/dx', b = sum_k dp/dx_k x'_k - dT/dx + dV/dx. The dependent coordinates: with u = B_y - e_y
    (F_B's y axis minus F_I's), the two arm constraints are O.u = 0 and |O|^2 = R_o^2 - d^2 |u|^2;
    B_y = a cos(phi) + b sin(phi) with a, b the body's y and z axes at phi = 0, so
    phi = asin(C / sqrt(A^2 + B^2)) - atan(A / B) with A = o.a, B = o.b, C = o.e_y (o = O / |O|), and
    R = sqrt(R_o^2 - d^2 (2 - 2 B_y.e_y)) - R_o (the branch through rest).
    """
    nl = nonlinear_model(PINNED_ARMS)
    x, xd, xdd = X_SYMBOLS, XD_SYMBOLS, XDD_SYMBOLS
    per_unit = {Ix: Ix_m * m, Iy: Iy_m * m, Iz: Iz_m * m, Ixy: Ixy_m * m, Ixz: Ixz_m * m, Iyz: Iyz_m * m}
    T = sp.expand(nl.kinetic.xreplace(per_unit) / m)
    V = sp.expand(nl.potential.xreplace(per_unit) / m)
    momenta = [sp.diff(T, v) for v in xd]
    mass = sp.Matrix(6, 6, lambda i, j: sp.diff(momenta[i], xd[j]))
    bias = sp.Matrix([sum(sp.diff(momenta[i], x[k]) * xd[k] for k in range(6)) - sp.diff(T, x[i])
                      + sp.diff(V, x[i]) for i in range(6)])
    f = sp.Matrix(nl.constraints)
    A = f.jacobian(x)
    a = (A * sp.Matrix(xd)).jacobian(x) * sp.Matrix(xd)

    kin = rig_kinematics()
    B, N = kin.body, kin.inertial
    v_cg = kin.plain(kin.velocity("G").to_matrix(B))
    omega = kin.plain(B.ang_vel_in(N).to_matrix(B))
    J = v_cg.jacobian(xd)
    W = omega.jacobian(xd)
    imu = kin.points["O"].locatenew("IMU", xM * B.x + yM * B.y + zM * B.z)
    acc = imu.pos_from(kin.points["origin"]).dt(N).dt(N)
    specific = kin.plain((acc - g * N.z).to_matrix(B))      # gravity along +Z_I
    Ji = specific.jacobian(xdd)
    ci = specific.xreplace({s_: 0 for s_ in xdd})

    return ExactEquations(mass, bias, f, A, a, J, W, (Ji, ci), exact_equations_dependent(kin))


def _numba_code(e) -> str:
    """The expression e as numba source: numpy's functions, and sin, cos, sqrt, asin and atan
    through station.model.complexstep (first order in a complex step's tiny imaginary part, at
    half the transcendentals or fewer)."""
    text = sp.printing.pycode(e).replace("math.", "np.")
    for f in ("sin", "cos", "sqrt", "asin", "atan"):
        text = text.replace(f"np.{f}(", f"c{f}(")
    return text


def _numba_source(name: str, inputs: Sequence[tuple[str, Sequence[sp.Symbol]]],
                  outputs: Sequence[tuple[str, sp.Matrix]], doc: str) -> str:
    """A numba function filling output arrays from input arrays, the expressions shared by CSE.

    inputs : (argument name, the symbols read from it in order); outputs : (argument name, matrix)
    The code is generic in the number type (real or complex-step) and uses numpy's functions.
    """
    exprs = [e for _, mat in outputs for e in mat]
    replacements, reduced = sp.cse(exprs, symbols=sp.numbered_symbols("t_"), optimizations="basic")
    lines = [f"@numba.njit(cache=True)", f"def {name}({', '.join([n for n, _ in inputs] + [n for n, _ in outputs])}):",
             f'    """{doc}"""']
    for arg, syms in inputs:
        for k, sym in enumerate(syms):
            lines.append(f"    {sym} = {arg}[{k}]")
    for sym, e in replacements:
        lines.append(f"    {sym} = {_numba_code(e)}")
    it = iter(reduced)
    for out, mat in outputs:
        for i in range(mat.rows):
            for j in range(mat.cols):
                idx = f"{i}, {j}" if mat.cols > 1 else f"{i}"
                lines.append(f"    {out}[{idx}] = {_numba_code(next(it))}")
    return "\n".join(lines) + "\n"


def _numba_tangent_source(name: str, inputs: Sequence[tuple[str, Sequence[sp.Symbol]]],
                          outputs: Sequence[tuple[str, sp.Matrix]], doc: str) -> str:
    """The forward-mode tangent of `_numba_source`'s function: its values, number for number (the
    same CSE and text), and along C directions the derivatives of every value, by the chain rule
    through the CSE's temporaries, real arithmetic.

    Arguments: the inputs, then each input's tangent T<name> (its shape + (C,)), the outputs,
    then each output's tangent T<name> (its shape + (C,)). Every partial derivative is a scalar
    computed once (shared by CSE with the values, sin and cos of one angle by one another); then
    one loop along the C columns computes a column's tangents, the temporaries' as local scalars
    (one loop: a loop per temporary compiled slowly, ~2 minutes, and went through memory).
    """
    exprs = [e for _, mat in outputs for e in mat]
    replacements, reduced = sp.cse(exprs, symbols=sp.numbered_symbols("t_"), optimizations="basic")
    value_src = _numba_source(name, inputs, outputs, doc).splitlines()
    # the value lines, as _numba_source writes them (after its decorator, def and docstring)
    body = value_src[3:]
    t_row = {sym: k for k, (sym, _) in enumerate(replacements)}
    known = {e: sym for sym, e in replacements}
    # partial derivatives of each temporary and output, in terms of the temporaries where they are one
    in_tan = {}
    for arg, syms in inputs:
        for k, sym in enumerate(syms):
            in_tan[sym] = f"T{arg}[{k}, c]"

    def tangent_ref(sym):
        return in_tan[sym] if sym in in_tan else f"d_{t_row[sym]}"

    def partials(e):
        out = []
        for f in sorted(e.free_symbols, key=lambda s: s.name):
            if f not in in_tan and f not in t_row:
                continue
            pd = sp.diff(e, f)
            pd = pd.xreplace(known)
            if pd != 0:
                out.append((f, pd))
        return out

    targets = [(f"d_{t_row[sym]}", e) for sym, e in replacements]
    it = iter(reduced)
    for out, mat in outputs:
        for i in range(mat.rows):
            for j in range(mat.cols):
                idx = f"{i}, {j}" if mat.cols > 1 else f"{i}"
                targets.append((f"T{out}[{idx}, c]", next(it)))
    parts = [partials(e) for _, e in targets]
    flat = [pd for ps in parts for _, pd in ps]
    extra, flat_reduced = sp.cse(flat, symbols=sp.numbered_symbols("u_"), optimizations="basic")
    code = _numba_code
    lines = list(body)
    for sym, e in extra:
        lines.append(f"    {sym} = {code(e)}")
    fr = iter(flat_reduced)
    pd_names = []
    n_pd = 0
    for ps in parts:
        names = []
        for f, _ in ps:
            pd = next(fr)
            if pd.is_Number or pd.is_Symbol:
                names.append(code(pd))
            else:
                nm = f"v_{n_pd}"
                n_pd += 1
                lines.append(f"    {nm} = {code(pd)}")
                names.append(nm)
        pd_names.append(names)
    first = outputs[0][0]
    lines.append(f"    nc = T{first}.shape[-1]")
    lines.append("    for c in range(nc):")
    for (target, _), ps, names in zip(targets, parts, pd_names):
        terms = []
        for (f, _), nm in zip(ps, names):
            ref = tangent_ref(f)
            if nm == "1":
                terms.append(ref)
            elif nm == "-1":
                terms.append(f"-{ref}")
            else:
                terms.append(f"{nm}*{ref}")
        rhs = " + ".join(terms) if terms else "0.0"
        lines.append(f"        {target} = {rhs}")
    args = ([n for n, _ in inputs] + [f"T{n}" for n, _ in inputs] + [n for n, _ in outputs]
            + [f"T{n}" for n, _ in outputs])
    head = ["@numba.njit(cache=True, nogil=True)",
            f"def {name}_tangent({', '.join(args)}):",
            f'    """{doc} With the tangents T<name> (shape + (C,)) of the inputs, the outputs\' tangents."""']
    return "\n".join(head + lines) + "\n"


@dataclass(frozen=True)
class BodyKinematics:
    """What the exact dynamics need of the rig's kinematics, exact, as functions of x, x'.

    O : the lower hinge line's midpoint in F_I (3) [m];  JO : dO/dx (3x6), so v_O = JO x';
    dJO : (dJO/dt) x' (3), so a_O = JO x'' + dJO [m/s^2]
    R : R_IB (3x3), F_B components to F_I;  Jw : omega_B = Jw x' (3x6), body rates in F_B;
    dJw : (dJw/dt) x' (3), so alpha_B = Jw x'' + dJw [rad/s^2]
    dependent : (R, phi) of q in closed form (see `exact_equations`)
    Every other point of the body (G, P', Q', the IMU) follows from O and the rotation (a rigid body),
    and the dynamics from Kane's form of Lagrange's equations (station.model.exact), which
    tests/test_exact.py holds equal to `exact_equations`.
    """

    O: sp.Matrix
    JO: sp.Matrix
    dJO: sp.Matrix
    R: sp.Matrix
    Jw: sp.Matrix
    dJw: sp.Matrix
    dependent: tuple[sp.Expr, sp.Expr]


def body_kinematics() -> BodyKinematics:
    """The kinematics of `BodyKinematics`, from `rig_kinematics` (no hand algebra)."""
    kin = rig_kinematics()
    B, N = kin.body, kin.inertial
    x, xd = X_SYMBOLS, XD_SYMBOLS
    O = kin.plain(kin.position("O").to_matrix(N))
    JO = O.jacobian(x)
    dJO = (JO * sp.Matrix(xd)).jacobian(x) * sp.Matrix(xd)
    R = kin.plain(N.dcm(B))
    w = kin.plain(B.ang_vel_in(N).to_matrix(B))
    Jw = w.jacobian(xd)
    dJw = (Jw * sp.Matrix(xd)).jacobian(x) * sp.Matrix(xd)
    return BodyKinematics(O.applyfunc(sp.simplify), JO.applyfunc(sp.simplify), dJO.applyfunc(sp.simplify),
                          R, Jw.applyfunc(sp.simplify), dJw.applyfunc(sp.simplify), exact_equations_dependent(kin))


def exact_equations_dependent(kin: Kinematics) -> tuple[sp.Expr, sp.Expr]:
    """(R, phi) of q = [sigma, tau, psi, theta] in closed form (derivation in `exact_equations`)."""
    B, N = kin.body, kin.inertial
    R_, sig, tau, psi, th, phi = X_SYMBOLS
    o = kin.plain(kin.position("O").to_matrix(N)).xreplace({R_: 0}) / R_o
    by = kin.plain(B.y.to_matrix(N))
    bz = kin.plain(B.z.to_matrix(N))
    ay, az = by.xreplace({phi: 0}), bz.xreplace({phi: 0})
    A_, B_, C_ = (o.T * ay)[0], (o.T * az)[0], o[1]
    phi_exact = sp.asin(C_ / sp.sqrt(A_**2 + B_**2)) - sp.atan(A_ / B_)
    byy = by[1].xreplace({phi: phi_exact})
    return sp.sqrt(R_o**2 - d**2 * (2 - 2 * byy)) - R_o, phi_exact


def generated_exact_source(kb: BodyKinematics) -> str:
    """Text of generated_exact.py: the kinematics the exact dynamics are assembled from."""
    q = (X_SYMBOLS[1], X_SYMBOLS[2], X_SYMBOLS[3], X_SYMBOLS[4])
    pars = ("p", (R_o, d))
    head = (
        '"""Exact kinematics of the bifilar rig (station.model.derive.body_kinematics), no truncation.\n\n'
        "GENERATED by station/model/derive.py (`python -m station.model.derive`); do not edit.\n"
        "x = [R, sigma, tau, psi, theta, phi] [m, rad]; xd their rates; p = (R_o, d) [m].\n"
        "Every function is generic in the number type (float64 or complex128 for complex-step derivatives;\n"
        "sin, cos, sqrt, asin and atan through station.model.complexstep).\n"
        '"""\n'
        "# GENERATED FILE - DO NOT EDIT. Regenerate with: python -m station.model.derive\n"
        "from __future__ import annotations\n\nimport numba\nimport numpy as np\n\n"
        "from .complexstep import casin, catan, ccos, csin, csqrt\n\n"
        f'SOURCE_HASH = "{source_hash()}"\n'
        '"""SHA-256 of station/model/derive.py when this file was generated."""\n\n\n')
    kin = _numba_source(
        "exact_kinematics", [("x", X_SYMBOLS), ("xd", XD_SYMBOLS), pars],
        [("O", kb.O), ("JO", kb.JO), ("dJO", kb.dJO), ("RIB", kb.R), ("Jw", kb.Jw), ("dJw", kb.dJw)],
        "O (3), JO (3,6), dJO (3), RIB = R_IB (3,3), Jw (3,6), dJw (3) of BodyKinematics at the state (x, xd).")
    dep = _numba_source(
        "exact_dependent", [("q", q), pars], [("out", sp.Matrix(kb.dependent))],
        "out (2) = (R [m], phi [rad]) of q = [sigma, tau, psi, theta] [rad]: the arm constraints solved exactly.")
    kin_t = _numba_tangent_source(
        "exact_kinematics", [("x", X_SYMBOLS), ("xd", XD_SYMBOLS), pars],
        [("O", kb.O), ("JO", kb.JO), ("dJO", kb.dJO), ("RIB", kb.R), ("Jw", kb.Jw), ("dJw", kb.dJw)],
        "exact_kinematics, and its tangent.")
    dep_t = _numba_tangent_source(
        "exact_dependent", [("q", q), pars], [("out", sp.Matrix(kb.dependent))], "exact_dependent, and its tangent.")
    return head + kin + "\n\n" + dep + "\n\n" + kin_t + "\n\n" + dep_t


# --------------------------------------------------------------------------- code generation

def source_hash() -> str:
    """SHA-256 of this file's bytes: generated.py records it so a test can see it is stale."""
    return hashlib.sha256(Path(__file__).read_bytes()).hexdigest()


def _code(expr: sp.Expr, args: Sequence[sp.Symbol]) -> str:
    # Only rational functions of the arguments: plain arithmetic, so complex-step inputs work.
    if not sp.sympify(expr).is_rational_function(*args) or not expr.free_symbols <= set(args):
        raise ValueError(f"cannot generate complex-safe code for {expr}: not a rational function of {args}")
    return sp.pycode(expr)


def _matrix_code(name: str, mat: sp.Matrix, args: Sequence[sp.Symbol], indent: str = "    ") -> str:
    rows = [indent + "    [" + ", ".join(_code(v, args) for v in mat.row(i)) + "]," for i in range(mat.rows)]
    return f"{indent}{name} = batch_matrix(dtype, [\n" + "\n".join(rows) + f"\n{indent}])\n"


def _function_code(name: str, args: Sequence[sp.Symbol], doc: str, outputs: Sequence[tuple[str, sp.Matrix]]) -> str:
    arglist = ", ".join(str(a) for a in args)
    typed = ", ".join(f"{a}: Scalar" for a in args)
    body = "".join(_matrix_code(out, mat, args) for out, mat in outputs)
    returns = ", ".join(out for out, _ in outputs)
    result = "np.ndarray" if len(outputs) == 1 else f"tuple[{', '.join(['np.ndarray'] * len(outputs))}]"
    return (f"def {name}(\n    {typed},\n) -> {result}:\n"
            f'    """{doc}"""\n'
            f"    dtype = np.result_type(np.float64, {arglist})\n"
            f"{body}"
            f"    return {returns}\n")


_GEOMETRY_DOC = """
    R_o : pendulum arm length [m];  d : half the distance between the arms [m]
    r : c.g. depth below the line P'Q' [m];  e : c.g. lateral offset from the XZ_I plane [m]
    Iy_m, Iz_m, Iyz_m : Iy_B/m, Iz_B/m, Iyz_B/m about the c.g. in F_B [m^2];  g : gravity [m/s^2]
    Real or complex (complex-step) scalars, or (B,) arrays of them (then every result is (B, 4, 4))."""


def generated_source(base: LinearModel, arms: LinearModel | None) -> str:
    """Text of generated.py for the derived models."""
    lin_args = (R_o, d, r, e, Iy_m, Iz_m, Iyz_m, g)
    parts = [
        '"""Equations of motion of the bifilar rig, eq. (3) of the paper: M q\'\' + K q = F w / m.\n\n'
        "GENERATED by station/model/derive.py (`python -m station.model.derive`); do not edit.\n"
        "q = [sigma, tau, psi, theta] [rad]; w = [X, Y, M, N] aerodynamic forces [N] along X_B, Y_B and\n"
        "moments [N m] about Y_B, Z_B; M, K, F per unit aircraft mass m. See derive.py for the geometry.\n"
        '"""\n'
        "# GENERATED FILE - DO NOT EDIT. Regenerate with: python -m station.model.derive\n"
        "from __future__ import annotations\n\nimport numpy as np\n\nfrom .contract import batch_matrix\n\n"
        "Scalar = float | complex | np.ndarray\n"
        '"""Arguments may be complex (the estimator takes complex-step derivatives through these), and\n'
        'arrays (B,) of a batch: the results are then (B, rows, cols)."""\n\n'
        f'SOURCE_HASH = "{source_hash()}"\n'
        '"""SHA-256 of station/model/derive.py when this file was generated."""\n\n'
        f"R_SECOND_ORDER = {str(base.dependent['R'])!r}\n"
        f"PHI_SECOND_ORDER = {str(base.dependent['phi'])!r}\n"
        '"""Dependent coordinates R [m] and phi [rad] to second order (from the arm constraints)."""\n\n\n',
        _function_code(
            "linear_mass_stiffness", lin_args,
            "Mass matrix M [m^2] and stiffness K [m^2/s^2] of eq. (3), both (4, 4), massless arms.\n"
            + _GEOMETRY_DOC + "\n    ",
            [("M", base.mass), ("K", base.stiffness)]),
        "\n\n",
        _function_code(
            "cg_velocity_jacobian", (R_o, r, e),
            "J_cg (3, 4): c.g. velocity in F_B [m/s] = J_cg q' at first order (V_X, V_Y of eq. (4)).\n"
            "\n    R_o : arm length [m];  r : c.g. depth below P'Q' [m];  e : c.g. lateral offset [m]\n    ",
            [("J", base.cg_velocity)]),
        "\n\n",
        _function_code(
            "generalized_force_matrix", (R_o, r, e),
            "F (4, 4): generalized forces Q = F [X, Y, M, N] of eq. (3)'s right-hand side [m].\n"
            "\n    R_o : arm length [m];  r : c.g. depth below P'Q' [m];  e : c.g. lateral offset [m]\n    ",
            [("F", base.forces)]),
    ]
    if arms is not None:
        parts += [
            "\n\n",
            _function_code(
                "arms_mass_stiffness", (*lin_args, mk, mg),
                "M, K (4, 4) of eq. (3) with the pendulum arms' dynamics: each arm pinned at its upper hinge.\n"
                + _GEOMETRY_DOC + "\n    mk, mg : each arm's kinetic and gravitational mass ratio at its lower hinge [-]"
                "\n        (station.model.exact.arm_ratios; a uniform rod of mass m_a: m_a / (3 m), m_a / (2 m))\n    ",
                [("M", arms.mass), ("K", arms.stiffness)]),
        ]
    return "".join(parts)


def main() -> int:
    """Derive the base and arms models and the exact kinematics, write generated.py and
    generated_exact.py, print what was found."""
    start = time.perf_counter()
    base = derive()
    arms = derive(PINNED_ARMS)
    kinematics = body_kinematics()
    elapsed = time.perf_counter() - start
    GENERATED_PATH.write_text(generated_source(base, arms))
    GENERATED_EXACT_PATH.write_text(generated_exact_source(kinematics))
    print(f"derived in {elapsed:.1f} s; wrote {GENERATED_PATH} and {GENERATED_EXACT_PATH}")
    print(f"R   = {base.dependent['R']}\nphi = {base.dependent['phi']}")
    print(f"M = {base.mass.tolist()}\nK = {base.stiffness.tolist()}")
    print(f"M_arms - M = {(arms.mass - base.mass).applyfunc(sp.factor).tolist()}")
    print(f"K_arms - K = {(arms.stiffness - base.stiffness).applyfunc(sp.factor).tolist()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
