"""The instrument chain: anti-aliasing filter, sampling, biases, white noise, quantisation.

The paper's instrumentation samples each channel at 20 samples/s behind linear-phase fourth-order
anti-aliasing filters with a 0.05 s delay. We model the filter as the analog fourth-order Bessel
low-pass normalised for a group delay tau_f = 0.05 s (scipy.signal.bessel(norm='delay')), whose delay
is flat far beyond the swing frequencies. Its gain is not exactly 1 (0.9992 at 0.33 Hz): since every
channel passes the same filter, a mode's content is scaled equally in every channel, so frequencies,
decay rates and mode shapes, and hence the inertia estimates, are unaffected; only amplitudes (the
initial state) absorb it. The estimator therefore does not model the filter (a test checks the
resulting bias is well below sigma); the drivers remove the delay from the timestamps.
"""
from __future__ import annotations

import numpy as np
import scipy.signal


def bessel_filter(delay: float, order: int = 4):
    """(A, B, C, D) of the analog Bessel low-pass with DC group delay `delay` [s]."""
    b, a = scipy.signal.bessel(order, 1.0 / delay, btype="low", analog=True, norm="delay")
    return scipy.signal.tf2ss(b, a)


def apply_filter(t_fine: np.ndarray, y_fine: np.ndarray, delay: float, order: int = 4) -> np.ndarray:
    """Filter signals y_fine (N, C) on a uniform fine grid t_fine [s] by the analog Bessel filter.

    Exact for signals linear between grid points (first-order hold); the filter starts in steady
    state at the first value.
    """
    if delay <= 0:
        return y_fine.copy()
    A, B, C, D = bessel_filter(delay, order)
    dt = float(t_fine[1] - t_fine[0])
    Ad, Bd, Cd, Dd, _ = scipy.signal.cont2discrete((A, B, C, D), dt, method="foh")
    num, den = scipy.signal.ss2tf(Ad, Bd, Cd, Dd)
    num = num[0]
    out = np.empty_like(y_fine)
    for c in range(y_fine.shape[1]):
        y0 = y_fine[0, c]
        zi = scipy.signal.lfiltic(num, den, [y0] * (len(den) - 1), [y0] * (len(num) - 1))
        out[:, c], _ = scipy.signal.lfilter(num, den, y_fine[:, c], zi=zi)
    return out


def measure(y: np.ndarray, resolution: np.ndarray, rng: np.random.Generator,
            noise_scale: float = 1.0, bias: np.ndarray | None = None) -> np.ndarray:
    """Add bias [unit of channel], white noise (std = noise_scale * resolution) and quantise to the resolution."""
    res = np.asarray(resolution, dtype=float)
    out = y + (0.0 if bias is None else bias) + rng.standard_normal(y.shape) * noise_scale * res
    return np.round(out / res) * res
