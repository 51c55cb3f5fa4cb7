"""The fitting commands: simulate, import, fit, diagnose, calibrate, demo (parse, call, print; no physics)."""
from __future__ import annotations

import json
import math
from pathlib import Path

import click

from ..errors import StationError
from .common import read_whole, recording_path, write_new_file
from .live import _rerun_options
from .main import RECORDINGS, cli


def _progress(it) -> None:
    click.echo(f"  iteration: cost {it.cost:.6g}, largest step {it.step:.3g} sigma", err=True)


_recording_path = recording_path


_PARTIAL = click.option("--partial", is_flag=True,
                        help="use what could be read of an unfinished or damaged file (said on stderr)")


def _refuse_breaks(rec, selected) -> None:
    """Say where the recording's time axis breaks (a jump of the device's clock, a reset, a stretch
    without samples: drivers.counters, station.swings.time_breaks), and refuse a selection that
    spans a break: its samples are not on one time axis."""
    from ..swings import time_breaks
    t = rec.series.t
    breaks = time_breaks(t)
    counts = rec.counts
    dropped = counts.get("out_of_order", 0)
    if dropped:
        click.echo(f"note: {rec.path}: the recorder dropped {dropped} sample(s) out of time order", err=True)
    if not breaks.size:
        return
    where = ", ".join(f"{t[i - 1]:.2f} - {t[i]:.2f} s" for i in breaks[:5]) + (", ..." if breaks.size > 5 else "")
    jumps = counts.get("time_jumps", 0)
    why = (f"the device's clock jumped or restarted {jumps} time(s)" if jumps else
           "the device's clock jumped or restarted, or it sent nothing")
    click.echo(f"note: {rec.path}: the time axis breaks {breaks.size} time(s), at t = {where} ({why}); "
               "no swing spans a break", err=True)
    s = selected.t
    for i in breaks:
        if s.size and s[0] <= t[i - 1] and s[-1] >= t[i]:
            raise StationError(f"{rec.path}: the samples selected ({s[0]:.2f} - {s[-1]:.2f} s) span the break "
                               f"in the time axis at t = {t[i - 1]:.2f} - {t[i]:.2f} s; a fit cannot span it: "
                               "choose --from/--to within one part, or --swing K")


_read_whole = read_whole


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
@click.option("--partial", is_flag=True, help="drop the lines that cannot be read (a stray quote), saying which")
@click.option("--load-condition", default="", help="label of the aircraft's load condition (as station record)")
@click.option("--pitch-attitude", type=float, default=None, help="pitch attitude on the rig [deg]")
@click.option("--yaw-attitude", type=float, default=None, help="yaw attitude on the rig [deg]")
def import_(csv_path, rig_path, maps, out, partial, load_condition, pitch_attitude, yaw_attitude) -> None:
    """Import a CSV log (t,p,q,r,ax,ay,az; t = acquisition time) into an MCAP recording."""
    from ..io.importers import import_csv, parse_map
    from ..io.recording import RecordingWriter
    from ..io.rigfile import load_rig
    rig = load_rig(rig_path)
    series = import_csv(csv_path, rig, dict(parse_map(m) for m in maps) or None, partial=partial)
    dropped = series.meta.get("dropped_bad_lines") or []
    if dropped:
        shown = ", ".join(map(str, dropped[:10])) + (", ..." if len(dropped) > 10 else "")
        click.echo(f"warning: {csv_path}: --partial: dropped {len(dropped)} line(s) with a stray quote: "
                   f"line {shown}", err=True)
    out = Path(out) if out else RECORDINGS / (Path(csv_path).stem + ".mcap")
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.exists():
        raise StationError(f"{out}: exists already (recordings are never overwritten; choose -o)")
    attitude = {"load_condition": load_condition,
                "pitch_attitude_deg": "" if pitch_attitude is None else repr(float(pitch_attitude)),
                "yaw_attitude_deg": "" if yaw_attitude is None else repr(float(yaw_attitude))}
    with RecordingWriter(out, rig, {"driver": "csv-import", "source": str(csv_path), **attitude}) as w:
        w.write_series(series)
    click.echo(f"wrote {out}: {len(series)} samples, {series.t[-1] - series.t[0]:.2f} s, "
               f"channels {' '.join(series.present)}")


@cli.command("fit")
@click.argument("path")
@click.argument("more", nargs=-1, metavar="[REC]...")
@click.option("--joint", is_flag=True,
              help="fit PATH and REC... jointly: one configuration, shared r, e, Iy_B, Iz_B, Iyz_B; each swing "
                   "its own initial state and biases (station.cli.inertia)")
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
@click.option("--report", "report_path", type=click.Path(dir_okay=False), metavar="FILE.md",
              help="also write the fit report (statistics, correlations, whiteness, provenance) to FILE.md; "
                   "never replaces a file")
@click.option("--fits-mcap", "fits_mcap", type=click.Path(dir_okay=False), metavar="FILE",
              help="also write the recording's fits (its .fits.json and this one) as an MCAP file for "
                   "Foxglove/Lichtblick, e.g. REC.fits.mcap; never replaces a file")
@_PARTIAL
@_rerun_options(default_help="off; with no viewer reachable, saves REC.fit.rrd beside the recording")
def fit_cmd(path, more, joint, t_from, t_to, rig_path, model, free, fix, as_json, everything, max_iterations,
            swing_index, report_path, fits_mcap, partial, rerun_mode, rerun_target) -> None:
    """Fit a recording (PATH, or `latest` in recordings/) and print the estimates."""
    if joint or more:
        from .inertia import fit_joint_command
        return fit_joint_command((path, *more), joint=joint, rig_path=rig_path, model=model, as_json=as_json,
                                 max_iterations=max_iterations, partial=partial,
                                 unsupported={"--from": t_from, "--to": t_to, "--swing": swing_index,
                                              "--free": free, "--fix": fix, "--report": report_path,
                                              "--fits-mcap": fits_mcap, "--rerun": rerun_mode})
    from ..estimation import FitOptions, fit_swing
    from ..io.results import enter_marks, error_budget, fit_provenance, fit_to_json, fits_path, read_fits
    from ..io.rigfile import load_rig
    from ..report import fit_table
    _check_window(t_from, t_to)
    for out in (report_path, fits_mcap):
        if out is not None and Path(out).exists():
            raise StationError(f"{out}: exists already; never replaced (choose another file)")
    rec = _read_whole(path, partial)
    rig = load_rig(rig_path) if rig_path else rec.rig
    _window_holds_samples(rec, t_from, t_to)
    stored = fits_path(rec.path)
    marks = enter_marks(read_fits(stored)) if stored.exists() else []
    chosen = []

    def said(sel) -> None:
        chosen.append(sel)
        _refuse_breaks(rec, sel.series)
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
    budget = error_budget(result, rig)
    sel = chosen[-1] if chosen else None
    prov = fit_provenance(rec.path, result.t, _window_text(t_from, t_to, swing_index, sel), rig)
    data = fit_to_json(result, rig, budget, prov)
    table = None
    if as_json:
        click.echo(json.dumps(data, indent=1))
    else:
        hint = None
        if budget is not None and not budget.sources and result.converged:
            hint = _tape_hint(result, rig)
        table = fit_table(result, rig, everything=everything, budget=budget, hint=hint)
        click.echo(table)
    if report_path is not None:
        _write_report(report_path, result, rig, budget, data, rec.path, table, everything)
    if fits_mcap is not None:
        _write_fits_mcap(fits_mcap, rec, stored, result, data, sel)
    _show_in_rerun(rerun_mode, rerun_target, rec, ".fit.rrd", result, rig, sel)
    _fail_unless_converged(result)
    _fail_on_mismatch(result, rig, rec.path)


def _show_in_rerun(mode, target, rec, suffix, result, rig, sel, diagnosis=None) -> None:
    """`--rerun MODE`: the recording's samples and the fit (and diagnosis) to Rerun (station.viz.show_fit);
    with no viewer reachable, to the .rrd beside the recording named by suffix. Says where on stderr."""
    if mode in (None, "off"):
        return
    from ..viz import show_fit
    k = sel.swing if sel is not None and sel.swing is not None else 0
    viz = show_fit(mode, target, Path(rec.path).with_suffix(suffix), rec.series, result, rig, k, diagnosis)
    click.echo(f"Rerun: {viz.note}", err=True)


def _check_window(t_from, t_to) -> None:
    """Refuse a reversed or empty --from/--to window in one plain line."""
    if t_from is not None and t_to is not None and not t_to > t_from:
        raise StationError(f"--from {t_from:g} s --to {t_to:g} s: the window is "
                           + ("empty (--to equals --from)" if t_to == t_from else "reversed (--to is before --from)")
                           + "; give --from < --to [s, on the recording's time axis]")


def _window_holds_samples(rec, t_from, t_to) -> None:
    """Refuse a window that lies outside the recording, saying where the recording is."""
    t = rec.series.t
    if not t.size or (t_from is None and t_to is None):
        return
    lo = -math.inf if t_from is None else t_from
    hi = math.inf if t_to is None else t_to
    if not ((t >= lo) & (t <= hi)).any():
        raise StationError(f"{rec.path}: the window {'' if t_from is None else f'--from {t_from:g} '}"
                           f"{'' if t_to is None else f'--to {t_to:g} '}s holds no samples: the recording spans "
                           f"{t[0]:.2f} - {t[-1]:.2f} s")


def _window_text(t_from, t_to, swing_index, sel) -> str:
    """How the fitted window was chosen, for the report's provenance."""
    parts = []
    if swing_index is not None:
        parts.append(f"--swing {swing_index}")
    if t_from is not None or t_to is not None:
        parts.append(f"--from {t_from if t_from is not None else '-'} --to {t_to if t_to is not None else '-'}")
    if not parts:
        parts.append("the swing the detector found" if sel is not None and sel.swing is not None
                     else "the whole record")
    return ", ".join(parts)


def _write_report(report_path, result, rig, budget, data, rec_path, table, everything) -> None:
    """`station fit --report FILE.md`: the table and the report's lines, created exclusively."""
    from ..report import fit_report_markdown, fit_table, report_lines
    if table is None:
        table = fit_table(result, rig, everything=everything, budget=budget)
    text = fit_report_markdown(table, report_lines(data, result.model), f"Fit report: {rec_path}")
    write_new_file(report_path, text, "report")
    click.echo(f"wrote {report_path}", err=True)


def _write_fits_mcap(out, rec, stored, result, data, sel) -> None:
    """`station fit --fits-mcap FILE`: the stored fits and this one, as a companion MCAP."""
    from ..io.fitsmcap import recording_origin_ns, write_fits_mcap
    from ..io.results import read_fits, swing_entry
    entries = list(read_fits(stored)) if stored.exists() else []
    t = result.t
    k = sel.swing if sel is not None and sel.swing is not None else len(entries)
    entries.append(swing_entry(k, float(t[0]), float(t[-1]), "station fit", len(t), status="fitted", fit=data))
    path = write_fits_mcap(rec.path, entries, recording_origin_ns(rec.metadata), out)
    click.echo(f"wrote {path}: {len(entries)} fit(s)", err=True)


def _tape_hint(result, rig):
    """The budget of 1 mm of pendulum-length error, to say what an unstated uncertainty hides."""
    from ..errors import StationError
    from ..estimation.budget import consider
    try:
        return consider(result, rig, {"pendulum_length": 0.001})
    except StationError:
        return None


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
@_PARTIAL
@_rerun_options(default_help="off; with no viewer reachable, saves REC.diagnose.rrd beside the recording")
def diagnose_cmd(path, t_from, t_to, swing_index, rig_path, model, alpha, as_json, partial, rerun_mode,
                 rerun_target) -> None:
    """Show what the model gets wrong, name the cause, extend the model and measure the gain."""
    from ..diagnosis.engine import diagnose
    from ..diagnosis.report import diagnosis_text, diagnosis_to_json
    from ..estimation import select
    from ..io.results import enter_marks, fit_to_json, fits_path, read_fits
    from ..io.rigfile import load_rig
    from ..estimation.problem import check_series
    _check_window(t_from, t_to)
    rec = _read_whole(path, partial)
    rig = load_rig(rig_path) if rig_path else rec.rig
    _window_holds_samples(rec, t_from, t_to)
    stored = fits_path(rec.path)
    marks = enter_marks(read_fits(stored)) if stored.exists() else []
    sel = select(rec.series, t_from, t_to, swing_index, marks, str(rec.path))
    _refuse_breaks(rec, sel.series)
    if sel.note:
        click.echo(f"note: {sel.note}", err=True)
    check_series(sel.series)
    say = None if as_json else (lambda msg: click.echo(f"  {msg} ...", err=True))
    d = diagnose(sel.series, rig, model, alpha=alpha, progress=say)
    if as_json:
        click.echo(json.dumps(diagnosis_to_json(d, fit_to_json(d.fit, rig)), indent=1))
    else:
        click.echo(diagnosis_text(d, rig))
    _show_in_rerun(rerun_mode, rerun_target, rec, ".diagnose.rrd", d.fit, rig, sel, diagnosis=d)


@cli.command("calibrate")
@click.argument("bare_path", metavar="BARE")
@click.argument("weighted_path", metavar="WEIGHTED")
@click.option("--weight", "weight_text", required=True, metavar="MASS@X,Y,Z",
              help="the test weight of WEIGHTED: mass [kg] at X,Y,Z [m] from O in F_B of the bare swing")
@click.option("--rig", "rig_path", type=click.Path(dir_okay=False), help="the bare swing's rig file (default: BARE's)")
@click.option("--model", default=None, metavar="MODEL", help="the base model (default: as `station fit`)")
@click.option("-o", "--out", type=click.Path(dir_okay=False), default="calibrated-rig.toml", show_default=True,
              help="the rig file to write (never replaced)")
@_PARTIAL
def calibrate_cmd(bare_path, weighted_path, weight_text, rig_path, model, out, partial) -> None:
    """Calibrate the pendulum length from a bare swing and one with a known test weight."""
    from ..estimation import select
    from ..estimation.calibration import calibrate, parse_weight
    from ..io.rigfile import dump_rig, load_rig
    weight = parse_weight(weight_text)
    out = Path(out)
    if out.exists():
        raise StationError(f"{out}: exists already (never replaced; choose -o)")
    recs = [_read_whole(p, partial) for p in (bare_path, weighted_path)]
    rig = load_rig(rig_path) if rig_path else recs[0].rig
    series = []
    for rec in recs:
        sel = select(rec.series, where=str(rec.path))
        _refuse_breaks(rec, sel.series)
        if sel.note:
            click.echo(f"note: {sel.note}", err=True)
        series.append(sel.series)
    click.echo(f"calibrating the pendulum length from {recs[0].path} (bare) and {recs[1].path} "
               f"(with {weight}) ...", err=True)
    cal = calibrate(series[0], series[1], rig, weight, model=model, weighted_rig=recs[1].rig)
    for n in cal.notes:
        click.echo(f"note: {n}", err=True)
    if not cal.converged:
        click.echo(f"error: the joint fit did not converge after {cal.iterations} iterations: {cal.reason}",
                   err=True)
        raise click.exceptions.Exit(EXIT_NOT_CONVERGED)
    change = cal.R_o - cal.stated_R_o
    sigma = max(cal.sigma_R_o, cal.sigma_R_o_corrected)
    click.echo(f"pendulum_length: stated {cal.stated_R_o:.6g} m, calibrated {cal.R_o:.6g} +- {sigma:.2g} m "
               f"(change {1e3 * change:+.3f} mm, {change / sigma:+.1f} sigma)")
    if abs(cal.tilt) > 0:
        click.echo(f"the weighted swing hung pitched by {math.degrees(cal.tilt):+.2f} deg")
    for name in ("r", "e", "Iy_B", "Iz_B", "Iyz_B"):
        p = cal.bare.params[name]
        s = cal.bare.sigma.get(name)
        click.echo(f"  bare swing {name:6s} {p.value:12.6g} +- {s:.3g} {p.unit}" if s is not None
                   else f"  bare swing {name:6s} {p.value:12.6g} {p.unit} ({p.status})")
    try:
        with open(out, "x") as f:
            f.write(dump_rig(cal.rig))
    except OSError as e:
        raise StationError(f"{out}: cannot write the calibrated rig file: {e.strerror}") from None
    click.echo(f"wrote {out}: pendulum_length = {cal.R_o:.6g} m, [uncertainty] pendulum_length = {sigma:.2g} m")


@cli.command()
@click.option("--seed", type=int, default=0, show_default=True, help="noise seed")
@click.option("--rerun", "rerun_mode", type=click.Choice(["spawn", "save", "off"]), default="spawn",
              show_default=True, help="stream to a Rerun viewer (falls back to saving an .rrd)")
@click.option("--aircraft", "campaign", is_flag=True,
              help="simulate a campaign at five attitudes into recordings/aircraft-demo-STAMP/ and give the "
                   "aircraft's c.g. and full tensor in F_A beside the truth (station inertia)")
@click.option("--seconds", type=click.FloatRange(10, 120), default=20.0, show_default=True,
              help="with --aircraft: each swing [s]")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default=None,
              help="with --aircraft: the directory for the recordings [default: recordings/aircraft-demo-STAMP]")
def demo(seed, rerun_mode, campaign, seconds, out_dir) -> None:
    """Simulate the Beaver swing into recordings/, fit it, show the estimates beside the truth.

    The swing follows the rig's exact physics, its 15 kg arms included; the fit is `station fit`'s
    default model (linear+nonlinear-kinematics+arm-dynamics with the rig file's arm mass).
    With --aircraft: a test campaign (pitch -5, 0, +5 deg; yaw 45, 90 deg; rig parts and a 50 kg
    test weight), converted to the aircraft's c.g. and tensor in its own axes (docs/aircraft-inertia.md)."""
    if campaign:
        _demo_campaign(seed, seconds, out_dir)
        return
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
    from ..io.results import fit_provenance, fit_to_json, fits_path, swing_entry, write_fits
    t = result.t
    prov = fit_provenance(out, t, "the whole record", rec.rig)
    entry = swing_entry(0, float(t[0]), float(t[-1]), "demo", len(t), status="fitted",
                        fit=fit_to_json(result, rec.rig, None, prov))
    click.echo(f"fits stored in {write_fits(fits_path(out), [entry])} (`station list` shows them)")
    if rerun_mode != "off":
        from ..viz import open_sink
        viz = open_sink(rerun_mode, str(out.with_suffix(".rrd")) if rerun_mode == "save" else None,
                        fallback_path=str(out.with_suffix(".rrd")))
        viz.log_samples(rec.series.t, rec.series.y)
        viz.log_fit(result, rig, 0)
        viz.close()
        click.echo(viz.note or (f"Rerun: saved {viz.path}" if viz.path else "Rerun: streamed to the viewer"))
    _fail_unless_converged(result)


def _demo_campaign(seed: int, seconds: float, out_dir: str | None) -> None:
    """`station demo --aircraft`: write the campaign, convert it, print it beside the truth."""
    from ..aircraft.table import table_text
    from ..aircraft.tensors import COMPONENTS
    from ..aircraft.workflow import SwingInput, aircraft_inertia
    from ..io.aircraftfile import aircraft_of
    from ..io.campaign import demo_truth, write_campaign
    from ..io.recording import read_recording
    from ..io.stamps import file_stamp
    out = Path(out_dir) if out_dir else RECORDINGS / f"aircraft-demo-{file_stamp()}"
    click.echo(f"simulating 5 swings of {seconds:g} s (exact physics, 15 kg arms) into {out}/ ...", err=True)
    paths = write_campaign(out, seconds=seconds, seed=seed, progress=lambda m: click.echo(f"  {m}", err=True))
    items, setup = [], None
    for path in paths:
        rec = read_recording(path)
        meta = rec.metadata.get("station.recording", {})
        setup = setup or aircraft_of(rec.rig.text, str(path))
        att = (float(meta["pitch_attitude_deg"]), float(meta["yaw_attitude_deg"]))
        items.append(SwingInput(name=path.name, load_condition=meta["load_condition"],
                                attachment=setup.attachment(*att, str(path)).name, rig=rec.rig,
                                series=rec.series, nominal_deg=att))
    outcome = aircraft_inertia(items, setup, passes=2, progress=lambda m: click.echo(f"  {m} ...", err=True))
    click.echo(table_text(outcome.results))
    truth = demo_truth()
    got = next(iter(outcome.results.values())).corrected
    click.echo("\nthe aircraft alone (test weight and rig parts removed) against the truth of the simulation:")
    click.echo(f"{'':6s}{'estimate':>14s}{'sigma':>11s}{'truth':>12s}{'error/sigma':>13s}  unit")
    for k in ("x", "y", "z"):
        q = got.cg[k]
        click.echo(f"{k:6s}{q.value:14.4f}{q.sigma:11.2g}{truth[k]:12.4f}{(q.value - truth[k]) / q.sigma:+13.2f}  m")
    for k in COMPONENTS:
        q = got.inertia[k]
        z = (q.value - truth[k]) / q.sigma if q.sigma > 0 else float("nan")
        click.echo(f"{k:6s}{q.value:14.2f}{q.sigma:11.2g}{truth[k]:12.2f}{z:+13.2f}  kg m^2  "
                   f"({got.conditioning.get(k, '')})")
    click.echo(f"\nthe recordings: `station inertia {out}` gives the same table from the files")
