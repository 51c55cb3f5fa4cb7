"""`station inertia` (the aircraft's c.g. and inertia tensor from swings) and `station fit --joint`
(parse, call, print; the conversion is station.aircraft, docs/aircraft-inertia.md)."""
from __future__ import annotations

import json
import math
from pathlib import Path

import click

from ..errors import StationError
from .common import read_whole
from .main import cli


_read = read_whole


def _attitude(meta: dict, key: str, where: str) -> float | None:
    text = (meta.get(key) or "").strip()
    if not text:
        return None
    try:
        value = float(text)
    except ValueError:
        raise StationError(f"{where}: metadata {key} must be a number [deg], found {text!r}") from None
    if not math.isfinite(value):
        raise StationError(f"{where}: metadata {key} must be finite [deg], found {text!r}")
    return value


def _saved_estimate(entries: list, rig, **kw):
    """The SwingEstimate of a recording's first fitted swing in its .fits.json (sigma_total, with
    the correlations the file names; the others, below its threshold, are not stored: taken as 0)."""
    from ..aircraft.conversion import SWING_NAMES
    from ..aircraft.swing import estimate, nominal_dcm
    for e in entries:
        fit = e.get("fit") if e.get("status") == "fitted" else None
        if not isinstance(fit, dict):
            continue
        ps = fit.get("parameters", {})
        if not all(n in ps and ps[n].get("value") is not None for n in SWING_NAMES):
            continue
        sig = {n: (ps[n].get("sigma_total") or ps[n].get("sigma") or 0.0) for n in SWING_NAMES}
        cov = {(n, n): sig[n] ** 2 for n in SWING_NAMES}
        for c in fit.get("identifiability", {}).get("correlated", []):
            a, b = c.get("a"), c.get("b")
            if a in sig and b in sig:
                cov[(a, b)] = float(c["rho"]) * sig[a] * sig[b]
        cr = {n: ps[n]["sigma"] for n in SWING_NAMES if ps[n].get("sigma") is not None}
        return estimate(values={n: ps[n]["value"] for n in SWING_NAMES}, covariance=cov,
                        c_nominal=nominal_dcm(rig), sigma_cr=cr, mass=rig.mass, **kw)
    return None


def _expand(paths) -> list[str]:
    """REC... with each directory replaced by the .mcap recordings in it (sorted)."""
    out = []
    for p in paths:
        d = Path(p)
        if d.is_dir():
            found = sorted(str(f) for f in d.glob("*.mcap") if f.is_file())
            if not found:
                raise StationError(f"{p}: a directory with no .mcap recordings in it")
            out += found
        else:
            out.append(p)
    return out


def campaign_inputs(recordings, rig_path, partial: bool, *, use_saved: bool, saved_note: str):
    """The SwingInputs of REC... (directories expanded), each with its load condition and attitude
    from the metadata and its attachment from the [aircraft] tables (the recording's own rig file, or
    --rig's); returns (items, setup, mass sigma per load condition, recordings, notes).

    use_saved : take a recording's saved .fits.json estimate instead of refitting it
    saved_note : "inertia" (say a saved fit is used) or "report" (say it is not: the report refits)
    """
    from ..aircraft.workflow import SwingInput
    from ..io.aircraftfile import aircraft_of
    from ..io.results import fits_path, read_fits
    from ..io.rigfile import load_rig
    override = None
    if rig_path:
        override = aircraft_of(load_rig(rig_path).text, rig_path)
        if override is None:
            raise StationError(f"{rig_path}: has no [aircraft] tables (docs/rig-file.md, \"Aircraft\")")
    items, recs, notes, setup, mass_sigma = [], [], [], None, {}
    for path in _expand(recordings):
        rec = _read(path, partial)
        where = str(rec.path)
        meta = rec.metadata.get("station.recording", {})
        own = override or aircraft_of(rec.rig.text, f"{where} (rig.toml)")
        if own is None:
            raise StationError(f"{where}: its rig file has no [aircraft] tables (where O lies in F_A, the rig "
                               "parts); give them with --rig RIG (docs/rig-file.md, \"Aircraft\")")
        setup = setup or own
        lc = (meta.get("load_condition") or "").strip() or "A"
        if not (meta.get("load_condition") or "").strip():
            notes.append(f"{where}: no load condition in the metadata; taken as A")
        pitch = _attitude(meta, "pitch_attitude_deg", where)
        yaw = _attitude(meta, "yaw_attitude_deg", where)
        att = setup.attachment(pitch, yaw, where)
        kw = dict(name=rec.path.name, load_condition=lc, attachment=att.name, nominal_deg=(pitch, yaw))
        stored = fits_path(rec.path)
        saved = None
        if stored.exists() and use_saved:
            saved = _saved_estimate(read_fits(stored), rec.rig, **kw)
            if saved is not None:
                notes.append(f"{where}: its saved fit ({stored.name}) is used, not refitted (--refit fits again); "
                             "correlations below the file's threshold are not stored and are taken as 0")
        elif stored.exists() and saved_note == "report":
            notes.append(f"{where}: refitted for the report (its plots need the model's output); its saved fit "
                         f"({stored.name}) is not used: the table equals `station inertia --refit`")
        mass_sigma[lc] = dict(rec.rig.uncertainty).get("mass")
        items.append(SwingInput(rig=rec.rig, series=rec.series, saved=saved, **kw))
        recs.append(rec)
    return items, setup, mass_sigma, recs, notes


@cli.command("inertia")
@click.argument("recordings", nargs=-1, required=True, metavar="REC...|DIR")
@click.option("--json", "as_json", is_flag=True, help="print one JSON object (docs/aircraft-inertia.md)")
@click.option("--rig", "rig_path", type=click.Path(dir_okay=False),
              help="take the [aircraft] tables from this rig file (default: each recording's own rig file)")
@click.option("--refit", is_flag=True, help="fit every recording again, even where its .fits.json holds a fit")
@click.option("--passes", type=click.IntRange(1, 5), default=2, show_default=True,
              help="fit-convert passes: from the second on, each swing is refitted with the roll inertia of the "
                   "converted tensor")
@click.option("--remove-added-air", is_flag=True,
              help="also subtract the rig file's [aircraft.added_air] inertia (an explicit correction step)")
@click.option("--partial", is_flag=True, help="use what could be read of an unfinished or damaged file")
def inertia_cmd(recordings, as_json, rig_path, refit, passes, remove_added_air, partial) -> None:
    """The aircraft's c.g. and inertia tensor in F_A, per load condition, from swings (REC...).

    Each recording is fitted with the default model (or its saved fit is read) and converted with
    its load condition and attitude from the metadata (station record/import --load-condition,
    --pitch-attitude, --yaw-attitude) and the rig file's [aircraft] tables."""
    from ..aircraft.table import reproducibility_text, table_text, to_json
    from ..aircraft.workflow import aircraft_inertia
    items, setup, mass_sigma, _, notes = campaign_inputs(recordings, rig_path, partial,
                                                         use_saved=not refit, saved_note="inertia")
    say = None if as_json else (lambda msg: click.echo(f"  {msg} ...", err=True))
    outcome = aircraft_inertia(items, setup, passes=passes, remove_added_air=remove_added_air, progress=say)
    results = outcome.results
    notes += outcome.notes
    if setup.added_air is not None and not remove_added_air:
        notes.append("the rig file gives [aircraft.added_air]; it is not removed (--remove-added-air removes it)")
    if as_json:
        click.echo(json.dumps(to_json(results, mass_sigma, notes), indent=1, allow_nan=False))
        return
    for n in notes:
        click.echo(f"note: {n}", err=True)
    click.echo(table_text(results))
    click.echo("")
    click.echo(reproducibility_text(results))


def fit_joint_command(paths, *, joint: bool, rig_path, model, as_json: bool, max_iterations, partial: bool,
                      unsupported: dict) -> None:
    """`station fit A B C --joint`: the swings of one configuration fitted with shared r, e, Iy_B,
    Iz_B, Iyz_B (each its own initial state, IMU orientation, biases, damping)."""
    from ..estimation import FitOptions, default_model, fit_joint, select
    from ..io.results import fit_to_json
    from ..io.rigfile import load_rig
    from ..report import fit_table
    if not joint:
        raise StationError(f"{len(paths)} recordings given: fitting several needs --joint (one configuration)")
    given = [k for k, v in unsupported.items() if v not in (None, (), False)]
    if given:
        raise StationError(f"{', '.join(given)}: not available with --joint (each recording's detected swing "
                           "is fitted)")
    if len(paths) < 2:
        raise StationError("--joint needs at least two recordings")
    rig_override = load_rig(rig_path) if rig_path else None
    swings = []
    for p in paths:
        rec = _read(p, partial)
        sel = select(rec.series, where=str(rec.path))
        if sel.note:
            click.echo(f"note: {sel.note}", err=True)
        swings.append((sel.series, rig_override or rec.rig))
    model = model or default_model(swings[0][1])
    if not as_json:
        click.echo(f"fitting {len(paths)} swings jointly ({model}) ...", err=True)
    results = fit_joint(swings, model, options=FitOptions(max_iterations=max_iterations) if max_iterations else None)
    if as_json:
        click.echo(json.dumps({"joint": True, "recordings": [str(p) for p in paths],
                               "fits": [fit_to_json(r, rig) for r, (_, rig) in zip(results, swings)]}, indent=1))
    else:
        for p, r, (_, rig) in zip(paths, results, swings):
            click.echo(f"== {p} (r, e, Iy_B, Iz_B, Iyz_B shared by the {len(paths)} swings)")
            click.echo(fit_table(r, rig))
    if not results[0].converged:
        click.echo(f"error: the joint fit did not converge after {results[0].iterations} iterations: "
                   f"{results[0].reason}", err=True)
        raise click.exceptions.Exit(1)


def _attitudes(specs) -> list[tuple[float, float]]:
    """pitch:-5,0,5 / yaw:0,45,90 / P@Y,P@Y [deg] -> [(pitch, yaw), ...] (union, in order)."""
    out: list[tuple[float, float]] = []
    for spec in specs:
        kind, sep, rest = spec.partition(":")
        try:
            if sep and kind.strip() in ("pitch", "yaw"):
                vals = [float(v) for v in rest.split(",") if v.strip()]
                atts = [(v, 0.0) if kind.strip() == "pitch" else (0.0, v) for v in vals]
            else:
                atts = [tuple(float(x) for x in part.split("@")) for part in spec.split(",")]
                if any(len(a) != 2 for a in atts):
                    raise ValueError
        except ValueError:
            raise StationError(f"--attitudes {spec}: expected pitch:P,P,... or yaw:Y,Y,... or P@Y,P@Y [deg]") from None
        if not atts or any(not all(math.isfinite(x) and -360 <= x <= 360 for x in a) for a in atts):
            raise StationError(f"--attitudes {spec}: expected angles within [-360, 360] deg")
        out += [a for a in atts if a not in out]
    return out


@cli.command("plan")
@click.option("--rig", "rig_path", type=click.Path(dir_okay=False), required=True,
              help="rig file (lengths, arms, resolutions; its [aircraft] parts hang with the aircraft)")
@click.option("--aircraft", "rough_path", type=click.Path(dir_okay=False), required=True,
              help="rough aircraft: mass, c.g., tensor (docs/aircraft-inertia.md)")
@click.option("--attitudes", "specs", multiple=True, required=True, metavar="pitch:P,..|yaw:Y,..|P@Y,..",
              help="proposed attitudes [deg] (repeatable; e.g. pitch:-5,0,5)")
@click.option("--seconds", type=click.FloatRange(5, 600), default=30.0, show_default=True, help="each swing [s]")
@click.option("--repeats", type=click.IntRange(1, 100), default=1, show_default=True, help="swings per attitude")
@click.option("--json", "as_json", is_flag=True, help="print one JSON object")
def plan_cmd(rig_path, rough_path, specs, seconds, repeats, as_json) -> None:
    """Predict the sigma and conditioning a proposed set of swings will give, and suggest a better set."""
    from ..aircraft.plan import plan, suggest
    from ..aircraft.table import TABLE_ORDER
    from ..io.aircraftfile import aircraft_of, parse_rough
    from ..io.files import open_input
    from ..io.presets import preset_truth
    from ..io.rigfile import load_rig
    from ..errors import RigFileError
    rig = load_rig(rig_path)
    with open_input(rough_path, RigFileError, "aircraft file", "a rough aircraft file (.toml)") as f:
        text = f.read().decode("utf-8", errors="replace")
    aircraft, imu, r, e = parse_rough(text, rough_path)
    setup = aircraft_of(rig.text, rig_path)
    parts = () if setup is None else setup.parts + (setup.attachments[0].parts if setup.attachments else ())
    push = preset_truth("beaver").values      # a typical push: the Beaver preset's initial state and damping
    atts = _attitudes(specs)

    def make(a):
        return plan(aircraft, a, rig, parts, push, imu, r=r, e=e, seconds=seconds, rate=20.0, repeats=repeats)

    proposed = make(atts)
    better = suggest(proposed, make) if proposed.undetermined else None
    if as_json:
        def block(p):
            return {"attitudes": [{"pitch": a, "yaw": y} for a, y in p.attitudes],
                    "sigma": {k: {"value": (p.result.cg.get(k) or p.result.inertia.get(k)).sigma,
                                  "unit": "m" if k in "xyz" else "kg m^2"} for k in TABLE_ORDER},
                    "conditioning": dict(p.result.conditioning)}
        click.echo(json.dumps({"proposed": block(proposed), "suggested": None if better is None else block(better),
                               "seconds": seconds, "repeats": repeats}, indent=1))
        return
    click.echo(f"predicted 1-sigma from the information matrix ({repeats} swing(s) of {seconds:g} s per attitude, "
               "a typical push, noise of one resolution):")
    for label, p in (("proposed", proposed), ("suggested", better)):
        if p is None:
            continue
        click.echo(f"  {label}: " + ", ".join(f"pitch {a:g} yaw {y:g}" for a, y in p.attitudes) + " deg")
        cells = []
        for k in TABLE_ORDER:
            q = p.result.cg.get(k) or p.result.inertia.get(k)
            unit = "m" if k in "xyz" else "kg m^2"
            status = p.result.conditioning[k]
            cells.append(f"    {k:4s} {'-' if q.sigma is None else format(q.sigma, '.3g'):>10s} {unit:7s} {status}")
        click.echo("\n".join(cells))
    if proposed.undetermined and better is None:
        click.echo("no candidate set of yaw attitudes determines every component")
    elif proposed.undetermined:
        left = ", ".join(f"{k} {proposed.result.conditioning[k]}" for k in proposed.undetermined)
        click.echo(f"the proposed swings leave {left}; the suggested set, with yaw attitudes (the paper's "
                   "suggestion 3), determines every component")
