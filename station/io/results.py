"""Fit results on disk, beside the recording and never inside it: `<recording>.fits.json`.

The file is a JSON list, one object per swing detected in the recording (discarded and failed ones
too, so that a replay can reproduce the session)::

    [{"swing": 0, "t_start": 2.15, "t_end": 41.0, "reason": "decayed", "samples": 778,
      "status": "fitted",            # or "discarded" (shorter than min_swing_s), "failed" (fit error)
      "error": null,                 # the fit's one-line error when status is "failed"
      "fit": {...}}]                 # fit_to_json(result, rig); null unless status is "fitted"

`fit_to_json` is also the shape of `station fit --json`. Values are SI, except the IMU orientation
psi_M, theta_M, phi_M [deg], derived from the estimated small rotation (station.estimation.derived).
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

from .. import __version__
from ..errors import RecordingError
from ..estimation import FitResult, mismatch
from ..estimation.derived import derived_angles, finite_or_none as _num
from ..params import FREE
from ..rig import Rig

FITS_SUFFIX = ".fits.json"


def fits_path(recording: str | Path) -> Path:
    """Where the fits of a recording live: <recording>.fits.json beside it."""
    p = Path(recording)
    return p.with_name(p.name + FITS_SUFFIX)


def fit_to_json(result: FitResult, rig: Rig) -> dict[str, Any]:
    """A fit as JSON-ready data (the shape of `station fit --json`).

    {"converged", "iterations", "model", "reason", "warnings",
     "parameters": {NAME: {"value", "sigma", "sigma_corrected", "unit", "status"}},
     "residual_rms": {CHANNEL: value},
     "identifiability": {"unaffected", "correlated", "correlation_threshold", "dropped", "held", "weak"},
     "model_mismatch": null, or {"channel", "ratio", "limit", "text"}: residuals far above the
        resolution (station.estimation.workflow.mismatch; `station fit` then exits with code 4)}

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
    return {
        "software_version": __version__,
        "converged": bool(result.converged),
        "iterations": int(result.iterations),
        "model": result.model,
        "reason": result.reason,
        "warnings": list(result.warnings),
        "parameters": params,
        "residual_rms": {ch: _num(v) for ch, v in result.residual_rms.items()},
        "identifiability": result.identifiability.to_json(),
        "model_mismatch": None if (mm := mismatch(result, rig)) is None else {
            "channel": mm.channel, "ratio": mm.ratio, "limit": mm.limit, "text": mm.text()},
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
