"""Residual analysis (station.diagnosis): the rig's modes, whiteness, spectral lines and their location.

Evidence: the Beaver's mode frequencies against the bifilar formulas; white Gaussian noise called
white at the stated false-alarm rate; lines planted at a harmonic and a combination of the modes found
and named; coloured residuals called not white; irregular, gapped sample times; absent channels; and
the residuals of a real fit of the simulated Beaver swing white at the resolution.
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from station.constants import G0
from station.diagnosis import (Mode, analyse, analyse_fit, autocorrelation, candidates, locate, rig_modes,
                               spectrum, whiteness)
from station.diagnosis.residuals import _Periodogram
from station.estimation import fit
from station.io.presets import load_preset, preset_truth
from station.series import CHANNELS

from conftest import beaver_swing

RIG = load_preset("beaver")
TRUTH = preset_truth("beaver").values
RES = np.asarray(RIG.resolution)
T20 = np.arange(600) / 20.0          # the simulated swing's 30 s at 20 samples/s


@pytest.fixture(scope="module")
def modes() -> tuple[Mode, ...]:
    return rig_modes(TRUTH, RIG)


def _by_name(modes) -> dict[str, Mode]:
    return {m.name: m for m in modes}


def _irregular(rng: np.random.Generator, seconds: float = 40.0) -> np.ndarray:
    """Sample times like the real logs: ~31 Hz with +-20 % jitter and, 2 % of the time, a 0.1-0.3 s gap."""
    dt = (1.0 / 31.0) * (1.0 + 0.2 * rng.uniform(-1.0, 1.0, int(seconds * 40)))
    gap = rng.random(dt.size) < 0.02
    dt[gap] = rng.uniform(0.1, 0.3, gap.sum())
    t = np.cumsum(dt)
    return t[t < seconds]


def _binomial_band(n: int, p: float, level: float = 1e-3) -> tuple[int, int]:
    """Counts outside which a Binomial(n, p) falls with probability below `level` (two-sided)."""
    return int(stats.binom.ppf(level / 2, n, p)), int(stats.binom.isf(level / 2, n, p))


# --------------------------------------------------------------------------- modes

def test_beaver_modes_match_the_bifilar_formulas(modes):
    m = _by_name(modes)
    assert sorted(m) == sorted(["longitudinal sway", "lateral sway", "yaw", "pitch"])
    d, R_o, mass = RIG.half_separation, RIG.pendulum_length, RIG.mass
    yaw2 = G0 * d ** 2 / (R_o * TRUTH["Iz_B"] / mass)
    assert m["yaw"].omega ** 2 == pytest.approx(yaw2, rel=1e-2)        # coupled through e, Iyz_B
    assert m["lateral sway"].omega ** 2 == pytest.approx(G0 / TRUTH["R_l"], rel=1e-3)
    for mode in modes:
        assert mode.frequency == pytest.approx(mode.omega / (2 * np.pi), rel=1e-12)
        assert mode.damping == 0.0                  # the quadratic law (4) has no slope at rest
    # the truth file's design: longitudinal sway about twice the pitch frequency, as in the paper
    assert 1.8 < m["longitudinal sway"].omega / m["pitch"].omega < 2.2


def test_symmetric_yaw_is_exactly_bifilar_and_viscous_damping_gives_its_ratio():
    c_N = 0.05                                              # [m^2/s] viscous yaw damping per unit mass
    v = dict(TRUTH, e=0.0, Iyz_B=0.0, cN=c_N)
    m = _by_name(rig_modes(v, RIG))
    Iz_m = v["Iz_B"] / RIG.mass
    omega = np.sqrt(G0 * RIG.half_separation ** 2 / (RIG.pendulum_length * Iz_m))
    assert m["yaw"].omega == pytest.approx(omega, rel=1e-10)            # decoupled when e = Iyz_B = 0
    assert m["yaw"].damping == pytest.approx(c_N / (2 * omega * Iz_m), rel=1e-10)
    assert m["yaw"].omega_damped < m["yaw"].omega
    assert m["pitch"].damping == 0.0 and m["lateral sway"].damping == 0.0


@pytest.mark.parametrize("r", [0.1, 0.4, 1.5])
def test_mode_names_are_one_to_one_and_follow_the_dominant_coordinate(r):
    modes = rig_modes(dict(TRUTH, r=r), RIG)
    assert len({m.name for m in modes}) == 4
    dominant = {"longitudinal sway": 0, "lateral sway": 1, "yaw": 2, "pitch": 3}
    for m in modes:
        assert np.linalg.norm(m.shape) == pytest.approx(1.0)
        assert m.shape[dominant[m.name]] > 0.5


# --------------------------------------------------------------------------- white noise

@pytest.mark.parametrize("seed", range(5))
def test_white_noise_is_white_at_the_resolution(seed, modes):
    rng = np.random.default_rng(seed)
    rep = analyse(T20, rng.standard_normal((600, 6)) * RES, RES, modes, alpha=0.05)
    for c in rep.channels:
        assert c.present and c.n == 600
        assert c.rms_ratio == pytest.approx(1.0, abs=0.1)
        assert c.at_noise_level
        assert c.whiteness.band == pytest.approx(1.96 / np.sqrt(600))
        assert c.whiteness.fraction_outside <= 0.2
        assert c.spectrum.uniform
        assert c.spectrum.floor == pytest.approx(RES[CHANNELS.index(c.channel)] ** 2, rel=0.25)
    assert sum(not c.white for c in rep.channels) <= 2      # P(> 2 of 6 at alpha 0.05) = 0.2 %


def test_false_alarm_rate_of_white_noise_is_alpha():
    """1200 channels of white noise (200 seeds x 6): the verdict `not white` at rate alpha, each test at
    alpha / 2, within the 99.9 % binomial band."""
    alpha, n = 0.05, 0
    not_white = ljung_box = lines = 0
    for seed in range(200):
        rng = np.random.default_rng(1000 + seed)
        rep = analyse(T20, rng.standard_normal((600, 6)) * RES, RES, alpha=alpha)
        for c in rep.channels:
            n += 1
            not_white += not c.white
            ljung_box += not c.whiteness.white
            lines += bool(c.peaks)
        assert {f.kind for f in rep.findings} <= {"not white", "peak"}
    lo, hi = _binomial_band(n, alpha)
    assert lo <= not_white <= hi
    lo, hi = _binomial_band(n, alpha / 2)
    assert lo <= ljung_box <= hi and lo <= lines <= hi


# --------------------------------------------------------------------------- lines

def test_line_at_twice_the_yaw_frequency_is_found_and_named(modes):
    rng = np.random.default_rng(7)
    yaw = _by_name(modes)["yaw"]
    A = 0.5 * RES[2]                                 # half a resolution: below the level, yet coherent
    res = rng.standard_normal((600, 6)) * RES
    res[:, 2] += A * np.sin(2 * yaw.omega * T20 + 0.3)
    rep = analyse(T20, res, RES, modes, alpha=0.01)
    r = rep["r"]
    assert not r.white and r.at_noise_level
    (peak,) = r.peaks
    assert peak.location.label == "2 x yaw" and peak.location.kind == "harmonic"
    assert peak.frequency == pytest.approx(2 * yaw.frequency, abs=0.25 * r.spectrum.bin)  # 4 x CRLB
    assert peak.omega == pytest.approx(2 * np.pi * peak.frequency)
    assert peak.amplitude == pytest.approx(A, rel=0.2)
    assert peak.power_ratio > r.spectrum.threshold and peak.p_value < 1e-4
    assert any(f.channel == "r" and f.kind == "peak" and f.text.startswith(
        f"peak at {peak.frequency:.4g} Hz near 2 x yaw") for f in rep.findings)
    assert all(not c.peaks for c in rep.channels if c.channel != "r")


def test_sum_frequency_is_named_as_the_combination(modes):
    rng = np.random.default_rng(11)
    m = _by_name(modes)
    omega = m["yaw"].omega + m["pitch"].omega
    res = rng.standard_normal((600, 6)) * RES
    res[:, 1] += 1.0 * RES[1] * np.cos(omega * T20)
    peak = analyse(T20, res, RES, modes, alpha=0.01)["q"].peaks[0]
    assert peak.location.label == "yaw + pitch" and peak.location.kind == "sum"
    assert abs(peak.location.offset) < 0.2 * peak.location.tolerance
    assert "lateral sway" in peak.location.alternatives         # 0.015 Hz away: within one bin


def test_candidates_and_location_labels(modes):
    m = _by_name(modes)
    labels = {c[0]: c for c in candidates(modes)}
    assert len(labels) == 4 + 8 + 12
    assert labels["3 x pitch"][2] == pytest.approx(3 * m["pitch"].omega)
    assert labels["longitudinal sway - yaw"][1] == "difference"
    tol = 2 * np.pi / 30.0
    loc = locate(m["pitch"].omega + m["longitudinal sway"].omega, modes, tol)
    assert loc.label == "pitch + longitudinal sway" and loc.offset == pytest.approx(0.0, abs=1e-12)
    assert locate(m["yaw"].omega, [("yaw", m["yaw"].omega)], tol).label == "yaw"  # (name, omega) pairs
    far = locate(20.0, modes, tol)
    assert far.label == "unexplained" and far.nearest == "3 x longitudinal sway" and abs(far.offset) > tol
    assert locate(1.0, None, tol).label == "unexplained"


def test_lines_in_a_residual_without_modes_are_unexplained():
    rng = np.random.default_rng(3)
    x = rng.standard_normal(600) + 0.8 * np.sin(2 * np.pi * 2.0 * T20)
    sp = spectrum(T20, x, alpha=0.01)
    assert [p.location.label for p in sp.peaks] == ["unexplained"]
    assert sp.peaks[0].frequency == pytest.approx(2.0, abs=0.005)            # 4 x CRLB
    assert sp.threshold == pytest.approx(np.log(sp.n_freqs / 0.01))


# --------------------------------------------------------------------------- coloured residuals

def test_ar1_residual_is_not_white():
    rng = np.random.default_rng(5)
    e = rng.standard_normal(600)
    x = np.empty(600)
    x[0] = e[0]
    for i in range(1, 600):
        x[i] = 0.5 * x[i - 1] + e[i]
    res = np.full((600, 6), np.nan)
    res[:, 3] = x * RES[3]
    rep = analyse(T20, res, RES, alpha=0.05)
    ax = rep["ax"]
    assert ax.whiteness.p_value < 1e-20 and not ax.white
    assert ax.whiteness.rho[0] == pytest.approx(0.5, abs=3 / np.sqrt(600))
    assert ax.whiteness.fraction_outside > 0.05
    assert [f.kind for f in rep.findings if f.kind != "peak"] == ["not white"]


def test_ljung_box_statistic_and_dof_reduction():
    x = np.random.default_rng(9).standard_normal(400)
    w = whiteness(x, lags=8, fitted=2)
    rho = autocorrelation(x, 8)
    q = 400 * 402 * np.sum(rho ** 2 / (400 - np.arange(1, 9)))
    assert w.q == pytest.approx(q) and w.dof == 6 and w.q_lags == 8
    assert w.p_value == pytest.approx(stats.chi2.sf(q, 6))
    xc = x - x.mean()
    assert rho[2] == pytest.approx(np.sum(xc[:-3] * xc[3:]) / np.sum(xc ** 2))
    with pytest.raises(ValueError):
        whiteness(x, lags=8, fitted=8)


def test_residual_above_resolution_is_reported():
    rng = np.random.default_rng(2)
    rep = analyse(T20, 3.0 * rng.standard_normal((600, 6)) * RES, RES, alpha=0.05)
    assert all(not c.at_noise_level and c.rms_ratio == pytest.approx(3.0, rel=0.1) for c in rep.channels)
    assert sum(f.kind == "above resolution" for f in rep.findings) == 6
    assert not rep.at_noise_level


# --------------------------------------------------------------------------- sample times, gaps, absence

def test_irregular_sample_times_with_gaps(modes):
    rng = np.random.default_rng(21)
    t = _irregular(rng)
    assert np.diff(t).max() > 0.2
    yaw = _by_name(modes)["yaw"]
    res = rng.standard_normal((t.size, 6)) * RES
    res[:, 2] += 1.0 * RES[2] * np.sin(2 * yaw.omega * t)
    res[rng.random(t.size) < 0.05, 4] = np.nan                           # a few samples lost on ay
    rep = analyse(t, res, RES, modes, alpha=0.01)
    assert not rep["r"].spectrum.uniform
    assert [p.location.label for p in rep["r"].peaks] == ["2 x yaw"]
    assert rep["r"].peaks[0].amplitude == pytest.approx(RES[2], rel=0.2)
    assert rep["ay"].n == int(np.isfinite(res[:, 4]).sum())
    assert all(rep[c].white for c in ("p", "q", "ax", "ay", "az"))


def test_direct_sum_equals_the_fft_on_uniform_samples():
    x = np.random.default_rng(4).standard_normal(T20.size)
    fft, direct = _Periodogram(T20), _Periodogram(T20, direct=True)
    assert fft.fft and not direct.fft
    np.testing.assert_allclose(direct.power(x), fft.power(x), rtol=1e-9, atol=1e-12)
    k = 37                                                   # and both equal the definition
    y = fft.w * (x - np.sum(fft.w * x) / np.sum(fft.w))
    p = abs(np.sum(y * np.exp(-2j * np.pi * fft.freq[k] * T20))) ** 2 / np.sum(fft.w ** 2)
    assert fft.power(x)[k] == pytest.approx(p)


def test_absent_channel_is_reported_absent():
    rng = np.random.default_rng(8)
    res = rng.standard_normal((600, 6)) * RES
    res[:, 3:] = np.nan                                       # a gyro-only log
    rep = analyse(T20, res, RES, alpha=0.05)
    assert rep.present == ("p", "q", "r")
    for name in ("ax", "ay", "az"):
        c = rep[name]
        assert not c.present and c.n == 0 and np.isnan(c.rms)
        assert c.whiteness is None and c.spectrum is None and c.peaks == () and not c.white
    assert not any(f.channel in ("ax", "ay", "az") for f in rep.findings)
    with pytest.raises(KeyError):
        rep["x"]


# --------------------------------------------------------------------------- a real fit

def test_residuals_of_the_beaver_fit_are_white_at_the_resolution():
    """The simulated noise is one resolution plus quantisation, RMS sqrt(1 + 1/12) = 1.04 resolutions.

    alpha = 0.001 per channel: a single realisation's six verdicts then fail by chance 0.6 % of the
    time (seed 0's q has a line at 6.4 Hz with corrected p = 0.002, as chance gives; the study over
    seeds is the next test). A model error gives p far below.
    """
    rig, series = beaver_swing(0)
    result = fit(series, rig)
    rep = analyse_fit(result, rig, alpha=0.001)
    assert rep.white and rep.at_noise_level and rep.findings == ()
    for c in rep.channels:
        assert 0.95 <= c.rms_ratio <= 1.15
    assert [name for name, _ in rep.modes] == [m.name for m in rig_modes(result.params.values(), rig)]


def test_beaver_fit_residuals_over_seeds_call_not_white_at_rate_alpha():
    alpha, verdicts = 0.05, []
    for seed in range(10):
        rig, series = beaver_swing(seed)
        verdicts += [not c.white for c in analyse_fit(fit(series, rig), rig, alpha=alpha).channels]
    assert sum(verdicts) <= _binomial_band(len(verdicts), alpha)[1]
