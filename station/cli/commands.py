"""The fitting commands: simulate, import, fit, demo. Parse, call one function, print; no physics here."""
from __future__ import annotations

import json
from pathlib import Path

import click

from ..errors import StationError
from .main import RECORDINGS, cli


def _progress(it) -> None:
    click.echo(f"  iteration: cost {it.cost:.6g}, largest step {it.step:.3g} sigma", err=True)


def _recording_path(path: str) -> Path:
    from ..io.recording import latest_recording
    if path == "latest":
        return latest_recording(RECORDINGS)
    p = Path(path)
    if not p.exists():
        raise StationError(f"{p}: no such recording")
    return p


@cli.command()
@click.option("--rig", "rig_path", type=click.Path(dir_okay=False), help="rig file (default: the preset's)")
@click.option("--truth", "truth_path", type=click.Path(dir_okay=False), help="truth TOML (default: the preset's)")
@click.option("--preset", default="beaver", show_default=True, help="built-in rig and truth")
@click.option("--seconds", type=float, help="swing length [s] (default: the truth file's)")
@click.option("--seed", type=int, help="noise seed (default: the truth file's)")
@click.option("--physics", type=click.Choice(["exact", "linear"]), default="exact", show_default=True,
              help="exact: the rig's nonlinear equations (arms from the rig file); linear: the paper's eq. (3)")
@click.option("--effect", "effects", multiple=True, metavar="NAME[=VALUE]",
              help="an effect to hide in the data (exact physics; repeatable): " + ", ".join(
                  ("arm-dynamics", "lateral-friction", "viscous-damping", "gyro-scale", "accel-scale", "time-offset",
                   "filter-delay", "accel-bias", "clock-rate", "pendulum-length")))
@click.option("--push", type=click.FloatRange(min=0, min_open=True), default=1.0, show_default=True,
              help="the initial state times this factor (exact physics)")
@click.option("-o", "--out", type=click.Path(dir_okay=False), required=True, help="MCAP file to write")
def simulate(rig_path, truth_path, preset, seconds, seed, physics, effects, push, out) -> None:
    """Simulate a measured swing (physics, Bessel filter, sampling, noise) into an MCAP recording."""
    from ..io.presets import load_preset, preset_truth
    from ..io.recording import RecordingWriter
    from ..io.rigfile import load_rig
    from ..io.truthfile import load_truth
    from ..simulation import simulate as sim
    from ..simulation.exact import parse_effect, simulate_exact
    rig = load_rig(rig_path) if rig_path else load_preset(preset)
    truth = load_truth(truth_path) if truth_path else preset_truth(preset)
    if physics == "linear":
        if effects or push != 1.0:
            raise StationError("--effect and --push need --physics exact")
        series = sim(rig, truth, seed=seed, seconds=seconds)
    else:
        chosen = dict(parse_effect(e) for e in effects)
        if rig.arm_mass and "arm-dynamics" not in chosen:
            chosen["arm-dynamics"] = None      # the rig file's arms swing with the aircraft
        series = simulate_exact(rig, truth, chosen, seed=seed, seconds=seconds, push=push)
    meta = {"driver": "simulation", "source": truth_path or f"preset {preset}",
            "seed": str(series.meta.get("seed")), "physics": physics}
    if physics == "exact":
        meta["effects"] = series.meta.get("effects", "")
    with RecordingWriter(out, rig, meta) as w:
        w.write_series(series)
    click.echo(f"wrote {out}: {len(series)} samples, {series.t[-1] - series.t[0]:.2f} s ({physics} physics"
               + (f", {meta['effects']}" if meta.get("effects") else "") + ")")


@cli.command("import")
@click.argument("csv_path", type=click.Path(dir_okay=False))
@click.option("--rig", "rig_path", type=click.Path(dir_okay=False), required=True, help="rig file")
@click.option("--map", "maps", multiple=True, metavar="CH=COLUMN[:UNIT]",
              help="channel from another column/unit, e.g. t=Time:ms, q=yGyro:deg/s (repeatable)")
@click.option("-o", "--out", type=click.Path(dir_okay=False), help="MCAP file (default recordings/<name>.mcap)")
def import_(csv_path, rig_path, maps, out) -> None:
    """Import a CSV log (t,p,q,r,ax,ay,az; t = acquisition time) into an MCAP recording."""
    from ..io.importers import import_csv, parse_map
    from ..io.recording import RecordingWriter
    from ..io.rigfile import load_rig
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
@click.option("--model", default=None, metavar="MODEL",
              help="linear, or linear+EXT+... (default: linear+nonlinear-kinematics, +arm-dynamics when the "
                   "rig file gives arm_mass)")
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
    from ..estimation import FitOptions, fit_swing
    from ..io.recording import read_recording
    from ..io.results import enter_marks, fit_to_json, fits_path, read_fits
    from ..io.rigfile import load_rig
    from ..report import fit_table
    rec = read_recording(_recording_path(path))
    rig = load_rig(rig_path) if rig_path else rec.rig
    stored = fits_path(rec.path)
    marks = enter_marks(read_fits(stored)) if stored.exists() else []

    def said(sel) -> None:
        if sel.note:
            click.echo(f"note: {sel.note}", err=True)
        if not as_json:
            n = len(sel.series)
            click.echo(f"fitting {rec.path}: {n} samples, {sel.series.t[-1] - sel.series.t[0]:.2f} s"
                       if n else f"fitting {rec.path}", err=True)

    _, result = fit_swing(rec.series, rig, model=model, free=free, fix=fix, t_from=t_from, t_to=t_to,
                          swing=swing_index, marks=marks, where=str(rec.path),
                          options=FitOptions(max_iterations=max_iterations) if max_iterations else None,
                          progress=None if as_json else _progress, on_selected=said)
    if as_json:
        click.echo(json.dumps(fit_to_json(result, rig), indent=1))
    else:
        click.echo(fit_table(result, rig, everything=everything))
    _fail_unless_converged(result)
    _fail_on_mismatch(result, rig, rec.path)


EXIT_NOT_CONVERGED = 1
EXIT_MISMATCH = 4
"""`station fit`'s exit code when the residuals are far above what the instrument explains."""


def _fail_unless_converged(result) -> None:
    if not result.converged:
        click.echo(f"error: the fit did not converge after {result.iterations} iterations: {result.reason}",
                   err=True)
        raise click.exceptions.Exit(EXIT_NOT_CONVERGED)


def _fail_on_mismatch(result, rig, path) -> None:
    from ..estimation import mismatch
    mm = mismatch(result, rig)
    if mm is not None:
        click.echo(f"error: {mm.text()}; see `station diagnose {path}`", err=True)
        raise click.exceptions.Exit(EXIT_MISMATCH)


@cli.command("diagnose")
@click.argument("path")
@click.option("--from", "t_from", type=float, help="window start [s], on the recording's time axis")
@click.option("--to", "t_to", type=float, help="window end [s]")
@click.option("--swing", "swing_index", type=click.IntRange(0), metavar="K", help="the K-th swing found (0 = first)")
@click.option("--rig", "rig_path", type=click.Path(dir_okay=False), help="use this rig file instead of the recording's")
@click.option("--model", default=None, metavar="MODEL", help="the base model (default: as `station fit`)")
@click.option("--alpha", type=click.FloatRange(0, 0.5, min_open=True), default=1e-3, show_default=True,
              help="level of each likelihood-ratio test")
@click.option("--json", "as_json", is_flag=True, help="print one JSON object")
def diagnose_cmd(path, t_from, t_to, swing_index, rig_path, model, alpha, as_json) -> None:
    """Show what the model gets wrong, name the cause, extend the model and measure the gain."""
    from ..diagnosis.engine import diagnose
    from ..diagnosis.report import diagnosis_text, diagnosis_to_json
    from ..estimation import select
    from ..io.recording import read_recording
    from ..io.results import enter_marks, fit_to_json, fits_path, read_fits
    from ..io.rigfile import load_rig
    from ..estimation.problem import check_series
    rec = read_recording(_recording_path(path))
    rig = load_rig(rig_path) if rig_path else rec.rig
    stored = fits_path(rec.path)
    marks = enter_marks(read_fits(stored)) if stored.exists() else []
    sel = select(rec.series, t_from, t_to, swing_index, marks, str(rec.path))
    if sel.note:
        click.echo(f"note: {sel.note}", err=True)
    check_series(sel.series)
    say = None if as_json else (lambda msg: click.echo(f"  {msg} ...", err=True))
    d = diagnose(sel.series, rig, model, alpha=alpha, progress=say)
    if as_json:
        click.echo(json.dumps(diagnosis_to_json(d, fit_to_json(d.fit, rig)), indent=1))
    else:
        click.echo(diagnosis_text(d, rig))


@cli.command()
@click.option("--seed", type=int, default=0, show_default=True, help="noise seed")
@click.option("--rerun", "rerun_mode", type=click.Choice(["spawn", "save", "off"]), default="spawn",
              show_default=True, help="stream to a Rerun viewer (falls back to saving an .rrd)")
def demo(seed, rerun_mode) -> None:
    """Simulate the Beaver swing into recordings/, fit it, show the estimates beside the truth.

    The swing follows the rig's exact physics, its 15 kg arms included; the fit is `station fit`'s
    default model (linear+nonlinear-kinematics+arm-dynamics with the rig file's arm mass)."""
    from ..estimation import default_model, fit
    from ..io.presets import load_preset, preset_truth
    from ..io.recording import RecordingWriter, read_recording
    from ..io.stamps import file_stamp
    from ..report import fit_table
    from ..simulation.exact import effect_truth, simulate_exact
    rig = load_preset("beaver")
    truth = preset_truth("beaver")
    effects = {"arm-dynamics": None}    # the rig file's 15 kg arms swing with the aircraft
    series = simulate_exact(rig, truth, effects, seed=seed)
    RECORDINGS.mkdir(exist_ok=True)
    out = RECORDINGS / f"demo-{file_stamp()}-seed{seed}.mcap"
    with RecordingWriter(out, rig, {"driver": "simulation", "source": "preset beaver", "seed": str(seed),
                                    "load_condition": "A", "pitch_attitude_deg": "0", "physics": "exact",
                                    "effects": series.meta.get("effects", "")}) as w:
        w.write_series(series)
    model = default_model(rig)
    click.echo(f"simulated the Beaver swing (exact physics, 15 kg arms): {len(series)} samples at "
               f"{truth.rate:g} /s -> {out}; fitting {model}")
    rec = read_recording(out)
    result = fit(rec.series, rec.rig, model=model, progress=_progress)
    click.echo(fit_table(result, rig, truth=effect_truth(rig, truth, effects)))
    if rerun_mode != "off":
        from ..viz import open_sink
        viz = open_sink(rerun_mode, str(out.with_suffix(".rrd")) if rerun_mode == "save" else None,
                        fallback_path=str(out.with_suffix(".rrd")))
        viz.log_samples(rec.series.t, rec.series.y)
        viz.log_fit(result, rig, 0)
        viz.close()
        click.echo(viz.note or (f"Rerun: saved {viz.path}" if viz.path else "Rerun: streamed to the viewer"))
    _fail_unless_converged(result)
