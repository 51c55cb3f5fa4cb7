"""Swings simulated with the rig's exact physics and named effects, through the instrument chain.

The body moves by the exact equations of station.model.exact (the derived Lagrangian of the
aircraft on two pinned arms, constraints solved exactly, no truncation), integrated by the
classical fourth-order Runge-Kutta method on a fine grid (SUBSTEPS steps per 1/fine_rate; against
DOP853 at rtol 1e-12 the difference is below 1e-4 of the resolution, tests/test_exact.py). The
exact IMU outputs pass the Bessel anti-aliasing filter, are sampled, scaled, biased, noised and
quantised as by station.simulation.simulate. Effects, by the names the diagnosis uses for its
hypotheses (station.diagnosis), change the physics, the instrument or what the rig file says:

    arm-dynamics=M        each arm a pinned rod of M kg (default: the rig file's arm_mass), c.g. and
                          inertia from the rig file or a uniform rod's
    lateral-friction=MU   Coulomb friction in the lateral hinges, Q_tau = -R_o MU tanh(tau'/eps) [m/s^2]
    viscous-damping=C     linear damping beside eq. (4): c_X = c_Y = C, c_N = C Iz/m, c_M = C Iy/m [1/s]
    gyro-scale=F          gyro outputs times F (all three; CH:F[,CH:F] per channel, CH in p q r)
    accel-scale=F         accelerometer outputs times F (ax ay az likewise)
    time-offset=DT        the accelerometers' filter delay exceeds the gyros' by DT [s]
    filter-delay=DT       every channel's filter delay exceeds the rig file's by DT [s] (a common
                          shift of time: not observable, it is a change of the initial state)
    accel-bias=B          accelerometer biases B [m/s^2] (all three, or CH:B per channel)
    clock-rate=K          the device clock runs fast by the fraction K (its times are (1 + K) t)
    pendulum-length=F     the rig file's pendulum length is (1 + F) times the true one [-]

The truth (station.simulation.Truth) gives the linear variant's parameter names; the exact physics
also reads Ix_B, Ixy_B, Ixz_B (roll inertia, entering only at higher order; defaults: Iz_B - Iy_B,
as for a flat body, and 0), and ignores R_l (ball hinges: the lateral sway's length is R_o).
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numba
import numpy as np

from .. import frames
from ..constants import G0
from ..errors import StationError
from ..model.equations import DAMPING
from ..model.exact import N_FORCING, arm_ratios, forcing_vector, observe_states, rhs
from ..rig import Rig
from ..series import ImuSeries
from . import instrument
from .simulate import Truth

SUBSTEPS = 4
"""Runge-Kutta steps per fine sample (1/fine_rate)."""

GYRO, ACCEL = ("p", "q", "r"), ("ax", "ay", "az")


@dataclass(frozen=True)
class EffectSpec:
    """A simulated effect: its name, the unit of its value, its value when none is given (None:
    a value is required), and what it does."""

    name: str
    unit: str
    default: float | None
    description: str
    per_channel: tuple[str, ...] = ()


EFFECTS: dict[str, EffectSpec] = {e.name: e for e in (
    EffectSpec("arm-dynamics", "kg", None, "each arm a pinned rod of this mass (default: the rig file's arm_mass)"),
    EffectSpec("lateral-friction", "m/s^2", 2e-4, "Coulomb friction in the lateral hinges"),
    EffectSpec("viscous-damping", "1/s", 5e-3, "linear damping rate beside the quadratic law (4)"),
    EffectSpec("gyro-scale", "-", None, "gyro outputs times this factor", GYRO),
    EffectSpec("accel-scale", "-", None, "accelerometer outputs times this factor", ACCEL),
    EffectSpec("time-offset", "s", 0.02, "accelerometers delayed by this much more than the gyros"),
    EffectSpec("filter-delay", "s", 0.02, "every channel's filter delay longer than the rig file's by this"),
    EffectSpec("accel-bias", "m/s^2", None, "accelerometer biases", ACCEL),
    EffectSpec("clock-rate", "-", 0.02, "the device clock runs fast by this fraction"),
    EffectSpec("pendulum-length", "-", 0.1, "the rig file's pendulum length is (1 + this) times the true one"),
)}


def parse_effect(spec: str) -> tuple[str, dict[str, float] | float | None]:
    """One `--effect NAME[=VALUE]` or `NAME=CH:VALUE[,CH:VALUE]` as (name, value); StationError if bad."""
    name, eq, rest = spec.partition("=")
    name = name.strip()
    if name not in EFFECTS:
        raise StationError(f"--effect {spec}: unknown effect {name!r} (expected one of: {', '.join(EFFECTS)})")
    eff = EFFECTS[name]
    if not eq:
        if eff.default is None and name != "arm-dynamics":
            raise StationError(f"--effect {spec}: {name} needs a value [{eff.unit}], e.g. {name}=1.01")
        return name, None
    try:
        if ":" in rest:
            if not eff.per_channel:
                raise StationError(f"--effect {spec}: {name} takes one value [{eff.unit}], not per channel")
            out = {}
            for part in rest.split(","):
                ch, _, v = part.partition(":")
                ch = ch.strip()
                if ch not in eff.per_channel:
                    raise StationError(f"--effect {spec}: unknown channel {ch!r} for {name} "
                                       f"(expected one of: {', '.join(eff.per_channel)})")
                out[ch] = float(v)
            return name, out
        return name, float(rest)
    except ValueError:
        raise StationError(f"--effect {spec}: expected a number [{eff.unit}] after '=', found {rest!r}") from None


@numba.njit(cache=True)
def _integrate(s0, p, fc, h, n):
    """RK4 from s0 for n steps of h (negative: backwards); the states at every step (n + 1, 8)."""
    out = np.empty((n + 1, 8))
    s = s0.copy()
    out[0] = s
    for k in range(n):
        k1 = rhs(s, p, fc)
        k2 = rhs(s + 0.5 * h * k1, p, fc)
        k3 = rhs(s + 0.5 * h * k2, p, fc)
        k4 = rhs(s + h * k3, p, fc)
        s = s + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        out[k + 1] = s
    return out


def _channels(value, names: tuple[str, ...], neutral: float) -> np.ndarray:
    if value is None:
        return np.full(len(names), neutral)
    if isinstance(value, dict):
        return np.array([value.get(c, neutral) for c in names])
    return np.full(len(names), float(value))


def exact_parameters(rig: Rig, values: Mapping[str, float], *, R_o: float | None = None,
                     arm_mass: float | None = 0.0) -> np.ndarray:
    """The parameter vector p of station.model.exact for a rig and a parameter set's values (SI).

    R_o : the true arm length [m] (default the rig file's); arm_mass : each arm [kg] (None or 0: massless)
    """
    m = rig.mass
    Ro = rig.pendulum_length if R_o is None else R_o
    Iy, Iz = values["Iy_B"], values["Iz_B"]
    mk, mg = arm_ratios(m, Ro, arm_mass, rig.arm_cg, rig.arm_inertia) if arm_mass else (0.0, 0.0)
    return np.array([Ro, rig.half_separation, values["r"], values["e"], G0,
                     values.get("Ix_B", Iz - Iy) / m, Iy / m, Iz / m, values.get("Ixy_B", 0.0) / m,
                     values.get("Ixz_B", 0.0) / m, values["Iyz_B"] / m, mk, mg,
                     values["x_M"], values["y_M"], values["z_M"]])


EFFECT_MODEL = {"arm-dynamics": "arm-dynamics", "lateral-friction": "lateral-friction",
                "viscous-damping": "viscous-damping", "gyro-scale": "gyro-scale", "accel-scale": "accel-scale",
                "time-offset": "time-offset", "accel-bias": "accel-bias", "clock-rate": "clock-rate",
                "pendulum-length": "pendulum-length"}
"""Each simulated effect and the model extension (station.model.hypotheses) that describes it;
filter-delay has none (a common delay is not observable)."""


def effect_truth(rig: Rig, truth: Truth, effects: Mapping[str, object] | None = None) -> dict[str, float]:
    """The true values, in the estimator's parameter names, of a simulation with these effects:
    the truth's values plus what each effect sets (arm_mass, mu_l, cX.., k_p.., dt_acc, bias_ax..,
    kappa_clock, R_o), for tests and benchmarks that compare estimates with the truth."""
    effects = dict(effects or {})
    values = dict(truth.values)
    m = rig.mass

    def val(name):
        v = effects.get(name)
        return EFFECTS[name].default if v is None else v

    if "arm-dynamics" in effects:
        values["arm_mass"] = rig.arm_mass if effects["arm-dynamics"] is None else float(effects["arm-dynamics"])
    if "lateral-friction" in effects:
        values["mu_l"] = float(val("lateral-friction"))
    if "viscous-damping" in effects:
        c = float(val("viscous-damping"))
        values.update(cX=values.get("cX", 0.0) + c, cY=values.get("cY", 0.0) + c,
                      cN=values.get("cN", 0.0) + c * values["Iz_B"] / m, cM=values.get("cM", 0.0) + c * values["Iy_B"] / m)
    for name, chans in (("gyro-scale", GYRO), ("accel-scale", ACCEL)):
        if name in effects:
            values.update({f"k_{c}": f - 1.0 for c, f in zip(chans, _channels(effects[name], chans, 1.0))})
    if "time-offset" in effects:
        values["dt_acc"] = float(val("time-offset"))
    if "accel-bias" in effects:
        values.update({f"bias_{c}": values.get(f"bias_{c}", 0.0) + b
                       for c, b in zip(ACCEL, _channels(effects["accel-bias"], ACCEL, 0.0))})
    if "clock-rate" in effects:
        values["kappa_clock"] = float(val("clock-rate"))
    if "pendulum-length" in effects:
        values["R_o"] = rig.pendulum_length / (1.0 + float(val("pendulum-length")))
    values["R_l"] = values["R_o"] if "R_o" in values else rig.pendulum_length   # ball hinges: R_l = R_o
    return values


def exact_motion(rig: Rig, values: Mapping[str, float], t_end: float, *, arm_mass: float = 0.0,
                 R_o: float | None = None, fc: np.ndarray | None = None, fine_rate: float = 400.0,
                 t_start: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The exact motion without the instrument: times t (K,) [s] on the fine grid from t_start to
    t_end (the initial state of `values` at t = 0), states (K, 8) [rad, rad/s] and the IMU's true
    outputs (K, 6) in F_M (no bias, filter, scale or noise) [rad/s, m/s^2].

    values : parameter values (the linear variant's names and Ix_B, Ixy_B, Ixz_B)
    arm_mass : each arm [kg] (0: massless);  R_o : the true arm length [m] (default the rig file's)
    fc : forcing coefficients (station.model.exact.N_FORCING; default: the damping in `values`)
    """
    p = exact_parameters(rig, values, R_o=R_o, arm_mass=arm_mass)
    if fc is None:
        fc = forcing_vector([values.get(n, 0.0) for n in DAMPING])
    s0 = np.array([values.get(f"{q}_0", 0.0) for q in ("sigma", "tau", "psi", "theta")]
                  + [values.get(f"{q}_dot_0", 0.0) for q in ("sigma", "tau", "psi", "theta")])
    t, states = _motion(s0, p, fc, t_start, t_end, fine_rate)
    c_mb = _c_mb(rig, values)
    return t, states, observe_states(states, p, fc, c_mb, np.zeros(6))


def _motion(s0, p, fc, t_start, t_end, fine_rate):
    """(t, states) on the fine grid from t_start <= 0 to t_end, from s0 at t = 0."""
    hf = 1.0 / fine_rate
    n_back = int(np.ceil(-t_start * fine_rate))
    n_fwd = int(np.ceil(t_end * fine_rate))
    with np.errstate(all="raise"):
        try:
            back = _integrate(s0, p, fc, -hf / SUBSTEPS, n_back * SUBSTEPS)[::SUBSTEPS]
            fwd = _integrate(s0, p, fc, hf / SUBSTEPS, n_fwd * SUBSTEPS)[::SUBSTEPS]
        except FloatingPointError:
            raise StationError("exact simulation diverged: the push is too large for the rig") from None
    t = np.concatenate([-np.arange(n_back + 1)[::-1] * hf, np.arange(1, n_fwd + 1) * hf])
    states = np.concatenate([back[::-1], fwd[1:]])
    if not np.all(np.isfinite(states)):
        raise StationError("exact simulation diverged: the push is too large for the rig")
    return t, states


def _c_mb(rig: Rig, values: Mapping[str, float]) -> np.ndarray:
    """C_MB: the truth's small rotation rho applied to the rig file's nominal IMU orientation."""
    rho = np.array([values.get(k, 0.0) for k in ("rho_x_M", "rho_y_M", "rho_z_M")])
    return np.ascontiguousarray(frames.small_rotation(rho) @ frames.dcm_from_euler(*np.radians(rig.imu_orientation_deg)))


def simulate_exact(rig: Rig, truth: Truth, effects: Mapping[str, object] | None = None,
                   seed: int | None = None, seconds: float | None = None, push: float = 1.0,
                   pre_roll: float = 3.0, fine_rate: float = 400.0, jitter: float = 0.0) -> ImuSeries:
    """A measured swing of the exact physics with the named effects (see the module docstring).

    rig : the rig file as the user wrote it (effects may make the truth differ from it)
    truth : parameter values (the linear variant's names, plus Ix_B, Ixy_B, Ixz_B) and settings
    effects : {name: value or None (its default) or {channel: value}}, names of EFFECTS
    push : the initial state times this factor (the push's amplitude)
    jitter : standard deviation of the sampling instants about their nominal times [s] (a radio log's
        irregular sampling: the samples are then taken by cubic interpolation of the fine filtered
        signal, at their actual instants, which the timestamps give)
    Returns an ImuSeries with t the station's sample times [s] (the rig file's filter delay removed).
    """
    effects = dict(effects or {})
    unknown = set(effects) - set(EFFECTS)
    if unknown:
        raise StationError(f"unknown effect(s) {sorted(unknown)} (expected: {', '.join(EFFECTS)})")

    def val(name):
        v = effects.get(name)
        return EFFECTS[name].default if v is None else v

    seconds = truth.seconds if seconds is None else seconds
    seed = truth.seed if seed is None else seed
    values = dict(truth.values)
    R_true = rig.pendulum_length / (1.0 + val("pendulum-length")) if "pendulum-length" in effects else None
    arm = (rig.arm_mass if effects.get("arm-dynamics") is None else float(effects["arm-dynamics"])) \
        if "arm-dynamics" in effects else 0.0
    if "arm-dynamics" in effects and not arm:
        raise StationError("arm-dynamics: give the arm mass (arm-dynamics=KG) or an arm_mass in the rig file")
    p = exact_parameters(rig, values, R_o=R_true, arm_mass=arm)
    fc = forcing_vector([values.get(n, 0.0) for n in DAMPING])
    if "viscous-damping" in effects:
        c = float(val("viscous-damping"))
        fc[DAMPING.index("cX")] += c
        fc[DAMPING.index("cY")] += c
        fc[DAMPING.index("cN")] += c * p[7]
        fc[DAMPING.index("cM")] += c * p[6]
    if "lateral-friction" in effects:
        fc[8] = float(val("lateral-friction"))
    s0 = push * np.array([values.get(f"{q}_0", 0.0) for q in ("sigma", "tau", "psi", "theta")]
                         + [values.get(f"{q}_dot_0", 0.0) for q in ("sigma", "tau", "psi", "theta")])

    delay = rig.filter_delay + (float(val("filter-delay")) if "filter-delay" in effects else 0.0)
    acc_delay = delay + (float(val("time-offset")) if "time-offset" in effects else 0.0)
    clock = 1.0 + (float(val("clock-rate")) if "clock-rate" in effects else 0.0)
    n = int(round(seconds * truth.rate))
    t_sample = np.arange(n) / truth.rate + rig.filter_delay   # acquisition instants, true time [s]
    if jitter:
        step = 1.0 / truth.rate
        t_sample = t_sample + np.clip(np.random.default_rng(seed + 7919).normal(0, jitter, n), -0.45 * step, 0.45 * step)
    t_fine, states = _motion(s0, p, fc, -pre_roll, t_sample[-1] + 2.0 / fine_rate, fine_rate)
    c_mb = _c_mb(rig, values)
    bias = np.array([values.get(f"bias_{c}", 0.0) for c in GYRO + ACCEL])
    if "accel-bias" in effects:
        bias[3:] += _channels(effects["accel-bias"], ACCEL, 0.0)
    y_fine = observe_states(states, p, fc, np.ascontiguousarray(c_mb), np.zeros(6))
    y_filt = np.empty_like(y_fine)
    y_filt[:, :3] = instrument.apply_filter(t_fine, y_fine[:, :3], delay)
    y_filt[:, 3:] = instrument.apply_filter(t_fine, y_fine[:, 3:], acc_delay)
    if jitter:
        from scipy.interpolate import CubicSpline
        y = CubicSpline(t_fine, y_filt, axis=0)(t_sample)
    else:
        k = np.rint((t_sample - t_fine[0]) * fine_rate).astype(int)
        y = y_filt[k]
    y[:, :3] *= _channels(effects.get("gyro-scale"), GYRO, 1.0)
    y[:, 3:] *= _channels(effects.get("accel-scale"), ACCEL, 1.0)
    rng = np.random.default_rng(seed)
    y = instrument.measure(y, np.asarray(rig.resolution), rng, truth.noise_scale, bias=bias)
    t_acq = t_sample * clock
    t = np.arange(n) / truth.rate if clock == 1.0 and not jitter else t_acq - rig.filter_delay
    meta = {"source": "simulation", "physics": "exact", "seed": str(seed),
            "effects": ",".join(f"{k}={v}" for k, v in effects.items())}
    return ImuSeries(t, y, t_acq, meta)
