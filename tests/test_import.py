"""CSV import: the real Crazyflie pendulum log, column maps and units, and every bad-input case."""
from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest

from station.errors import DataError
from station.io.importers import G0, import_csv, parse_map
from station.io.presets import load_preset

GYRO_MAP = {"p": ("wx", None), "q": ("wy", None), "r": ("wz", None)}


@pytest.fixture
def rig():
    return load_preset("beaver")  # filter_delay 0.05 s


@pytest.fixture
def crazyflie(realdata) -> Path:
    """The first Crazyflie Izz log (skipped, saying where to put the data, when it is absent)."""
    return realdata / "BaseModel" / "BaseModel_Izz_Log-1.csv"


def lines(n: int = 300, dt: float = 0.01) -> list[str]:
    """Data lines t,p,q,r,ax,ay,az of a small swing."""
    out = []
    for i in range(n):
        t = i * dt
        out.append(f"{t:.4f},{0.1 * math.sin(t):.6f},0.01,-0.02,0.1,0.2,-9.81")
    return out


def csv_file(tmp_path: Path, body: list[str], header: str = "t,p,q,r,ax,ay,az") -> Path:
    path = tmp_path / "log.csv"
    path.write_text("\n".join([header, *body]) + "\n")
    return path


def data_error(path: Path, rig, maps=None) -> str:
    with pytest.raises(DataError) as info:
        import_csv(path, rig, maps)
    message = str(info.value)
    assert "\n" not in message and "Traceback" not in message
    assert message.startswith(f"{path}: ")
    return message


# --- the real Crazyflie log -------------------------------------------------------------------

def test_crazyflie_log(rig, crazyflie):
    series = import_csv(crazyflie, rig, GYRO_MAP)
    with open(crazyflie, newline="") as f:
        rows = list(csv.DictReader(f))
    samples = rows[:631]
    assert len(series) == 631
    assert series.present == ("p", "q", "r")
    assert np.isnan(series.y[:, 3:]).all()
    np.testing.assert_array_equal(series.t_acq, [float(r["t"]) for r in samples])
    np.testing.assert_allclose(series.t, series.t_acq - 0.05, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(series.y[:, 0], [float(r["wx"]) for r in samples])
    np.testing.assert_array_equal(series.y[:, 2], [float(r["wz"]) for r in samples])
    assert (series.t_acq[0], series.t_acq[-1]) == (274.0088, 299.8904)
    # the "Rollout Completed" row and the blank line before it; "Flip Data" and "Impact Data"
    assert series.meta["dropped_empty_lines"] == [633, 634]
    assert series.meta["dropped_summary_lines"] == [635, 636]
    assert series.meta["columns"] == {"t": "t", "p": "wx", "q": "wy", "r": "wz"}


def test_crazyflie_map_from_cli_syntax(rig, crazyflie):
    maps = dict(parse_map(s) for s in ("p=wx", "q=wy", "r=wz"))
    assert maps == GYRO_MAP
    assert len(import_csv(crazyflie, rig, maps)) == 631


def test_crazyflie_log_without_map_has_no_channels(rig, crazyflie):
    message = data_error(crazyflie, rig)
    assert "no channel columns" in message and "wx" in message and "--map p=COL" in message


# --- columns, maps and units ------------------------------------------------------------------

def test_default_columns_case_insensitive_with_delay_removed(tmp_path, rig):
    path = csv_file(tmp_path, lines(), header="T,P,Q,R,Ax,AY,az")
    series = import_csv(path, rig)
    assert len(series) == 300
    np.testing.assert_array_equal(series.t_acq, np.round(np.arange(300) * 0.01, 4))
    np.testing.assert_allclose(series.t, series.t_acq - 0.05, rtol=0, atol=1e-12)
    assert series.y[0, 6 - 1] == -9.81 and series.y[5, 1] == 0.01


def test_maps_with_units(tmp_path, rig):
    body = [f"{i * 10},{i},{0.5},{-1.0}" for i in range(300)]
    path = csv_file(tmp_path, body, header="Time,xGyro,yGyro,Az")
    maps = dict(parse_map(s) for s in ("t=Time:ms", "p=xGyro:deg/s", "q=ygyro:rad/s", "az=Az:g"))
    series = import_csv(path, rig, maps)
    np.testing.assert_allclose(series.t_acq, np.arange(300) * 0.01, rtol=1e-15)
    np.testing.assert_allclose(series.y[:, 0], np.radians(np.arange(300)), rtol=1e-15)
    assert (series.y[:, 1] == 0.5).all() and (series.y[:, 5] == -G0).all()
    assert series.present == ("p", "q", "az")
    assert series.meta["units"] == {"t": "ms", "p": "deg/s", "q": "rad/s", "az": "g"}


def test_time_in_microseconds(tmp_path, rig):
    path = csv_file(tmp_path, [f"{i * 10000},0.1" for i in range(300)], header="us,p")
    series = import_csv(path, rig, {"t": ("us", "us")})
    np.testing.assert_allclose(series.t_acq, np.arange(300) * 0.01, rtol=1e-15)


def test_absent_channels_are_nan(tmp_path, rig):
    path = csv_file(tmp_path, [f"{i / 100},0.1" for i in range(300)], header="t,q")
    series = import_csv(path, rig)
    assert series.present == ("q",) and np.isnan(series.y[:, [0, 2, 3, 4, 5]]).all()


def test_wholly_blank_channel_column_is_absent(tmp_path, rig):
    path = csv_file(tmp_path, [f"{i / 100},0.1," for i in range(300)], header="t,p,ax")
    series = import_csv(path, rig)
    assert series.present == ("p",) and series.meta["blank_columns"] == ["ax"]


def test_quoted_fields_and_extra_columns(tmp_path, rig):
    body = [f'"note, {i}",{i / 100},"0.25",x' for i in range(300)]
    path = csv_file(tmp_path, body, header='comment,"t",r,flag')
    series = import_csv(path, rig)
    assert len(series) == 300 and (series.y[:, 2] == 0.25).all()


def test_empty_rows_in_the_middle_are_dropped(tmp_path, rig):
    body = lines()
    body[100:100] = ["", "150.0,,,,,,", ",,,,,,"]
    path = csv_file(tmp_path, body)
    series = import_csv(path, rig)
    assert len(series) == 300 and series.meta["dropped_empty_lines"] == [102, 103, 104]


def test_trailing_zero_time_row_is_a_summary(tmp_path, rig):
    path = csv_file(tmp_path, lines() + ["0.0,0,0,0,0,0,0"])
    series = import_csv(path, rig)
    assert len(series) == 300 and series.meta["dropped_summary_lines"] == [302]


def test_summary_block_after_a_separator(tmp_path, rig):
    path = csv_file(tmp_path, lines() + ["", "1.5,0,0,0,0,0,0", "Total,9,9,9,9,9,9"])
    series = import_csv(path, rig)
    assert len(series) == 300 and series.meta["dropped_summary_lines"] == [303, 304]


def test_large_file(tmp_path, rig):
    path = csv_file(tmp_path, lines(100_000))
    series = import_csv(path, rig)
    assert len(series) == 100_000 and series.t_acq[-1] == 999.99


# --- parse_map --------------------------------------------------------------------------------

@pytest.mark.parametrize("spec, expected", [
    ("t=Time:ms", ("t", ("Time", "ms"))),
    ("q=yGyro:deg/s", ("q", ("yGyro", "deg/s"))),
    ("P=wx", ("p", ("wx", None))),
    ("az = Acc Z : g", ("az", ("Acc Z", "g"))),
    ("ax=a:m/s^2", ("ax", ("a", "m/s^2"))),
])
def test_parse_map(spec, expected):
    assert parse_map(spec) == expected


@pytest.mark.parametrize("spec, message", [
    ("p", "--map p: expected CHANNEL=COLUMN[:UNIT], e.g. q=yGyro:deg/s"),
    ("p=", "--map p=: expected CHANNEL=COLUMN[:UNIT]"),
    ("p=:deg/s", "--map p=:deg/s: expected CHANNEL=COLUMN[:UNIT]"),
    ("w=wx", "--map w=wx: unknown channel 'w' (expected one of: t, p, q, r, ax, ay, az)"),
    ("p=wx:rpm", "--map p=wx:rpm: unknown unit 'rpm' for p (expected one of: rad/s, deg/s)"),
    ("t=Time:min", "--map t=Time:min: unknown unit 'min' for t (expected one of: s, ms, us"),
    ("ax=a:deg/s", "--map ax=a:deg/s: unknown unit 'deg/s' for ax (expected one of: m/s^2, m/s2, g)"),
])
def test_parse_map_errors(spec, message):
    with pytest.raises(DataError) as info:
        parse_map(spec)
    assert str(info.value).startswith(message)


# --- bad input, one test each -----------------------------------------------------------------

def test_file_not_found(tmp_path, rig):
    assert data_error(tmp_path / "none.csv", rig) == f"{tmp_path / 'none.csv'}: file not found"


def test_empty_file(tmp_path, rig):
    path = tmp_path / "log.csv"
    path.write_text("")
    assert data_error(path, rig) == f"{path}: empty file (expected a header line naming the columns)"


def test_header_only(tmp_path, rig):
    path = csv_file(tmp_path, [])
    assert data_error(path, rig) == f"{path}: header only, no data rows"


def test_only_empty_rows(tmp_path, rig):
    path = csv_file(tmp_path, ["1.0,,,,,,", ""])
    assert "no data rows" in data_error(path, rig)


def test_missing_t_column_lists_columns(tmp_path, rig):
    path = csv_file(tmp_path, ["1,2,3"], header="time,p,q")
    assert data_error(path, rig) == (f"{path}: no t column (columns: time, p, q); "
                                     "map the time column with --map t=COL[:s|ms|us]")


def test_mapped_column_not_in_header(tmp_path, rig):
    path = csv_file(tmp_path, lines())
    message = data_error(path, rig, {"p": ("wx", None)})
    assert message == (f"{path}: mapped column wx (--map p=wx) not in the header "
                       "(columns: t, p, q, r, ax, ay, az)")


def test_no_channel_columns(tmp_path, rig):
    path = csv_file(tmp_path, ["1,2"], header="t,wx")
    assert "no channel columns: expected one or more of p, q, r, ax, ay, az" in data_error(path, rig)


@pytest.mark.parametrize("index, row, message", [
    (41, "0.4100,0.1,nan,0,0,0,-9.81", 'line 43, column q (q): expected a number, found "nan"'),
    (9, "0.0900,0.1,0.1,0,0,oops,-9.81", 'line 11, column ay (ay): expected a number, found "oops"'),
    (9, "0.0900,0.1,,0,0,0,-9.81", "line 11, column q (q): expected a number, found an empty field"),
    (19, "12:00:01,0.1,0.1,0,0,0,-9.81", 'line 21, column t (t): expected a time, found "12:00:01"'),
    (150, "1.2000,0.1,0.1,0,0,0,-9.81", "time goes backwards at line 152: t = 1.2 s after 1.49 s on line 151"),
    (150, "1.4900,0.1,0.1,0,0,0,-9.81", "duplicate time at line 152: t = 1.49 s on lines 151 and 152"),
], ids=["nan", "text", "empty-field", "time-not-parseable", "time-backwards", "duplicate-time"])
def test_one_bad_row(tmp_path, rig, index, row, message):
    body = lines()
    body[index] = row
    path = csv_file(tmp_path, body)
    assert data_error(path, rig) == f"{path}: {message}"


def test_mapped_column_named_in_errors(tmp_path, rig):
    body = [f"{i / 100},{'x' if i == 5 else 0.1}" for i in range(300)]
    path = csv_file(tmp_path, body, header="t,wx")
    message = data_error(path, rig, {"p": ("wx", None)})
    assert message == f'{path}: line 7, column wx (p): expected a number, found "x"'


def test_trailing_backwards_row_without_separator_is_an_error(tmp_path, rig):
    path = csv_file(tmp_path, lines() + ["1.5,0,0,0,0,0,0"])
    assert "time goes backwards at line 302" in data_error(path, rig)


def test_too_few_samples(tmp_path, rig):
    path = csv_file(tmp_path, lines(19, dt=0.2))
    assert data_error(path, rig) == f"{path}: too short: 19 samples, need at least 20"


def test_too_short_in_time(tmp_path, rig):
    path = csv_file(tmp_path, lines(150))
    assert data_error(path, rig) == f"{path}: too short: 1.49 s of data, need at least 2 s"


def test_rates_in_degrees(tmp_path, rig):
    body = [f"{i / 100},{57.3 * math.sin(i / 10):.3f}" for i in range(300)]
    path = csv_file(tmp_path, body, header="t,yGyro")
    message = data_error(path, rig, {"q": ("yGyro", None)})
    assert message == (f"{path}: rates reach 57.3 rad/s in column yGyro (q), more than 20 rad/s: "
                       "were they logged in deg/s? use --map q=yGyro:deg/s")


def test_rates_in_degrees_accepted_with_unit(tmp_path, rig):
    body = [f"{i / 100},{57.3 * math.sin(i / 10):.3f}" for i in range(300)]
    path = csv_file(tmp_path, body, header="t,yGyro")
    series = import_csv(path, rig, {"q": ("yGyro", "deg/s")})
    assert abs(series.y[:, 1]).max() == pytest.approx(1.0, rel=1e-3)


def test_forces_implausible(tmp_path, rig):
    body = [f"{i / 100},-981.0" for i in range(300)]
    path = csv_file(tmp_path, body, header="t,az")
    message = data_error(path, rig)
    assert message == (f"{path}: specific forces reach 981 m/s^2 in column az (az), more than 100 m/s^2: "
                       "check the units (mg or cm/s^2?); supported: m/s^2, g (--map az=az:g)")
