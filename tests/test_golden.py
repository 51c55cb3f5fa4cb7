"""Golden outputs: the linear variant's fits and `station fit --json` stay what they were.

tests/golden/fits-e05ef2d.json holds, as float.hex(), the fits made on main before the architecture
change (commit e05ef2d): the 20 seeds of the honesty study, the seed-0 swing gyro-only and the
8 Crazyflie real-data yaw fits. On the machine that made them today's fits are equal bit for bit;
the tests allow 1e-9 relative so that another CPU's or BLAS build's rounding does not fail them,
while any change of the arithmetic (an equation, a step, a start value) does.

tests/golden/fit-beaver-seed0.json is `station fit --model linear --json` of `station simulate
--physics linear` (the preset's default seed): every key and string equal, every number within 1e-9
relative. (The file was written before the architecture change; since then the JSON gained the
keys "identifiability" and "model_mismatch", which the test checks are there and otherwise ignores.)
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from conftest import beaver_swing
from station.cli import main
from station.estimation import fit
from station.series import ImuSeries

GOLDEN = Path(__file__).parent / "golden"
FITS = json.loads((GOLDEN / "fits-e05ef2d.json").read_text())["fits"]
# Bit for bit on the machine that wrote the golden file; on another CPU, OpenBLAS picks other
# kernels whose summation order moves sigma by ~1e-12 relative (seen: 1.3e-12 on an AMD EPYC), so
# the contract is the 1e-9 relative.
REL = 1e-9


def assert_fit_equals(res, ref: dict, where: str, rel: float = REL) -> None:
    assert res.converged == ref["conv"] and res.iterations == ref["iters"], where
    assert res.warnings == ref["warnings"], where
    for field, got in (("values", {p.name: p.value for p in res.params}), ("sigma", res.sigma),
                       ("sigma_c", res.sigma_corrected), ("rms", res.residual_rms)):
        want = {k: float.fromhex(v) for k, v in ref[field].items()}
        assert set(got) == set(want), (where, field)
        for k, w in want.items():
            g = float(got[k])
            if math.isnan(w):
                assert math.isnan(g), (where, field, k)
            else:
                # a value that is zero within its sigma (a held direction, tau_0 ~ 1e-12 m) is
                # compared on the scale of its sigma, not of its own rounding noise
                scale = abs(w)
                sigma = float.fromhex(ref["sigma"].get(k, "nan"))
                if field == "values" and not math.isnan(sigma):
                    scale = max(scale, abs(sigma))
                # a held value with no sigma (tau_0 of a swing without lateral sway: ~1e-12 m of
                # rounding noise) needs an absolute floor, far below any physical resolution
                floor = 1e-9 if field == "values" and math.isnan(sigma) else 1e-300
                assert abs(g - w) <= max(rel * scale, floor), (where, field, k, g.hex(), w.hex())


@pytest.mark.parametrize("seed", range(20))
def test_honesty_seeds_fit_as_before(seed):
    rig, series = beaver_swing(seed)
    assert_fit_equals(fit(series, rig), FITS[f"seed{seed}"], f"seed {seed}")


def test_gyro_only_fits_as_before():
    rig, s = beaver_swing(0)
    y = s.y.copy()
    y[:, 3:] = np.nan
    # without accelerometers e is barely determined (sigma 0.16 m): the information matrix's
    # conditioning amplifies another CPU's rounding to ~3e-9 in its sigma
    assert_fit_equals(fit(ImuSeries(s.t, y, s.t_acq), rig), FITS["gyro"], "gyro-only", rel=1e-7)


@pytest.mark.parametrize("axis,run", [(a, k) for a in ("Izz", "Iyy") for k in (1, 2, 3, 4)])
def test_real_data_fits_as_before(axis, run):
    import test_realdata as tr
    from station.io.importers import import_csv
    from station.io.rigfile import load_rig
    data = tr.DATA
    if not (data / "BaseModel").is_dir():
        pytest.skip(f"real data not found at {data}")
    rig = load_rig(tr.RIGS / f"crazyflie-{axis.lower()}.toml")
    series = import_csv(data / "BaseModel" / f"BaseModel_{axis}_Log-{run}.csv", rig, tr.MAPS)
    assert_fit_equals(tr.yaw_fit(series, rig, axis), FITS[f"real-{axis}-{run}"], f"{axis} run {run}")


ADDED = ("identifiability", "model_mismatch", "budget",
         "statistics", "correlation", "whiteness", "weak_parameters", "reference", "provenance")
"""Keys `fit --json` gained after the golden file was written (additions, not changes); the last six
are the fit report's (station.io.results.report_json, docs/fit-report.md)."""
ADDED_PER_PARAMETER = ("sigma_total", "budget")
"""Keys every parameter of `fit --json` gained (the error budget)."""


def _same(got, want, path="$"):
    if isinstance(want, dict):
        if path == "$":
            assert all(k in got for k in ADDED), path
            got = {k: v for k, v in got.items() if k not in ADDED}
        if path.startswith("$.parameters.") and path.count(".") == 2 and "status" in want \
                and want["status"] != "derived":
            assert all(k in got for k in ADDED_PER_PARAMETER), path
            got = {k: v for k, v in got.items() if k not in ADDED_PER_PARAMETER}
        assert isinstance(got, dict) and list(got) == list(want), (path, sorted(set(got) ^ set(want)))
        for k in want:
            if k != "software_version":
                _same(got[k], want[k], f"{path}.{k}")
    elif isinstance(want, list):
        assert isinstance(got, list) and len(got) == len(want), path
        for i, (g, w) in enumerate(zip(got, want)):
            _same(g, w, f"{path}[{i}]")
    elif isinstance(want, float):
        assert isinstance(got, (int, float)) and abs(got - want) <= REL * abs(want), (path, got, want)
    else:
        assert got == want, (path, got, want)


def test_station_fit_json_is_unchanged(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["simulate", "--physics", "linear", "-o", "sw.mcap"]) == 0
    capsys.readouterr()
    assert main(["fit", "sw.mcap", "--model", "linear", "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    _same(got, json.loads((GOLDEN / "fit-beaver-seed0.json").read_text()))
