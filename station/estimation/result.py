"""The estimator's result: values, labelled covariance, Cramer-Rao sigma, convergence, residuals."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..params import ParameterSet
from ..series import CHANNELS
from .identifiability import Identifiability


@dataclass(frozen=True)
class LabelledMatrix:
    """A square matrix whose rows and columns are parameter names (never bare positions)."""

    names: tuple[str, ...]
    matrix: np.ndarray

    def __getitem__(self, key: tuple[str, str]) -> float:
        i, j = (self.names.index(k) for k in key)
        return float(self.matrix[i, j])


@dataclass(frozen=True)
class Iteration:
    """One Gauss-Newton iteration: cost, relative step, and every free parameter's value after it."""

    cost: float
    step: float
    values: dict[str, float]


@dataclass(frozen=True)
class FitResult:
    """What a fit returns; the inputs are never modified.

    params : final parameter set (values SI, angles in rad)
    sigma : Cramer-Rao bound per free parameter (standard deviation, same unit as the value)
    sigma_corrected : sigma corrected for coloured residuals (SIDPAC-style)
    covariance, correlation : labelled by free-parameter name
    history : one Iteration per Gauss-Newton iteration (index 0 = start values)
    t : (N,) sample times [s]; y_meas, y_model, residuals : (N, 6) in F_M [rad/s, m/s^2], NaN where absent
    noise_std : estimated measurement-noise standard deviation per channel
    residual_rms : RMS of the residuals per channel
    identifiability : what the data do not determine (typed: unaffected parameters, correlated
        pairs, dropped combinations, directions held during the iterations with the combinations the
        data determine instead, with their bounds, weak linearisation); sigma, covariance and
        correlation are the data's linearised bounds whether or not directions were held
    warnings : the plain-language lines shown to a user, rendered from the typed findings
    covariance_corrected : the coloured-residual covariance (Morelli & Klein) whose diagonal gives
        sigma_corrected, labelled like covariance; None where not computed
    """

    model: str
    converged: bool
    reason: str
    iterations: int
    params: ParameterSet
    sigma: dict[str, float]
    sigma_corrected: dict[str, float]
    covariance: LabelledMatrix
    correlation: LabelledMatrix
    history: list[Iteration]
    t: np.ndarray
    y_meas: np.ndarray
    y_model: np.ndarray
    residuals: np.ndarray
    noise_std: dict[str, float]
    residual_rms: dict[str, float]
    identifiability: Identifiability = field(default_factory=Identifiability)
    warnings: list[str] = field(default_factory=list)
    covariance_corrected: LabelledMatrix | None = None

    @property
    def channels(self) -> tuple[str, ...]:
        return CHANNELS
