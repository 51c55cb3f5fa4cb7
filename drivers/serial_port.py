"""The transport: opens the port and runs a thread feeding its bytes to a decoder.

Decoders (`LineDecoder`, `MavlinkDecoder`) know nothing of ports; this module knows nothing of
protocols (pyserial's `threaded.ReaderThread` / `Packetizer` split).
"""
from __future__ import annotations

import os
import queue
import threading
import time
from collections.abc import Callable

import serial

import drivers  # noqa: F401 - registers sim:// with pyserial
from drivers.sample import ImuSample


class PortError(OSError):
    """A port could not be opened, or vanished; the message is one line ("cannot open X: reason")."""

READ_SIZE = 4096  # [bytes] most read in one call when more is waiting


def _reason(e: BaseException) -> str:
    """The cause of a port error in a few words ("No such file or directory")."""
    errno = getattr(e, "errno", None)
    return os.strerror(errno) if isinstance(errno, int) and errno > 0 else (str(e) or type(e).__name__)


def open_port(url_or_device: str, baud: int = 115200, timeout: float = 0.1) -> serial.Serial:
    """The open port for a device path (/dev/ttyUSB0, COM3) or pyserial URL (sim://beaver).

    baud : line speed [bit/s]
    timeout : longest a read waits for data [s]
    Raises PortError "cannot open <port>: <reason>; ports found: ..." (a device path: the ports
    serial.tools.list_ports lists, so a wrong name shows the right one).
    """
    try:
        return serial.serial_for_url(url_or_device, baudrate=baud, timeout=timeout)
    except (serial.SerialException, OSError, ValueError) as e:
        ports = "" if "://" in url_or_device else f"; {ports_text()}"
        raise PortError(f"cannot open {url_or_device}: {_reason(e)}{ports}") from e


def available_ports() -> list[str]:
    """The serial ports the system lists (serial.tools.list_ports: device and description), sorted."""
    try:
        from serial.tools import list_ports
        found = list_ports.comports()
    except Exception:  # noqa: BLE001 - a listing that fails must not hide the open error it explains
        return []
    out = []
    for p in sorted(found, key=lambda p: p.device):
        desc = p.description if p.description and p.description not in ("n/a", p.device) else ""
        out.append(f"{p.device} ({desc})" if desc else p.device)
    return out


def ports_text() -> str:
    """One line: "ports found: /dev/ttyUSB0 (CP2102 ...), ..." or "no serial ports found", then the sim:// hint."""
    ports = available_ports()
    found = f"ports found: {', '.join(ports)}" if ports else "no serial ports found"
    return f"{found}; sim://beaver is a simulated device"


def make_decoder(kind: str, filter_delay: float):
    """A fresh decoder for kind 'line' (station line protocol) or 'mavlink'; filter_delay [s]."""
    if kind == "line":
        from drivers.lineproto import LineDecoder
        return LineDecoder(filter_delay)
    if kind == "mavlink":
        from drivers.mavlink import MavlinkDecoder
        return MavlinkDecoder(filter_delay)
    raise ValueError(f"make_decoder: kind must be 'line' or 'mavlink', found {kind!r}")


class Reader(threading.Thread):
    """A thread that reads a port, feeds a decoder and hands on every sample.

    port : an open port (`open_port`); the Reader does not close it
    decoder : anything with feed(bytes) -> list[ImuSample]
    samples : queue the samples are put on (a new queue.Queue if no callback is given)
    on_sample : called with each sample, in this thread
    on_batch : called once per read that decoded samples, with the time the read returned
        (time.monotonic() [s]) and the list of its samples, in this thread
    send_first : bytes written to the port before reading (MAVLink's stream request)

    When the port fails (unplugged), `error` is set to PortError "port <port> vanished: <reason>"
    and the thread ends; `stop()` ends it cleanly and waits for it.
    """

    def __init__(self, port: serial.SerialBase, decoder, *,
                 samples: queue.Queue | None = None,
                 on_sample: Callable[[ImuSample], None] | None = None,
                 on_batch: Callable[[float, list[ImuSample]], None] | None = None,
                 send_first: bytes = b"") -> None:
        super().__init__(name=f"Reader({port.port})", daemon=True)
        self.port = port
        self.decoder = decoder
        callback = on_sample is not None or on_batch is not None
        self.samples = samples if samples is not None or callback else queue.Queue()
        self.on_sample = on_sample
        self.on_batch = on_batch
        self.send_first = send_first
        self.error: BaseException | None = None
        self._stopping = threading.Event()

    def run(self) -> None:
        if self.send_first and self._port_call(self.port.write, self.send_first) is None:
            return
        while not self._stopping.is_set():
            data = self._port_call(lambda: self.port.read(min(max(self.port.in_waiting, 1), READ_SIZE)))
            if data is None:
                return
            arrived = time.monotonic()
            try:
                batch = self.decoder.feed(data)
                if batch and self.on_batch is not None:
                    self.on_batch(arrived, batch)
                for sample in batch:
                    if self.samples is not None:
                        self.samples.put(sample)
                    if self.on_sample is not None:
                        self.on_sample(sample)
            except BaseException as e:  # noqa: BLE001 - a failing callback must not end silently
                self.error = e
                return

    def _port_call(self, call, *args):
        """call(*args)'s result, or None (with `error` set unless stopping) if the port failed."""
        try:
            return call(*args)
        except (serial.SerialException, OSError, TypeError, AttributeError) as e:
            # pyserial raises TypeError/AttributeError when the port is closed under a blocked read
            if not self._stopping.is_set():
                self.error = PortError(f"port {self.port.port} vanished: {_reason(e)}")
                self.error.__cause__ = e
            return None

    def stop(self, timeout: float | None = 5.0) -> None:
        """End the thread and wait for it (at most timeout [s])."""
        self._stopping.set()
        cancel = getattr(self.port, "cancel_read", None)
        if cancel is not None and self.port.is_open:
            try:
                cancel()
            except (serial.SerialException, OSError):
                pass
        if self.is_alive():
            self.join(timeout)

    def __enter__(self) -> "Reader":
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
