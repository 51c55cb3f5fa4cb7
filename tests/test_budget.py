"""The error budget (station.estimation.budget): the uncertainty of the inputs measured by hand.

Evidence, not arithmetic: the consider contributions are checked against brute force (refits with
the input moved by +-1 sigma), and sigma_total against the truth on swings simulated with the exact
physics (never the model the estimator fits) in rigs whose files state R_o, d and y_M with errors
drawn from their stated sigmas.
"""
from __future__ import annotations

import dataclasses
import functools
import json

import numpy as np
import pytest
from scipy import stats

from station.cli.main import main
from station.errors import RigFileError
from station.estimation import default_model, fit
from station.estimation.budget import consider, perturbed
from station.io.presets import load_preset, preset_truth
from station.io.rigfile import check_plausible, dump_rig, parse_rig
from station.simulation.exact import simulate_exact

INERTIA = ("r", "Iy_B", "Iz_B")
STATED = {"pendulum_length": 0.002, "half_separation": 0.0005, "imu.position.y": 0.002}
"""The acceptance's stated sigmas: R_o 2 mm, d 0.5 mm, y_M 2 mm [m]."""


@functools.lru_cache(maxsize=None)
def exact_swing(seed: int):
    """(true rig, series): the Beaver preset simulated with the exact physics, its 15 kg arms swinging."""
    rig = load_preset("beaver")
    assert rig.arm_mass == 15.0
    return rig, simulate_exact(rig, preset_truth("beaver"), {"arm-dynamics": None}, seed=seed)


def stated_rig(rig, rng):
    """The rig as a tape measure states it: R_o, d, y_M off by errors drawn from STATED, the stated
    sigmas in its [uncertainty] table."""
    x, y, z = rig.imu_position
    return dataclasses.replace(
        rig, pendulum_length=rig.pendulum_length + STATED["pendulum_length"] * rng.standard_normal(),
        half_separation=rig.half_separation + STATED["half_separation"] * rng.standard_normal(),
        imu_position=(x, y + STATED["imu.position.y"] * rng.standard_normal(), z),
        uncertainty=tuple(STATED.items()))


def test_the_uncertainty_table_reads_back_and_is_checked():
    rig = dataclasses.replace(load_preset("beaver"), uncertainty=(
        ("pendulum_length", 0.001), ("mass", 2.0), ("arm_mass", 0.1), ("imu.position.y", 0.002)))
    text = dump_rig(rig)
    assert "[uncertainty]" in text and "imu.position = [0.0, 0.002, 0.0]" in text
    back = parse_rig(text)
    assert back == rig and dict(back.uncertainty)["imu.position.y"] == 0.002
    # one line, naming the key, for every bad entry
    base = dump_rig(load_preset("beaver"))
    for extra, match in [("pendulum_length = -0.001", r"\[uncertainty\] pendulum_length must be >= 0"),
                         ("pendulum_lenght = 0.001", r"unknown key \[uncertainty\] pendulum_lenght"),
                         ("imu.position = [0, 0.002]", r"imu.position must be an array of 3"),
                         ("imu.orientation = [0, 1, 0]", r"unknown key \[uncertainty\] imu.orientation"),
                         ("mass = 1000.0", r"\[uncertainty\] mass must be at most 0.2 times the value")]:
        with pytest.raises(RigFileError, match=match) as info:
            check_plausible(parse_rig(base + "[uncertainty]\n" + extra + "\n", "rig.toml"))
        assert "\n" not in str(info.value)
    no_arms = dataclasses.replace(load_preset("beaver"), arm_mass=None, uncertainty=(("arm_mass", 0.1),))
    with pytest.raises(RigFileError, match="arm_mass is given but"):
        check_plausible(no_arms)


def test_consider_contributions_agree_with_refits_moved_by_one_sigma():
    """Each input's consider contribution to r, e, Iy_B, Iz_B, Iyz_B is (p(c + sigma) - p(c - sigma)) / 2 of
    two refits to 5 % (acceptance), wherever the contribution is at least a tenth of the noise sigma
    (smaller ones are below the refits' own convergence tolerance).
    Measured (seed 3): R_o's share of r and Iy_B agrees to 0.01 %, d's of Iz_B to 0.003 %, m's of
    Iy_B and Iz_B to 0.004 %, the arms' mass's to 0.05 %."""
    rig, series = exact_swing(3)
    unc = {"pendulum_length": 0.002, "half_separation": 0.0005, "mass": 2.0, "imu.position.y": 0.002,
           "arm_mass": 0.1}
    model = default_model(rig)
    res = fit(series, rig, model=model)
    assert res.converged
    b = consider(res, rig, unc, series)
    assert set(b.sources) == set(unc)
    checked = 0
    for src, sig in unc.items():
        moved = {}
        for h in (1, -1):
            r2, s2, v2 = perturbed(rig, series, res.params.values(), src, h * sig)
            fixed = {k: v for k, v in v2.items() if res.params[k].status != "free"}
            got = fit(s2, r2, model=model, params=res.params.with_values(fixed))
            assert got.converged, (src, h)
            moved[h] = got.params.values()
        for n in ("r", "e", "Iy_B", "Iz_B", "Iyz_B"):
            if b.contribution[n][src] < 0.1 * b.sigma_noise[n]:
                continue
            brute = (moved[1][n] - moved[-1][n]) / 2
            assert brute == pytest.approx(b.sensitivity[n][src] * sig, rel=0.05), (src, n)
            checked += 1
    assert checked >= 8      # R_o on r, e, Iy_B, Iyz_B; d on Iz_B; m on Iy_B, Iz_B; y_M on e; ...


def test_a_common_filter_delay_costs_nothing():
    """A delay common to every channel shifts the whole record, which the initial state absorbs: its
    contribution is zero (a delay between gyros and accelerometers is the time-offset hypothesis)."""
    rig, series = exact_swing(3)
    res = fit(series, rig, model=default_model(rig))
    b = consider(res, rig, {"filter_delay": 0.002}, series)
    assert all(b.contribution[n]["filter_delay"] == 0.0 for n in INERTIA)


def test_no_stated_uncertainty_leaves_the_noise_sigma_and_says_so():
    rig, series = exact_swing(3)
    res = fit(series, rig, model=default_model(rig))
    b = consider(res, rig)
    assert b.sources == () and b.sigma_total == b.sigma_noise
    assert {"pendulum_length", "half_separation", "mass"} <= set(b.unstated)


def test_sigma_total_covers_tape_errors_that_the_cramer_rao_bound_misses():
    """Acceptance: 20 exact-physics swings, each fitted in a rig whose file states R_o, d and y_M with
    errors drawn from their stated sigmas (2, 0.5, 2 mm). On sigma_total the errors of r, Iy_B, Iz_B
    have an RMS z inside the 20-sample band and none beyond 4; on the Cramer-Rao sigma alone they miss
    by tens of sigma.

    Band: n RMS^2 ~ chi^2(n) for honest sigmas, n = 20 independent swings: two-sided 99.9 %,
    sqrt(chi2.ppf([0.0005, 0.9995], 20) / 20) = [0.52, 1.54] (as test_estimate's honesty study).
    Measured (seeds 100-119): RMS z_total r 0.96, Iy_B 0.96, Iz_B 0.94, max |z| 2.57; on the
    Cramer-Rao sigma alone RMS z 66 (r), 64 (Iy_B), 9.2 (Iz_B), max 180.
    """
    n = 20
    band = np.sqrt(stats.chi2.ppf([0.0005, 0.9995], n) / n)
    truth = preset_truth("beaver").values
    rng = np.random.default_rng(2026)
    z_total = {k: [] for k in INERTIA}
    z_noise = {k: [] for k in INERTIA}
    for seed in range(100, 100 + n):
        true_rig, series = exact_swing(seed)
        rig = stated_rig(true_rig, rng)
        res = fit(series, rig, model=default_model(rig))
        assert res.converged, (seed, res.reason)
        b = consider(res, rig)
        for k in INERTIA:
            err = res.params[k].value - truth[k]
            z_total[k].append(err / b.sigma_total[k])
            z_noise[k].append(err / b.sigma_noise[k])
    for k in INERTIA:
        zt = np.array(z_total[k])
        rms = float(np.sqrt(np.mean(zt ** 2)))
        assert band[0] <= rms <= band[1], (k, rms, band, zt)
        assert np.abs(zt).max() < 4.0, (k, zt)
    # the Cramer-Rao sigma alone: tens of sigma off for r and Iy_B (R_o trades against them)
    for k in ("r", "Iy_B"):
        assert np.sqrt(np.mean(np.array(z_noise[k]) ** 2)) > 10.0, (k, z_noise[k])


def test_station_fit_shows_the_budget_and_the_json_carries_it(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["simulate", "-o", "sw.mcap"]) == 0
    capsys.readouterr()
    # without an [uncertainty] table: the plain statement, with what 1 mm of R_o would do
    assert main(["fit", "sw.mcap"]) == 0
    out = capsys.readouterr().out
    assert "states no [uncertainty]" in out and "1 mm of error in pendulum_length alone would move r" in out
    rig = dataclasses.replace(load_preset("beaver"), uncertainty=(("pendulum_length", 0.001), ("mass", 2.0)))
    (tmp_path / "unc.toml").write_text(dump_rig(rig))
    assert main(["fit", "sw.mcap", "--rig", "unc.toml"]) == 0
    out = capsys.readouterr().out
    assert "error budget (1 sigma; inputs: R_o = pendulum_length +- 0.001 m, m = mass +- 2 kg)" in out
    lines = out.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("error budget"))
    assert lines[start + 1].split()[:5] == ["parameter", "noise", "R_o", "m", "total"]
    row = next(line for line in lines[start:] if line.startswith("Iy_B "))
    noise, r_o, m, total = map(float, row.split()[1:5])
    assert total == pytest.approx(np.sqrt(noise ** 2 + r_o ** 2 + m ** 2), rel=0.01)
    assert main(["fit", "sw.mcap", "--rig", "unc.toml", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    p = d["parameters"]["Iy_B"]
    assert set(p["budget"]) == {"noise", "pendulum_length", "mass"}
    assert p["sigma_total"] > 10 * p["sigma"]
    assert d["budget"]["sources"]["pendulum_length"] == {"sigma": 0.001, "unit": "m"}
    assert d["parameters"]["y_M"]["sigma_total"] is None        # fixed: no sigma of its own
