"""What every driver hands inwards: one IMU sample, and the counts a decoder keeps while decoding.

The anti-aliasing filter delays every channel by the same group delay tau [s]; the device stamps the
time it acquired a sample, so the physical signal occurred tau earlier:

    t = t_acq - tau

That subtraction is done here, in `ImuSample.acquired`, once for every driver; nothing downstream
removes it again.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

CHANNELS: tuple[str, ...] = ("p", "q", "r", "ax", "ay", "az")
"""The order of ImuSample.values: body rates [rad/s], then specific forces [m/s^2], in F_M."""


@dataclass(frozen=True)
class ImuSample:
    """One IMU sample as decoded from a device.

    seq : the device's packet counter, as sent (wrapping); None if the protocol has none
    t_acq : acquisition time as the device stamped it, on the station's time axis [s]: unwrapped,
        increasing, continued after a jump of the device's clock (drivers.counters.DeviceClock)
    t : time at which the physical signal occurred, t_acq - filter_delay [s]
    values : (p, q, r [rad/s], ax, ay, az [m/s^2]) in F_M, order CHANNELS;
        NaN where the device did not send a channel
    """

    seq: int | None
    t_acq: float
    t: float
    values: tuple[float, float, float, float, float, float]

    @classmethod
    def acquired(cls, seq: int | None, t_acq: float, values: Sequence[float],
                 filter_delay: float) -> "ImuSample":
        """The sample acquired at t_acq [s], its time corrected for the filter delay [s]."""
        return cls(seq, t_acq, t_acq - filter_delay, tuple(float(v) for v in values))


@dataclass
class DecoderStats:
    """Running counts of what a decoder has seen since it was made.

    lines_ok : lines (or frames) decoded into samples
    bad_checksum : complete lines (frames) whose checksum (CRC) did not match
    malformed : partial lines, over-long lines, garbage between lines, unparsable fields
    lost : samples the device sent that never arrived, from gaps in its sequence counter
    duplicates : samples received twice, dropped
    out_of_order : samples dropped because their time does not follow the last one's: late (after
        a later one), stamped within the jitter before it, or stamped 0 (MAVLink: no time)
    time_jumps : discontinuities of the device's clock (stepped, reset): each starts a new segment
        of the time axis (drivers.counters)
    bytes : bytes fed in
    """

    lines_ok: int = 0
    bad_checksum: int = 0
    malformed: int = 0
    lost: int = 0
    duplicates: int = 0
    out_of_order: int = 0
    time_jumps: int = 0
    bytes: int = 0
