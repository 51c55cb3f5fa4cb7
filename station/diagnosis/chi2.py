"""The chi-square distribution's tail, as scipy.stats.chi2 computes it, from scipy.special alone.

The diagnosis's tests (residuals' Ljung-Box, the engine's score, likelihood-ratio and Wald tests)
need only P(X > x) for X ~ chi2(k) and its logarithm. scipy.stats takes ~0.7 s to import on this
project's machine, a large part of a fitting command's start; scipy.special's functions are what it
evaluates:

    sf(x, k)    = chdtrc(k, x)                                   (x > 0; 1 at and below 0)
    logsf(x, k) = log(chdtrc(k, x))     above the median 2 gammaincinv(k/2, 1/2),
                  log1p(-chdtr(k, x))   at or below it (no cancellation near sf = 1)

the same numbers as scipy.stats.chi2.sf and .logsf for k > 0 (tests/test_diagnosis_chi2.py).
"""
from __future__ import annotations

import math

import numpy as np
from scipy.special import chdtr, chdtrc, gammaincinv


def sf(x: float, k: float) -> float:
    """P(X > x) for X ~ chi2(k) (k > 0 degrees of freedom): 1 at and below 0, NaN for NaN."""
    return _tail(x, k, log=False)


def logsf(x: float, k: float) -> float:
    """log P(X > x) for X ~ chi2(k): 0 at and below 0, -inf where the tail underflows, NaN for NaN."""
    return _tail(x, k, log=True)


def _tail(x: float, k: float, log: bool) -> float:
    x = float(x)
    if math.isnan(x):
        return math.nan
    if x <= 0.0:
        return 0.0 if log else 1.0
    if not log:
        return float(chdtrc(k, x))
    if x > 2.0 * float(gammaincinv(k / 2.0, 0.5)):
        with np.errstate(divide="ignore"):
            return float(np.log(chdtrc(k, x)))
    return float(np.log1p(-chdtr(k, x)))
