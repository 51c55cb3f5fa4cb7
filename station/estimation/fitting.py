"""Fitting swings: `fit` (one swing) and `fit_joint` (several swings sharing the inertia parameters).

Both build the swings' likelihood terms (station.estimation.problem), solve them together
(station.estimation.solver) and return one FitResult per swing, in the variant's own names; the
inputs are never modified.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np

from ..constants import INERTIA
from ..model import get_variant
from ..model.contract import batch
from ..model.equations import INITIAL_STATE
from ..params import Parameter, ParameterSet
from ..rig import Rig
from ..series import CHANNELS, ImuSeries
from .identifiability import (YAW_SHARE, DroppedDirection, HeldDirection, Identifiability, correlated_pairs,
                              linearity_finding, pair_combination, render, yaw_combination)
from .problem import Problem, check_series
from .result import FitResult, Iteration, LabelledMatrix
from .solver import FitOptions, Solution, SwingTerm, each_swing, solve
from .start import start_parameters


def _result(sw: SwingTerm, model: str, sol: Solution, y0: np.ndarray, v: np.ndarray,
            opts: FitOptions) -> FitResult:
    """One swing's FitResult, in its local names, from the (joint) solution."""
    prob = sw.prob
    gps, free = sol.params, sol.free
    to_local = {g: n for n, g in sw.to_global.items()}
    idx = [i for i, g in enumerate(free) if g in to_local]
    names = tuple(to_local[free[i]] for i in idx)
    sub = sol.covariance[np.ix_(idx, idx)]
    sub_c = sol.covariance_corrected[np.ix_(idx, idx)]
    ps = sw.local.with_values({n: gps[g].value for n, g in sw.to_global.items()})
    for n, g in sw.to_global.items():
        if gps[g].status != ps[n].status:
            ps = ps.with_status(n, gps[g].status, gps[g].reason)
    sigma = dict(zip(names, np.sqrt(np.maximum(np.diag(sub), 0.0))))
    sigma_c = dict(zip(names, np.sqrt(np.maximum(np.diag(sub_c), 0.0))))
    dsd = np.sqrt(np.maximum(np.diag(sub), 1e-300))
    corr = sub / np.outer(dsd, dsd)
    cond = sub if sol.conditional is None else sol.conditional[np.ix_(idx, idx)]
    dropped, held = _undetermined(sol, ps, names, (sub, sub_c, cond), prob.rig.half_separation)
    in_held = {n for h in held for n, _ in h.leading(k=len(h.direction))}
    ident = Identifiability(
        unaffected=sol.unaffected,
        correlated=correlated_pairs(names, corr, opts.correlation_warning),
        dropped=dropped,
        weak=linearity_finding(ps.values(), sigma, in_held),
        threshold=opts.correlation_warning,
        held=held)
    R = prob.noise_var(v)
    resid = np.where(prob.mask, v, np.nan)
    # v is 0 where a sample is absent: the RMS over the present samples is sqrt(R_j) itself
    noise = {c: float(np.sqrt(R[j])) if np.isfinite(R[j]) else float("nan") for j, c in enumerate(CHANNELS)}
    rms = {c: noise[c] if prob.n_ch[j] else float("nan") for j, c in enumerate(CHANNELS)}
    hist = [Iteration(h.cost, h.step, {to_local[g]: x for g, x in h.values.items() if g in to_local})
            for h in sol.history]
    return FitResult(
        model=model, converged=sol.converged, reason=sol.reason, iterations=len(sol.history) - 1, params=ps,
        sigma=sigma, sigma_corrected=sigma_c, covariance=LabelledMatrix(names, sub),
        correlation=LabelledMatrix(names, corr), history=hist, t=prob.t.copy(),
        y_meas=prob.y.copy(), y_model=np.where(prob.mask, y0, np.nan), residuals=resid,
        noise_std=noise, residual_rms=rms, identifiability=ident,
        warnings=render(ident, sol.converged, sol.reason), covariance_corrected=LabelledMatrix(names, sub_c))


def _undetermined(sol: Solution, ps: ParameterSet, names: tuple[str, ...],
                  covariances: tuple[np.ndarray, np.ndarray, np.ndarray], half_separation: float
                  ) -> tuple[tuple[DroppedDirection, ...], tuple[HeldDirection, ...]]:
    """The solution's dropped and held directions (in the solution's names, as every swing of a
    joint fit shares them) with what the data determine instead, in one swing's terms: the yaw
    combination I_psi on the direction with the largest e component (at least YAW_SHARE), a pair
    combination on the other held ones where it can be named.

    covariances : the swing's Cramer-Rao and corrected covariances, and the Cramer-Rao one with the
        held directions fixed (identifiability.yaw_combination)
    """
    dropped, held = list(sol.dropped), list(sol.held)
    values = ps.values()
    units = {p.name: p.unit for p in ps}
    held = [replace(h, determined=pair_combination(h, values, names, covariances, units)) for h in held]
    weights = [abs(x.direction.get("e", 0.0)) for x in (*held, *dropped)]
    if weights and max(weights) >= YAW_SHARE and "Iz_B" in names:
        k = int(np.argmax(weights))
        yaw = yaw_combination(values, names, covariances, units["Iz_B"], half_separation)
        if k < len(held):
            held[k] = replace(held[k], determined=yaw)
        else:
            dropped[k - len(held)] = replace(dropped[k - len(held)], determined=yaw)
    return tuple(dropped), tuple(held)


def load_kernels(rig: Rig, model: str) -> None:
    """Load the compiled kernels a fit of `model` runs (from the kernel cache; compiled if it is
    empty): one pass of its sensitivities and of the linear model's (the start values') over 5 s
    of 20 Hz samples at the model's default parameter values, and of the model's outputs alone, the
    outputs dropped. For a process
    that fits later and must not pay the load then (the live fit process, while the first swing is
    recorded)."""
    t = np.arange(100) * 0.05
    for name in dict.fromkeys((model, "linear")):
        variant = get_variant(name)
        ps = variant.default_parameters(rig)
        for _ in variant.sensitivity_blocks(ps.values(), ps.free_names(), t, rig):
            pass
        if name != "linear":   # its outputs alone (complex arithmetic: other kernels than its sensitivities')
            variant.outputs(batch(ps.values()), t, rig)


def fit(series: ImuSeries, rig: Rig, model: str = "linear", params: ParameterSet | None = None,
        options: FitOptions | None = None, progress: Callable[[Iteration], None] | None = None) -> FitResult:
    """Estimate the model's free parameters from one swing; returns a FitResult (inputs unchanged).

    series : the swing's samples (t [s], y in F_M [rad/s, m/s^2], NaN for absent channels)
    rig : the rig's values
    model : a registered model variant name (station.model.VARIANTS)
    params : start values and statuses; default: station.estimation.start.start_parameters
    progress : optional callable(Iteration) called after each iteration
    """
    return fit_joint([(series, rig)], model, shared=(), params=None if params is None else [params],
                     options=options, progress=progress)[0]


def fit_joint(swings: Sequence[tuple[ImuSeries, Rig]], model: str = "linear", shared: Sequence[str] = INERTIA,
              params: list[ParameterSet] | None = None, options: FitOptions | None = None,
              progress: Callable[[Iteration], None] | None = None) -> list[FitResult]:
    """Fit several swings jointly: `shared` parameters are common, every other one is per swing.

    swings : sequence of (ImuSeries, Rig), e.g. several swings of one load condition and attitude
    shared : parameter names estimated once for all swings (default: the inertia characteristics);
             each swing keeps its own initial state, IMU orientation, biases, damping, ...
    Returns one FitResult per swing in the variant's own names; shared parameters carry the joint
    estimate and sigma in every one of them. With one swing this is `fit`.
    """
    opts = options or FitOptions()
    mdl = get_variant(model)
    shared = tuple(shared)
    items: list[SwingTerm] = []
    gparams: dict[str, Parameter] = {}
    probs = []
    for series, rig in swings:
        check_series(series)
        probs.append(Problem(mdl, series, rig))
    if params is None:
        # each swing's start values; their least squares runs the start model's sensitivities to the
        # initial state and up to three rate biases, in threads where those run no parallel kernel
        starter = mdl.start_model()
        serial_only = not all(starter.concurrent_sensitivities(len(INITIAL_STATE) + 3, p.t.size) for p in probs)

        def start(k: int) -> ParameterSet:
            series, rig = swings[k]
            return start_parameters(mdl, rig, series, probs[k].grid)

        params = each_swing(start, range(len(probs)), not serial_only)
    for k, ((series, rig), prob) in enumerate(zip(swings, probs)):
        local = params[k]
        to_global = {}
        for p in local:
            g = p.name if (len(swings) == 1 or p.name in shared) else f"{p.name}#{k}"
            to_global[p.name] = g
            if g not in gparams:
                gparams[g] = p if g == p.name else replace(p, name=g)
        items.append(SwingTerm(prob, local, to_global))
    sol = solve(items, ParameterSet(gparams.values()), opts, progress)
    return [_result(sw, model, sol, y, v, opts) for sw, y, v in zip(items, sol.outputs, sol.residuals)]
