"""MAVLink: HIGHRES_IMU / SCALED_IMU decoded from frames pymavlink itself encodes, through a pty."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavcommon

from drivers.mavlink import MavlinkDecoder, request_interval_message
from drivers.ptydevice import PtyDevice
from drivers.serial_port import PortError, Reader, make_decoder, open_port

G = 9.80665


class Autopilot:
    """Encodes frames as one MAVLink sender (system, component) would, its seq counting up."""

    def __init__(self, system: int = 1, component: int = 1, mavlink1: bool = False) -> None:
        self.mav = mavcommon.MAVLink(None, srcSystem=system, srcComponent=component)
        self.mavlink1 = mavlink1

    def frame(self, msg) -> bytes:
        buf = bytes(msg.pack(self.mav, force_mavlink1=self.mavlink1))
        self.mav.seq = (self.mav.seq + 1) % 256
        return buf

    def highres(self, time_usec: int, gyro, acc, imu_id: int = 0) -> bytes:
        return self.frame(self.mav.highres_imu_encode(time_usec, *acc, *gyro, 0.2, 0.0, 0.4,
                                                      1013.0, 0.0, 100.0, 25.0, 0x3F, imu_id))

    def scaled(self, time_boot_ms: int, gyro_mrad, acc_mg) -> bytes:
        return self.frame(self.mav.scaled_imu_encode(time_boot_ms, *acc_mg, *gyro_mrad, 0, 0, 0))

    def heartbeat(self) -> bytes:
        return self.frame(self.mav.heartbeat_encode(mavcommon.MAV_TYPE_QUADROTOR,
                                                    mavcommon.MAV_AUTOPILOT_PX4, 0, 0, 0))


def swing(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    gyro = rng.normal(0, 0.2, (n, 3))
    acc = rng.normal(0, 0.5, (n, 3)) + [0, 0, -G]
    return gyro, acc


def f32(x) -> tuple[float, ...]:
    return tuple(float(v) for v in np.asarray(x, dtype=np.float32))


def test_highres_imu_through_a_pty_decoded_exactly_to_float32():
    ap = Autopilot()
    gyro, acc = swing(300)
    t_usec = 5_000_000_000 + 20_000 * np.arange(300)      # past 2^32 us: uint64 needs no unwrap
    frames = [ap.highres(int(t), g, a) for t, g, a in zip(t_usec, gyro, acc)]
    with PtyDevice() as device:
        port = open_port(device.port_name, timeout=0.05)
        reader = Reader(port, make_decoder("mavlink", 0.05))
        with port, reader:
            device.play(frames)
            got = [reader.samples.get(timeout=5) for _ in frames]
    for k, s in enumerate(got):
        assert s.values == f32(gyro[k]) + f32(acc[k])
        assert s.t_acq == t_usec[k] / 1e6
        assert s.t == s.t_acq - 0.05
        assert s.seq == k % 256
    assert reader.decoder.stats.lines_ok == 300 and reader.decoder.stats.lost == 0


def test_scaled_imu_is_scaled_to_rad_s_and_m_s2_and_its_ms_clock_unwrapped():
    ap = Autopilot(mavlink1=True)
    d = MavlinkDecoder(filter_delay=0.0)
    out = d.feed(ap.scaled(2**32 - 10, (100, -200, 300), (10, -20, -1000))
                 + ap.scaled(10, (1, 2, 3), (0, 0, -1001)))
    assert out[0].values == pytest.approx((0.1, -0.2, 0.3, 10 * G / 1000, -20 * G / 1000, -G), rel=1e-15)
    assert out[1].values[5] == pytest.approx(-1.001 * G, rel=1e-15)
    assert out[0].t_acq == (2**32 - 10) / 1e3
    assert out[1].t_acq == pytest.approx(out[0].t_acq + 0.020, abs=1e-9)


def test_scaled_imu_is_a_fallback_until_the_first_highres_imu():
    ap = Autopilot()
    d = MavlinkDecoder()
    before = d.feed(ap.scaled(1000, (1, 2, 3), (0, 0, -1000)) + ap.scaled(1020, (1, 2, 3), (0, 0, -1000)))
    assert len(before) == 2 and not d.highres_seen
    mixed = d.feed(ap.highres(1_040_000, (0.1, 0.2, 0.3), (0, 0, -G))
                   + ap.scaled(1060, (1, 2, 3), (0, 0, -1000))
                   + ap.highres(1_080_000, (0.1, 0.2, 0.3), (0, 0, -G)))
    assert [s.t_acq for s in mixed] == [1.04, 1.08]       # SCALED_IMU ignored from now on
    assert d.highres_seen
    assert d.stats.lost == 0                               # the ignored frame still counts in seq


def test_other_imu_instances_and_other_messages_are_not_samples():
    ap = Autopilot()
    d = MavlinkDecoder(imu_id=0)
    out = d.feed(ap.heartbeat() + ap.highres(1, (0, 0, 0), (0, 0, 0), imu_id=1)
                 + ap.highres(2, (0, 0, 0), (0, 0, 0), imu_id=0))
    assert [s.t_acq for s in out] == [2e-6]


def test_lost_counted_per_sender_and_duplicates_dropped():
    autopilot, camera = Autopilot(1, 1), Autopilot(1, 100)
    stream = b""
    for k in range(20):
        frame = autopilot.highres(1_000_000 + 10_000 * k, (0, 0, 0), (0, 0, -G))
        if k not in (5, 6, 13):                            # gaps of 3 and 2: 3 lost
            stream += frame
        if k == 9:
            stream += frame                                # sent twice
        stream += camera.heartbeat()                       # interleaved, its own seq
    for _ in range(300):                                   # the autopilot's seq wraps at 256 too
        stream += autopilot.heartbeat()
    stream += autopilot.highres(9_000_000, (0, 0, 0), (0, 0, -G))
    d = MavlinkDecoder()
    out = d.feed(stream)
    assert len(out) == 20 - 3 + 1
    assert d.stats.lost == 3
    assert d.stats.duplicates == 1


def test_garbage_and_bad_crc_are_counted_and_skipped():
    ap = Autopilot()
    frames = [ap.highres(1_000 * k, (0.1, 0, 0), (0, 0, -G)) for k in range(10)]
    bad = bytearray(frames[4])
    bad[-1] ^= 0xFF                                        # CRC byte
    rng = np.random.default_rng(7)
    noise = bytes(rng.integers(0, 0xFD, 50).astype(np.uint8))   # no start markers
    d = MavlinkDecoder()
    out = d.feed(noise + b"".join(frames[:4]) + bytes(bad) + b"".join(frames[5:]))
    assert [s.t_acq for s in out] == [1_000 * k / 1e6 for k in range(10) if k != 4]
    assert d.stats.bad_checksum == 1
    assert d.stats.malformed >= 1
    assert d.stats.lost == 1


@settings(derandomize=True, max_examples=200, deadline=None, database=None)
@given(data=st.binary(max_size=2000), cuts=st.lists(st.integers(0, 2000), max_size=10),
       insert_at=st.integers(0, 2000))
def test_any_bytes_never_raise_and_a_frame_after_them_is_found(data, cuts, insert_at):
    ap = Autopilot()
    d = MavlinkDecoder()
    start = 0
    for cut in sorted(set(cuts)) + [len(data)]:
        d.feed(data[start:cut])
        start = cut
    # after whatever came before, a clean run of frames is decoded (at most the first is lost)
    frames = b"".join(ap.highres(k + 1, (0, 0, 0), (0, 0, -G)) for k in range(300))
    out = d.feed(frames)
    assert len(out) >= 299 - 8                             # a bogus length can swallow a few frames
    assert d.stats.bytes == len(data) + len(frames)


@pytest.mark.parametrize("rate_hz, message, msg_id", [(20, "HIGHRES_IMU", 105), (50, "SCALED_IMU", 26)])
def test_message_interval_request_decodes_back_to_the_command(rate_hz, message, msg_id):
    (cmd,) = mavcommon.MAVLink(None).parse_buffer(request_interval_message(rate_hz, message))
    assert cmd.get_type() == "COMMAND_LONG"
    assert cmd.command == mavcommon.MAV_CMD_SET_MESSAGE_INTERVAL == 511
    assert cmd.param1 == msg_id
    assert cmd.param2 == 1e6 / rate_hz
    assert (cmd.target_system, cmd.target_component) == (1, 1)
    assert (cmd.get_srcSystem(), cmd.get_srcComponent()) == (255, mavcommon.MAV_COMP_ID_MISSIONPLANNER)


def test_message_interval_request_is_sent_when_the_reader_starts():
    request = request_interval_message(20)
    with PtyDevice() as device:
        port = open_port(device.port_name, timeout=0.05)
        with port, Reader(port, make_decoder("mavlink", 0.05), send_first=request):
            received = b""
            while len(received) < len(request):
                chunk = device.read(timeout=5)
                assert chunk, "the station sent nothing"
                received += chunk
    (cmd,) = mavcommon.MAVLink(None).parse_buffer(received)
    assert (cmd.command, cmd.param1, cmd.param2) == (511, 105, 50_000)


def test_message_interval_request_refuses_nonsense():
    with pytest.raises(ValueError, match="rate_hz must be > 0"):
        request_interval_message(0)
    with pytest.raises(ValueError, match="unknown MAVLink message 'NOPE'"):
        request_interval_message(10, "NOPE")
