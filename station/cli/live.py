"""The acquisition commands: record, replay, list, recover (added to the main group by `register`).

    station record --port /dev/ttyUSB0 --rig station/presets/beaver.toml --load-condition A --pitch-attitude 0
    station record --port "sim://beaver?speed=1" --seconds 60          (the preset's rig by default)
    station replay recordings/20250101T120000Z-A.mcap --speed 4
    station list [recordings]
    station recover recordings/20250101T120000Z-A.mcap [-o OUT]

Rerun: `--rerun spawn|connect|save|off` with `--rerun-target` (spawn: viewer port; connect: gRPC url;
save: .rrd path). Default: spawn on a terminal, falling back to saving beside the recording when no
viewer can start (station.viz.open_sink); off when stdout is not a terminal.

Errors are StationErrors, which the main group prints as one line.
"""
from __future__ import annotations

import math
import os
import queue
import signal
import sys
import threading
import urllib.parse
from contextlib import contextmanager
from pathlib import Path

import click

from ..errors import StationError
from ..io.presets import load_preset
from ..io.rigfile import load_rig
from ..io.stamps import file_stamp
from .main import RECORDINGS, cli

RERUN_MODES = ("spawn", "connect", "save", "off")


def _rerun_mode(mode: str | None) -> str:
    if mode is not None:
        return mode
    return "spawn" if sys.stdout.isatty() else "off"


def _sim_preset(port: str) -> str | None:
    parts = urllib.parse.urlsplit(port)
    return parts.netloc if parts.scheme.lower() == "sim" and parts.netloc else None


def _safe(text: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in text)


def default_out(load_condition: str | None, directory: Path = Path("recordings")) -> Path:
    """recordings/<UTC timestamp>-<load condition>.mcap, with -1, -2 ... if that name is taken.

    Two recorders may pick the same name in the same second: the recording is created exclusively
    (RecordingWriter unique=True), so the later one takes the next free -N then."""
    stem = file_stamp()
    if load_condition:
        stem += "-" + _safe(load_condition)
    path = directory / f"{stem}.mcap"
    n = 0
    while path.exists():
        n += 1
        path = directory / f"{stem}-{n}.mcap"
    return path


def _drop_terminal_output() -> None:
    """After a hang-up the terminal is gone: what went to it goes to /dev/null (writes would fail)."""
    try:
        null = os.open(os.devnull, os.O_WRONLY)
    except OSError:
        return
    for fd in (1, 2):
        try:
            if os.isatty(fd):
                os.dup2(null, fd)
        except OSError:
            pass
    os.close(null)


@contextmanager
def _stop_on_signals(stop: threading.Event):
    """SIGINT, SIGTERM and SIGHUP (terminal closed, ssh dropped) set stop (the run then finishes its
    file, fits what it can and exits within seconds) instead of killing the process. SIGXFSZ is
    ignored, so that a file-size limit reaches the recorder as an error (EFBIG) it handles."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {}

    def handler(signum, frame):
        if signum == getattr(signal, "SIGHUP", None):
            _drop_terminal_output()
        stop.set()

    for name in ("SIGINT", "SIGTERM", "SIGHUP"):
        if hasattr(signal, name):
            sig = getattr(signal, name)
            previous[sig] = signal.signal(sig, handler)
    if hasattr(signal, "SIGXFSZ"):
        previous[signal.SIGXFSZ] = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def _enter_thread(events: queue.Queue) -> None:
    """Put one item on events per line typed on stdin (Enter), in a daemon thread."""
    def run():
        for _line in sys.stdin:
            events.put(True)

    threading.Thread(target=run, name="enter-key", daemon=True).start()


def _float_text(value: float | None) -> str:
    return "" if value is None else repr(float(value))


def _coach_options(f):
    """The swing coach's options of record and replay (station.diagnosis.coach)."""
    from ..constants import COACH_TARGET_SIGMA as TARGET_SIGMA   # not the coach itself: it imports scipy.stats
    f = click.option("--no-coach", "no_coach", is_flag=True, help="no swing coach in the status line and Rerun")(f)
    return click.option("--target-sigma", type=float, default=TARGET_SIGMA, show_default=True,
                        help="swing coach: a swing is good enough once the predicted sigma of r, Iy_B, "
                             "Iz_B, Iyz_B are all below this, relative to their values [%]")(f)


def _check_target(value: float) -> None:
    if not (math.isfinite(value) and value > 0):
        raise click.BadParameter(f"must be > 0 %, found {value}", param_hint="--target-sigma")


def _rerun_options(f=None, *, default_help: str = "spawn on a terminal, else off"):
    """The --rerun MODE and --rerun-target options of record and replay (and fit, diagnose: with
    their own default_help)."""
    if f is None:
        return lambda g: _rerun_options(g, default_help=default_help)
    f = click.option("--rerun-target", default=None, help="spawn: port; connect: gRPC url; save: .rrd path")(f)
    return click.option("--rerun", "rerun_mode", type=click.Choice(RERUN_MODES), default=None,
                        help=f"Rerun sink (default: {default_help})")(f)


@cli.command("record")
@click.option("--port", required=True, help="serial device (/dev/ttyUSB0) or URL (sim://beaver?speed=1)")
@click.option("--baud", default=115200, show_default=True, type=int, help="line speed [bit/s]")
@click.option("--driver", type=click.Choice(["line", "mavlink"]), default="line", show_default=True)
@click.option("--rig", "rig_path", type=click.Path(dir_okay=False),
              help="rig file (default for sim://PRESET: the preset's)")
@click.option("--load-condition", default="", help="label of the aircraft's load condition")
@click.option("--pitch-attitude", type=float, default=None, help="pitch attitude on the rig [deg]")
@click.option("--yaw-attitude", type=float, default=None, help="yaw attitude on the rig [deg]")
@click.option("--seconds", type=float, default=None, help="stop after this many seconds of samples [s]")
@click.option("--swing-seconds", type=float, default=None,
              help="end each swing after this long [s] (at most 120 s, the longest swing kept)")
@click.option("--out", type=click.Path(dir_okay=False), default=None,
              help="recording to create (default recordings/<UTC time>-<load condition>.mcap)")
@click.option("--diagnose", is_flag=True, help="diagnose each swing after its fit (station diagnose)")
@_coach_options
@_rerun_options
def record(port, baud, driver, rig_path, load_condition, pitch_attitude, yaw_attitude, seconds,
           swing_seconds, out, diagnose, target_sigma, no_coach, rerun_mode, rerun_target):
    """Record swings from the IMU, fitting each swing as it ends."""
    from ..live.session import run_live

    if rig_path is not None:
        rig = load_rig(rig_path)
    elif (preset := _sim_preset(port)) is not None:
        rig = load_preset(preset)
    else:
        raise click.UsageError("--rig is required (it may be left out only for --port sim://PRESET)")
    for name, value in (("--seconds", seconds), ("--swing-seconds", swing_seconds)):
        if value is not None and not value > 0:
            raise click.BadParameter(f"must be > 0 s, found {value}", param_hint=name)
    _check_target(target_sigma)
    out_path = Path(out) if out else default_out(load_condition, RECORDINGS)
    metadata = {"load_condition": load_condition, "pitch_attitude_deg": _float_text(pitch_attitude),
                "yaw_attitude_deg": _float_text(yaw_attitude)}
    click.echo(f"opening {port} ({driver} protocol) -> {out_path}; the first status line follows once "
               "samples arrive (the fitter starts meanwhile)", err=True)
    stop = threading.Event()
    enter = None
    if sys.stdin is not None and sys.stdin.isatty():
        enter = queue.Queue()
        _enter_thread(enter)
    with _stop_on_signals(stop):
        summary = run_live(port, rig, driver=driver, baud=baud, out_path=out_path, metadata=metadata,
                           seconds=seconds, swing_seconds=swing_seconds,
                           rerun_mode=_rerun_mode(rerun_mode), rerun_target=rerun_target,
                           stop_event=stop, enter_events=enter, diagnose=diagnose,
                           unique_name=out is None, coach=not no_coach, target_sigma=target_sigma)
    _summary_lines(summary)
    if summary.exit_code:
        click.echo(f"error: {summary.error}", err=True)
        raise click.exceptions.Exit(summary.exit_code)

@cli.command("replay")
@click.argument("file", type=click.Path(dir_okay=False))
@click.option("--speed", type=float, default=None, help="times real time (default: as fast as possible)")
@click.option("--swing-seconds", type=float, default=None, help="as given to the recording run [s]")
@click.option("--fits-out", type=click.Path(dir_okay=False), default=None,
              help="also write the replay's fits here (the live .fits.json is never touched)")
@click.option("--diagnose", is_flag=True, help="diagnose each swing after its fit (station diagnose)")
@_coach_options
@_rerun_options
def replay(file, speed, swing_seconds, fits_out, diagnose, target_sigma, no_coach, rerun_mode, rerun_target):
    """Run a recording through the live pipeline: the same swings, the same fits."""
    from ..live.session import run_replay

    if speed is not None and not speed > 0:
        raise click.BadParameter(f"must be > 0 (times real time), found {speed}", param_hint="--speed")
    _check_target(target_sigma)
    stop = threading.Event()
    with _stop_on_signals(stop):
        summary = run_replay(file, speed, _rerun_mode(rerun_mode), rerun_target, fits_out=fits_out,
                             swing_seconds=swing_seconds, stop_event=stop, diagnose=diagnose,
                             coach=not no_coach, target_sigma=target_sigma)
    _summary_lines(summary)

@cli.command("list")
@click.argument("directory", type=click.Path(file_okay=False), default="recordings")
@click.option("--json", "as_json", is_flag=True, help="print one JSON object instead of lines")
def list_(directory, as_json):
    """Recordings in a directory, with their metadata and the swings fitted beside them."""
    from ..io.listing import RecordingOverview, recording_overview
    from ..io.recording import read_recording
    from ..io.results import fits_path, read_fits

    d = Path(directory)
    if not d.is_dir():
        raise StationError(f"{directory}: recordings directory not found")
    files = sorted(p for p in d.glob("*.mcap") if p.is_file() and not p.name.endswith(".fits.mcap"))
    if as_json:
        import json
        click.echo(json.dumps(_listing_json(d, files), indent=1))
        return
    if not files:
        click.echo(f"{directory}: no recordings (*.mcap)")
        return
    for p in files:
        rec = recording_overview(p)   # a finished file's summary: no message decoded
        if rec is None:
            try:
                rec = RecordingOverview.of(read_recording(p))
            except StationError as e:
                click.echo(f"{p.name}  unreadable: {e}")
                continue
        info = rec.metadata.get("station.recording", {})
        counts = rec.counts
        state = "complete" if rec.complete else "UNFINISHED (station recover)"
        line = (f"{p.name}  load {info.get('load_condition') or '-'}  "
                f"pitch {info.get('pitch_attitude_deg') or '-'} deg  "
                f"yaw {info.get('yaw_attitude_deg') or '-'} deg  "
                f"{rec.samples} samples  {rec.duration:.1f} s  {state}")
        if counts:
            line += f"  bad {counts.get('bad', 0)} lost {counts.get('lost', 0)}"
        click.echo(line)
        fp = fits_path(p)
        if fp.exists():
            try:
                from ..live.status import result_line
                for entry in read_fits(fp):
                    click.echo("    " + result_line(entry))
            except (StationError, KeyError, TypeError) as e:
                click.echo(f"    {fp.name}: unreadable: {e}")
        else:
            click.echo("    no fits")

def _listing_json(directory: Path, files) -> dict:
    """`station list --json`: {"directory", "recordings": [{"file", "complete", "samples", "duration_s",
    "metadata": {RECORD: {KEY: VALUE}}, "counts", "fits": [.fits.json entries] or null, "error"}]}."""
    from ..io.listing import RecordingOverview, recording_overview
    from ..io.recording import read_recording
    from ..io.results import fits_path, read_fits
    out = []
    for p in files:
        item = {"file": str(p), "complete": None, "samples": None, "duration_s": None, "metadata": None,
                "counts": None, "fits": None, "error": None}
        try:
            rec = recording_overview(p) or RecordingOverview.of(read_recording(p))
            item |= {"complete": rec.complete, "samples": rec.samples,
                     "duration_s": rec.duration if math.isfinite(rec.duration) else None,
                     "metadata": rec.metadata, "counts": rec.counts}
            fp = fits_path(p)
            item["fits"] = read_fits(fp) if fp.exists() else None
        except StationError as e:
            item["error"] = str(e)
        out.append(item)
    return {"directory": str(directory), "recordings": out}

@cli.command("recover")
@click.argument("file", type=click.Path(dir_okay=False))
@click.option("-o", "--out", type=click.Path(dir_okay=False), default=None,
              help="file to write (default <stem>.recovered.mcap beside the original)")
def recover_(file, out):
    """Rewrite an unfinished recording (process killed) as a finished one."""
    from ..io.recording import read_recording, recover

    dst = recover(file, out)
    rec = read_recording(dst)
    click.echo(f"recovered {len(rec.series)} samples from {file} into {dst}")


def _summary_lines(summary) -> None:
    fitted = sum(1 for e in summary.swings if e["status"] == "fitted")
    where = f"; fits in {summary.fits_path}" if summary.fits_path else ""
    c = summary.counts
    click.echo(f"{summary.samples} samples ({summary.stop_reason}), bad {c.get('bad', 0)}, "
               f"lost {c.get('lost', 0)}, duplicates {c.get('duplicates', 0)}; "
               f"{len(summary.swings)} swings, {fitted} fitted{where}", err=True)
