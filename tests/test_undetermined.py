"""Directions the data do not determine: a simulated gyro-only yaw swing of the Beaver.

A yaw swing measures the yaw frequency, omega_psi^2 = g (d^2 - e^2) / (R_o Iz_B / m) (eq. (3) with
the sway eliminated; station.estimation.identifiability), so gyro data of a swing that excites the
yaw alone determine I_psi = Iz_B d^2 / (d^2 - e^2) but neither e nor Iz_B. The estimator must say
so in typed findings, hold what it cannot determine, converge on the rest and report I_psi with its
sigma. The swings are the preset's truth with the sway, pitch and lateral initial states zero
(psi_0 = 0.03 rad, psi_dot_0 = 0.01 rad/s: the yaw alone), 30 s at 20 samples/s, the accelerometer
columns NaN.
"""
from __future__ import annotations

import functools
import json
from dataclasses import replace

import numpy as np
import pytest

from station.estimation import FitOptions, fit
from station.estimation.identifiability import YAW_SHARE, render
from station.io.presets import load_preset, preset_truth
from station.series import ImuSeries
from station.simulation import simulate

YAW_ONLY = dict(sigma_0=0.0, sigma_dot_0=0.0, theta_0=0.0, theta_dot_0=0.0, tau_0=0.0, tau_dot_0=0.0)
I_PSI = "Iz_B*d^2/(d^2-e^2)"


@functools.lru_cache(maxsize=16)
def gyro_yaw_swing(e: float, seed: int):
    """(rig, truth values, series): the yaw-only swing with c.g. offset e [m], gyro channels only."""
    rig = load_preset("beaver")
    base = preset_truth("beaver")
    truth = replace(base, values={**base.values, **YAW_ONLY, "e": e})
    s = simulate(rig, truth, seed=seed)
    y = s.y.copy()
    y[:, 3:] = np.nan
    return rig, truth.values, ImuSeries(s.t, y, s.t_acq)


def i_psi(values: dict[str, float], d: float) -> float:
    """I_psi = Iz_B d^2 / (d^2 - e^2) [kg m^2]."""
    return values["Iz_B"] * d ** 2 / (d ** 2 - values["e"] ** 2)


def e_direction(res):
    """The held or dropped direction carrying e (|component| >= YAW_SHARE), and its kind."""
    found = [(x, "held") for x in res.identifiability.held] + [(x, "dropped") for x in res.identifiability.dropped]
    found = [(x, kind) for x, kind in found if abs(x.direction.get("e", 0.0)) >= YAW_SHARE]
    assert len(found) == 1, found
    return found[0]


@pytest.mark.parametrize("seed", [1, 2, 8, 9])
def test_a_creeping_fit_holds_e_and_reports_the_yaw_inertia(seed):
    """e = 0 in the truth. Without the recognition (FitOptions(hold=False)) these four seeds creep
    to the iteration limit (as the Crazyflie logs did), the cost falling by hundredths of a nat per
    iteration; with it (the default) every one converges (measured: 8-20 iterations), holds the
    e direction (e its leading component) and a pitch-sway direction (r ~ Iy_B), and reports I_psi
    within 3 sigma of the truth (measured: z = +2.2, +1.7, +2.1, -0.5 at sigma = 0.12-0.33 kg m^2,
    1e-5 of I_psi, where the simulation's own small model errors show; sigma_held 0.11-0.31,
    sigma_corrected within 4 % of sigma)."""
    rig, truth, series = gyro_yaw_swing(0.0, seed)
    plain = fit(series, rig, options=FitOptions(hold=False))
    assert not plain.converged and plain.reason == "maximum iterations reached"

    res = fit(series, rig)
    assert res.converged, res.reason
    held, kind = e_direction(res)
    assert kind == "held"
    assert held.leading()[0][0] == "e"
    assert held.values["e"] == pytest.approx(res.history[held.iteration].values["e"], abs=0.0)
    assert np.isinf(held.linearity) or abs(held.linearity - 1.0) > FitOptions().hold_linearity
    comb = held.determined
    assert comb is not None and comb.name == I_PSI and comb.unit == "kg m^2"
    assert np.isfinite(comb.value) and 0.0 < comb.sigma < np.inf and 0.0 < comb.sigma_corrected < np.inf
    assert abs(comb.value - i_psi(truth, rig.half_separation)) < 3.0 * comb.sigma
    assert comb.sigma_held <= comb.sigma * (1.0 + 1e-9)
    # e is not left to the linearised "not distinguished from zero" warning: it is held
    assert not any(w.name == "e" for w in res.identifiability.weak)

    # the findings, typed, as the user and the JSON get them (no prose parsed)
    (line,) = [w for w in res.warnings if w.startswith("directions the data do not determine")]
    assert line in render(res.identifiability, res.converged, res.reason)
    data = json.loads(json.dumps(res.identifiability.to_json(), allow_nan=False))
    (j,) = [h for h in data["held"] if h["determined"] is not None and h["determined"]["name"] == I_PSI]
    assert j["determined"]["value"] == pytest.approx(comb.value, rel=1e-15)
    assert j["direction"] == pytest.approx(held.direction, abs=1e-15)


@pytest.mark.parametrize("seed", range(4))
def test_the_period_determines_iz_over_d2_minus_e2_not_iz_plus_m_e2(seed):
    """e = 0.025 m (the preset's) and the yaw alone: e's sensitivities are exactly those of Iz_B
    scaled (it acts through I_psi only), its direction falls below the SVD threshold and is dropped
    (held by the pseudo-inverse, singular value ~1e-15): the fit converges with e near zero (not
    determined: 1-2 mm) and the typed finding carries I_psi, within 3 sigma of the truth's
    (10906.8 kg m^2; measured z = +0.4, -0.3, +0.1, +2.0 at sigma = 0.11-0.32 kg m^2). Iz_B + m e^2,
    the inertia about the suspension's centre line (10901.3 kg m^2), is not what the data determine:
    more than 10 sigma away (measured 17-53)."""
    rig, truth, series = gyro_yaw_swing(0.025, seed)
    res = fit(series, rig)
    assert res.converged, res.reason
    direction, kind = e_direction(res)
    comb = direction.determined
    assert comb is not None and comb.name == I_PSI
    assert np.isfinite(comb.value) and 0.0 < comb.sigma < np.inf
    assert abs(comb.value - i_psi(truth, rig.half_separation)) < 3.0 * comb.sigma
    assert abs(comb.value - (truth["Iz_B"] + rig.mass * truth["e"] ** 2)) > 10.0 * comb.sigma
    assert abs(res.params["e"].value) < 0.2 * truth["e"]


def test_holding_leaves_a_fit_that_converges_without_creeping_unchanged():
    """The preset's swing, gyro only (e determined to 16 cm; tests/test_golden.py holds it bit for
    bit): it never creeps, so nothing is probed or held and the fit is that of hold=False."""
    from conftest import beaver_swing
    rig, s = beaver_swing(0)
    y = s.y.copy()
    y[:, 3:] = np.nan
    series = ImuSeries(s.t, y, s.t_acq)
    res = fit(series, rig)
    plain = fit(series, rig, options=FitOptions(hold=False))
    assert res.identifiability.held == ()
    assert res.iterations == plain.iterations
    assert {p.name: p.value for p in res.params} == {p.name: p.value for p in plain.params}
    assert res.sigma == plain.sigma


@pytest.mark.parametrize("seed", [1, 4])
def test_holding_steers_the_iterations_and_leaves_the_bounds_to_the_data(seed):
    """The preset's swing, gyro only, seeds 1 and 4: e (truth 25 mm, sigma 15 cm) lands at -44 mm
    (e enters the yaw through e^2) and the fit creeps once it is there, so the e direction is held;
    the estimates are those of hold=False (which takes one iteration more) within 0.02 sigma (the
    convergence tolerance; measured 0.005 sigma at most), and so are the sigmas (measured within
    0.13 %): holding does not shrink Iz_B's bound to the conditional one (0.12 kg m^2, where the
    data give 144 kg m^2 through e). I_psi is reported, with sigma 0.14-0.15 kg m^2."""
    from conftest import beaver_swing
    rig, s = beaver_swing(seed)
    y = s.y.copy()
    y[:, 3:] = np.nan
    series = ImuSeries(s.t, y, s.t_acq)
    res = fit(series, rig)
    plain = fit(series, rig, options=FitOptions(hold=False))
    assert res.converged and plain.converged
    held, kind = e_direction(res)
    assert kind == "held" and held.determined is not None and held.determined.name == I_PSI
    for n in ("r", "e", "Iy_B", "Iz_B", "Iyz_B"):
        assert abs(res.params[n].value - plain.params[n].value) < 0.02 * plain.sigma[n], n
        assert res.sigma[n] == pytest.approx(plain.sigma[n], rel=0.01), n
    assert res.sigma["Iz_B"] > 100.0 * held.determined.sigma_held
    d2 = rig.half_separation ** 2
    truth = preset_truth("beaver").values
    assert abs(held.determined.value - truth["Iz_B"] * d2 / (d2 - truth["e"] ** 2)) < 3.0 * held.determined.sigma
