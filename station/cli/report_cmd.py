"""`station report REC... -o REPORT.html`: the campaign's hand-in page (parse, call, write; the page is
station.io.htmlreport, the conversion station.aircraft, docs/aircraft-inertia.md "The HTML report")."""
from __future__ import annotations

from datetime import datetime, timezone
from pathlib import Path

import click

from ..errors import StationError
from .common import write_new_file
from .inertia import campaign_inputs
from .main import cli


def _inputs(recordings, rig_path, partial: bool):
    """The SwingInputs of the recordings (as `station inertia --refit` reads them), the [aircraft]
    setup, the mass sigma per load condition, the recordings and notes."""
    return campaign_inputs(recordings, rig_path, partial, use_saved=False, saved_note="report")


@cli.command("report")
@click.argument("recordings", nargs=-1, required=True, metavar="REC...|DIR")
@click.option("-o", "--output", "out_path", required=True, type=click.Path(dir_okay=False), metavar="REPORT.html",
              help="the HTML page to write (created; an existing file is never replaced)")
@click.option("--rig", "rig_path", type=click.Path(dir_okay=False),
              help="take the [aircraft] tables from this rig file (default: each recording's own rig file)")
@click.option("--passes", type=click.IntRange(1, 5), default=2, show_default=True,
              help="fit-convert passes, as `station inertia --passes`")
@click.option("--remove-added-air", is_flag=True,
              help="also subtract the rig file's [aircraft.added_air] inertia (its own rows)")
@click.option("--partial", is_flag=True, help="use what could be read of an unfinished or damaged file")
def report_cmd(recordings, out_path, rig_path, passes, remove_added_air, partial) -> None:
    """One self-contained HTML page of a campaign (REC...): the aircraft's c.g. and tensor with sigma,
    the conditioning, the rig and aircraft data, per swing the signals, fit, residuals and diagnosis,
    and the reproducibility over swings. Every recording is fitted (as `station inertia --refit`)."""
    from ..aircraft.table import to_json
    from ..aircraft.workflow import aircraft_inertia
    from ..diagnosis import analyse_fit
    from ..io.htmlreport import SwingPage, html_report
    from ..io.results import fit_to_json
    out = Path(out_path)
    if out.exists():
        raise StationError(f"{out}: exists already; never replaced (choose another file)")
    items, setup, mass_sigma, recs, notes = _inputs(recordings, rig_path, partial)
    outcome = aircraft_inertia(items, setup, passes=passes, remove_added_air=remove_added_air,
                               progress=lambda msg: click.echo(f"  {msg} ...", err=True))
    notes += outcome.notes
    if setup.added_air is not None and not remove_added_air:
        notes.append("the rig file gives [aircraft.added_air]; it is not removed (--remove-added-air removes it)")
    inertia = to_json(outcome.results, mass_sigma, notes)
    click.echo("  drawing the figures ...", err=True)
    pages = []
    for it, rec, res in zip(items, recs, outcome.fits):
        try:
            diagnosis = analyse_fit(res, it.rig)
        except ValueError as e:   # no four oscillatory modes at the fitted values: no lines to locate
            raise StationError(f"{it.name}: cannot analyse the residuals: {e}") from None
        pages.append(SwingPage(name=it.name, load_condition=it.load_condition, attachment=it.attachment,
                               nominal_deg=it.nominal_deg, rig=it.rig, series=rec.series, fit=res,
                               fit_json=fit_to_json(res, it.rig), residuals=diagnosis))
    text = html_report(inertia, setup, pages, created=f"{datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC")
    write_new_file(out, text, "report")
    click.echo(f"wrote {out} ({len(text.encode('utf-8')) / 1e6:.1f} MB, {len(pages)} swing(s))", err=True)
