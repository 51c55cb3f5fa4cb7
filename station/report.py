"""Fit results for people: one table of estimates, rendered as plain text (the CLI) or markdown (Rerun).

Angles are shown in degrees here (SI radians inside). The estimator fits a small rotation
rho = (rho_x_M, rho_y_M, rho_z_M) [rad] of F_M about its own axes applied to the rig file's nominal
orientation; psi_M, theta_M, phi_M [deg] are the yaw-pitch-roll angles of the result
(station.estimation.derived). The JSON form is station.io.results.fit_to_json.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .constants import INERTIA
from .estimation import FitResult
from .estimation.budget import Budget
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


SHORT = {"pendulum_length": "R_o", "half_separation": "d", "mass": "m", "imu.position.x": "x_M",
         "imu.position.y": "y_M", "imu.position.z": "z_M", "arm_mass": "arm_m", "arm_cg": "arm_cg",
         "arm_inertia": "arm_I", "filter_delay": "delay"}
"""Column heads of the error-budget table."""


def budget_lines(result: FitResult, budget: Budget | None, hint: Budget | None = None,
                 everything: bool = False) -> list[str]:
    """The error budget of the c.g. and inertia estimates (every free parameter if `everything`):
    noise (Cramer-Rao), each stated input's share and the total, in the parameter's unit; or, when
    the rig file states no uncertainty, one line saying so (with what `hint`, a budget for 1 mm of
    pendulum length, would do to the estimate it moves most, in its sigmas)."""
    if budget is None:
        return []
    if not budget.sources:
        line = ("note: the rig file states no [uncertainty] for its measured values: every sigma above is "
                "the noise alone (docs/error-budget.md)")
        if hint is not None and hint.sources:
            worst = max(hint.contribution, key=lambda n: hint.contribution[n].get("pendulum_length", 0.0)
                        / max(hint.sigma_noise[n], 1e-300))
            shift = hint.contribution[worst]["pendulum_length"]
            value = result.params[worst].value
            pct = f" ({100 * shift / abs(value):.2g} %)" if value else ""
            line += (f"; 1 mm of error in pendulum_length alone would move {worst} by {shift:.3g} "
                     f"{result.params[worst].unit}{pct}, {shift / hint.sigma_noise[worst]:.0f} sigma")
        return [line]
    srcs = budget.sources
    head = f"{'parameter':12s} {'noise':>10s} " + " ".join(f"{SHORT.get(s, s):>10s}" for s in srcs) \
        + f" {'total':>10s} {'total %':>8s}  unit"
    lines = ["error budget (1 sigma; inputs: " + ", ".join(
        f"{SHORT.get(s, s)} = {s} +- {budget.input_sigma[s]:g} {budget.source_unit(s)}" for s in srcs) + "):",
        head, "-" * len(head)]
    for p in result.params:
        if p.name not in budget.sigma_total or not (everything or p.name in INERTIA):
            continue
        tot = budget.sigma_total[p.name]
        pct = f"{100 * tot / abs(p.value):7.3f}%" if p.value != 0 else f"{'':8s}"
        lines.append(f"{p.name:12s} {budget.sigma_noise[p.name]:10.3g} "
                     + " ".join(f"{budget.contribution[p.name].get(s, 0.0):10.3g}" for s in srcs)
                     + f" {tot:10.3g} {pct}  {p.unit}")
    if budget.unstated:
        lines.append("taken as exact (no uncertainty stated): " + ", ".join(budget.unstated))
    if budget.estimated:
        lines.append("estimated from the data (their stated uncertainty does not apply): "
                     + ", ".join(budget.estimated))
    lines += [f"note: {n}" for n in budget.notes]
    return lines


def fit_table(result: FitResult, rig: Rig, truth: dict[str, float] | None = None,
              everything: bool = False, budget: Budget | None = None, hint: Budget | None = None) -> str:
    """A plain-text table of estimates (sigma, corrected sigma, percent), residual RMS and warnings,
    then the error budget (budget_lines) when `budget` is given."""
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
    extra = budget_lines(result, budget, hint, everything)
    if extra:
        lines.append("")
        lines += extra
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
