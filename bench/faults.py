"""The fault matrix of issue 8: every fault case through the real `station` command, one row each.

    .venv/bin/python bench/faults.py [--trials 10] [--seed 0] [--hour 3600] [--only GROUP ...]

Groups (each a subprocess `python -m station.cli ...`, fed by a pty or sim:// device):
    signals   SIGTERM, SIGINT, SIGHUP (in turn) at a random moment (seeded) of a recording fed an
              endless 1 kHz swing at 10x real time through a pty: while recording, while a 30,000
              sample fit runs, while fits wait; the bench stops feeding at the signal
    storage   a file-size limit (RLIMIT_FSIZE in the child, SIGXFSZ left at its default) and, when
              this process may mount one, a 256 kB tmpfs (a real ENOSPC)
    clock     the device clock faults of item 1 (a line 1 ms early, 2 s back, two lines swapped, a
              device reset, +1 h, MAVLink time_usec = 0 for one frame) through a pty; SIGTERM once
              every line is in
    files     corrupt and odd inputs to fit / replay / list / import / record (truncated, a flipped
              bit, empty, not MCAP, two /imu channels, a directory, a FIFO, --out under a file)
    endless   one endless swing: --hour seconds of 1 kHz samples through a pty as fast as the
              recorder takes them, then SIGTERM (peak RSS against the session's length)
    list      `station list` on a ~110 MB recording, and the whole-file read it replaces
Printed per case: exit code, traceback (yes/no), samples sent / recorded (in the file) / fitted (in
fitted swings), seconds to exit (after the signal; else the whole run), peak RSS of the recorder and
of its fit process [MB] (VmHWM, polled), a note; then the machine, Python and date, as a Markdown
table for docs/reliability.md. Goals: no traceback anywhere; every sample that reached the recorder
in the file or counted with a reason; exit within 2 s of a signal; the recorder under 300 MB for an
hour at 1 kHz. Benchmarks print; they assert nothing.
"""
from __future__ import annotations

import argparse
import contextlib
import datetime
import json
import math
import os
import platform
import re
import resource
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import psutil

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import station.live  # noqa: E402,F401 - registers the simulator behind sim://
from drivers.lineproto import LineDecoder, encode_line  # noqa: E402
from drivers.ptydevice import PtyDevice  # noqa: E402
from drivers.sim import SimOptions, build_device  # noqa: E402
from station.errors import RecordingError  # noqa: E402
from station.io.listing import RecordingOverview, recording_overview  # noqa: E402
from station.io.presets import load_preset, simulate_preset  # noqa: E402
from station.io.recording import RecordingWriter, read_recording  # noqa: E402
from station.io.results import fits_path, read_fits  # noqa: E402
from station.live.pipeline import MAX_SWING_SAMPLES  # noqa: E402

RIG = str(load_preset("beaver").source)
POLL = 0.1  # [s] RSS and progress polling


# --------------------------------------------------------------------------- running a command


def _hwm_kb(pid: int) -> int:
    """VmHWM (peak resident set) of a live process [kB]; 0 if it is gone."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return 0


def _children(pid: int) -> list[int]:
    try:
        return [c.pid for c in psutil.Process(pid).children(recursive=True)]
    except psutil.Error:
        return []


@dataclass
class Run:
    """A `station` command in a subprocess, its output collected and its memory watched."""

    argv: list[str]
    preexec: object = None
    cwd: Path = ROOT
    proc: subprocess.Popen = field(init=False)
    out: list[str] = field(default_factory=list)
    err: list[str] = field(default_factory=list)
    peak_rec: int = 0    # [kB]
    peak_fit: int = 0    # [kB]
    t_start: float = 0.0
    t_signal: float | None = None
    t_end: float | None = None

    def __post_init__(self) -> None:
        self.t_start = time.monotonic()
        self.proc = subprocess.Popen([sys.executable, "-m", "station.cli", *self.argv], cwd=self.cwd,
                                     stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True, preexec_fn=self.preexec)
        for stream, sink in ((self.proc.stdout, self.out), (self.proc.stderr, self.err)):
            threading.Thread(target=lambda s=stream, k=sink: k.extend(s), daemon=True).start()
        threading.Thread(target=self._watch, daemon=True).start()

    def _watch(self) -> None:
        while self.proc.poll() is None:
            self.peak_rec = max(self.peak_rec, _hwm_kb(self.proc.pid))
            for c in _children(self.proc.pid):
                self.peak_fit = max(self.peak_fit, _hwm_kb(c))
            time.sleep(POLL)

    def send(self, sig: int) -> None:
        self.t_signal = time.monotonic()
        self.proc.send_signal(sig)

    def wait(self, timeout: float = 600.0) -> int:
        try:
            code = self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            code = self.proc.wait()
            self.err.append(f"(killed after {timeout:.0f} s)\n")
        self.t_end = time.monotonic()
        time.sleep(0.05)   # the reader threads take the last lines
        return code

    @property
    def seconds(self) -> float:
        return (self.t_end or time.monotonic()) - (self.t_signal or self.t_start)

    @property
    def text(self) -> str:
        return "".join(self.out) + "".join(self.err)

    def last_status_samples(self) -> int:
        """The sample count of the newest status line on stderr."""
        for line in reversed(list(self.err)):
            if line.startswith("samples "):
                return int(line.split()[1])
        return 0


@dataclass
class Row:
    case: str
    code: int | str = "-"
    traceback: str = "-"
    sent: int | str = "-"
    recorded: int | str = "-"
    fitted: int | str = "-"
    seconds: float | None = None
    rss_rec: float | None = None   # [MB]
    rss_fit: float | None = None   # [MB]
    note: str = ""

    @classmethod
    def of(cls, case: str, run: Run, code: int, **kw) -> "Row":
        return cls(case, code, "yes" if "Traceback" in run.text else "no", seconds=run.seconds,
                   rss_rec=run.peak_rec / 1024 or None, rss_fit=run.peak_fit / 1024 or None, **kw)

    def cells(self) -> list[str]:
        f = (lambda v, fmt: "-" if v is None else fmt.format(v))
        return [self.case, str(self.code), self.traceback, str(self.sent), str(self.recorded), str(self.fitted),
                f(self.seconds, "{:.2f}"), f(self.rss_rec, "{:.0f}"), f(self.rss_fit, "{:.0f}"), self.note]


def _recorded_and_fitted(out: Path, run: Run | None = None) -> tuple[int | str, int | str, dict]:
    """(samples in the file, samples in fitted swings, station.counts) of a recording; the fitted
    swings from the .fits.json, else from the result lines on stdout (a full disk takes the file)."""
    try:
        ov = recording_overview(out) or RecordingOverview.of(read_recording(out))
        n, counts = ov.samples, ov.counts
    except RecordingError as e:
        return f"unreadable ({e})", "-", {}
    fitted: int | str = "-"
    fp = fits_path(out)
    if fp.exists():
        fitted = sum(e["samples"] for e in read_fits(fp) if e["status"] == "fitted")
    elif run is not None:
        found = re.findall(r"^swing \d+: .*\(\w+, (\d+) samples\)  (?!discarded|fit failed)", "".join(run.out), re.M)
        fitted = sum(int(x) for x in found) if found else "-"
    return n, fitted, counts


def _last_error(run: Run) -> str:
    lines = [l.strip() for l in run.err if l.startswith("error:")]
    return lines[-1][:110] if lines else ""


# --------------------------------------------------------------------------- a device on a pty


def endless_lines(rate: float, start: int = 0):
    """Line-protocol lines of a swing that never decays (0.05 rad/s, period 3 s), at rate [Hz]."""
    k = start
    while True:
        t = k / rate
        w = 0.05 * math.sin(2 * math.pi * t / 3.0)
        yield encode_line(k, round((t + 0.05) * 1e6), (0.001 * w, w, 0.0, 0.1 * w, 0.0, -9.81))
        k += 1


class Feeder:
    """Writes lines to a pty device at `speed` times their `rate` (None: as fast as it takes them)."""

    def __init__(self, dev: PtyDevice, lines, rate: float, speed: float | None, limit: int | None = None):
        self.dev, self.lines, self.rate, self.speed, self.limit = dev, lines, rate, speed, limit
        self.sent = 0
        self.stop = threading.Event()
        self.done = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> "Feeder":
        self.thread.start()
        return self

    def _run(self) -> None:
        t0 = time.monotonic()
        it = iter(self.lines)
        try:
            while not self.stop.is_set() and (self.limit is None or self.sent < self.limit):
                if self.speed is None:
                    n = 256
                else:
                    due = int((time.monotonic() - t0) * self.rate * self.speed)
                    n = due - self.sent
                    if n <= 0:
                        self.stop.wait(0.005)
                        continue
                if self.limit is not None:
                    n = min(n, self.limit - self.sent)
                batch = [line for _, line in zip(range(n), it)]
                if not batch:
                    break
                self.dev.write(b"".join(batch))
                self.sent += len(batch)
        except OSError:
            pass
        self.done.set()


def _wait_for(path: Path, timeout: float = 30.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if path.exists():
            return True
        time.sleep(0.02)
    return False


# --------------------------------------------------------------------------- the groups


def signals(tmp: Path, trials: int, seed: int) -> list[Row]:
    rng = np.random.default_rng(seed)
    sigs = [(signal.SIGTERM, "SIGTERM"), (signal.SIGINT, "SIGINT"), (signal.SIGHUP, "SIGHUP")]
    rows = []
    beaver = [encode_line(s, t, y) for s, t, y in _swing_lines()]
    for i in range(trials):
        sig, name = sigs[i % len(sigs)]
        heavy = i % 2 == 0
        at = float(rng.uniform(1.0, 12.0 if heavy else 7.0))
        out = tmp / f"signal-{i}.mcap"
        with PtyDevice() as dev:
            run = Run(["record", "--port", dev.port_name, "--rig", RIG, "--out", str(out), "--rerun", "off"])
            _wait_for(out)
            if heavy:   # an endless 1 kHz swing at 10x: 30,000-sample swings, fits of ~40 s
                feed = Feeder(dev, endless_lines(1000.0), 1000.0, 10.0).start()
            else:       # the Beaver swing, 20 Hz at 4x
                feed = Feeder(dev, beaver, 20.0, 4.0, limit=len(beaver)).start()
            time.sleep(at)
            feed.stop.set()
            feed.thread.join()
            run.send(sig)
            code = run.wait(120)
        recorded, fitted, counts = _recorded_and_fitted(out, run)
        if heavy:
            busy = "1 kHz x10, " + ("fits running" if feed.sent > MAX_SWING_SAMPLES else "1st swing")
        else:
            busy = "20 Hz x4, " + ("swinging" if feed.sent < len(beaver) else "all sent")
        abandoned = "abandoned" in run.text
        rows.append(Row.of(f"{name} at {at:.1f} s ({busy})", run, code, sent=feed.sent, recorded=recorded,
                           fitted=fitted, note=("fit abandoned; " if abandoned else "")
                           + f"unread in the pty: {feed.sent - recorded if isinstance(recorded, int) else '-'}"))
    return rows


def storage(tmp: Path) -> list[Row]:
    rows = []
    url = "sim://beaver?speed=max&seed=9&seconds=60"
    opts = SimOptions.from_url(url)
    rig, series = simulate_preset(opts.preset, opts.seconds, opts.seed)
    sent = len(LineDecoder(rig.filter_delay).feed(build_device(opts, rig, series).stream))
    limit = 200_000

    def limited():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    out = tmp / "fsize.mcap"
    run = Run(["record", "--port", url, "--out", str(out), "--rerun", "off"], preexec=limited)
    code = run.wait(120)
    recorded, fitted, counts = _recorded_and_fitted(out, run)
    rows.append(Row.of(f"file-size limit {limit // 1000} kB", run, code, sent=sent, recorded=recorded,
                       fitted=fitted, note=f"unwritten {counts.get('unwritten', 0)}; " + _last_error(run)[7:60]))

    mnt = tmp / "small-fs"
    mnt.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mnt)],
                             capture_output=True).returncode == 0
    if not mounted:
        rows.append(Row("disk full (256 kB tmpfs)", note="skipped: this process may not mount a tmpfs"))
        return rows
    try:
        out = mnt / "full.mcap"
        run = Run(["record", "--port", "sim://beaver?speed=max&seed=9&seconds=300", "--out", str(out),
                   "--rerun", "off"])
        code = run.wait(180)
        opts = SimOptions.from_url("sim://beaver?speed=max&seed=9&seconds=300")
        rig, series = simulate_preset(opts.preset, opts.seconds, opts.seed)
        sent = len(LineDecoder(rig.filter_delay).feed(build_device(opts, rig, series).stream))
        recorded, fitted, counts = _recorded_and_fitted(out, run)
        rows.append(Row.of("disk full (256 kB tmpfs)", run, code, sent=sent, recorded=recorded, fitted=fitted,
                           note=f"unwritten {counts.get('unwritten', 0)}; " + _last_error(run)[7:60]))
    finally:
        subprocess.run(["umount", str(mnt)], capture_output=True)
    return rows


def _swing_lines(rate: float = 20.0):
    """(seq, t_us, values) of a simulated Beaver swing of 30 s at the line rate."""
    rig, series = simulate_preset("beaver", 30.0, 4)
    t0 = 1.0
    return [(k, round((t0 + k / rate) * 1e6), series.y[k]) for k in range(len(series))]


def _clock_faults():
    at = 300
    hour = 3_600_000_000

    def one_ms_back(c):
        c[at] = (c[at][0], c[at - 1][1] - 1000, c[at][2])
        return c

    def two_s_back(c):
        return c[:at] + [(s, t - 2_000_000, y) for s, t, y in c[at:]]

    def swapped(c):
        c[at], c[at + 1] = c[at + 1], c[at]
        return c

    def reset(c):
        return c[:at] + [(k, round((0.05 + k / 20.0) * 1e6), y) for k, (_, _, y) in enumerate(c[at:])]

    def hour_forward(c):
        return c[:at] + [(s, t + hour, y) for s, t, y in c[at:]]

    return {"1 ms back": one_ms_back, "2 s step back": two_s_back, "two lines swapped": swapped,
            "device reset": reset, "+1 h forward": hour_forward}


def _mavlink_zero_frame() -> tuple[list[bytes], int]:
    from pymavlink.dialects.v20 import common as mavcommon
    mav = mavcommon.MAVLink(None, srcSystem=1, srcComponent=1)
    rig, series = simulate_preset("beaver", 30.0, 4)
    frames = []
    for k in range(len(series)):
        t_us = 0 if k == 300 else round((1.0 + k / 20.0) * 1e6)
        p, q, r, ax, ay, az = (float(v) for v in series.y[k])
        frames.append(bytes(mav.highres_imu_encode(t_us, ax, ay, az, p, q, r, 0, 0, 0, 0, 0, 0, 0, 0).pack(mav)))
        mav.seq = (mav.seq + 1) % 256
    return frames, len(frames)


def _play_then_stop(case: str, chunks: list[bytes], n: int, out: Path, driver: str = "line") -> Row:
    with PtyDevice() as dev:
        run = Run(["record", "--port", dev.port_name, "--rig", RIG, "--driver", driver, "--out", str(out),
                   "--rerun", "off"])
        _wait_for(out)
        dev.play(chunks).join()
        # every line is in once the status count stops growing (it is printed every 5 s): wait for
        # the file's 1 s flush instead, a little longer than the device takes
        end = time.monotonic() + 15
        last, still = -1, 0
        while time.monotonic() < end and still < 2:
            time.sleep(1.1)
            try:
                now = len(read_recording(out).series)
            except RecordingError:
                now = -1
            still = still + 1 if now == last else 0
            last = now
        run.send(signal.SIGTERM)
        code = run.wait(120)
    recorded, fitted, counts = _recorded_and_fitted(out, run)
    extra = {k: v for k, v in counts.items() if k not in ("bad", "samples", "duplicates") and v}
    note = ", ".join(f"{k} {v}" for k, v in extra.items())
    if "abandoned" in run.text:   # the SIGTERM came while the last swing's fit ran: said so, not lost
        note += "; last fit abandoned at the stop (said so)"
    return Row.of(case, run, code, sent=n, recorded=recorded, fitted=fitted, note=note)


def clock(tmp: Path) -> list[Row]:
    rows = []
    for name, fault in _clock_faults().items():
        lines = [encode_line(s, t, y) for s, t, y in fault(_swing_lines())]
        rows.append(_play_then_stop(f"clock: {name}", lines, len(lines), tmp / f"clock-{len(rows)}.mcap"))
    frames, n = _mavlink_zero_frame()
    rows.append(_play_then_stop("clock: MAVLink time_usec 0 once", frames, n, tmp / "clock-mav.mcap", "mavlink"))
    return rows


def _two_imu_channels(path: Path) -> None:
    from mcap.writer import CompressionType, Writer
    good = tmp_recording(path.with_name("two-src.mcap"))
    rec = read_recording(good)
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.NONE)
        w.start()
        w.add_attachment(0, 0, "rig.toml", "application/toml", rec.rig.text.encode())
        w.add_metadata("station.recording", rec.metadata["station.recording"])
        sid = w.register_schema("station.ImuSample", "jsonschema", b"{}")
        a, b = w.register_channel("/imu", "json", sid), w.register_channel("/imu", "json", sid)
        for i in range(len(rec.series)):
            s = {"t": float(rec.series.t[i]), "t_acq": float(rec.series.t_acq[i]), "seq": i,
                 **{c: float(v) for c, v in zip(("p", "q", "r", "ax", "ay", "az"), rec.series.y[i])}}
            w.add_message(a if i % 2 else b, max(0, round(s["t"] * 1e9)), json.dumps(s).encode(), 0)
        w.finish()


def tmp_recording(path: Path, seconds: float = 30.0) -> Path:
    if not path.exists():
        subprocess.run([sys.executable, "-m", "station.cli", "simulate", "--physics", "linear", "--seconds",
                        str(seconds), "-o", str(path)], cwd=ROOT, capture_output=True, check=True)
    return path


def files(tmp: Path) -> list[Row]:
    d = tmp / "files"
    d.mkdir()
    good = tmp_recording(d / "good.mcap")
    data = good.read_bytes()
    (d / "truncated.mcap").write_bytes(data[: len(data) // 2])
    flipped = bytearray(data)
    chunk_at = data.index(bytes([0x06]), 200)   # the first chunk record (opcode 6) after the header
    flipped[chunk_at + 3] ^= 0x01               # one bit of its length
    (d / "flipped-bit.mcap").write_bytes(bytes(flipped))
    (d / "empty.mcap").write_bytes(b"")
    (d / "text.mcap").write_text("not a recording\n")
    _two_imu_channels(d / "two-imu.mcap")
    (d / "dir.mcap").mkdir()
    os.mkfifo(d / "fifo.mcap")
    csv = d / "stray-quote.csv"
    rows_csv = ["t,p,q,r,ax,ay,az"] + [f"{k * 0.05:.2f},{0.01 * math.sin(k / 5):.6f},0,0,0,0,-9.81"
                                       for k in range(600)]
    rows_csv[100] = rows_csv[100].replace(",0,0,", ',"0,0,', 1)
    csv.write_text("\n".join(rows_csv) + "\n")
    (d / "notes.txt").write_text("x\n")
    cases = [(f"fit {name}", ["fit", str(d / name)]) for name in
             ("truncated.mcap", "flipped-bit.mcap", "empty.mcap", "text.mcap", "two-imu.mcap", "dir.mcap",
              "fifo.mcap")]
    cases += [("replay fifo.mcap", ["replay", str(d / "fifo.mcap"), "--rerun", "off"]),
              ("list (all of the above)", ["list", str(d)]),
              ("import stray-quote.csv", ["import", str(csv), "--rig", RIG, "-o", str(d / "imported.mcap")]),
              ("record --out under a file", ["record", "--port", "sim://beaver?speed=max&seconds=5",
                                             "--out", str(d / "notes.txt" / "x.mcap"), "--rerun", "off"])]
    rows = []
    for name, argv in cases:
        run = Run(argv)
        try:
            code = run.proc.wait(10)
        except subprocess.TimeoutExpired:
            run.send(signal.SIGTERM)
        code = run.wait(30)
        note = _last_error(run)[7:] or (run.out[-1].strip()[:80] if run.out else "")
        rows.append(Row.of(name, run, code, note=note.replace(str(d) + "/", "")[:90]))
    return rows


def endless(tmp: Path, seconds: float) -> list[Row]:
    rate = 1000.0
    n = int(seconds * rate)
    out = tmp / "endless.mcap"
    with PtyDevice() as dev:
        run = Run(["record", "--port", dev.port_name, "--rig", RIG, "--out", str(out), "--rerun", "off"])
        _wait_for(out)
        feed = Feeder(dev, endless_lines(rate), rate, None, limit=n).start()
        feed.done.wait()
        t_fed = run.seconds
        # the device goes on at 1 kHz (so that it never falls silent) until the recorder has it all
        more = Feeder(dev, endless_lines(rate, n), rate, 1.0).start()
        end = time.monotonic() + 300
        while time.monotonic() < end and run.last_status_samples() < n:
            time.sleep(0.5)
        more.stop.set()
        more.thread.join()
        feed.sent += more.sent
        run.send(signal.SIGTERM)
        code = run.wait(120)
    recorded, fitted, counts = _recorded_and_fitted(out, run)
    entries = read_fits(fits_path(out)) if fits_path(out).exists() else []
    behind = sum(1 for e in entries if e["status"] == "failed" and "waiting for the fitter" in (e["error"] or ""))
    row = Row.of(f"endless swing, {seconds / 3600:g} h at 1 kHz", run, code, sent=feed.sent, recorded=recorded,
                 fitted=fitted, note=f"fed in {t_fed:.0f} s; {len(entries)} swings, {behind} not fitted "
                                     f"(fitter behind); file {out.stat().st_size / 1e6:.0f} MB")
    out.unlink()
    return [row]


def listing(tmp: Path) -> list[Row]:
    d = tmp / "big"
    d.mkdir()
    path = d / "big.mcap"
    rig = load_preset("beaver")
    with RecordingWriter(path, rig, {"load_condition": "A"}) as w:
        k = 0
        while k % 10000 or path.stat().st_size < 110e6:
            t = k / 1000.0
            v = 0.05 * math.sin(2 * math.pi * t / 3.0)
            w.write(t, t + 0.05, (0.001 * v, v, 0.0, 0.1 * v, 0.0, -9.81), k % 65536)
            k += 1
    size = path.stat().st_size / 1e6
    run = Run(["list", str(d)])
    code = run.wait(120)
    t0 = time.perf_counter()
    ov = RecordingOverview.of(read_recording(path))
    whole = time.perf_counter() - t0
    row = Row.of(f"list a {size:.0f} MB recording", run, code, recorded=ov.samples,
                 note=f"the whole-file read it replaces: {whole:.1f} s (in process)")
    path.unlink()
    return [row]


# --------------------------------------------------------------------------- main


HEADER = ["case", "exit", "traceback", "sent", "recorded", "fitted", "s to exit", "RSS rec [MB]",
          "RSS fit [MB]", "note"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=10, help="signal trials")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--hour", type=float, default=3600.0, help="length of the endless session [s of samples]")
    ap.add_argument("--only", nargs="*", choices=["signals", "storage", "clock", "files", "endless", "list"])
    args = ap.parse_args()
    groups = args.only or ["signals", "storage", "clock", "files", "endless", "list"]
    rows: list[Row] = []
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="station-faults-") as tmpname:
        tmp = Path(tmpname)
        for g in groups:
            print(f"running {g} ...", file=sys.stderr, flush=True)
            rows += {"signals": lambda: signals(tmp, args.trials, args.seed), "storage": lambda: storage(tmp),
                     "clock": lambda: clock(tmp), "files": lambda: files(tmp),
                     "endless": lambda: endless(tmp, args.hour), "list": lambda: listing(tmp)}[g]()
    print("| " + " | ".join(HEADER) + " |")
    print("|" + "---|" * len(HEADER))
    for r in rows:
        print("| " + " | ".join(c.replace("|", "/") for c in r.cells()) + " |")
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    print(f"\n{platform.system()} {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
          f"{stamp}; bench {time.monotonic() - t0:.0f} s")


if __name__ == "__main__":
    main()
