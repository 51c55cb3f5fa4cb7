"""The diagnosis for people (a text report) and for programs (the JSON contract of `station diagnose --json`).

JSON (values SI; residual RMS per channel in the channel's unit, rad/s or m/s^2; a step's "statistic"
is the likelihood ratio divided by its "colour_factor", 1 for white residuals: station.diagnosis.engine)::

    {"base_model", "final_model" ("linear+arm-dynamics+..."), "accepted": [names in order],
     "alpha", "steps": [{"accepted", "statistic", "dof", "p_value", "delta_aic", "delta_bic",
       "log_likelihood_before", "log_likelihood_after", "residual_rms_before", "residual_rms_after",
       "white_before", "white_after", "shift_sigma": {NAME: value}, "estimates": {NAME: {"value",
       "sigma"}}, "note", "colour_factor"}],
     "candidates": [{"name", "statistic", "dof", "p_value"}], "unexplained": [{"channel", "what",
     "frequency", "location", "text"}], "notes": [...], "fit": <the fit JSON of the final model>}
"""
from __future__ import annotations

import math
from typing import Any

from ..estimation.derived import finite_or_none as _num
from ..rig import Rig
from ..series import CHANNEL_UNITS, CHANNELS
from .engine import Diagnosis


def diagnosis_to_json(d: Diagnosis, fit_json: dict[str, Any]) -> dict[str, Any]:
    """The JSON contract above; fit_json is the final fit's JSON (station.io.results.fit_to_json)."""
    return {
        "base_model": d.base_model,
        "final_model": d.final_model,
        "accepted": list(d.accepted),
        "alpha": d.alpha,
        "steps": [{
            "accepted": s.accepted, "statistic": _num(s.statistic), "dof": s.dof, "p_value": _num(s.p_value),
            "delta_aic": _num(s.delta_aic), "delta_bic": _num(s.delta_bic),
            "log_likelihood_before": _num(s.log_likelihood_before),
            "log_likelihood_after": _num(s.log_likelihood_after),
            "residual_rms_before": {c: _num(v) for c, v in s.residual_rms_before.items()},
            "residual_rms_after": {c: _num(v) for c, v in s.residual_rms_after.items()},
            "white_before": dict(s.white_before), "white_after": dict(s.white_after),
            "shift_sigma": {n: _num(v) for n, v in s.shift_sigma.items()},
            "estimates": {n: {"value": _num(v), "sigma": _num(sg)} for n, (v, sg) in s.estimates.items()},
            "note": s.note, "colour_factor": _num(s.colour_factor),
        } for s in d.steps],
        "candidates": [{"name": c.name, "statistic": _num(c.statistic), "dof": c.dof, "p_value": _num(c.p_value)}
                       for c in d.candidates],
        "unexplained": [{"channel": u.channel, "what": u.what, "frequency": _num(u.frequency),
                         "location": u.location, "text": u.text} for u in d.unexplained],
        "notes": list(d.notes),
        "fit": fit_json,
    }


def _ratio_row(rms: dict[str, float], rig: Rig) -> str:
    cells = []
    for j, c in enumerate(CHANNELS):
        v = rms.get(c, math.nan)
        cells.append(f"{c} {v / rig.resolution[j]:6.2f}" if math.isfinite(v) else f"{c}  absent")
    return "  ".join(cells)


def diagnosis_text(d: Diagnosis, rig: Rig) -> str:
    """A plain-text report: the base model's residuals, the tests, what was accepted and gained."""
    lines = [f"base model: {d.base_model}"]
    if d.base_fit is None:
        lines.append("  could not fit the data at all (see the note below)")
    else:
        white = [c for c in CHANNELS if d.residuals_before[c].present and d.residuals_before[c].white]
        lines += [f"  residual RMS / resolution: {_ratio_row(d.base_fit.residual_rms, rig)}",
                  f"  white: {', '.join(white) or 'none'}"]
    if d.candidates:
        lines.append("")
        lines.append(f"score tests at the base model (chi^2; a hypothesis is accepted at p < {d.alpha:g} "
                     "after its likelihood-ratio refit):")
        for c in d.candidates:
            lines.append(f"  {c.name:22s} LM {c.statistic:10.1f}  dof {c.dof}  p {c.p_value:9.2g}")
    if d.steps:
        lines.append("")
    for k, s in enumerate(d.steps, 1):
        lines.append(f"step {k}: accepted {s.accepted}" + (f" ({s.note})" if s.note else ""))
        scaled = f" (scaled down {s.colour_factor:.2g}x: coloured residuals)" if s.colour_factor > 1.05 else ""
        lines.append(f"  likelihood ratio {s.statistic:.1f} on {s.dof} dof{scaled}, p {s.p_value:.2g}; "
                     f"AIC {s.delta_aic:+.1f}, BIC {s.delta_bic:+.1f}")
        lines.append(f"  residual RMS / resolution before: {_ratio_row(s.residual_rms_before, rig)}")
        lines.append(f"                            after:  {_ratio_row(s.residual_rms_after, rig)}")
        if s.estimates:
            lines.append("  estimated: " + ", ".join(f"{n} = {v:.4g} +- {sg:.2g}" for n, (v, sg) in s.estimates.items()))
        if s.shift_sigma:
            lines.append("  inertia moved by (sigma): " + ", ".join(f"{n} {v:+.1f}" for n, v in s.shift_sigma.items()))
    lines.append("")
    lines.append(f"final model: {d.final_model}" + ("" if d.accepted else " (nothing significant to add)"))
    lines.append(f"  residual RMS / resolution: {_ratio_row(d.fit.residual_rms, rig)}")
    if d.unexplained:
        lines.append("unexplained by every hypothesis:")
        for u in d.unexplained:
            lines.append(f"  {u.channel} [{CHANNEL_UNITS[u.channel]}]: {u.text}")
    else:
        lines.append("  residuals white and at the instrument's level on every channel")
    for n in d.notes:
        lines.append(f"note: {n}")
    return "\n".join(lines)
