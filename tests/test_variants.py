"""The model-variant contract, checked for every registered variant: copy a case to add one.

For each variant in station.model.VARIANTS:
  - its parameters are named, with units, statuses and descriptions;
  - `sensitivities` (the derivative beside the model) equals central finite differences of `outputs`;
  - the simulator's integration of its `trajectory` (DOP853) and the estimator's `outputs` (the
    discrete recursion) agree far below the instrument resolution;
  - a swing simulated with known truth is fitted by the unchanged estimator within 3 sigma.

To add a variant: write its module (station/model/<name>.py), register it in station/model/__init__.py,
and add its CASES entry below: the truth values that exercise it (its own parameters away from
their null values).
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from station.constants import INERTIA
from station.estimation import fit
from station.io.presets import load_preset, preset_truth
from station.model import VARIANTS, get_variant
from station.model.contract import batch
from station.params import STATUSES
from station.series import CHANNELS
from station.simulation import simulate, truth_parameters

# variant -> truth values beside the Beaver preset's, and the parameters the case must recover
CASES: dict[str, tuple[dict[str, float], tuple[str, ...]]] = {
    "linear": ({}, INERTIA),
    # viscous damping beside the quadratic law: a yaw and a sway damper
    "viscous-damping": ({"cX": 0.02, "cN": 0.01, "dN": 0.5}, INERTIA + ("cX", "cN")),
}


@pytest.fixture(scope="module", params=sorted(VARIANTS))
def variant(request):
    name = request.param
    assert name in CASES, f"variant {name!r} has no case in tests/test_variants.py: add one"
    return get_variant(name)


def case_truth(variant):
    truth = preset_truth("beaver")
    values, _ = CASES[variant.name]
    return dataclasses.replace(truth, values=dict(truth.values, **values), model=variant.name)


def test_parameters_are_labelled(variant):
    rig = load_preset("beaver")
    ps = variant.default_parameters(rig)
    assert variant.name and variant.description
    assert len(set(ps.names())) == len(ps)
    for p in ps:
        assert p.unit and p.description and p.status in STATUSES, p
        assert p.bounds[0] <= p.value <= p.bounds[1], p
    assert ps.free_names(), "a variant with nothing to estimate"


def test_sensitivities_equal_finite_differences(variant):
    rig = load_preset("beaver")
    ps = truth_parameters(rig, case_truth(variant))
    values = ps.values()
    free = ps.free_names()
    t = np.arange(200) * 0.05
    y0, S = variant.sensitivities(values, free, t, rig)
    assert S.shape == (len(free), t.size, len(CHANNELS))
    for k, n in enumerate(free):
        h = 1e-6 * max(1.0, abs(values[n]))
        up, down = dict(values), dict(values)
        up[n] += h
        down[n] -= h
        yu = np.real(variant.outputs(batch(up), t, rig)[0])
        yd = np.real(variant.outputs(batch(down), t, rig)[0])
        fd = (yu - yd) / (2 * h)
        scale = np.abs(fd).max()
        if scale == 0:
            assert np.abs(S[k]).max() == 0, n
            continue
        assert np.abs(S[k] - fd).max() < 1e-5 * scale, (n, np.abs(S[k] - fd).max() / scale)
    assert np.allclose(y0, np.real(variant.outputs(batch(values), t, rig)[0]), rtol=0, atol=1e-12)


def test_simulator_and_estimator_agree(variant):
    """The trajectory integrated by DOP853 (rtol 1e-11) and the estimator's recursion at h = 0.05 s."""
    rig = dataclasses.replace(load_preset("beaver"), filter_delay=0.0)
    truth = dataclasses.replace(case_truth(variant), noise_scale=0.0)
    series = simulate(rig, truth, seconds=30.0)
    ps = truth_parameters(rig, truth)
    traj = variant.trajectory(ps.values(), rig)
    assert traj.x0.shape == (len(variant.states),)
    y = np.real(variant.outputs(batch(ps.values()), series.t, rig)[0])
    # the simulator quantises to the resolution: agreement to half a resolution plus 1 % of it
    assert np.all(np.abs(y - series.y) <= 0.51 * np.asarray(rig.resolution)), \
        np.max(np.abs(y - series.y) / np.asarray(rig.resolution), axis=0)


def test_fit_recovers_the_truth_within_3_sigma(variant):
    rig = load_preset("beaver")
    truth = case_truth(variant)
    res = fit(simulate(rig, truth, seed=21), rig, model=variant.name)
    assert res.converged, res.reason
    assert res.model == variant.name
    _, names = CASES[variant.name]
    for n in names:
        z = (res.params[n].value - truth.values[n]) / res.sigma[n]
        assert abs(z) < 3.0, (n, z)
