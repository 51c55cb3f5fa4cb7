"""The command line: every bad input gives one clear line, a non-zero exit and no traceback."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from station.cli import main

RIG = """version = 1
[rig]
pendulum_length = 2.5
half_separation = 1.0
[body]
mass = 2116.0
[imu]
position = [0.95, 0.25, 0.30]
"""


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def one_line_error(code, err, *words):
    assert code != 0
    assert "Traceback" not in err
    lines = [l for l in err.strip().splitlines() if l.startswith("error:")]
    assert len(lines) == 1, err
    for w in words:
        assert w in lines[0], (w, lines[0])


@pytest.fixture
def rig_file(tmp_path):
    p = tmp_path / "rig.toml"
    p.write_text(RIG)
    return p


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    out = tmp_path_factory.mktemp("rec") / "beaver.mcap"
    assert main(["simulate", "--seed", "2", "-o", str(out)]) == 0
    return out


def write_csv(tmp_path, text, name="log.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def good_rows(n=100, dt=0.05, rate=0.01):
    import math
    return "".join(f"{k * dt:.3f},{rate * math.sin(k * 0.1):.6f},0.0,0.0,0.0,0.0,-9.81\n" for k in range(n))


@pytest.mark.parametrize("case,text,words", [
    ("empty", "", ["empty"]),
    ("header only", "t,p,q,r,ax,ay,az\n", ["no data"]),
    ("nan", "t,p,q,r,ax,ay,az\n" + good_rows(50) + "2.5,nan,0,0,0,0,-9.81\n" + good_rows(5).replace("0.", "9."),
     ["line 52", "nan"]),
    ("backwards", "t,p,q,r,ax,ay,az\n0.0,0,0,0,0,0,-9.81\n0.1,0,0,0,0,0,-9.81\n0.05,0,0,0,0,0,-9.81\n" + good_rows(50),
     ["backwards"]),
    ("too short", "t,p,q,r,ax,ay,az\n" + good_rows(10), ["too short"]),
    ("deg/s as rad/s", "t,p,q,r,ax,ay,az\n" + good_rows(100, rate=57.3), ["deg/s"]),
])
def test_import_bad_csv(tmp_path, capsys, rig_file, case, text, words):
    csv = write_csv(tmp_path, text)
    code, out, err = run(capsys, "import", str(csv), "--rig", str(rig_file), "-o", str(tmp_path / "o.mcap"))
    one_line_error(code, err, *words)
    assert not (tmp_path / "o.mcap").exists()


@pytest.mark.parametrize("edit,words", [
    (lambda t: t.replace("pendulum_length = 2.5\n", ""), ["pendulum_length"]),
    (lambda t: t.replace("pendulum_length", "pendulum_lenght"), ["pendulum_lenght"]),
    (lambda t: t.replace("mass = 2116.0", "mass = -2116.0"), ["mass", "-2116"]),
])
def test_bad_rig_file(tmp_path, capsys, recording, edit, words):
    rig = tmp_path / "bad.toml"
    rig.write_text(edit(RIG))
    code, out, err = run(capsys, "fit", str(recording), "--rig", str(rig))
    one_line_error(code, err, "bad.toml", *words)


def test_fit_that_does_not_converge(capsys, recording):
    code, out, err = run(capsys, "fit", str(recording), "--max-iterations", "1")
    assert code == 1
    one_line_error(code, err, "did not converge")


def test_fit_missing_file_and_unknown_parameter(capsys, recording, tmp_path):
    code, out, err = run(capsys, "fit", str(tmp_path / "nope.mcap"))
    one_line_error(code, err, "nope.mcap")
    code, out, err = run(capsys, "fit", str(recording), "--free", "Ixx")
    one_line_error(code, err, "Ixx")


def test_fit_json_shape(capsys, recording):
    code, out, err = run(capsys, "fit", str(recording), "--json")
    assert code == 0, err
    obj = json.loads(out)
    # the default model: exact kinematics, and the arms the rig file weighs
    assert obj["converged"] is True and obj["model"] == "linear+nonlinear-kinematics+arm-dynamics"
    assert obj["model_mismatch"] is None
    assert obj["parameters"]["arm_mass"] == {"value": 15.0, "sigma": None, "sigma_corrected": None,
                                             "sigma_total": None, "budget": None, "unit": "kg", "status": "fixed"}
    names = {"r", "e", "Iy_B", "Iz_B", "Iyz_B", "x_M", "y_M", "z_M", "R_l", "bias_p", "bias_q", "bias_r"}
    assert names <= set(obj["parameters"])
    for n in names:
        assert set(obj["parameters"][n]) == {"value", "sigma", "sigma_corrected", "sigma_total", "budget", "unit",
                                             "status"}
    for n in ("psi_M", "theta_M", "phi_M"):
        assert set(obj["parameters"][n]) == {"value", "sigma", "sigma_corrected", "unit", "status"}
    # no [uncertainty] in the rig file: the total is the noise's sigma, and the budget says so
    assert obj["parameters"]["r"]["sigma_total"] == obj["parameters"]["r"]["sigma"]
    assert obj["parameters"]["r"]["budget"] == {"noise": obj["parameters"]["r"]["sigma"]}
    assert obj["budget"]["sources"] == {} and "pendulum_length" in obj["budget"]["unstated"]
    assert obj["parameters"]["Iz_B"]["unit"] == "kg m^2" and obj["parameters"]["psi_M"]["unit"] == "deg"
    assert obj["parameters"]["y_M"]["status"] == "fixed" and obj["parameters"]["y_M"]["sigma"] is None
    assert set(obj["residual_rms"]) == {"p", "q", "r", "ax", "ay", "az"}


def test_fit_window_and_table(capsys, recording):
    code, out, err = run(capsys, "fit", str(recording), "--from", "2", "--to", "25")
    assert code == 0, err
    assert "Iz_B" in out and "kg m^2" in out and "residual RMS" in out and "resolution" in out
    assert "fitting" in err and "461 samples" in err


def test_fit_never_modifies_the_recording(capsys, recording):
    before = recording.read_bytes()
    run(capsys, "fit", str(recording))
    assert recording.read_bytes() == before


def test_import_round_trip_and_fit_latest(tmp_path, capsys, monkeypatch, rig_file):
    """station import writes recordings/<name>.mcap; `station fit latest` finds it."""
    from station.io.recording import read_recording
    monkeypatch.chdir(tmp_path)
    from station.io.presets import load_preset
    from station.io.presets import preset_truth
    from station.simulation.exact import simulate_exact
    s = simulate_exact(load_preset("beaver"), preset_truth("beaver"), {"arm-dynamics": None}, seed=4, seconds=20)
    rows = "\n".join(",".join(f"{v:.9g}" for v in (ta, *y)) for ta, y in zip(s.t_acq, s.y))
    csv = write_csv(tmp_path, "Time,p,q,r,ax,ay,az\n" + rows + "\n", "swing.csv")
    # time in ms under another name, q in deg/s
    import numpy as np
    data = np.loadtxt(csv, delimiter=",", skiprows=1)
    data[:, 0] *= 1000.0
    data[:, 2] = np.degrees(data[:, 2])
    np.savetxt(csv, data, delimiter=",", header="Time,p,yGyro,r,ax,ay,az", comments="", fmt="%.12g")
    code, out, err = run(capsys, "import", str(csv), "--rig", str(rig_file),
                         "--map", "t=Time:ms", "--map", "q=yGyro:deg/s")
    assert code == 0, err
    rec = read_recording(tmp_path / "recordings" / "swing.mcap")
    assert np.allclose(rec.series.t, s.t, atol=1e-9)  # the filter delay removed
    assert np.allclose(rec.series.y[:, 1], s.y[:, 1], rtol=1e-9, atol=1e-12)
    code, out, err = run(capsys, "fit", "latest", "--json")
    assert code == 0, err
    assert json.loads(out)["converged"]


def test_console_script_no_traceback(tmp_path):
    """The installed `station` executable: a bad path is one line and exit 2."""
    exe = shutil.which("station") or str(Path(sys.executable).parent / "station")
    p = subprocess.run([exe, "fit", str(tmp_path / "missing.mcap")], capture_output=True, text=True)
    assert p.returncode == 2
    assert "Traceback" not in p.stderr and p.stderr.startswith("error:")


def test_fit_one_swing_of_a_recording_with_a_quiet_start(tmp_path, capsys):
    """8 s at rest, then the swing: `--swing 0` fits the detected swing alone; fitting the whole
    record says that the recording holds swings."""
    import numpy as np
    from station.io.recording import RecordingWriter
    from station.io.presets import load_preset
    from station.series import ImuSeries
    from station.io.presets import preset_truth
    from station.simulation.exact import simulate_exact
    rig, truth = load_preset("beaver"), preset_truth("beaver")
    s = simulate_exact(rig, truth, {"arm-dynamics": None}, seed=9, seconds=40)
    rng = np.random.default_rng(9)
    n0 = 160
    rest = np.tile([2e-4, -1e-4, 5e-5, 0.0, 0.0, -9.80665], (n0, 1))  # at rest: biases and gravity
    rest += rng.normal(0, 1, rest.shape) * np.array(rig.resolution)
    t = np.concatenate([np.arange(n0) * 0.05, 8.0 + s.t])
    y = np.concatenate([rest, s.y])
    out = tmp_path / "pushed.mcap"
    with RecordingWriter(out, rig, {"driver": "test"}) as w:
        w.write_series(ImuSeries(t, y, t + rig.filter_delay))
    code, outp, err = run(capsys, "fit", str(out), "--swing", "0", "--json")
    assert code == 0, err
    obj = json.loads(outp)
    for n in ("r", "Iy_B", "Iz_B"):
        p = obj["parameters"][n]
        assert abs(p["value"] - truth.values[n]) < 3.5 * p["sigma"], n
    code, outp, err = run(capsys, "fit", str(out), "--swing", "3")
    one_line_error(code, err, "no swing 3")
    # without --swing or a window, the swing found is what is fitted, and the note says so
    code, outp, err = run(capsys, "fit", str(out), "--json")
    assert code == 0, err
    assert "fitting the swing found" in err and " s (" in err
    assert json.loads(outp)["parameters"]["r"] == obj["parameters"]["r"]


IMPORTED = ("import sys\n"
            "from station.cli import main\n"
            "code = main(sys.argv[1:])\n"
            "heavy = ['scipy.stats', 'scipy.optimize', 'scipy.signal', 'rerun', 'station.diagnosis.engine']\n"
            "print('imported:', ' '.join(m for m in heavy if m in sys.modules), file=sys.stderr)\n"
            "raise SystemExit(code)\n")


def _imported(*argv: str) -> tuple[int, set[str]]:
    p = subprocess.run([sys.executable, "-c", IMPORTED, *argv], capture_output=True, text=True, timeout=600)
    line = [l for l in p.stderr.splitlines() if l.startswith("imported:")][-1]
    return p.returncode, set(line.split()[1:])


def test_help_and_fit_import_only_what_they_use(recording):
    """`station --help` and `station fit` (its report's whiteness p-values included) import neither
    scipy.stats, scipy.optimize, scipy.signal, the viewer nor the diagnosis engine: each of those
    cost a fitting command ~0.4-0.7 s of its start (`station fit` of a 30 s swing took 3.0-3.5 s,
    its fit ~0.4 s of it). `station diagnose` does import the engine, but not scipy.stats either
    (its chi-square tails come from scipy.special: station.diagnosis.chi2)."""
    code, mods = _imported("--help")
    assert code == 0 and not mods, mods
    code, mods = _imported("fit", str(recording), "--json")
    assert code == 0 and not mods, mods
    code, mods = _imported("diagnose", str(recording), "--json")
    assert code == 0 and "station.diagnosis.engine" in mods and "scipy.stats" not in mods
