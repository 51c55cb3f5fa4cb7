"""`station report REC... -o report.html` (issue 11, acceptance 4): one self-contained HTML page from a
small simulated campaign (the Beaver of tests/test_aircraft_end_to_end.py, a rig part and a test
weight, three short swings: pitch -5 deg twice and yaw 90 deg), checked for

  - self-containment: no http(s) or file reference in any src/href, the figures embedded PNGs that
    decode to real images;
  - content: every section, per swing a signals and a fit/residual figure and the diagnosis, the
    table's numbers exactly those of `station inertia --json` for the same recordings;
  - rendering: headless Chromium loads it without an error from the page and its screenshot is a
    real, non-blank image whose coloured pixels (the page's style sheet is grey: only the plots'
    lines and bars are coloured) show that the figures were drawn;
  - the CLI's errors: an existing output file is never replaced (one line, exit 2).

Chromium: Debian's `chromium` (.ci/run installs it); the rendering test skips, saying so, only when
no chromium binary is found. `python tests/test_html_report.py OUT.html OUT.png` writes the page and
the screenshot of docs/images/html-report.png from a fuller campaign of the same aircraft (three pitch
and three yaw attitudes, 15 s swings, as tests/test_aircraft_end_to_end.py).
"""
from __future__ import annotations

import base64
import io
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from station.aircraft import conversion as cv
from station.aircraft import scenario as sc
from station.cli import main
from station.io.campaign import simulate_hung
from station.io.htmlreport import SECTIONS, TABLE_ORDER, fmt_quantity
from station.io.presets import load_preset, preset_truth
from station.io.recording import RecordingWriter

AIRCRAFT = sc.Aircraft(1916.0, (0.532, 0.025, -0.781), (5368.0, 6929.0, 11159.0, -20.0, 118.0, 10.0))
PARTS = (cv.MassItem("suspension beam", 120.0, (0.5, 0.0, -1.3), (60.0, 5.0, 60.0, 0.0, 0.0, 0.0)),)
WEIGHT = (cv.MassItem("left wing weight", 50.0, (0.5, -3.0, -0.6)),)
ATTITUDES = [(-5.0, 0.0), (0.0, 90.0), (-5.0, 0.0)]
"""[deg] (pitch, yaw): two swings of one configuration (the reproducibility) and one yawed."""
SECONDS = 10.0
"""[s] each swing: short, to keep the test fast."""
WINDOW = (1280, 4000)
"""[px] Chromium's window for the screenshot (the page's top: table, conditioning, rig, first swing)."""


def make_campaign(d: Path, attitudes=tuple(ATTITUDES), seconds: float = SECONDS, seed: int = 300) -> list[Path]:
    """The recordings of swings at `attitudes` [deg] of `seconds` [s] each (exact physics, the
    preset's arms), each with its rig file's [aircraft] tables."""
    base, beaver = load_preset("beaver"), preset_truth("beaver")
    setup, hungs = sc.campaign(AIRCRAFT, sorted(set(attitudes)), PARTS, WEIGHT, load_condition="B")
    by_att = {(h.pitch_deg, h.yaw_deg): h for h in hungs}
    paths = []
    for i, att in enumerate(attitudes):
        h = by_att[att]
        rig, series = simulate_hung(base, beaver, setup, h, (1.5, 0.25, -0.5), seconds=seconds, seed=seed + i,
                                    position_error=(0.02, -0.02))
        path = d / f"swing{i}.mcap"
        with RecordingWriter(path, rig, {"driver": "simulation", "load_condition": "B",
                                         "pitch_attitude_deg": repr(att[0]), "yaw_attitude_deg": repr(att[1])}) as w:
            w.write_series(series)
        paths.append(path)
    return paths


def chromium() -> str | None:
    """Debian's chromium, or Google's / Playwright's binary on PATH or in CHROMIUM."""
    for name in (os.environ.get("CHROMIUM"), "chromium", "chromium-browser", "google-chrome", "chrome"):
        if name and (found := shutil.which(name)):
            return found
    return None


def render(html_path: Path, png_path: Path, window: tuple[int, int] = WINDOW) -> str:
    """Screenshot the page with headless Chromium; returns its stderr log (console messages included)."""
    import tempfile
    with tempfile.TemporaryDirectory() as profile:     # a fresh profile: nothing of a user's browser
        cmd = [chromium(), "--headless", "--disable-gpu", "--no-sandbox", "--hide-scrollbars",
               "--enable-logging=stderr", "--v=0", f"--user-data-dir={profile}", f"--screenshot={png_path}",
               f"--window-size={window[0]},{window[1]}", html_path.resolve().as_uri()]
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stderr


def page_errors(log: str) -> list[str]:
    """The lines of Chromium's log that report something wrong with the page: a console message
    (JavaScript errors, failed loads: "CONSOLE(...)" / "Uncaught"), a resource that failed or was
    blocked (net::ERR_...)."""
    return [ln for ln in log.splitlines() if re.search(r"CONSOLE|Uncaught|net::ERR_|Not allowed to load", ln)]


def read_png(data: bytes) -> np.ndarray:
    """A PNG as an (H, W, channels) float array in [0, 1]."""
    import matplotlib.image as mpimg
    return mpimg.imread(io.BytesIO(data), format="png")


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """The recordings, `station inertia --json` of them, and the report (fitted once each; 1 pass)."""
    d = tmp_path_factory.mktemp("report")
    paths = make_campaign(d)
    from click.testing import CliRunner      # stdout and stderr apart, without pytest's capsys (module scope)
    from station.cli import cli
    runner = CliRunner()
    got = runner.invoke(cli, ["inertia", *map(str, paths), "--json", "--passes", "1"])
    assert got.exit_code == 0, got.output
    inertia = json.loads(got.stdout)
    out = d / "report.html"
    assert main(["report", *map(str, paths), "-o", str(out), "--passes", "1"]) == 0
    return paths, inertia, out, out.read_text(encoding="utf-8")


def test_self_contained(built):
    _, _, _, page = built
    refs = re.findall(r"""(?:src|href)\s*=\s*["']?([^"'\s>]+)""", page, flags=re.I)
    assert refs, "the page has no images"
    assert all(r.startswith("data:image/png;base64,") or r.startswith("#") for r in refs), refs
    assert not re.search(r"https?://|file:", page.split("<body>", 1)[0] + "".join(refs))
    assert "<script" not in page.lower()
    for r in refs:
        img = read_png(base64.b64decode(r.split(",", 1)[1]))
        assert img.shape[0] > 100 and img.shape[1] > 300 and float(img[..., :3].std()) > 0.05


def test_sections_figures_and_table_of_station_inertia(built):
    paths, inertia, _, page = built
    for h in SECTIONS:
        assert f"<h2>{h}</h2>" in page
    for p in paths:
        assert f"Swing {p.name}</h3>" in page
        assert f'alt="signals of {p.name}"' in page and f'alt="fit and residuals of {p.name}"' in page
    assert page.count("Diagnosis of the residuals") == len(paths)
    assert page.count("Ljung-Box p [-]") == len(paths)
    assert 'alt="singular values of the design"' in page
    assert 'alt="reproducibility B pitch-5_yaw0"' in page        # the two swings at pitch -5 deg
    lc = inertia["load_conditions"]["B"]
    for block in (lc, lc["corrected"]):
        for k in TABLE_ORDER:
            q = block["cg"][k] if k in block["cg"] else block["inertia"][k]
            assert fmt_quantity(q["value"], q["sigma"], q["unit"]) in page, (k, q)
        mass = block["mass"]
        assert fmt_quantity(mass["value"], mass["sigma"], "kg") in page
    for k, status in lc["conditioning"].items():
        assert status in page
    assert "B-corrected" in page and "left wing weight" in page and "suspension beam" in page
    # each swing's stated attitude and the rig's arm length, with units
    assert "-5.00, 0.00 deg" in page and "0.00, 90.00 deg" in page
    assert f"{load_preset('beaver').pendulum_length:.4f} m" in page


def test_fmt_quantity_rounds_to_sigma():
    assert fmt_quantity(11345.4, 980.0, "kg m^2") == "11345 ± 9.8e+02 kg m^2"
    assert fmt_quantity(0.531987, 4.8e-6, "m") == "0.5319870 ± 4.8e-06 m"
    assert fmt_quantity(6912.34, 5.2, "kg m^2") == "6912.3 ± 5.2 kg m^2"
    assert fmt_quantity(None, None, "m") == "not determined"


def test_renders_in_headless_chromium(built, tmp_path):
    if chromium() is None:
        pytest.skip("no chromium binary found (apt-get install chromium; .ci/run installs it in CI)")
    _, _, html_path, _ = built
    png = tmp_path / "report.png"
    log = render(html_path, png)
    assert not page_errors(log), page_errors(log)
    img = read_png(png.read_bytes())
    assert img.shape[:2] == (WINDOW[1], WINDOW[0])
    rgb = img[..., :3]
    non_white = float((rgb.min(axis=2) < 0.9).mean())
    assert float(rgb.std()) > 0.05 and non_white > 0.03, (rgb.std(), non_white)
    saturation = rgb.max(axis=2) - rgb.min(axis=2)
    assert float((saturation > 0.3).mean()) > 0.002     # the plots' coloured lines and bars were drawn


def test_the_render_check_can_fail(tmp_path):
    """A page with a script error: Chromium's log names it and page_errors finds it."""
    if chromium() is None:
        pytest.skip("no chromium binary found (apt-get install chromium; .ci/run installs it in CI)")
    bad = tmp_path / "bad.html"
    bad.write_text("<html><body><p>x</p><script>undefined_function();</script></body></html>")
    errors = page_errors(render(bad, tmp_path / "bad.png", (400, 300)))
    assert any("undefined_function" in e for e in errors), errors


def test_never_replaces_an_existing_file(built, capsys):
    paths, _, html_path, page = built
    assert main(["report", str(paths[0]), "-o", str(html_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "exists already" in err[0]
    assert html_path.read_text(encoding="utf-8") == page


def test_missing_recording_is_one_line(tmp_path, capsys):
    assert main(["report", str(tmp_path / "nope.mcap"), "-o", str(tmp_path / "r.html")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no such recording" in err[0]
    assert not (tmp_path / "r.html").exists()


if __name__ == "__main__":       # the screenshot of docs/images/html-report.png
    import tempfile
    out_html, out_png = Path(sys.argv[1]), Path(sys.argv[2])
    with tempfile.TemporaryDirectory() as tmp:
        recs = make_campaign(Path(tmp), [(-5.0, 0.0), (0.0, 0.0), (5.0, 0.0), (0.0, 45.0), (0.0, 90.0), (0.0, 0.0)],
                             seconds=15.0, seed=100)
        assert main(["report", *map(str, recs), "-o", str(out_html)]) == 0
        print("\n".join(page_errors(render(out_html, out_png, (1280, 3800)))) or "no page errors")
