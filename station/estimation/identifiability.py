"""What the data do not determine, as typed findings (lmfit's "did not affect the fit", SIDPAC's singular values).

    Identifiability
      unaffected   free parameters whose sensitivities are zero: they leave the fit (excluded)
      correlated   pairs of estimates with |rho| above the warning level
      dropped      directions of the normalised information matrix whose singular value fell below
                   the SVD threshold, removed from the pseudo-inverse, by parameter name
      weak_e       e not distinguished from zero, where the linearised bounds on Iz_B and Iyz_B may
                   be optimistic (see `linearity_finding`)

The CLI, the JSON and the Rerun view render these; nothing parses the rendered text.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class CorrelatedPair:
    """Two estimates whose correlation coefficient rho [-] exceeds the warning level."""

    a: str
    b: str
    rho: float


@dataclass(frozen=True)
class DroppedDirection:
    """A combination of parameters the data do not determine: a right singular vector of the
    diagonal-normalised information matrix (unit length, by name) and its singular value relative to
    the largest [-]."""

    direction: dict[str, float]
    singular_value: float

    def leading(self, k: int = 3, floor: float = 0.05) -> list[tuple[str, float]]:
        """The k largest components with |coefficient| > floor, largest first."""
        names = list(self.direction)
        vec = np.array([self.direction[n] for n in names])
        top = np.argsort(-np.abs(vec))[:k]
        return [(names[i], float(vec[i])) for i in top if abs(vec[i]) > floor]

    def text(self) -> str:
        combo = " ".join(f"{c:+.2f}*{n}" for n, c in self.leading())
        return f"{combo} (singular value {self.singular_value:.1e} of the largest)"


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

    def to_json(self) -> dict[str, Any]:
        """The findings as JSON-ready data."""
        return {
            "unaffected": list(self.unaffected),
            "correlated": [{"a": p.a, "b": p.b, "rho": float(p.rho)} for p in self.correlated],
            "correlation_threshold": self.threshold,
            "dropped": [{"direction": {k: float(v) for k, v in d.direction.items()},
                         "singular_value": float(d.singular_value)} for d in self.dropped],
            "weak": [{"name": w.name, "value": float(w.value), "sigma": float(w.sigma),
                      "affected": list(w.affected)} for w in self.weak],
        }


def render(ident: Identifiability, converged: bool, reason: str) -> list[str]:
    """The warning lines of a fit: unaffected parameters, correlated pairs, dropped combinations,
    non-convergence, weak linearisation (this order)."""
    lines = []
    if ident.unaffected:
        lines.append("parameters that do not affect the outputs (excluded): " + ", ".join(ident.unaffected))
    if ident.correlated:
        lines.append("correlated pairs (|rho| > %.2f): " % ident.threshold
                     + ", ".join(f"{p.a}~{p.b} ({p.rho:+.3f})" for p in ident.correlated))
    if ident.dropped:
        lines.append("combinations not identifiable from these data (dropped): "
                     + "; ".join(d.text() for d in ident.dropped))
    if not converged:
        lines.append(f"not converged: {reason}")
    lines += [w.text() for w in ident.weak]
    return lines


def correlated_pairs(names: tuple[str, ...], corr: np.ndarray, threshold: float) -> tuple[CorrelatedPair, ...]:
    """Pairs (a before b in `names`) with |corr| > threshold."""
    return tuple(CorrelatedPair(names[a], names[b], float(corr[a, b]))
                 for a in range(len(names)) for b in range(a + 1, len(names)) if abs(corr[a, b]) > threshold)


def linearity_finding(values: dict[str, float], sigma: dict[str, float]) -> tuple[WeakLinearisation, ...]:
    """Where the Cramer-Rao bounds on the yaw inertia may be optimistic.

    The bound linearises the model about the estimate. e, the c.g.'s lateral offset, enters eq. (3)
    through e^2 and the sway-yaw coupling; where the data do not tell e from zero (|e| < 3 sigma_e)
    the likelihood is curved (and nearly symmetric in the sign of e), and the linearised sigmas on
    Iz_B and Iyz_B, which trade against e, can be too small: the simulation study saw
    |error/sigma| up to 14 on Iz_B with e estimated at 0.02 sigma from zero (docs/estimation.md).
    """
    if "e" not in sigma or sigma["e"] <= 0:
        return ()
    e, se = values["e"], sigma["e"]
    if abs(e) >= 3 * se:
        return ()
    hit = tuple(n for n in ("Iz_B", "Iyz_B") if n in sigma)
    if not hit:
        return ()
    return (WeakLinearisation("e", float(e), float(se), hit),)
