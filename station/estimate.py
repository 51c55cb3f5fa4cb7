"""Maximum-likelihood output-error estimation (modified Gauss-Newton, SVD pseudo-inverse, CRLB).

For measurements y_m(t_i) = y(t_i; p) + v_i, eq. (7), with v white, Gaussian and of unknown diagonal
covariance R, the negative log-likelihood minimised over p and R is, up to a constant,

    J(p) = 1/2 sum_j N_j ln R_j(p),     R_j(p) = (1/N_j) sum_i (y_m,ij - y_ij(p))^2

(channel j with N_j present samples). Each iteration holds R at its current estimate and takes a
Gauss-Newton step on the weighted least-squares cost (the relaxation method of Maine & Iliff, used
by NASA's SIDPAC):

    information   Mi = sum_j (1/R_j) S_j^T S_j           (S_j = dy_j/dp, sensitivities)
    gradient      g  = sum_j (1/R_j) S_j^T v_j
    step          dp = Mi^+ g                             (SVD pseudo-inverse)

"Modified": where the full step does not decrease J, the half step is tried, then Levenberg-Marquardt
steps (Mi_n + lambda I)^-1 g_n for increasing lambda, which damp the weakly identified directions
that a plain Gauss-Newton step overshoots on ill-conditioned data (gyro-only logs of a yaw swing,
where most parameters are barely identifiable). Mi is first normalised by its diagonal; singular
values below `svd_threshold` times the largest are dropped, and the dropped parameter combinations
are reported by name. The Cramer-Rao bounds are the diagonal of Mi^+ at the optimum; the bounds
corrected for coloured residuals follow Morelli & Klein (SIDPAC's m_colores):

    Cov_c = Mi^+ [ sum_j (1/R_j^2) S_j^T T(rho_j) S_j ] Mi^+

with T(rho_j) the Toeplitz matrix of channel j's residual autocorrelation.

Sensitivities are exact. A variant with a `sensitivities` method gives them from its tangent-linear
model (the linear variant: station.model.tangent, real arithmetic, the exact derivative of its
discrete recursion and output equation). Any other variant is differentiated by complex step: one
evaluation of a batch of 1 + n complex parameter vectors, the k-th perturbed by i*h along parameter k
(S_k = Im y / h, h = 1e-30 x scale), with no subtractive error and no step-size choice. Finite
differences appear only in the tests, as the check.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .errors import DataError, FitError
from .fitresult import FitResult, Iteration, LabelledMatrix
from .model.variants import Grid, batch, get_variant
from .params import EXCLUDED, Parameter, ParameterSet
from .rig import Rig
from .series import CHANNELS, ImuSeries

CS_STEP = 1e-30


@dataclass(frozen=True)
class FitOptions:
    """Estimator settings.

    max_iterations : Gauss-Newton iterations at most
    Converged when any of
      - the relative cost change |dJ| / max(|J|, N) < cost_tol and no parameter moved by more than
        10 step_tol of its sigma;
      - no parameter moved by more than step_tol of its sigma;
      - the Newton decrement g^T Mi^+ g (twice the cost decrease the next full step predicts, in
        nats; 1e-4 is a step of about 0.01 sigma in the whitened norm) < grad_tol, checked before
        the step is taken;
      - the line search finds no decrease, and the full step is below 10 step_tol sigma (the
        optimum, within the cost's numerical precision).
    svd_threshold : singular values of the normalised information matrix below this fraction of the
                    largest are dropped from the pseudo-inverse (condition number 1e10)
    correlation_warning : correlated pairs above this |rho| are reported
    """

    max_iterations: int = 40
    cost_tol: float = 1e-5
    step_tol: float = 1e-3
    grad_tol: float = 1e-4
    svd_threshold: float = 1e-10
    correlation_warning: float = 0.95


MIN_SAMPLES = 20
MIN_SECONDS = 5.0  # [s] several swing periods are needed (the Beaver's yaw period is 7 s)


def check_series(series: ImuSeries) -> None:
    """Reject data the estimator cannot use, with one clear line."""
    if len(series) < MIN_SAMPLES:
        raise DataError(f"too short a record: {len(series)} samples (at least {MIN_SAMPLES} needed)")
    span = float(series.t[-1] - series.t[0])
    if span < MIN_SECONDS:
        raise DataError(f"too short a record: {span:.2f} s (at least {MIN_SECONDS:g} s, several swing "
                        f"periods, needed)")
    if not series.present:
        raise DataError("no channel holds any finite sample")
    if not np.all(np.diff(series.t) > 0):
        i = int(np.argmin(np.diff(series.t)))
        raise DataError(f"time goes backwards at sample {i + 1}: {series.t[i]:.6f} s then {series.t[i + 1]:.6f} s")


class _Problem:
    """One swing's data, mask, grid and model, evaluated for free-parameter vectors."""

    def __init__(self, model, series: ImuSeries, rig: Rig):
        self.model = model
        self.rig = rig
        self.t = series.t
        self.y = series.y
        self.mask = np.isfinite(series.y)
        self.ym = np.where(self.mask, series.y, 0.0)
        self.n_ch = self.mask.sum(axis=0)
        self.grid = Grid.for_times(series.t)

    def outputs(self, values: dict[str, np.ndarray]) -> np.ndarray:
        return self.model.outputs(values, self.t, self.rig, self.grid)

    def evaluate(self, values, free: list[str], sens: bool = True):
        """Model outputs y (N,6) and, if sens, sensitivities S (n, N, 6) for the free parameters.

        values : every parameter's value by name (a dict, or a ParameterSet)
        A variant with a `sensitivities` method (its tangent-linear model) gives them directly;
        any other is differentiated by complex step.
        """
        vals = values.values() if isinstance(values, ParameterSet) else values
        try:
            with np.errstate(all="ignore"):
                if sens and hasattr(self.model, "sensitivities"):
                    y0, S = self.model.sensitivities(vals, free, self.t, self.rig, self.grid)
                else:
                    y0, S = self.evaluate_complex_step(vals, free, sens)
        except np.linalg.LinAlgError:
            raise FitError("the mass matrix of eq. (3) became singular: the fit diverged "
                           "(check the rig file's lengths and mass, and the data's units)") from None
        if not (np.all(np.isfinite(y0)) and (S is None or np.all(np.isfinite(S)))):
            raise FitError("the model's response became non-finite: the fit diverged "
                           "(check the rig file's lengths and mass, and the data's units)")
        return y0, S

    def evaluate_complex_step(self, values, free: list[str], sens: bool = True):
        """`evaluate` by complex step: a batch of 1 + n complex parameter vectors (no checks)."""
        vals = values.values() if isinstance(values, ParameterSet) else values
        nb = 1 + (len(free) if sens else 0)
        v = {k: np.full(nb, x, dtype=np.complex128) for k, x in vals.items()}
        if sens:
            for k, name in enumerate(free):
                v[name][k + 1] += 1j * CS_STEP * max(1.0, abs(vals[name]))
        y = self.outputs(batch(v))
        y0 = np.real(y[0])
        if not sens:
            return y0, None
        scale = np.array([CS_STEP * max(1.0, abs(vals[n])) for n in free])
        return y0, np.imag(y[1:]) / scale[:, None, None]

    def residuals(self, y0: np.ndarray) -> np.ndarray:
        return np.where(self.mask, self.ym - y0, 0.0)

    def noise_var(self, v: np.ndarray) -> np.ndarray:
        """ML estimate of each channel's noise variance (NaN for absent channels)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.n_ch > 0, (v ** 2).sum(axis=0) / np.maximum(self.n_ch, 1), np.nan)

    def cost(self, v: np.ndarray) -> float:
        R = self.noise_var(v)
        ok = self.n_ch > 0
        return float(0.5 * np.sum(self.n_ch[ok] * np.log(np.maximum(R[ok], 1e-300))))


def _info(S: np.ndarray, v: np.ndarray, R: np.ndarray, mask: np.ndarray):
    """Information matrix and gradient for sensitivities S (n,N,6), residuals v (N,6), variances R (6,)."""
    ok = np.isfinite(R)
    w = np.where(ok, 1.0 / np.sqrt(np.where(ok, R, 1.0)), 0.0)
    Sw = (S * (mask * w)[None]).reshape(S.shape[0], -1)
    Mi = Sw @ Sw.T
    g = Sw @ (v * w).ravel()
    return Mi, g


def _decompose(Mi: np.ndarray, threshold: float):
    """SVD of the diagonal-normalised information matrix: (d, U, s, Vt, keep)."""
    d = np.sqrt(np.diag(Mi))
    U, s, Vt = np.linalg.svd(Mi / np.outer(d, d))
    return d, U, s, Vt, s > threshold * s[0]


def _steps(dec, g: np.ndarray):
    """Candidate steps: Gauss-Newton (SVD pseudo-inverse), its half, then Levenberg-Marquardt."""
    d, U, s, Vt, keep = dec
    proj = U[:, keep].T @ (g / d)
    full = (Vt[keep].T @ (proj / s[keep])) / d
    yield full
    yield 0.5 * full
    for lam in (1e-6, 1e-4, 1e-2, 1e-1, 1.0, 10.0, 100.0):
        yield (Vt[keep].T @ (proj / (s[keep] + lam * s[0]))) / d


def _pinv(dec, names: list[str]):
    """The pseudo-inverse of the information matrix and the dropped directions, by name."""
    d, U, s, Vt, keep = dec
    inv = (Vt[keep].T / s[keep]) @ U[:, keep].T
    dropped = []
    for k in np.where(~keep)[0]:
        vec = Vt[k]
        top = np.argsort(-np.abs(vec))[:3]
        combo = " ".join(f"{vec[i]:+.2f}*{names[i]}" for i in top if abs(vec[i]) > 0.05)
        dropped.append(f"{combo} (singular value {s[k] / s[0]:.1e} of the largest)")
    return inv / np.outer(d, d), dropped


def _coloured_middle(S, v, R, mask):
    """Middle term sum_j (1/R_j^2) S_j^T T(rho_j) S_j of the coloured-residual covariance
    Cov_c = Mi^+ [middle] Mi^+ (Morelli & Klein), via FFT convolutions.

    The residual autocorrelation of each channel is used up to a lag L (its correlation length:
    four times the first lag where |rho(k)/rho(0)| < 2/sqrt(N), at most N/4) with Bartlett weights
    (1 - |k|/(L+1)), which keep the correction positive semi-definite. Summing every lag of the
    sample autocorrelation instead gives sum_k rho(k) = (sum v)^2 / N, near zero once biases are
    fitted, and a corrected bound smaller than the Cramer-Rao bound even for white residuals.
    """
    n = S.shape[0]
    mid = np.zeros((n, n))
    N = v.shape[0]
    nfft = 1 << int(np.ceil(np.log2(2 * N)))
    for j in range(v.shape[1]):
        nj = int(mask[:, j].sum())
        if not np.isfinite(R[j]) or nj < 2:
            continue
        vj = v[:, j] * mask[:, j]
        fv = np.fft.rfft(vj, nfft)
        acf = np.fft.irfft(np.abs(fv) ** 2, nfft)[:N] / nj
        small = np.nonzero(np.abs(acf[1:]) < 2.0 / np.sqrt(nj) * acf[0])[0]
        first = int(small[0]) + 1 if small.size else N
        L = int(min(max(4 * first, 1), N // 4))
        lags = np.arange(L + 1)
        acf = acf[:L + 1] * (1.0 - lags / (L + 1.0))
        kern = np.concatenate([acf[::-1], acf[1:]])  # lags -L..L
        Sj = S[:, :, j] * mask[None, :, j]
        m = 1 << int(np.ceil(np.log2(N + 2 * L + 1)))
        TS = np.fft.irfft(np.fft.rfft(Sj, m, axis=1) * np.fft.rfft(kern, m)[None], m, axis=1)[:, L:L + N]
        mid += (Sj @ TS.T) / R[j] ** 2
    return 0.5 * (mid + mid.T)


class _Swing:
    """One swing in a (possibly joint) fit: its problem, local parameter set and name map.

    local names are the variant's own (r, sigma_0, ...); global names are the same for parameters
    shared by every swing of a joint fit and suffixed '#k' for swing k's own parameters.
    """

    def __init__(self, prob: _Problem, local: ParameterSet, to_global: dict[str, str]):
        self.prob = prob
        self.local = local
        self.to_global = to_global

    def evaluate(self, gvals: dict[str, float], free: list[str], sens: bool = True):
        """y0 (N,6) and sensitivities (len(free), N, 6) to the global free parameters."""
        vals = {n: gvals[g] for n, g in self.to_global.items()}
        lfree = [n for n, g in self.to_global.items() if g in free]
        y0, S_local = self.prob.evaluate(vals, lfree, sens)
        if not sens:
            return y0, None
        S = np.zeros((len(free),) + y0.shape)
        for k, n in enumerate(lfree):
            S[free.index(self.to_global[n])] = S_local[k]
        return y0, S


def _solve(swings: list[_Swing], gps: ParameterSet, opts: FitOptions, progress):
    """The modified Gauss-Newton iterations on the summed likelihood of every swing."""
    warnings: list[str] = []
    free = gps.free_names()

    def evaluate_all(vals, sens=True):
        out = [sw.evaluate(vals, free, sens) for sw in swings]
        return [o[0] for o in out], [o[1] for o in out]

    def residuals(ys):
        return [sw.prob.residuals(y) for sw, y in zip(swings, ys)]

    def cost(vs):
        return sum(sw.prob.cost(v) for sw, v in zip(swings, vs))

    def info(Ss, vs):
        Mi, g = 0.0, 0.0
        for sw, S, v in zip(swings, Ss, vs):
            m, gg = _info(S, v, sw.prob.noise_var(v), sw.prob.mask)
            Mi, g = Mi + m, g + gg
        return Mi, g

    vals = gps.values()
    ys, Ss = evaluate_all(vals)
    # parameters that do not affect the outputs leave the fit, by name
    influence = sum(np.sqrt((S ** 2 * sw.prob.mask[None]).sum(axis=(1, 2))) for sw, S in zip(swings, Ss))
    none = [n for n, s in zip(free, influence) if not np.isfinite(s) or s == 0.0]
    if none:
        warnings.append("parameters that do not affect the outputs (excluded): " + ", ".join(none))
        for n in none:
            gps = gps.with_status(n, EXCLUDED, "does not affect the measured outputs")
        keep = [i for i, n in enumerate(free) if n not in none]
        free = [free[i] for i in keep]
        Ss = [S[keep] for S in Ss]
    if not free:
        raise FitError("no free parameter affects the measured outputs")

    vs = residuals(ys)
    J = cost(vs)
    history = [Iteration(J, float("nan"), {n: vals[n] for n in free})]
    converged, reason = False, "maximum iterations reached"
    N_total = float(sum(sw.prob.n_ch.sum() for sw in swings))
    lo = np.array([gps[n].bounds[0] for n in free])
    hi = np.array([gps[n].bounds[1] for n in free])
    for _ in range(opts.max_iterations):
        Mi, g = info(Ss, vs)
        dec = _decompose(Mi, opts.svd_threshold)
        Minv, _ = _pinv(dec, free)
        dp = Minv @ g
        decrement = float(g @ dp)
        sig = np.sqrt(np.maximum(np.diag(Minv), 1e-300))
        if decrement < opts.grad_tol and len(history) > 1:
            converged, reason = True, "the next step would change the cost by less than the tolerance"
            break
        p_old = np.array([vals[n] for n in free])
        accepted = False
        for k, cand in enumerate(_steps(dec, g)):
            p_new = np.clip(p_old + cand, lo, hi)
            trial = dict(vals)
            trial.update(zip(free, p_new.tolist()))
            # the full Gauss-Newton step is nearly always taken: evaluate it with its sensitivities
            with_sens = k == 0
            try:
                y_try, S_try = evaluate_all(trial, sens=with_sens)
            except FitError:
                continue
            v_try = residuals(y_try)
            J_try = cost(v_try)
            if np.isfinite(J_try) and J_try < J:
                accepted = True
                break
        if not accepted:
            if float(np.max(np.abs(dp) / sig)) < 10 * opts.step_tol or decrement < 10 * opts.grad_tol:
                converged, reason = True, "at the optimum (no further decrease of the cost)"
            else:
                reason = "the line search found no decrease of the cost: the fit diverged"
            break
        step = float(np.max(np.abs(p_new - p_old) / sig))
        dJ = J - J_try
        vals, J, vs, ys = trial, J_try, v_try, y_try
        history.append(Iteration(J, step, {n: vals[n] for n in free}))
        if progress is not None:
            progress(history[-1])
        if with_sens:
            Ss = S_try
        else:
            ys, Ss = evaluate_all(vals)
        rel = abs(dJ) / max(abs(J), N_total)
        if (rel < opts.cost_tol and step < 10 * opts.step_tol) or step < opts.step_tol:
            converged, reason = True, "cost change, parameter step or gradient below tolerance"
            break

    gps = gps.with_values(vals)
    Mi, _ = info(Ss, vs)
    cov, dropped = _pinv(_decompose(Mi, opts.svd_threshold), free)
    mid = sum(_coloured_middle(S, v, sw.prob.noise_var(v), sw.prob.mask) for sw, S, v in zip(swings, Ss, vs))
    cov_c = cov @ mid @ cov
    if dropped:
        warnings.append("combinations not identifiable from these data (dropped): " + "; ".join(dropped))
    if not converged:
        warnings.append(f"not converged: {reason}")
    return gps, free, ys, vs, cov, cov_c, dropped, history, converged, reason, warnings


def _linearity_warnings(ps: ParameterSet, names, corr, sigma, opts: FitOptions) -> list[str]:
    """Warn where the Cramer-Rao bounds on the yaw inertia may be optimistic.

    The bound linearises the model about the estimate. e, the c.g.'s lateral offset, enters eq. (3)
    through e^2 and the sway-yaw coupling; where the data do not tell e from zero (|e| < 3 sigma_e)
    the likelihood is curved (and nearly symmetric in the sign of e), and the linearised sigmas on
    Iz_B and Iyz_B, which trade against e, can be too small: the simulation study saw
    |error/sigma| up to 14 on Iz_B with e estimated at 0.02 sigma from zero (docs/estimation.md).
    """
    if "e" not in sigma or sigma["e"] <= 0:
        return []
    e, se = ps["e"].value, sigma["e"]
    if abs(e) >= 3 * se:
        return []
    hit = [n for n in ("Iz_B", "Iyz_B") if n in sigma]
    if not hit:
        return []
    return [f"e = {e:.3g} +- {se:.2g} m is not distinguished from zero: the sigmas of {' and '.join(hit)}, "
            f"which trade against e, may be optimistic (the bounds assume the model is linear in e)"]


def _result(sw: _Swing, model: str, gps, free, y0, v, cov, cov_c, dropped, history, converged, reason,
            warnings, opts: FitOptions) -> FitResult:
    """One swing's FitResult, in its local names, from the (joint) solution."""
    prob = sw.prob
    to_local = {g: n for n, g in sw.to_global.items()}
    idx = [i for i, g in enumerate(free) if g in to_local]
    names = tuple(to_local[free[i]] for i in idx)
    sub = cov[np.ix_(idx, idx)]
    sub_c = cov_c[np.ix_(idx, idx)]
    ps = sw.local.with_values({n: gps[g].value for n, g in sw.to_global.items()})
    for n, g in sw.to_global.items():
        if gps[g].status != ps[n].status:
            ps = ps.with_status(n, gps[g].status, gps[g].reason)
    sigma = dict(zip(names, np.sqrt(np.maximum(np.diag(sub), 0.0))))
    sigma_c = dict(zip(names, np.sqrt(np.maximum(np.diag(sub_c), 0.0))))
    dsd = np.sqrt(np.maximum(np.diag(sub), 1e-300))
    corr = sub / np.outer(dsd, dsd)
    warnings = list(warnings)
    pairs = [(names[a], names[b], corr[a, b]) for a in range(len(names)) for b in range(a + 1, len(names))
             if abs(corr[a, b]) > opts.correlation_warning]
    if pairs:
        warnings.insert(1 if warnings and warnings[0].startswith("parameters that") else 0,
                        "correlated pairs (|rho| > %.2f): " % opts.correlation_warning
                        + ", ".join(f"{a}~{b} ({c:+.3f})" for a, b, c in pairs))
    warnings += _linearity_warnings(ps, names, corr, sigma, opts)
    R = prob.noise_var(v)
    resid = np.where(prob.mask, v, np.nan)
    rms = {c: float(np.sqrt(np.nanmean(resid[:, j] ** 2))) if prob.n_ch[j] else float("nan")
           for j, c in enumerate(CHANNELS)}
    noise = {c: float(np.sqrt(R[j])) if np.isfinite(R[j]) else float("nan") for j, c in enumerate(CHANNELS)}
    hist = [Iteration(h.cost, h.step, {to_local[g]: x for g, x in h.values.items() if g in to_local})
            for h in history]
    return FitResult(
        model=model, converged=converged, reason=reason, iterations=len(history) - 1, params=ps,
        sigma=sigma, sigma_corrected=sigma_c, covariance=LabelledMatrix(names, sub),
        correlation=LabelledMatrix(names, corr), history=hist, t=prob.t.copy(),
        y_meas=prob.y.copy(), y_model=np.where(prob.mask, y0, np.nan), residuals=resid,
        noise_std=noise, residual_rms=rms, dropped=list(dropped), warnings=warnings)


def fit(series: ImuSeries, rig: Rig, model: str = "linear", params: ParameterSet | None = None,
        options: FitOptions | None = None, progress=None) -> FitResult:
    """Estimate the model's free parameters from one swing; returns a FitResult (inputs unchanged).

    series : the swing's samples (t [s], y in F_M [rad/s, m/s^2], NaN for absent channels)
    rig : the rig file's content
    model : a registered model variant name
    params : start values and statuses; default: station.start.start_parameters from rig and data
    progress : optional callable(Iteration) called after each iteration
    """
    return fit_joint([(series, rig)], model, shared=(), params=None if params is None else [params],
                     options=options, progress=progress)[0]


def fit_joint(swings, model: str = "linear", shared=("r", "e", "Iy_B", "Iz_B", "Iyz_B"),
              params: list[ParameterSet] | None = None, options: FitOptions | None = None,
              progress=None) -> list[FitResult]:
    """Fit several swings jointly: `shared` parameters are common, every other one is per swing.

    swings : sequence of (ImuSeries, Rig), e.g. several swings of one load condition and attitude
    shared : parameter names estimated once for all swings (default: the inertia characteristics);
             each swing keeps its own initial state, IMU orientation, biases, damping, ...
    Returns one FitResult per swing in the variant's own names; shared parameters carry the joint
    estimate and sigma in every one of them. With one swing this is `fit`.
    """
    from .start import start_parameters

    opts = options or FitOptions()
    mdl = get_variant(model)
    shared = tuple(shared)
    items: list[_Swing] = []
    gparams: dict[str, Parameter] = {}
    for k, (series, rig) in enumerate(swings):
        check_series(series)
        prob = _Problem(mdl, series, rig)
        local = params[k] if params is not None else start_parameters(mdl, rig, series, prob.grid)
        to_global = {}
        for p in local:
            g = p.name if (len(swings) == 1 or p.name in shared) else f"{p.name}#{k}"
            to_global[p.name] = g
            if g not in gparams:
                gparams[g] = replace(p, name=g)
        items.append(_Swing(prob, local, to_global))
    gps = ParameterSet(gparams.values())
    sol = _solve(items, gps, opts, progress)
    gps, free, ys, vs, cov, cov_c, dropped, history, converged, reason, warnings = sol
    return [_result(sw, model, gps, free, y, v, cov, cov_c, dropped, history, converged, reason,
                    warnings, opts) for sw, y, v in zip(items, ys, vs)]
