"""The swing coach: during a swing, how strongly each mode is excited and the sigma the data so far give.

The paper's advice for a good swing: all modes but the lateral sway about equally present. The coach
answers two questions from the samples of the running swing, every few seconds:

1. Predicted sigma. A short fit of the data so far: start values from the data (station.estimation.
   start), then COACH_ITERATIONS Gauss-Newton iterations (station.estimation.fit with max_iterations),
   whose Cramer-Rao bound is the paper's information-matrix sigma at the current estimate,

       M = sum_j S_j^T S_j / R_j ,   Cov(p) = M^+ ,   sigma_i = sqrt(Cov_ii)        (paper: eqs. 7-8)

   with R_j the residual variance of channel j. The start values alone are not enough: they set
   e = Iyz_B = 0 and no damping, where the output's sensitivity to e vanishes, and e and Iz_B are
   correlated (|rho| ~ 0.998 for the Beaver), so the start values' bound on Iz_B is ~15 times too
   small. A few iterations bring e and the damping near their values and the bound within a factor
   1.5 of the final fit's. The data are thinned to at most COACH_MAX_SAMPLES samples (every k-th);
   for white noise the information grows as the number of samples, so the thinned covariance is
   divided by k (sigma by sqrt(k)): the cost is bounded whatever the rate and length.

   Relative sigma [%]: sigma_r / r, sigma_Iy / Iy_B, sigma_Iz / Iz_B, and sigma_Iyz / sqrt(Iy_B Iz_B)
   (a product of inertia is small, often near zero: it is measured against the tensor's scale).

2. Mode excitation. The linear model's state-space form, eq. (5), x' = F x with x = [q, q'],
   q = [sigma tau psi theta], at the fitted values (damping left out: it only decays the amplitudes):

       x(t) = V exp(Lambda t) c ,   c = V^-1 x_0
       a_k  = 2 |c_k| || V_k[q] ||                        [rad]

   a_k is the amplitude of mode k in the generalized coordinates at the swing's start (x_0 the fitted
   initial state); the modes are named as station.diagnosis.modes names them (matched by frequency).
   The relative excitation of a mode is a_k over the largest a_k of the modes the paper wants present
   (longitudinal sway, yaw, pitch; lateral sway is exempt).

Rules:
    good enough : every relative sigma of COACH_NAMES below the target (default TARGET_SIGMA [%])
    push        : the least excited of the wanted modes, when its relative excitation is below
                  PUSH_BELOW (the paper's "about equally present"); else none
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from ..constants import COACH_TARGET_SIGMA
from ..estimation import default_model, fit
from ..estimation.solver import FitOptions
from ..model.contract import batch
from ..model.equations import INITIAL_STATE
from ..model.linear import LinearModel
from ..rig import Rig
from ..series import ImuSeries
from .modes import rig_modes

COACH_NAMES: tuple[str, ...] = ("r", "Iy_B", "Iz_B", "Iyz_B")
"""The estimates the coach predicts the sigma of."""
COACH_ITERATIONS = 3
"""Gauss-Newton iterations of the coach's short fit (~1 s of CPU for 600 samples)."""
COACH_MAX_SAMPLES = 1200
"""The coach thins the data to at most this many samples (every k-th), so its cost is bounded."""
TARGET_SIGMA = COACH_TARGET_SIGMA
"""[%] default target of every relative sigma (a 30 s Beaver swing at 20 Hz reaches ~0.04 %;
station.constants.COACH_TARGET_SIGMA)."""
PUSH_BELOW = 0.3
"""[-] a wanted mode less excited than this fraction of the most excited one is to be pushed (the
built-in Beaver push, modelled on the paper's, has its least excited wanted mode at ~0.46)."""
WANTED_MODES: tuple[str, ...] = ("longitudinal sway", "yaw", "pitch")
"""The modes the paper wants about equally present (lateral sway is exempt)."""
SHORT_NAMES: dict[str, str] = {"longitudinal sway": "sway", "lateral sway": "lat", "yaw": "yaw", "pitch": "pitch"}
"""The status line's names of the modes."""


@dataclass(frozen=True)
class Coaching:
    """What the coach says about the data of a swing so far.

    t_end : sample time of the last sample used [s];  seconds : the span of the data [s]
    sigma : predicted Cramer-Rao sigma of COACH_NAMES [m, kg m^2]
    relative : the same relative to their scale (module docstring) [%]
    excitation : mode name -> amplitude a_k in the generalized coordinates [rad]
    relative_excitation : mode name -> a_k / the largest wanted a_k [-]
    target : the target of every relative sigma [%]
    good : every relative sigma below target
    push : the wanted mode to push, or None
    """

    t_end: float
    seconds: float
    sigma: dict[str, float]
    relative: dict[str, float]
    excitation: dict[str, float] = field(default_factory=dict)
    relative_excitation: dict[str, float] = field(default_factory=dict)
    target: float = TARGET_SIGMA
    good: bool = False
    push: str | None = None

    def text(self) -> str:
        """One line for the status: "coach (20 s): sigma r 0.036 % ... | modes yaw 1.00 ... sway 0.46 -
        good enough" (relative sigma [%], relative excitation [-]; ", push yaw" when a mode is to be pushed)."""
        sig = " ".join(f"{n} {self.relative[n]:.2g} %" for n in COACH_NAMES if n in self.relative)
        modes = " ".join(f"{SHORT_NAMES.get(m, m)} {v:.2f}" for m, v in self.relative_excitation.items())
        advice = "good enough" if self.good else f"not yet (target {self.target:g} %)"
        if self.push is not None:
            advice += f", push {self.push}"
        return f"coach ({self.seconds:.0f} s): sigma {sig} | modes {modes} - {advice}"


def thinned(series: ImuSeries, max_samples: int = COACH_MAX_SAMPLES) -> tuple[ImuSeries, int]:
    """Every k-th sample of series, k the smallest step leaving at most max_samples; (series, k)."""
    k = max(1, math.ceil(len(series) / max_samples))
    if k == 1:
        return series, 1
    t_acq = None if series.t_acq is None else series.t_acq[::k]
    return ImuSeries(series.t[::k], series.y[::k], t_acq, dict(series.meta)), k


def mode_amplitudes(values: Mapping[str, float], rig: Rig) -> dict[str, float]:
    """Each mode's amplitude a_k [rad] in the generalized coordinates for the initial state in values
    (module docstring, 2.), by the paper's mode names, sorted by frequency.

    values : parameter name -> value, SI (a fit's values: the inertia and the initial state
        sigma_0 ... theta_dot_0 [rad, rad/s]); raises ValueError where the model has no four
        oscillatory modes (as station.diagnosis.modes.rig_modes)
    """
    model = LinearModel()
    full = model.default_parameters(rig).values()
    full.update({k: float(v) for k, v in values.items()})
    named = rig_modes(full, rig, model)
    F = np.real(model.system(batch(full), rig).F[0])
    lam, vec = np.linalg.eig(F)
    c = np.linalg.solve(vec, np.array([full[n] for n in INITIAL_STATE], dtype=float))
    upper = np.flatnonzero(lam.imag > 1e-12 * np.abs(lam).max())
    out: dict[str, float] = {}
    for m in named:
        k = upper[int(np.argmin(np.abs(np.abs(lam[upper]) - m.omega)))]
        out[m.name] = float(2.0 * abs(c[k]) * np.linalg.norm(vec[:4, k]))
    return out


def relative_sigma(values: Mapping[str, float], sigma: Mapping[str, float]) -> dict[str, float]:
    """sigma of COACH_NAMES relative to their scale [%] (module docstring, 1.)."""
    scale = {"r": abs(values["r"]), "Iy_B": abs(values["Iy_B"]), "Iz_B": abs(values["Iz_B"]),
             "Iyz_B": math.sqrt(abs(values["Iy_B"] * values["Iz_B"]))}
    return {n: float(100.0 * sigma[n] / scale[n]) if scale[n] > 0 else math.inf for n in COACH_NAMES if n in sigma}


def advice(relative: Mapping[str, float], relative_excitation: Mapping[str, float],
           target: float = TARGET_SIGMA) -> tuple[bool, str | None]:
    """(good enough, mode to push or None) by the rules of the module docstring; target [%]."""
    good = bool(relative) and all(v < target for v in relative.values())
    wanted = {m: v for m, v in relative_excitation.items() if m in WANTED_MODES}
    push = min(wanted, key=wanted.get) if wanted else None
    return good, push if push is not None and wanted[push] < PUSH_BELOW else None


def coach(series: ImuSeries, rig: Rig, model: str | None = None, target: float = TARGET_SIGMA) -> Coaching:
    """The coach's view of a swing's data so far (module docstring).

    series : the samples of the running swing (t [s], y in F_M [rad/s, m/s^2])
    rig : the rig;  model : estimator model variant (default: the rig's default model)
    target : the target of every relative sigma [%]
    Raises DataError (too little data, no swing yet) or FitError (the short fit diverged).
    """
    data, k = thinned(series, COACH_MAX_SAMPLES)
    result = fit(data, rig, model=model or default_model(rig), options=FitOptions(max_iterations=COACH_ITERATIONS))
    values = result.params.values()
    sigma = {n: float(result.sigma[n]) / math.sqrt(k) for n in COACH_NAMES if n in result.sigma}
    relative = relative_sigma(values, sigma)
    try:
        excitation = mode_amplitudes(values, rig)
    except ValueError:   # no four oscillatory modes at these values (a diverging short fit)
        excitation = {}
    top = max((v for m, v in excitation.items() if m in WANTED_MODES), default=0.0)
    rel_exc = {m: v / top if top > 0 else 0.0 for m, v in excitation.items()}
    good, push = advice(relative, rel_exc, target)
    return Coaching(float(series.t[-1]), float(series.t[-1] - series.t[0]), sigma, relative, excitation,
                    rel_exc, float(target), good, push)
