"""Fit results on disk, beside the recording and never inside it: `<recording>.fits.json`.

The file is a JSON list, one object per swing detected in the recording (discarded and failed ones
too, so that a replay can reproduce the session)::

    [{"swing": 0, "t_start": 2.15, "t_end": 41.0, "reason": "decayed", "samples": 778,
      "status": "fitted",            # or "discarded" (shorter than min_swing_s), "failed" (fit error)
      "error": null,                 # the fit's one-line error when status is "failed"
      "fit": {...}}]                 # fit_to_json(result, rig); null unless status is "fitted"

`fit_to_json` is also the shape of `station fit --json`. Values are SI, except the IMU orientation
psi_M, theta_M, phi_M, which are derived from the estimated small rotation (eq. in station.frames)::

    C_MB = small_rotation(rho) @ dcm_from_euler(radians(rig.imu_orientation_deg))
    (psi_M, theta_M, phi_M) = euler_from_dcm(C_MB)                                     [deg]

with their sigma propagated from the rho covariance through the numerical Jacobian of that map.
Non-finite numbers are written as null (JSON has no NaN). The file is rewritten atomically (a
temporary file beside it, fsync, rename), so a reader never sees half a file.
"""
from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from . import frames
from .errors import RecordingError
from .fitresult import FitResult
from .params import FREE
from .rig import Rig

FITS_SUFFIX = ".fits.json"
RHO_NAMES = ("rho_x_M", "rho_y_M", "rho_z_M")
ANGLE_NAMES = ("psi_M", "theta_M", "phi_M")
DERIVED = "derived"
_JACOBIAN_STEP = 1e-6  # [rad] central-difference step in rho


def fits_path(recording: str | Path) -> Path:
    """Where the fits of a recording live: <recording>.fits.json beside it."""
    p = Path(recording)
    return p.with_name(p.name + FITS_SUFFIX)


def _num(x: Any) -> float | None:
    """A float for JSON, None for a missing or non-finite value."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def imu_angles(rho: Sequence[float], rig: Rig) -> np.ndarray:
    """(psi_M, theta_M, phi_M) [deg] of F_M in F_B for the small rotation rho [rad] about F_M's axes."""
    c_nom = frames.dcm_from_euler(*np.radians(rig.imu_orientation_deg))
    c_mb = frames.small_rotation(np.asarray(rho, dtype=float)) @ c_nom
    return np.degrees(np.array(frames.euler_from_dcm(c_mb)))


def _angle_jacobian(rho: np.ndarray, rig: Rig) -> np.ndarray:
    """d(psi, theta, phi)/d(rho) [deg/rad], central differences."""
    jac = np.empty((3, 3))
    for k in range(3):
        d = np.zeros(3)
        d[k] = _JACOBIAN_STEP
        diff = imu_angles(rho + d, rig) - imu_angles(rho - d, rig)
        diff = (diff + 180.0) % 360.0 - 180.0   # across the +-180 deg cut
        jac[:, k] = diff / (2 * _JACOBIAN_STEP)
    return jac


def derived_angles(result: FitResult, rig: Rig) -> dict[str, dict[str, Any]]:
    """psi_M, theta_M, phi_M [deg] with sigma, from the fit's rho_x_M, rho_y_M, rho_z_M [rad].

    sigma propagates the Cramer-Rao covariance of the free rho components (fixed or excluded ones
    count as exact); sigma_corrected propagates the same correlations scaled by the corrected sigmas
    (the estimator reports corrected standard deviations, not a corrected covariance).
    """
    ps = result.params
    if not all(n in ps for n in RHO_NAMES):
        return {}
    rho = np.array([ps[n].value for n in RHO_NAMES])
    angles = imu_angles(rho, rig)
    jac = _angle_jacobian(rho, rig)
    names = result.covariance.names
    cov = np.zeros((3, 3))
    cov_c = np.zeros((3, 3))
    for a, na in enumerate(RHO_NAMES):
        for b, nb in enumerate(RHO_NAMES):
            if na in names and nb in names:
                cov[a, b] = result.covariance[na, nb]
                cov_c[a, b] = result.correlation[na, nb] * result.sigma_corrected.get(na, math.nan) \
                    * result.sigma_corrected.get(nb, math.nan)
    sig = np.sqrt(np.maximum(np.diag(jac @ cov @ jac.T), 0.0))
    with np.errstate(invalid="ignore"):
        sig_c = np.sqrt(np.maximum(np.diag(jac @ cov_c @ jac.T), 0.0))
    return {name: {"value": _num(angles[i]), "sigma": _num(sig[i]), "sigma_corrected": _num(sig_c[i]),
                   "unit": "deg", "status": DERIVED}
            for i, name in enumerate(ANGLE_NAMES)}


def fit_to_json(result: FitResult, rig: Rig) -> dict[str, Any]:
    """A fit as JSON-ready data (the shape of `station fit --json`).

    {"converged", "iterations", "model", "reason", "warnings",
     "parameters": {NAME: {"value", "sigma", "sigma_corrected", "unit", "status"}},
     "residual_rms": {CHANNEL: value}}

    Every parameter of result.params is listed (SI; fixed and excluded ones with sigma null), then
    the derived psi_M, theta_M, phi_M [deg] with status "derived".
    """
    params: dict[str, dict[str, Any]] = {}
    for p in result.params:
        free = p.status == FREE
        params[p.name] = {
            "value": _num(p.value),
            "sigma": _num(result.sigma.get(p.name)) if free else None,
            "sigma_corrected": _num(result.sigma_corrected.get(p.name)) if free else None,
            "unit": p.unit,
            "status": p.status,
        }
    params.update(derived_angles(result, rig))
    from . import __version__
    return {
        "software_version": __version__,
        "converged": bool(result.converged),
        "iterations": int(result.iterations),
        "model": result.model,
        "reason": result.reason,
        "warnings": list(result.warnings),
        "parameters": params,
        "residual_rms": {ch: _num(v) for ch, v in result.residual_rms.items()},
    }


def swing_entry(index: int, t_start: float, t_end: float, reason: str, samples: int, *,
                status: str, fit: dict[str, Any] | None = None, error: str | None = None) -> dict[str, Any]:
    """One object of a .fits.json list (see the module docstring); times [s]."""
    return {"swing": int(index), "t_start": float(t_start), "t_end": float(t_end), "reason": reason,
            "samples": int(samples), "status": status, "error": error, "fit": fit}


def write_fits(path: str | Path, entries: Sequence[dict[str, Any]]) -> Path:
    """Write the list of swing entries to path atomically (temp file, fsync, rename)."""
    path = Path(path)
    text = json.dumps(list(entries), indent=1, allow_nan=False) + "\n"
    try:
        fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
        try:
            with os.fdopen(fd, "w") as f:
                f.write(text)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise
    except OSError as e:
        raise RecordingError(f"{path}: cannot write fit results: {e.strerror or e}") from None
    return path


def read_fits(path: str | Path) -> list[dict[str, Any]]:
    """The swing entries of a .fits.json file (RecordingError if unreadable or not a list)."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise RecordingError(f"{path}: fit results not found") from None
    except (OSError, ValueError) as e:
        raise RecordingError(f"{path}: cannot read fit results: {e}") from None
    if not isinstance(data, list) or not all(isinstance(e, dict) for e in data):
        raise RecordingError(f"{path}: fit results must be a JSON list of swing objects")
    return data


def enter_marks(entries: Sequence[dict[str, Any]]) -> list[float]:
    """Sample times [s] at which Enter ended a swing, for a replay to apply again."""
    return [float(e["t_end"]) for e in entries if e.get("reason") == "enter" and e.get("t_end") is not None]
