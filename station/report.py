"""Fit results for people: one table of estimates, rendered as plain text (the CLI) or markdown (Rerun).

Angles are shown in degrees here (SI radians inside). The estimator fits a small rotation
rho = (rho_x_M, rho_y_M, rho_z_M) [rad] of F_M about its own axes applied to the rig file's nominal
orientation; psi_M, theta_M, phi_M [deg] are the yaw-pitch-roll angles of the result
(station.estimation.derived). The JSON form is station.io.results.fit_to_json.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .estimation import FitResult
from .estimation.derived import derived_angles
from .params import FREE
from .rig import Rig
from .series import CHANNEL_UNITS, CHANNELS


@dataclass(frozen=True)
class Row:
    """One estimate: value and sigmas in `unit`; status free/fixed/excluded (with reason) or derived."""

    name: str
    value: float
    sigma: float | None
    sigma_corrected: float | None
    unit: str
    status: str
    reason: str = ""


def estimate_rows(result: FitResult, rig: Rig, everything: bool = False) -> list[Row]:
    """The free parameters (every parameter if `everything`), then psi_M, theta_M, phi_M [deg]."""
    rows = [Row(p.name, p.value, result.sigma.get(p.name), result.sigma_corrected.get(p.name), p.unit,
                p.status, p.reason)
            for p in result.params if everything or p.status == FREE]
    rows += [Row(n, d["value"], d["sigma"], d["sigma_corrected"], d["unit"], d["status"])
             for n, d in derived_angles(result, rig).items()]
    return rows


def _fmt(x: float | None, w: int = 12) -> str:
    return f"{'-':>{w}s}" if x is None else f"{x:{w}.6g}"


def _sig(x: float | None) -> str:
    return f"{'-':>10s}" if x is None else f"{x:10.3g}"


def status_line(result: FitResult) -> str:
    """converged (or NOT) after N iterations (reason); model NAME."""
    status = "converged" if result.converged else "NOT converged"
    return f"{status} after {result.iterations} iterations ({result.reason}); model {result.model}"


def fit_table(result: FitResult, rig: Rig, truth: dict[str, float] | None = None,
              everything: bool = False) -> str:
    """A plain-text table of estimates (sigma, corrected sigma, percent), residual RMS and warnings."""
    lines = []
    head = f"{'parameter':12s} {'estimate':>12s} {'sigma':>10s} {'sigma_c':>10s} {'sigma %':>8s}  {'unit':7s}"
    if truth:
        head += f" {'truth':>12s} {'err/sigma':>9s}"
    lines.append(head)
    lines.append("-" * len(head))
    rows = estimate_rows(result, rig, everything)
    for r in (r for r in rows if r.status != "derived"):
        pct = f"{100 * r.sigma / abs(r.value):7.3f}%" if r.sigma is not None and r.value != 0 else f"{'':8s}"
        row = f"{r.name:12s} {_fmt(r.value)} {_sig(r.sigma)} {_sig(r.sigma_corrected)} {pct}  {r.unit:7s}"
        if r.status != FREE:
            row += f" [{r.status}: {r.reason}]" if not truth else ""
        if truth and r.name in truth:
            tv = truth[r.name]
            z = (r.value - tv) / r.sigma if r.sigma else float("nan")
            row += f" {_fmt(tv)} {z:+9.2f}"
        lines.append(row)
    for r in (r for r in rows if r.status == "derived"):
        lines.append(f"{r.name:12s} {_fmt(r.value)} {_sig(r.sigma)} {'':>10s} {'':8s}  {r.unit:7s}"
                     " (derived from rho)")
    lines.append("")
    lines.append(f"{'channel':8s} {'residual RMS':>13s} {'resolution':>11s} {'ratio':>7s}  unit")
    for j, c in enumerate(CHANNELS):
        rms = result.residual_rms.get(c, float("nan"))
        if not math.isfinite(rms):
            lines.append(f"{c:8s} {'absent':>13s}")
            continue
        res = rig.resolution[j]
        lines.append(f"{c:8s} {rms:13.4g} {res:11.4g} {rms / res:7.2f}  {CHANNEL_UNITS[c]}")
    lines.append("")
    lines.append(status_line(result))
    for w in result.warnings:
        lines.append(f"warning: {w}")
    return "\n".join(lines)


def _md(x: float | None, spec: str = ".3g") -> str:
    return "" if x is None or not math.isfinite(x) else format(x, spec)


def fit_markdown(result: FitResult, rig: Rig, title: str) -> str:
    """The same estimates as `fit_table` (every parameter) as markdown, for the Rerun viewer."""
    lines = [f"### {title}", "", status_line(result), "",
             "| parameter | value | sigma (CR) | sigma (corrected) | unit | status |",
             "|---|---:|---:|---:|---|---|"]
    for r in estimate_rows(result, rig, everything=True):
        status = r.status + (f": {r.reason}" if r.reason else "")
        lines.append(f"| {r.name} | {_md(r.value, '.6g')} | {_md(r.sigma)} | {_md(r.sigma_corrected)} | "
                     f"{r.unit} | {status} |")
    lines += ["", "| channel | residual RMS | resolution | ratio | unit |", "|---|---:|---:|---:|---|"]
    for j, c in enumerate(CHANNELS):
        rms = result.residual_rms.get(c, float("nan"))
        res = rig.resolution[j]
        ratio = rms / res if math.isfinite(rms) else None
        lines.append(f"| {c} | {_md(rms, '.4g') or 'absent'} | {res:.4g} | {_md(ratio, '.2f')} | {CHANNEL_UNITS[c]} |")
    if result.warnings:
        lines += ["", "**Warnings**", ""] + [f"- {w}" for w in result.warnings]
    return "\n".join(lines) + "\n"
