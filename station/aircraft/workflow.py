"""From swings to the aircraft: fit, convert, and refit with the roll inertia the conversion gives.

The exact model (station.model.hypotheses.nonlinear_kinematics) reads the swing's roll inertia
Ix_B, Ixy_B, Ixz_B at third order; a single swing does not determine them, and the default holds
the flat-body values (Ix_B = Iz_B - Iy_B, Ixy_B = Ixz_B = 0). Where the aircraft hangs yawed, its
F_B roll inertia is far from that (yawed 90 deg, Ix_B is the aircraft's Iy), and holding the flat
body biases r and Iy_B by 2-3 sigma (measured on the simulated Beaver, docs/aircraft-inertia.md).
The conversion determines the whole tensor, so:

    pass 1: fit every swing with the default model (flat-body roll terms); convert (eqs. 9-10)
    pass k: the roll terms of every swing from pass k-1's tensor (conversion.roll_terms, with the
            test weights on: what actually hung), fixed at those values; refit; convert

Two passes suffice (the terms enter at third order: the second pass moves the tensor by a small
fraction of a sigma). Swings read from saved fits are not refitted. Pure: arrays in.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

from ..estimation import FitResult, check_series, default_model, fit, select
from ..estimation.budget import Budget, consider
from ..errors import StationError
from ..model import get_variant
from ..estimation.start import start_parameters
from ..rig import Rig
from ..series import ImuSeries
from .conversion import ROLL_TERMS, SwingEstimate, roll_terms
from .setup import AircraftSetup, LoadCondition, load_conditions
from .swing import from_fit


ATTITUDE_WARNING_DEG = 2.0
"""[deg] an estimated attitude this far from the recording's stated one is noted (a wrong attachment)."""


@dataclass(frozen=True)
class SwingInput:
    """One swing to convert: its samples and rig, or a saved estimate (not refitted).

    name, load_condition, attachment : labels;  nominal_deg : (pitch, yaw) stated [deg]
    series, rig : the record and its rig file;  saved : an estimate read from saved fits, or None
    """

    name: str
    load_condition: str
    attachment: str
    rig: Rig
    series: ImuSeries | None = None
    saved: SwingEstimate | None = None
    nominal_deg: tuple[float | None, float | None] = (None, None)


def fit_one(item: SwingInput, roll: dict[str, float] | None = None,
            budget: Callable[[FitResult, Rig], Budget | None] | None = None) -> tuple[SwingEstimate, FitResult]:
    """Fit one swing (the detected swing, default model), the roll terms fixed at `roll` if given."""
    sel = select(item.series, where=item.name)
    data = sel.series
    check_series(data)
    model = default_model(item.rig)
    ps = None
    if roll:
        mdl = get_variant(model)
        base = mdl.default_parameters(item.rig)
        ps = start_parameters(mdl, item.rig, data, params=base.with_values({k: v for k, v in roll.items() if k in base}))
    result = fit(data, item.rig, model=model, params=ps)
    if not result.converged:
        raise StationError(f"{item.name}: the fit did not converge ({result.reason}); see `station fit {item.name}`")
    b = budget(result, item.rig) if budget is not None else _budget(result, item.rig)
    return from_fit(result, item.rig, name=item.name, load_condition=item.load_condition,
                    attachment=item.attachment, budget=b, nominal_deg=item.nominal_deg), result


def _budget(result: FitResult, rig: Rig) -> Budget | None:
    try:
        return consider(result, rig)
    except StationError:
        return None


@dataclass(frozen=True)
class Outcome:
    """What aircraft_inertia returns: every load condition's result, the last pass's swing estimates
    and fits (None for a saved estimate), in the order of the items, and notes for the user."""

    results: dict[str, LoadCondition]
    estimates: list[SwingEstimate]
    fits: list[FitResult | None]
    notes: list[str]


def aircraft_inertia(items: Sequence[SwingInput], setup: AircraftSetup, passes: int = 2,
                     remove_added_air: bool = False, progress: Callable[[str], None] | None = None) -> Outcome:
    """Every load condition's aircraft from the swings (module docstring)."""
    if passes < 1:
        raise StationError(f"passes must be >= 1, found {passes}")
    notes: list[str] = []
    estimates: list[SwingEstimate] = []
    fits: list[FitResult | None] = []
    for it in items:
        if it.saved is None and progress:
            progress(f"fitting {it.name} (pass 1)")
        est, res = (it.saved, None) if it.saved is not None else fit_one(it)
        estimates.append(est)
        fits.append(res)
    results = load_conditions(estimates, setup, remove_added_air)
    for k in range(2, passes + 1):
        changed = False
        for i, it in enumerate(items):
            if it.saved is not None:
                continue
            lc = results[it.load_condition].raw
            x = [lc.inertia[n].value for n in lc.inertia]
            if any(v is None for v in x):
                notes.append(f"{it.name}: the tensor is not determined; its roll terms stay flat-body")
                continue
            att = next(a for a in setup.attachments if a.name == it.attachment)
            h = setup.hanging(att, it.load_condition, False)
            roll = roll_terms(x, estimates[i].vector(), estimates[i].c_nominal, h.origin, estimates[i].mass,
                              h.removed)
            if progress:
                progress(f"fitting {it.name} (pass {k}: " + ", ".join(f"{n} {roll[n]:.0f}" for n in ROLL_TERMS)
                         + " kg m^2)")
            estimates[i], fits[i] = fit_one(it, roll)
            changed = True
        if not changed:
            break
        results = load_conditions(estimates, setup, remove_added_air)
    for it, lcr in ((it, results[it.load_condition].corrected) for it in items):
        sw = next((s for s in lcr.swings if s.name == it.name), None)
        pitch, yaw = it.nominal_deg
        if sw is None:
            continue
        d_pitch = None if pitch is None else abs(sw.attitude_deg[1] - pitch)
        d_yaw = None if yaw is None else abs((sw.attitude_deg[0] - yaw + 180.0) % 360.0 - 180.0)
        if (d_pitch or 0.0) > ATTITUDE_WARNING_DEG or (d_yaw or 0.0) > ATTITUDE_WARNING_DEG:
            notes.append(f"{it.name}: the estimated attitude (pitch {sw.attitude_deg[1]:.2f}, yaw "
                         f"{sw.attitude_deg[0]:.2f} deg) is more than {ATTITUDE_WARNING_DEG:g} deg from the stated "
                         f"one (pitch {pitch if pitch is not None else '-'}, yaw {yaw if yaw is not None else '-'} "
                         "deg): check the recording's attitude and the rig file's IMU orientation")
    if passes > 1 and any(it.saved is None for it in items):
        notes.append(f"the swings were refitted with the roll inertia (dIx_B, Ixy_B, Ixz_B in F_B) of the "
                     f"converted tensor ({passes} passes; docs/aircraft-inertia.md)")
    return Outcome(results, estimates, fits, notes)
