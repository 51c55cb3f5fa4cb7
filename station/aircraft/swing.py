"""A fitted swing as the conversion's input: its estimates and their covariance, labelled.

The covariance is the fit's total one where an error budget is given (the Cramer-Rao bound plus
the rig file's stated input uncertainties, station.estimation.budget: correlations kept), else the
Cramer-Rao covariance itself. Parameters the fit held fixed or excluded enter as exact (zero rows).
"""
from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from .. import frames
from ..errors import StationError
from ..estimation.budget import Budget
from ..estimation.result import FitResult
from ..rig import Rig
from .conversion import SWING_NAMES, SwingEstimate


def nominal_dcm(rig: Rig) -> np.ndarray:
    """C_MB (3, 3) of the rig file's nominal IMU orientation (psi_M, theta_M, phi_M) [deg]."""
    return frames.dcm_from_euler(*np.radians(rig.imu_orientation_deg))


def from_fit(result: FitResult, rig: Rig, *, name: str, load_condition: str, attachment: str,
             budget: Budget | None = None, nominal_deg: tuple[float | None, float | None] = (None, None)
             ) -> SwingEstimate:
    """The SwingEstimate of one fit (SWING_NAMES values, their covariance, the nominal C_MB).

    budget : the fit's error budget (its total covariance is used), or None (the Cramer-Rao one)
    StationError if the fit's model lacks one of SWING_NAMES.
    """
    ps = result.params
    missing = [n for n in SWING_NAMES if n not in ps]
    if missing:
        raise StationError(f"{name}: the fit has no {', '.join(missing)} (model {result.model}): "
                           "cannot convert it to the aircraft")
    cov_src = budget.covariance if budget is not None else result.covariance
    return estimate(name=name, load_condition=load_condition, attachment=attachment, mass=rig.mass,
                    values={n: ps[n].value for n in SWING_NAMES},
                    covariance={(a, b): cov_src[a, b] for a in SWING_NAMES for b in SWING_NAMES
                                if a in cov_src.names and b in cov_src.names},
                    c_nominal=nominal_dcm(rig),
                    sigma_cr={n: float(result.sigma[n]) for n in SWING_NAMES if n in result.sigma},
                    nominal_deg=nominal_deg)


def estimate(*, name: str, load_condition: str, attachment: str, mass: float, values: Mapping[str, float],
             covariance: Mapping[tuple[str, str], float], c_nominal: np.ndarray,
             sigma_cr: Mapping[str, float] | None = None,
             nominal_deg: tuple[float | None, float | None] = (None, None)) -> SwingEstimate:
    """A SwingEstimate from labelled values and covariance entries {(a, b): cov} (absent: 0, exact)."""
    n = len(SWING_NAMES)
    cov = np.zeros((n, n))
    for i, a in enumerate(SWING_NAMES):
        for j, b in enumerate(SWING_NAMES):
            cov[i, j] = covariance.get((a, b), covariance.get((b, a), 0.0))
    return SwingEstimate(name=name, load_condition=load_condition, attachment=attachment, mass=float(mass),
                         values={k: float(values[k]) for k in SWING_NAMES}, covariance=cov,
                         c_nominal=np.asarray(c_nominal, dtype=float), sigma_cr=dict(sigma_cr or {}),
                         nominal_deg=nominal_deg)
