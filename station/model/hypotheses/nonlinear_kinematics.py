"""`nonlinear-kinematics`: the exact nonlinear equations of the rig in place of their linearisation.

At an ordinary push the linearised eqs. (3) and (6) leave out what the paper saw in its residuals
(its Fig. 5, "second-order nonlinearities"): the roll rate of phi = sigma psi, the forcing-up of a
yaw R = -d^2 psi^2 / (2 R_o), the centripetal accelerations, the amplitude-dependent frequencies.
This extension adds kappa times the exact remainder (station.model.forcing): the exact dynamics
and outputs of station.model.exact (the derived Lagrangian, constraints solved exactly) minus their
linearisation. kappa_nl = 1 (fixed) is the exact model; the diagnosis tests kappa_nl from 0.

The exact terms also read the roll inertia (at third order): Ix_B = Iz_B - Iy_B + dIx_B (a flat body
for dIx_B = 0), Ixz_B and Ixy_B, fixed at 0 unless set.
"""
from __future__ import annotations

from ..extended import Extension, _p, register


@register
class NonlinearKinematics(Extension):
    name = "nonlinear-kinematics"
    description = "the exact nonlinear equations of the rig (second- and higher-order kinematics)"
    kind = "forcing"
    tested = ("kappa_nl",)

    def parameters(self, rig):
        third = "enters only the exact model's third-order terms"
        return [
            _p("kappa_nl", 1.0, "-", "fraction of the exact nonlinear terms (1: the exact model)", "fixed",
               "the exact model; the diagnosis tests it from 0"),
            _p("dIx_B", 0.0, "kg m^2", "roll inertia minus the flat-body value Iz_B - Iy_B, F_B", "fixed", third),
            _p("Ixz_B", 0.0, "kg m^2", "product of inertia  int x z dm, F_B", "fixed", third),
            _p("Ixy_B", 0.0, "kg m^2", "product of inertia  int x y dm, F_B", "fixed", third),
        ]
