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
import hashlib
import json
import math
import os
import secrets
from dataclasses import dataclass
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from ..errors import RecordingError
from ..errors import StationError
from ..estimation import FitResult, mismatch
from ..estimation.budget import Budget, consider
from ..estimation.derived import derived_angles, finite_or_none as _num
from ..params import FREE
from ..rig import Rig
from ..series import CHANNELS
from .recording import refuse_recording
from .rigfile import dump_rig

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


def fit_to_json(result: FitResult, rig: Rig, budget: Budget | None = None,
                provenance: Provenance | None = None) -> dict[str, Any]:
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
    provenance : where the fit came from (report_json: "provenance" is null without it)
    Then the fit report's keys (report_json): statistics, correlation, whiteness, weak_parameters,
    reference, provenance.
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
        **report_json(result, provenance),
    }


WEAK_RELATIVE_SIGMA = 1.0
"""A free parameter is flagged weak when its sigma (the larger of the Cramer-Rao and the corrected
one) exceeds this fraction of |value|: the data do not even fix its sign ("sigma > 100 % of |value|")."""

REFERENCE_LINE = ("reference: r, e are the c.g.'s depth below and offset beside O (the midpoint of the lower "
                  "knife edges) [m]; Iy_B, Iz_B, Iyz_B (= int y z dm) are about the c.g., in the body axes "
                  "F_B (x forward, y right, z down; parallel to F_I at rest) [kg m^2]")


@dataclass(frozen=True)
class FitStatistics:
    """Goodness-of-fit statistics of an output-error fit (the likelihood of eqs. (7)-(8), Gaussian noise).

    n_samples : sample times N in the fitted window
    n_observations : channel values used, sum_j N_j
    n_free : free model parameters (the estimator's vector)
    n_variances : noise variances R_j estimated alongside (one per channel present)
    neg_log_likelihood : -ln L = 1/2 sum_j N_j (ln(2 pi R_j) + 1) at the ML variances
        R_j = (1/N_j) sum_i v_ij^2 [nats] (the estimator's J plus its constant)
    aic : 2 k + 2 (-ln L), k = n_free + n_variances [-]
    bic : k ln(n_observations) + 2 (-ln L) [-]
    """

    n_samples: int
    n_observations: int
    n_free: int
    n_variances: int
    neg_log_likelihood: float
    aic: float
    bic: float


def fit_statistics(result: FitResult) -> FitStatistics:
    """The FitStatistics of a result, from its residuals (N, 6) [rad/s, m/s^2]."""
    v = result.residuals
    ok = [j for j in range(v.shape[1]) if np.isfinite(v[:, j]).any()]
    n_j = [int(np.isfinite(v[:, j]).sum()) for j in ok]
    R_j = [float(np.nanmean(v[:, j] ** 2)) for j in ok]
    nll = float(sum(0.5 * n * (math.log(2 * math.pi * max(R, 1e-300)) + 1.0) for n, R in zip(n_j, R_j)))
    n_free = sum(1 for p in result.params if p.status == FREE)
    k = n_free + len(ok)
    n_obs = int(sum(n_j))
    return FitStatistics(int(v.shape[0]), n_obs, n_free, len(ok), nll, 2 * k + 2 * nll,
                         k * math.log(max(n_obs, 1)) + 2 * nll)


def weak_parameters(result: FitResult, limit: float = WEAK_RELATIVE_SIGMA) -> dict[str, float | None]:
    """{name: sigma / |value|} of the free parameters whose sigma (the larger of sigma and
    sigma_corrected) exceeds limit * |value|; None for a value of exactly 0 with a sigma."""
    out: dict[str, float | None] = {}
    for p in result.params:
        if p.status != FREE or p.name not in result.sigma:
            continue
        s = max(result.sigma[p.name], result.sigma_corrected.get(p.name, 0.0) or 0.0)
        if not math.isfinite(s):
            continue
        if p.value == 0:
            if s > 0:
                out[p.name] = None
        elif s / abs(p.value) > limit:
            out[p.name] = s / abs(p.value)
    return out


@dataclass(frozen=True)
class Provenance:
    """Where a fit came from: the recording, the window [s], the rig file (and the sha256 of its text)."""

    file: str
    t_from: float | None
    t_to: float | None
    window: str
    rig_file: str
    rig_sha256: str
    software_version: str


def fit_whiteness(result: FitResult) -> dict[str, Any]:
    """The Ljung-Box whiteness of each present channel's residuals (station.diagnosis.residuals)."""
    from ..diagnosis.residuals import whiteness
    out = {}
    for j, c in enumerate(CHANNELS):
        v = result.residuals[:, j]
        if np.isfinite(v).sum() < 10:
            continue
        w = whiteness(v)
        out[c] = {"n": w.n, "ljung_box_q": _num(w.q), "dof": w.dof, "p_value": _num(w.p_value),
                  "band": _num(w.band), "fraction_outside_band": _num(w.fraction_outside),
                  "alpha": w.alpha, "white": w.white}
    return out


def fit_provenance(file: str | Path, t: np.ndarray, window: str, rig: Rig) -> Provenance:
    """Provenance of a fit of the samples at times t [s] of `file` with `rig` (its text hashed)."""
    text = rig.text if rig.text is not None else dump_rig(rig)
    return Provenance(str(file), float(t[0]) if len(t) else None, float(t[-1]) if len(t) else None, window,
                      rig.source or "(built in code)", hashlib.sha256(text.encode()).hexdigest(), __version__)


def report_json(result: FitResult, prov: Provenance | None = None) -> dict[str, Any]:
    """The fit report's keys of fit_to_json (docs/fit-report.md): "statistics", "correlation" (the
    full matrix, labelled), "whiteness" per channel, "weak_parameters" (and the rule), "reference"
    (point and axes of r, e and the inertias) and "provenance" (null unless given)."""
    st = fit_statistics(result)
    corr = result.correlation
    return {
        "statistics": {"n_samples": st.n_samples, "n_observations": st.n_observations, "n_free": st.n_free,
                       "n_noise_variances": st.n_variances, "neg_log_likelihood": _num(st.neg_log_likelihood),
                       "aic": _num(st.aic), "bic": _num(st.bic)},
        "correlation": {"names": list(corr.names),
                        "matrix": [[_num(float(x)) for x in row] for row in np.asarray(corr.matrix)]},
        "whiteness": fit_whiteness(result),
        "weak_parameters": {"rule": f"sigma > {100 * WEAK_RELATIVE_SIGMA:.0f} % of |value|, sigma the larger of "
                                    "sigma and sigma_corrected",
                            "parameters": {n: _num(r) for n, r in weak_parameters(result).items()}},
        "reference": {"point": "c.g. (r, e: from O, the midpoint of the lower knife edges)",
                      "axes": "F_B: x forward, y right, z down, parallel to F_I at rest",
                      "text": REFERENCE_LINE},
        "provenance": None if prov is None else {
            "file": prov.file, "t_from": _num(prov.t_from), "t_to": _num(prov.t_to), "window": prov.window,
            "rig_file": prov.rig_file, "rig_sha256": prov.rig_sha256, "software_version": prov.software_version},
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
