"""Real data: Crazyflie BaseModel yaw swings on a bifilar pendulum (gyro only, ~31 Hz, irregular).

Each run is imported with the column map of docs/realdata.md and fitted with the gyro-only yaw
configuration documented there; Iz_B must lie within 5 % of the value upstream found from periods
(docs/realdata.md, shared/realdata/crazyflie-bifilar/README.md), and within 1 % of our own
period-based estimate I = m g (D T)^2 / (16 pi^2 l).

The data live outside the repository: ../shared/realdata/crazyflie-bifilar beside the clone, or the
directory named by the environment variable STATION_REALDATA (conftest.realdata_dir; the tests skip,
saying so, when neither is there).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from conftest import realdata_dir
from station.estimation import fit
from station.io.importers import import_csv, parse_map
from station.constants import G0
from station.model import get_variant
from station.model.propagate import Grid
from station.io.rigfile import load_rig
from station.rig import Rig
from station.series import ImuSeries
from station.estimation.start import start_parameters

DATA = realdata_dir()  # also read by tests/test_golden.py
RIGS = Path(__file__).resolve().parents[1] / "docs/realdata"
MAPS = dict(parse_map(spec) for spec in ("p=wx", "q=wy", "r=wz"))

# upstream's results [kg m^2] (upstream-inertia-estimates.txt); the rig's yaw axis is the drone's z or y
UPSTREAM = {"Izz": 31.19e-6, "Iyy": 17.00e-6}
# the F_M channel carrying the yaw swing, and the rotation about it (unobservable from one axis' motion)
YAW_AXIS = {"Izz": ("r", "rho_z_M"), "Iyy": ("q", "rho_y_M")}
# the pitch and sway modes are hardly excited and e, Iyz_B couple them to the yaw: held at the
# defaults (e = Iyz_B = 0, as upstream's formula assumes); same as the CLI's --fix options
FIXED = ("r", "e", "Iy_B", "Iyz_B", "dX", "dM", "sigma_0", "sigma_dot_0", "theta_0", "theta_dot_0")
RUNS = [(axis, k) for axis in ("Izz", "Iyy") for k in (1, 2, 3, 4)]


def yaw_fit(series: ImuSeries, rig: Rig, axis: str):
    """The gyro-only yaw fit of docs/realdata.md."""
    model = get_variant("linear")
    ps = model.default_parameters(rig)
    for name in (*FIXED, YAW_AXIS[axis][1]):
        ps = ps.with_status(name, "fixed", "gyro-only yaw swing (docs/realdata.md)")
    ps = start_parameters(model, rig, series, Grid.for_times(series.t), ps)
    return fit(series, rig, params=ps)


def period_inertia(series: ImuSeries, rig: Rig, channel: str) -> float:
    """Bifilar inertia [kg m^2] from the mean period of the zero crossings of one rate channel."""
    y = series.y[:, "pqr".index(channel)]
    y = y - y.mean()
    i = np.flatnonzero(np.signbit(y[1:]) != np.signbit(y[:-1]))
    t = series.t
    crossings = t[i] - y[i] * (t[i + 1] - t[i]) / (y[i + 1] - y[i])
    period = 2.0 * np.polyfit(np.arange(crossings.size), crossings, 1)[0]
    D = 2.0 * rig.half_separation
    return rig.mass * G0 * (D * period) ** 2 / (16.0 * np.pi ** 2 * rig.pendulum_length)


@pytest.mark.parametrize("axis,run", RUNS, ids=[f"{a}-{k}" for a, k in RUNS])
def test_crazyflie_yaw_inertia(realdata, axis, run):
    rig = load_rig(RIGS / f"crazyflie-{axis.lower()}.toml")
    series = import_csv(realdata / "BaseModel" / f"BaseModel_{axis}_Log-{run}.csv", rig, MAPS)
    assert series.present == ("p", "q", "r")

    result = yaw_fit(series, rig, axis)

    assert result.converged, result.reason
    iz = result.params["Iz_B"].value
    assert abs(iz / UPSTREAM[axis] - 1.0) < 0.05, f"Iz_B {iz:.4g} kg m^2, upstream {UPSTREAM[axis]:.4g}"
    assert abs(iz / period_inertia(series, rig, YAW_AXIS[axis][0]) - 1.0) < 0.01
    # gyro only: the estimator names the parameters that only the accelerometers could see
    assert {"x_M", "z_M", "R_l"} <= set(result.identifiability.unaffected)
    for name in result.identifiability.unaffected:
        assert result.params[name].status == "excluded"
