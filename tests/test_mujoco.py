"""The exact physics (station.model.exact, station.simulation.exact) against MuJoCo.

MuJoCo (tests/_mujoco_rig.py) builds the rig as a multibody system of its own: the aircraft on a
ball joint at the lower end of one arm, that arm on a ball joint at its upper hinge, the other arm on
a ball joint at its upper hinge and closed onto the aircraft by a connect equality constraint; RK4
at 1/1600 s. It shares with the station only the numbers (rig, mass properties, IMU position and
orientation) and the initial state (converted by station.model.exact.state_kinematics). Its gyro and
accelerometer at the IMU site give the rates and specific forces in F_M, compared with exact_motion's
noise-free outputs at every fine sample (400 per s) over a 30 s undamped swing, for massless arms
and 15 kg uniform-rod arms, at the Beaver's push and at 8 times it (yaw up to 0.26 rad, pitch 0.18,
sway 0.12, where the linear model of eq. (3) is far off).

Tolerance: TOL = 0.1 resolution per channel at every sample. The station's estimator treats the
outputs as exact, so what this test bounds is the model error in a fit: a tenth of the resolution
is a hundredth of the variance of the paper-level noise (one resolution) and well below the
quantisation step, so it cannot shift a fit's residuals or estimates visibly. MuJoCo's own error is
far below that (test_mujoco_discretization_is_converged: halving its step changes its outputs by
under 1e-3 resolution; the loop closure's gap stays below 1e-8 m), while the effects the exact
physics exists to capture are far above it (test_comparison_is_sensitive: at the Beaver's push,
15 kg arms against massless ones ~ 10^2 resolution, a 1 mm change of R_o ~ 8 resolution; at the
large push, a product of inertia of the other sign or Ix_B 100 kg m^2 off ~ 10^2 resolution).

Massless arms: MuJoCo needs a positive mass for each body with a joint, so the arms get TINY_ARM
(1e-4 kg each against 2116 kg; MuJoCo's solver stays converged there); the station's own model
shows the outputs of such arms differ from massless ones by under 0.01 resolution.
"""
from __future__ import annotations

import dataclasses
import functools
import time

import numpy as np
import pytest

import _mujoco_rig as mj
import mujoco
from station import frames
from station.io.presets import load_preset, preset_truth
from station.model.exact import forcing_vector
from station.simulation.exact import exact_motion, exact_parameters

SECONDS = 30.0
RATE = 400.0                   # exact_motion's fine grid [1/s]: the comparison's samples
TOL = 0.1                      # [resolution] at every sample, every channel
TINY_ARM = 1e-4                # [kg] MuJoCo's stand-in for a massless arm
ARM = 15.0                     # [kg] the Beaver rig's arms
PUSHES = (1.0, 8.0)
CHANNELS = ("p", "q", "r", "ax", "ay", "az")
IMU_ORIENTATION_DEG = (10.0, -5.0, 3.0)   # nominal psi_M, theta_M, phi_M: outputs compared in F_M


@functools.lru_cache(maxsize=None)
def _setup():
    """(rig, values, resolution): the Beaver with a rotated IMU, the full inertia tensor given."""
    rig = dataclasses.replace(load_preset("beaver"), imu_orientation_deg=IMU_ORIENTATION_DEG)
    values = dict(preset_truth("beaver").values)
    # the roll inertia and products explicitly (the station's default Ix = Iz - Iy, a flat body, is
    # on MuJoCo's triangle inequality's bound, which its compiler rejects after rounding)
    values.update(Ix_B=4000.0, Ixy_B=20.0, Ixz_B=150.0)
    return rig, values, np.asarray(rig.resolution, float)


def _pushed(values: dict, push: float) -> dict:
    out = dict(values)
    for q in ("sigma", "tau", "psi", "theta"):
        out[f"{q}_0"] *= push
        out[f"{q}_dot_0"] *= push
    return out


def _c_mb(rig, values) -> np.ndarray:
    rho = np.array([values[k] for k in ("rho_x_M", "rho_y_M", "rho_z_M")])
    return frames.small_rotation(rho) @ frames.dcm_from_euler(*np.radians(rig.imu_orientation_deg))


def _arm(rig, mass: float, axial: float | None = None) -> mj.Arm:
    """MuJoCo's arm of `mass`: the rig file's c.g. and inertia, else a uniform rod's."""
    rod = mj.uniform_rod(mass, rig.pendulum_length, axial)
    cg = rod.cg if rig.arm_cg is None else rig.arm_cg
    inertia = rod.inertia if rig.arm_inertia is None else rig.arm_inertia
    return mj.Arm(mass, cg, inertia, inertia if axial is None else axial)


@functools.lru_cache(maxsize=None)
def station(arm_mass: float, push: float, dR: float = 0.0) -> np.ndarray:
    """exact_motion's outputs (K, 6) in F_M, undamped; arm_mass per arm [kg], R_o + dR [m]."""
    rig, values, _ = _setup()
    _, _, y = exact_motion(rig, _pushed(values, push), SECONDS, arm_mass=arm_mass,
                           R_o=rig.pendulum_length + dR, fc=forcing_vector(), fine_rate=RATE)
    return y


@functools.lru_cache(maxsize=None)
def mujoco_run(arm_mass: float, push: float, axial: float | None = None,
               settings: mj.Settings = mj.Settings()) -> tuple[mj.Run, float]:
    """MuJoCo's swing (arms of arm_mass kg each) and its wall time [s]."""
    rig, values, _ = _setup()
    v = _pushed(values, push)
    p = exact_parameters(rig, v)                       # the geometry, inertia and IMU position
    s0 = np.array([v[f"{q}_0"] for q in ("sigma", "tau", "psi", "theta")]
                  + [v[f"{q}_dot_0"] for q in ("sigma", "tau", "psi", "theta")])
    t0 = time.perf_counter()
    run = mj.simulate(p, rig.mass, _arm(rig, arm_mass, axial), _c_mb(rig, v), s0, SECONDS, RATE, settings)
    return run, time.perf_counter() - t0


def _worst(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The largest difference per channel over all samples [resolution]."""
    assert a.shape == b.shape
    return np.abs(a - b).max(axis=0) / _setup()[2]


def _row(label: str, worst: np.ndarray) -> str:
    return f"{label:<48s}" + " ".join(f"{c}={w:9.2e}" for c, w in zip(CHANNELS, worst))


def test_mujoco_version():
    # 4.0.0 made RK4 fourth-order for ball-joint orientations; 4.0.1 fixed a Newton-solver bug
    assert tuple(int(x) for x in mujoco.__version__.split(".")[:3]) >= (4, 0, 1)
    print(f"\nMuJoCo {mujoco.__version__}")


@pytest.mark.parametrize("push", PUSHES, ids=lambda x: f"push{x:g}")
@pytest.mark.parametrize("arm_mass", (0.0, ARM), ids=("massless", "arms15kg"))
def test_mujoco_agrees_with_the_exact_physics(arm_mass, push):
    run, wall = mujoco_run(arm_mass or TINY_ARM, push)
    y = station(arm_mass, push)
    worst = _worst(run.y, y)
    print(f"\n{_row(f'arms {arm_mass:g} kg, push {push:g}: MuJoCo - station', worst)}"
          f"  [res]  gap {run.gap.max():.1e} m, MuJoCo {wall:.2f} s")
    assert run.warnings == 0
    assert np.all(np.isfinite(run.y))
    assert np.abs(run.t - np.arange(len(y)) / RATE).max() < 1e-9
    assert run.gap.max() < 1e-8                  # the loop closure: 1e-5 of the visible 1 mm of R_o
    assert np.all(worst < TOL), _row("worst", worst)


@pytest.mark.parametrize("push", PUSHES, ids=lambda x: f"push{x:g}")
def test_tiny_arm_mass_is_immaterial(push):
    # the stand-in's effect by the station's own model, then MuJoCo against the same tiny arms
    effect = _worst(station(TINY_ARM, push), station(0.0, push))
    vs_tiny = _worst(mujoco_run(TINY_ARM, push)[0].y, station(TINY_ARM, push))
    print(f"\n{_row(f'push {push:g}: station {TINY_ARM:g} kg arms - massless', effect)}"
          f"\n{_row(f'push {push:g}: MuJoCo - station, both {TINY_ARM:g} kg', vs_tiny)}")
    assert np.all(effect < 0.1 * TOL)
    assert np.all(vs_tiny < TOL)


def test_arm_axial_inertia_is_immaterial():
    base, _ = mujoco_run(ARM, PUSHES[-1])
    rod = _arm(_setup()[0], ARM)
    other, _ = mujoco_run(ARM, PUSHES[-1], axial=0.25 * rod.inertia)
    worst = _worst(other.y, base.y)
    print(f"\n{_row('arms 15 kg, push 8: axial inertia / 4', worst)}")
    assert np.all(worst < 0.1 * TOL)


def test_mujoco_discretization_is_converged():
    base, _ = mujoco_run(ARM, PUSHES[-1])
    fine, wall = mujoco_run(ARM, PUSHES[-1], settings=mj.Settings(timestep=mj.Settings().timestep / 2))
    worst = _worst(fine.y, base.y)
    print(f"\n{_row('arms 15 kg, push 8: MuJoCo h/2 - h', worst)}  (h/2: {wall:.2f} s)")
    assert np.all(worst < 0.01 * TOL)


def test_comparison_is_sensitive():
    arms = _worst(mujoco_run(ARM, 1.0)[0].y, station(0.0, 1.0))
    length = _worst(mujoco_run(TINY_ARM, 1.0)[0].y, station(0.0, 1.0, dR=1e-3))
    print(f"\n{_row('push 1: MuJoCo 15 kg arms - station massless', arms)}"
          f"\n{_row('push 1: MuJoCo massless - station R_o + 1 mm', length)}")
    assert arms.max() > 500 * TOL
    assert length.max() > 10 * TOL
    # the inertia tensor's conventions: a product of inertia of the other sign, the roll inertia
    rig, values, _ = _setup()
    run = mujoco_run(ARM, PUSHES[-1])[0]
    for key, value, least in (("Ixz_B", -values["Ixz_B"], 100), ("Ixy_B", -values["Ixy_B"], 100),
                              ("Ix_B", values["Ix_B"] - 100.0, 100)):
        v = _pushed(values, PUSHES[-1]) | {key: value}
        _, _, y = exact_motion(rig, v, SECONDS, arm_mass=ARM, fc=forcing_vector(), fine_rate=RATE)
        worst = _worst(run.y, y)
        print(_row(f"push 8: MuJoCo - station with {key} = {value:g}", worst))
        assert worst.max() > least * TOL
