"""MAVLink decoder (bytes in, samples out, pymavlink's parser) and the stream request. No port here.

Messages used (MAVLink common dialect, v1 or v2 frames):

    HIGHRES_IMU (105)  time_usec [us]; xgyro.. [rad/s]; xacc.. [m/s^2]            preferred
    SCALED_IMU  (26)   time_boot_ms [ms, uint32]; xgyro.. [mrad/s]; xacc.. [mG]    fallback

    p, q, r    = xgyro, ygyro, zgyro          (SCALED_IMU: * 1e-3)
    ax, ay, az = xacc,  yacc,  zacc           (SCALED_IMU: * 9.80665e-3)

SCALED_IMU is decoded only until the first HIGHRES_IMU arrives; from then on it is ignored, so one
autopilot streaming both does not give two interleaved series. The packet seq (0..255) is counted per
sender (system, component) over every packet it sends, so `lost` counts MAVLink packets of any type
missing from that sender's sequence, a repeated seq is a duplicate packet, and a packet counted lost
that comes after a later one is late: an IMU sample in it is dropped (out_of_order). Both messages'
times go through one drivers.counters.DeviceClock [us]: a step back, a reset or a long step forward
starts a new segment; time_usec = 0 after a non-zero time means "no time" and the sample is dropped.
"""
from __future__ import annotations

from pymavlink.dialects.v20 import common as mavcommon

from drivers.counters import DUPLICATE, JUMP, LATE, DeviceClock, SeqGaps
from drivers.sample import DecoderStats, ImuSample

G_PER_MG = 9.80665e-3     # [m/s^2 per mG]
RAD_PER_MRAD = 1e-3
SEQ_MODULUS = 256
BOOT_MS_MODULUS = (1 << 32) * 1000   # SCALED_IMU's time_boot_ms wraps at 2^32 ms [us]


def request_interval_message(rate_hz: float, message: str = "HIGHRES_IMU", *,
                             target_system: int = 1, target_component: int = 1,
                             source_system: int = 255,
                             source_component: int = mavcommon.MAV_COMP_ID_MISSIONPLANNER) -> bytes:
    """A COMMAND_LONG frame asking the autopilot to stream message at rate_hz [Hz].

    MAV_CMD_SET_MESSAGE_INTERVAL: param1 = message id, param2 = interval 1e6 / rate_hz [us]. The
    station sends it when it opens the port; target defaults to the usual autopilot ids (1, 1).
    """
    if not rate_hz > 0:
        raise ValueError(f"request_interval_message: rate_hz must be > 0 Hz, found {rate_hz}")
    msg_id = getattr(mavcommon, f"MAVLINK_MSG_ID_{message.upper()}", None)
    if msg_id is None:
        raise ValueError(f"request_interval_message: unknown MAVLink message {message!r}")
    mav = mavcommon.MAVLink(None, srcSystem=source_system, srcComponent=source_component)
    cmd = mav.command_long_encode(target_system, target_component,
                                  mavcommon.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                  float(msg_id), 1e6 / rate_hz, 0, 0, 0, 0, 0)
    return bytes(cmd.pack(mav))


class MavlinkDecoder:
    """Turns a MAVLink byte stream into `ImuSample`s from HIGHRES_IMU (or SCALED_IMU); never raises.

    filter_delay : group delay of the IMU's anti-aliasing filters, removed from t_acq [s]
    imu_id : which HIGHRES_IMU instance (its `id` field) to take
    """

    def __init__(self, filter_delay: float = 0.05, imu_id: int = 0) -> None:
        self.filter_delay = float(filter_delay)
        self.imu_id = imu_id
        self.stats = DecoderStats()
        self.highres_seen = False
        self._mav = self._parser()
        self._seq: dict[tuple[int, int], SeqGaps] = {}
        self._clock = DeviceClock(1e6)      # [us]; time_usec is uint64 and does not wrap
        self._lost_since = 0                # packets lost since the last IMU sample

    @staticmethod
    def _parser() -> mavcommon.MAVLink:
        mav = mavcommon.MAVLink(None)
        mav.robust_parsing = True   # bad bytes come back as MAVLink_bad_data instead of raising
        return mav

    def feed(self, data: bytes) -> list[ImuSample]:
        """Samples completed by the bytes data, in order of arrival."""
        data = bytes(data)
        self.stats.bytes += len(data)
        out = []
        while True:
            try:
                msg = self._mav.parse_char(data)
            except Exception:  # noqa: BLE001 - pymavlink can still raise on odd input; never pass it on
                self.stats.malformed += 1
                self._mav = self._parser()   # drop its buffer: resynchronise on what comes next
                return out
            if msg is None:
                return out
            data = b""               # the rest of the buffer is parsed one message per call
            sample = self._sample(msg)
            if sample is not None:
                out.append(sample)

    def _sample(self, msg) -> ImuSample | None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            if "CRC" in str(getattr(msg, "reason", "")):
                self.stats.bad_checksum += 1
            else:
                self.stats.malformed += 1
            return None
        if kind.startswith("UNKNOWN_"):
            return None             # not in the common dialect; its header is not decoded
        sender = (msg.get_srcSystem(), msg.get_srcComponent())
        order, lost = self._seq.setdefault(sender, SeqGaps(SEQ_MODULUS)).step(msg.get_seq())
        if order == DUPLICATE:
            self.stats.duplicates += 1
            return None
        self.stats.lost += lost
        self._lost_since += max(lost, 0)
        if kind == "HIGHRES_IMU" and msg.id == self.imu_id:
            self.highres_seen = True
            raw, modulus = msg.time_usec, None
            values = (msg.xgyro, msg.ygyro, msg.zgyro, msg.xacc, msg.yacc, msg.zacc)
        elif kind == "SCALED_IMU" and not self.highres_seen:
            raw, modulus = msg.time_boot_ms * 1000, BOOT_MS_MODULUS
            values = (msg.xgyro * RAD_PER_MRAD, msg.ygyro * RAD_PER_MRAD, msg.zgyro * RAD_PER_MRAD,
                      msg.xacc * G_PER_MG, msg.yacc * G_PER_MG, msg.zacc * G_PER_MG)
        else:
            return None
        if order == LATE or (raw == 0 and self._clock.started):
            self.stats.out_of_order += 1     # after a later sample, or no time stamp (0)
            return None
        self._clock.modulus = modulus
        stamp = self._clock.place(raw, lost=self._lost_since)
        if stamp.kind == LATE:
            self.stats.out_of_order += 1
            return None
        self._lost_since = 0
        self.stats.time_jumps += stamp.kind == JUMP
        self.stats.lines_ok += 1
        return ImuSample.acquired(msg.get_seq(), stamp.t_acq, values, self.filter_delay)
