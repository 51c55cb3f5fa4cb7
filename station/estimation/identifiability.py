"""What the data do not determine, as typed findings (lmfit's "did not affect the fit", SIDPAC's singular values).

    Identifiability
      unaffected   free parameters whose sensitivities are zero: they leave the fit (excluded)
      correlated   pairs of estimates with |rho| above the warning level
      dropped      directions of the normalised information matrix whose singular value fell below
                   the SVD threshold, removed from the pseudo-inverse, by parameter name
      held         directions the solver recognised during the iterations as not determined by the
                   data (Gauss-Newton creeping along a curved valley, station.estimation.solver) and
                   held at their values, each with the combination that the data do determine
                   where it can be named (`yaw_combination`, `pair_combination`)
      weak_e       e not distinguished from zero, where the linearised bounds on Iz_B and Iyz_B may
                   be optimistic (see `linearity_finding`)

The CLI, the JSON and the Rerun view render these; nothing parses the rendered text.

What the data determine where e is not determined (a held or dropped direction with e among its
leading components: `yaw_combination`). In eq. (3) e couples the yaw to the longitudinal sway
(M_sigma,psi = -R_o e, K_sigma,psi = -e g); eliminating the sway from the yaw mode (its shape is
sigma = e psi / R_o: the c.g. stays where it is, the body turns about it) leaves

    omega_psi^2 = g (d^2 - e^2) / (R_o Iz_B / m)

the bifilar pendulum with arms at d + e and d - e from the c.g. (I = m g a b T^2 / (4 pi^2 l)). A
gyro-only yaw swing measures omega_psi, hence only

    I_psi = Iz_B d^2 / (d^2 - e^2)     [kg m^2]   (= Iz_B + (Iz_B / d^2) e^2 + O(e^4))

the yaw inertia the period gives for e = 0 (m g d^2 / (R_o omega_psi^2), upstream's bifilar formula).
Iz_B and e trade along the valley I_psi = const; Iz_B + m e^2, the inertia about the suspension's
centre line, is not what the period fixes (Iz_B / d^2 is 2-4 m on the Crazyflie rigs, 5.2 m on
the Beaver's; tests/test_undetermined.py tells the two apart by 17-53 sigma).
"""
from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class CorrelatedPair:
    """Two estimates whose correlation coefficient rho [-] exceeds the warning level."""

    a: str
    b: str
    rho: float


def _leading(direction: dict[str, float], k: int, floor: float) -> list[tuple[str, float]]:
    names = list(direction)
    vec = np.array([direction[n] for n in names])
    top = np.argsort(-np.abs(vec))[:k]
    return [(names[i], float(vec[i])) for i in top if abs(vec[i]) > floor]


@dataclass(frozen=True)
class DeterminedCombination:
    """A function of the parameters that the data determine where a held direction leaves its
    parts undetermined.

    name : how it is written (e.g. "Iz_B*d^2/(d^2-e^2)");  unit : its unit
    value : its estimate [unit]
    sigma, sigma_corrected : its bounds (Cramer-Rao, and corrected for coloured residuals) from the
        fit's covariance, which includes the linearised spread of the held directions [unit]
    sigma_held : its Cramer-Rao bound with the held directions fixed at their values [unit]; equal
        to sigma where no held direction moves it (gradient orthogonal to every held direction)
    gradient : d(combination)/d(parameter) at the estimate, by name [unit / parameter unit]
    description : one line on what it is
    """

    name: str
    value: float
    sigma: float
    sigma_corrected: float
    sigma_held: float
    unit: str
    gradient: dict[str, float]
    description: str

    def text(self) -> str:
        narrower = self.sigma_held < 0.5 * self.sigma  # then say how much the held values matter
        held = f" ({self.sigma_held:.2g} with the held directions fixed)" if narrower else ""
        return f"{self.name} = {self.value:.6g} +- {self.sigma:.2g}{held} {self.unit}"


@dataclass(frozen=True)
class DroppedDirection:
    """A combination of parameters the data do not determine: a right singular vector of the
    diagonal-normalised information matrix (unit length, by name) and its singular value relative to
    the largest [-]; `determined`: what the data determine instead, where it can be named (the
    e-Iz_B valley: `yaw_combination`), else None."""

    direction: dict[str, float]
    singular_value: float
    determined: DeterminedCombination | None = None

    def leading(self, k: int = 3, floor: float = 0.05) -> list[tuple[str, float]]:
        """The k largest components with |coefficient| > floor, largest first."""
        return _leading(self.direction, k, floor)

    def text(self) -> str:
        return _text(self, f"(singular value {self.singular_value:.1e} of the largest)")


@dataclass(frozen=True)
class HeldDirection:
    """A direction the data do not determine, recognised during the iterations and held there.

    direction : unit right singular vector of the diagonal-normalised information matrix when it was
        held, by name [-] (as DroppedDirection)
    singular_value : its singular value relative to the largest then [-]
    linearity : lambda, the actual cost change over its one-sigma probe divided by the linearised
        one [-] (1 for a quadratic cost; station.estimation.solver.FitOptions)
    iteration : the iteration at which it was held (0: before the first step)
    sigma_step : the one-sigma displacement along it then, by name [each parameter's unit]
    values : the values at which the leading parameters were held [their units]
    determined : what the data determine instead (None where no combination could be named)
    """

    direction: dict[str, float]
    singular_value: float
    linearity: float
    iteration: int
    sigma_step: dict[str, float]
    values: dict[str, float]
    determined: DeterminedCombination | None = None

    def leading(self, k: int = 3, floor: float = 0.05) -> list[tuple[str, float]]:
        """The k largest components with |coefficient| > floor, largest first."""
        return _leading(self.direction, k, floor)

    def text(self) -> str:
        at = ", ".join(f"{n} = {self.values[n]:.4g}" for n, _ in self.leading() if n in self.values)
        return _text(self, f"held at {at} (from iteration {self.iteration})")


def _text(d: DroppedDirection | HeldDirection, middle: str) -> str:
    """A direction's leading components, `middle`, and what is determined instead, in one phrase."""
    line = " ".join(f"{c:+.2f}*{n}" for n, c in d.leading()) + f" {middle}"
    if d.determined is not None:
        line += f"; determined: {d.determined.text()}"
    return line


@dataclass(frozen=True)
class WeakLinearisation:
    """A parameter not distinguished from zero (|value| < 3 sigma) that others trade against
    nonlinearly, so their Cramer-Rao bounds may be optimistic.

    name : the weak parameter (e);  value, sigma : its estimate and bound [its unit]
    affected : the parameters whose bounds may be optimistic (Iz_B, Iyz_B)
    """

    name: str
    value: float
    sigma: float
    affected: tuple[str, ...]

    def text(self) -> str:
        return (f"{self.name} = {self.value:.3g} +- {self.sigma:.2g} m is not distinguished from zero: the "
                f"sigmas of {' and '.join(self.affected)}, which trade against {self.name}, may be optimistic "
                f"(the bounds assume the model is linear in {self.name})")


@dataclass(frozen=True)
class Identifiability:
    """The identifiability findings of one fit (see the module docstring); `threshold` is the
    correlation warning level |rho| [-]."""

    unaffected: tuple[str, ...] = ()
    correlated: tuple[CorrelatedPair, ...] = ()
    dropped: tuple[DroppedDirection, ...] = ()
    weak: tuple[WeakLinearisation, ...] = ()
    threshold: float = 0.95
    held: tuple[HeldDirection, ...] = ()

    def to_json(self) -> dict[str, Any]:
        """The findings as JSON-ready data."""
        return {
            "unaffected": list(self.unaffected),
            "correlated": [{"a": p.a, "b": p.b, "rho": float(p.rho)} for p in self.correlated],
            "correlation_threshold": self.threshold,
            "dropped": [{"direction": {k: float(v) for k, v in d.direction.items()},
                         "singular_value": float(d.singular_value),
                         "determined": _combination_json(d.determined)} for d in self.dropped],
            "weak": [{"name": w.name, "value": float(w.value), "sigma": float(w.sigma),
                      "affected": list(w.affected)} for w in self.weak],
            "held": [_held_json(h) for h in self.held],
        }


def _num(x: float) -> float | None:
    """JSON has no NaN or infinity: null instead."""
    return float(x) if np.isfinite(x) else None


def _combination_json(d: DeterminedCombination | None) -> dict[str, Any] | None:
    return None if d is None else {
        "name": d.name, "value": _num(d.value), "sigma": _num(d.sigma),
        "sigma_corrected": _num(d.sigma_corrected), "sigma_held": _num(d.sigma_held), "unit": d.unit,
        "gradient": {k: float(v) for k, v in d.gradient.items()}, "description": d.description}


def _held_json(h: HeldDirection) -> dict[str, Any]:
    return {"direction": {k: float(v) for k, v in h.direction.items()},
            "singular_value": float(h.singular_value), "linearity": _num(h.linearity),
            "iteration": int(h.iteration),
            "sigma_step": {k: _num(v) for k, v in h.sigma_step.items()},
            "values": {k: float(v) for k, v in h.values.items()},
            "determined": _combination_json(h.determined)}


def render(ident: Identifiability, converged: bool, reason: str) -> list[str]:
    """The warning lines of a fit: unaffected parameters, correlated pairs, dropped combinations,
    held directions, non-convergence, weak linearisation (this order)."""
    lines = []
    if ident.unaffected:
        lines.append("parameters that do not affect the outputs (excluded): " + ", ".join(ident.unaffected))
    if ident.correlated:
        lines.append("correlated pairs (|rho| > %.2f): " % ident.threshold
                     + ", ".join(f"{p.a}~{p.b} ({p.rho:+.3f})" for p in ident.correlated))
    if ident.dropped:
        lines.append("combinations not identifiable from these data (dropped): "
                     + "; ".join(d.text() for d in ident.dropped))
    if ident.held:
        lines.append("directions the data do not determine (held during the fit): "
                     + "; ".join(h.text() for h in ident.held))
    if not converged:
        lines.append(f"not converged: {reason}")
    lines += [w.text() for w in ident.weak]
    return lines


def correlated_pairs(names: tuple[str, ...], corr: np.ndarray, threshold: float) -> tuple[CorrelatedPair, ...]:
    """Pairs (a before b in `names`) with |corr| > threshold."""
    return tuple(CorrelatedPair(names[a], names[b], float(corr[a, b]))
                 for a in range(len(names)) for b in range(a + 1, len(names)) if abs(corr[a, b]) > threshold)


def linearity_finding(values: dict[str, float], sigma: dict[str, float],
                      held: Collection[str] = ()) -> tuple[WeakLinearisation, ...]:
    """Where the Cramer-Rao bounds on the yaw inertia may be optimistic.

    The bound linearises the model about the estimate. e, the c.g.'s lateral offset, enters eq. (3)
    through e^2 and the sway-yaw coupling; where the data do not tell e from zero (|e| < 3 sigma_e)
    the likelihood is curved (and nearly symmetric in the sign of e), and the linearised sigmas on
    Iz_B and Iyz_B, which trade against e, can be too small: the simulation study saw
    |error/sigma| up to 14 on Iz_B with e estimated at 0.02 sigma from zero (docs/estimation.md).

    held : parameters in a held direction; a held e is reported as held (HeldDirection, with the
    combination the data determine), not here.
    """
    if "e" not in sigma or sigma["e"] <= 0 or "e" in held:
        return ()
    e, se = values["e"], sigma["e"]
    if abs(e) >= 3 * se:
        return ()
    hit = tuple(n for n in ("Iz_B", "Iyz_B") if n in sigma)
    if not hit:
        return ()
    return (WeakLinearisation("e", float(e), float(se), hit),)


YAW_SHARE = 0.3
"""e is undetermined when a held or dropped direction gives it at least this (unit, normalised)
component [-]: then Iz_B is not determined either, and the yaw combination is reported."""

PAIR_SHARE = 0.9
"""A held direction is named by a linear combination of its two leading parameters when they carry
at least this share of its squared length [-] (elsewhere only its leading components are told)."""


def _bound(grad: dict[str, float], names: tuple[str, ...],
           covariances: tuple[np.ndarray, ...]) -> tuple[float, ...]:
    """sqrt(grad^T Cov grad) for each covariance (NaN where grad names a parameter not in names)."""
    idx = {n: i for i, n in enumerate(names)}
    if not all(n in idx for n in grad):
        return tuple(float("nan") for _ in covariances)
    gv = np.zeros(len(names))
    for n, c in grad.items():
        gv[idx[n]] = c
    return tuple(float(np.sqrt(max(gv @ cov @ gv, 0.0))) for cov in covariances)


def yaw_combination(values: dict[str, float], names: tuple[str, ...],
                    covariances: tuple[np.ndarray, np.ndarray, np.ndarray], unit: str,
                    half_separation: float) -> DeterminedCombination | None:
    """I_psi = Iz_B d^2 / (d^2 - e^2) [kg m^2], the yaw inertia a yaw swing's period determines (the
    module docstring), with its bounds; None if |e| >= d (no bifilar yaw mode).

    values : the estimates (e [m], Iz_B [kg m^2]);  names : the fit's free parameters
    covariances : the fit's Cramer-Rao and corrected covariances, and the Cramer-Rao covariance with
        the held directions fixed (DeterminedCombination's sigma, sigma_corrected, sigma_held)
    half_separation : d [m]
    """
    d2 = half_separation ** 2
    e, iz = values["e"], values["Iz_B"]
    if not e * e < d2:
        return None
    f = d2 / (d2 - e * e)
    grad = {"Iz_B": f, "e": 2.0 * e * iz * f / (d2 - e * e)}
    if "e" not in names:  # e fixed: I_psi is Iz_B scaled
        grad = {"Iz_B": f}
    return DeterminedCombination(
        "Iz_B*d^2/(d^2-e^2)", iz * f, *_bound(grad, names, covariances), unit, grad,
        "the yaw inertia the yaw period determines, m g d^2/(R_o omega_psi^2): Iz_B for e = 0")


def pair_combination(held: HeldDirection, values: dict[str, float], names: tuple[str, ...],
                     covariances: tuple[np.ndarray, np.ndarray, np.ndarray],
                     units: dict[str, str]) -> DeterminedCombination | None:
    """Where two parameters a (the more held) and b carry PAIR_SHARE of a held direction: the linear
    combination b + k a, k = -h_b / h_a (h the direction in parameter units, HeldDirection.sigma_step),
    which does not change along the held direction [b's unit]; else None. covariances as for
    yaw_combination."""
    lead = held.leading(k=2, floor=0.0)
    if len(lead) < 2 or lead[0][1] ** 2 + lead[1][1] ** 2 < PAIR_SHARE:
        return None
    (a, _), (b, _) = lead
    ha, hb = held.sigma_step.get(a, float("nan")), held.sigma_step.get(b, float("nan"))
    if not (np.isfinite(ha) and np.isfinite(hb)) or ha == 0.0 or a not in values or b not in values:
        return None
    k = -hb / ha
    grad = {b: 1.0, a: k}
    ua, ub = units.get(a, ""), units.get(b, "")
    per = f" [{ub}/({ua})]" if ua != ub and ua and ub else ""
    return DeterminedCombination(
        f"{b} {'+' if k >= 0 else '-'} {abs(k):.4g}*{a}", values[b] + k * values[a],
        *_bound(grad, names, covariances), ub, grad,
        f"the combination of {b} and {a} that does not change along the held direction (coefficient{per})")
