"""Fit results for people: the estimates table (the JSON form is station.results_io.fit_to_json).

Angles are shown in degrees here (SI radians inside). The estimator fits a small rotation
rho = (rho_x_M, rho_y_M, rho_z_M) [rad] of F_M about its own axes applied to the rig file's nominal
orientation; psi_M, theta_M, phi_M [deg] are the yaw-pitch-roll angles of the result, with sigma
propagated from rho's covariance (first order; at theta_M = +-90 deg they are undefined, and the
rho sigmas, which stay well conditioned there, are the ones to read).
"""
from __future__ import annotations

import math

from .fitresult import FitResult
from .params import FREE
from .results_io import derived_angles
from .rig import Rig
from .series import CHANNEL_UNITS, CHANNELS

INERTIA = ("r", "e", "Iy_B", "Iz_B", "Iyz_B")


def _fmt(x: float | None, w: int = 12) -> str:
    return f"{'-':>{w}s}" if x is None else f"{x:{w}.6g}"


def _sig(x: float | None) -> str:
    return f"{'-':>10s}" if x is None else f"{x:10.3g}"


def fit_table(result: FitResult, rig: Rig, truth: dict[str, float] | None = None,
              everything: bool = False) -> str:
    """A plain-text table of estimates (sigma, corrected sigma, percent), residual RMS and warnings."""
    lines = []
    head = f"{'parameter':12s} {'estimate':>12s} {'sigma':>10s} {'sigma_c':>10s} {'sigma %':>8s}  {'unit':7s}"
    if truth:
        head += f" {'truth':>12s} {'err/sigma':>9s}"
    lines.append(head)
    lines.append("-" * len(head))
    derived = {n: (d["value"], d["sigma"]) for n, d in derived_angles(result, rig).items()}
    shown = [p for p in result.params if everything or p.status == FREE]
    for p in shown:
        s = result.sigma.get(p.name)
        sc = result.sigma_corrected.get(p.name)
        pct = f"{100 * s / abs(p.value):7.3f}%" if s is not None and p.value != 0 else f"{'':8s}"
        row = (f"{p.name:12s} {_fmt(p.value)} {_sig(s)} {_sig(sc)} {pct}  {p.unit:7s}")
        if p.status != FREE:
            row += f" [{p.status}: {p.reason}]" if not truth else ""
        if truth and p.name in truth:
            tv = truth[p.name]
            z = (p.value - tv) / s if s else float("nan")
            row += f" {_fmt(tv)} {z:+9.2f}"
        lines.append(row)
    for n, (v, s) in derived.items():
        lines.append(f"{n:12s} {_fmt(v)} {_sig(s)} {'':>10s} {'':8s}  {'deg':7s}"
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
    status = "converged" if result.converged else "NOT converged"
    lines.append(f"{status} after {result.iterations} iterations ({result.reason}); model {result.model}")
    for w in result.warnings:
        lines.append(f"warning: {w}")
    return "\n".join(lines)
