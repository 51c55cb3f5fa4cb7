"""The fit report (lmfit fit_report style) and the field ergonomics of issue 10.

Fit report: N, free parameters, -log L, AIC, BIC, the full correlation matrix, residual whiteness,
provenance, weak parameters, the reference point and axes; `station fit --report FILE.md`.
Ergonomics: a wrong port lists the ports there are; `station list --json`; a rig file reports all
its errors; a reversed or empty window says so; `station record` says something at once; no exact
pins; `station.drivers` is the drivers/ folder under an unambiguous name.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from station.cli import main
from station.estimation import fit
from station.io.recording import read_recording
from station.io.results import (WEAK_RELATIVE_SIGMA, fit_statistics, fit_to_json, fit_whiteness,
                                weak_parameters)
from station.report import report_lines

REPO = Path(__file__).resolve().parents[1]


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def swing(tmp_path_factory):
    """A 15 s linear-physics Beaver recording and its linear fit: (directory, path, recording, result)."""
    d = tmp_path_factory.mktemp("report")
    path = d / "sw.mcap"
    assert main(["simulate", "--physics", "linear", "--seconds", "15", "-o", str(path)]) == 0
    rec = read_recording(path)
    return d, path, rec, fit(rec.series, rec.rig, model="linear")


# --- statistics ----------------------------------------------------------------------------------

def test_neg_log_likelihood_is_the_gaussian_one(swing):
    """-log L against scipy's normal log-density at the ML variances, and AIC/BIC by their definitions."""
    _, _, _, res = swing
    st = fit_statistics(res)
    v = res.residuals
    nll = 0.0
    for j in range(v.shape[1]):
        x = v[np.isfinite(v[:, j]), j]
        nll -= stats.norm.logpdf(x, scale=math.sqrt(np.mean(x ** 2))).sum()
    assert st.neg_log_likelihood == pytest.approx(nll, rel=1e-12)
    free = [p.name for p in res.params if p.status == "free"]
    assert st.n_free == len(free) == len(res.correlation.names)
    assert st.n_samples == len(res.t) and st.n_observations == np.isfinite(v).sum() and st.n_variances == 6
    k = st.n_free + st.n_variances
    assert st.aic == pytest.approx(2 * k + 2 * nll) and st.bic == pytest.approx(k * math.log(st.n_observations) + 2 * nll)
    # the estimator's cost J (eq. (8): 1/2 sum N_j ln R_j) differs from -log L by its constant only
    const = 0.5 * st.n_observations * (math.log(2 * math.pi) + 1.0)
    assert res.history[-1].cost + const == pytest.approx(st.neg_log_likelihood, rel=1e-6)


def test_json_has_the_full_labelled_correlation_matrix(swing):
    _, _, rec, res = swing
    data = fit_to_json(res, rec.rig)
    corr = data["correlation"]
    m = np.array(corr["matrix"], dtype=float)
    assert corr["names"] == list(res.correlation.names) and m.shape == (len(corr["names"]),) * 2
    assert np.allclose(m, m.T) and np.allclose(np.diag(m), 1.0)
    i, j = corr["names"].index("r"), corr["names"].index("Iy_B")
    assert m[i, j] == pytest.approx(res.correlation["r", "Iy_B"])
    assert data["statistics"]["n_free"] == len(corr["names"])
    assert data["reference"]["axes"].startswith("F_B") and "c.g." in data["reference"]["point"]


def test_weak_parameters_follow_the_stated_rule(swing):
    """Flagged just above sigma = 100 % of |value|, not just below; the corrected sigma counts too."""
    _, _, _, res = swing
    name = "Iyz_B"
    value = res.params[name].value
    for factor, flagged in ((0.99, False), (1.01, True)):
        sigma = dict(res.sigma) | {name: factor * WEAK_RELATIVE_SIGMA * abs(value)}
        corrected = dict(res.sigma_corrected) | {name: 0.0}
        got = weak_parameters(dataclasses.replace(res, sigma=sigma, sigma_corrected=corrected))
        assert (name in got) == flagged, (factor, got)
    corrected = dict(res.sigma_corrected) | {name: 5 * abs(value)}
    got = weak_parameters(dataclasses.replace(res, sigma_corrected=corrected))
    assert got[name] == pytest.approx(5.0)


def test_whiteness_accepts_white_and_refuses_coloured_residuals(swing):
    _, _, _, res = swing
    white = fit_whiteness(res)
    assert set(white) == {"p", "q", "r", "ax", "ay", "az"}
    rng = np.random.default_rng(1)
    v = res.residuals.copy()
    e = rng.standard_normal(len(v))
    ar = np.empty_like(e)
    ar[0] = e[0]
    for i in range(1, len(e)):
        ar[i] = 0.8 * ar[i - 1] + e[i]        # an AR(1) sequence: strongly coloured
    v[:, 1] = 1e-5 * ar
    coloured = fit_whiteness(dataclasses.replace(res, residuals=v))
    assert coloured["q"]["white"] is False and coloured["q"]["p_value"] < 1e-6
    assert coloured["q"]["fraction_outside_band"] > 0.2
    assert coloured["p"] == white["p"]


# --- station fit --report ----------------------------------------------------------------------------

def test_fit_report_file_and_json_provenance(swing, capsys, tmp_path):
    _, path, rec, _ = swing
    report = tmp_path / "fit.md"
    code, out, err = run(capsys, "fit", path, "--model", "linear", "--from", "1", "--to", "14", "--report", report)
    assert code == 0
    text = report.read_text()
    rig_hash = hashlib.sha256(rec.rig.text.encode()).hexdigest()
    for must in ("[[Fit statistics]]", "samples (N)", "free parameters", "-log L", "AIC", "BIC",
                 "[[Provenance]]", str(path), "--from 1.0 --to 14.0", rig_hash, "software",
                 "[[Weak parameters]] (rule: sigma > 100 % of |value|", "[[Residual whiteness]]",
                 "about the c.g., in the body axes F_B", "correlation matrix",
                 "error budget" if "error budget" in out else "note: the rig file states no [uncertainty]"):
        assert must in text, must
    assert out.strip() in text            # the printed table, lines kept, is in the report
    # the file is never replaced: one line, exit 2, the file unchanged
    before = report.read_bytes()
    code, _, err = run(capsys, "fit", path, "--model", "linear", "--report", report)
    assert code == 2 and len(err.strip().splitlines()) == 1 and "exists already" in err
    assert report.read_bytes() == before
    code, out, _ = run(capsys, "fit", path, "--model", "linear", "--json")
    prov = json.loads(out)["provenance"]
    assert prov["file"] == str(path) and prov["rig_sha256"] == rig_hash and prov["window"] == "the whole record"
    assert prov["t_from"] == pytest.approx(rec.series.t[0]) and prov["software_version"]


def test_report_lines_render_every_section(swing):
    _, path, rec, res = swing
    lines = report_lines(fit_to_json(res, rec.rig), res.model)
    text = "\n".join(lines)
    assert "[[Provenance]]" not in text      # none given
    names = res.correlation.names
    rows = [l for l in lines if l.startswith("    ") and l.split()[0] in names and "+1.000" in l]
    assert len(rows) == len(names)          # the full lower triangle, one row per free parameter


# --- field ergonomics --------------------------------------------------------------------------------

def test_a_wrong_port_lists_the_ports_there_are(monkeypatch, capsys, tmp_path):
    from serial.tools import list_ports
    from serial.tools.list_ports_common import ListPortInfo
    fake = []
    for dev, desc in (("/dev/ttyUSB3", "CP2102 USB to UART"), ("/dev/ttyACM0", "n/a")):
        p = ListPortInfo(dev, skip_link_detection=True)
        p.description = desc
        fake.append(p)
    monkeypatch.setattr(list_ports, "comports", lambda *a, **k: fake)
    code, _, err = run(capsys, "record", "--port", "/dev/ttyNOSUCH", "--rig", REPO / "station/presets/beaver.toml",
                       "--rerun", "off", "--out", tmp_path / "x.mcap")
    assert code != 0 and "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert "cannot open /dev/ttyNOSUCH" in last
    assert "ports found: /dev/ttyACM0, /dev/ttyUSB3 (CP2102 USB to UART)" in last


def test_record_says_something_at_once(tmp_path, capsys):
    """The first line comes before the device is opened (not after the ~6 s to the first status)."""
    code, _, err = run(capsys, "record", "--port", "sim://beaver?speed=max&seconds=8", "--seconds", "3",
                       "--out", tmp_path / "a.mcap", "--rerun", "off")
    assert code == 0
    assert err.splitlines()[0].startswith("opening sim://beaver?speed=max&seconds=8 (line protocol) -> ")


def test_list_json(tmp_path, capsys, swing):
    _, path, _, _ = swing
    d = tmp_path / "recs"
    d.mkdir()
    (d / "a.mcap").write_bytes(path.read_bytes())
    (d / "broken.mcap").write_bytes(b"not an mcap")
    code, out, _ = run(capsys, "list", d, "--json")
    assert code == 0
    data = json.loads(out)
    by = {Path(r["file"]).name: r for r in data["recordings"]}
    assert by["a.mcap"]["samples"] == 300 and by["a.mcap"]["complete"] is True and by["a.mcap"]["fits"] is None
    assert by["a.mcap"]["metadata"]["station.recording"]["format_version"] == "2"
    assert "not an MCAP file" in by["broken.mcap"]["error"]


def test_a_rig_file_reports_all_its_errors(tmp_path, capsys):
    rig = tmp_path / "rig.toml"
    rig.write_text("[rig]\npendulum_length = -2.5\nhalf_separation = 1.0\ncolour = 3\n"
                   "[imu]\nposition = [0.1, 0.2]\n")
    code, _, err = run(capsys, "simulate", "--rig", rig, "-o", tmp_path / "x.mcap")
    assert code == 2 and len(err.strip().splitlines()) == 1
    line = err.strip()
    assert line.startswith(f"error: {rig}: 4 errors: ")
    for part in ("unknown key [rig] colour", "missing table [body]", "[rig] pendulum_length must be > 0 m, found -2.5",
                 "[imu] position must be an array of 3 numbers"):
        assert part in line, part


@pytest.mark.parametrize("window,words", [(("20", "5"), "reversed (--to is before --from)"),
                                          (("5", "5"), "empty (--to equals --from)")])
def test_reversed_window_says_so(capsys, swing, window, words):
    _, path, _, _ = swing
    for cmd in ("fit", "diagnose"):
        code, _, err = run(capsys, cmd, path, "--from", window[0], "--to", window[1])
        assert code == 2 and len(err.strip().splitlines()) == 1
        assert words in err and "too short a record" not in err


def test_window_outside_the_record_says_where_the_record_is(capsys, swing):
    _, path, _, _ = swing
    code, _, err = run(capsys, "fit", path, "--from", "40", "--to", "50")
    assert code == 2 and "holds no samples: the recording spans 0.00 - 14.95 s" in err


def test_dependencies_are_ranges_that_admit_the_installed_versions():
    from importlib.metadata import version
    from packaging.requirements import Requirement
    deps = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["dependencies"]
    reqs = {Requirement(d).name: Requirement(d) for d in deps}
    for name in ("pyserial", "rerun-sdk"):
        spec = reqs[name].specifier
        assert not any(s.operator in ("==", "===") for s in spec), spec
        assert spec.contains(version(name)), (name, version(name), spec)
        assert not spec.contains("99.0"), spec   # still a bound above: the API the code is written against
    assert reqs["rerun-sdk"].specifier.contains("0.41.5") and not reqs["rerun-sdk"].specifier.contains("0.42.0")


def test_station_drivers_is_the_drivers_folder():
    import drivers
    import drivers.lineproto
    import station.drivers
    import station.drivers.lineproto as lp
    from station.drivers.serial_port import open_port
    assert lp is drivers.lineproto and station.drivers.sim is drivers.sim
    assert open_port.__module__ == "drivers.serial_port" and drivers.STATION_DRIVERS is True
