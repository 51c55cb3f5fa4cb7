"""Fitting what a user asks for: a swing of a record, a time window, status overrides (pure: arrays in).

`fit_swing` is the one function behind `station fit`, the real-data tests and the docs: it selects
the part of the record to fit (`select`), applies --free/--fix status overrides to the variant's
default parameters, finds start values and fits.
"""
from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import StationError
from ..model import get_variant
from ..params import FIXED, FREE, ParameterSet
from ..rig import Rig
from ..series import CHANNELS, ImuSeries
from ..swings import detect_swings
from .problem import check_series
from .result import FitResult, Iteration
from .solver import FitOptions
from .fitting import fit
from .start import start_parameters


@dataclass(frozen=True)
class Selection:
    """The part of a record that is fitted.

    series : the samples selected (the record's own time axis) [s]
    swing : index of the detected swing selected (None: a window or the whole record)
    swings_found : how many swings the detector found (None if it was not run)
    note : a plain-language remark for the user (e.g. the record holds several swings), or None
    """

    series: ImuSeries
    swing: int | None = None
    swings_found: int | None = None
    note: str | None = None


MISMATCH_RATIO = 3.0
"""A channel whose residual RMS exceeds this many resolutions is not explained by the model: white
noise of one resolution plus quantisation gives ~1.05, the linear model on an ordinary push ~30,
a deg/s log declared rad/s ~1000."""


@dataclass(frozen=True)
class Mismatch:
    """The channel whose residuals the model explains worst: RMS [its unit], resolution, their ratio."""

    channel: str
    rms: float
    resolution: float
    ratio: float
    limit: float = MISMATCH_RATIO

    def text(self) -> str:
        return (f"the model does not explain the data: the {self.channel} residual is {self.ratio:.1f} times "
                f"its resolution (more than {self.limit:g})")


def mismatch(result: FitResult, rig: Rig, limit: float = MISMATCH_RATIO) -> Mismatch | None:
    """The worst channel if its residual RMS exceeds `limit` resolutions, else None."""
    worst = None
    for j, c in enumerate(CHANNELS):
        rms = result.residual_rms.get(c, float("nan"))
        if not np.isfinite(rms):
            continue
        ratio = rms / rig.resolution[j]
        if ratio > limit and (worst is None or ratio > worst.ratio):
            worst = Mismatch(c, float(rms), float(rig.resolution[j]), float(ratio), limit)
    return worst


def default_model(rig: Rig) -> str:
    """The model `station fit` uses unless told otherwise: the exact nonlinear kinematics (an
    ordinary push already biases the linear model by many sigma), and the pendulum arms' dynamics
    when the rig file gives their mass. `linear` is the paper's base model."""
    name = "linear+nonlinear-kinematics"
    if rig.arm_mass:
        name += "+arm-dynamics"
    return name


def select(series: ImuSeries, t_from: float | None = None, t_to: float | None = None,
           swing: int | None = None, marks: Iterable[float] = (), where: str = "the record") -> Selection:
    """The samples to fit: the K-th detected swing (`swing`), a window [t_from, t_to] [s], or both
    (the window within the swing). With neither, the swing the detector finds in the record (the
    first of several, with a note), so that a whole log (handling, the push, the decay) fits as it
    is; the whole record when no swing is found or the swing is the whole record.

    marks : sample times [s] at which Enter ended swings live (from the recording's fits)
    where : the record's name, for messages
    """
    found = None
    note = None
    if swing is not None or (t_from is None and t_to is None):
        swings = detect_swings(series, marks=marks)
        found = len(swings)
        if swing is not None:
            if swing >= len(swings):
                raise StationError(f"{where}: no swing {swing} (found {len(swings)} swing(s))")
        elif swings and not (len(swings) == 1 and swings[0].t_start <= series.t[0]
                             and swings[0].t_end >= series.t[-1]):
            swing = 0
            sw = swings[0]
            others = f"; it holds {len(swings)} swings (--swing K fits another)" if len(swings) > 1 else ""
            note = (f"fitting the swing found in {where} at {sw.t_start:.2f} - {sw.t_end:.2f} s "
                    f"({sw.reason}){others}; --from/--to choose another part")
        if swing is not None:
            sw = swings[swing]
            t_from = sw.t_start if t_from is None else max(t_from, sw.t_start)
            t_to = sw.t_end if t_to is None else min(t_to, sw.t_end)
    return Selection(series.window(t_from, t_to), swing, found, note)


def with_overrides(ps: ParameterSet, free: Sequence[str] = (), fix: Sequence[str] = (),
                   fix_reason: str = "fixed on the command line") -> ParameterSet:
    """ps with the named parameters freed, then the named ones fixed (StationError for unknown names)."""
    for name in free:
        if name not in ps:
            raise StationError(f"--free {name}: no such parameter (expected one of: {', '.join(ps.names())})")
        ps = ps.with_status(name, FREE)
    for name in fix:
        if name not in ps:
            raise StationError(f"--fix {name}: no such parameter (expected one of: {', '.join(ps.names())})")
        ps = ps.with_status(name, FIXED, fix_reason)
    return ps


def fit_swing(series: ImuSeries, rig: Rig, *, model: str | None = None, free: Sequence[str] = (),
              fix: Sequence[str] = (), fix_reason: str = "fixed on the command line",
              t_from: float | None = None, t_to: float | None = None, swing: int | None = None,
              marks: Iterable[float] = (), where: str = "the record", options: FitOptions | None = None,
              progress: Callable[[Iteration], None] | None = None,
              on_selected: Callable[[Selection], None] | None = None) -> tuple[Selection, FitResult]:
    """Select (see `select`), apply status overrides, start and fit one swing.

    model : a variant name (default: `default_model(rig)`);  free, fix : parameter names to free /
        to fix at their start value
    on_selected : called with the selection before the fit starts (the CLI says what it fits)
    Returns the selection and the FitResult.
    """
    model = model or default_model(rig)
    sel = select(series, t_from, t_to, swing, marks, where)
    if on_selected is not None:
        on_selected(sel)
    data = sel.series
    check_series(data)
    ps = None
    if free or fix:
        mdl = get_variant(model)
        ps = start_parameters(mdl, rig, data, params=with_overrides(mdl.default_parameters(rig), free, fix,
                                                                     fix_reason))
    return sel, fit(data, rig, model=model, params=ps, options=options, progress=progress)
