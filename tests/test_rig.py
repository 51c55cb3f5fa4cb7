"""Rig files: round trips, the Beaver preset, and one test per kind of bad input."""
from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from station.errors import RigFileError, StationError
from station.io.presets import load_preset, preset_path, presets
from station.io.rigfile import dump_rig, load_rig, parse_rig
from station.rig import DEFAULT_FILTER_DELAY, DEFAULT_ORIENTATION_DEG, DEFAULT_RESOLUTION, Rig

GOOD = """\
version = 1
[rig]
pendulum_length = 2.5
half_separation = 1.0
arm_mass = 15.0
[body]
mass = 2116.0
[imu]
position = [0.95, 0.25, 0.30]
orientation = [0.0, 0.0, 0.0]
filter_delay = 0.05
resolution = [1.745e-5, 1.745e-5, 1.745e-5, 0.002, 0.001, 0.003]
"""

MINIMAL = """\
[rig]
pendulum_length = 2
half_separation = 1
[body]
mass = 100
[imu]
position = [0, 0, 0.5]
"""


def rig_error(text: str, source: str = "rig.toml") -> str:
    """The message of the RigFileError that parsing `text` raises, checked to be one plain line."""
    with pytest.raises(RigFileError) as info:
        parse_rig(text, source)
    message = str(info.value)
    assert "\n" not in message and "Traceback" not in message
    assert message.startswith(f"{source}: ")
    return message


def replace(old: str, new: str) -> str:
    assert old in GOOD
    return GOOD.replace(old, new)


def test_parse_good_file():
    rig = parse_rig(GOOD, "rig.toml")
    assert rig == Rig(2.5, 1.0, 2116.0, (0.95, 0.25, 0.30), (0.0, 0.0, 0.0), 0.05,
                      (1.745e-5, 1.745e-5, 1.745e-5, 0.002, 0.001, 0.003), 15.0)
    assert rig.source == "rig.toml" and rig.text == GOOD


def test_optional_keys_take_defaults_and_ints_become_floats():
    rig = parse_rig(MINIMAL)
    assert rig.arm_mass is None
    assert rig.imu_orientation_deg == DEFAULT_ORIENTATION_DEG
    assert rig.filter_delay == DEFAULT_FILTER_DELAY
    assert rig.resolution == DEFAULT_RESOLUTION
    assert isinstance(rig.pendulum_length, float) and isinstance(rig.imu_position[0], float)


def test_dump_parse_round_trip_of_files():
    for text in (GOOD, MINIMAL):
        rig = parse_rig(text)
        assert parse_rig(dump_rig(rig)) == rig


finite = {"allow_nan": False, "allow_infinity": False}
positive = st.floats(min_value=1e-9, max_value=1e9, **finite)


@settings(max_examples=200, deadline=None)
@given(
    pendulum_length=positive, half_separation=positive, mass=positive,
    position=st.tuples(*[st.floats(-1e6, 1e6, **finite)] * 3),
    orientation=st.tuples(*[st.floats(-180.0, 360.0, **finite)] * 3),
    filter_delay=st.floats(0.0, 10.0, **finite),
    resolution=st.tuples(*[positive] * 6),
    arm_mass=st.none() | st.floats(0.0, 1e6, **finite),
)
def test_dump_parse_round_trip_property(pendulum_length, half_separation, mass, position,
                                        orientation, filter_delay, resolution, arm_mass):
    rig = Rig(pendulum_length, half_separation, mass, position, orientation, filter_delay,
              resolution, arm_mass)
    back = parse_rig(dump_rig(rig))
    assert back == rig
    # bit-exact, -0.0 included
    assert [math.copysign(1, v) for v in back.imu_position] == [math.copysign(1, v) for v in position]


def test_beaver_preset():
    rig = load_preset("beaver")
    assert rig == Rig(2.5, 1.0, 2116.0, (0.95, 0.25, 0.30), (0.0, 0.0, 0.0), 0.05,
                      DEFAULT_RESOLUTION, 15.0)
    assert "beaver" in presets()
    assert preset_path("beaver").read_text().lstrip().startswith("#")
    assert "DHC-2 Beaver" in preset_path("beaver").read_text()


def test_unknown_preset_lists_presets():
    with pytest.raises(RigFileError, match=r'unknown preset "cessna" \(expected one of: .*beaver'):
        load_preset("cessna")


def test_load_rig_from_file(tmp_path):
    path = tmp_path / "rig.toml"
    path.write_text(GOOD)
    rig = load_rig(path)
    assert rig == parse_rig(GOOD) and rig.source == str(path)


def test_file_not_found(tmp_path):
    path = tmp_path / "nope.toml"
    with pytest.raises(RigFileError, match=r"nope.toml: rig file not found$"):
        load_rig(path)


def test_not_utf8(tmp_path):
    path = tmp_path / "x.toml"
    path.write_bytes(b"[rig]\npendulum_length = 2.5 # \xff\n")
    with pytest.raises(RigFileError, match=r"x.toml: not valid TOML: not UTF-8"):
        load_rig(path)


def test_errors_are_station_errors_and_value_errors():
    with pytest.raises(StationError):
        parse_rig("x =")
    with pytest.raises(ValueError):
        parse_rig("x =")


def test_not_valid_toml():
    message = rig_error("[rig\npendulum_length = 2.5\n", "x.toml")
    assert message.startswith("x.toml: not valid TOML: ")
    assert "line 1" in message


def test_negative_pendulum_length():
    assert rig_error(replace("pendulum_length = 2.5", "pendulum_length = -2.5")) == \
        "rig.toml: [rig] pendulum_length must be > 0 m, found -2.5"


def test_zero_half_separation():
    assert rig_error(replace("half_separation = 1.0", "half_separation = 0")) == \
        "rig.toml: [rig] half_separation must be > 0 m, found 0"


def test_zero_mass():
    assert rig_error(replace("mass = 2116.0", "mass = 0.0")) == \
        "rig.toml: [body] mass must be > 0 kg, found 0.0"


def test_negative_arm_mass():
    assert rig_error(replace("arm_mass = 15.0", "arm_mass = -1")) == \
        "rig.toml: [rig] arm_mass must be >= 0 kg, found -1"


def test_zero_arm_mass_allowed():
    assert parse_rig(replace("arm_mass = 15.0", "arm_mass = 0")).arm_mass == 0.0


def test_negative_filter_delay():
    assert rig_error(replace("filter_delay = 0.05", "filter_delay = -0.01")) == \
        "rig.toml: [imu] filter_delay must be >= 0 s, found -0.01"


def test_zero_resolution():
    message = rig_error(replace("0.002, 0.001", "0.0, 0.001"))
    assert message == "rig.toml: [imu] resolution[3] (ax) must be > 0 m/s^2, found 0.0"


def test_orientation_out_of_range():
    message = rig_error(replace("orientation = [0.0, 0.0, 0.0]", "orientation = [0, 400, 0]"))
    assert message == "rig.toml: [imu] orientation[1] (theta) must be within [-180, 360] deg, found 400"


def test_orientation_bounds_are_inclusive():
    rig = parse_rig(replace("orientation = [0.0, 0.0, 0.0]", "orientation = [-180, 360, 0]"))
    assert rig.imu_orientation_deg == (-180.0, 360.0, 0.0)


def test_string_instead_of_number():
    message = rig_error(replace("pendulum_length = 2.5", 'pendulum_length = "2.5"'))
    assert message == 'rig.toml: [rig] pendulum_length must be a number (the arm length R_o [m]), found "2.5"'


def test_bool_is_not_a_number():
    message = rig_error(replace("mass = 2116.0", "mass = true"))
    assert "[body] mass must be a number" in message and message.endswith("found true")


def test_nan_and_inf_rejected():
    assert rig_error(replace("pendulum_length = 2.5", "pendulum_length = nan")) == \
        "rig.toml: [rig] pendulum_length must be a finite number [m], found nan"
    assert rig_error(replace("position = [0.95, 0.25, 0.30]", "position = [inf, 0, 0]")) == \
        "rig.toml: [imu] position[0] (x) must be a finite number [m], found inf"


def test_position_wrong_length():
    message = rig_error(replace("position = [0.95, 0.25, 0.30]", "position = [0.95, 0.25]"))
    assert message == "rig.toml: [imu] position must be an array of 3 numbers (x, y, z) [m], found [0.95, 0.25]"


def test_position_not_an_array():
    message = rig_error(replace("position = [0.95, 0.25, 0.30]", "position = 0.95"))
    assert "[imu] position must be an array of 3 numbers" in message and message.endswith("found 0.95")


def test_resolution_wrong_length():
    message = rig_error(replace("0.002, 0.001, 0.003]", "0.002, 0.001]"))
    assert "[imu] resolution must be an array of 6 numbers (p, q, r, ax, ay, az)" in message
    assert "rad/s, rad/s, rad/s, m/s^2, m/s^2, m/s^2" in message


def test_array_element_not_a_number():
    message = rig_error(replace("position = [0.95, 0.25, 0.30]", 'position = [0.95, "a", 0.30]'))
    assert message.startswith("rig.toml: [imu] position[1] (y) must be a number") and message.endswith('found "a"')


def test_unknown_key_typo():
    message = rig_error(replace("pendulum_length", "pendulum_lenght"), "beaver.toml")
    assert message == ("beaver.toml: unknown key [rig] pendulum_lenght "
                       "(expected one of: pendulum_length, half_separation, arm_mass, arm_cg, arm_inertia)")


def test_unknown_table():
    message = rig_error(GOOD + "[camera]\nfov = 3\n")
    assert message == ("rig.toml: unknown table [camera] "
                       "(expected one of: version, [rig], [body], [imu], [uncertainty])")


def test_unknown_top_level_key():
    message = rig_error("versoin = 1\n" + GOOD.replace("version = 1\n", ""))
    assert message == "rig.toml: unknown key versoin (expected one of: version, [rig], [body], [imu], [uncertainty])"


def test_wrong_version():
    assert rig_error(replace("version = 1", "version = 2")) == "rig.toml: version must be 1, found 2"
    assert rig_error(replace("version = 1", 'version = "1"')) == 'rig.toml: version must be 1, found "1"'


def test_missing_required_key():
    message = rig_error(replace("pendulum_length = 2.5\n", ""))
    assert message == "rig.toml: [rig] pendulum_length is missing (expected the arm length R_o [m])"


def test_missing_position():
    message = rig_error(replace("position = [0.95, 0.25, 0.30]\n", ""))
    assert message.startswith("rig.toml: [imu] position is missing (expected the IMU position")


def test_missing_table():
    message = rig_error(replace("[body]\nmass = 2116.0\n", ""))
    assert message == "rig.toml: missing table [body] (expected keys: mass)"


def test_table_given_as_value():
    message = rig_error("body = 3\n" + replace("[body]\nmass = 2116.0\n", ""))
    assert message == "rig.toml: body must be a table [body], found 3"


# --- plausible ranges (issue 8, item 7): values that overflowed or degenerated the physics --------

from station.io.rigfile import check_plausible  # noqa: E402
from station.rig import PLAUSIBLE  # noqa: E402


def plausible_error(text: str, tmp_path, name: str = "rig.toml") -> str:
    """The one-line RigFileError load_rig raises for `text` written to a file."""
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(RigFileError) as info:
        load_rig(path)
    message = str(info.value)
    assert "\n" not in message and message.startswith(f"{path}: ")
    return message.removeprefix(f"{path}: ")


@pytest.mark.parametrize("old, new, expected", [
    ("pendulum_length = 2.5", "pendulum_length = 1e308",
     "[rig] pendulum_length must be within [0.01, 100] m for a plausible rig (docs/rig-file.md), found 1e+308"),
    ("pendulum_length = 2.5", "pendulum_length = 1e23", "[rig] pendulum_length must be within [0.01, 100] m"),
    ("half_separation = 1.0", "half_separation = 1e-200",
     "[rig] half_separation must be within [0.001, 100] m"),
    ("mass = 2116.0", "mass = 1e300", "[body] mass must be within [0.001, 1e+06] kg"),
    ("filter_delay = 0.05", "filter_delay = 1e6", "[imu] filter_delay must be within [0, 1] s"),
    ("arm_mass = 15.0", "arm_mass = 1e7", "[rig] arm_mass must be within [0, 100000] kg"),
    ("position = [0.95, 0.25, 0.30]", "position = [0.95, -1e9, 0.30]",
     "[imu] position[1] (y) must be within [-100, 100] m"),
    ("0.002, 0.001, 0.003]", "0.002, 1e-300, 0.003]", "[imu] resolution[4] (ay) must be within [1e-09, 10] m/s^2"),
    ("1.745e-5, 1.745e-5, 1.745e-5,", "1.745e-5, 5.0, 1.745e-5,",
     "[imu] resolution[1] (q) must be within [1e-09, 1] rad/s"),
    ("mass = 2116.0", "mass = 1.0", "[rig] arm_mass must be at most 10 times [body] mass (10 kg)"),
    ("arm_mass = 15.0", "arm_mass = 15.0\narm_cg = 3.0", "[rig] arm_cg must be at most [rig] pendulum_length (2.5 m)"),
])
def test_implausible_values_are_one_line_errors(tmp_path, old, new, expected):
    message = plausible_error(replace(old, new), tmp_path)
    assert message.startswith(expected), message
    assert parse_rig(replace(old, new)) is not None      # parse_rig alone checks signs and finiteness


def test_range_bounds_are_inclusive_and_each_is_enforced():
    base = parse_rig(GOOD)
    from dataclasses import replace as dc_replace
    for attr, key in (("pendulum_length", "pendulum_length"), ("half_separation", "half_separation"),
                      ("mass", "mass"), ("filter_delay", "filter_delay")):
        lo, hi = PLAUSIBLE[key]
        for v in (lo, hi):
            rig = dc_replace(base, **{attr: v}, arm_mass=None)
            assert check_plausible(rig) is rig
        for v in (lo * 0.5 if lo > 0 else -1e-9, hi * 1.5):
            with pytest.raises(RigFileError, match=f"{key} must be within"):
                check_plausible(dc_replace(base, **{attr: v}, arm_mass=None))


def test_the_rigs_the_station_knows_stay_valid():
    from pathlib import Path
    root = Path(__file__).resolve().parents[1]
    for name in presets():
        check_plausible(load_preset(name))
    for path in sorted((root / "docs/realdata").glob("*.toml")):
        check_plausible(load_rig(path))
    crazyflie = Rig(0.6, 0.015, 0.034, (0.0, 0.0, 0.02), (0.0, 0.0, 180.0), 0.0,
                    (0.001, 0.001, 0.001, 0.002, 0.001, 0.003))
    beaver = Rig(2.5, 1.0, 2116.0, (0.95, 0.25, 0.30), arm_mass=15.0)
    assert check_plausible(crazyflie) is crazyflie and check_plausible(beaver) is beaver


@pytest.mark.parametrize("old, new", [
    ("pendulum_length = 2.5", "pendulum_length = 1e308"),
    ("pendulum_length = 2.5", "pendulum_length = 1e23"),
    ("half_separation = 1.0", "half_separation = 1e-200"),
    ("mass = 2116.0", "mass = 1e300"),
    ("filter_delay = 0.05", "filter_delay = 1e6"),
])
def test_station_fit_and_simulate_refuse_them_in_one_line(tmp_path, capsys, old, new):
    """The cases of issue 8 that gave OverflowError/LinAlgError tracebacks or "converged"."""
    from station.cli import main
    rig = tmp_path / "rig.toml"
    rig.write_text(replace(old, new))
    out = tmp_path / "x.mcap"
    for argv in (["simulate", "--rig", str(rig), "--seconds", "5", "-o", str(out)],
                 ["fit", str(out), "--rig", str(rig)]):
        if argv[0] == "fit":
            assert main(["simulate", "--seconds", "12", "-o", str(out)]) == 0
        code = main(argv)
        _, err = capsys.readouterr()
        assert code == 2 and "Traceback" not in err
        lines = err.strip().splitlines()
        assert lines[-1].startswith("error: ") and new.split(" = ")[0] in lines[-1] and "plausible" in lines[-1]
