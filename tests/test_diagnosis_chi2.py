"""station.diagnosis.chi2: the chi-square tail from scipy.special gives scipy.stats.chi2's numbers."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import stats
from scipy.special import gammaincinv

from station.diagnosis import chi2


@pytest.mark.parametrize("k", [1, 2, 3, 4, 5, 7, 10, 12, 20, 33, 0.5, 2.5])
def test_sf_and_logsf_are_scipy_stats_float_for_float(k):
    """Below, at and above the support's start, both sides of the median (where logsf changes
    formula), far in the tail (sf underflowing to 0, logsf to -inf), infinity and NaN."""
    xs = np.concatenate([[-5.0, -1e-300, 0.0, 1e-300, np.nan, np.inf, float(stats.chi2.median(k)),
                          2.0 * float(gammaincinv(k / 2.0, 0.5))],
                         np.geomspace(1e-6, 1e4, 400), np.linspace(0.0, 60.0, 601)])
    for x in xs:
        for mine, theirs in ((chi2.sf(x, k), stats.chi2.sf(x, k)), (chi2.logsf(x, k), stats.chi2.logsf(x, k))):
            theirs = float(theirs)
            assert mine == theirs or (np.isnan(mine) and np.isnan(theirs)), (k, x, mine, theirs)
