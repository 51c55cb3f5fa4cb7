"""Maximum-likelihood output-error estimation of the model's parameters from swings (pure: arrays in).

    problem.py          one swing's data and likelihood, eqs. (7)-(8)
    solver.py           modified Gauss-Newton, SVD pseudo-inverse, Cramer-Rao bounds
    identifiability.py  typed findings: unaffected parameters, correlated pairs, dropped and held directions
                        with the combinations the data determine
    result.py           FitResult, LabelledMatrix, Iteration
    start.py            start values from the rig and the data
    fitting.py          fit (one swing), fit_joint (several swings sharing the inertia)
    workflow.py         fit_swing: swing selection, time window and status overrides, then fit
"""
from __future__ import annotations

from .fitting import fit, fit_joint, load_kernels
from .identifiability import (CorrelatedPair, DeterminedCombination, DroppedDirection, HeldDirection, Identifiability,
                              WeakLinearisation)
from .problem import Problem, check_series
from .result import FitResult, Iteration, LabelledMatrix
from .solver import FitOptions
from .workflow import Mismatch, Selection, default_model, fit_swing, mismatch, select

__all__ = ["CorrelatedPair", "DeterminedCombination", "DroppedDirection", "HeldDirection", "FitOptions", "FitResult", "Identifiability", "Iteration",
           "LabelledMatrix", "Problem", "Selection", "WeakLinearisation", "check_series", "fit", "fit_joint",
           "fit_swing", "load_kernels", "select", "Mismatch", "default_model", "mismatch"]
