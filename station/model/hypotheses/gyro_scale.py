"""`gyro-scale`: rate gyros whose scale is off, per channel: p_measured = (1 + k_p) p + bias_p.

A scale error of a few percent is a calibration fault; a factor of 57.3 (k = 56.3) is rates logged
in deg/s but declared rad/s, and 1/57.3 the reverse: the diagnosis names those as unit errors.
"""
from __future__ import annotations

from ..extended import Extension, _p, register, scale_channels

CHANNELS = ("p", "q", "r")


@register
class GyroScale(Extension):
    name = "gyro-scale"
    description = "rate-gyro scale factors, per channel"
    kind = "output"
    tested = tuple(f"k_{c}" for c in CHANNELS)

    def parameters(self, rig):
        return [_p(f"k_{c}", 0.0, "-", f"rate-gyro scale error of {c}: measured = (1 + k) true") for c in CHANNELS]

    def scale_outputs(self, v, y, bias):
        return scale_channels(v, y, bias, CHANNELS, 0)
