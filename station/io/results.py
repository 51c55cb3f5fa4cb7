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

import errno
import json
import math
import os
import secrets
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .. import __version__
from ..errors import RecordingError
from ..errors import StationError
from ..estimation import FitResult, mismatch
from ..estimation.budget import Budget, consider
from ..estimation.derived import derived_angles, finite_or_none as _num
from ..params import FREE
from ..rig import Rig
from .recording import refuse_recording

FITS_SUFFIX = ".fits.json"


def fits_path(recording: str | Path) -> Path:
    """Where the fits of a recording live: <recording>.fits.json beside it."""
    p = Path(recording)
    return p.with_name(p.name + FITS_SUFFIX)


def error_budget(result: FitResult, rig: Rig) -> Budget | None:
    """The fit's error budget for the rig's stated uncertainties (station.estimation.budget), None
    if it cannot be evaluated (a diverged model)."""
    try:
        return consider(result, rig)
    except StationError:
        return None


def budget_to_json(b: Budget) -> dict[str, Any]:
    """{"sources": {SOURCE: {"sigma", "unit"}}, "estimated", "unstated", "notes"}."""
    return {"sources": {s: {"sigma": _num(b.input_sigma[s]), "unit": b.source_unit(s)} for s in b.sources},
            "estimated": list(b.estimated), "unstated": list(b.unstated), "notes": list(b.notes)}


def fit_to_json(result: FitResult, rig: Rig, budget: Budget | None = None) -> dict[str, Any]:
    """A fit as JSON-ready data (the shape of `station fit --json`).

    {"converged", "iterations", "model", "reason", "warnings",
     "parameters": {NAME: {"value", "sigma", "sigma_corrected", "sigma_total",
        "budget": {"noise": sigma, SOURCE: contribution}, "unit", "status"}},
     "budget": {"sources": {SOURCE: {"sigma", "unit"}}, "estimated", "unstated", "notes"},
     "residual_rms": {CHANNEL: value},
     "identifiability": {"unaffected", "correlated", "correlation_threshold", "dropped", "held", "weak"},
     "model_mismatch": null, or {"channel", "ratio", "limit", "text"}: residuals far above the
        resolution (station.estimation.workflow.mismatch; `station fit` then exits with code 4)}

    Every parameter of result.params is listed (SI; fixed and excluded ones with sigma null), then
    the derived psi_M, theta_M, phi_M [deg] with status "derived". sigma_total is sigma with the
    rig's stated input uncertainties added (the error budget, docs/error-budget.md; equal to sigma
    when the rig file states none); budget gives each source's share [the parameter's unit].
    budget : the fit's Budget (default: error_budget(result, rig))
    """
    b = error_budget(result, rig) if budget is None else budget
    params: dict[str, dict[str, Any]] = {}
    for p in result.params:
        free = p.status == FREE
        params[p.name] = {
            "value": _num(p.value),
            "sigma": _num(result.sigma.get(p.name)) if free else None,
            "sigma_corrected": _num(result.sigma_corrected.get(p.name)) if free else None,
            "sigma_total": _num(b.sigma_total.get(p.name)) if free and b is not None else None,
            "budget": ({"noise": _num(b.sigma_noise[p.name]),
                        **{k: _num(v) for k, v in b.contribution.get(p.name, {}).items()}}
                       if free and b is not None and p.name in b.sigma_noise else None),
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
        "budget": None if b is None else budget_to_json(b),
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
    """Write the list of swing entries to path atomically (temp file, fsync, rename).

    The file gets the mode any new file gets (0666 less the umask), like the recording beside it.
    A recording (an MCAP file) at path is never replaced: RecordingError."""
    path = Path(path)
    text = json.dumps(list(entries), indent=1, allow_nan=False) + "\n"
    refuse_recording(path, "writing fit results")
    try:
        fd, tmp = _create_temporary(path)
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


def _create_temporary(path: Path) -> tuple[int, str]:
    """A new file beside path, <name>.<random>.tmp, created exclusively with mode 0666 (the kernel
    applies the umask; tempfile.mkstemp would make it 0600)."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0)
    for _ in range(100):
        tmp = str(path.with_name(f"{path.name}.{secrets.token_hex(4)}.tmp"))
        try:
            return os.open(tmp, flags, 0o666), tmp
        except FileExistsError:
            continue
    raise FileExistsError(errno.EEXIST, os.strerror(errno.EEXIST), str(path))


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
