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
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ..params import ParameterSet
from ..rig import Rig
from .propagate import Grid

STEP_BYTES = 32e6
"""Memory for the complex-step temporaries [bytes]: each member of the batch of 1 + n holds its
trajectory and outputs (MEMBER_BYTES per sample), so a long record is taken a block of samples at a
time (`sensitivity_blocks` of the linear family) or a few members at a time (the extended family's
`sensitivities`). Every member's arithmetic is its own: the result does not depend on the grouping."""
MEMBER_BYTES = 450  # complex states (8) and forces (4) on the grid, outputs (6), per sample [bytes]

WHOLE_BYTES = 8e6
"""A variant with a cheaper whole-record derivative (the linear model's tangent-linear one) uses it
while its S takes at most this many bytes; a longer record's comes by complex step in blocks."""

BLOCK_SAMPLES = 4096
"""Samples per block of `Variant.sensitivity_blocks` when the caller names none."""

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


def batch_matrix(dtype, rows: list) -> np.ndarray:
    """The matrix of `rows` (lists of entries): (rows, cols) for scalar entries, (B, rows, cols) where
    entries are (B,) arrays, a batch of parameter vectors at once (station.model.generated builds
    eq. (3)'s matrices with it); the integer entry 0 stays zero without a write."""
    shapes = {getattr(v, "shape", ()) for row in rows for v in row} - {()}
    shape = () if not shapes else shapes.pop() if len(shapes) == 1 else np.broadcast_shapes(*shapes)
    out = np.zeros(shape + (len(rows), len(rows[0])), dtype=dtype)
    for i, row in enumerate(rows):
        for j, v in enumerate(row):
            if not (isinstance(v, int) and v == 0):
                out[..., i, j] = v
    return out


def complex_step_batch(values: Mapping[str, float], free: Sequence[str]) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """A batch of 1 + len(free) complex parameter vectors, member k + 1 stepped by i h_k along free[k],
    and the steps h (len(free),)."""
    h = np.array([CS_STEP * max(1.0, abs(values[n])) for n in free])
    names = list(values)
    # one (P, B) block, a row per parameter (one allocation; each row a contiguous view)
    block = np.empty((len(names), 1 + len(free)), dtype=np.complex128)
    block[:] = np.array([values[n] for n in names], dtype=np.complex128)[:, None]
    v = dict(zip(names, block))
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

    def free_response(self, values: Mapping[str, float], t: np.ndarray, rig: Rig, grid: Grid | None = None
                      ) -> tuple[np.ndarray, np.ndarray] | None:
        """Outputs y0 (N, 6) and the initial state's sensitivities S (8, N, 6) with zero damping and
        a zero initial state (the start values' least squares), where the variant has them in closed
        form; None (the default) sends the caller to `sensitivity_blocks`."""
        return None

    def sensitivities(self, values: Mapping[str, float], free: Sequence[str], t: np.ndarray, rig: Rig,
                      grid: Grid | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Outputs y0 (N, 6) and exact sensitivities S (len(free), N, 6), S[k] = dy0 / d free[k].

        Default: one complex-step batch through `outputs`.
        """
        v, h = complex_step_batch(values, free)
        y = self.outputs(batch(v), t, rig, grid or Grid.for_times(t))
        return np.real(y[0]), np.imag(y[1:]) / h[:, None, None]

    def concurrent_sensitivities(self, n_free: int, n_samples: int) -> bool:
        """Whether `sensitivity_blocks` for n_free free parameters and n_samples samples runs no
        parallel (prange) kernel, so that several swings' may run in threads at once: numba's
        workqueue threading layer, the one every machine has, forbids concurrent parallel launches.
        Default False (the complex-step batches are parallel kernels)."""
        return False

    def sensitivity_blocks(self, values: Mapping[str, float], free: Sequence[str], t: np.ndarray, rig: Rig,
                           grid: Grid | None = None, block: int | None = None
                           ) -> Iterator[tuple[int, int, np.ndarray, np.ndarray]]:
        """The outputs and sensitivities of `sensitivities` a block of samples at a time: (a, b,
        y0 (b - a, 6), S (len(free), b - a, 6)) for the samples a..b-1, in order, covering the record.

        A variant that can propagate in pieces overrides it so that no array spans the record (the
        extended family: station.model.extended); the default computes `sensitivities` at once and
        yields it in views of `block` samples (at most BLOCK_SAMPLES).
        """
        y0, S = self.sensitivities(values, free, t, rig, grid)
        step = int(block) if block else BLOCK_SAMPLES
        for a in range(0, t.size, step):
            b = min(a + step, t.size)
            yield a, b, y0[a:b], S[:, a:b]
