"""Model diagnosis: what the simulation gets wrong, from a fit's residuals (pure: arrays in).

    modes.py      the rig's four modes of oscillation from parameter values (eq. (5)), named
    residuals.py  per channel: level against resolution, whiteness, spectral lines located among the
                  modes' frequencies, harmonics and combinations; `analyse`, `analyse_fit`
    chi2.py       the chi-square tail of the whiteness and the engine's tests (scipy.stats' numbers,
                  from scipy.special)
"""
from __future__ import annotations

from .modes import MODE_NAMES, Mode, rig_modes
from .residuals import (ChannelResiduals, Finding, Location, Peak, ResidualReport, Spectrum, Whiteness,
                        analyse, analyse_fit, autocorrelation, candidates, default_lags, locate, spectrum,
                        whiteness)

__all__ = ["MODE_NAMES", "ChannelResiduals", "Finding", "Location", "Mode", "Peak", "ResidualReport",
           "Spectrum", "Whiteness", "analyse", "analyse_fit", "autocorrelation", "candidates", "default_lags",
           "locate", "rig_modes", "spectrum", "whiteness"]
