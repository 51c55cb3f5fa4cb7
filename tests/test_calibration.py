"""The rig calibrates itself (station.estimation.calibration, `station calibrate`).

The weighted swings are simulated with the exact physics from a body whose c.g., full inertia tensor
and hanging attitude are computed independently of the estimator's tie (tests/_massprops.py).
"""
from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest

from _massprops import with_weight
from station.cli.main import main
from station.errors import StationError
from station.estimation.calibration import Weight, TiedSwingTerm, calibrate, parse_weight, tilt, \
    weighted_values
from station.estimation.problem import Problem
from station.io.presets import load_preset, preset_truth
from station.io.recording import RecordingWriter
from station.io.rigfile import load_rig
from station.model import get_variant
from station.simulation.exact import simulate_exact

BEST = Weight(42.0, (0.0, -1.4, 1.9))
"""2 % of the Beaver's mass on the left main-gear leg (1.5 m below the c.g., at its station), the best
reachable place that bench/calibration.py finds (docs/error-budget.md)."""


@functools.lru_cache(maxsize=None)
def swing_pair(weight: Weight, seed: int = 0):
    """(true rig, truth, bare series, weighted series) of the Beaver, exact physics, 15 kg arms."""
    rig = load_preset("beaver")
    truth = preset_truth("beaver")
    vw, rig_w, _ = with_weight(dict(truth.values), rig, weight.mass, weight.position)
    bare = simulate_exact(rig, truth, {"arm-dynamics": None}, seed=2 * seed + 1)
    weighted = simulate_exact(rig_w, dataclasses.replace(truth, values=vw), {"arm-dynamics": None},
                              seed=2 * seed + 2)
    return rig, truth, bare, weighted


@pytest.mark.parametrize("position", [(0.0, -4.5, -0.6), (0.0, 0.0, 1.6), (-6.5, 0.0, 1.4), (2.6, 0.3, 0.5)])
def test_the_tie_agrees_with_the_full_inertia_tensor(position):
    """r, e, Iy_B always; Iz_B and Iyz_B for a level weight (x_w = 0); the pitch angle too."""
    rig = load_preset("beaver")
    truth = dict(preset_truth("beaver").values)
    w = Weight(42.0, position)
    independent, _, alpha = with_weight(truth, rig, w.mass, w.position)
    tied = weighted_values(truth, rig.mass, w)
    assert set(tied) == ({"r", "e", "Iy_B", "Iz_B", "Iyz_B"} if w.level else {"r", "e", "Iy_B"})
    for name, value in tied.items():
        assert value == pytest.approx(independent[name], rel=1e-12, abs=1e-12), name
    assert tilt(truth, rig.mass, w) == pytest.approx(alpha, abs=1e-12)


def test_tied_sensitivities_are_the_chain_rule_of_the_tie():
    """The weighted swing's sensitivities to the bare swing's r, e, Iy_B, Iz_B, Iyz_B (through the
    tie) against central differences of its outputs."""
    rig, truth, _, weighted = swing_pair(BEST)
    rig_w = dataclasses.replace(rig, mass=rig.mass + BEST.mass)
    mdl = get_variant("linear+nonlinear-kinematics")
    local = mdl.default_parameters(rig_w).with_values(
        {k: v for k, v in truth.values.items() if k in mdl.default_parameters(rig_w)})
    names = ("r", "e", "Iy_B", "Iz_B", "Iyz_B")
    term = TiedSwingTerm(Problem(mdl, weighted, rig_w), local, {n: n for n in local.names()},
                         tie=lambda g: weighted_values(g, rig.mass, BEST), inputs=names, tied=names)
    g = local.values()
    free = list(names) + ["psi_0"]
    y0, S = term.evaluate(g, free)
    for k, n in enumerate(free):
        h = 1e-6 * max(abs(g[n]), 1e-3)
        up, dn = dict(g), dict(g)
        up[n] += h
        dn[n] -= h
        fd = (term.evaluate(up, [], sens=False)[0] - term.evaluate(dn, [], sens=False)[0]) / (2 * h)
        scale = np.abs(fd).max()
        assert np.abs(S[k] - fd).max() <= 1e-5 * scale, n


def test_a_test_weight_calibrates_the_pendulum_length():
    """Acceptance: a weight of 2 % of the aircraft's mass at the best reachable place; the rig file
    states R_o 2 mm long (the error budget's tape error). R_o is recovered within 2 sigma, and its
    sigma is small enough that r and Iy_B are then within 0.1 % of the truth.
    Measured (seeds 0-3): R_o within 0.0-1.9 sigma of the truth, sigma 0.052-0.053 mm; r within
    0.036 %, Iy_B within 0.030 % of the truth (bench/calibration.py)."""
    rig, truth, bare, weighted = swing_pair(BEST)
    stated = dataclasses.replace(rig, pendulum_length=rig.pendulum_length + 0.002)
    cal = calibrate(bare, weighted, stated, BEST, weighted_rig=stated)
    assert cal.converged, cal.reason
    sigma = max(cal.sigma_R_o, cal.sigma_R_o_corrected)
    assert abs(cal.R_o - rig.pendulum_length) < 2 * sigma, (cal.R_o, sigma)
    assert sigma < 2e-4
    for name in ("r", "Iy_B"):
        assert cal.bare.params[name].value == pytest.approx(truth.values[name], rel=1e-3), name
    # the rig file it writes carries the calibrated length and its sigma, everything else kept
    assert cal.rig.pendulum_length == cal.R_o
    assert dict(cal.rig.uncertainty)["pendulum_length"] == sigma
    assert dataclasses.replace(cal.rig, pendulum_length=stated.pendulum_length, uncertainty=()) == stated


def test_parse_weight_is_one_line_on_bad_input():
    assert parse_weight("42@0,-4.5,0.1") == Weight(42.0, (0.0, -4.5, 0.1))
    for bad in ("42", "42@0,1", "x@0,0,0", "-1@0,0,0", "42@0,0,nan"):
        with pytest.raises(StationError) as info:
            parse_weight(bad)
        assert "\n" not in str(info.value)


def test_station_calibrate_writes_a_new_rig_file(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rig, truth, bare, weighted = swing_pair(BEST)
    stated = dataclasses.replace(rig, pendulum_length=rig.pendulum_length + 0.002, text=None)
    for name, series, r in (("bare.mcap", bare, stated),
                            ("weighted.mcap", weighted, dataclasses.replace(stated, mass=stated.mass + BEST.mass))):
        with RecordingWriter(tmp_path / name, r, {"driver": "test"}) as w:
            w.write_series(series)
    args = ["calibrate", "bare.mcap", "weighted.mcap", "--weight", "42@0,-1.4,1.9", "-o", "cal.toml"]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "pendulum_length: stated 2.502 m, calibrated 2.5" in out and "wrote cal.toml" in out
    cal = load_rig(tmp_path / "cal.toml")
    assert abs(cal.pendulum_length - 2.5) < 2e-4
    assert 0 < dict(cal.uncertainty)["pendulum_length"] < 2e-4
    # never replaced; a bad weight is one line
    assert main(args) == 2
    assert "exists already" in capsys.readouterr().err
    assert main(["calibrate", "bare.mcap", "weighted.mcap", "--weight", "42kg", "-o", "x.toml"]) == 2
    err = capsys.readouterr().err
    assert "expected MASS@X,Y,Z" in err and "Traceback" not in err
