"""The maximum-likelihood estimator on simulated swings with known truth."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy import stats

from conftest import beaver_swing
from station.errors import DataError, FitError
from station.estimation import CorrelatedPair, DroppedDirection, FitOptions, Identifiability, Problem, \
    WeakLinearisation, fit
from station.estimation.identifiability import render
from station.estimation.problem import information
from station.estimation.start import start_parameters
from station.model.linear import LinearModel
from station.io.presets import load_preset
from station.series import ImuSeries
from station.io.presets import preset_truth
from station.simulation import simulate

INERTIA = ("r", "e", "Iy_B", "Iz_B", "Iyz_B")


def z(result, truth, name, corrected=False):
    s = (result.sigma_corrected if corrected else result.sigma)[name]
    return (result.params[name].value - truth.values[name]) / s


def test_fit_recovers_the_beaver_within_3_5_sigma(beaver):
    """Nine estimates of the seed-0 swing within 3.5 sigma of the truth, residuals at the noise level.

    3.5, not 3: for nine honest estimates P(some |z| > 3) = 1 - (1 - 0.0027)^9 = 2.4 %, and this very
    swing has Iyz_B at z = 3.0001 (seed 0 is the first of the 20 in test_bounds_are_honest_over_20_seeds,
    which finds the Iyz_B bound honest: RMS z 1.27 over 20 seeds, inside the sampling band). With 3.5
    the chance of a false alarm on an honest fit is 9 x 4.7e-4 = 0.4 %.
    """
    rig, truth, series = beaver
    res = fit(series, rig)
    assert res.converged, res.reason
    for n in INERTIA + ("R_l", "x_M", "z_M", "bias_r"):
        assert abs(z(res, truth, n)) < 3.5, (n, z(res, truth, n))
    # residuals at the noise level: white noise of one resolution plus quantisation
    for j, c in enumerate(res.channels):
        assert res.residual_rms[c] < 1.2 * rig.resolution[j], c
    assert res.covariance.names == tuple(res.sigma)


def test_bounds_are_honest_over_20_seeds():
    """The Cramer-Rao and the corrected bounds of each inertia parameter are honest over 20 seeds.

    Acceptance bands from the sampling distribution under the null (the bounds are honest, z = error /
    sigma ~ N(0, 1), seeds independent):
    - RMS z of one parameter over n = 20 seeds: n RMS^2 ~ chi^2(n), so the two-sided 99.9 % band is
      sqrt(chi2.ppf([0.0005, 0.9995], n) / n) = [0.52, 1.54]. The 5 parameters are correlated
      (r~Iy_B 0.995, e~Iz_B 0.999) but each RMS is over independent seeds, so each band holds; the ten
      RMS checks (5 parameters, two sigmas) together false-alarm at most 10 x 0.1 % = 1 % (Bonferroni,
      valid whatever the correlation; less, since they are strongly correlated).
    - max |z| over the 5 x 20 = 100 values: the Bonferroni bound P(max |z| > c) <= 100 P(|z| > c) holds
      for correlated z too, so c = Phi^-1(1 - 0.001 / 200) = 4.42 false-alarms with probability at most
      0.1 % (for 100 independent z it is 0.1 %; the correlation only makes it rarer), per sigma
      (Cramer-Rao and corrected: 0.2 % together).
    Measured (seeds 0-19): RMS z 0.80, 0.99, 0.83, 1.07, 1.27 (r, e, Iy_B, Iz_B, Iyz_B), corrected
    0.80-1.34; max |z| 3.28 (Iz_B), corrected 3.44.
    """
    n_seeds = 20
    rms_band = np.sqrt(stats.chi2.ppf([0.0005, 0.9995], n_seeds) / n_seeds)
    z_max = stats.norm.isf(0.001 / (2 * len(INERTIA) * n_seeds))
    truth = preset_truth("beaver")
    zs = {n: [] for n in INERTIA}
    zc = {n: [] for n in INERTIA}
    for seed in range(n_seeds):
        rig, series = beaver_swing(seed)
        res = fit(series, rig)
        assert res.converged, (seed, res.reason)
        for n in INERTIA:
            zs[n].append(z(res, truth, n))
            zc[n].append(z(res, truth, n, corrected=True))
    for n in INERTIA:
        for arr in (np.array(zs[n]), np.array(zc[n])):
            assert np.abs(arr).max() < z_max, (n, z_max, arr)
            rms = float(np.sqrt(np.mean(arr ** 2)))
            assert rms_band[0] <= rms <= rms_band[1], (n, rms, rms_band)


def test_gyro_only_still_gives_Iz(beaver):
    """Accelerometer columns absent: left out of the likelihood; Iz_B within 3 sigma."""
    rig, truth, series = beaver
    y = series.y.copy()
    y[:, 3:] = np.nan
    res = fit(ImuSeries(series.t, y, series.t_acq), rig)
    assert res.converged
    assert abs(z(res, truth, "Iz_B")) < 3.0
    assert np.isnan(res.residual_rms["ax"])
    # the lateral sway and the IMU's lever arm move no gyro: named, and excluded, not silently kept
    unaffected = set(res.identifiability.unaffected)
    assert {"tau_0", "tau_dot_0", "R_l", "x_M", "z_M"} <= unaffected
    assert all(res.params[n].status == "excluded" and n not in res.sigma for n in unaffected)


def test_gaps_and_missing_samples(beaver):
    rig, truth, series = beaver
    rng = np.random.default_rng(7)
    keep = rng.random(len(series)) > 0.2
    keep[(series.t > 12) & (series.t < 14.5)] = False  # a 2.5 s gap
    keep[0] = True
    s2 = ImuSeries(series.t[keep], series.y[keep], series.t_acq[keep])
    y = s2.y.copy()
    y[rng.random(len(s2)) < 0.05, 4] = np.nan  # some single missing values in one channel
    res = fit(ImuSeries(s2.t, y, s2.t_acq), rig)
    assert res.converged
    for n in ("r", "Iy_B", "Iz_B"):
        assert abs(z(res, truth, n)) < 3.5, n


def test_imu_hung_at_90_degrees_pitch():
    """A sensor pitched 90 deg (theta_M = 90, Euler gimbal lock): same accuracy as at 0 deg.

    The accelerometer axes get one resolution here, so that turning the sensor does not move a
    signal onto a coarser axis (the Beaver's az is coarser than its ax)."""
    rig0 = dataclasses.replace(load_preset("beaver"), resolution=(1.745e-5,) * 3 + (0.002,) * 3)
    rig90 = dataclasses.replace(rig0, imu_orientation_deg=(0.0, 90.0, 0.0))
    truth = preset_truth("beaver")
    res90 = fit(simulate(rig90, truth, seed=3), rig90)
    res0 = fit(simulate(rig0, truth, seed=3), rig0)
    assert res90.converged and res0.converged
    for n in ("r", "Iy_B", "Iz_B"):
        assert abs(z(res90, truth, n)) < 3.0, n
        assert res90.sigma[n] < 1.3 * res0.sigma[n], n


def test_correlated_pairs_are_named(beaver):
    rig, truth, series = beaver
    res = fit(series, rig)
    pairs = {(p.a, p.b): p.rho for p in res.identifiability.correlated}
    assert pairs[("r", "Iy_B")] == pytest.approx(res.correlation["r", "Iy_B"], abs=1e-12)
    assert abs(pairs[("r", "Iy_B")]) > 0.95
    # exactly the pairs above the warning level, each once
    names = res.correlation.names
    above = {(a, b) for i, a in enumerate(names) for b in names[i + 1:]
             if abs(res.correlation[a, b]) > res.identifiability.threshold}
    assert set(pairs) == above and len(pairs) == len(res.identifiability.correlated)


def test_rendered_warnings_match_the_typed_findings(beaver):
    """The warning lines are rendered from the typed findings: one line per kind, in order, naming
    what the finding names (this is the only test that reads the text)."""
    rig, _, series = beaver
    res = fit(series, rig, options=FitOptions(max_iterations=1))
    assert res.warnings == render(res.identifiability, res.converged, res.reason)
    ident = Identifiability(
        unaffected=("tau_0", "R_l"),
        correlated=(CorrelatedPair("r", "Iy_B", 0.995),),
        dropped=(DroppedDirection({"bias_q": -0.6, "Iz_B": 0.01, "bias_r": 0.8}, 3e-12),),
        weak=(WeakLinearisation("e", 0.004, 0.005, ("Iz_B", "Iyz_B")),), threshold=0.9)
    lines = render(ident, False, "maximum iterations reached")
    assert len(lines) == 5
    unaffected, correlated, dropped, converged, weak = lines
    assert "do not affect the outputs" in unaffected and "tau_0, R_l" in unaffected
    assert "|rho| > 0.90" in correlated and "r~Iy_B (+0.995)" in correlated
    assert "+0.80*bias_r -0.60*bias_q (singular value 3.0e-12" in dropped and "Iz_B" not in dropped
    assert converged == "not converged: maximum iterations reached"
    assert weak.startswith("e = 0.004 +- 0.005 m is not distinguished from zero") and "Iz_B and Iyz_B" in weak
    assert render(Identifiability(), True, "converged") == []


def test_fit_does_not_mutate_inputs(beaver):
    """The series' arrays and the start ParameterSet passed in are unchanged by the fit that used them."""
    rig, truth, series = beaver
    model = LinearModel()
    ps = start_parameters(model, rig, series)
    params_before = list(ps)  # Parameter is frozen: equal records mean nothing in the set changed
    arrays_before = {k: getattr(series, k).copy() for k in ("t", "y", "t_acq")}
    meta_before = dict(series.meta)
    res = fit(series, rig, params=ps)
    assert res.converged, res.reason
    # the fit started from ps, and moved away from it
    assert res.history[0].values == {n: ps[n].value for n in res.history[0].values}
    assert res.params["Iy_B"].value != ps["Iy_B"].value
    for k, before in arrays_before.items():
        assert np.array_equal(getattr(series, k), before, equal_nan=True), k
    assert series.meta == meta_before
    assert list(ps) == params_before and ps.values() == {p.name: p.value for p in params_before}


def test_information_matrix_is_symmetric_positive_definite(beaver):
    rig, truth, series = beaver
    prob = Problem(LinearModel(), series, rig)
    from station.simulation import truth_parameters
    ps = truth_parameters(rig, truth)
    free = ps.free_names()
    y0, S = prob.evaluate(ps, free)
    v = prob.residuals(y0)
    Mi, _ = information(S, v, prob.noise_var(v), prob.mask)
    assert np.allclose(Mi, Mi.T)
    assert np.linalg.eigvalsh(Mi / np.sqrt(np.outer(np.diag(Mi), np.diag(Mi)))).min() > 0


def test_filter_gain_bias_is_negligible():
    """The Bessel filter's gain (0.9992 at the swing frequencies) is not modelled: with the same
    noise, fits with and without the filter differ by well under one sigma."""
    rig = load_preset("beaver")
    truth = preset_truth("beaver")
    a = fit(simulate(rig, truth, seed=5), rig)
    rig0 = dataclasses.replace(rig, filter_delay=0.0)
    b = fit(simulate(rig0, truth, seed=5), rig0)
    for n in INERTIA:
        assert abs(a.params[n].value - b.params[n].value) < 0.5 * a.sigma[n], n


def test_no_swing_is_a_clear_error(beaver):
    rig, _, series = beaver
    rng = np.random.default_rng(0)
    y = np.tile([0.0, 0.0, 0.0, 0.0, 0.0, -9.81], (600, 1)) + rng.normal(0, 1e-5, (600, 6))
    with pytest.raises(DataError, match="no swing"):
        fit(ImuSeries(np.arange(600) * 0.05, y), rig)


def test_too_short_and_backwards_time(beaver):
    rig, _, series = beaver
    with pytest.raises(DataError, match="too short"):
        fit(series.window(0, 0.5), rig)
    with pytest.raises(DataError, match="too short a record: 4.00 s"):
        fit(series.window(0, 4.0), rig)
    t = series.t.copy()
    t[100] = t[98]
    with pytest.raises(DataError, match="backwards"):
        fit(ImuSeries(t, series.y), rig)


def test_divergence_is_reported(beaver):
    """A fit stopped before convergence says so; a model response that blows up raises FitError."""
    rig, _, series = beaver
    res = fit(series, rig, options=FitOptions(max_iterations=1))
    assert not res.converged and res.iterations == 1
    assert res.reason == "maximum iterations reached"
    ps = LinearModel().default_parameters(rig).with_values({"Iz_B": 0.0, "e": 0.0})
    with pytest.raises(FitError):
        fit(series, rig, params=ps)


def test_joint_fit_of_two_swings_shares_the_inertia():
    """Two swings of one aircraft (different pushes and noise): shared r, e, Iy_B, Iz_B, Iyz_B,
    each swing its own initial state and biases; the shared sigmas shrink by about 1/sqrt(2)."""
    from station.estimation import fit_joint
    rig = load_preset("beaver")
    truth = preset_truth("beaver")
    other = dict(truth.values, sigma_0=-0.012, psi_0=-0.025, theta_dot_0=0.008, bias_r=-3e-5)
    truth2 = dataclasses.replace(truth, values=other)
    s1 = simulate(rig, truth, seed=11)
    s2 = simulate(rig, truth2, seed=12)
    r1, r2 = fit_joint([(s1, rig), (s2, rig)])
    single = fit(s1, rig)
    assert r1.converged and r2.converged
    for n in INERTIA:
        assert r1.params[n].value == r2.params[n].value
        assert abs(z(r1, truth, n)) < 3.5, n
        assert r1.sigma[n] < 0.9 * single.sigma[n], n
    assert abs(r2.params["bias_r"].value - (-3e-5)) < 3.5 * r2.sigma["bias_r"]
    assert abs(r1.params["bias_r"].value - 5e-5) < 3.5 * r1.sigma["bias_r"]


@pytest.mark.parametrize("seconds,seed,push", [
    (12.0, 1, {}), (15.0, 2, {}), (20.0, 3, {}), (25.0, 4, {}),
    (30.0, 5, {"sigma_0": 0.03, "psi_0": 0.005, "theta_0": 0.0}),      # sway-dominated push
    (30.0, 6, {"sigma_0": 0.002, "psi_0": 0.05, "theta_dot_0": 0.0}),  # yaw-dominated push
])
def test_start_values_are_robust_to_window_and_push(seconds, seed, push):
    """Short windows (spectral leakage) and other pushes: the fit still lands in the true basin.

    (A spurious spectral peak once started a 24 s window at r = 2.9 m, where Gauss-Newton converged;
    the bounds below are a basin check, ~10 sigma wide.)"""
    rig = load_preset("beaver")
    truth = preset_truth("beaver")
    truth = dataclasses.replace(truth, values=dict(truth.values, **push))
    res = fit(simulate(rig, truth, seed=seed, seconds=seconds), rig)
    assert res.converged, res.reason
    for n, tol in (("r", 0.01), ("Iy_B", 0.005), ("Iz_B", 0.002)):
        assert abs(res.params[n].value / truth.values[n] - 1) < tol, (n, res.params[n].value, truth.values[n])


def test_warns_when_e_is_not_distinguished_from_zero(beaver):
    """Where e is within 3 sigma of zero the bounds on Iz_B and Iyz_B may be optimistic: say so."""
    rig, truth, series = beaver
    clear = fit(series, rig)
    assert abs(clear.params["e"].value) > 3 * clear.sigma["e"] and clear.identifiability.weak == ()
    small = dataclasses.replace(truth, values=dict(truth.values, e=0.005))
    res = fit(simulate(rig, small, seed=1), rig)
    (weak,) = res.identifiability.weak
    assert weak.name == "e" and set(weak.affected) == {"Iz_B", "Iyz_B"}
    assert weak.value == res.params["e"].value and weak.sigma == res.sigma["e"]
    assert abs(weak.value) < 3 * weak.sigma
