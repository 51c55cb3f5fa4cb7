"""station.estimation.start: start values from the rig file and the data alone."""
from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest

from conftest import beaver_swing
from station import frames
from station.constants import G0
from station.errors import DataError
from station.estimation.start import (check_swing, inertia_from_frequencies, initial_state_lsq,
                                      orientation_from_gravity, spectral_peaks, spectral_peaks_rows)
from station.io.presets import load_preset, preset_truth
from station.model import get_variant
from station.model.equations import DAMPING, INITIAL_STATE
from station.series import ImuSeries
from station.simulation import simulate, truth_parameters

TONES = ((0.31, 1.0), (0.73, 0.4), (1.9, 0.15))  # frequency [Hz], amplitude


def tones(t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    y = sum(a * np.sin(2 * np.pi * f * t + k) for k, (f, a) in enumerate(TONES))
    return y + 0.01 * rng.standard_normal(t.size) + 0.3  # an offset too: it is no peak


@pytest.mark.parametrize("irregular", [False, True], ids=["uniform", "irregular"])
def test_spectral_peaks_recover_the_frequencies_of_a_sum_of_sinusoids(irregular):
    """60 s at 20 samples/s (a bin is 1/60 Hz = 5 % of the lowest tone): the interpolated peaks are
    within 0.1 % of each tone, strongest first; irregular samples are resampled first."""
    rng = np.random.default_rng(4)
    t = np.arange(1200) * 0.05
    if irregular:
        t = t + rng.uniform(-0.02, 0.02, t.size)
    peaks = spectral_peaks(t, tones(t, rng), 3)
    assert len(peaks) == 3
    for (w, _), (f, _) in zip(peaks, TONES):
        assert w / (2 * np.pi) == pytest.approx(f, rel=1e-3)
    powers = [p for _, p in peaks]
    assert powers == sorted(powers, reverse=True)
    # a constant has no peak
    assert spectral_peaks(t, np.full(t.size, 0.3), 3) == []


def test_spectra_of_several_rows_are_each_rows_own():
    """spectral_peaks_rows: each row's peaks are exactly those of its own spectral_peaks call; no
    rows, no peaks."""
    rng = np.random.default_rng(6)
    t = np.arange(1200) * 0.05 + rng.uniform(-0.02, 0.02, 1200)
    rows = np.array([tones(t, rng), np.full(t.size, 0.3), 2.0 * tones(t, rng)])
    got = spectral_peaks_rows(t, rows, (3, 2, 1))
    assert got == [spectral_peaks(t, y, n) for y, n in zip(rows, (3, 2, 1))]
    assert spectral_peaks_rows(t, rows[:0], ()) == []


def test_a_gap_in_every_rate_channel_still_gets_start_values():
    """A dropped sample in each gyro channel: check_swing takes each from its own samples (no channel
    is complete, so none goes through the shared transform) and the start values come as usual."""
    rig, series = beaver_swing(0)
    y = series.y.copy()
    y[100, 0] = y[200, 1] = y[300, 2] = np.nan
    gappy = dataclasses.replace(series, y=y)
    check_swing(rig, gappy)
    start = inertia_from_frequencies(rig, gappy)
    truth = preset_truth("beaver").values
    assert start["Iz_B"] == pytest.approx(truth["Iz_B"], rel=0.02)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_inertia_from_frequencies_of_a_simulated_beaver_swing(seed):
    """r, Iy_B, Iz_B and R_l from the mode frequencies alone (e = Iyz = 0 and no damping assumed)
    within 2 % of the truth (measured: at most 0.8 %, r and Iy_B; Iz_B 0.07 %)."""
    rig, series = beaver_swing(seed)
    truth = preset_truth("beaver").values
    start = inertia_from_frequencies(rig, series)
    assert set(start) == {"r", "Iy_B", "Iz_B", "R_l"}
    for name, value in start.items():
        assert value == pytest.approx(truth[name], rel=0.02), name


@pytest.mark.parametrize("nominal", [(0.0, 0.0, 0.0), (0.0, 90.0, 0.0), (20.0, 10.0, -30.0)])
def test_orientation_from_gravity_recovers_a_small_tilt(nominal):
    """At rest the mean specific force is gravity seen through C_MB = small_rotation(rho) C_nom. The
    correction recovered is rho's part across gravity (a rotation about gravity does not show), to
    first order: the error is below |rho|^2."""
    rig = dataclasses.replace(load_preset("beaver"), imu_orientation_deg=nominal)
    rho = np.array([0.01, -0.02, 0.015])
    c_nom = frames.dcm_from_euler(*np.radians(nominal))
    f_m = frames.small_rotation(rho) @ c_nom @ np.array([0.0, 0.0, -G0])
    rng = np.random.default_rng(2)
    y = np.hstack([np.zeros((600, 3)), f_m + 0.002 * rng.standard_normal((600, 3))])
    got = orientation_from_gravity(rig, ImuSeries(np.arange(600) * 0.05, y))
    down = c_nom @ np.array([0.0, 0.0, 1.0])  # gravity's direction in F_M
    across = rho - down * (down @ rho)
    est = np.array([got["rho_x_M"], got["rho_y_M"], got["rho_z_M"]])
    assert np.abs(est - across).max() < rho @ rho, (est, across)
    assert abs(est @ down) < 1e-12
    # without accelerometers there is nothing to say
    y[:, 3:] = np.nan
    assert orientation_from_gravity(rig, ImuSeries(np.arange(600) * 0.05, y)) == {}


@functools.lru_cache(maxsize=1)
def undamped_swing():
    """(rig, truth, series): the Beaver swing with every damping coefficient zero, seed 3."""
    rig = load_preset("beaver")
    truth = preset_truth("beaver")
    undamped = dataclasses.replace(truth, values=dict(truth.values, **{n: 0.0 for n in DAMPING}))
    return rig, undamped, simulate(rig, undamped, seed=3)


def test_initial_state_lsq_recovers_the_simulated_initial_state():
    """With no damping the outputs are linear in the initial state and the rate biases: least
    squares recovers them (every other parameter at its truth, biases started at zero): the state
    within 0.2 % of its largest component (0.03 rad; measured 0.04 %), the biases within 2e-6 rad/s
    (a tenth of the resolution). The one approximation left is the anti-aliasing filter's gain
    (0.9992, 0.08 % of each amplitude), not modelled by the estimator."""
    rig, undamped, series = undamped_swing()
    model = get_variant("linear")
    ps = truth_parameters(rig, undamped).with_values(
        {**{n: 0.0 for n in INITIAL_STATE}, "bias_p": 0.0, "bias_q": 0.0, "bias_r": 0.0})
    got = initial_state_lsq(model, ps, series, rig)
    names = [n for n in INITIAL_STATE if n in ps.free_names()]
    assert set(got) == set(names) | {"bias_p", "bias_q", "bias_r"}
    scale = max(abs(undamped.values[n]) for n in names)
    for name in names:
        assert abs(got[name] - undamped.values[name]) < 2e-3 * scale, name
    for name in ("bias_p", "bias_q", "bias_r"):  # resolution 1.7e-5 rad/s
        assert abs(got[name] - undamped.values[name]) < 2e-6, name


def test_initial_state_lsq_returns_biases_not_their_corrections():
    """Rate biases started away from zero (a refit from a previous fit's estimates) come back as the
    bias (2e-4 rad/s here), not as the small correction to their start (~4e-7 rad/s, a former defect)."""
    rig, undamped, series = undamped_swing()
    ps = truth_parameters(rig, undamped)  # the rate biases start at their true values
    got = initial_state_lsq(get_variant("linear"), ps, series, rig)
    assert got["bias_p"] == pytest.approx(undamped.values["bias_p"], abs=2e-6)


def test_check_swing_rejects_data_at_rest_and_accepts_a_swing(beaver):
    rig, _, series = beaver
    check_swing(rig, series)
    rng = np.random.default_rng(0)
    rest = np.tile([0.0, 0.0, 0.0, 0.0, 0.0, -G0], (600, 1)) \
        + rng.standard_normal((600, 6)) * np.asarray(rig.resolution)
    with pytest.raises(DataError, match="no swing found: the rates vary by at most") as info:
        check_swing(rig, ImuSeries(np.arange(600) * 0.05, rest))
    assert "\n" not in str(info.value)
    # a swing in one rate channel is enough; with no rate channel there is nothing to judge
    one = rest.copy()
    one[:, 2] += 0.01 * np.sin(np.arange(600) * 0.05)
    check_swing(rig, ImuSeries(np.arange(600) * 0.05, one))
    rest[:, :3] = np.nan
    check_swing(rig, ImuSeries(np.arange(600) * 0.05, rest))
