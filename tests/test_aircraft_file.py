"""The rig file's [aircraft] tables (station.io.aircraftfile), `station import`'s attitude options
and `station fit --joint`."""
from __future__ import annotations

import json

import pytest

from station.aircraft.conversion import MassItem
from station.aircraft.setup import AddedAir, AircraftSetup, Attachment
from station.cli import main
from station.errors import RigFileError, StationError
from station.io.aircraftfile import aircraft_of, dump_aircraft, parse_aircraft
from station.io.presets import load_preset, preset_truth
from station.io.recording import RecordingWriter, read_recording
from station.io.rigfile import dump_rig, parse_rig
from station.simulation.exact import simulate_exact

RIG = dump_rig(load_preset("beaver"))
AIRCRAFT = """
[aircraft]
name = "DHC-2 Beaver"

[[aircraft.part]]
name = "suspension frame"
mass = 80.0
cg = [0.5, 0.0, -1.4]
inertia = [60.0, 5.0, 60.0, 0.0, 0.0, 0.0]

[[aircraft.attachment]]
name = "aft"
pitch_attitude = 5.0
origin = [0.6, 0.0, -1.2]

[[aircraft.attachment.part]]
name = "beam"
mass = 40.0
cg = [0.6, 0.0, -1.3]

[[aircraft.attachment]]
name = "yaw90"
yaw_attitude = 90.0
origin = [0.5, 0.0, -1.2]

[[aircraft.test_weight]]
load_condition = "B"
name = "left wing weight"
mass = 50.0
cg = [0.5, -3.0, -0.6]

[aircraft.added_air]
inertia = [100.0, 50.0, 120.0, 0.0, 0.0, 0.0]
sigma = [30.0, 15.0, 40.0, 0.0, 0.0, 0.0]
source = "handbook"
"""


def test_parse_and_round_trip():
    setup = aircraft_of(RIG + AIRCRAFT, "rig.toml")
    assert setup.name == "DHC-2 Beaver"
    assert setup.parts == (MassItem("suspension frame", 80.0, (0.5, 0.0, -1.4), (60.0, 5.0, 60.0, 0.0, 0.0, 0.0)),)
    aft, yaw = setup.attachments
    assert aft == Attachment("aft", (0.6, 0.0, -1.2), 5.0, None, (MassItem("beam", 40.0, (0.6, 0.0, -1.3)),))
    assert yaw.yaw_deg == 90.0 and yaw.pitch_deg is None
    assert setup.test_weights == {"B": (MassItem("left wing weight", 50.0, (0.5, -3.0, -0.6)),)}
    assert setup.added_air == AddedAir((100.0, 50.0, 120.0, 0.0, 0.0, 0.0), (30.0, 15.0, 40.0, 0.0, 0.0, 0.0),
                                       "handbook")
    assert aircraft_of(RIG + "\n" + dump_aircraft(setup)) == setup
    # the rig file with [aircraft] is accepted and its values unchanged; without, no setup
    assert parse_rig(RIG + AIRCRAFT) == parse_rig(RIG)
    assert aircraft_of(RIG) is None


def test_attachment_chosen_by_the_stated_attitude():
    setup = aircraft_of(RIG + AIRCRAFT)
    assert setup.attachment(5.0, None).name == "aft"
    assert setup.attachment(5.2, 0.0).name == "aft"
    assert setup.attachment(None, 90.0).name == "yaw90"
    with pytest.raises(StationError, match="no \\[\\[aircraft.attachment\\]\\] for pitch 0 deg, yaw 45 deg"):
        setup.attachment(0.0, 45.0, "s.mcap")
    with pytest.raises(StationError, match="states no pitch or yaw attitude"):
        setup.attachment(None, None, "s.mcap")
    hanging = setup.hanging(setup.attachments[0], "B", True)
    assert [k.name for k in hanging.removed] == ["suspension frame", "beam", "left wing weight"]
    assert [k.name for k in setup.hanging(setup.attachments[0], "B", False).removed] == ["suspension frame", "beam"]


@pytest.mark.parametrize("edit, words", [
    (("mass = 80.0", "mass = -1.0"), "rig.toml: [[aircraft.part]] #1 mass must be > 0 kg, found -1.0"),
    (("mass = 80.0", 'mass = "heavy"'), "[[aircraft.part]] #1 mass must be a number (its mass [kg]), found 'heavy'"),
    (("cg = [0.5, 0.0, -1.4]", "cg = [0.5, 0.0]"), "[[aircraft.part]] #1 cg must be an array of 3 numbers (x, y, z) [m]"),
    (("origin = [0.6, 0.0, -1.2]", "origin = [0.6, nan, -1.2]"),
     "[[aircraft.attachment]] #1 origin[1] (y) must be a finite number [m], found nan"),
    (('name = "aft"', 'name = "aft"\nbeam_pos = 3'), "unknown key [[aircraft.attachment]] #1 beam_pos"),
    (('name = "yaw90"\nyaw_attitude = 90.0', 'name = "aft"\nyaw_attitude = 90.0'),
     "[[aircraft.attachment]] name 'aft' is given 2 times"),
    (("yaw_attitude = 90.0", "pitch_attitude = 5.0"), "state the same attitude (pitch 5, yaw 0 deg)"),
    (("inertia = [60.0, 5.0, 60.0, 0.0, 0.0, 0.0]", "inertia = [60.0, 5.0, 70.0, 0.0, 0.0, 0.0]"),
     "[[aircraft.part]] #1 inertia must satisfy the triangle inequality"),
    (('load_condition = "B"', "load_condition = 2"), "[[aircraft.test_weight]] #1 load_condition must be a non-empty string"),
    (('source = "handbook"', "colour = 1"), "unknown key [aircraft.added_air] colour"),
    (('[aircraft]\nname = "DHC-2 Beaver"', '[aircraft]\nname = "DHC-2 Beaver"\nspan = 14.6'), "unknown key [aircraft] span"),
])
def test_bad_aircraft_tables_are_one_line(edit, words):
    text = RIG + AIRCRAFT.replace(*edit)
    assert text != RIG + AIRCRAFT
    with pytest.raises(RigFileError) as info:
        parse_rig(text, "rig.toml")         # the rig file reader checks the tables too
    msg = str(info.value)
    assert words in msg and "\n" not in msg


def test_bad_aircraft_table_on_the_command_line(tmp_path, capsys):
    rig = tmp_path / "rig.toml"
    rig.write_text(RIG + AIRCRAFT.replace("mass = 50.0", "mass = 0"))
    code = main(["inertia", str(tmp_path / "x.mcap"), "--rig", str(rig)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1
    assert "[[aircraft.test_weight]] #1 mass must be > 0 kg, found 0" in err[0]


def test_parse_aircraft_without_table():
    assert parse_aircraft({"rig": {}}) is None
    assert AircraftSetup().attachments == ()


def test_import_takes_the_attitude(tmp_path, capsys):
    rig_path = tmp_path / "rig.toml"
    rig_path.write_text(RIG)
    series = simulate_exact(load_preset("beaver"), preset_truth("beaver"), seconds=4.0)
    csv = tmp_path / "log.csv"
    rows = ["t,p,q,r,ax,ay,az"] + [",".join(f"{v:.9g}" for v in (t + 0.05, *y)) for t, y in zip(series.t, series.y)]
    csv.write_text("\n".join(rows) + "\n")
    out = tmp_path / "log.mcap"
    assert main(["import", str(csv), "--rig", str(rig_path), "-o", str(out), "--load-condition", "C",
                 "--pitch-attitude", "-5", "--yaw-attitude", "45"]) == 0
    meta = read_recording(out).metadata["station.recording"]
    assert meta["load_condition"] == "C"
    assert float(meta["pitch_attitude_deg"]) == -5.0 and float(meta["yaw_attitude_deg"]) == 45.0
    capsys.readouterr()


def test_fit_joint(tmp_path, capsys):
    rig = load_preset("beaver")
    truth = preset_truth("beaver")
    paths = []
    for seed in (1, 2):
        p = tmp_path / f"s{seed}.mcap"
        s = simulate_exact(rig, truth, {"arm-dynamics": None}, seed=seed, seconds=12.0)
        with RecordingWriter(p, rig, {"driver": "simulation"}) as w:
            w.write_series(s)
        paths.append(str(p))
    assert main(["fit", *paths, "--joint", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    a, b = (f["parameters"] for f in out["fits"])
    for name in ("r", "e", "Iy_B", "Iz_B", "Iyz_B"):       # shared
        assert a[name]["value"] == b[name]["value"]
        assert abs(a[name]["value"] - truth.values[name]) < 3 * a[name]["sigma"]
    assert a["psi_0"]["value"] != b["psi_0"]["value"]        # each its own initial state
    assert a["bias_p"]["value"] != b["bias_p"]["value"]      # and biases
    assert main(["fit", *paths]) == 2
    assert "needs --joint" in capsys.readouterr().err
    assert main(["fit", *paths, "--joint", "--from", "1"]) == 2
    assert "--from: not available with --joint" in capsys.readouterr().err
