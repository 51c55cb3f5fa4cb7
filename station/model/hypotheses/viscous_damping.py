"""`viscous-damping`: linear (viscous) damping beside the quadratic law of eq. (4).

The aerodynamic damping of eq. (4) is quadratic in the velocities; a hinge or a rig with some
structural damping adds a force proportional to the velocity:

    X = -m (d_X V_X |V_X| + c_X V_X),  Y likewise,  M = -m (d_M theta'|theta'| + c_M theta'),  N likewise

The linear variant carries c_X, c_Y, c_N, c_M excluded; this extension frees them. The law and its
derivative stand in station.model.equations, so the exact tangent-linear sensitivities still apply.
"""
from __future__ import annotations

from ..extended import Extension, _p, register

VISCOUS = ("cX", "cY", "cN", "cM")


@register
class ViscousDamping(Extension):
    name = "viscous-damping"
    description = "linear (viscous) damping beside the quadratic law (4)"
    kind = "status"
    tested = VISCOUS

    def parameters(self, rig):
        return [_p("cX", 0.0, "1/s", "linear damping along X_B per unit mass"),
                _p("cY", 0.0, "1/s", "linear damping along Y_B per unit mass"),
                _p("cN", 0.0, "m^2/s", "linear yaw damping per unit mass"),
                _p("cM", 0.0, "m^2/s", "linear pitch damping per unit mass")]
