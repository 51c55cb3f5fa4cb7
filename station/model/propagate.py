"""Time propagation of the suspended body's state: exponential integrator with damping forcing.

The state x = [sigma tau psi theta sigma' tau' psi' theta'] obeys eq. (5)

    x' = F x + G w(x),      F = [[0, I], [-M^-1 K, 0]],   G = [[0], [M^-1]]

with w the generalized damping forces per unit mass (eq. (4), quadratic, plus optional linear terms).
On a uniform grid of step h the linear part is integrated exactly (F's matrix exponential) and the
damping forcing by a third-order exponential multistep predictor-corrector (ETD3): w is interpolated
quadratically through w_{n-1}, w_n and w_{n+1},

    x_{n+1} = Phi x_n + Gam1 w_n + Gam2 (w_{n+1} - w_{n-1})/2 + Gam3 (w_{n+1} - 2 w_n + w_{n-1})
    Phi = e^{F h},  Gam_k = h phi_k(F h) G      (phi-functions of exponential integrators)

the predictor taking w_{n+1} ~ 2 w_n - w_{n-1} and the corrector w(x*). Phi and Gam_k come from
eq. (5)'s structure, (Fh)^2 = diag(h^2 A, h^2 A): four 4 x 4 series in h^2 A (`discretise3`).
Measured against DOP853 (rtol 1e-11) on the Beaver swing at h = 0.05 s, the largest error is 0.44 %
of the q resolution (the second-order ETD2 leaves 8 % at h = 0.05 s, a coherent model error worth
~2 sigma on Iz_B).

The recursion is the model, and it is differentiated exactly: by the tangent-linear kernel of
station.model.tangent (real arithmetic) for the linear variant, or by complex step (every quantity
below is complex; the imaginary parts carry the sensitivities), so no finite differences enter the
estimate. The loop is compiled with numba (cache=True), since it runs once per Gauss-Newton iteration
over every sample for every parameter.
"""
from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
import scipy.linalg

from .._aot import run as _run
from .equations import damping
from .exact import _work
from .forcing import general_with, remainder
from .unmanaged import borrow


@dataclass(frozen=True)
class Grid:
    """The uniform integration grid: t0 [s], step h [s], n_steps."""

    t0: float
    h: float
    n_steps: int

    @classmethod
    def for_times(cls, t: np.ndarray, max_step: float = 0.05) -> "Grid":
        """A grid covering t whose step divides the median sample interval and is at most max_step [s].

        Uniformly sampled data then fall on grid nodes exactly; other samples are reached by cubic
        Hermite interpolation of the state (error ~ (omega h)^4 / 384). With the ETD3 integrator the
        discretisation error at h = 0.05 s is below 0.5 % of the resolution.
        """
        dt = np.diff(t)
        med = float(np.median(dt)) if dt.size else max_step
        h = med / max(1, int(np.ceil(med / max_step - 1e-9)))
        n = int(np.ceil((t[-1] - t[0]) / h - 1e-9)) + 1
        return cls(float(t[0]), h, max(n, 1))

    NODE_TOLERANCE = 1e-6
    """A sample within this fraction of a step of a node is on it [-]. The step is the median sample
    interval, known to rounding (~1e-16 relative), so u = (t - t0) / h drifts by ~N 1e-16 over a
    record: 3e-9 after 30,000 samples at 1 kHz, which a tolerance of 1e-9 took for samples between
    nodes (the Hermite path, with every member's state derivative over the whole record). 1e-6 of
    a step is 1 ns at 1 kHz, far below any IMU's timing."""

    def nodes(self, t: np.ndarray) -> np.ndarray | None:
        """Grid node index of every sample time t (N,) [s], or None if some sample lies between nodes."""
        u = (t - self.t0) / self.h
        node = np.rint(u).astype(int)
        if np.all(np.abs(u - node) < self.NODE_TOLERANCE):
            return np.clip(node, 0, self.n_steps)
        return None

    def hermite(self, t: np.ndarray, z: np.ndarray, zd: np.ndarray, axis: int = 0) -> np.ndarray:
        """Cubic Hermite interpolation to the sample times t (N,) [s] of values z on the grid nodes
        and their time derivatives zd (same shape; the node axis is `axis`): the result has N along it.

        A polynomial in z and zd: complex-step and tangent arguments pass through unchanged.
        """
        u = (t - self.t0) / self.h
        idx = np.clip(np.floor(u).astype(int), 0, max(self.n_steps - 1, 0))
        s = np.clip(u - idx, 0.0, 1.0)
        shape = [1] * z.ndim
        shape[axis] = s.size
        s = s.reshape(shape)
        h00 = 2 * s ** 3 - 3 * s ** 2 + 1
        h10 = s ** 3 - 2 * s ** 2 + s
        h01 = -2 * s ** 3 + 3 * s ** 2
        h11 = s ** 3 - s ** 2
        nxt = np.minimum(idx + 1, self.n_steps)
        at = lambda a, i: np.take(a, i, axis=axis)  # noqa: E731
        return (h00 * at(z, idx) + h10 * self.h * at(zd, idx)
                + h01 * at(z, nxt) + h11 * self.h * at(zd, nxt))

@numba.njit(cache=True)
def _etd3_close(base, gam2, gam3, wm, w, wn, first, out):
    """out = base + Gam2 (wn - wm)/2 + Gam3 (wn - 2 w + wm); on the first step (ETD2) base + Gam2 (wn - w)."""
    for i in range(8):
        acc = base[i]
        for k in range(4):
            if first:
                acc += gam2[i, k] * (wn[k] - w[k])
            else:
                acc += gam2[i, k] * 0.5 * (wn[k] - wm[k]) + gam3[i, k] * (wn[k] - 2.0 * w[k] + wm[k])
        out[i] = acc


@numba.njit(cache=True, nogil=True, parallel=True)
def _propagate3(phi, gam1, gam2, gam3, jac, dc, cx, cwm, crem, first, last, n_nodes, xs, ws, gx):
    """Third-order exponential multistep predictor-corrector (ETD3).

    The forcing w is interpolated quadratically through w_{n-1}, w_n, w_{n+1}:
        x_{n+1} = Phi x_n + Gam1 w_n + Gam2 (w_{n+1} - w_{n-1})/2 + Gam3 (w_{n+1} - 2 w_n + w_{n-1})
    with Gam_k = h phi_k(F h) G; the predictor takes w_{n+1} ~ 2 w_n - w_{n-1}; the first step is ETD2.
    w is eq. (4)'s damping, plus the extensions' forces (station.model.forcing) when gx (B, G_LEN)
    has columns (the linear model passes gx of shape (B, 0)). Their exact remainder, the costly part,
    is evaluated once a step, at the predicted state, and kept for the next step's start (PEC for the
    remainder alone: the corrected state differs from the predicted by O(h^3)).

    Resumable: the call stores n_nodes nodes starting from the carried state cx (B, 8) and, unless
    `last`, takes one more step and leaves in cx, cwm (B, 4), crem (B, 4) the next node's state, the
    last stored node's forces and the remainder, which a following call (first = False) continues
    from. The same arithmetic in the same order: a record propagated in pieces is bit for bit the
    record propagated at once. `first`: cx is the initial state (node 0, the ETD2 start).
    """
    more = gx.shape[1] > 0
    nb = cx.shape[0]
    # the threads read and write these through views without a reference count (shared counters
    # cost an atomic cache line between the cores at every view: station.model.unmanaged)
    phi_, gam1_, gam2_, gam3_ = borrow(phi), borrow(gam1), borrow(gam2), borrow(gam3)
    jac_, dc_, gx_, cx_, cwm_, crem_ = borrow(jac), borrow(dc), borrow(gx), borrow(cx), borrow(cwm), borrow(crem)
    xs_, ws_ = borrow(xs), borrow(ws)
    for b in numba.prange(nb):
        x = np.empty(8, dtype=np.complex128)
        xp = np.empty(8, dtype=np.complex128)
        base = np.empty(8, dtype=np.complex128)
        w = np.empty(4, dtype=np.complex128)
        wm = np.empty(4, dtype=np.complex128)
        wp = np.empty(4, dtype=np.complex128)
        rem = np.zeros(4, dtype=np.complex128)
        wk = _work(np.complex128)
        for i in range(8):
            x[i] = cx_[b, i]
        if first:
            if more:
                remainder(x, jac_[b], dc_[b], gx_[b], rem, wk)
        else:
            for k in range(4):
                wm[k] = cwm_[b, k]
                rem[k] = crem_[b, k]
        for n in range(n_nodes):
            start = first and n == 0
            damping(x, jac_[b], dc_[b], w)
            if more:
                general_with(x, gx_[b], rem, w)
            for i in range(8):
                xs_[b, n, i] = x[i]
            for k in range(4):
                ws_[b, n, k] = w[k]
            if last and n == n_nodes - 1:
                break
            if start:
                for k in range(4):
                    wm[k] = w[k]  # ETD2 start: linear interpolation (Gam3 term uses wm = w)
            for i in range(8):
                acc = 0j
                for j in range(8):
                    acc += phi_[b, i, j] * x[j]
                for k in range(4):
                    acc += gam1_[b, i, k] * w[k]
                base[i] = acc
            # predictor: w_{n+1} ~ 2 w_n - w_{n-1}
            for k in range(4):
                wp[k] = 2.0 * w[k] - wm[k]
            _etd3_close(base, gam2_[b], gam3_[b], wm, w, wp, start, xp)   # predictor
            damping(xp, jac_[b], dc_[b], wp)
            if more:
                remainder(xp, jac_[b], dc_[b], gx_[b], rem, wk)
                general_with(xp, gx_[b], rem, wp)
            _etd3_close(base, gam2_[b], gam3_[b], wm, w, wp, start, x)    # corrector
            for k in range(4):
                wm[k] = w[k]
        if not last:
            for i in range(8):
                cx_[b, i] = x[i]
            for k in range(4):
                cwm_[b, k] = wm[k]
                crem_[b, k] = rem[k]
    return xs, ws


SERIES_NORM = 4.0
"""Largest ||h^2 A||_1 that `discretise3` takes by the second-order series (|omega h| <= 2 for a
mode of frequency omega: the alternating series then loses at most a few units in the last place);
a larger one goes to the block exponential."""

SERIES_TAIL = 2.0 ** -64
"""The series stops at the first term m whose bound ||X||_1^m / (2m)! is below this (5.4e-20,
relative to the leading identity): 7 terms at a 0.05 s step (||X|| ~ 0.02), 14 at SERIES_NORM."""


def _series_terms(norm: float) -> int:
    """The number of terms m = 0..M-1 of `_second_order_phi` for ||h^2 A||_1 = norm."""
    m, bound = 1, norm / 2.0
    while bound >= SERIES_TAIL:
        m += 1
        bound *= norm / ((2 * m - 1) * (2 * m))
    return m


@numba.njit(cache=True, nogil=True)
def _second_order_phi(A, Minv, h, nterms, phi, gam1, gam2, gam3):
    """Phi = e^{Fh} and Gam_k = h phi_k(Fh) G (k = 1..3) of the second-order system
    F = [[0, I], [A, 0]], G = [[0], M^-1] (every block 4 x 4), per batch member, from

        (Fh)^(2m) = diag(X^m, X^m),   (Fh)^(2m+1) = [[0, h X^m], [h A X^m, 0]],   X = h^2 A,

    so that with S_q = sum_m X^m / (2m + q)!  (q = 0..4, nterms terms m)

        Phi = [[S_0, h S_1], [h A S_1, S_0]],   Gam_k = [[h^2 S_(k+1) M^-1], [h S_k M^-1]].

    A, Minv (B, 4, 4); fills phi (B, 8, 8), gam1..3 (B, 8, 4), of A's number type."""
    nb = A.shape[0]
    dt = A.dtype
    X = np.empty((4, 4), dtype=dt)
    P = np.empty((4, 4), dtype=dt)
    Pn = np.empty((4, 4), dtype=dt)
    S = np.empty((5, 4, 4), dtype=dt)
    SM = np.empty((4, 4), dtype=dt)
    AS = np.empty((4, 4), dtype=dt)
    h2 = h * h
    for b in range(nb):
        for i in range(4):
            for j in range(4):
                X[i, j] = h2 * A[b, i, j]
                P[i, j] = 1.0 if i == j else 0.0
                for q in range(5):
                    S[q, i, j] = 0.0
        # term m: P = X^m, weighted by 1 / (2m + q)! into S_q (q = 0..4)
        for m in range(nterms):
            f = 1.0
            for k in range(2, 2 * m + 1):
                f *= k
            for q in range(5):
                c = 1.0 / f
                for i in range(4):
                    for j in range(4):
                        S[q, i, j] += c * P[i, j]
                f *= 2 * m + q + 1
            if m + 1 < nterms:
                for i in range(4):
                    for j in range(4):
                        acc = 0.0 * X[0, 0]
                        for k in range(4):
                            acc += P[i, k] * X[k, j]
                        Pn[i, j] = acc
                for i in range(4):
                    for j in range(4):
                        P[i, j] = Pn[i, j]
        for i in range(4):
            for j in range(4):
                acc = 0.0 * X[0, 0]
                for k in range(4):
                    acc += A[b, i, k] * S[1, k, j]
                AS[i, j] = acc
                phi[b, i, j] = S[0, i, j]
                phi[b, i, 4 + j] = h * S[1, i, j]
                phi[b, 4 + i, j] = h * AS[i, j]
                phi[b, 4 + i, 4 + j] = S[0, i, j]
        for kk in range(1, 4):
            g = gam1 if kk == 1 else (gam2 if kk == 2 else gam3)
            for half in range(2):
                q = kk + 1 if half == 0 else kk
                scale = h2 if half == 0 else h
                for i in range(4):
                    for j in range(4):
                        acc = 0.0 * X[0, 0]
                        for k in range(4):
                            acc += S[q, i, k] * Minv[b, k, j]
                        SM[i, j] = acc
                for i in range(4):
                    for j in range(4):
                        g[b, 4 * half + i, j] = scale * SM[i, j]


def _second_order(F: np.ndarray, G: np.ndarray) -> bool:
    """Whether every member has eq. (5)'s form F = [[0, I], [A, 0]], G = [[0], [M^-1]] (4 + 4 states)."""
    return (F.shape[1:] == (8, 8) and G.shape[1:] == (8, 4) and not F[:, :4, :4].any()
            and not F[:, 4:, 4:].any() and not G[:, :4].any()
            and bool(np.all(F[:, :4, 4:] == np.eye(4))))


def discretise3(F: np.ndarray, G: np.ndarray, h: float):
    """Phi = e^{Fh} and Gam_k = h phi_k(Fh) G, k = 1..3 (each (B, 8, 8) or (B, 8, 4), complex).

    Eq. (5)'s second-order form (`_second_order`) by the series of `_second_order_phi` in the
    4 x 4 matrix h^2 A wherever ||h^2 A||_1 <= SERIES_NORM (a 0.05 s step's is ~0.03); any other
    member by one block exponential (20 x 20) through scipy.linalg.expm. The two agree to a few
    units in the last place (tests/test_propagate.py)."""
    nb, n, m = G.shape
    if _second_order(F, G):
        A = np.ascontiguousarray(F[:, 4:, :4], dtype=np.complex128)
        Minv = np.ascontiguousarray(G[:, 4:, :], dtype=np.complex128)
        norm = float(np.abs(A).sum(axis=1).max(initial=0.0)) * h * h
        if norm <= SERIES_NORM:
            out = (np.empty((nb, 8, 8), np.complex128), np.empty((nb, 8, 4), np.complex128),
                   np.empty((nb, 8, 4), np.complex128), np.empty((nb, 8, 4), np.complex128))
            _run(_second_order_phi, A, Minv, float(h), _series_terms(norm), *out)
            return out
    return block_exponential(F, G, h)


def block_exponential(F: np.ndarray, G: np.ndarray, h: float):
    """`discretise3` by one block exponential (20 x 20) per member: the top block row of
    expm([[Fh, Gh, 0, 0], [0, 0, I, 0], [0, 0, 0, I], [0, 0, 0, 0]]) is [Phi, Gam1, Gam2, Gam3]."""
    nb, n, m = G.shape
    Z = np.zeros((nb, n + 3 * m, n + 3 * m), dtype=np.complex128)
    Z[:, :n, :n] = F * h
    Z[:, :n, n:n + m] = G * h
    Z[:, n:n + m, n + m:n + 2 * m] = np.eye(m)
    Z[:, n + m:n + 2 * m, n + 2 * m:] = np.eye(m)
    E = scipy.linalg.expm(Z)
    return E[:, :n, :n], E[:, :n, n:n + m], E[:, :n, n + m:n + 2 * m], E[:, :n, n + 2 * m:]


def unique_rows(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the distinct rows of a (B, k) array (first occurrences, in order) and each row's
    index among them (B,): batch members that share parameters share the work."""
    a = np.ascontiguousarray(a)
    seen: dict[bytes, int] = {}
    first: list[int] = []
    inverse = np.empty(a.shape[0], dtype=np.intp)
    for b in range(a.shape[0]):
        key = a[b].tobytes()
        k = seen.get(key)
        if k is None:
            k = seen[key] = len(first)
            first.append(b)
        inverse[b] = k
    return np.array(first, dtype=np.intp), inverse


class Propagation:
    """A batch's trajectories on the uniform grid, node by node in pieces (the ETD3 recursion of
    `_propagate3`, resumed where the last piece ended): a long record's states need never be held
    at once. Arguments as `propagate`; `members` (B,) is each batch member's trajectory index.

    advance(n) -> xs (K, n, 8), ws (K, n, 4): the next n nodes' states and damping forces
    """

    def __init__(self, F, G, jac, dc, x0, h: float, structure: np.ndarray | None = None,
                 dynamics: np.ndarray | None = None, gx: np.ndarray | None = None):
        nb = x0.shape[0]
        if structure is not None:
            su, sinv = unique_rows(structure)
            phi, gam1, gam2, gam3 = (a[sinv] for a in discretise3(F[su], G[su], h))
        else:
            phi, gam1, gam2, gam3 = discretise3(F, G, h)
        if dynamics is not None:
            du, self.members = unique_rows(dynamics)
        else:
            du, self.members = np.arange(nb), np.arange(nb)
        c = np.ascontiguousarray
        cc = np.complex128
        self.k = du.size
        self._mats = (c(phi[du]), c(gam1[du]), c(gam2[du]), c(gam3[du]), c(jac[du], dtype=cc), c(dc[du], dtype=cc))
        self._gx = np.zeros((self.k, 0), dtype=cc) if gx is None else c(gx[du], dtype=cc)
        self._x = c(x0[du], dtype=cc).copy()
        self._wm = np.zeros((self.k, 4), dtype=cc)
        self._rem = np.zeros((self.k, 4), dtype=cc)
        self.node = 0   # the next node to be stored
        self.done = False

    def advance(self, n: int, last: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """The next n nodes; `last`: no node follows (the final step is not taken)."""
        if self.done:
            raise RuntimeError("the propagation has ended")
        xs = np.empty((self.k, n, 8), dtype=np.complex128)
        ws = np.empty((self.k, n, 4), dtype=np.complex128)
        _run(_propagate3, *self._mats, self._x, self._wm, self._rem, self.node == 0, bool(last), int(n), xs, ws,
             self._gx)
        self.node += n
        self.done = bool(last)
        return xs, ws


def propagate(F, G, jac, dc, x0, h: float, n_steps: int,
              structure: np.ndarray | None = None, dynamics: np.ndarray | None = None,
              gx: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """States xs (K, n_steps+1, 8), damping forces ws (K, n_steps+1, 4) on the uniform grid, for the
    K distinct trajectories of the batch, and each batch member's index among them (B,).

    structure, dynamics : optional (B, k) arrays of the parameters that shape F and G, and of every
    parameter that shapes the trajectory; batch members that share them share the work (in a
    complex-step batch most members perturb output-only parameters or the initial state).
    gx : optional (B, G_LEN) coefficients of the extensions' forces (station.model.forcing)
    """
    prop = Propagation(F, G, jac, dc, x0, h, structure, dynamics, gx)
    xs, ws = prop.advance(n_steps + 1, last=True)
    return xs, ws, prop.members
