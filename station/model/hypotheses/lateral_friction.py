"""`lateral-friction`: Coulomb friction in the lateral hinges (the paper's pin hinges).

The paper's lateral motion runs on pin hinges "subject to significant Coulomb friction". A dry
friction of the hinges opposes the lateral arm rate tau': the generalized force per unit mass on
tau is -R_o mu_l tanh(tau' / TAU_EPS) (station.model.forcing; the sign smoothed over TAU_EPS = 1e-3 rad/s),
mu_l [m/s^2] the friction force per unit suspended mass at the lower hinge line. It makes the
lateral sway's amplitude decay linearly in time, not exponentially.
"""
from __future__ import annotations

import numpy as np

from ..extended import Extension, _p, register


@register
class LateralFriction(Extension):
    name = "lateral-friction"
    description = "Coulomb friction in the lateral hinges"
    kind = "forcing"
    tested = ("mu_l",)

    def parameters(self, rig):
        return [_p("mu_l", 0.0, "m/s^2", "Coulomb friction of the lateral hinges per unit mass", bounds=(0.0, np.inf))]

    def start_points(self, rig, series, base_values):
        """A friction of 1e-4 m/s^2: the null value 0 lies on the bound, where a step that wants
        less is clipped."""
        return [({"mu_l": 1e-4}, rig, series)]
