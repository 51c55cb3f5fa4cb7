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
    note = truth_note(result, truth) if truth else None
    if note:
        lines.append(note)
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


# --- the fit report (lmfit fit_report style): statistics, correlations, whiteness, provenance ---------
# The numbers are computed at the edge (station.io.results.report_json, which may run the residual
# diagnosis); here they are only rendered, from that JSON-shaped dict.

def correlation_lines(corr: dict, width: int = 7) -> list[str]:
    """The full correlation matrix {"names", "matrix"} of the free parameters, lower triangle."""
    names = corr.get("names") or []
    if not names:
        return []
    lines = ["correlation matrix (free parameters, lower triangle):",
             f"    {'':12s} " + " ".join(f"{n[:width]:>{width}s}" for n in names)]
    for i, a in enumerate(names):
        cells = [f"{'nan':>{width}s}" if (x := corr["matrix"][i][j]) is None else f"{x:+{width}.3f}"
                 for j in range(i + 1)]
        lines.append(f"    {a:12s} " + " ".join(cells))
    return lines


def _g(x: float | None, spec: str = ".6g") -> str:
    return "-" if x is None else format(x, spec)


def report_lines(report: dict, model: str) -> list[str]:
    """The lines a fit report adds to fit_table, from station.io.results.report_json: fit
    statistics, provenance, weak parameters, residual whiteness per channel, the reference point and
    axes, then the full correlation matrix."""
    st = report["statistics"]
    k = st["n_free"] + st["n_noise_variances"]
    out = ["[[Fit statistics]]",
           f"    samples (N)           {st['n_samples']}",
           f"    observations          {st['n_observations']} (channel values)",
           f"    free parameters       {st['n_free']} (+ {st['n_noise_variances']} noise variances estimated)",
           f"    -log L                {_g(st['neg_log_likelihood'])} [nats]",
           f"    AIC                   {_g(st['aic'])} (k = {k})",
           f"    BIC                   {_g(st['bic'])}"]
    prov = report.get("provenance")
    if prov is not None:
        window = ("-" if prov["t_from"] is None else f"{prov['t_from']:.3f} - {prov['t_to']:.3f} s") \
            + f" ({prov['window']})"
        out += ["[[Provenance]]",
                f"    file                  {prov['file']}",
                f"    window                {window}",
                f"    rig file              {prov['rig_file']} (sha256 {prov['rig_sha256']})",
                f"    software              station {prov['software_version']}",
                f"    model                 {model}"]
    weak = report["weak_parameters"]
    out.append(f"[[Weak parameters]] (rule: {weak['rule']})")
    out += ([f"    {n:12s} sigma {100 * r:.0f} % of |value|" if r is not None else
             f"    {n:12s} value 0 with sigma > 0" for n, r in weak["parameters"].items()] or ["    none"])
    if report["whiteness"]:
        out.append("[[Residual whiteness]] (Ljung-Box test; band: the 95 % band 1.96/sqrt(N) of rho(k) "
                   "for white noise)")
        for c, w in report["whiteness"].items():
            verdict = "white" if w["white"] else "NOT white"
            out.append(f"    {c:3s} Q {w['ljung_box_q']:9.4g}  dof {w['dof']:3d}  p {w['p_value']:8.2g}  "
                       f"lags outside the band {100 * w['fraction_outside_band']:5.1f} %  {verdict} "
                       f"(alpha {w['alpha']:g})")
    out.append(report["reference"]["text"])
    out += correlation_lines(report["correlation"])
    return out


def fit_report_markdown(table: str, extra: list[str], title: str) -> str:
    """The report file of `station fit --report`: the fit table and the report lines, as markdown."""
    return f"# {title}\n\n```\n{table}\n\n" + "\n".join(extra) + "\n```\n"


def truth_note(result: FitResult, truth: dict[str, float]) -> str | None:
    """A word on the largest |err/sigma| against a known truth: how often a value that large among
    this many compared parameters happens with honest sigmas (two-sided Gaussian), or None."""
    zs = {}
    for p in result.params:
        s = result.sigma.get(p.name)
        if p.name in truth and p.status == FREE and s:
            zs[p.name] = (p.value - truth[p.name]) / s
    if not zs:
        return None
    name = max(zs, key=lambda n: abs(zs[n]))
    z = abs(zs[name])
    if z < 2.0:
        return None
    p_one = math.erfc(z / math.sqrt(2.0))
    p_any = 1.0 - (1.0 - p_one) ** len(zs)
    return (f"note: {name} is {zs[name]:+.2f} sigma from the truth; with honest sigmas one of the {len(zs)} "
            f"compared parameters lies that far in {100 * p_any:.0f} % of swings (--seed changes the noise)")
