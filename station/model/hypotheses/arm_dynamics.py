"""`arm-dynamics`: the pendulum arms' own mass and inertia (the paper's suggestion 1).

Each arm is pinned at its upper hinge and carried by the body's lower hinge; seen from the body it
is a kinetic mass I_P / R_o^2 and a gravitational mass m_a c / R_o at the lower hinge
(station.model.exact.arm_ratios, exact for any motion). In eq. (3) they add
2 mk diag(R_o^2, R_o^2, d^2, 0) to M and 2 mg g diag(R_o, R_o, d^2 / R_o, 0) to K (derived:
station.model.derive, PINNED_ARMS). arm_mass [kg] is each arm's mass; its c.g. and inertia come from
the rig file (arm_cg, arm_inertia; default a uniform rod). When the rig file gives arm_mass, the
default model uses it, fixed ("weighed"); the diagnosis can estimate it from 0 when it does not.
"""
from __future__ import annotations

import numpy as np

from ..extended import Extension, _p, register


@register
class ArmDynamics(Extension):
    name = "arm-dynamics"
    description = "the pendulum arms' mass and inertia"
    kind = "structure"
    tested = ("arm_mass",)

    def parameters(self, rig):
        if rig.arm_mass is not None:
            return [_p("arm_mass", rig.arm_mass, "kg", "mass of each pendulum arm", "fixed",
                       "weighed: the rig file's arm_mass", (0.0, np.inf))]
        return [_p("arm_mass", 0.0, "kg", "mass of each pendulum arm", bounds=(0.0, np.inf))]

    def start_points(self, rig, series, base_values):
        """Arms of 0.5 % of the suspended mass: the null value 0 lies on the bound, where a
        Gauss-Newton step that wants less mass is clipped and the refit stops short (the arms'
        mass trades against r and Iy_B along a long valley)."""
        return [({"arm_mass": 0.005 * rig.mass}, rig, series)]
