"""The model-variant contract, checked for every registered variant and every extension: copy a case to add one.

For `linear` and for `linear+nonlinear-kinematics+EXT`, each extension EXT of station.model.hypotheses:
  - the parameters are named, with units, statuses and descriptions;
  - `sensitivities` (the derivative beside the model) equals central finite differences of `outputs`;
  - the estimator's model and the physics it describes agree far below the instrument resolution
    (the linear variant: its own simulator; the extensions: the exact simulator with the effect);
  - a swing simulated with known truth is fitted by the unchanged estimator within 3 sigma.

To add an extension: write station/model/hypotheses/<name>.py, import it in hypotheses/__init__.py,
give the exact simulator the effect (station.simulation.exact) and add its CASES entry below.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from station.constants import INERTIA
from station.estimation import fit
from station.estimation.start import start_parameters
from station.io.presets import load_preset, preset_truth
from station.model import EXTENSIONS, VARIANTS, get_variant
from station.model.contract import batch
from station.params import FREE, STATUSES
from station.series import CHANNELS
from station.simulation import simulate, truth_parameters
from station.simulation.exact import effect_truth, simulate_exact

# name -> (effects of the exact simulator, or None: the variant's own simulator; the effect's
#          parameters the fit must recover besides the inertia)
NL = "linear+nonlinear-kinematics"
CASES: dict[str, tuple[dict | None, tuple[str, ...]]] = {
    "linear": (None, ()),
    NL: ({}, ()),
    f"{NL}+arm-dynamics": ({"arm-dynamics": 15.0}, ("arm_mass",)),
    f"{NL}+lateral-friction": ({"lateral-friction": 3e-4}, ("mu_l",)),
    f"{NL}+viscous-damping": ({"viscous-damping": 5e-3}, ("cX", "cN")),
    f"{NL}+gyro-scale": ({"gyro-scale": {"q": 1.01}}, ("k_q",)),
    f"{NL}+accel-scale": ({"accel-scale": {"ax": 0.99}}, ("k_ax",)),
    f"{NL}+time-offset": ({"time-offset": 0.02}, ("dt_acc",)),
    f"{NL}+accel-bias": ({"accel-bias": {"ay": 0.01}}, ("bias_ay",)),
    f"{NL}+clock-rate": ({"clock-rate": 0.01}, ("kappa_clock",)),
    f"{NL}+pendulum-length": ({"pendulum-length": 0.05}, ("R_o",)),
}
NAMES = sorted(VARIANTS) + [NL] + [f"{NL}+{e}" for e in EXTENSIONS if e != "nonlinear-kinematics"]


@pytest.fixture(scope="module", params=NAMES)
def case(request):
    name = request.param
    assert name in CASES, f"variant {name!r} has no case in tests/test_variants.py: add one"
    rig = dataclasses.replace(load_preset("beaver"), arm_mass=None)
    effects, recover = CASES[name]
    truth = preset_truth("beaver")
    return get_variant(name), rig, truth, effects, recover


def true_values(rig, truth, effects) -> dict[str, float]:
    """The truth in the estimator's names (the effects' parameters included)."""
    return dict(truth.values) if effects is None else effect_truth(rig, truth, effects)


def simulated(rig, truth, effects, **kw):
    return simulate(rig, truth, **kw) if effects is None else simulate_exact(rig, truth, effects, **kw)


def truth_values(variant, rig, truth, effects):
    ps = variant.default_parameters(rig)
    return ps.with_values({k: v for k, v in true_values(rig, truth, effects).items() if k in ps})


def test_parameters_are_labelled(case):
    variant, rig, *_ = case
    ps = variant.default_parameters(rig)
    assert variant.name and variant.description
    assert len(set(ps.names())) == len(ps)
    for p in ps:
        assert p.unit and p.description and p.status in STATUSES, p
        assert p.bounds[0] <= p.value <= p.bounds[1], p
    assert ps.free_names(), "a variant with nothing to estimate"


def test_sensitivities_equal_finite_differences(case):
    variant, rig, truth, effects, recover = case
    ps = truth_values(variant, rig, truth, effects)
    for n in recover:
        ps = ps.with_status(n, FREE)
    values = ps.values()
    free = ps.free_names()
    t = np.arange(120) * 0.05
    y0, S = variant.sensitivities(values, free, t, rig)
    assert S.shape == (len(free), t.size, len(CHANNELS))
    for k, n in enumerate(free):
        h = 1e-6 * max(1.0, abs(values[n]))
        up, down = dict(values), dict(values)
        up[n] += h
        down[n] -= h
        fd = (np.real(variant.outputs(batch(up), t, rig)[0]) - np.real(variant.outputs(batch(down), t, rig)[0])) / (2 * h)
        scale = np.abs(fd).max()
        if scale == 0:
            assert np.abs(S[k]).max() == 0, n
            continue
        assert np.abs(S[k] - fd).max() < 1e-5 * scale, (n, np.abs(S[k] - fd).max() / scale)
    assert np.allclose(y0, np.real(variant.outputs(batch(values), t, rig)[0]), rtol=0, atol=1e-12)


def test_model_and_physics_agree(case):
    """The estimator's outputs at the truth against noise-free simulated data (no filter delay):
    within half a resolution (the quantisation) plus 2 %."""
    variant, rig, truth, effects, _ = case
    rig = dataclasses.replace(rig, filter_delay=0.0)
    truth = dataclasses.replace(truth, noise_scale=0.0)
    series = simulated(rig, truth, effects, seconds=30.0)
    values = truth_values(variant, rig, truth, effects).values()
    y = np.real(variant.outputs(batch(values), series.t, rig)[0])
    ratio = np.max(np.abs(y - series.y) / np.asarray(rig.resolution), axis=0)
    assert np.all(ratio <= 0.52), ratio


def test_fit_recovers_the_truth_within_3_sigma(case):
    variant, rig, truth, effects, recover = case
    series = simulated(rig, truth, effects, seed=21)
    tv = true_values(rig, truth, effects)
    ps = variant.default_parameters(rig)
    for n in recover:
        ps = ps.with_status(n, FREE)
    ps = start_parameters(variant, rig, series, params=ps)
    res = fit(series, rig, model=variant.name, params=ps)
    assert res.converged, res.reason
    assert res.model == variant.name
    for n in INERTIA + recover:
        z = (res.params[n].value - tv[n]) / res.sigma[n]
        assert abs(z) < 3.0, (n, z, res.params[n].value, tv[n])
