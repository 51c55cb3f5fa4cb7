"""Regenerate docs/images/rerun-*.png: the station's Rerun views of a simulated Beaver swing, taken
by the rerun viewer itself (`rerun FILE.rrd --screenshot-to PNG`), headless under Xvfb.

    apt-get install -y xvfb mesa-vulkan-drivers libgl1-mesa-dri      # Debian 12: software Vulkan (llvmpipe)
    Xvfb :99 -screen 0 1600x1000x24 &
    DISPLAY=:99 .venv/bin/python docs/images/make_rerun_screenshots.py

One .rrd per picture (the same data, the blueprint opening another tab), written to a temporary
directory; each PNG is scaled to 1600 px wide. See docs/rerun.md.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from PIL import Image

from station.diagnosis.engine import diagnose
from station.estimation import default_model, fit
from station.io.presets import load_preset, preset_truth
from station.simulation.exact import simulate_exact
from station.viz import open_sink

HERE = Path(__file__).resolve().parent
VIEWER = Path(sys.executable).with_name("rerun")
TABS = {"rerun-fit.png": "fit 0", "rerun-convergence.png": "fit 0: convergence",
        "rerun-parameters.png": "fit 0: parameters",
        "rerun-autocorrelation.png": "fit 0: autocorrelation", "rerun-diagnosis.png": "diagnosis 0",
        "rerun-live.png": "live"}
WINDOW = "1600x1000"
VIEWER_PORT = "9881"   # not rerun's default 9876, which a running viewer may hold


def main() -> None:
    if not os.environ.get("DISPLAY"):
        sys.exit("set DISPLAY (e.g. Xvfb :99 and DISPLAY=:99)")
    rig = load_preset("beaver")
    series = simulate_exact(rig, preset_truth("beaver"), {"arm-dynamics": None}, seed=0, seconds=30.0)
    result = fit(series, rig, model=default_model(rig))
    diagnosis = diagnose(series, rig, None)
    with tempfile.TemporaryDirectory() as tmp:
        for png, tab in TABS.items():
            rrd = Path(tmp) / (Path(png).stem + ".rrd")
            viz = open_sink("save", str(rrd))
            viz.log_samples(series.t, series.y)
            viz.log_fit(result, rig, 0)
            if tab.startswith("diagnosis"):
                viz.log_diagnosis(diagnosis, rig, 0)
            viz.screenshot_blueprint(tab)
            viz.close()
            raw = Path(tmp) / png
            env = dict(os.environ, XDG_RUNTIME_DIR=os.environ.get("XDG_RUNTIME_DIR", tmp))
            if shutil.which("xdotool"):   # the pointer off the plots: no hover tooltip in the picture
                subprocess.run(["xdotool", "mousemove", "5", "995"], env=env, check=False)
            subprocess.run([str(VIEWER), "--port", VIEWER_PORT, str(rrd), "--window-size", WINDOW,
                            "--screenshot-to", str(raw)], check=True, env=env, stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL, timeout=300)
            with Image.open(raw) as im:
                width = 1600
                im.convert("RGB").resize((width, round(im.height * width / im.width)), Image.LANCZOS).save(
                    HERE / png, optimize=True)
            print(f"wrote {HERE / png} ({tab})")


if __name__ == "__main__":
    main()
