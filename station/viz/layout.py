"""The Rerun viewer layout (blueprint) and the entity paths of the station's signals.

One view per unit family: rates [rad/s] and specific forces [m/s^2] never share an axis, nor do the
convergence's cost [nats] and step [sigma], nor two parameters of different units. A time-series view
plots against the timeline picked in the time panel, so the views are grouped in tabs by timeline:

    live                     time        signals (rates; ax, ay; az), swing amplitude, state and log;
                                         once the swing coach spoke: its predicted sigma [%] and the
                                         modes' relative excitation [-]
    fit k                    time        model over measurement (rates; ax, ay; az) with its band,
                                         residuals (rates, forces), the rig in 3-D, estimates
    fit k: convergence       iteration   cost, step, every parameter's (value - final) / sigma
    fit k: parameters        iteration   each free parameter on its own plot, in its unit
    fit k: autocorrelation   lag         residual autocorrelation (rates, forces) and its 95 % band
    diagnosis k              frequency   residual spectra before and after the diagnosis (rates, forces)
"""
from __future__ import annotations

from collections.abc import Sequence

from ..series import CHANNEL_UNITS, CHANNELS

_GROUP = {"p": "rates", "q": "rates", "r": "rates", "ax": "forces", "ay": "forces", "az": "forces"}
SIGNAL_ENTITIES: dict[str, str] = {ch: f"signals/{_GROUP[ch]}/{ch}" for ch in CHANNELS}
"""Entity path of each live IMU channel."""
RATES: tuple[str, ...] = tuple(ch for ch in CHANNELS if _GROUP[ch] == "rates")
FORCES: tuple[str, ...] = tuple(ch for ch in CHANNELS if _GROUP[ch] == "forces")
FAMILIES: dict[str, tuple[tuple[str, ...], str]] = {
    "rates": (RATES, CHANNEL_UNITS[RATES[0]]),
    "specific forces": (FORCES, CHANNEL_UNITS[FORCES[0]]),
}
"""Unit family name -> (channels, unit)."""
SIGNAL_VIEWS: dict[str, tuple[tuple[str, ...], str]] = {
    "rates": (RATES, CHANNEL_UNITS[RATES[0]]),
    "specific forces ax, ay": (FORCES[:2], CHANNEL_UNITS[FORCES[0]]),
    "specific force az": (FORCES[2:], CHANNEL_UNITS[FORCES[0]]),
}
"""The views of the signals (and the model over them): one unit family each, and az (about -g) apart
from ax, ay (about 0), which would be flat lines on its axis."""
SPECTRUM_VIEW_MHZ = 3000
"""The spectra's x axis opens on 0 - 3 Hz, where the rig's modes and their harmonics lie [mHz]."""
AMPLITUDE_ENTITY = "swing/amplitude"
COACH_SIGMA = "coach/sigma"     # /<name>: the swing coach's predicted relative sigma of r, Iy_B, Iz_B, Iyz_B [%]
COACH_MODE = "coach/mode"       # /<mode>: each mode's excitation relative to the most excited wanted one [-]
COACH_ADVICE = "coach/advice"   # TextLog: the coach's line (good enough, mode to push)
RIG_ENTITY = "rig"
TAB_NAMES = ("live", "fit {k}", "fit {k}: convergence", "fit {k}: parameters", "fit {k}: autocorrelation",
             "diagnosis {k}")


def coach_mode_entity(mode: str) -> str:
    """The entity of a mode's relative excitation: coach/mode/longitudinal_sway, ..."""
    return f"{COACH_MODE}/{mode.replace(' ', '_')}"


def fit_entities(k: int) -> dict[str, str]:
    """The entity paths of swing k's fit (the sink writes them, the views read them)."""
    base = f"fit/{int(k)}"
    return {
        "base": base,
        "model": f"{base}/model",                 # /<ch>
        "band": f"{base}/band",                   # /<ch>: upper and lower
        "residuals": f"{base}/residuals",         # /<ch>
        "cost": f"{base}/convergence/cost",
        "step": f"{base}/convergence/step",
        "normalised": f"{base}/convergence/normalised",   # /<name>
        "params": f"{base}/convergence/params",           # /<name>
        "acf": f"{base}/autocorrelation",         # /<ch>, /band
        "estimates": f"{base}/estimates",
        "spectrum": f"{base}/diagnosis/spectrum",  # /{before,after}/<ch>
        "diag_acf": f"{base}/diagnosis/autocorrelation",  # /{before,after}/<ch>
        "report": f"{base}/diagnosis/report",
    }


def _present(groups: dict[str, tuple[tuple[str, ...], str]], channels: Sequence[str]):
    """The groups restricted to the channels present; groups left empty are dropped."""
    out = {}
    for family, (chs, unit) in groups.items():
        kept = tuple(c for c in chs if c in channels)
        if kept:
            out[family] = (kept, unit)
    return out


def _abs(path: str) -> str:
    return "+ /" + path.lstrip("/")


def _time_range(t_span: tuple[float, float] | None):
    import rerun.blueprint as rrb

    if t_span is None:
        return None
    return rrb.VisibleTimeRange("time", start=rrb.TimeRangeBoundary.absolute(seconds=float(t_span[0])),
                                end=rrb.TimeRangeBoundary.absolute(seconds=float(t_span[1])))


def _live(channels: Sequence[str], coach: bool = False):
    import rerun.blueprint as rrb

    ru = FAMILIES["rates"][1]
    coached = [rrb.Horizontal(
        rrb.TimeSeriesView(origin=COACH_SIGMA, name="coach: predicted sigma relative to the value [%]"),
        rrb.TimeSeriesView(origin=COACH_MODE, name="coach: mode excitation relative to the most excited [-]"),
    )] if coach else []
    signals = [rrb.TimeSeriesView(origin="/", contents=[_abs(SIGNAL_ENTITIES[c]) for c in chs], name=f"{family} [{unit}]")
               for family, (chs, unit) in _present(SIGNAL_VIEWS, channels).items()]
    return rrb.Vertical(
        *signals,
        rrb.Horizontal(
            rrb.TimeSeriesView(origin=AMPLITUDE_ENTITY, name=f"swing amplitude A [{ru}]"),
            rrb.TextLogView(origin="/", contents=["+ swing/state", "+ log", f"+ {COACH_ADVICE}"],
                            name="swing state, coach and log"),
        ),
        *coached,
        name="live",
    )


def _fit_tab(k: int, t_span: tuple[float, float] | None, eye, channels: Sequence[str]):
    import rerun as rr
    import rerun.blueprint as rrb

    e = fit_entities(k)
    span = _time_range(t_span)
    views = []
    for family, (chs, unit) in _present(SIGNAL_VIEWS, channels).items():
        contents = [_abs(SIGNAL_ENTITIES[c]) for c in chs]
        contents += [_abs(f"{e['model']}/{c}") for c in chs] + [_abs(f"{e['band']}/{c}") for c in chs]
        overrides = {SIGNAL_ENTITIES[c]: rr.SeriesPoints(names=f"{c} measured [{unit}]", marker_sizes=1.5)
                     for c in chs}
        views.append(rrb.TimeSeriesView(origin="/", contents=contents, overrides=overrides, time_ranges=span,
                                        plot_legend=rrb.PlotLegend(corner="RightTop"),
                                        name=f"swing {k}: {family} [{unit}], model ± 2 sigma_noise over measured"))
    residuals = [rrb.TimeSeriesView(origin="/", contents=[_abs(f"{e['residuals']}/{c}") for c in chs],
                                    time_ranges=span, name=f"swing {k}: residuals of the {family} [{unit}]")
                 for family, (chs, unit) in _present(FAMILIES, channels).items()]
    camera = None if eye is None else rrb.EyeControls3D(position=eye[0], look_target=eye[1], eye_up=(0.0, 0.0, -1.0))
    rig = rrb.Spatial3DView(origin=RIG_ENTITY, eye_controls=camera,
                            name="rig and body, estimated motion (F_I: X fwd, Y right, Z down) [m]")
    return rrb.Horizontal(
        rrb.Vertical(*views, *residuals, row_shares=[3, 2, 2, 2, 2]),
        rrb.Vertical(rig, rrb.TextDocumentView(origin=e["estimates"], contents="+ $origin", name="estimates"),
                     row_shares=[3, 2]),
        column_shares=[3, 2],
        name=f"fit {k}",
    )


def _convergence_tab(k: int):
    import rerun.blueprint as rrb

    e = fit_entities(k)
    return rrb.Vertical(
        rrb.Horizontal(
            rrb.TimeSeriesView(origin=e["cost"], name="cost J = -log L + const [nats] (iteration)"),
            rrb.TimeSeriesView(origin=e["step"], name="largest step [sigma] (iteration)"),
        ),
        rrb.TimeSeriesView(origin=e["normalised"],
                           name="parameters: (value - final) / sigma [-] (iteration)"),
        name=f"fit {k}: convergence",
    )


def _parameters_tab(k: int, params: Sequence[tuple[str, str]]):
    import rerun.blueprint as rrb

    e = fit_entities(k)
    views = [rrb.TimeSeriesView(origin=f"{e['params']}/{name}", name=f"{name} [{unit}]") for name, unit in params]
    return rrb.Grid(*views, name=f"fit {k}: parameters")


def _autocorrelation_tab(k: int, diagnosis: bool, channels: Sequence[str]):
    import rerun.blueprint as rrb

    e = fit_entities(k)
    band = [_abs(f"{e['acf']}/band")]
    views = [rrb.TimeSeriesView(origin="/", contents=[_abs(f"{e['acf']}/{c}") for c in chs] + band,
                                name=f"swing {k}: residual autocorrelation of the {family} [-] vs lag [s], 95 % band")
             for family, (chs, _unit) in _present(FAMILIES, channels).items()]
    if diagnosis:   # the base model's, before the diagnosis extended it (the fit's is the final model's)
        views += [rrb.TimeSeriesView(origin="/", contents=[_abs(f"{e['diag_acf']}/before/{c}") for c in chs] + band,
                                     name=f"swing {k}, base model before the diagnosis: autocorrelation of the "
                                          f"{family} residuals [-] vs lag [s]")
                  for family, (chs, _unit) in _present(FAMILIES, channels).items()]
    return rrb.Vertical(*views, name=f"fit {k}: autocorrelation")


def _diagnosis_tab(k: int, channels: Sequence[str]):
    import rerun as rr
    import rerun.blueprint as rrb

    e = fit_entities(k)
    axis = rrb.TimeAxis(view_range=rr.TimeRange(start=rrb.TimeRangeBoundary.absolute(seq=0),
                                                end=rrb.TimeRangeBoundary.absolute(seq=SPECTRUM_VIEW_MHZ)))
    views = []
    for family, (chs, unit) in _present(FAMILIES, channels).items():
        contents = [_abs(f"{e['spectrum']}/{w}/{c}") for w in ("before", "after") for c in chs]
        views.append(rrb.TimeSeriesView(origin="/", contents=contents, axis_x=axis,
                                        name=f"swing {k}: residual spectrum of the {family} [({unit})^2] vs frequency [mHz]"))
    return rrb.Horizontal(rrb.Vertical(*views),
                          rrb.TextDocumentView(origin=e["report"], contents="+ $origin", name="diagnosis"),
                          column_shares=[3, 2], name=f"diagnosis {k}")


def build_blueprint(swing_index: int = 0, show_fit: bool = False, *, params: Sequence[tuple[str, str]] = (),
                    t_span: tuple[float, float] | None = None, diagnosis: bool = False,
                    active: str | None = None, collapse_panels: bool = False,
                    eye: tuple[Sequence[float], Sequence[float]] | None = None,
                    channels: Sequence[str] = CHANNELS, coach: bool = False):
    """The viewer layout (module docstring) for swing k = swing_index.

    show_fit : open on the fit tab (after a fit) instead of the live tab
    params : (name, unit) of the fit's free parameters, one plot each in the parameters tab
    t_span : the fit's first and last sample time [s]: the fit tab's plots show that window
    diagnosis : add the diagnosis tab
    active : the name of the tab to open on (overrides show_fit); its timeline is selected too
    collapse_panels : hide the side and time panels (for screenshots)
    eye : (camera position, look target) of the 3-D view in F_I [m]; None: the viewer's default
    channels : the channels the fit has (views of absent ones are left out)
    coach : add the swing coach's views to the live tab (once it has logged)
    """
    import rerun.blueprint as rrb

    k = int(swing_index)
    tabs = [_live(channels, coach), _fit_tab(k, t_span, eye, channels), _convergence_tab(k), _parameters_tab(k, params),
            _autocorrelation_tab(k, diagnosis, channels)]
    timelines = ["time", "time", "iteration", "iteration", "lag"]
    if diagnosis:
        tabs.append(_diagnosis_tab(k, channels))
        timelines.append("frequency")
    names = [n.format(k=k) for n in TAB_NAMES[:len(tabs)]]
    index = names.index(active) if active in names else (1 if show_fit else 0)
    time_panel = rrb.TimePanel(timeline=timelines[index], play_state="following",
                               state="collapsed" if collapse_panels else None)
    return rrb.Blueprint(rrb.Tabs(*tabs, active_tab=index), time_panel, collapse_panels=collapse_panels)
