"""Fit results for people and programs: the estimates table, the JSON object, derived IMU angles.

Angles are shown in degrees here (SI radians inside). The estimator fits a small rotation
rho = (rho_x_M, rho_y_M, rho_z_M) [rad] of F_M about its own axes applied to the rig file's nominal
orientation; psi_M, theta_M, phi_M [deg] are the yaw-pitch-roll angles of the result, with sigma
propagated from rho's covariance (first order; at theta_M = +-90 deg they are undefined, and the
rho sigmas, which stay well conditioned there, are the ones to read).
"""
from __future__ import annotations

import math

import numpy as np

from . import frames
from .fitresult import FitResult
from .params import FREE
from .rig import Rig
from .series import CHANNEL_UNITS, CHANNELS

RHO = ("rho_x_M", "rho_y_M", "rho_z_M")
EULER = ("psi_M", "theta_M", "phi_M")
INERTIA = ("r", "e", "Iy_B", "Iz_B", "Iyz_B")


def _euler_deg(rig: Rig, rho: np.ndarray) -> np.ndarray:
    nominal = frames.dcm_from_euler(*np.radians(rig.imu_orientation_deg))
    c = frames.small_rotation(np.asarray(rho, dtype=float)) @ nominal
    return np.degrees(np.array(frames.euler_from_dcm(np.real(c))))


def derived_orientation(result: FitResult, rig: Rig) -> dict[str, tuple[float, float | None]]:
    """psi_M, theta_M, phi_M [deg] with sigma [deg] (None where rho was not estimated)."""
    rho = np.array([result.params[n].value for n in RHO])
    val = _euler_deg(rig, rho)
    free = [n for n in RHO if n in result.sigma]
    sig: list[float | None] = [None, None, None]
    if free:
        idx = [RHO.index(n) for n in free]
        jac = np.zeros((3, len(free)))
        h = 1e-7
        for k, i in enumerate(idx):
            d = np.zeros(3)
            d[i] = h
            diff = (_euler_deg(rig, rho + d) - _euler_deg(rig, rho - d) + 180.0) % 360.0 - 180.0
            jac[:, k] = diff / (2 * h)
        cov = np.array([[result.covariance[a, b] for b in free] for a in free])
        sig = list(np.sqrt(np.maximum(np.diag(jac @ cov @ jac.T), 0.0)))
    return {n: (float(v), None if s is None else float(s)) for n, v, s in zip(EULER, val, sig)}


def _num(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def fit_to_json(result: FitResult, rig: Rig) -> dict:
    """The `station fit --json` object: values SI, IMU Euler angles in deg."""
    params = {}
    for p in result.params:
        params[p.name] = {
            "value": p.value, "sigma": _num(result.sigma.get(p.name)),
            "sigma_corrected": _num(result.sigma_corrected.get(p.name)),
            "unit": p.unit, "status": p.status}
    for n, (v, s) in derived_orientation(result, rig).items():
        params[n] = {"value": v, "sigma": _num(s), "sigma_corrected": _num(s), "unit": "deg", "status": "derived"}
    return {
        "converged": bool(result.converged), "iterations": int(result.iterations),
        "reason": result.reason, "model": result.model, "parameters": params,
        "residual_rms": {c: _num(v) for c, v in result.residual_rms.items()},
        "noise_std": {c: _num(v) for c, v in result.noise_std.items()},
        "warnings": list(result.warnings), "dropped": list(result.dropped)}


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
    derived = derived_orientation(result, rig)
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
