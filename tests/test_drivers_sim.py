"""sim://: a simulated IMU behind pyserial, played from a (here fake) simulated swing."""
from __future__ import annotations


import numpy as np
import pytest
import serial

import drivers  # noqa: F401 - registers sim://
import drivers.sim as sim
from drivers.lineproto import LineDecoder
from drivers.serial_port import PortError, Reader, make_decoder, open_port
from station.live.pipeline import samples_to_series as to_series
from station.rig import Rig
from station.series import ImuSeries

FILTER_DELAY = 0.05


class FakeSwing:
    """A stand-in for station.simulate.simulate_preset: a 20 Hz swing, and a record of its calls."""

    def __init__(self, filter_delay: float = FILTER_DELAY, rate: float = 20.0) -> None:
        self.filter_delay, self.rate = filter_delay, rate
        self.calls: list[tuple] = []

    def __call__(self, name: str, seconds: float, seed: int):
        self.calls.append((name, seconds, seed))
        t = np.arange(int(round(seconds * self.rate)) + 1) / self.rate
        w = 2 * np.pi * 0.4
        y = np.column_stack([0.1 * np.sin(w * t), 0.05 * np.cos(w * t), 0.01 * np.sin(2 * w * t),
                             0.3 * np.cos(w * t), np.full_like(t, np.nan), -9.81 + 0.02 * np.sin(w * t)])
        rig = Rig(pendulum_length=3.0, half_separation=0.6, mass=800.0, imu_position=(0.0, 0.0, 0.4),
                  filter_delay=self.filter_delay)
        return rig, ImuSeries(t, y)


class FakeClock:
    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


@pytest.fixture
def swing(monkeypatch) -> FakeSwing:
    fake = FakeSwing()
    monkeypatch.setattr(sim, "SWING_SOURCE", fake)
    return fake


@pytest.fixture
def clock(monkeypatch) -> FakeClock:
    fake = FakeClock()
    monkeypatch.setattr(sim.Serial, "clock", staticmethod(fake))
    return fake


def read_all(port) -> bytes:
    """Everything the device sends (speed=max): reads until one comes back short."""
    data = b""
    while chunk := port.read(65536):
        data += chunk
        if len(chunk) < 65536:
            break
    return data


def test_serial_for_url_knows_sim_after_import_drivers(swing):
    assert "drivers" in serial.protocol_handler_packages
    with serial.serial_for_url("sim://beaver?speed=20&seed=3", timeout=0) as port:
        assert isinstance(port, sim.Serial) and port.is_open
    assert swing.calls == [("beaver", 60.0, 3)]


def test_at_max_speed_the_bytes_decode_to_the_swing_with_the_delay_removed(swing):
    with serial.serial_for_url("sim://beaver?speed=max&seconds=10&seed=1", timeout=0.01) as port:
        data = read_all(port)
    decoder = LineDecoder(FILTER_DELAY)
    series = to_series(decoder.feed(data))
    _, truth = swing("beaver", 10.0, 1)
    assert len(series) == len(truth) == 201
    np.testing.assert_allclose(series.t, truth.t, rtol=0, atol=0.5e-6)       # t_us rounding
    np.testing.assert_allclose(series.t_acq, truth.t + FILTER_DELAY, rtol=0, atol=0.5e-6)
    np.testing.assert_allclose(series.y, truth.y, rtol=1e-6, atol=1e-12)     # 7 printed digits
    assert np.isnan(series.y[:, 4]).all()
    assert (decoder.stats.lost, decoder.stats.malformed, decoder.stats.bad_checksum) == (0, 0, 0)


def test_lines_are_stamped_with_acquisition_time_and_seq_from_zero(swing):
    swing.filter_delay = 0.2
    with serial.serial_for_url("sim://beaver?speed=max&seconds=1", timeout=0) as port:
        first = port.readline()
    assert first.startswith(b"$IMU,0,200000,")


def test_the_rate_option_resamples_the_swing(swing):
    with serial.serial_for_url("sim://beaver?speed=max&seconds=2&rate=10", timeout=0.01) as port:
        out = LineDecoder(FILTER_DELAY).feed(read_all(port))
    assert [s.seq for s in out] == list(range(21))
    np.testing.assert_allclose([s.t for s in out], np.arange(21) / 10, atol=0.5e-6)


@pytest.mark.parametrize("seed", [3, 4])
def test_injected_faults_are_what_the_decoder_counts(swing, seed):
    url = f"sim://beaver?speed=max&seconds=30&seed={seed}&bad_checksum=0.05&drop=0.05&garbage=0.1"
    with serial.serial_for_url(url, timeout=0.01) as port:
        data = read_all(port)
        faults = port.injected
    decoder = LineDecoder(FILTER_DELAY)
    out = decoder.feed(data)
    assert faults.dropped and faults.bad_checksum and faults.garbage       # the seed did inject some
    good = [s.seq for s in out]
    missing = set(faults.dropped) | set(faults.bad_checksum)
    assert good == [k for k in range(601) if k not in missing]
    assert decoder.stats.bad_checksum == len(faults.bad_checksum)
    assert decoder.stats.malformed == faults.garbage
    assert decoder.stats.lost == sum(good[0] < k < good[-1] for k in missing)
    assert faults.lines == 601 - len(faults.dropped)


def test_the_same_seed_gives_the_same_bytes(swing):
    def play(seed):
        with serial.serial_for_url(f"sim://b?speed=max&seconds=5&seed={seed}&drop=0.1&garbage=0.1",
                                   timeout=0.01) as port:
            return read_all(port)
    assert play(5) == play(5) != play(6)


def test_disconnect_after_raises_and_the_reader_reports_a_device_error(swing):
    url = "sim://beaver?speed=max&seconds=10&disconnect_after=2"
    port = open_port(url, timeout=0.05)
    reader = Reader(port, make_decoder("line", FILTER_DELAY))
    with port, reader:
        reader.join(timeout=5)
        assert not reader.is_alive()
    assert isinstance(reader.error, PortError)
    assert str(reader.error).startswith(f"port {url} vanished: device disconnected")
    samples = [reader.samples.get_nowait() for _ in range(reader.samples.qsize())]
    assert [s.seq for s in samples] == list(range(40))                   # t < 2 s of device time
    with serial.serial_for_url(url, timeout=0.05) as port:
        read_all(port)
        with pytest.raises(serial.SerialException, match="device disconnected"):
            port.read(1)
        with pytest.raises(serial.SerialException):
            port.in_waiting


def test_nothing_is_produced_before_open_and_the_clock_starts_at_open(swing, clock):
    port = serial.serial_for_url("sim://beaver?seconds=10&speed=2", timeout=0, do_not_open=True)
    assert swing.calls == []
    with pytest.raises(serial.PortNotOpenError):
        port.in_waiting
    clock.now += 100.0                        # a long time passes before the station opens the port
    port.open()
    first = port.device.stream[:port.device.ends[0]]
    assert port.in_waiting == len(first)      # only the line of device time 0, nothing older
    clock.now += 1 / 32                       # speed 2: 0.0625 s of device time, lines 0 and 1
    assert port.in_waiting == port.device.ends[1]
    assert port.read(10_000).startswith(b"$IMU,0,")
    assert port.in_waiting == 0
    clock.now += 31 / 32                      # 2 s of device time in all: lines 2 .. 40
    assert port.in_waiting == port.device.ends[40] - port.device.ends[1]
    port.reset_input_buffer()
    assert port.in_waiting == 0 and port.read(100) == b""
    port.close()


def test_read_timeout_returns_what_came(swing):
    with serial.serial_for_url("sim://beaver?speed=max&seconds=1", timeout=0.02) as port:
        total = len(port.device.stream)
        assert len(port.read(10 * total)) == total        # the swing is over: short read at timeout
        assert port.read(10) == b""


def test_real_time_stream_arrives_whole_through_the_reader(swing):
    port = open_port("sim://beaver?speed=50&seconds=10&seed=2", timeout=0.05)
    with port, Reader(port, make_decoder("line", FILTER_DELAY)) as reader:
        got = [reader.samples.get(timeout=5) for _ in range(201)]
    assert [s.seq for s in got] == list(range(201))
    assert reader.error is None


def test_stop_unblocks_a_read_without_timeout(swing):
    port = open_port("sim://beaver?speed=max&seconds=1", timeout=None)
    reader = Reader(port, make_decoder("line", FILTER_DELAY))
    reader.start()
    assert [reader.samples.get(timeout=5).seq for _ in range(21)] == list(range(21))
    reader.stop()                             # the reader is blocked in read(): cancel_read wakes it
    assert not reader.is_alive() and reader.error is None
    port.close()


def test_writes_are_accepted_and_recorded(swing):
    with serial.serial_for_url("sim://beaver?speed=max&seconds=1", timeout=0) as port:
        assert port.write(b"hello") == 5
        assert bytes(port.written) == b"hello"


@pytest.mark.parametrize("query, message", [
    ("speed=fast", "option speed out of range or not a number, found 'fast'"),
    ("drop=1.5", "option drop out of range"),
    ("seconds=0", "option seconds out of range"),
    ("colour=red", "unknown option 'colour'"),
])
def test_bad_options_say_which(swing, query, message):
    with pytest.raises(PortError, match=f"^cannot open sim://beaver\\?{query}: {message}"):
        open_port(f"sim://beaver?{query}")


def test_without_a_swing_source_the_port_cannot_open(monkeypatch):
    monkeypatch.setattr(sim, "SWING_SOURCE", None)
    with pytest.raises(serial.SerialException, match="no swing source registered"):
        serial.serial_for_url("sim://beaver")


def test_a_failing_swing_source_is_a_port_that_cannot_open(monkeypatch):
    def unknown(name, seconds, seed):
        raise KeyError(name)
    monkeypatch.setattr(sim, "SWING_SOURCE", unknown)
    with pytest.raises(PortError, match="^cannot open sim://cessna: cannot simulate preset 'cessna'"):
        open_port("sim://cessna")
