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

    def start_points(self, rig, series, base_values):
        """kappa from the base fit's lateral-sway length: a fast clock lowers every frequency, so the
        lateral sway looks like a pendulum (1 + kappa)^2 times longer than the arms; the other start
        values from the samples on the corrected time axis."""
        R_l = float(base_values.get("R_l", rig.pendulum_length))
        k = (R_l / rig.pendulum_length) ** 0.5 - 1.0
        if not 1e-4 < abs(k) < 0.09:
            return []
        from ...series import ImuSeries
        t0 = series.t[0]
        fixed = ImuSeries(t0 + (series.t - t0) / (1 + k), series.y, series.t_acq, dict(series.meta))
        return [({"kappa_clock": k}, rig, fixed)]

    def model_times(self, v, tg, ta, t0):
        k = v["kappa_clock"][:, None]
        return t0 + (tg - t0) / (1 + k), t0 + (ta - t0) / (1 + k)
