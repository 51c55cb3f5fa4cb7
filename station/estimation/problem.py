"""One swing's data and likelihood for the output-error estimator, eqs. (7)-(8).

For measurements y_m(t_i) = y(t_i; p) + v_i with v white, Gaussian and of unknown diagonal
covariance R, the negative log-likelihood minimised over p and R is, up to a constant,

    J(p) = 1/2 sum_j N_j ln R_j(p),     R_j(p) = (1/N_j) sum_i (y_m,ij - y_ij(p))^2

(channel j with N_j present samples). Absent samples (NaN) are masked out of everything.
"""
from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ..constants import MIN_FIT_SECONDS, MIN_SAMPLES
from ..errors import DataError, FitError
from ..model import Variant
from ..model.contract import batch
from ..model.propagate import Grid
from ..params import ParameterSet
from ..rig import Rig
from ..series import ImuSeries


def check_series(series: ImuSeries) -> None:
    """Reject data the estimator cannot use, with one clear line."""
    if len(series) < MIN_SAMPLES:
        raise DataError(f"too short a record: {len(series)} samples (at least {MIN_SAMPLES} needed)")
    span = float(series.t[-1] - series.t[0])
    if span < MIN_FIT_SECONDS:
        raise DataError(f"too short a record: {span:.2f} s (at least {MIN_FIT_SECONDS:g} s, several swing "
                        f"periods, needed)")
    if not series.present:
        raise DataError("no channel holds any finite sample")
    if not np.all(np.diff(series.t) > 0):
        i = int(np.argmin(np.diff(series.t)))
        raise DataError(f"time goes backwards at sample {i + 1}: {series.t[i]:.6f} s then {series.t[i + 1]:.6f} s")


class Problem:
    """One swing's data, mask, grid and model, evaluated for parameter vectors.

    model : the variant;  series : the swing;  rig : the rig it hung in
    mask (N, 6) : present samples;  n_ch (6,) : present samples per channel
    """

    def __init__(self, model: Variant, series: ImuSeries, rig: Rig):
        self.model = model
        self.rig = rig
        self.t = series.t
        self.y = series.y
        self.mask = np.isfinite(series.y)
        self.ym = np.where(self.mask, series.y, 0.0)
        self.n_ch = self.mask.sum(axis=0)
        self.grid = Grid.for_times(series.t)

    def evaluate(self, values: Mapping[str, float] | ParameterSet, free: Sequence[str], sens: bool = True):
        """Model outputs y (N,6) and, if sens, the exact sensitivities S (n, N, 6) to the free parameters.

        values : every parameter's value by name (a dict, or a ParameterSet)
        The variant's own `sensitivities` (station.model.contract) give S; without them only its
        outputs are evaluated. FitError if the response is not finite (a diverged fit).
        """
        vals = values.values() if isinstance(values, ParameterSet) else values
        try:
            with np.errstate(all="ignore"):
                if sens:
                    y0, S = self.model.sensitivities(vals, list(free), self.t, self.rig, self.grid)
                else:
                    y0 = np.real(self.model.outputs(batch(vals), self.t, self.rig, self.grid)[0])
                    S = None
        except np.linalg.LinAlgError:
            raise FitError("the mass matrix of eq. (3) became singular: the fit diverged "
                           "(check the rig file's lengths and mass, and the data's units)") from None
        if not (np.all(np.isfinite(y0)) and (S is None or _finite(S))):
            raise FitError("the model's response became non-finite: the fit diverged "
                           "(check the rig file's lengths and mass, and the data's units)")
        return y0, S

    def blocks(self, values: Mapping[str, float] | ParameterSet, free: Sequence[str]
               ) -> Iterator[tuple[int, int, np.ndarray, np.ndarray]]:
        """The outputs and exact sensitivities of `evaluate` a block of samples at a time: (a, b,
        y (b - a, 6), S (n, b - a, 6)) for samples a..b-1 (the variant's `sensitivity_blocks`).
        FitError as `evaluate`."""
        vals = values.values() if isinstance(values, ParameterSet) else values
        try:
            with np.errstate(all="ignore"):
                for a, b, y0, S in self.model.sensitivity_blocks(vals, list(free), self.t, self.rig, self.grid):
                    if not (np.all(np.isfinite(y0)) and _finite(S)):
                        raise FitError("the model's response became non-finite: the fit diverged "
                                       "(check the rig file's lengths and mass, and the data's units)")
                    yield a, b, y0, S
        except np.linalg.LinAlgError:
            raise FitError("the mass matrix of eq. (3) became singular: the fit diverged "
                           "(check the rig file's lengths and mass, and the data's units)") from None

    def moments(self, values: Mapping[str, float] | ParameterSet, free: Sequence[str],
                retain: float | None = None) -> tuple[np.ndarray, "Moments"]:
        """Outputs y (N, 6) and the sensitivities' channel-wise moments at `values` (see Moments),
        accumulated a block of samples at a time: beyond y, the memory does not grow with the record.

        retain : keep S itself (Moments.S) when it takes at most this many bytes (RETAIN_BYTES)
        """
        n, N = len(free), self.t.size
        keep = n * N * 48 <= (RETAIN_BYTES if retain is None else retain)
        y = np.empty((N, 6))
        M = np.zeros((6, n, n))
        g = np.zeros((6, n))
        S_all = None
        for a, b, y0, S in self.blocks(values, free):
            y[a:b] = y0
            m = self.mask[a:b]
            v = np.where(m, self.ym[a:b] - y0, 0.0)
            # (6, n, b - a): each channel's S_j at once (a view where the variant gives S channel-first)
            St = np.ascontiguousarray(np.moveaxis(S, 2, 0))
            if not m.all():
                St = St * m.T[:, None, :]   # a copy: St may be S itself
            for j in range(6):
                Sj = St[j]
                M[j] += Sj @ Sj.T
                g[j] += Sj @ v[:, j]
            if keep:
                if a == 0 and b == N:
                    S_all = S   # one block: the variant's own array, not a copy
                else:
                    if S_all is None:
                        S_all = np.empty((n, N, 6))
                    S_all[:, a:b] = S
        return y, Moments(M, g, S_all)

    def residuals(self, y0: np.ndarray) -> np.ndarray:
        """y_m - y (N, 6), zero where absent."""
        return np.where(self.mask, self.ym - y0, 0.0)

    def noise_var(self, v: np.ndarray) -> np.ndarray:
        """ML estimate R_j of each channel's noise variance (NaN for absent channels)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.n_ch > 0, (v ** 2).sum(axis=0) / np.maximum(self.n_ch, 1), np.nan)

    def cost(self, v: np.ndarray) -> float:
        """J of the module docstring for residuals v [nats]."""
        R = self.noise_var(v)
        ok = self.n_ch > 0
        return float(0.5 * np.sum(self.n_ch[ok] * np.log(np.maximum(R[ok], 1e-300))))


RETAIN_BYTES = 8e6
"""`Problem.moments` keeps the sensitivities themselves up to this size [bytes] (a 30 s swing at
20 Hz with 30 free parameters: 0.9 MB), so that the coloured-residual correction at the optimum
reuses them; a longer record's are computed once more, a block at a time, for it."""


def place_matrix(local: np.ndarray, place: np.ndarray | None, n: int) -> np.ndarray:
    """A (k, k) matrix of k parameters as the (n, n) matrix of n parameters among which they are at
    `place` (k,) (None: 0..k-1), zero elsewhere: P local P^T for the selection P, without P."""
    if place is None and n == local.shape[0]:
        return local
    at = np.arange(local.shape[0]) if place is None else place
    out = np.zeros((n, n))
    out[np.ix_(at, at)] = local
    return out


@dataclass
class Moments:
    """One swing's sensitivities S (k, N, 6) summed over its present samples, channel by channel:

    M (6, k, k) : M_j = sum_i S_ij S_ij^T        b (6, k) : b_j = sum_i S_ij v_ij
    (v = y_m - y, the residuals at the same parameters). Eqs. (7)-(8)'s information and gradient for
    noise variances R follow without S. The k columns are the swing's own parameters: in a joint
    fit, `place` (k,) gives each one's position among the n parameters these moments are of (None:
    0..k-1, n = k), so no swing holds a matrix padded to every swing's parameters; the products
    are placed when they are asked for, O(k^2) per swing (the padded P M P^T was O(n^2)). Where S
    was small enough to keep, S holds it (n_S, N, 6) and `rows` (k,) gives each column's row of S
    (None: 0..k-1). A general linear map of the parameters (a tie's chain rule, `mapped`) is
    applied to M itself, and P (n, n_S) maps the kept S alike.
    """

    M: np.ndarray
    b: np.ndarray
    S: np.ndarray | None = None
    place: np.ndarray | None = None
    n: int | None = None
    rows: np.ndarray | None = None
    P: np.ndarray | None = None

    @property
    def size(self) -> int:
        """n: the parameters these moments are of."""
        return self.M.shape[1] if self.n is None else self.n

    def _placed(self) -> np.ndarray:
        return np.arange(self.M.shape[1]) if self.place is None else self.place

    def _identity(self) -> bool:
        return self.place is None and self.size == self.M.shape[1]

    def _matrix(self, local: np.ndarray) -> np.ndarray:
        return place_matrix(local, self.place, self.size)

    def _vector(self, local: np.ndarray) -> np.ndarray:
        if self._identity():
            return local
        out = np.zeros(self.size)
        out[self._placed()] = local
        return out

    def information(self, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mi = sum_j M_j / R_j (n, n) and g = sum_j b_j / R_j (n,) (absent channels, R NaN, left out)."""
        ok = np.isfinite(R)
        w = np.where(ok, 1.0 / np.where(ok, R, 1.0), 0.0)
        return self._matrix(np.tensordot(w, self.M, axes=1)), self._vector(w @ self.b)

    def influence(self) -> np.ndarray:
        """sqrt(sum S_k^2) over the present samples, per parameter (n,): as `influence`."""
        return self._vector(np.sqrt(np.einsum("jkk->k", self.M)))

    def subset(self, keep: Sequence[int]) -> "Moments":
        """The moments of the parameters `keep` (indices among the n), in that order."""
        if self.P is not None:
            k = np.asarray(keep, dtype=np.intp)
            return Moments(self.M[:, k][:, :, k], self.b[:, k], self.S, P=self.P[k])
        pos = np.full(self.size, -1, dtype=np.intp)
        pos[np.asarray(keep, dtype=np.intp)] = np.arange(len(keep))
        at = pos[self._placed()]
        cols = np.flatnonzero(at >= 0)
        rows = cols if self.rows is None else self.rows[cols]
        return Moments(self.M[:, cols][:, :, cols], self.b[:, cols], self.S, at[cols], len(keep), rows)

    def placed(self, place: np.ndarray | None, n: int) -> "Moments":
        """These moments' k columns as the parameters `place` (k,) among n (a joint fit's global
        parameters); None: the identity."""
        if place is None and n == self.M.shape[1]:
            return self
        return Moments(self.M, self.b, self.S, None if place is None else np.asarray(place, dtype=np.intp),
                       n, self.rows)

    def mapped(self, P: np.ndarray) -> "Moments":
        """The moments of S' = P S (P (n', k), a linear map of these moments' parameters, e.g. a
        tie's chain rule), M' = P M P^T (n' x n'); for moments of a swing's own S (no placement)."""
        if not self._identity() or self.rows is not None or self.P is not None:
            raise ValueError("a linear map applies to a swing's own moments")
        M = np.matmul(np.matmul(P[None], self.M), P.T[None])
        return Moments(M, self.b @ P.T, self.S, P=P)

    def mapped_back(self, local: np.ndarray) -> np.ndarray:
        """A matrix bilinear in S (n_S, n_S), e.g. the coloured-residual middle term of the kept S,
        in these moments' parameters (n, n)."""
        if self.P is not None:
            return self.P @ local @ self.P.T
        if self.rows is not None:
            local = local[np.ix_(self.rows, self.rows)]
        return self._matrix(local)


CHUNK_SAMPLES = 4096
"""Samples per block where a product over every sample is accumulated (information, influence):
large enough for BLAS, small enough that no temporary of the whole record's size is made."""


def _finite(S: np.ndarray, chunk: int = CHUNK_SAMPLES) -> bool:
    """Whether every sensitivity (n, N, 6) is finite, a block of samples at a time (no mask of S's size)."""
    return all(bool(np.isfinite(S[:, a:a + chunk]).all()) for a in range(0, S.shape[1], chunk))


def information(S: np.ndarray, v: np.ndarray, R: np.ndarray, mask: np.ndarray, chunk: int = CHUNK_SAMPLES):
    """Information matrix Mi (n, n) and gradient g (n,) of J for sensitivities S (n,N,6), residuals
    v (N,6), noise variances R (6,):  Mi = sum_j S_j^T S_j / R_j,  g = sum_j S_j^T v_j / R_j.

    The sums run over blocks of `chunk` samples, so the weighted copy of S is one block's, never the
    whole record's (the result is the same to rounding)."""
    ok = np.isfinite(R)
    w = np.where(ok, 1.0 / np.sqrt(np.where(ok, R, 1.0)), 0.0)
    n, N = S.shape[0], S.shape[1]
    Mi = np.zeros((n, n))
    g = np.zeros(n)
    for a in range(0, N, chunk):
        b = min(a + chunk, N)
        Sw = (S[:, a:b] * (mask[a:b] * w)[None]).reshape(n, -1)
        Mi += Sw @ Sw.T
        g += Sw @ (v[a:b] * w).ravel()
    return Mi, g


def influence(S: np.ndarray, mask: np.ndarray, chunk: int = CHUNK_SAMPLES) -> np.ndarray:
    """Each parameter's influence on the present outputs, sqrt(sum S_k^2) over present samples (n,)
    (zero: the parameter does not affect the measured outputs)."""
    total = np.zeros(S.shape[0])
    for a in range(0, S.shape[1], chunk):
        b = min(a + chunk, S.shape[1])
        total += (S[:, a:b] ** 2 * mask[None, a:b]).sum(axis=(1, 2))
    return np.sqrt(total)
