"""Error budget: what the uncertainty of the inputs measured by hand adds to each estimate.

The estimator holds the rig's measured values fixed (the pendulum length R_o, the half-separation
d, the mass m, the IMU's y_M, the arms' mass, the filter delay); its Cramer-Rao bounds are honest
about the noise and silent about these. With a 1-sigma uncertainty sigma_c for each input c (the
rig file's [uncertainty] table, docs/rig-file.md), the consider covariance gives its share:

At the optimum the gradient of the likelihood vanishes, S_p^T W (y_m - y(p, c)) = 0, with S_p the
sensitivities to the free parameters p and W = diag(1/R_j) the noise weights. Moving the input c
moves the optimum by (implicit function theorem, Gauss-Newton approximation as the solver's)

    dp/dc = -M^+ S_p^T W S_c ,     M = S_p^T W S_p  (the information matrix, M^+ its pseudo-inverse)

where S_c = dy/dc is found by a central difference of the model's outputs with the input moved by
+-sigma_c. Each input's contribution to parameter i is (dp_i/dc) sigma_c; independent inputs add
their covariances, and the total is

    P_total = M^+ + sum_c (dp/dc)(dp/dc)^T sigma_c^2        (correlations between estimates kept)

so sigma_total_i = sqrt(P_total,ii). An input the model estimates (a free parameter of the same
quantity, e.g. x_M, or R_o under `pendulum-length`) contributes nothing: the data decide it, and its
spread is in M^+ already.

Pure: arrays and dataclasses in, a Budget out.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from ..errors import StationError
from ..model import get_variant
from ..params import FREE
from ..rig import UNCERTAIN, Rig
from ..series import ImuSeries
from .problem import Problem
from .result import FitResult, LabelledMatrix

PARAMETER_OF = {"pendulum_length": "R_o", "arm_mass": "arm_mass",
                "imu.position.x": "x_M", "imu.position.y": "y_M", "imu.position.z": "z_M"}
"""The model parameter that carries an input, where a model variant has one (its value, not the
rig's, then enters the outputs)."""


@dataclass(frozen=True)
class Budget:
    """The error budget of one fit.

    sources : the inputs with a stated, non-zero uncertainty, in UNCERTAIN order
    input_sigma : each source's stated 1-sigma [its unit: UNCERTAIN]
    estimated : sources the model estimates (a free parameter carries them): no contribution
    unstated : inputs the rig file gives no uncertainty for (taken as exact: the report says so)
    sensitivity : {PARAMETER: {SOURCE: dp/dc}} [parameter unit per source unit]
    contribution : {PARAMETER: {SOURCE: |dp/dc| sigma_c}} [parameter unit]
    sigma_noise : the Cramer-Rao sigma of each free parameter (the fit's)
    sigma_total : sqrt of the diagonal of covariance below
    covariance : P_total, labelled by free-parameter name
    """

    sources: tuple[str, ...]
    input_sigma: dict[str, float]
    estimated: tuple[str, ...]
    unstated: tuple[str, ...]
    sensitivity: dict[str, dict[str, float]]
    contribution: dict[str, dict[str, float]]
    sigma_noise: dict[str, float]
    sigma_total: dict[str, float]
    covariance: LabelledMatrix
    notes: list[str] = field(default_factory=list)

    def source_unit(self, source: str) -> str:
        return UNCERTAIN[source][0]

    def dominant(self, name: str) -> tuple[str, float]:
        """The largest single share of parameter `name`'s sigma_total: ("noise" or a source, value)."""
        shares = {"noise": self.sigma_noise[name], **self.contribution.get(name, {})}
        k = max(shares, key=lambda s: shares[s])
        return k, shares[k]


def perturbed(rig: Rig, series: ImuSeries, values: Mapping[str, float], source: str,
              delta: float) -> tuple[Rig, ImuSeries, dict[str, float]]:
    """The rig, series and parameter values with input `source` moved by `delta` [source unit].

    A filter delay that is larger by delta puts every sample delta earlier (t = t_acq - delay:
    station.io.importers); an input a model parameter carries (PARAMETER_OF) is moved in both.
    """
    vals = dict(values)
    if source == "filter_delay":
        moved = ImuSeries(series.t - delta, series.y, series.t_acq, series.meta)
        return dataclasses.replace(rig, filter_delay=rig.filter_delay + delta), moved, vals
    par = PARAMETER_OF.get(source)
    if par is not None and par in vals:
        vals[par] = vals[par] + delta
    if source.startswith("imu.position."):
        pos = list(rig.imu_position)
        pos["xyz".index(source[-1])] += delta
        return dataclasses.replace(rig, imu_position=tuple(pos)), series, vals
    if source == "arm_mass":
        if rig.arm_mass is None:
            raise StationError("an arm_mass uncertainty needs an arm_mass in the rig file")
        return dataclasses.replace(rig, arm_mass=rig.arm_mass + delta), series, vals
    field_name = {"pendulum_length": "pendulum_length", "half_separation": "half_separation",
                  "mass": "mass", "arm_cg": "arm_cg", "arm_inertia": "arm_inertia"}[source]
    old = getattr(rig, field_name)
    if old is None:
        raise StationError(f"an {source} uncertainty needs an {source} in the rig file")
    return dataclasses.replace(rig, **{field_name: old + delta}), series, vals


def _applies(source: str, rig: Rig, result: FitResult) -> str | None:
    """None if the input enters this fit's model; else why its uncertainty is left out."""
    par = PARAMETER_OF.get(source)
    if par is not None and par in result.params and result.params[par].status == FREE:
        return "estimated"
    if source in ("arm_mass", "arm_cg", "arm_inertia") and "arm_mass" not in result.params:
        return "not in the model"
    if source in ("arm_cg", "arm_inertia", "arm_mass") and getattr(rig, source) is None:
        return "not in the rig file"
    return None


def consider(result: FitResult, rig: Rig, uncertainty: Mapping[str, float] | None = None,
             series: ImuSeries | None = None) -> Budget:
    """The error budget of `result` (a fit of `series` in `rig`) for the inputs' 1-sigma uncertainties.

    uncertainty : {SOURCE: sigma} (station.rig.UNCERTAIN names); default: the rig's own
    series : the fitted swing (default: the result's own samples, result.t and result.y_meas)
    """
    unc = dict(rig.uncertainty if uncertainty is None else uncertainty)
    unknown = sorted(set(unc) - set(UNCERTAIN))
    if unknown:
        raise StationError(f"unknown uncertainty source(s) {unknown} (expected: {', '.join(UNCERTAIN)})")
    if series is None:
        series = ImuSeries(result.t, result.y_meas)
    names = list(result.covariance.names)
    C = result.covariance.matrix
    sigma_noise = {n: float(result.sigma[n]) for n in names}
    unstated = tuple(s for s in UNCERTAIN if s not in unc and _applies(s, rig, result) is None)
    todo = [s for s in UNCERTAIN if unc.get(s, 0.0) != 0.0 and _applies(s, rig, result) is None]
    if not todo:        # nothing to add: no model evaluation
        return Budget((), {}, tuple(s for s in UNCERTAIN if unc.get(s, 0.0) and _applies(s, rig, result)
                                    == "estimated"), unstated, {n: {} for n in names}, {n: {} for n in names},
                      sigma_noise, dict(sigma_noise), LabelledMatrix(tuple(names), C.copy()),
                      [f"{s}: uncertainty given but {_applies(s, rig, result)}; left out" for s in UNCERTAIN
                       if unc.get(s, 0.0) and _applies(s, rig, result) not in (None, "estimated")])
    mdl = get_variant(result.model)
    vals = result.params.values()
    prob = Problem(mdl, series, rig)
    y0, S = prob.evaluate(vals, names)
    R = prob.noise_var(prob.residuals(y0))
    ok = np.isfinite(R) & (prob.n_ch > 0)
    w = np.where(ok, 1.0 / np.where(ok, R, 1.0), 0.0)
    SW = (S * (prob.mask * w)[None]).reshape(len(names), -1)

    sources: list[str] = []
    estimated: list[str] = []
    notes: list[str] = []
    sens: dict[str, dict[str, float]] = {n: {} for n in names}
    contrib: dict[str, dict[str, float]] = {n: {} for n in names}
    P = C.copy()
    for src in UNCERTAIN:
        sig = float(unc.get(src, 0.0))
        if sig == 0.0:
            continue
        why = _applies(src, rig, result)
        if why == "estimated":
            estimated.append(src)
            continue
        if why is not None:
            notes.append(f"{src}: uncertainty given but {why}; left out")
            continue
        ys = []
        for h in (sig, -sig):
            r2, s2, v2 = perturbed(rig, series, vals, src, h)
            ys.append(Problem(mdl, s2, r2).evaluate(v2, [], sens=False)[0])
        Sc = np.where(prob.mask, (ys[0] - ys[1]) / (2.0 * sig), 0.0)
        g = -C @ (SW @ Sc.ravel())                      # dp/dc
        P += np.outer(g, g) * sig ** 2
        sources.append(src)
        for n, gi in zip(names, g):
            sens[n][src] = float(gi)
            contrib[n][src] = float(abs(gi) * sig)
    total = {n: float(np.sqrt(max(P[i, i], 0.0))) for i, n in enumerate(names)}
    return Budget(tuple(sources), {s: float(unc[s]) for s in sources}, tuple(estimated), unstated,
                  sens, contrib, sigma_noise, total, LabelledMatrix(tuple(names), P), notes)
