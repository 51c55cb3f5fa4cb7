"""The model-variant contract: what a model of the suspended body gives the estimator and the simulator.

A variant is one class (one module), registered by name in station.model (see docs/architecture.md,
"How to add a model variant"). It declares

    name, description        its registry name and one line on what it models
    default_parameters(rig)  every parameter with its unit, default status and start value
    outputs(v, t, rig, grid) the six IMU outputs for a batch of parameter vectors
    sensitivities(...)       the outputs and their exact derivatives by every free parameter

and, for the simulator, `trajectory` (the state-space right-hand side and the output equation in
their reference form). The derivative stands beside the model, as astropy.modeling keeps
`fit_deriv` beside `evaluate`: the default here is the complex step through `outputs` (exact to
rounding, S_k = Im y(p + i h e_k) / h with h = 1e-30 max(1, |p_k|)); a variant with an analytic or
tangent-linear derivative overrides it (the linear variant: station.model.tangent). The estimator
calls `sensitivities` and nothing else, so it never needs to know which.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ..params import ParameterSet
from ..rig import Rig
from .propagate import Grid

CS_STEP = 1e-30
"""Complex step, times max(1, |p|): far below rounding, so no subtractive error and no step choice."""


def batch(v: Mapping[str, object]) -> dict[str, np.ndarray]:
    """Parameter values as complex (B,) arrays of one common batch size."""
    out = {}
    for k, x in v.items():
        a = x if isinstance(x, np.ndarray) and x.dtype == np.complex128 and x.ndim == 1 else \
            np.atleast_1d(np.asarray(x, dtype=np.complex128))
        out[k] = a
    nb = max(a.size for a in out.values())
    return {k: a if a.size == nb else np.broadcast_to(a, (nb,)) for k, a in out.items()}


def complex_step_batch(values: Mapping[str, float], free: Sequence[str]) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """A batch of 1 + len(free) complex parameter vectors, member k + 1 stepped by i h_k along free[k],
    and the steps h (len(free),)."""
    h = np.array([CS_STEP * max(1.0, abs(values[n])) for n in free])
    v = {k: np.full(1 + len(free), x, dtype=np.complex128) for k, x in values.items()}
    for k, name in enumerate(free):
        v[name][k + 1] += 1j * h[k]
    return v, h


@dataclass(frozen=True)
class Trajectory:
    """A variant's reference equations for one parameter vector, for the simulator.

    rhs : x' = rhs(t, x), the state-space right-hand side [state units / s]
    observe : y (N, 6) in F_M [rad/s, m/s^2] from states x (N, n_states)
    x0 : the initial state at t = 0
    """

    rhs: Callable[[float, np.ndarray], np.ndarray]
    observe: Callable[[np.ndarray], np.ndarray]
    x0: np.ndarray


class Variant(ABC):
    """A model of the suspended body and its IMU; see the module docstring for the contract."""

    name: str = ""
    description: str = ""
    states: tuple[str, ...] = ()

    @abstractmethod
    def default_parameters(self, rig: Rig) -> ParameterSet:
        """Every parameter of the variant with its default status, and start values from the rig."""

    @abstractmethod
    def outputs(self, values: Mapping[str, np.ndarray], t: np.ndarray, rig: Rig,
                grid: Grid | None = None) -> np.ndarray:
        """Outputs y (B, N, 6) in F_M [rad/s, m/s^2] at sample times t (N,) [s].

        values maps every parameter name to a (B,) array, complex for complex-step derivatives;
        the computation must be analytic in them (no abs, no comparisons on imaginary parts).
        """

    @abstractmethod
    def trajectory(self, values: Mapping[str, float], rig: Rig) -> Trajectory:
        """The reference right-hand side and output equation for one real parameter vector."""

    def start_model(self) -> "Variant":
        """The variant whose outputs start values are found with (its own, or a cheaper one whose
        outputs are the same to first order: the linear model for its extensions)."""
        return self

    def sensitivities(self, values: Mapping[str, float], free: Sequence[str], t: np.ndarray, rig: Rig,
                      grid: Grid | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Outputs y0 (N, 6) and exact sensitivities S (len(free), N, 6), S[k] = dy0 / d free[k].

        Default: one complex-step batch through `outputs`.
        """
        v, h = complex_step_batch(values, free)
        y = self.outputs(batch(v), t, rig, grid or Grid.for_times(t))
        return np.real(y[0]), np.imag(y[1:]) / h[:, None, None]
