"""Station line protocol v1: the decoder recovers every intact line and counts everything else."""
from __future__ import annotations

import bisect
import math
import queue

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.lineproto import MAX_LINE, LineDecoder, checksum, encode_line
from drivers.ptydevice import PtyDevice
from drivers.serial_port import PortError, Reader, make_decoder, open_port

PROPERTY = settings(derandomize=True, max_examples=300, deadline=None, database=None)


def make_lines(n: int, seq0: int = 0, t_us0: int = 1_000_000, dt_us: int = 50_000,
               seed: int = 0) -> list[bytes]:
    rng = np.random.default_rng(seed)
    values = rng.normal(0.0, [0.1, 0.1, 0.1, 0.5, 0.5, 0.5], size=(n, 6)) + [0, 0, 0, 0, 0, -9.81]
    return [encode_line(seq0 + k, t_us0 + k * dt_us, values[k]) for k in range(n)]


def decoded_alone(line: bytes):
    """The sample a fresh decoder reads from one line: what the line says, to its printed digits."""
    (sample,) = LineDecoder().feed(line)
    return sample


def key(sample) -> tuple:
    return sample.seq, tuple(repr(v) for v in sample.values)


def feed_split(decoder: LineDecoder, data: bytes, cuts) -> list:
    out, start = [], 0
    for cut in sorted(set(cuts)) + [len(data)]:
        out += decoder.feed(data[start:cut])
        start = cut
    return out


def with_checksum(body: bytes, cs: int | None = None) -> bytes:
    return b"$" + body + b"*%02X\r\n" % (checksum(body) if cs is None else cs)


def uart_reinterpret(data: bytes, tx_baud: float, rx_baud: float) -> bytes:
    """What a UART at rx_baud receives from data sent 8N1 at tx_baud (start-edge resync, no idle wait)."""
    bits = []
    for b in data:
        bits += [0] + [(b >> i) & 1 for i in range(8)] + [1]
    zeros = [i for i, bit in enumerate(bits) if bit == 0]

    def level(t: float) -> int:
        i = int(t * tx_baud)
        return bits[i] if i < len(bits) else 1

    out, t = bytearray(), 0.0
    while True:
        z = bisect.bisect_left(zeros, int(t * tx_baud))
        if z == len(zeros):
            return bytes(out)
        start = max(t, zeros[z] / tx_baud)
        out.append(sum(level(start + (k + 1.5) / rx_baud) << k for k in range(8)))
        t = start + 9.5 / rx_baud


# --- intact streams -------------------------------------------------------------------------------

def test_every_intact_line_is_decoded_whole_or_byte_by_byte():
    lines = make_lines(200)
    expected = [decoded_alone(line) for line in lines]
    whole = LineDecoder()
    assert whole.feed(b"".join(lines)) == expected
    single = LineDecoder()
    assert [s for b in b"".join(lines) for s in single.feed(bytes([b]))] == expected
    assert whole.stats.lines_ok == 200
    assert (whole.stats.bad_checksum, whole.stats.malformed, whole.stats.lost, whole.stats.duplicates) == (0, 0, 0, 0)
    assert whole.stats.bytes == sum(map(len, lines))


def test_fields_seq_and_time_and_filter_delay_removed():
    line = encode_line(1234, 4_000_012_345, [0.0123, -0.0045, 0.0002, 0.153, -0.021, -9.8063])
    assert line == b"$IMU,1234,4000012345,0.0123,-0.0045,0.0002,0.153,-0.021,-9.8063*7E\r\n"  # docs example
    (s,) = LineDecoder(filter_delay=0.2).feed(line)
    assert s.seq == 1234
    assert s.t_acq == 4000.012345
    assert s.t == s.t_acq - 0.2
    assert s.values == (0.0123, -0.0045, 0.0002, 0.153, -0.021, -9.8063)


def test_empty_fields_are_absent_channels_and_lowercase_checksum_accepted():
    body = b"IMU,7,350000,0.01,0.02,0.03,,,"
    line = b"$" + body + b"*%02x\r\n" % checksum(body)
    (s,) = LineDecoder().feed(line)
    assert s.values[:3] == (0.01, 0.02, 0.03)
    assert all(math.isnan(v) for v in s.values[3:])
    assert encode_line(7, 350000, [0.01, 0.02, 0.03, math.nan, math.nan, math.nan]) == line.upper()


def test_encode_line_refuses_what_the_protocol_cannot_carry():
    with pytest.raises(ValueError, match="expected 6 values"):
        encode_line(0, 0, [0.0] * 5)
    with pytest.raises(ValueError, match="finite or NaN"):
        encode_line(0, 0, [math.inf, 0, 0, 0, 0, 0])


# --- counters: lost, duplicates, wrapping ---------------------------------------------------------

def test_seq_gaps_count_lost_samples_exactly():
    lines = make_lines(50)
    missing = {3, 10, 11, 12, 30, 48}          # gaps of 2, 4, 2, 2: lost 1 + 3 + 1 + 1
    kept = [line for k, line in enumerate(lines) if k not in missing]
    d = LineDecoder()
    out = d.feed(b"".join(kept))
    assert [s.seq for s in out] == [k for k in range(50) if k not in missing]
    assert d.stats.lost == len(missing)
    assert d.stats.lines_ok == 50 - len(missing)


def test_duplicates_are_dropped_and_counted():
    a, b, c = make_lines(3)
    d = LineDecoder()
    out = d.feed(a + a + b + a + c + c)       # a repeated at once, a again later (same seq and t_us)
    assert [s.seq for s in out] == [0, 1, 2]
    assert d.stats.duplicates == 3
    assert d.stats.lost == 0


def test_t_us_wrap_at_2_32_and_seq_wrap_at_65536_unwrap_monotonically():
    lines = make_lines(40, seq0=65_520, t_us0=2**32 - 1_000_000, dt_us=50_000)
    d = LineDecoder()
    out = d.feed(b"".join(lines))
    assert [s.seq for s in out] == [(65_520 + k) % 65_536 for k in range(40)]
    t_acq = np.array([s.t_acq for s in out])
    np.testing.assert_allclose(np.diff(t_acq), 0.05, rtol=0, atol=1e-9)
    assert t_acq[-1] == pytest.approx((2**32 - 1_000_000 + 39 * 50_000) / 1e6, abs=1e-9)
    assert d.stats.lost == 0 and d.stats.duplicates == 0


def test_gap_across_seq_wrap_counts_lost_modulo_65536():
    lines = make_lines(10, seq0=65_530)
    d = LineDecoder()
    d.feed(lines[0] + lines[9])               # 65530 -> 3: a gap of 9
    assert d.stats.lost == 8


# --- bad lines ------------------------------------------------------------------------------------

def test_bad_checksums_counted_and_skipped():
    lines = make_lines(20)
    bad = {2, 7, 15}
    sent = [line[:-4] + b"%02X\r\n" % (int(line[-4:-2], 16) ^ 0x5A) if k in bad else line
            for k, line in enumerate(lines)]
    d = LineDecoder()
    out = d.feed(b"".join(sent))
    assert [s.seq for s in out] == [k for k in range(20) if k not in bad]
    assert d.stats.bad_checksum == 3
    assert d.stats.lost == 3                  # their seqs never arrived
    assert d.stats.malformed == 0


def test_partial_overlong_and_non_ascii_lines_are_malformed():
    a, b, c, e = make_lines(4)
    overlong = with_checksum(b"IMU,9,9," + b"1" * MAX_LINE)
    non_ascii = with_checksum(b"IMU,9,9,\xe9,,,,,")
    d = LineDecoder()
    out = d.feed(a + b[:30] + c + overlong + non_ascii + e)
    assert [s.seq for s in out] == [0, 2, 3]
    assert d.stats.malformed == 3             # b cut short by c's '$', the over-long, the non-ASCII
    assert d.stats.bad_checksum == 0


@pytest.mark.parametrize("body", [
    b"IMX,1,2,0,0,0,0,0,0",                   # wrong type
    b"IMU,1,2,0,0,0,0,0",                     # 8 fields
    b"IMU,1,2,0,0,0,0,0,0,0",                 # 10 fields
    b"IMU,65536,2,0,0,0,0,0,0",               # seq out of range
    b"IMU,1,4294967296,0,0,0,0,0,0",          # t_us out of range
    b"IMU,-1,2,0,0,0,0,0,0",
    b"IMU,1,2,nan,0,0,0,0,0",
    b"IMU,1,2,inf,0,0,0,0,0",
    b"IMU,1,2,1e999,0,0,0,0,0",               # overflows to inf
    b"IMU,1,2,1_0,0,0,0,0,0",                 # Python's float() would take it, the protocol does not
    b"IMU,1,2, 1,0,0,0,0,0",
    b"IMU,1,2,0x1,0,0,0,0,0",
    b"IMU,,2,0,0,0,0,0,0",
])
def test_malformed_fields_with_a_good_checksum_are_malformed(body):
    d = LineDecoder()
    assert d.feed(with_checksum(body)) == []
    assert d.stats.malformed == 1 and d.stats.bad_checksum == 0


def test_malformed_checksum_field_and_bytes_between_lines():
    a, b, c = make_lines(3)
    d = LineDecoder()
    out = d.feed(a[:-4] + b"G0\r\n" + b"\r\n  noise \xff" + b + b"\r\n" + c)
    assert [s.seq for s in out] == [1, 2]
    assert d.stats.malformed == 2             # the non-hex checksum and the one run of noise; blank is fine


# --- wrong baud rate ------------------------------------------------------------------------------

def test_random_high_bytes_then_a_valid_stream():
    rng = np.random.default_rng(1)
    noise = rng.integers(0x80, 0x100, 20_000).astype(np.uint8).tobytes()
    lines = make_lines(10)
    d = LineDecoder()
    assert d.feed(noise) == []
    assert d.stats.malformed == 1             # one run of garbage
    assert [s.seq for s in d.feed(b"".join(lines))] == list(range(10))


@pytest.mark.parametrize("rx_baud", [9600, 57600, 230400, 921600])
def test_valid_stream_received_at_a_wrong_baud_rate_yields_nothing_then_resyncs(rx_baud):
    lines = make_lines(60)
    d = LineDecoder()
    garbled = uart_reinterpret(b"".join(lines[:50]), tx_baud=115200, rx_baud=rx_baud)
    assert garbled and garbled != b"".join(lines[:50])
    assert d.feed(garbled) == []
    assert d.stats.lines_ok == 0
    assert d.stats.malformed + d.stats.bad_checksum > 0
    assert [s.seq for s in d.feed(b"\r\n" + b"".join(lines[50:]))] == list(range(50, 60))


def test_uart_model_at_the_right_baud_is_transparent():
    data = b"".join(make_lines(3))
    assert uart_reinterpret(data, 115200, 115200) == data


@pytest.mark.parametrize("shift", [1, 3, 5, 7])
def test_bit_shifted_stream_yields_nothing(shift):
    data = b"".join(make_lines(40))
    shifted = ((int.from_bytes(data, "big") << shift) & ((1 << 8 * len(data)) - 1)).to_bytes(len(data), "big")
    d = LineDecoder()
    assert d.feed(shifted) == []
    assert d.stats.lines_ok == 0


# --- properties -----------------------------------------------------------------------------------

_PROTOCOL_BYTES = st.sampled_from(list(b"$IMU,*0123456789.-+eE\r\n AFaf\x00\xff"))


@PROPERTY
@given(data=st.one_of(st.binary(max_size=3000),
                      st.lists(_PROTOCOL_BYTES, max_size=3000).map(bytes)),
       cuts=st.lists(st.integers(0, 3000), max_size=20))
def test_any_bytes_never_raise(data, cuts):
    d = LineDecoder()
    out = feed_split(d, data, cuts)
    assert d.stats.bytes == len(data)
    assert d.stats.lines_ok == len(out)
    for s in out:
        assert len(s.values) == 6 and 0 <= s.seq < 65536


@st.composite
def valid_streams(draw) -> list[bytes]:
    n = draw(st.integers(1, 12))
    seq, t_us = draw(st.integers(0, 65535)), draw(st.integers(0, 2**32 - 1))
    value = st.one_of(st.floats(-1e4, 1e4, allow_nan=False), st.just(math.nan))
    lines = []
    for _ in range(n):
        lines.append(encode_line(seq, t_us, draw(st.lists(value, min_size=6, max_size=6))))
        seq += draw(st.integers(1, 3))
        t_us += draw(st.integers(1, 2_000_000))
    return lines


CORRUPTION = st.one_of(
    st.tuples(st.just("flip"), st.integers(0, 10**6), st.integers(1, 255)),
    st.tuples(st.just("insert"), st.integers(0, 10**6), st.binary(min_size=1, max_size=6)),
    st.tuples(st.just("insert"), st.integers(0, 10**6), st.sampled_from([b"$", b"\r\n", b"*", b","])),
    st.tuples(st.just("delete"), st.integers(0, 10**6), st.integers(1, 6)),
    st.tuples(st.just("truncate_end"), st.integers(0, 10**6), st.none()),
    st.tuples(st.just("truncate_start"), st.integers(0, 10**6), st.none()),
)


def corrupt(original: bytes, ops) -> list[tuple[int, int | None]]:
    """The corrupted stream as (byte, index in original or None if the byte is not original)."""
    s = [(b, i) for i, b in enumerate(original)]
    for op, where, arg in ops:
        pos = where % (len(s) + 1)
        if op == "flip" and pos < len(s):
            s[pos] = (s[pos][0] ^ arg, None)
        elif op == "insert":
            s[pos:pos] = [(b, None) for b in arg]
        elif op == "delete":
            del s[pos:pos + arg]
        elif op == "truncate_end":
            del s[pos:]
        elif op == "truncate_start":
            del s[:pos]
    return s


@PROPERTY
@given(lines=valid_streams(), ops=st.lists(CORRUPTION, max_size=8),
       cuts=st.lists(st.integers(0, 2000), max_size=12))
def test_corrupted_streams_never_raise_and_every_intact_line_is_decoded(lines, ops, cuts):
    original = b"".join(lines)
    corrupted = corrupt(original, ops)
    data = bytes(b for b, _ in corrupted)
    where = {origin: k for k, (_, origin) in enumerate(corrupted) if origin is not None}
    intact, start = [], 0
    for line in lines:
        span = range(start, start + len(line))
        k = where.get(span[0])
        # all its bytes, in order, untouched (a line's bytes can only reappear together if nothing was
        # inserted, flipped or deleted inside it); the stronger claim: whatever precedes it
        if k is not None and all(where.get(i) == k + j for j, i in enumerate(span)):
            intact.append(decoded_alone(line))
        start += len(line)

    d = LineDecoder()
    out = feed_split(d, data, cuts)
    got = {key(s) for s in out}
    got_seqs = {s.seq for s in out}
    for s in intact:
        # a corrupted line can pass an XOR checksum (two flips of one bit) and take an intact line's
        # seq, which then makes the intact one a duplicate; that is the only excuse
        assert key(s) in got or (d.stats.duplicates > 0 and s.seq in got_seqs), (s, data)
    assert d.stats.lines_ok == len(out)


# --- through a pseudo-terminal --------------------------------------------------------------------

def test_line_protocol_through_a_pty_with_the_reader():
    lines = make_lines(400, seq0=65_400, t_us0=2**32 - 5_000_000)
    expected = [s for s in LineDecoder(0.05).feed(b"".join(lines))]
    with PtyDevice() as device:
        port = open_port(device.port_name, timeout=0.05)
        reader = Reader(port, make_decoder("line", 0.05))
        with port, reader:
            # chunk boundaries that fall inside lines
            data = b"".join(lines)
            device.play(data[i:i + 37] for i in range(0, len(data), 37))
            got = [reader.samples.get(timeout=5) for _ in expected]
            assert got == expected
            assert reader.decoder.stats.lost == 0
            device.unplug()
            reader.join(timeout=5)
            assert not reader.is_alive()
            assert isinstance(reader.error, PortError)
            assert str(reader.error).startswith(f"port {device.port_name} vanished: ")


def test_reader_stop_joins_cleanly_while_no_data_comes():
    with PtyDevice() as device:
        port = open_port(device.port_name, timeout=None)   # a read blocks until cancelled
        reader = Reader(port, make_decoder("line", 0.05), samples=queue.Queue())
        reader.start()
        device.write(make_lines(1)[0])
        assert reader.samples.get(timeout=5).seq == 0
        reader.stop()
        assert not reader.is_alive() and reader.error is None
        port.close()


def test_open_port_says_which_port_and_why():
    # the reason, then the ports there are (whatever this machine has) and the simulated device
    with pytest.raises(PortError, match=r"^cannot open /dev/ttyNOSUCH0: No such file or directory; "
                                        r"(ports found: \S.*|no serial ports found); sim://beaver is a simulated device"):
        open_port("/dev/ttyNOSUCH0")


def test_make_decoder_kinds():
    assert isinstance(make_decoder("line", 0.1), LineDecoder)
    assert make_decoder("line", 0.1).filter_delay == 0.1
    with pytest.raises(ValueError, match="'line' or 'mavlink'"):
        make_decoder("nmea", 0.05)
