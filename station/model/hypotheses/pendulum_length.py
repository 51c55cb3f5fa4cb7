"""`pendulum-length`: the data disagree with the rig file's pendulum length R_o.

R_o is measured once with a tape; the estimator holds it fixed (the paper). This extension
estimates it: R_o enters eq. (3) (M, K), the c.g. velocity of eq. (4) and the output equation (6).
In the linear model R_o, r and Iy_B nearly trade, so only a length well off (a percent or more) is
seen; a small tape error is an uncertainty of the input, not a hypothesis (the error budget).
"""
from __future__ import annotations

import numpy as np

from ..extended import Extension, _p, register


@register
class PendulumLength(Extension):
    name = "pendulum-length"
    description = "a pendulum length other than the rig file's"
    kind = "structure"
    tested = ("R_o",)

    def parameters(self, rig):
        return [_p("R_o", rig.pendulum_length, "m", "pendulum arm length between the hinge lines",
                   bounds=(0.5 * rig.pendulum_length, 2.0 * rig.pendulum_length))]

    def null(self, rig):
        return {"R_o": rig.pendulum_length}

    def start_points(self, rig, series, base_values):
        """R_o at the base fit's lateral-sway length R_l: with ball hinges the lateral sway is a
        simple pendulum of the arms' true length (the base fit's r and Iy_B trade against R_o)."""
        import dataclasses
        R_l = float(base_values.get("R_l", rig.pendulum_length))
        lo, hi = 0.5 * rig.pendulum_length, 2.0 * rig.pendulum_length
        if not lo < R_l < hi or abs(R_l / rig.pendulum_length - 1) < 1e-3:
            return []
        return [({"R_o": R_l}, dataclasses.replace(rig, pendulum_length=R_l), series)]
