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
        S_all = np.empty((n, N, 6)) if keep else None
        for a, b, y0, S in self.blocks(values, free):
            y[a:b] = y0
            m = self.mask[a:b]
            v = np.where(m, self.ym[a:b] - y0, 0.0)
            for j in range(6):
                Sj = S[:, :, j] * m[:, j]
                M[j] += Sj @ Sj.T
                g[j] += Sj @ v[:, j]
            if keep:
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


@dataclass
class Moments:
    """One swing's sensitivities S (n, N, 6) summed over its present samples, channel by channel:

    M (6, n, n) : M_j = sum_i S_ij S_ij^T        b (6, n) : b_j = sum_i S_ij v_ij
    (v = y_m - y, the residuals at the same parameters). Eqs. (7)-(8)'s information and gradient for
    noise variances R follow without S. Where S was small enough to keep, S holds it in the swing's
    own parameters (n_local, N, 6) and P (n, n_local) maps them onto these moments' (None: the
    identity): a joint fit's swing never holds S padded to every swing's parameters.
    """

    M: np.ndarray
    b: np.ndarray
    S: np.ndarray | None = None
    P: np.ndarray | None = None

    def information(self, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mi = sum_j M_j / R_j (n, n) and g = sum_j b_j / R_j (n,) (absent channels, R NaN, left out)."""
        ok = np.isfinite(R)
        w = np.where(ok, 1.0 / np.where(ok, R, 1.0), 0.0)
        return np.tensordot(w, self.M, axes=1), w @ self.b

    def influence(self) -> np.ndarray:
        """sqrt(sum S_k^2) over the present samples, per parameter (n,): as `influence`."""
        return np.sqrt(np.einsum("jkk->k", self.M))

    def subset(self, keep: Sequence[int]) -> "Moments":
        """The moments of the parameters `keep` (indices), in that order."""
        k = np.asarray(keep, dtype=np.intp)
        P = np.eye(self.M.shape[1])[k] if self.P is None else self.P[k]
        return Moments(self.M[:, k][:, :, k], self.b[:, k], self.S, None if self.S is None else P)

    def mapped(self, P: np.ndarray | None) -> "Moments":
        """The moments of S' = P S (P (n', n), a linear map of the parameters: a joint fit's global
        parameters, a tie's chain rule); None: the identity."""
        if P is None:
            return self
        M = np.matmul(np.matmul(P[None], self.M), P.T[None])
        return Moments(M, self.b @ P.T, self.S, None if self.S is None else (P if self.P is None else P @ self.P))

    def mapped_back(self, local: np.ndarray) -> np.ndarray:
        """A matrix bilinear in S (n_local, n_local), e.g. the coloured-residual middle term of the
        kept S, in these moments' parameters: P local P^T."""
        return local if self.P is None else self.P @ local @ self.P.T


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
