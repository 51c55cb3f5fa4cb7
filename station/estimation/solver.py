"""Maximum-likelihood output-error estimation: modified Gauss-Newton, SVD pseudo-inverse, Cramer-Rao bounds.

On the likelihood of station.estimation.problem, each iteration holds R at its current estimate and
takes a Gauss-Newton step on the weighted least-squares cost (the relaxation method of Maine &
Iliff, used by NASA's SIDPAC):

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

Sensitivities are exact: each variant gives them beside its model (station.model.contract), by its
tangent-linear model or by complex step. Finite differences appear only in the tests, as the check.
Several swings may be solved together (a joint fit): the likelihood is the sum of theirs.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..errors import FitError
from ..params import EXCLUDED, ParameterSet
from .identifiability import DroppedDirection
from .problem import Problem, information
from .result import Iteration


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


@dataclass
class SwingTerm:
    """One swing in a (possibly joint) solve: its problem, local parameter set and name map.

    local names are the variant's own (r, sigma_0, ...); global names are the same for parameters
    shared by every swing of a joint fit and suffixed '#k' for swing k's own parameters.
    """

    prob: Problem
    local: ParameterSet
    to_global: dict[str, str]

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


@dataclass
class Solution:
    """What the solver found, in global names (see SwingTerm).

    params : the final parameter set (values, and statuses: unaffected parameters excluded)
    free : the free parameters, the order of every matrix below
    outputs, residuals, sensitivities : per swing, y (N,6), v (N,6), S (n, N, 6) at the optimum
    covariance : Mi^+ (n, n), Cramer-Rao;  covariance_corrected : for coloured residuals
    unaffected : free parameters with zero sensitivity (excluded from the fit)
    dropped : directions removed by the SVD threshold
    history : one Iteration per accepted step (index 0: the start)
    converged, reason : why the iterations stopped
    """

    params: ParameterSet
    free: list[str]
    outputs: list[np.ndarray]
    residuals: list[np.ndarray]
    sensitivities: list[np.ndarray]
    covariance: np.ndarray
    covariance_corrected: np.ndarray
    unaffected: tuple[str, ...]
    dropped: tuple[DroppedDirection, ...]
    history: list[Iteration] = field(default_factory=list)
    converged: bool = False
    reason: str = ""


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


def pseudo_inverse(dec, names: list[str]) -> tuple[np.ndarray, tuple[DroppedDirection, ...]]:
    """The pseudo-inverse of the information matrix and the dropped directions, by name."""
    d, U, s, Vt, keep = dec
    inv = (Vt[keep].T / s[keep]) @ U[:, keep].T
    dropped = tuple(DroppedDirection(dict(zip(names, Vt[k].tolist())), float(s[k] / s[0]))
                    for k in np.where(~keep)[0])
    return inv / np.outer(d, d), dropped


def coloured_middle(S, v, R, mask):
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


def solve(swings: list[SwingTerm], gps: ParameterSet, opts: FitOptions,
          progress: Callable[[Iteration], None] | None = None) -> Solution:
    """The modified Gauss-Newton iterations on the summed likelihood of every swing."""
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
            m, gg = information(S, v, sw.prob.noise_var(v), sw.prob.mask)
            Mi, g = Mi + m, g + gg
        return Mi, g

    vals = gps.values()
    ys, Ss = evaluate_all(vals)
    # parameters that do not affect the outputs leave the fit, by name
    influence = sum(np.sqrt((S ** 2 * sw.prob.mask[None]).sum(axis=(1, 2))) for sw, S in zip(swings, Ss))
    unaffected = tuple(n for n, s in zip(free, influence) if not np.isfinite(s) or s == 0.0)
    if unaffected:
        for n in unaffected:
            gps = gps.with_status(n, EXCLUDED, "does not affect the measured outputs")
        keep = [i for i, n in enumerate(free) if n not in unaffected]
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
        Minv, _ = pseudo_inverse(dec, free)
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
    cov, dropped = pseudo_inverse(_decompose(Mi, opts.svd_threshold), free)
    mid = sum(coloured_middle(S, v, sw.prob.noise_var(v), sw.prob.mask) for sw, S, v in zip(swings, Ss, vs))
    return Solution(gps, free, ys, vs, Ss, cov, cov @ mid @ cov, unaffected, dropped, history,
                    converged, reason)
