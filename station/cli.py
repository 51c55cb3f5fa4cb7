"""The `station` command: parse, call one function, print. No physics here.

Every StationError becomes one line on stderr and a non-zero exit (2: bad input or failed fit,
1: a fit that ran but did not converge); never a traceback.
"""
from __future__ import annotations

import json
import sys
from datetime import datetime, timezone
from pathlib import Path

import click

from . import __version__
from .errors import StationError

RECORDINGS = Path("recordings")


def _stamp() -> str:
    return datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")


def _progress(it) -> None:
    click.echo(f"  iteration: cost {it.cost:.6g}, largest step {it.step:.3g} sigma", err=True)


def _recording_path(path: str) -> Path:
    from .recording import latest_recording
    if path == "latest":
        return latest_recording(RECORDINGS)
    p = Path(path)
    if not p.exists():
        raise StationError(f"{p}: no such recording")
    return p


def _param_overrides(ps, free: tuple[str, ...], fix: tuple[str, ...]):
    for name in free:
        if name not in ps:
            raise StationError(f"--free {name}: no such parameter (expected one of: {', '.join(ps.names())})")
        ps = ps.with_status(name, "free")
    for name in fix:
        if name not in ps:
            raise StationError(f"--fix {name}: no such parameter (expected one of: {', '.join(ps.names())})")
        ps = ps.with_status(name, "fixed", "fixed on the command line")
    return ps


def run_fit(series, rig, model: str, free=(), fix=(), quiet=False, max_iterations=None):
    """Fit one swing with optional status overrides; returns the FitResult."""
    from .estimate import FitOptions, check_series, fit
    from .model.variants import Grid, get_variant
    from .start import start_parameters
    check_series(series)
    mdl = get_variant(model)
    ps = None
    if free or fix:
        ps = _param_overrides(mdl.default_parameters(rig), free, fix)
        ps = start_parameters(mdl, rig, series, Grid.for_times(series.t), ps)
    opts = FitOptions(max_iterations=max_iterations) if max_iterations else None
    return fit(series, rig, model=model, params=ps, options=opts, progress=None if quiet else _progress)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="station")
def cli() -> None:
    """Aircraft c.g. and inertia from one swing in a bifilar pendulum rig."""


@cli.command()
@click.option("--rig", "rig_path", type=click.Path(dir_okay=False), help="rig file (default: the preset's)")
@click.option("--truth", "truth_path", type=click.Path(dir_okay=False), help="truth TOML (default: the preset's)")
@click.option("--preset", default="beaver", show_default=True, help="built-in rig and truth")
@click.option("--seconds", type=float, help="swing length [s] (default: the truth file's)")
@click.option("--seed", type=int, help="noise seed (default: the truth file's)")
@click.option("-o", "--out", type=click.Path(dir_okay=False), required=True, help="MCAP file to write")
def simulate(rig_path, truth_path, preset, seconds, seed, out) -> None:
    """Simulate a measured swing (model, Bessel filter, sampling, noise) into an MCAP recording."""
    from .recording import RecordingWriter
    from .rig import load_preset, load_rig
    from .simulate import load_truth, preset_truth
    from .simulate import simulate as sim
    rig = load_rig(rig_path) if rig_path else load_preset(preset)
    truth = load_truth(truth_path) if truth_path else preset_truth(preset)
    series = sim(rig, truth, seed=seed, seconds=seconds)
    with RecordingWriter(out, rig, {"driver": "simulation", "source": truth_path or f"preset {preset}",
                                    "seed": str(series.meta.get("seed"))}) as w:
        w.write_series(series)
    click.echo(f"wrote {out}: {len(series)} samples, {series.t[-1] - series.t[0]:.2f} s")


@cli.command("import")
@click.argument("csv_path", type=click.Path(dir_okay=False))
@click.option("--rig", "rig_path", type=click.Path(dir_okay=False), required=True, help="rig file")
@click.option("--map", "maps", multiple=True, metavar="CH=COLUMN[:UNIT]",
              help="channel from another column/unit, e.g. t=Time:ms, q=yGyro:deg/s (repeatable)")
@click.option("-o", "--out", type=click.Path(dir_okay=False), help="MCAP file (default recordings/<name>.mcap)")
def import_(csv_path, rig_path, maps, out) -> None:
    """Import a CSV log (t,p,q,r,ax,ay,az; t = acquisition time) into an MCAP recording."""
    from .importers import import_csv, parse_map
    from .recording import RecordingWriter
    from .rig import load_rig
    rig = load_rig(rig_path)
    series = import_csv(csv_path, rig, dict(parse_map(m) for m in maps) or None)
    out = Path(out) if out else RECORDINGS / (Path(csv_path).stem + ".mcap")
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.exists():
        raise StationError(f"{out}: exists already (recordings are never overwritten; choose -o)")
    with RecordingWriter(out, rig, {"driver": "csv-import", "source": str(csv_path)}) as w:
        w.write_series(series)
    click.echo(f"wrote {out}: {len(series)} samples, {series.t[-1] - series.t[0]:.2f} s, "
               f"channels {' '.join(series.present)}")


@cli.command("fit")
@click.argument("path")
@click.option("--from", "t_from", type=float, help="window start [s], on the recording's time axis")
@click.option("--to", "t_to", type=float, help="window end [s]")
@click.option("--rig", "rig_path", type=click.Path(dir_okay=False), help="use this rig file instead of the recording's")
@click.option("--model", default="linear", show_default=True, help="model variant")
@click.option("--free", multiple=True, metavar="NAME", help="estimate this parameter too (repeatable)")
@click.option("--fix", multiple=True, metavar="NAME", help="hold this parameter at its start value (repeatable)")
@click.option("--json", "as_json", is_flag=True, help="print one JSON object")
@click.option("--all", "everything", is_flag=True, help="list fixed and excluded parameters too")
@click.option("--max-iterations", type=click.IntRange(1, 1000), help="Gauss-Newton iterations at most (40)")
@click.option("--swing", "swing_index", type=click.IntRange(0), metavar="K",
              help="fit the K-th swing found in the recording (0 = first; see `station list`)")
def fit_cmd(path, t_from, t_to, rig_path, model, free, fix, as_json, everything, max_iterations,
            swing_index) -> None:
    """Fit a recording (PATH, or `latest` in recordings/) and print the estimates."""
    from .recording import read_recording
    from .report import fit_table
    from .results_io import enter_marks, fits_path, read_fits
    from .results_io import fit_to_json
    from .rig import load_rig
    from .swings import detect_swings
    rec = read_recording(_recording_path(path))
    rig = load_rig(rig_path) if rig_path else rec.rig
    series = rec.series
    if swing_index is not None or (t_from is None and t_to is None):
        stored = fits_path(rec.path)
        marks = enter_marks(read_fits(stored)) if stored.exists() else []
        swings = detect_swings(series, marks=marks)
        if swing_index is not None:
            if swing_index >= len(swings):
                raise StationError(f"{rec.path}: no swing {swing_index} (found {len(swings)} swing(s))")
            sw = swings[swing_index]
            t_from = sw.t_start if t_from is None else max(t_from, sw.t_start)
            t_to = sw.t_end if t_to is None else min(t_to, sw.t_end)
        elif swings and not (len(swings) == 1 and swings[0].t_start <= series.t[0]):
            click.echo(f"note: {rec.path} holds {len(swings)} swing(s) after quiet or pushed spells; "
                       f"fitting the whole record (--swing K fits one)", err=True)
    series = series.window(t_from, t_to)
    if not as_json:
        click.echo(f"fitting {rec.path}: {len(series)} samples, {series.t[-1] - series.t[0]:.2f} s"
                   if len(series) else f"fitting {rec.path}", err=True)
    result = run_fit(series, rig, model, free, fix, quiet=as_json, max_iterations=max_iterations)
    if as_json:
        click.echo(json.dumps(fit_to_json(result, rig), indent=1))
    else:
        click.echo(fit_table(result, rig, everything=everything))
    _fail_unless_converged(result)


def _fail_unless_converged(result) -> None:
    if not result.converged:
        click.echo(f"error: the fit did not converge after {result.iterations} iterations: {result.reason}",
                   err=True)
        raise click.exceptions.Exit(1)


@cli.command()
@click.option("--seed", type=int, default=0, show_default=True, help="noise seed")
@click.option("--rerun", "rerun_mode", type=click.Choice(["spawn", "save", "off"]), default="spawn",
              show_default=True, help="stream to a Rerun viewer (falls back to saving an .rrd)")
def demo(seed, rerun_mode) -> None:
    """Simulate the Beaver swing into recordings/, fit it, show the estimates beside the truth."""
    from .recording import RecordingWriter, read_recording
    from .report import fit_table
    from .rig import load_preset
    from .simulate import preset_truth
    from .simulate import simulate as sim
    rig = load_preset("beaver")
    truth = preset_truth("beaver")
    series = sim(rig, truth, seed=seed)
    RECORDINGS.mkdir(exist_ok=True)
    out = RECORDINGS / f"demo-{_stamp()}-seed{seed}.mcap"
    with RecordingWriter(out, rig, {"driver": "simulation", "source": "preset beaver", "seed": str(seed),
                                    "load_condition": "A", "pitch_attitude_deg": "0"}) as w:
        w.write_series(series)
    click.echo(f"simulated the Beaver swing: {len(series)} samples at {truth.rate:g} /s -> {out}")
    rec = read_recording(out)
    result = run_fit(rec.series, rec.rig, "linear")
    click.echo(fit_table(result, rig, truth=truth.values))
    if rerun_mode != "off":
        from .viz import open_sink
        viz = open_sink(rerun_mode, str(out.with_suffix(".rrd")) if rerun_mode == "save" else None,
                        fallback_path=str(out.with_suffix(".rrd")))
        viz.log_samples(rec.series.t, rec.series.y)
        viz.log_fit(result, 0)
        viz.close()
        click.echo(viz.note or (f"Rerun: saved {viz.path}" if viz.path else "Rerun: streamed to the viewer"))
    _fail_unless_converged(result)


try:
    from .cli_live import register as _register_live
except ImportError:  # the live station's commands are optional at import time
    _register_live = None
if _register_live is not None:
    _register_live(cli)


def main(argv=None) -> int:
    """Console entry point: run the CLI, turn StationError into one line and exit code 2."""
    try:
        rv = cli.main(args=argv, prog_name="station", standalone_mode=False)
        if isinstance(rv, int):  # click returns an Exit's code when not standalone
            return rv
    except click.exceptions.Exit as exc:
        return exc.exit_code
    except click.ClickException as exc:
        exc.show()
        return exc.exit_code
    except click.exceptions.Abort:
        click.echo("aborted", err=True)
        return 130
    except StationError as exc:
        click.echo(f"error: {exc}", err=True)
        return 2
    except KeyboardInterrupt:
        click.echo("interrupted", err=True)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
