"""Acceptance: a simulated aircraft of known tensor and c.g., hung at three pitch and three yaw
attitudes with rig parts and a test weight, simulated with the exact physics (the Beaver preset's
15 kg arms swinging), fitted with the default model and converted: every component within 3 sigma
of the truth; with only +-5 deg pitch, Ix is poorly determined (the paper's Table 1). Then
`station inertia` on the recordings (saved fits): the JSON contract, the Table 1 layout and the
reproducibility over the two swings of one configuration."""
from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from station.aircraft import combine as cb
from station.aircraft import conversion as cv
from station.aircraft import scenario as sc
from station.aircraft.setup import AddedAir, load_conditions
from station.aircraft.tensors import COMPONENTS
from station.aircraft.workflow import SwingInput, aircraft_inertia
from station.cli import main
from station.io.aircraftfile import dump_aircraft
from station.io.presets import load_preset, preset_truth
from station.io.recording import RecordingWriter, read_recording
from station.io.results import fit_to_json, fits_path, swing_entry, write_fits
from station.io.rigfile import dump_rig, parse_rig
from station.simulation.exact import simulate_exact
from station.simulation.simulate import Truth

# The Beaver of the DHC-2 flight-dynamics model (Ix 5368, Iy 6929, Iz 11159, Ixz 118 kg m^2) with
# the paper's Table 1 c.g. (0.532, 0.025, -0.781) m and a small asymmetry (Ixy, Iyz)
AIRCRAFT = sc.Aircraft(1916.0, (0.532, 0.025, -0.781), (5368.0, 6929.0, 11159.0, -20.0, 118.0, 10.0))
PARTS = (cv.MassItem("suspension beam", 120.0, (0.5, 0.0, -1.3), (60.0, 5.0, 60.0, 0.0, 0.0, 0.0)),
         cv.MassItem("lower links", 14.0, (0.5, 0.0, -1.25)))
WEIGHT = (cv.MassItem("left wing weight", 50.0, (0.5, -3.0, -0.6)),)
ATTITUDES = [(-5.0, 0.0), (0.0, 0.0), (5.0, 0.0), (0.0, 45.0), (0.0, 90.0), (0.0, 0.0)]
"""Three pitch (-5, 0, 5 deg) and three yaw (0, 45, 90 deg) attitudes; a second swing at 0, 0 for the
reproducibility (bench/aircraft_inertia.py swings each attitude several times)."""
SECONDS = 15.0
IMU_IN_A = (1.5, 0.25, -0.5)


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    d = tmp_path_factory.mktemp("aircraft")
    base, beaver = load_preset("beaver"), preset_truth("beaver")
    setup, hungs = sc.campaign(AIRCRAFT, sorted(set(ATTITUDES)), PARTS, WEIGHT, load_condition="B")
    by_att = {(h.pitch_deg, h.yaw_deg): h for h in hungs}
    paths, items = [], []
    for i, att in enumerate(ATTITUDES):
        h = by_att[att]
        rig, imu = sc.rig_for(base, h, IMU_IN_A, position_error=(0.02, -0.02), orientation_error_deg=(0.5, -0.2, 0.3))
        rig = parse_rig(dump_rig(rig) + "\n" + dump_aircraft(setup), "sim-rig.toml")
        values = dict(beaver.values)
        values.update({k: h.swing[k] for k in ("r", "e", "Iy_B", "Iz_B", "Iyz_B", "Ix_B", "Ixy_B", "Ixz_B")})
        values.update(imu)
        series = simulate_exact(rig, Truth(values, seconds=SECONDS, seed=100 + i), {"arm-dynamics": None})
        path = d / f"swing{i}.mcap"
        with RecordingWriter(path, rig, {"driver": "simulation", "load_condition": "B",
                                         "pitch_attitude_deg": repr(att[0]), "yaw_attitude_deg": repr(att[1])}) as w:
            w.write_series(series)
        paths.append(path)
        items.append(SwingInput(name=path.name, load_condition="B", attachment=sc.attachment_name(*att), rig=rig,
                                series=series, nominal_deg=att))
    outcome = aircraft_inertia(items, setup, passes=2)
    return paths, items, setup, outcome


def _z(q: cb.Quantity, truth: float) -> float:
    return (q.value - truth) / q.sigma


def test_every_component_within_3_sigma(campaign):
    _, _, _, outcome = campaign
    lc = outcome.results["B"]
    raw_truth = sc.with_items(AIRCRAFT, WEIGHT)
    for got, truth in ((lc.corrected, AIRCRAFT), (lc.raw, raw_truth)):
        assert got.mass.value == pytest.approx(truth.mass)
        z = {k: _z(got.cg[k], v) for k, v in zip("xyz", truth.cg)}
        z.update({k: _z(got.inertia[k], v) for k, v in zip(COMPONENTS, truth.inertia)})
        assert all(abs(v) < 3.0 for v in z.values()), z
        assert set(got.conditioning.values()) == {cb.DETERMINED}, got.conditioning
    # the test weight's removal is visible: 50 kg on the left wing moves y by ~ 50 * 3 / 1966 m
    assert lc.raw.cg["y"].value - lc.corrected.cg["y"].value == pytest.approx(-50 * 3.025 / 1966, rel=0.01)


def test_small_pitch_only_leaves_ix_poorly_determined(campaign):
    _, items, setup, outcome = campaign
    pitch = [e for e, it in zip(outcome.estimates, items) if it.nominal_deg[1] == 0.0]
    got = load_conditions(pitch, setup)["B"].corrected
    assert got.conditioning["Ixx"] in (cb.POOR, cb.NONE)
    for k in ("Iyy", "Izz", "Iyz"):
        assert got.conditioning[k] == cb.DETERMINED
    assert got.inertia["Ixx"].sigma > 50 * outcome.results["B"].corrected.inertia["Ixx"].sigma


def test_station_inertia_json_and_table(campaign, capsys, tmp_path):
    paths, items, _, outcome = campaign
    for path, fit, it in zip(paths, outcome.fits, items):
        entry = swing_entry(0, float(it.series.t[0]), float(it.series.t[-1]), "decayed", len(it.series),
                            status="fitted", fit=fit_to_json(fit, it.rig))
        write_fits(fits_path(path), [entry])
    assert main(["inertia", *map(str, paths), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    lc = out["load_conditions"]["B"]
    assert set(lc) == {"mass", "cg", "inertia", "corrected", "conditioning"}
    assert set(lc["corrected"]) == {"mass", "cg", "inertia"}
    assert set(lc["cg"]) == {"x", "y", "z"} and set(lc["inertia"]) == set(COMPONENTS)
    for block in (lc, lc["corrected"]):
        for q in [block["mass"], *block["cg"].values(), *block["inertia"].values()]:
            assert set(q) == {"value", "sigma", "unit"}
        assert block["cg"]["x"]["unit"] == "m" and block["inertia"]["Ixx"]["unit"] == "kg m^2"
    for k, v in zip(COMPONENTS, AIRCRAFT.inertia):     # saved fits: the same truth within 3 sigma
        q = lc["corrected"]["inertia"][k]
        assert abs(q["value"] - v) < 3 * q["sigma"], (k, q, v)
    assert set(lc["conditioning"].values()) == {"determined"}
    rep = out["reproducibility"]["B"][sc.attachment_name(0.0, 0.0)]
    assert len(rep["Iy_B"]["swings"]) == 2 and rep["Iy_B"]["scatter"] > 0
    assert all(s["sigma"] > 0 for s in rep["Iy_B"]["swings"])

    assert main(["inertia", *map(str, paths)]) == 0
    text = capsys.readouterr().out
    assert "B-corrected" in text and "Ix kg m^2" in text and "Ixz kg m^2" in text
    assert "scatter (std over swings)" in text and "mean Cramer-Rao sigma" in text
    assert "every component determined" in text

    # the added air: removed only when asked, as its own rows; the rest unchanged
    _, _, setup, _ = campaign
    rig = tmp_path / "with-air.toml"
    air = AddedAir((100.0, 50.0, 120.0, 0.0, 0.0, 0.0), (30.0, 15.0, 40.0, 0.0, 0.0, 0.0), "handbook")
    rig.write_text(dump_rig(load_preset("beaver")) + "\n" + dump_aircraft(replace(setup, added_air=air)))
    assert main(["inertia", *map(str, paths), "--rig", str(rig), "--json"]) == 0
    cap = capsys.readouterr()
    with_air = json.loads(cap.out)
    assert with_air["added_air_removed"] is None
    assert any("not removed" in n for n in with_air["notes"])
    assert main(["inertia", *map(str, paths), "--rig", str(rig), "--json", "--remove-added-air"]) == 0
    removed = json.loads(capsys.readouterr().out)
    q0 = removed["load_conditions"]["B"]["corrected"]["inertia"]["Iyy"]
    q1 = removed["added_air_removed"]["B"]["inertia"]["Iyy"]
    assert q1["value"] == pytest.approx(q0["value"] - 50.0)
    assert q1["sigma"] == pytest.approx(np.hypot(q0["sigma"], 15.0))
    assert q0["value"] == pytest.approx(lc["corrected"]["inertia"]["Iyy"]["value"])


def test_station_inertia_refuses_a_rig_without_aircraft(tmp_path, capsys):
    rig = load_preset("beaver")
    series = simulate_exact(rig, preset_truth("beaver"), {"arm-dynamics": None}, seconds=6.0)
    path = tmp_path / "bare.mcap"
    with RecordingWriter(path, rig, {"driver": "simulation"}) as w:
        w.write_series(series)
    assert main(["inertia", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no [aircraft] tables" in err[0]
    assert read_recording(path).rig.text is not None
