"""`clock-rate`: the sample clock runs fast or slow.

A device clock fast by the fraction kappa stamps a time (1 + kappa) t for t elapsed: every
frequency in the data looks (1 + kappa) times too low. The model reads the sample stamped t at
t0 + (t - t0) / (1 + kappa_clock), t0 the first sample's time (where the initial state is).
"""
from __future__ import annotations

from ..extended import Extension, _p, register


@register
class ClockRate(Extension):
    name = "clock-rate"
    description = "a sample clock running fast or slow"
    kind = "timing"
    tested = ("kappa_clock",)

    def parameters(self, rig):
        return [_p("kappa_clock", 0.0, "-", "the device clock's rate error: stamped = (1 + kappa) true",
                   bounds=(-0.09, 0.09))]

    def model_times(self, v, tg, ta, t0):
        k = v["kappa_clock"][:, None]
        return t0 + (tg - t0) / (1 + k), t0 + (ta - t0) / (1 + k)
