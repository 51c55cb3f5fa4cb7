"""The hand-in report of a test campaign: one self-contained HTML page (`station report REC... -o FILE`).

What a flight-test engineer hands in, in this order:

    1. the aircraft's c.g. and inertia tensor in F_A per load condition, raw and corrected for the
       test weights, with 1 sigma (the paper's Table 1 layout, the numbers of `station inertia --json`)
    2. the conditioning: each component's status and the design's relative singular values (eq. 10)
    3. the rig and the aircraft data: the rig file's values, the rig parts, attachments (O in F_A),
       test weights and added air of its [aircraft] tables
    4. the swings: stated and estimated attitude, each swing's own c.g.
    5. per swing: the recorded signals (the fitted window shaded), the measured and modelled outputs
       with the residuals, the fitted parameters with sigma, and the diagnosis of the residuals
       (station.diagnosis.residuals: level against resolution, Ljung-Box whiteness, spectral lines
       located among the rig's modes, eq. (5))
    6. the reproducibility over the swings of one configuration beside the Cramer-Rao sigma (Fig. 6)

Self-contained: the figures are matplotlib figures (Agg, no display, no JavaScript) embedded as
base64 PNG data URIs, the style sheet is inline; the page loads nothing from the network or the disk.
Every number carries its unit. Pure text out: the CLI writes the file.
"""
from __future__ import annotations

import base64
import html
import io
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from ..aircraft.setup import AircraftSetup
from ..diagnosis.residuals import ResidualReport
from ..estimation import FitResult
from ..rig import UNCERTAIN, Rig
from ..series import CHANNEL_UNITS, CHANNELS, ImuSeries

FIGURE_DPI = 96
"""[dots per inch] of the embedded PNG figures (a 10 in wide figure is 960 px)."""
COMPONENT_LABELS = {"x": "c.g. x", "y": "c.g. y", "z": "c.g. z", "Ixx": "Ix", "Iyy": "Iy", "Izz": "Iz",
                    "Iyz": "Iyz", "Ixy": "Ixy", "Ixz": "Ixz"}
"""The paper's Table 1 column names for the JSON's component names."""
TABLE_ORDER = ("x", "y", "z", "Ixx", "Iyy", "Izz", "Iyz", "Ixy", "Ixz")
"""The paper's Table 1 column order (as station.aircraft.table.TABLE_ORDER)."""
SECTIONS = ("Aircraft mass properties", "Conditioning", "Rig and aircraft data", "Swings",
            "Reproducibility over swings", "Notes")
"""The headings of the page's sections (the per-swing sections follow "Swings")."""

_CSS = """
body { font-family: 'DejaVu Sans', Arial, sans-serif; font-size: 14px; color: #111; margin: 20px 24px;
       max-width: 1230px; }
h1 { font-size: 24px; border-bottom: 2px solid #333; padding-bottom: 4px; }
h2 { font-size: 19px; border-bottom: 1px solid #999; margin-top: 28px; }
h3 { font-size: 16px; margin-top: 22px; }
table { border-collapse: collapse; margin: 8px 0 12px 0; }
th, td { border: 1px solid #bbb; padding: 3px 6px; font-size: 13px; text-align: right; white-space: nowrap; }
th { background: #eee; }
td.l, th.l { text-align: left; }
td.w, th.w { text-align: left; white-space: normal; min-width: 300px; }
.poor { font-weight: bold; }
.meta { color: #444; }
figure { margin: 10px 0; }
figcaption { color: #444; font-size: 13px; }
img { max-width: 100%; }
pre { background: #f4f4f4; padding: 6px; font-size: 12px; white-space: pre-wrap; }
"""


@dataclass(frozen=True)
class SwingPage:
    """What the report shows of one swing.

    name : the recording's name;  load_condition, attachment : its labels
    nominal_deg : stated (pitch, yaw) [deg] (None where not stated)
    rig : its rig file's values;  series : the whole recording (F_M) [s, rad/s, m/s^2]
    fit : the fit the table rests on (t, y_meas, y_model, residuals over the fitted window)
    fit_json : its JSON (station.io.results.fit_to_json: parameters with sigma and unit)
    residuals : the diagnosis of its residuals (station.diagnosis.analyse_fit)
    """

    name: str
    load_condition: str
    attachment: str
    nominal_deg: tuple[float | None, float | None]
    rig: Rig
    series: ImuSeries
    fit: FitResult
    fit_json: Mapping[str, Any]
    residuals: ResidualReport


# --------------------------------------------------------------------------- formatting

def _e(text: object) -> str:
    return html.escape(str(text), quote=True)


def _decimals(sigma: float) -> int:
    """Decimals that show sigma to two significant figures (0 for sigma >= 10)."""
    return int(min(9, max(0, 1 - math.floor(math.log10(sigma)))))


def fmt_quantity(value: float | None, sigma: float | None, unit: str) -> str:
    """"value ± sigma unit", the value to sigma's second significant figure; "not determined" for None."""
    if value is None:
        return "not determined"
    if sigma is None or not math.isfinite(sigma) or sigma <= 0:
        return f"{value:.6g} {unit}"
    d = _decimals(sigma)
    return f"{value:.{d}f} ± {sigma:.2g} {unit}"


def _num(value: float | None, unit: str, spec: str = ".6g") -> str:
    return "–" if value is None or not math.isfinite(value) else f"{value:{spec}} {unit}"


_LEFT = ' class="l"'
_WRAP = ' class="w"'


def _table(head: Sequence[str], rows: Sequence[Sequence[str]], left: int = 1, wrap_last: bool = False) -> str:
    """An HTML table; the first `left` columns left-aligned (and the last, wrapped, if wrap_last);
    cells are escaped here."""
    def cells(tag, row):
        return "".join(f"<{tag}{_WRAP if wrap_last and i == len(row) - 1 else _LEFT if i < left else ''}>"
                       f"{_e(c)}</{tag}>" for i, c in enumerate(row))
    body = "".join(f"<tr>{cells('td', r)}</tr>" for r in rows)
    return f"<table><tr>{cells('th', head)}</tr>{body}</table>"


def _figure(fig, caption: str, alt: str) -> str:
    """A matplotlib Figure as an embedded PNG (data URI) with its caption."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=FIGURE_DPI)
    data = base64.b64encode(buf.getvalue()).decode("ascii")
    return (f'<figure><img alt="{_e(alt)}" src="data:image/png;base64,{data}">'
            f"<figcaption>{_e(caption)}</figcaption></figure>")


def _new_figure(width: float, height: float):
    from matplotlib.figure import Figure     # no pyplot: no global state, no display backend (Agg canvas)
    return Figure(figsize=(width, height), layout="constrained")


# --------------------------------------------------------------------------- figures

def signals_figure(series: ImuSeries, window: tuple[float, float], name: str) -> str:
    """The recorded six channels over the whole recording, the fitted window shaded."""
    fig = _new_figure(10.0, 6.0)
    axes = fig.subplots(3, 2, sharex=True)
    for j, c in enumerate(CHANNELS):
        ax = axes[j % 3, j // 3]
        ax.axvspan(*window, color="0.9", label="fitted window")
        ax.plot(series.t, series.y[:, j], lw=0.8, color="C0")
        ax.set_ylabel(f"{c} [{CHANNEL_UNITS[c]}]")
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(f"{name}: recorded signals in F_M (fitted window shaded)", fontsize=11)
    return _figure(fig, f"{name}: the recorded rates p, q, r [rad/s] and specific forces ax, ay, az [m/s^2] "
                        f"over time [s]; grey: the window fitted ({window[0]:.2f} - {window[1]:.2f} s).",
                   f"signals of {name}")


def fit_figure(fit: FitResult, rig: Rig, name: str) -> str:
    """Per channel the measured and modelled outputs (left) and the residuals with +-1 resolution (right)."""
    fig = _new_figure(10.0, 9.0)
    axes = fig.subplots(6, 2, sharex=True)
    for j, c in enumerate(CHANNELS):
        unit = CHANNEL_UNITS[c]
        left, right = axes[j]
        left.plot(fit.t, fit.y_meas[:, j], ".", ms=2.0, color="C0", label="measured")
        left.plot(fit.t, fit.y_model[:, j], lw=1.0, color="C1", label="model")
        left.set_ylabel(f"{c} [{unit}]")
        res = fit.residuals[:, j]
        right.axhspan(-rig.resolution[j], rig.resolution[j], color="0.88", label="±1 resolution")
        right.plot(fit.t, res, lw=0.7, color="C3")
        right.set_ylabel(f"{c} residual [{unit}]")
        for ax in (left, right):
            ax.grid(alpha=0.3)
        if j == 0:
            left.legend(loc="upper right", fontsize=8)
            right.legend(loc="upper right", fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(f"{name}: fit ({fit.model}) and residuals", fontsize=11)
    return _figure(fig, f"{name}: left, measured (dots) and modelled (line) outputs of the fitted model "
                        f"{fit.model}; right, residual = measured - model, grey band ±1 channel resolution "
                        "[rad/s, m/s^2] over time [s].", f"fit and residuals of {name}")


def conditioning_figure(singular_values: Mapping[str, Sequence[float]]) -> str:
    """The relative singular values of each load condition's normalised whitened design (eq. 10)."""
    fig = _new_figure(6.0, 2.8)
    ax = fig.subplots()
    n = len(singular_values)
    for k, (lc, sv) in enumerate(singular_values.items()):
        idx = np.arange(1, len(sv) + 1) + (k - (n - 1) / 2) * 0.8 / max(n, 1)
        ax.bar(idx, sv, width=0.8 / max(n, 1), label=f"load condition {lc}", color=f"C{k}")
    ax.set_yscale("log")
    ax.set_xlabel("singular value index [-]")
    ax.set_ylabel("relative singular value [-]")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    return _figure(fig, "Relative singular values [-] of the normalised whitened design of the weighted "
                        "least-squares combination (eq. 10): a small one marks a direction the swings do "
                        "not determine.", "singular values of the design")


def reproducibility_figure(lc: str, attachment: str, params: Mapping[str, Mapping[str, Any]]) -> str:
    """Each swing's estimate with its Cramer-Rao sigma, the mean and the +-1 scatter band (Fig. 6)."""
    names = list(params)
    fig = _new_figure(10.0, 2.4)
    axes = np.atleast_1d(fig.subplots(1, len(names)))
    for ax, p in zip(axes, names):
        s = params[p]
        vals = [w["value"] for w in s["swings"]]
        sig = [w["sigma"] or 0.0 for w in s["swings"]]
        k = np.arange(1, len(vals) + 1)
        if s.get("scatter"):
            ax.axhspan(s["mean"] - s["scatter"], s["mean"] + s["scatter"], color="0.88")
        ax.axhline(s["mean"], color="0.4", lw=0.8)
        ax.errorbar(k, vals, yerr=sig, fmt="o", color="C0", capsize=3)
        ax.set_xticks(k)
        ax.set_xlabel("swing [-]")
        ax.set_ylabel(f"{p} [{s['unit']}]")
        ax.set_xlim(0.5, len(vals) + 0.5)
        ax.grid(alpha=0.3)
    fig.suptitle(f"load condition {lc}, attachment {attachment}", fontsize=10)
    return _figure(fig, f"Load condition {lc}, attachment {attachment}: each swing's estimate with its "
                        "Cramer-Rao 1 sigma (error bars), the mean (line) and ±1 standard deviation over the "
                        "swings (grey band), in each parameter's unit.", f"reproducibility {lc} {attachment}")


# --------------------------------------------------------------------------- sections

def inertia_section(inertia: Mapping[str, Any]) -> str:
    """The Table 1 content from the `station inertia --json` object (its numbers, unchanged), one
    column per load condition row of the paper's table (raw, corrected, air removed), one row per
    component in the paper's order."""
    cols = []
    air = inertia.get("added_air_removed") or {}
    for name, lc in inertia["load_conditions"].items():
        cols.append((name, lc))
        if lc["corrected"]["mass"]["value"] != lc["mass"]["value"]:
            cols.append((f"{name}-corrected", lc["corrected"]))
        if name in air:
            cols.append((f"{name}-air removed", air[name]))
    rows = [["mass"] + [fmt_quantity(b["mass"]["value"], b["mass"]["sigma"], b["mass"]["unit"]) for _, b in cols]]
    for k in TABLE_ORDER:
        qs = [b["cg"][k] if k in b["cg"] else b["inertia"][k] for _, b in cols]
        rows.append([COMPONENT_LABELS[k]] + [fmt_quantity(q["value"], q["sigma"], q["unit"]) for q in qs])
    return (f"<h2>{SECTIONS[0]}</h2><p>The aircraft's c.g. in F_A from the aircraft datum [m]; moments and "
            "products of inertia about the aircraft's own c.g., F_A axes [kg m^2]; ± 1 sigma (the paper's "
            "Table 1, one column per row of it). <i>-corrected</i>: the test weights removed. The numbers are "
            "those of <code>station inertia --json</code> for the same recordings.</p>"
            + _table(["load condition"] + [n for n, _ in cols], rows))


def conditioning_section(inertia: Mapping[str, Any]) -> str:
    """Each component's status per load condition, and the singular values' figure."""
    head = ["load condition"] + [COMPONENT_LABELS[k] for k in TABLE_ORDER]
    rows, bad = [], []
    for name, lc in inertia["load_conditions"].items():
        cond = lc["conditioning"]
        rows.append([name] + [cond.get(k, "–") for k in TABLE_ORDER])
        bad += [f"{name}: {COMPONENT_LABELS[k]} {v}" for k, v in cond.items() if v != "determined"]
    verdict = ("<p>Every component is determined by the chosen swings.</p>" if not bad else
               f"<p class=\"poor\">The chosen swings leave {_e('; '.join(bad))} (swings at other yaw attitudes "
               "determine them: <code>station plan</code>).</p>")
    sv = inertia.get("singular_values") or {}
    fig = conditioning_figure(sv) if any(len(v) for v in sv.values()) else ""
    return f"<h2>{SECTIONS[1]}</h2>" + verdict + _table(head, rows) + fig


def _items_table(items, what: str) -> str:
    if not items:
        return f"<p>No {_e(what)}.</p>"
    rows = [[k.name, _num(k.mass, "kg", ".2f"), ", ".join(f"{v:.3f}" for v in k.cg) + " m",
             ", ".join(f"{v:.2f}" for v in k.inertia) + " kg m^2"] for k in items]
    return _table([what, "mass", "c.g. x, y, z in F_A", "Ixx, Iyy, Izz, Ixy, Ixz, Iyz about its c.g."], rows)


def rig_section(rigs: Sequence[tuple[str, Rig]], setup: AircraftSetup) -> str:
    """The rig file's values (per swing where they differ: mass, IMU) and the [aircraft] tables."""
    first = rigs[0][1]
    rows = [["R_o, arm length between hinge lines", _num(first.pendulum_length, "m", ".4f")],
            ["d, half the distance between the arms", _num(first.half_separation, "m", ".4f")],
            ["arm mass (each)", _num(first.arm_mass, "kg", ".3f") if first.arm_mass is not None else "not given"],
            ["anti-aliasing filter delay", _num(first.filter_delay, "s", ".4f")],
            ["resolution p, q, r", ", ".join(f"{v:.3g}" for v in first.resolution[:3]) + " rad/s"],
            ["resolution ax, ay, az", ", ".join(f"{v:.3g}" for v in first.resolution[3:]) + " m/s^2"]]
    for key, sigma in first.uncertainty:
        unit = UNCERTAIN.get(key, ("", ""))[0]
        rows.append([f"stated 1 sigma of {key}", _num(sigma, unit, ".3g")])
    per = [[n, _num(r.mass, "kg", ".2f"), ", ".join(f"{v:.3f}" for v in r.imu_position) + " m",
            ", ".join(f"{v:.2f}" for v in r.imu_orientation_deg) + " deg",
            Path(r.source).name if r.source else "–"] for n, r in rigs]
    out = [f"<h2>{SECTIONS[2]}</h2><h3>Rig</h3>", _table(["quantity", "value"], rows),
           "<p>Per swing (the rig file each recording carries):</p>",
           _table(["swing", "suspended mass m", "IMU x_M, y_M, z_M from O (F_B)", "IMU psi_M, theta_M, phi_M",
                   "rig file"], per),
           f"<h3>Aircraft{': ' + _e(setup.name) if setup.name else ''}</h3>",
           "<p>Rig parts hanging in every attachment:</p>", _items_table(setup.parts, "rig part")]
    att = [[a.name, _num(a.pitch_deg, "deg", ".2f"), _num(a.yaw_deg, "deg", ".2f"),
            ", ".join(f"{v:.4f}" for v in a.origin) + " m", ", ".join(p.name for p in a.parts) or "–"]
           for a in setup.attachments]
    out += ["<p>Attachments (where the knife-edge point O lies in F_A):</p>",
            _table(["attachment", "pitch", "yaw", "O in F_A (x, y, z)", "parts of this attachment"], att)]
    for lc, weights in setup.test_weights.items():
        out += [f"<p>Test weights of load condition {_e(lc)}:</p>", _items_table(weights, "test weight")]
    if not setup.test_weights:
        out.append("<p>No test weights.</p>")
    if setup.added_air is not None:
        a = setup.added_air
        out += [f"<p>Added air inertia (user-given{', ' + _e(a.source) if a.source else ''}), about the "
                "aircraft's c.g., F_A axes:</p>",
                _table(["", "Ixx", "Iyy", "Izz", "Ixy", "Ixz", "Iyz"],
                       [["value"] + [f"{v:.2f} kg m^2" for v in a.inertia],
                        ["1 sigma"] + [f"{v:.2f} kg m^2" for v in a.sigma]])]
    return "".join(out)


def swings_section(inertia: Mapping[str, Any], pages: Sequence[SwingPage]) -> str:
    """The swings: stated and estimated attitude, and each swing's own c.g. in F_A."""
    by_name = {s["name"]: s for s in inertia.get("swings", [])}
    rows = []
    for p in pages:
        s = by_name.get(p.name)
        att = s["attitude_deg"] if s else {}
        cg = s["cg"] if s else {}
        stated = ", ".join("–" if v is None else f"{v:.2f}" for v in p.nominal_deg) + " deg"
        est = ", ".join("–" if att.get(k) is None else f"{att[k]:.3f}" for k in ("theta", "psi", "phi")) + " deg"
        rows.append([p.name, p.load_condition, p.attachment, stated, est]
                    + [fmt_quantity(cg[k]["value"], cg[k]["sigma"], "m") if k in cg else "–" for k in "xyz"])
    return (f"<h2>{SECTIONS[3]}</h2><p>Each swing converted alone: its attitude and the aircraft's c.g. in F_A "
            "from it (± 1 sigma).</p>" + _table(
        ["swing", "load condition", "attachment", "stated pitch, yaw", "estimated θ_A, ψ_A, φ_A",
         "c.g. x", "c.g. y", "c.g. z"], rows, left=3))


def diagnosis_table(rep: ResidualReport) -> str:
    """Per channel: RMS against resolution, whiteness, spectral lines and where they lie."""
    rows = []
    for c in rep.channels:
        if not c.present:
            rows.append([c.channel, "absent", "", "", "", "", ""])
            continue
        wh = c.whiteness
        lines = "; ".join(f"{pk.frequency:.3f} Hz ({pk.location.label}, {pk.amplitude:.2g} {c.unit})"
                          for pk in c.peaks) or "none"
        rows.append([c.channel, f"{c.rms:.3g} {c.unit}", f"{c.resolution:.3g} {c.unit}", f"{c.rms_ratio:.2f}",
                     "–" if wh is None else f"{wh.p_value:.2g}", "yes" if c.white else "no", lines])
    verdict = ("<p>The residuals are white and at the instrument's level on every channel: nothing left for "
               "the model to explain.</p>" if rep.at_noise_level else
               "<p>What the residuals say the model gets wrong:</p><ul>"
               + "".join(f"<li>{_e(f.channel)}: {_e(f.text)}</li>" for f in rep.findings) + "</ul>")
    return _table(["channel", "residual RMS", "resolution", "RMS / resolution [-]", "Ljung-Box p [-]", "white",
                   "spectral lines (where among the modes)"], rows, wrap_last=True) + verdict


def swing_section(p: SwingPage) -> str:
    """One swing: fit summary, parameters, signals, fit and residual plots, diagnosis."""
    fit, fj = p.fit, p.fit_json
    rows = []
    for name, q in fj.get("parameters", {}).items():
        if q.get("status") not in ("free", "derived"):
            continue
        rows.append([name, _num(q.get("value"), q.get("unit", ""), ".6g"), _num(q.get("sigma"), q.get("unit", ""), ".2g"),
                     _num(q.get("sigma_total"), q.get("unit", ""), ".2g"), q.get("status", "")])
    window = (float(fit.t[0]), float(fit.t[-1]))
    head = (f"<h3 id=\"swing-{_e(p.name)}\">Swing {_e(p.name)}</h3><p class=\"meta\">load condition "
            f"{_e(p.load_condition)}, attachment {_e(p.attachment)}; model {_e(fit.model)}; "
            f"{'converged' if fit.converged else 'not converged'} after {fit.iterations} iterations "
            f"({_e(fit.reason)}); fitted {window[0]:.2f} - {window[1]:.2f} s, {fit.t.size} samples.</p>")
    warn = "".join(f"<p class=\"poor\">warning: {_e(w)}</p>" for w in fit.warnings)
    return (head + warn + signals_figure(p.series, window, p.name) + fit_figure(fit, p.rig, p.name)
            + "<p>Fitted parameters (sigma: Cramer-Rao bound; total: with the rig file's stated input "
              "uncertainties):</p>" + _table(["parameter", "value", "sigma", "sigma total", "status"], rows)
            + "<p>Diagnosis of the residuals (station diagnose's residual analysis; lines located among the "
              "rig's modes):</p>" + diagnosis_table(p.residuals))


def reproducibility_section(inertia: Mapping[str, Any]) -> str:
    """Per configuration with two or more swings: the table and Fig. 6."""
    out = [f"<h2>{SECTIONS[4]}</h2>"]
    shown = False
    for lc, atts in (inertia.get("reproducibility") or {}).items():
        for att, params in atts.items():
            first = next(iter(params.values()), None)
            if first is None or len(first["swings"]) < 2:
                continue
            shown = True
            rows = [[w["name"]] + [fmt_quantity(params[p]["swings"][i]["value"], params[p]["swings"][i]["sigma"],
                                                params[p]["unit"]) for p in params]
                    for i, w in enumerate(first["swings"])]
            rows.append(["mean"] + [_num(s["mean"], s["unit"], ".6g") for s in params.values()])
            rows.append(["scatter (std over swings)"] + [_num(s["scatter"], s["unit"], ".2g") for s in params.values()])
            out += [f"<h3>Load condition {_e(lc)}, attachment {_e(att)}</h3>",
                    _table(["swing"] + list(params), rows), reproducibility_figure(lc, att, params)]
    if not shown:
        out.append("<p>No configuration (load condition and attachment) was swung more than once.</p>")
    return "".join(out)


def html_report(inertia: Mapping[str, Any], setup: AircraftSetup, pages: Sequence[SwingPage],
                notes: Sequence[str] = (), title: str = "", created: str = "") -> str:
    """The whole page (module docstring).

    inertia : the `station inertia --json` object of these swings (station.aircraft.table.to_json)
    setup : the [aircraft] tables the conversion used;  pages : one SwingPage per swing, in order
    notes : lines for the reader;  created : when the report was made (e.g. "2026-12-18 09:00 UTC")
    """
    title = title or ("Aircraft mass properties" + (f": {setup.name}" if setup.name else "")
                      + ", from bifilar-pendulum swings")
    recs = ", ".join(p.name for p in pages)
    parts = [f"<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>{_e(title)}</title>",
             f"<style>{_CSS}</style></head><body><h1>{_e(title)}</h1>",
             f"<p class=\"meta\">station {__version__}; {len(pages)} swing(s): {_e(recs)}"
             f"{'; created ' + _e(created) if created else ''}. SI units; frames F_A (aircraft datum), "
             "F_B (rig), F_M (IMU).</p>",
             inertia_section(inertia), conditioning_section(inertia), rig_section([(p.name, p.rig) for p in pages], setup),
             swings_section(inertia, pages)]
    parts += [swing_section(p) for p in pages]
    parts.append(reproducibility_section(inertia))
    all_notes = list(notes) + list(inertia.get("notes", []))
    parts.append(f"<h2>{SECTIONS[5]}</h2>" + ("<ul>" + "".join(f"<li>{_e(n)}</li>" for n in all_notes) + "</ul>"
                                              if all_notes else "<p>None.</p>"))
    parts.append("</body></html>")
    return "\n".join(parts)
