"""Simulated swings: integrate a model variant and pass it through the instrument chain (pure: no files).

The truth trajectory is integrated independently of the estimator's discretisation (scipy's DOP853,
rtol 1e-11) from the initial state at t = 0 (the first sample's physical time), backwards over a
pre-roll so that the anti-aliasing filter is settled at the first sample, and forwards to the end.
Outputs follow the variant's output equation (6) on a fine grid (400 /s), are filtered by the
fourth-order Bessel filter, taken at the acquisition times t_acq = t + filter_delay, and measured
(biases, white noise, quantisation at the rig's resolutions).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.integrate

from ..errors import StationError
from ..model import get_variant
from ..params import ParameterSet
from ..rig import Rig
from ..series import ImuSeries
from . import instrument


@dataclass(frozen=True)
class Truth:
    """A simulation's truth: every parameter value (SI, rad) and the simulation settings."""

    values: dict[str, float]
    seconds: float = 30.0
    rate: float = 20.0
    seed: int = 0
    noise_scale: float = 1.0
    model: str = "linear"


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
    traj = model.trajectory(truth_parameters(rig, truth).values(), rig)

    delay = rig.filter_delay
    n = int(round(seconds * truth.rate))
    t_phys = np.arange(n) / truth.rate
    t_end = t_phys[-1] + delay + 1.0 / fine_rate
    n_back = int(np.ceil(pre_roll * fine_rate))
    n_fwd = int(np.ceil(t_end * fine_rate)) + 1
    t_back = -np.arange(n_back + 1)[::-1] / fine_rate
    t_fwd = np.arange(n_fwd) / fine_rate
    opts = dict(method="DOP853", rtol=1e-11, atol=1e-14)
    back = scipy.integrate.solve_ivp(traj.rhs, (0.0, t_back[0]), traj.x0, t_eval=t_back[::-1], **opts)
    fwd = scipy.integrate.solve_ivp(traj.rhs, (0.0, t_fwd[-1]), traj.x0, t_eval=t_fwd, **opts)
    t_fine = np.concatenate([t_back, t_fwd[1:]])
    x_fine = np.concatenate([back.y[:, ::-1], fwd.y[:, 1:]], axis=1).T
    y_fine = traj.observe(x_fine)
    y_filt = instrument.apply_filter(t_fine, y_fine, delay)
    t_acq = t_phys + delay
    k = np.rint((t_acq - t_fine[0]) * fine_rate).astype(int)
    rng = np.random.default_rng(seed)
    y = instrument.measure(y_filt[k], np.asarray(rig.resolution), rng, truth.noise_scale)
    meta = {"source": "simulation", "model": truth.model, "seed": str(seed)}
    return ImuSeries(t_phys, y, t_acq, meta)
