"""Time propagation of the suspended body's state: exponential integrator with damping forcing.

The state x = [sigma tau psi theta sigma' tau' psi' theta'] obeys eq. (5)

    x' = F x + G w(x),      F = [[0, I], [-M^-1 K, 0]],   G = [[0], [M^-1]]

with w the generalized damping forces per unit mass (eq. (4), quadratic, plus optional linear terms).
On a uniform grid of step h the linear part is integrated exactly (F's matrix exponential) and the
damping forcing by the second-order exponential time-differencing scheme ETD2 (Cox & Matthews 2002),
a predictor-corrector in which w varies linearly over the step:

    x*      = Phi x_n + Gam0 w_n
    x_{n+1} = Phi x_n + Gam0 w_n + Gam1 (w(x*) - w_n)

    Phi = e^{F h},  Gam0 = h phi1(F h) G,  Gam1 = h phi2(F h) G

The recursion is the model: the estimator differentiates it exactly by complex-step (every quantity
below is complex; the imaginary parts carry the sensitivities), so no finite differences enter the
estimate. The loop is compiled with numba (cache=True), since it runs once per Gauss-Newton iteration
over every sample for every parameter.
"""
from __future__ import annotations

import numba
import numpy as np
import scipy.linalg


@numba.njit(cache=True)
def _damping(x, jac, dc, w):
    """Generalized damping force per unit mass w (4,) for state x (8,).

    jac (2, 4): rows map q' to the c.g. velocity along X_B and Y_B [m/s];
    dc (8,): quadratic dX [1/m], dY [1/m], dN [m^2], dM [m^2]; linear cX, cY [1/s], cN, cM [m^2/s].
    """
    vx = 0j
    vy = 0j
    for k in range(4):
        vx += jac[0, k] * x[4 + k]
        vy += jac[1, k] * x[4 + k]
    sx = 1.0 if vx.real >= 0 else -1.0
    sy = 1.0 if vy.real >= 0 else -1.0
    pr = x[6]
    qr = x[7]
    sp = 1.0 if pr.real >= 0 else -1.0
    sq = 1.0 if qr.real >= 0 else -1.0
    fx = -(dc[0] * vx * vx * sx + dc[4] * vx)
    fy = -(dc[1] * vy * vy * sy + dc[5] * vy)
    fn = -(dc[2] * pr * pr * sp + dc[6] * pr)
    fm = -(dc[3] * qr * qr * sq + dc[7] * qr)
    for k in range(4):
        w[k] = jac[0, k] * fx + jac[1, k] * fy
    w[2] += fn
    w[3] += fm


@numba.njit(cache=True)
def _propagate(phi, gam0, gam1, jac, dc, x0, n_steps, xs, ws):
    nb = x0.shape[0]
    x = np.empty(8, dtype=np.complex128)
    xp = np.empty(8, dtype=np.complex128)
    w = np.empty(4, dtype=np.complex128)
    wp = np.empty(4, dtype=np.complex128)
    for b in range(nb):
        for i in range(8):
            x[i] = x0[b, i]
        for n in range(n_steps + 1):
            _damping(x, jac[b], dc[b], w)
            for i in range(8):
                xs[b, n, i] = x[i]
            for k in range(4):
                ws[b, n, k] = w[k]
            if n == n_steps:
                break
            for i in range(8):
                acc = 0j
                for j in range(8):
                    acc += phi[b, i, j] * x[j]
                base = acc
                for k in range(4):
                    base += gam0[b, i, k] * w[k]
                xp[i] = base
            _damping(xp, jac[b], dc[b], wp)
            for i in range(8):
                corr = 0j
                for k in range(4):
                    corr += gam1[b, i, k] * (wp[k] - w[k])
                x[i] = xp[i] + corr
    return xs, ws


def discretise(F: np.ndarray, G: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Phi, Gam0, Gam1 for a batch of (F (B,8,8), G (B,8,4)) and step h [s].

    One matrix exponential of the block matrix [[F h, G h, 0], [0, 0, I], [0, 0, 0]] (16 x 16)
    gives e^{Fh} and phi1(Fh) G h, phi2(Fh) G h at once (the phi-functions of exponential
    integrators, Van Loan's block-triangular construction).
    """
    nb, n, m = G.shape
    Z = np.zeros((nb, n + 2 * m, n + 2 * m), dtype=np.complex128)
    Z[:, :n, :n] = F * h
    Z[:, :n, n:n + m] = G * h
    Z[:, n:n + m, n + m:] = np.eye(m)
    E = scipy.linalg.expm(Z)
    return E[:, :n, :n], E[:, :n, n:n + m], E[:, :n, n + m:]


def unique_rows(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the distinct rows of a complex (B, k) array, and each row's index among them."""
    key = np.concatenate([a.real, a.imag], axis=1)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    return first, inverse.ravel()


def propagate(F, G, jac, dc, x0, h: float, n_steps: int,
              structure: np.ndarray | None = None, dynamics: np.ndarray | None = None
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """States xs (K, n_steps+1, 8), damping forces ws (K, n_steps+1, 4) on the uniform grid, for the
    K distinct trajectories of the batch, and each batch member's index among them (B,).

    structure, dynamics : optional (B, k) arrays of the parameters that shape F and G, and of every
    parameter that shapes the trajectory; batch members that share them share the work (in a
    complex-step batch most members perturb output-only parameters or the initial state).
    """
    nb = x0.shape[0]
    if structure is not None:
        su, sinv = unique_rows(structure)
        phi, gam0, gam1 = (a[sinv] for a in discretise(F[su], G[su], h))
    else:
        phi, gam0, gam1 = discretise(F, G, h)
    if dynamics is not None:
        du, dinv = unique_rows(dynamics)
    else:
        du, dinv = np.arange(nb), np.arange(nb)
    k = du.size
    xs = np.empty((k, n_steps + 1, 8), dtype=np.complex128)
    ws = np.empty((k, n_steps + 1, 4), dtype=np.complex128)
    c = np.ascontiguousarray
    _propagate(c(phi[du]), c(gam0[du]), c(gam1[du]), c(jac[du], dtype=np.complex128),
               c(dc[du], dtype=np.complex128), c(x0[du], dtype=np.complex128), int(n_steps), xs, ws)
    return xs, ws, dinv
