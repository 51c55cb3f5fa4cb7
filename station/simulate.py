"""Simulated swings: integrate a model variant and pass it through the instrument chain.

The truth trajectory is integrated independently of the estimator's discretisation (scipy's DOP853,
rtol 1e-11) from the initial state at t = 0 (the first sample's physical time), backwards over a
pre-roll so that the anti-aliasing filter is settled at the first sample, and forwards to the end.
Outputs follow the variant's output equation (6) on a fine grid (400 /s), are filtered by the
fourth-order Bessel filter, taken at the acquisition times t_acq = t + filter_delay, and measured
(biases, white noise, quantisation at the rig's resolutions).
"""
from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.integrate

from . import instrument
from .errors import StationError
from .model.variants import batch, damping_forces, get_variant
from .params import ParameterSet
from .rig import Rig
from .series import ImuSeries

PRESETS_DIR = Path(__file__).parent / "presets"


@dataclass(frozen=True)
class Truth:
    """A simulation's truth: every parameter value (SI, rad) and the simulation settings."""

    values: dict[str, float]
    seconds: float = 30.0
    rate: float = 20.0
    seed: int = 0
    noise_scale: float = 1.0
    model: str = "linear"


def load_truth(path: str | Path) -> Truth:
    """Read a truth TOML file: [parameters] NAME = value (SI, rad), [simulation] seconds, rate, seed, noise_scale."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise StationError(f"{path}: truth file not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise StationError(f"{path}: not valid TOML: {exc}") from None
    unknown = set(data) - {"parameters", "simulation"}
    if unknown:
        raise StationError(f"{path}: unknown table(s) {sorted(unknown)} (expected [parameters], [simulation])")
    sim = data.get("simulation", {})
    allowed = {"seconds", "rate", "seed", "noise_scale", "model"}
    if set(sim) - allowed:
        raise StationError(f"{path}: unknown key(s) in [simulation]: {sorted(set(sim) - allowed)}")
    values = {}
    for k, v in data.get("parameters", {}).items():
        if not isinstance(v, (int, float)) or isinstance(v, bool):
            raise StationError(f"{path}: [parameters] {k} must be a number, found {v!r}")
        values[k] = float(v)
    return Truth(values, **sim)


def truth_parameters(rig: Rig, truth: Truth) -> ParameterSet:
    """The variant's parameter set with the truth values filled in (unknown names are an error)."""
    model = get_variant(truth.model)
    ps = model.default_parameters(rig)
    unknown = set(truth.values) - set(ps.names())
    if unknown:
        raise StationError(f"truth: unknown parameter(s) {sorted(unknown)} for model {truth.model!r}")
    return ps.with_values(truth.values)


def simulate(rig: Rig, truth: Truth, seed: int | None = None, seconds: float | None = None,
             pre_roll: float = 3.0, fine_rate: float = 400.0) -> ImuSeries:
    """A measured swing: ImuSeries with t the physical sample times [s], from 0, and t_acq = t + delay."""
    model = get_variant(truth.model)
    seconds = truth.seconds if seconds is None else seconds
    seed = truth.seed if seed is None else seed
    v = batch(truth_parameters(rig, truth).values())
    sy = model.system(v, rig)
    F, Gm, jac, dc = (np.real(a[0]) for a in (sy.F, sy.Gm, sy.jac, sy.dc))
    x0 = np.real(sy.x0[0])

    def rhs(_t, x):
        w = damping_forces(x[None, None, :], jac[None], dc[None])[0, 0]
        return F @ x + Gm @ w

    delay = rig.filter_delay
    n = int(round(seconds * truth.rate))
    t_phys = np.arange(n) / truth.rate
    t_end = t_phys[-1] + delay + 1.0 / fine_rate
    n_back = int(np.ceil(pre_roll * fine_rate))
    n_fwd = int(np.ceil(t_end * fine_rate)) + 1
    t_back = -np.arange(n_back + 1)[::-1] / fine_rate
    t_fwd = np.arange(n_fwd) / fine_rate
    opts = dict(method="DOP853", rtol=1e-11, atol=1e-14)
    back = scipy.integrate.solve_ivp(rhs, (0.0, t_back[0]), x0, t_eval=t_back[::-1], **opts)
    fwd = scipy.integrate.solve_ivp(rhs, (0.0, t_fwd[-1]), x0, t_eval=t_fwd, **opts)
    t_fine = np.concatenate([t_back, t_fwd[1:]])
    x_fine = np.concatenate([back.y[:, ::-1], fwd.y[:, 1:]], axis=1).T
    y_fine = np.real(model.observe(v, sy, x_fine[None].astype(np.complex128), rig)[0])
    y_filt = instrument.apply_filter(t_fine, y_fine, delay)
    t_acq = t_phys + delay
    k = np.rint((t_acq - t_fine[0]) * fine_rate).astype(int)
    rng = np.random.default_rng(seed)
    y = instrument.measure(y_filt[k], np.asarray(rig.resolution), rng, truth.noise_scale)
    meta = {"source": "simulation", "model": truth.model, "seed": str(seed)}
    return ImuSeries(t_phys, y, t_acq, meta)


def preset_truth(name: str = "beaver") -> Truth:
    """The truth of a built-in preset (station/presets/<name>-truth.toml)."""
    path = PRESETS_DIR / f"{name}-truth.toml"
    if not path.exists():
        names = sorted(p.name.removesuffix("-truth.toml") for p in PRESETS_DIR.glob("*-truth.toml"))
        raise StationError(f"unknown preset {name!r} (expected one of: {', '.join(names)})")
    return load_truth(path)


def simulate_preset(name: str = "beaver", seconds: float = 30.0, seed: int = 0) -> tuple[Rig, ImuSeries]:
    """The built-in preset's rig and a simulated swing of `seconds` [s] with noise seed `seed`."""
    from .rig import load_preset
    rig = load_preset(name)
    return rig, simulate(rig, preset_truth(name), seed=seed, seconds=seconds)
