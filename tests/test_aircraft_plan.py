"""`station plan`: the information matrix predicts that +-5 deg pitch leaves Ix poorly determined
(the paper's conclusion) and that yaw attitudes determine it."""
from __future__ import annotations

import json

import pytest

from station.cli import main

ROUGH = """
[aircraft]
mass = 1916.0
cg = [0.53, 0.0, -0.78]
inertia = [5400, 6900, 11000, 0, 100, 0]
imu = [1.5, 0.25, -0.5]
e = 0.025
"""


def test_plan_reproduces_the_paper(tmp_path, capsys):
    rough = tmp_path / "rough.toml"
    rough.write_text(ROUGH)
    rig = "station/presets/beaver.toml"
    assert main(["plan", "--rig", rig, "--aircraft", str(rough), "--attitudes", "pitch:-5,0,5",
                 "--seconds", "12", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    prop, sugg = out["proposed"], out["suggested"]
    assert prop["conditioning"]["Ixx"] == "poorly determined"
    assert all(prop["conditioning"][k] == "determined" for k in ("Iyy", "Izz", "Iyz", "x", "z"))
    assert sugg is not None and {(a["pitch"], a["yaw"]) for a in sugg["attitudes"]} >= {(0.0, 45.0), (0.0, 90.0)}
    assert set(sugg["conditioning"].values()) == {"determined"}
    # the yaw swings make Ix as well determined as Iy and Iz; +-5 deg pitch leaves it ~1/sin^2(5 deg) worse
    assert prop["sigma"]["Ixx"]["value"] > 100 * sugg["sigma"]["Ixx"]["value"]
    assert sugg["sigma"]["Ixx"]["value"] < 3 * sugg["sigma"]["Iyy"]["value"]


@pytest.mark.parametrize("spec", ["pitch:a", "roll:5", "5@", "pitch:1000"])
def test_plan_bad_attitudes(tmp_path, capsys, spec):
    rough = tmp_path / "rough.toml"
    rough.write_text(ROUGH)
    code = main(["plan", "--rig", "station/presets/beaver.toml", "--aircraft", str(rough), "--attitudes", spec])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and f"--attitudes {spec}" in err[0]


def test_plan_bad_rough_file(tmp_path, capsys):
    rough = tmp_path / "rough.toml"
    rough.write_text(ROUGH.replace("mass = 1916.0", "mass = -3"))
    code = main(["plan", "--rig", "station/presets/beaver.toml", "--aircraft", str(rough), "--attitudes", "pitch:0"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "[aircraft] mass must be > 0 kg, found -3" in err[0]
