"""The README's commands work as written from a fresh clone: this test runs them.

What it runs: every line of the README's fenced ```bash blocks, in order, in one temporary
directory laid out as a fresh clone's top directory (docs/examples/, station/presets/ and an empty
recordings/ copied in; no display, so Rerun saves .rrd files). A `station ...` line is split as the
shell splits it (shlex) and run through `station.cli.main`, the function the `station` console
script calls, in this process (a new Python per command would spend most of the test importing
numpy, scipy and numba again); any other line (`head -c ... > cut.mcap`) runs in bash. The first block's two install lines are skipped: CI runs
them anyway (.ci/run), and they would install into the temporary directory.

To keep the run short (the commands run for real: simulation, fits, diagnosis, recording), and
because a test has no serial device, a few arguments are changed, each stated here:

    --port /dev/ttyUSB0           -> --port "sim://beaver?speed=max" --seconds 20
    sim://...?speed=1             -> speed=max (as fast as read instead of real time)
    station record --seconds N    -> --seconds min(N, 20) [s of samples]
    station simulate              -> --seconds 15 added when the line has none [s]
    station report                -> --passes 1 added (one fit per swing instead of two)

A line whose comment says "exits N" must exit with N (the README says why); every other line must
exit 0. Each command's output is checked for sense (no traceback, and what the command is for:
a converged fit, the JSON object, the report file, the listing of the fits, ...).
"""
from __future__ import annotations

import contextlib
import io
import json
import os
import re
import shlex
import shutil
import subprocess
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"
INSTALL = re.compile(r"^python3 -m venv ")
TIMEOUT = 300  # [s] per command, a hung command fails instead of hanging the suite


def readme_commands(text: str) -> list[str]:
    """The command lines of the README's ```bash blocks, in order (install lines left out)."""
    out = []
    for block in re.findall(r"^```bash\n(.*?)^```", text, flags=re.S | re.M):
        for line in block.splitlines():
            if line.strip() and not line.lstrip().startswith("#") and not INSTALL.match(line):
                out.append(line.strip())
    return out


def expected_exit(line: str) -> int:
    """N when the line's comment says "exits N", else 0."""
    m = re.search(r"#.*\bexits (\d+)", line)
    return int(m.group(1)) if m else 0


def adapted(line: str) -> str:
    """The line as the test runs it (the substitutions of the module docstring)."""
    line = line.replace("--port /dev/ttyUSB0", '--port "sim://beaver?speed=max" --seconds 20')
    line = re.sub(r"(sim://[^\"' ]*[?&])speed=1\b", r"\1speed=max", line)
    if line.startswith("station record"):
        line = re.sub(r"--seconds (\d+(?:\.\d*)?)", lambda m: f"--seconds {min(float(m.group(1)), 20.0):g}", line)
    if line.startswith("station report") and "--passes" not in line:
        code, _, comment = line.partition("#")
        line = code.rstrip() + " --passes 1" + (f"  #{comment}" if comment else "")
    if line.startswith("station simulate") and "--seconds" not in line:
        code, _, comment = line.partition("#")
        line = code.rstrip() + " --seconds 15" + (f"  #{comment}" if comment else "")
    return line


COMMANDS = readme_commands(README.read_text())


def run_station(argv: list[str]) -> tuple[int, str, str]:
    """station.cli.main(argv) with its stdout and stderr captured: (exit code, stdout, stderr)."""
    from station.cli import main
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Every README command run in order in a fresh-clone layout: [(line, exit code, stdout, stderr)]."""
    work = tmp_path_factory.mktemp("clone")
    shutil.copytree(REPO / "docs" / "examples", work / "docs" / "examples")
    shutil.copytree(REPO / "station" / "presets", work / "station" / "presets")
    (work / "recordings").mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    saved = {k: os.environ.pop(k) for k in ("DISPLAY", "WAYLAND_DISPLAY") if k in os.environ}
    here = os.getcwd()
    out = []
    try:
        os.chdir(work)
        for line in COMMANDS:
            start = time.monotonic()
            argv = shlex.split(adapted(line), comments=True)
            if argv[0] == "station" and not set(argv) & {">", "|", "&&", ";"}:
                out.append((line, *run_station(argv[1:])))
            else:
                p = subprocess.run(["bash", "-c", adapted(line)], cwd=work, env=env, capture_output=True,
                                   text=True, timeout=TIMEOUT, stdin=subprocess.DEVNULL)
                out.append((line, p.returncode, p.stdout, p.stderr))
            print(f"{time.monotonic() - start:6.1f} s  {line[:70]}")   # shown with -s: where the time goes
    finally:
        os.chdir(here)
        os.environ.update(saved)
    return work, out


def test_the_readme_has_the_commands_the_issue_names():
    """The extraction sees the examples, so the checks below cannot pass on an empty list."""
    joined = "\n".join(COMMANDS)
    for must in ("station demo", "station import docs/examples/log.csv", "--rig station/presets/beaver.toml",
                 "station record --port \"sim://beaver?speed=1&seed=3\" --seconds", "station recover",
                 "station calibrate", "station list", "--report", "--fits-mcap"):
        assert must in joined, must
    assert not any(INSTALL.match(c) for c in COMMANDS)
    assert "--rig beaver.toml" not in README.read_text()


def test_substitutions():
    assert adapted("station record --port /dev/ttyUSB0 --rig r.toml") == \
        'station record --port "sim://beaver?speed=max" --seconds 20 --rig r.toml'
    assert adapted('station record --port "sim://beaver?speed=1&seed=3" --seconds 50') == \
        'station record --port "sim://beaver?speed=max&seed=3" --seconds 20'
    assert adapted("station simulate -o a.mcap   # x") == "station simulate -o a.mcap --seconds 15  # x"
    assert expected_exit("station fit a.mcap   # the paper's model; exits 4: why") == 4
    assert expected_exit("station fit a.mcap") == 0


# what each kind of command must print (stdout + stderr), beside its exit code
SENSE = [
    (r"^station demo --aircraft", r"B-corrected .*\nIxx +\S+ +\S+ +5368\.00 .*\(determined\)"),
    (r"^station report", r"wrote report\.html \(\d+\.\d MB, 5 swing\(s\)\)"),
    (r"^station inertia", r"^B-corrected +1916\.0 .*\nconditioning B: every component determined"),
    (r"^station plan", r"Ixx +\S+ kg m\^2  poorly determined.*suggested: .*yaw 90"),
    (r"^station demo", r"converged after \d+ iterations.*fits stored in recordings/"),
    (r"^station simulate", r"wrote \S+\.mcap: \d+ samples"),
    (r"^station diagnose", r"final model: linear"),
    (r"^station fit .*--json", None),   # checked as JSON below
    (r"^station fit .*--model linear", r"the model does not explain the data: the p residual"),
    (r"^station fit", r"converged after \d+ iterations"),
    (r"^station import", r"wrote recordings/log\.mcap: 600 samples, .*channels p q r ax ay az"),
    (r"^station record", r"\d+ samples \(seconds\), bad 0, lost 0, .*1 fitted"),
    (r"^station replay", r"swing 0: .*converged"),
    (r"^station list", r"demo-.*\.mcap .*complete.*\n    swing 0: .*converged"),
    (r"^head -c", r"^$"),
    (r"^station recover", r"recovered \d+ samples from cut\.mcap into cut\.recovered\.mcap"),
    (r"^station calibrate", r"pendulum_length: stated 2\.5 m, calibrated .*wrote calibrated-rig\.toml"),
]


@pytest.mark.parametrize("k", range(len(COMMANDS)), ids=[c.split("#")[0].strip()[:60] for c in COMMANDS])
def test_readme_command(runs, k):
    work, out = runs
    line, code, stdout, stderr = out[k]
    both = stdout + stderr
    command = line.split("#")[0]
    assert code == expected_exit(line), f"{line}\nexit {code}\n{stderr[-2000:]}"
    assert "Traceback" not in both, both[-2000:]
    for pattern, sense in SENSE:
        if re.search(pattern, line):
            if sense is not None:
                assert re.search(sense, both, flags=re.S | re.M), (line, both[-2000:])
            break
    else:
        pytest.fail(f"no sense check for {line!r}: add one to SENSE")
    if "--json" in command:
        data = json.loads(stdout)
        assert data["converged"] and data["parameters"]["Iy_B"]["unit"] == "kg m^2"
        assert data["provenance"]["window"].startswith("--from 2")
    if "--report" in command:
        report = (work / re.search(r"--report (\S+)", line).group(1)).read_text()
        assert "[[Fit statistics]]" in report and "about the c.g., in the body axes F_B" in report
    if "--fits-mcap" in command:
        assert (work / re.search(r"--fits-mcap (\S+)", line).group(1)).stat().st_size > 0
    if line.startswith("station list"):
        demo = re.search(r"^demo-\S+\.mcap .*\n(.*)$", stdout, flags=re.M)
        assert demo and demo.group(1).startswith("    swing 0:"), ("the demo's recording lists no fits", stdout)
