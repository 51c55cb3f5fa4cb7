"""`accel-scale`: accelerometers whose scale is off, per channel: ax_measured = (1 + k_ax) ax + bias_ax.

A factor of 1/9.81 (k = -0.898) is specific forces logged in g but declared m/s^2: the diagnosis
names it as a unit error.
"""
from __future__ import annotations

from ..extended import Extension, _p, register, scale_channels

CHANNELS = ("ax", "ay", "az")


@register
class AccelScale(Extension):
    name = "accel-scale"
    description = "accelerometer scale factors, per channel"
    kind = "output"
    tested = tuple(f"k_{c}" for c in CHANNELS)

    def parameters(self, rig):
        return [_p(f"k_{c}", 0.0, "-", f"accelerometer scale error of {c}: measured = (1 + k) true") for c in CHANNELS]

    def scale_outputs(self, v, y, bias):
        return scale_channels(v, y, bias, CHANNELS, 3)
