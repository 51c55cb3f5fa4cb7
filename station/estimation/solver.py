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

Held directions: what the data do not determine. A direction can be far above the SVD threshold
and still not be determined: a gyro-only yaw swing leaves e and Iz_B on a curved valley (only
Iz_B d^2/(d^2 - e^2) is measured, station.estimation.identifiability), and Gauss-Newton, whose
quadratic model is the valley's tangent, creeps along it by a fraction of a nat per iteration
without converging. The solver recognises this in two steps (constants in FitOptions):

1. Creeping (`_creeping`). After an accepted step, with the predicted decrease of the full
   Gauss-Newton step Delta_pred = g^T Mi^+ g / 2 [nats] and the actual decrease Delta_J [nats]:

       Delta_pred > hold_decrease,   Delta_J < hold_ratio Delta_pred,   step < hold_step

   The promised gain is significant (above 1/2 nat: 2 Delta J = 1 is chi^2_1 at one sigma), the
   step realised less than a quarter of it (the trust-region convention for a poor quadratic
   model), and no parameter moved by as much as its own sigma. One such step is ordinary
   nonlinearity on the way to the optimum, which the line search and the Levenberg-Marquardt
   damping handle; hold_patience (2) of them in a row are Gauss-Newton failing again and again in
   the same place: creeping. A line search that finds no decrease at all, with Delta_pred above
   hold_decrease, counts as creeping at once.
2. Probing (`_probe`), at the point reached: every direction v_k of the normalised information
   matrix (singular value s_k) is displaced by its linearised one sigma,
   delta_k = D^-1 v_k / sqrt(s_k) (D = sqrt(diag Mi), so delta_k^T Mi delta_k = 1), both ways:

       lambda_k = [J(p + delta_k) + J(p - delta_k) - 2 J(p)] / [q(+) + q(-)]        [-]

   q the quadratic model's change, -g^T delta + delta^T Mi delta / 2 (q(+) + q(-) = 1 nat unless a
   bound clips the probe). lambda_k = 1 for a cost that is quadratic over one sigma; to leading
   order lambda_k - 1 = |H_k / 2|^2 - v^T H_k, H_k the outputs' second difference over the probe
   (whitened: Bates & Watts' curvature at one sigma) and v the whitened residuals. A direction with
   |lambda_k - 1| > hold_linearity, where the quadratic model is wrong by more than its own
   prediction inside one sigma, is not determined by these data in the sense the Cramer-Rao bound
   and the Gauss-Newton step assume: it is held. Directions below the SVD threshold are held
   without probing (lambda = inf; so is a probe at which the model diverges), at most
   hold_fraction of the free parameters' directions in all, the weakest first.

lambda alone does not decide: the Beaver's e direction has lambda ~ 30 at the optimum with the
accelerometers (a parameter-effects curvature) and Gauss-Newton converges there in 3 steps with
honest bounds; only a creeping fit is probed, so a fit that converges without creeping is not
touched.

A held direction is a constraint c^T dp = 0 on every later step, c = D v_k (the normalised metric
when it was held): the parameters keep their current values along it (the held values are
reported; a start value would need a jump off the valley). The information matrix is reduced to
the complement of the held constraints (an orthonormal basis B of it in the normalised coordinates:
Mi_r = B^T Mi_n B) before the SVD, and the iterations converge in the determined directions.
Holding steers the iterations only: the reported covariance stays the pseudo-inverse of the whole
information matrix at the end (large along the held directions: the data's linearised bounds, as
without holding). The conditional covariance with the held directions fixed,
D^-1 B Mi_r^+ B^T D^-1 (Solution.conditional), gives a determined combination its second bound,
sigma_held: a function whose gradient is orthogonal to every held direction has the same bound
either way; one that a held direction moves (the yaw inertia, through a held Iyz_B) has the larger
sigma, and the difference says how much the held values matter. Without a held
direction every step is the plain modified Gauss-Newton one, number for number. The probes cost two
model evaluations (outputs only) per direction, and only where the fit creeps.

Sensitivities are exact: each variant gives them beside its model (station.model.contract), by its
tangent-linear model or by complex step. Finite differences appear only in the tests, as the check.
Several swings may be solved together (a joint fit): the likelihood is the sum of theirs.
"""
from __future__ import annotations

import os
import threading
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor, wait
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from .. import _aot
from ..errors import FitError
from ..params import EXCLUDED, ParameterSet
from .identifiability import DroppedDirection, HeldDirection
from .problem import Moments, Problem, place_matrix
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
    Held directions (the module docstring): a step creeps when the full Gauss-Newton step predicts
    more than hold_decrease [nats] (1/2: one sigma of the likelihood), the accepted step realised
    less than hold_ratio of it (1/4, the trust-region convention) and moved no parameter by
    hold_step of its sigma (1); after hold_patience (2) creeping steps in a row every direction is
    probed, and held where its one-sigma linearity ratio lambda is off 1 by more than
    hold_linearity (1: the quadratic model's error exceeds its own prediction), at most
    hold_fraction (1/2) of the free parameters. hold = False switches the recognition off (the
    plain modified Gauss-Newton iterations).
    """

    max_iterations: int = 40
    cost_tol: float = 1e-5
    step_tol: float = 1e-3
    grad_tol: float = 1e-4
    svd_threshold: float = 1e-10
    correlation_warning: float = 0.95
    hold: bool = True
    hold_decrease: float = 0.5
    hold_ratio: float = 0.25
    hold_step: float = 1.0
    hold_patience: int = 2
    hold_linearity: float = 1.0
    hold_fraction: float = 0.5


MAX_SWING_THREADS = 4
"""Most threads a joint fit evaluates its swings on (STATION_SWING_THREADS overrides, 1 for none)."""

_pool: tuple[int, ThreadPoolExecutor] | None = None
_pool_lock = threading.Lock()


def swing_threads() -> int:
    """Threads for the swings of a joint fit: STATION_SWING_THREADS if set, else the CPUs this
    process may run on, at most MAX_SWING_THREADS."""
    try:
        return max(int(os.environ["STATION_SWING_THREADS"]), 1)
    except (KeyError, ValueError):
        pass
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(cpus, MAX_SWING_THREADS))


THREADS_PAY_SWINGS = 32
"""With an ahead-of-time module whose twins hold the GIL (one built before they released it:
station._aot.releases_gil), a joint fit in a process whose JIT tangent kernels are not loaded yet
runs its swings serially by the twins below this many swings: the threads, which then need the
JIT, gain ~30 % of the swings' time on 2 cores (13 ms a 30 s swing on this project's machine), and
numba's first-use initialisation with the kernels' loading costs ~0.45 s once. Twins that release
the GIL serve the swing threads themselves."""


def each_swing(fn: Callable, items: Iterable, concurrent: bool) -> list:
    """[fn(item) for item in items], the items in threads at once where `concurrent` (the work runs
    no parallel kernel: Variant.concurrent_sensitivities), more than one thread is allowed and the
    threads' JIT kernels are loaded or worth loading (THREADS_PAY_SWINGS). The swings are
    independent blocks of the likelihood and every sum over them is taken in order afterwards, so
    the result is the same, number for number, either way (the twins' numbers are the JIT's). A
    pool per process (a forked child makes its own)."""
    global _pool
    items = list(items)
    n = swing_threads()
    if (concurrent and len(items) < THREADS_PAY_SWINGS and _aot.load() is not None and not _aot.releases_gil()
            and not _aot.jit_loaded()):
        concurrent = False
    if not concurrent or n < 2 or len(items) < 2:
        return [fn(x) for x in items]
    with _pool_lock:
        if _pool is None or _pool[0] != os.getpid():
            _pool = (os.getpid(), ThreadPoolExecutor(max_workers=n, thread_name_prefix="station-swing"))
        pool = _pool[1]
    futures = [pool.submit(_in_thread, fn, x) for x in items]
    wait(futures)   # every swing ended before anything leaves, an error of one of them included
    return [f.result() for f in futures]


def _in_thread(fn: Callable, x):
    """fn(x) in a swing thread: its kernels overlap the other threads', so each runs serially and
    releases the GIL (station._aot.threads: the twins where they release it, else the JIT's)."""
    with _aot.threads():
        return fn(x)


@dataclass
class SwingTerm:
    """One swing in a (possibly joint) solve: its problem, local parameter set and name map.

    local names are the variant's own (r, sigma_0, ...); global names are the same for parameters
    shared by every swing of a joint fit and suffixed '#k' for swing k's own parameters.
    """

    prob: Problem
    local: ParameterSet
    to_global: dict[str, str]

    def _local(self, gvals: dict[str, float], free: list[str]):
        """This swing's parameter values, its free parameters (local names) and their map onto the
        global free ones: their positions among them (len(lfree),) (None: every free parameter is
        this swing's, in order), or, where a swing's parameters are functions of the global ones
        (calibration.TiedSwingTerm), the linear map P (len(free), len(lfree)) with S = P S_local."""
        vals = {n: gvals[g] for n, g in self.to_global.items()}
        lfree = [n for n, g in self.to_global.items() if g in free]
        if [self.to_global[n] for n in lfree] == free:
            return vals, lfree, None
        index = {g: k for k, g in enumerate(free)}
        return vals, lfree, np.array([index[self.to_global[n]] for n in lfree], dtype=np.intp)

    def positions(self, free: list[str]) -> np.ndarray | None:
        """The positions (k,) among the global free parameters of this swing's free ones (where its
        moments are placed: Arrow); None where they are functions of the global ones (a tie)."""
        index = {g: k for k, g in enumerate(free)}
        return np.array([index[g] for g in self.to_global.values() if g in index], dtype=np.intp)

    def evaluate(self, gvals: dict[str, float], free: list[str], sens: bool = True):
        """y0 (N,6) and sensitivities (len(free), N, 6) to the global free parameters."""
        vals, lfree, place = self._local(gvals, free)
        y0, S_local = self.prob.evaluate(vals, lfree, sens)
        if not sens:
            return y0, None
        if place is None:
            return y0, S_local
        if place.ndim == 2:
            return y0, np.tensordot(place, S_local, axes=(1, 0))
        S = np.zeros((len(free),) + S_local.shape[1:])
        S[place] = S_local
        return y0, S

    def moments(self, gvals: dict[str, float], free: list[str]):
        """y0 (N,6) and the sensitivities' moments (station.estimation.problem.Moments) in the
        global free parameters, a block of samples at a time."""
        vals, lfree, place = self._local(gvals, free)
        y0, mom = self.prob.moments(vals, lfree)
        if place is not None and place.ndim == 2:
            return y0, mom.mapped(place)
        return y0, mom.placed(place, len(free))

    def concurrent(self, free: list[str], sens: bool = True) -> bool:
        """Whether this swing's evaluation may run beside another's (each_swing): its sensitivities
        run no parallel kernel (outputs alone go through the complex propagation's: never)."""
        if not sens:
            return False
        lfree = [n for n, g in self.to_global.items() if g in free]
        return self.prob.model.concurrent_sensitivities(len(lfree), self.prob.t.size)

    def coloured_middle(self, gvals: dict[str, float], free: list[str], mom: Moments, v: np.ndarray) -> np.ndarray:
        """The coloured-residual middle term (coloured_middle) of this swing in the global free
        parameters, from its own S (kept in `mom`, else computed once more a block at a time),
        placed among them: bilinear in S, never S padded to every swing's parameters."""
        R = self.prob.noise_var(v)
        if mom.S is not None:
            return mom.mapped_back(coloured_middle(mom.S, v, R, self.prob.mask))
        vals, lfree, place = self._local(gvals, free)
        mid = coloured_middle_blocks(((a, b, S) for a, b, _, S in self.prob.blocks(vals, lfree)),
                                     len(lfree), v, R, self.prob.mask)
        if place is not None and place.ndim == 2:
            return place @ mid @ place.T
        return place_matrix(mid, place, len(free))


@dataclass
class Solution:
    """What the solver found, in global names (see SwingTerm).

    params : the final parameter set (values, and statuses: unaffected parameters excluded)
    free : the free parameters, the order of every matrix below
    outputs, residuals : per swing, y (N,6), v (N,6) at the optimum
    covariance : Mi^+ (n, n), Cramer-Rao;  covariance_corrected : for coloured residuals
    unaffected : free parameters with zero sensitivity (excluded from the fit)
    dropped : directions removed by the SVD threshold
    held : directions recognised as undetermined during the iterations and held (their `determined`
        combinations are left to station.estimation.fitting, which knows the rig)
    conditional : where directions are held, the Cramer-Rao covariance with them fixed (n, n), for
        the combinations the data determine; `covariance` stays that of the data (large along the
        held directions): every parameter's sigma is its linearised bound, as without holding
    history : one Iteration per accepted step (index 0: the start)
    converged, reason : why the iterations stopped
    """

    params: ParameterSet
    free: list[str]
    outputs: list[np.ndarray]
    residuals: list[np.ndarray]
    covariance: np.ndarray
    covariance_corrected: np.ndarray
    unaffected: tuple[str, ...]
    dropped: tuple[DroppedDirection, ...]
    history: list[Iteration] = field(default_factory=list)
    converged: bool = False
    reason: str = ""
    held: tuple[HeldDirection, ...] = ()
    conditional: np.ndarray | None = None


def _decompose(Mi: np.ndarray, threshold: float, held: np.ndarray | None = None):
    """SVD of the diagonal-normalised information matrix: (d, U, s, Vt, keep).

    held : (n, h) constraint covectors c (c^T dp = 0 for every step), or None. With constraints the
    SVD is that of the normalised matrix reduced to their complement, B^T Mi_n B, mapped back (U, Vt
    then have n - h singular directions, all orthogonal to the held ones).
    """
    d = np.sqrt(np.diag(Mi))
    if held is None or held.shape[1] == 0:
        U, s, Vt = np.linalg.svd(Mi / np.outer(d, d))
        return d, U, s, Vt, s > threshold * s[0]
    # c^T dp = (c / d)^T (d dp): in the normalised coordinates the constraints are w = c / d
    Q = np.linalg.qr(held / d[:, None], mode="complete")[0]
    B = Q[:, held.shape[1]:]
    Ur, s, Vrt = np.linalg.svd(B.T @ (Mi / np.outer(d, d)) @ B)
    return d, B @ Ur, s, Vrt @ B.T, s > threshold * s[0]


ARROW_MIN = 64
"""Free parameters from which a joint fit's information matrix is inverted through its block
structure (Arrow) instead of one dense SVD: below, the SVD costs less than a millisecond."""

ARROW_MARGIN = 1e3
"""The block inverse stands for the SVD pseudo-inverse only where a bound on the normalised
matrix's condition proves every singular value above ARROW_MARGIN x svd_threshold x the largest:
then the SVD drops none, and its pseudo-inverse is the inverse."""


@dataclass(frozen=True)
class Arrow:
    """The block structure of a joint fit's information matrix.

    shared : (h,) positions of the free parameters that several swings share
    own : per swing, the positions of its own free parameters (disjoint)

    Each swing's moments are placed among its own and the shared parameters alone (SwingTerm), so
    the entries between two swings' own parameters are zero and the normalised matrix is an arrow,
    N = [[A, B], [B^T, D]] with D = diag(D_1, ..., D_k): `_arrow_inverse` inverts it in flops
    linear in the swings (the dense SVD's grow with their cube).
    """

    shared: np.ndarray
    own: tuple[np.ndarray, ...]

    @classmethod
    def of(cls, positions: list[np.ndarray | None], n: int) -> "Arrow | None":
        """The arrow of swings whose free parameters sit at `positions` among n (SwingTerm.positions);
        None where it would not pay (one swing, n < ARROW_MIN) or a swing's parameters are not a
        subset of the global ones (a tie's linear map)."""
        if len(positions) < 2 or n < ARROW_MIN or any(p is None for p in positions):
            return None
        count = np.zeros(n, dtype=np.intp)
        for p in positions:
            count[p] += 1
        if np.any(count == 0):
            return None
        return cls(np.flatnonzero(count > 1), tuple(p[count[p] == 1] for p in positions))


def _arrow_inverse(N: np.ndarray, arrow: Arrow) -> np.ndarray | None:
    """N^-1 (n, n) of the normalised arrow matrix (Arrow) by its blocks: Cholesky factors of each
    swing's own block D_i and of the Schur complement of D, S = A - sum_i B_i D_i^-1 B_i^T:

        N^-1 = [[S^-1, -S^-1 W^T], [-W S^-1, D^-1 + W S^-1 W^T]],   W = D^-1 B^T

    None where a block is not positive definite (the dense SVD then decides what to drop)."""
    s = arrow.shared
    n = N.shape[0]
    inv = np.zeros((n, n))
    W = np.zeros((n, s.size))   # D^-1 B^T, its rows at the own positions
    schur = N[np.ix_(s, s)]
    try:
        for idx in arrow.own:
            if idx.size == 0:   # a swing whose every free parameter is shared
                continue
            Di = scipy.linalg.cho_solve(scipy.linalg.cho_factor(N[np.ix_(idx, idx)], lower=True, check_finite=False),
                                        np.eye(idx.size), check_finite=False)
            Wi = Di @ N[np.ix_(idx, s)]
            schur = schur - N[np.ix_(s, idx)] @ Wi
            inv[np.ix_(idx, idx)] = Di
            W[idx] = Wi
        Sinv = np.zeros((0, 0)) if s.size == 0 else scipy.linalg.cho_solve(
            scipy.linalg.cho_factor(schur, lower=True, check_finite=False), np.eye(s.size), check_finite=False)
    except np.linalg.LinAlgError:
        return None
    WS = W @ Sinv
    inv[np.ix_(s, s)] = Sinv
    inv[:, s] -= WS
    inv[s, :] -= WS.T
    inv += WS @ W.T
    return inv


class BlockInverse:
    """A decomposition (as `_decompose` returns) of an arrow information matrix by its blocks.

    inverse : Mi^-1 (n, n), which is Mi^+ (no singular value is dropped: ARROW_MARGIN)
    The dense SVD is computed only where a caller needs the singular directions themselves
    (`dense`: the Levenberg-Marquardt steps, the probes of held directions).
    """

    def __init__(self, Mi: np.ndarray, threshold: float, inverse: np.ndarray):
        self.Mi, self.threshold, self.inverse = Mi, threshold, inverse
        self._dense = None

    def dense(self):
        """The dense decomposition (d, U, s, Vt, keep) of `_decompose`."""
        if self._dense is None:
            self._dense = _decompose(self.Mi, self.threshold)
        return self._dense


def decompose(Mi: np.ndarray, threshold: float, held: np.ndarray | None = None, arrow: Arrow | None = None):
    """`_decompose`, or for a joint fit's arrow matrix without held directions its BlockInverse
    where a bound proves the SVD would drop no direction:

        lambda_min >= 1 / ||N^-1||_F,   lambda_max <= max_i sum_j |N_ij|   (Gershgorin)

    so lambda_min / lambda_max above ARROW_MARGIN x threshold keeps every singular value."""
    if arrow is not None and (held is None or held.shape[1] == 0):
        d = np.sqrt(np.diag(Mi))
        with np.errstate(all="ignore"):
            N = Mi / np.outer(d, d)
            inv = _arrow_inverse(N, arrow) if np.all(np.isfinite(N)) else None
            if inv is not None and 1.0 / np.linalg.norm(inv) > ARROW_MARGIN * threshold * np.abs(N).sum(1).max():
                return BlockInverse(Mi, threshold, inv / np.outer(d, d))
    return _decompose(Mi, threshold, held)


def _dense(dec):
    """The dense decomposition (d, U, s, Vt, keep) of either kind."""
    return dec.dense() if isinstance(dec, BlockInverse) else dec


def _steps(dec, g: np.ndarray):
    """Candidate steps: Gauss-Newton (SVD pseudo-inverse), its half, then Levenberg-Marquardt."""
    if isinstance(dec, BlockInverse):
        full, proj = dec.inverse @ g, None
    else:
        d, U, s, Vt, keep = dec
        proj = U[:, keep].T @ (g / d)
        full = (Vt[keep].T @ (proj / s[keep])) / d
    yield full
    yield 0.5 * full
    if proj is None:   # the block inverse: the dense SVD only now that both steps failed
        d, U, s, Vt, keep = dec.dense()
        proj = U[:, keep].T @ (g / d)
    for lam in (1e-6, 1e-4, 1e-2, 1e-1, 1.0, 10.0, 100.0):
        yield (Vt[keep].T @ (proj / (s[keep] + lam * s[0]))) / d


def pseudo_inverse(dec, names: list[str]) -> tuple[np.ndarray, tuple[DroppedDirection, ...]]:
    """The pseudo-inverse of the information matrix and the dropped directions, by name."""
    if isinstance(dec, BlockInverse):
        return dec.inverse, ()
    d, U, s, Vt, keep = dec
    inv = (Vt[keep].T / s[keep]) @ U[:, keep].T
    dropped = tuple(DroppedDirection(dict(zip(names, Vt[k].tolist())), float(s[k] / s[0]))
                    for k in np.where(~keep)[0])
    return inv / np.outer(d, d), dropped


def _creeping(pred: float, actual: float, step: float, opts: FitOptions) -> bool:
    """Whether an accepted step shows Gauss-Newton creeping (the module docstring, step 1).

    pred : the full step's predicted decrease g^T Mi^+ g / 2 [nats];  actual : the accepted step's
    decrease [nats];  step : its largest parameter move [sigma]
    """
    return (opts.hold and pred > opts.hold_decrease and actual < opts.hold_ratio * pred
            and step < opts.hold_step)


def _probe(dec, Mi: np.ndarray, g: np.ndarray, p: np.ndarray, J: float, bounds: tuple[np.ndarray, np.ndarray],
           cost_at: Callable[[np.ndarray], float], limit: int, opts: FitOptions) -> list[tuple[int, float]]:
    """The directions of `dec` to hold, weakest first, as (index, lambda) (module docstring, step 2).

    Mi, g : information matrix and gradient at p;  p : the free parameters [their units];  J : the cost
    there [nats];  bounds : (lo, hi), which clip the probes;  cost_at : the cost at other parameters
    [nats] (inf where the model diverges);  limit : most directions to hold
    """
    d, U, s, Vt, keep = _dense(dec)
    lo, hi = bounds
    found: list[tuple[int, float]] = []
    for k in np.argsort(s):
        if len(found) >= limit:
            break
        lam = float("inf")  # numerically singular: its one sigma has no meaning
        if s[k] > opts.svd_threshold * s[0]:
            delta = Vt[k] / (np.sqrt(s[k]) * d)
            rise, quad = 0.0, 0.0
            with np.errstate(all="ignore"):
                for sign in (1.0, -1.0):
                    step = np.clip(p + sign * delta, lo, hi) - p
                    rise += cost_at(p + step) - J
                    quad += 0.5 * step @ Mi @ step - g @ step  # the quadratic model of J
            if np.isfinite(rise) and quad > 0.0:
                lam = float(rise / quad)
        if abs(lam - 1.0) > opts.hold_linearity:
            found.append((int(k), lam))
    return found


def _acf_kernels(v: np.ndarray, R: np.ndarray, mask: np.ndarray) -> list[np.ndarray | None]:
    """Each channel's residual autocorrelation, Bartlett-weighted, at lags 0..L_j (L_j + 1,)
    (coloured_middle; one transform for every channel); None for an absent or nearly empty channel."""
    N, n_ch = v.shape
    nj = mask.sum(axis=0)
    out: list[np.ndarray | None] = [None] * n_ch
    use = [j for j in range(n_ch) if np.isfinite(R[j]) and nj[j] >= 2]
    if not use:
        return out
    nfft = 1 << int(np.ceil(np.log2(2 * N)))
    # the channels in one transform while its temporaries stay within COLOURED_BYTES (a 30 s
    # swing's six at once), a long record's one at a time (no six-fold peak)
    group = max(1, int(COLOURED_BYTES // (48 * nfft)))
    acfs = np.empty((N, len(use)))
    for a in range(0, len(use), group):
        cols = use[a:a + group]
        fv = np.fft.rfft(v[:, cols] * mask[:, cols], nfft, axis=0)
        acfs[:, a:a + len(cols)] = np.fft.irfft(np.abs(fv) ** 2, nfft, axis=0)[:N] / nj[cols]
    for i, j in enumerate(use):
        acf = acfs[:, i]
        small = np.nonzero(np.abs(acf[1:]) < 2.0 / np.sqrt(nj[j]) * acf[0])[0]
        first = int(small[0]) + 1 if small.size else N
        L = int(min(max(4 * first, 1), N // 4))
        lags = np.arange(L + 1)
        out[j] = acf[:L + 1] * (1.0 - lags / (L + 1.0))
    return out


def _lag_sum(Sj: np.ndarray, acf: np.ndarray) -> np.ndarray:
    """U (n, N), U_i = sum_{k=1..L} acf[k] S_{i-k} (the terms with i - k < 0 absent), for a
    C-contiguous Sj (n, N): shifted sums along the flattened rows (one contiguous pass per lag, not
    n strided ones), then the first L columns, which those mix with the row before, summed again."""
    n, N = Sj.shape
    L = min(acf.size - 1, N - 1)
    flat = Sj.reshape(-1)
    U = np.zeros(n * N)
    for k in range(1, L + 1):
        U[k:] += acf[k] * flat[:-k]
    U = U.reshape(n, N)
    for i in range(L):
        U[:, i] = Sj[:, :i][:, ::-1] @ acf[1:i + 1] if i else 0.0
    return U


COLOURED_BYTES = 4e6
"""`coloured_middle` transforms as many parameters at a time as keep its temporaries within this
many bytes [bytes] (at least 4): a 30 s swing's all at once, a long record's a few."""

DIRECT_LAGS = 32
"""A channel whose correlation length L is at most this many lags gets `coloured_middle`'s lag
sums directly (L shifted sums and two products), a longer one FFT convolutions. White residuals
give L = 4 to 8 (four times the first lag below the noise): a 30 s swing's middle term took 2.2 ms
by FFT (rfft, irfft and a product per channel), 1.1 ms by the lag sums, on this project's machine."""


def coloured_middle(S, v, R, mask, rows: int | None = None):
    """Middle term sum_j (1/R_j^2) S_j^T T(rho_j) S_j of the coloured-residual covariance
    Cov_c = Mi^+ [middle] Mi^+ (Morelli & Klein), by lag sums (L <= DIRECT_LAGS) or FFT convolutions.

    The residual autocorrelation of each channel is used up to a lag L (its correlation length:
    four times the first lag where |rho(k)/rho(0)| < 2/sqrt(N), at most N/4) with Bartlett weights
    (1 - |k|/(L+1)), which keep the correction positive semi-definite. Summing every lag of the
    sample autocorrelation instead gives sum_k rho(k) = (sum v)^2 / N, near zero once biases are
    fitted, and a corrected bound smaller than the Cramer-Rao bound even for white residuals.
    rows : parameters transformed at a time (bounds the temporaries, not the result); None: as many
        as COLOURED_BYTES allow
    """
    n = S.shape[0]
    mid = np.zeros((n, n))
    N = v.shape[0]
    for j, acf in enumerate(_acf_kernels(v, R, mask)):
        if acf is None:
            continue
        L = acf.size - 1
        Sj = S[:, :, j] if mask[:, j].all() else S[:, :, j] * mask[None, :, j]
        if L <= DIRECT_LAGS:
            # S_j^T T S_j = rho_0 S_j S_j^T + P + P^T,  P = S_j U^T,  U_i = sum_{k=1..L} rho_k S_{j,i-k}
            Sj = np.ascontiguousarray(Sj)
            P = Sj @ _lag_sum(Sj, acf).T
            mid += (acf[0] * (Sj @ Sj.T) + P + P.T) / R[j] ** 2
            continue
        kern = np.concatenate([acf[::-1], acf[1:]])  # lags -L..L
        m = 1 << int(np.ceil(np.log2(N + 2 * L + 1)))
        fk = np.fft.rfft(kern, m)[None]
        if rows is None:
            rows = max(4, int(COLOURED_BYTES // (48 * m)))   # a row's rfft, product and irfft
        # a few rows at a time: the transforms are m / N times the record's size each
        for a in range(0, n, rows):
            TS = np.fft.irfft(np.fft.rfft(Sj[a:a + rows], m, axis=1) * fk, m, axis=1)[:, L:L + N]
            mid[:, a:a + rows] += (Sj @ TS.T) / R[j] ** 2
    return 0.5 * (mid + mid.T)


def coloured_middle_blocks(blocks, n: int, v, R, mask):
    """The middle term of `coloured_middle` from sensitivities given a block of samples at a time
    (blocks: (a, b, S (n, b - a, 6)), in order): T(rho_j) is banded (lags |k| <= L), so

        S_j^T T S_j = rho_0 sum_i S_i S_i^T + P + P^T,    P = sum_i S_i U_i^T,  U_i = sum_{k=1..L} rho_k S_{i-k}

    needs only the last L samples of S before each block (kept per channel): memory L n, not N n.
    Blocks are gathered to windows of at least L samples, so the FFTs stay efficient."""
    acfs = _acf_kernels(v, R, mask)
    Ls = [0 if a is None else a.size - 1 for a in acfs]
    L_max = max(Ls) if Ls else 0
    mid = np.zeros((n, n))
    hist = [np.zeros((n, L)) for L in Ls]
    pending: list[np.ndarray] = []
    start = 0

    def flush(Sw: np.ndarray, a: int):
        b = a + Sw.shape[1]
        for j, acf in enumerate(acfs):
            if acf is None:
                continue
            L = Ls[j]
            Sj = Sw[:, :, j] * mask[None, a:b, j]
            mid[:] += acf[0] * (Sj @ Sj.T) / R[j] ** 2
            if L == 0:
                continue
            W = np.concatenate([hist[j], Sj], axis=1)
            m = 1 << int(np.ceil(np.log2(W.shape[1])))
            c = np.zeros(L + 1)
            c[1:] = acf[1:]
            U = np.fft.irfft(np.fft.rfft(W, m, axis=1) * np.fft.rfft(c, m)[None], m, axis=1)[:, L:W.shape[1]]
            P = Sj @ U.T / R[j] ** 2
            mid[:] += P + P.T
            hist[j] = W[:, -L:].copy()

    for a, b, S in blocks:
        pending.append(S)
        if sum(x.shape[1] for x in pending) >= max(L_max, 1):
            Sw = np.concatenate(pending, axis=1) if len(pending) > 1 else pending[0]
            pending = []
            flush(Sw, start)
            start += Sw.shape[1]
    if pending:
        Sw = np.concatenate(pending, axis=1)
        flush(Sw, start)
    return 0.5 * (mid + mid.T)


def solve(swings: list[SwingTerm], gps: ParameterSet, opts: FitOptions,
          progress: Callable[[Iteration], None] | None = None) -> Solution:
    """The modified Gauss-Newton iterations on the summed likelihood of every swing."""
    free = gps.free_names()

    def evaluate_all(vals, sens=True):
        """Outputs per swing and, with sens, the sensitivities' moments (never S over the record)."""
        run = (lambda sw: sw.moments(vals, free)) if sens else (lambda sw: sw.evaluate(vals, free, False))
        out = each_swing(run, swings, all(sw.concurrent(free, sens) for sw in swings))
        return [o[0] for o in out], [o[1] for o in out]

    def residuals(ys):
        return [sw.prob.residuals(y) for sw, y in zip(swings, ys)]

    def cost(vs):
        return sum(sw.prob.cost(v) for sw, v in zip(swings, vs))

    def info(Ms: list[Moments], vs):
        """Information and gradient summed over the swings (moments and residuals at one point)."""
        Mi, g = 0.0, 0.0
        for sw, mom, v in zip(swings, Ms, vs):
            m, gg = mom.information(sw.prob.noise_var(v))
            Mi, g = Mi + m, g + gg
        return Mi, g

    vals = gps.values()
    ys, Ss = evaluate_all(vals)
    # parameters that do not affect the outputs leave the fit, by name
    effect = sum(mom.influence() for mom in Ss)
    unaffected = tuple(n for n, s in zip(free, effect) if not np.isfinite(s) or s == 0.0)
    if unaffected:
        for n in unaffected:
            gps = gps.with_status(n, EXCLUDED, "does not affect the measured outputs")
        keep = [i for i, n in enumerate(free) if n not in unaffected]
        free = [free[i] for i in keep]
        Ss = [mom.subset(keep) for mom in Ss]
    if not free:
        raise FitError("no free parameter affects the measured outputs")
    # a joint fit's information matrix is an arrow (Arrow): inverted by its blocks where that is exact
    arrow = Arrow.of([sw.positions(free) for sw in swings], len(free))

    vs = residuals(ys)
    J = cost(vs)
    history = [Iteration(J, float("nan"), {n: vals[n] for n in free})]
    converged, reason = False, "maximum iterations reached"
    N_total = float(sum(sw.prob.n_ch.sum() for sw in swings))
    lo = np.array([gps[n].bounds[0] for n in free])
    hi = np.array([gps[n].bounds[1] for n in free])
    C = np.zeros((len(free), 0))  # the held directions' constraint covectors, c^T dp = 0
    held: list[HeldDirection] = []
    creeping = 0  # consecutive creeping steps
    final = None  # (Mi, covariance, dropped) at the last point where the loop ends with them

    def cost_at(p: np.ndarray) -> float:
        trial = dict(vals)
        trial.update(zip(free, p.tolist()))
        try:
            y_at, _ = evaluate_all(trial, sens=False)
        except (FitError, ArithmeticError):  # a probe where the model diverges
            return float("inf")
        J_at = cost(residuals(y_at))
        return J_at if np.isfinite(J_at) else float("inf")

    def hold_more(dec, Mi, g) -> bool:
        """Probe the directions of `dec` at the current point and hold those that fail."""
        nonlocal C
        p = np.array([vals[n] for n in free])
        limit = int(opts.hold_fraction * len(free)) - len(held)
        found = _probe(dec, Mi, g, p, J, (lo, hi), cost_at, limit, opts)
        d, _, s, Vt, _ = _dense(dec)
        for k, lam in found:
            v = Vt[k]
            C = np.column_stack([C, d * v])
            held.append(HeldDirection(
                direction=dict(zip(free, v.tolist())), singular_value=float(s[k] / s[0]), linearity=lam,
                iteration=len(history) - 1, sigma_step=dict(zip(free, (v / (np.sqrt(s[k]) * d)).tolist())),
                values={n: vals[n] for n, c in zip(free, v) if abs(c) > 0.05}))
        return bool(found)

    for _ in range(opts.max_iterations):
        Mi, g = info(Ss, vs)
        dec = decompose(Mi, opts.svd_threshold, C, arrow)
        probed = creeping >= opts.hold_patience
        if probed:
            creeping = 0
            if hold_more(dec, Mi, g):
                dec = decompose(Mi, opts.svd_threshold, C, arrow)
        while True:
            Minv, dropped = pseudo_inverse(dec, free)
            dp = Minv @ g
            decrement = float(g @ dp)
            sig = np.sqrt(np.maximum(np.diag(Minv), 1e-300))
            if decrement < opts.grad_tol and len(history) > 1:
                break
            p_old = np.array([vals[n] for n in free])
            accepted = False
            for k, cand in enumerate(_steps(dec, g)):
                p_new = np.clip(p_old + cand, lo, hi)
                trial = dict(vals)
                trial.update(zip(free, p_new.tolist()))
                # the full Gauss-Newton step is nearly always taken: evaluate it with its sensitivities
                with_sens = k == 0
                if with_sens:
                    Ss = S_try = None  # Mi and g hold what the step needs: two sets of moments never live at once
                try:
                    y_try, S_try = evaluate_all(trial, sens=with_sens)
                except FitError:
                    continue
                v_try = residuals(y_try)
                J_try = cost(v_try)
                if np.isfinite(J_try) and J_try < J:
                    accepted = True
                    break
            # no step lowers J although the linearisation promises a significant decrease: probe
            # for undetermined directions here and now, and try again without them
            if (not accepted and not probed and opts.hold and 0.5 * decrement > opts.hold_decrease
                    and hold_more(dec, Mi, g)):
                probed = True
                dec = decompose(Mi, opts.svd_threshold, C, arrow)
                continue
            break
        if decrement < opts.grad_tol and len(history) > 1:
            converged, reason = True, "the next step would change the cost by less than the tolerance"
            # the moments and residuals those of this point: the covariance below is this
            # decomposition's inverse where no direction is held (the same numbers, bit for bit)
            final = (Mi, Minv, dropped) if C.shape[1] == 0 else None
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
        creeping = creeping + 1 if _creeping(0.5 * decrement, dJ, step, opts) else 0

    gps = gps.with_values(vals)
    if Ss is None:  # no step was accepted after the sensitivities were let go: the same S again
        ys, Ss = evaluate_all(vals)
    if final is not None:
        Mi, cov, dropped = final
    else:
        Mi, _ = info(Ss, vs)
        cov, dropped = pseudo_inverse(decompose(Mi, opts.svd_threshold, arrow=arrow), free)
    mids = each_swing(lambda a: a[0].coloured_middle(vals, free, a[1], a[2]), zip(swings, Ss, vs),
                      all(mom.S is not None or sw.concurrent(free) for sw, mom in zip(swings, Ss)))
    mid = sum(mids)
    conditional = None
    if held:
        # the bounds as the data give them (large along the held directions), and, with the held
        # directions fixed, those of the combinations the data determine; the dropped directions
        # are those of the fit with them held (the held ones are reported as held)
        conditional, dropped = pseudo_inverse(_decompose(Mi, opts.svd_threshold, C), free)
    return Solution(gps, free, ys, vs, cov, cov @ mid @ cov, unaffected, dropped, history,
                    converged, reason, tuple(held), conditional)
