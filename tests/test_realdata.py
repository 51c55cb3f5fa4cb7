"""Real data: Crazyflie BaseModel yaw swings on a bifilar pendulum (gyro only, ~31 Hz, irregular).

Each run is imported with the column map of docs/realdata.md and fitted twice:
- with the gyro-only yaw configuration documented there (`yaw_fit`, parameters fixed): Iz_B must lie
  within 5 % of the value upstream found from periods (docs/realdata.md,
  shared/realdata/crazyflie-bifilar/README.md), and within 1 % of our own period-based estimate
  I = m g (D T)^2 / (16 pi^2 l);
- with the default statuses (`fit_swing`, as `station fit` runs it; the station's default model and
  the paper's linear one): the estimator must recognise what a gyro-only yaw swing does not
  determine, hold it, converge, and report the yaw inertia the data do determine
  (test_crazyflie_default_statuses).

The data live outside the repository: ../shared/realdata/crazyflie-bifilar beside the clone, or the
directory named by the environment variable STATION_REALDATA (conftest.realdata_dir; the tests skip,
saying so, when neither is there).
"""
from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pytest

from conftest import realdata_dir
from station.estimation import default_model, fit, fit_swing
from station.estimation.identifiability import YAW_SHARE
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


# --- default statuses: what the data do not determine is held ---------------------------------------

MODELS = {"default": None, "linear": "linear"}
UPSTREAM_TOL = {"default": 0.05, "linear": 0.07}
"""|Iz_B / upstream - 1| and |I_psi / upstream - 1| allowed with the default statuses. Upstream's
values come from the small-angle period formula with D = 30 mm known to about 1 mm: +-7 % in I
(docs/realdata.md), the linear model's bound. The default model (exact kinematics: these swings
reach 0.25-0.4 rad) is held to the 5 % of the fixed-parameter fits. Measured: Iz_B -4.9 .. +2.3 %
(linear), -4.2 .. +1.1 % (default); I_psi -4.8 .. +2.5 %, -1.7 .. +1.1 %."""
PERIOD_TOL = 0.03
"""|I_psi / period_inertia - 1| allowed for the default model: I_psi is what the period measures,
less the period's amplitude bias (0.4-1 %, docs/realdata.md) that the exact kinematics remove, and
moved by the free pitch states by up to 2.5 % (Iyy-4). Measured -1.4 .. +2.5 %."""


@functools.lru_cache(maxsize=None)
def default_fit(axis: str, run: int, model: str):
    rig = load_rig(RIGS / f"crazyflie-{axis.lower()}.toml")
    series = import_csv(DATA / "BaseModel" / f"BaseModel_{axis}_Log-{run}.csv", rig, MAPS)
    _, result = fit_swing(series, rig, model=MODELS[model])
    return rig, series, result


@pytest.mark.parametrize("model", list(MODELS))
@pytest.mark.parametrize("axis,run", RUNS, ids=[f"{a}-{k}" for a, k in RUNS])
def test_crazyflie_default_statuses(realdata, axis, run, model):
    """No parameter fixed: the fit converges (before the held directions, 3 of the 8 linear fits
    and 5 of the 8 default-model fits ran to the iteration limit), e is reported as not determined
    (a held direction, or one dropped below the SVD threshold, with e among its leading
    components), and the typed finding carries I_psi = Iz_B d^2/(d^2 - e^2), the yaw inertia the
    period determines, with a finite value and sigmas (sigma: the fit's; sigma_held: with the held
    directions fixed); Iz_B and I_psi lie within UPSTREAM_TOL of upstream, I_psi within PERIOD_TOL
    of our period estimate (default model). The measured values are in docs/realdata.md."""
    rig, series, res = default_fit(axis, run, model)
    assert res.model == (default_model(rig) if MODELS[model] is None else "linear")
    assert res.converged, res.reason

    ident = res.identifiability
    with_e = [x for x in (*ident.held, *ident.dropped) if abs(x.direction.get("e", 0.0)) >= YAW_SHARE]
    assert with_e
    (comb,) = [x.determined for x in with_e if x.determined is not None]
    assert comb.name == "Iz_B*d^2/(d^2-e^2)" and comb.unit == "kg m^2"
    assert np.isfinite(comb.value) and 0.0 < comb.sigma < np.inf and np.isfinite(comb.sigma_corrected)
    assert 0.0 < comb.sigma_held <= comb.sigma * (1.0 + 1e-6)  # fixing the held directions can only narrow it
    e, iz = res.params["e"].value, res.params["Iz_B"].value
    d2 = rig.half_separation ** 2
    assert comb.value == pytest.approx(iz * d2 / (d2 - e * e), rel=1e-12)

    tol = UPSTREAM_TOL[model]
    assert abs(iz / UPSTREAM[axis] - 1.0) < tol, f"Iz_B {iz:.4g} kg m^2, upstream {UPSTREAM[axis]:.4g}"
    assert abs(comb.value / UPSTREAM[axis] - 1.0) < tol, f"I_psi {comb.value:.4g}, upstream {UPSTREAM[axis]:.4g}"
    if model == "default":
        period = period_inertia(series, rig, YAW_AXIS[axis][0])
        assert abs(comb.value / period - 1.0) < PERIOD_TOL, (comb.value, period)

    for h in ident.held:  # typed: where it was held, how far from linear, at which values
        assert h.leading() and h.values and 0 <= h.iteration < res.iterations
        assert np.isinf(h.linearity) or abs(h.linearity - 1.0) > 1.0
        for n in h.values:
            assert n in res.history[h.iteration].values
    if ident.held:
        assert any(w.startswith("directions the data do not determine (held") for w in res.warnings)
    assert not any(w.startswith("not converged") for w in res.warnings)


# --- the diagnosis on real data (docs/realdata.md, bench/realdata_diagnosis.py) ---------------------

def _yaw_inertia(result, rig) -> float:
    v = result.params.values()
    d2 = rig.half_separation ** 2
    return v["Iz_B"] * d2 / (d2 - v["e"] ** 2)


def test_the_diagnosis_names_nothing_it_cannot_stand_behind_on_a_real_swing(realdata):
    """Izz-1 with the default model: the residuals (2.5, 4.3, 5.7 resolutions in p, q, r, not white:
    the drone's own pitch and roll, which the four-degree-of-freedom rig model does not contain) are
    reported as unexplained, with their lines located; no hypothesis is accepted (before the
    coloured-residual scaling of the likelihood ratio, gyro-scale was, with k_p = -0.02 +- 1.9: a
    confident wrong name). The yaw inertia the data determine is unchanged."""
    from station.diagnosis.engine import diagnose
    rig, series, res = default_fit("Izz", 1, "default")
    d = diagnose(series, rig)
    assert d.base_model == default_model(rig)
    assert d.accepted == [], [(s.accepted, s.statistic, s.colour_factor) for s in d.steps]
    swing = [u for u in d.unexplained if u.channel == "r"]
    assert any(u.what == "not white" for u in swing)
    assert any(u.frequency is not None and u.location for u in d.unexplained)
    assert _yaw_inertia(d.fit, rig) == pytest.approx(_yaw_inertia(res, rig), rel=1e-3)


def test_the_diagnosis_finds_the_nonlinear_kinematics_in_a_real_swing(realdata):
    """Izz-2 from the paper's linear model: nonlinear-kinematics is accepted, its amplitude factor
    kappa_nl estimated at the physics' value 1 (measured 1.005 +- 0.078), the yaw-rate residual falls
    (5.7 to 5.1 resolutions) and the yaw inertia moves toward upstream's period value (I_psi +1.4 %
    to +0.6 %: the small-angle period overstates it by the amplitude's share)."""
    from station.diagnosis.engine import diagnose
    rig = load_rig(RIGS / "crazyflie-izz.toml")
    series = import_csv(DATA / "BaseModel" / "BaseModel_Izz_Log-2.csv", rig, MAPS)
    d = diagnose(series, rig, "linear")
    assert d.accepted[:1] == ["nonlinear-kinematics"], d.notes
    step = d.steps[0]
    kappa, sigma = step.estimates["kappa_nl"]
    assert abs(kappa - 1.0) < 2.5 * sigma and sigma < 0.2
    assert step.residual_rms_after["r"] < step.residual_rms_before["r"]
    before = abs(_yaw_inertia(d.base_fit, rig) / UPSTREAM["Izz"] - 1)
    after = abs(_yaw_inertia(d.fit, rig) / UPSTREAM["Izz"] - 1)
    assert after < before
