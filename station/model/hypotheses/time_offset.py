"""`time-offset`: the accelerometers' filter delay is not the gyros' (and not the rig file's).

The drivers remove the rig file's filter delay from every timestamp. If the accelerometers' delay
exceeds it by dt_acc, their samples show the motion dt_acc earlier than stamped: the model reads
them at t - dt_acc. A delay error common to every channel cannot be seen in the data (it shifts
the whole swing in time, which the initial state absorbs exactly): docs/diagnosis.md.
"""
from __future__ import annotations

from ..extended import Extension, _p, register


@register
class TimeOffset(Extension):
    name = "time-offset"
    description = "a filter delay of the accelerometers other than the gyros'"
    kind = "timing"
    tested = ("dt_acc",)

    def parameters(self, rig):
        return [_p("dt_acc", 0.0, "s", "accelerometers' filter delay minus the gyros'", bounds=(-0.045, 0.045))]

    def model_times(self, v, tg, ta, t0):
        return tg, ta - v["dt_acc"][:, None]
