"""`viscous-damping`: linear (viscous) damping beside the quadratic law of eq. (4).

The aerodynamic damping of eq. (4) is quadratic in the velocities; a hinge or a rig with some
structural damping adds a force proportional to the velocity:

    X = -m (d_X V_X |V_X| + c_X V_X),  Y likewise,  M = -m (d_M theta'|theta'| + c_M theta'),  N likewise

The linear variant carries c_X, c_Y, c_N, c_M excluded; this variant frees them. Everything else,
and the exact tangent-linear sensitivities (c enters the damping law whose derivative stands beside it
in station.model.equations), is the linear variant's: the smallest example of the variant contract.
"""
from __future__ import annotations

from ..params import FREE, ParameterSet
from ..rig import Rig
from .linear import LinearModel

VISCOUS = ("cX", "cY", "cN", "cM")


class ViscousDamping(LinearModel):
    """The linear model with the viscous damping coefficients c_X, c_Y [1/s], c_N, c_M [m^2/s] free."""

    name = "viscous-damping"
    description = "the linear model with linear (viscous) damping beside the quadratic law (4)"

    def default_parameters(self, rig: Rig) -> ParameterSet:
        ps = super().default_parameters(rig)
        for n in VISCOUS:
            ps = ps.with_status(n, FREE)
        return ps
