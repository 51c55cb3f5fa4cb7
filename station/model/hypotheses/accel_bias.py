"""`accel-bias`: accelerometer biases, which the paper's default excludes.

The paper excludes them: they correlate with gravity's share of the specific forces and spoil
theta_M and phi_M. A bias well above the resolution shows in the residuals all the same (and, the
study of docs/estimation.md shows, a lateral bias moves Iyz_B through the roll misalignment it is
mistaken for); this extension frees bias_ax, bias_ay, bias_az.
"""
from __future__ import annotations

from ..extended import Extension, _p, register


@register
class AccelBias(Extension):
    name = "accel-bias"
    description = "accelerometer biases"
    kind = "status"
    tested = ("bias_ax", "bias_ay", "bias_az")

    def parameters(self, rig):
        return [_p(f"bias_{c}", 0.0, "m/s^2", f"accelerometer bias, {c}") for c in ("ax", "ay", "az")]
