"""The Rerun viewer layout (blueprint) and the entity paths of the station's signals."""
from __future__ import annotations

from ..series import CHANNELS

_GROUP = {"p": "rates", "q": "rates", "r": "rates", "ax": "forces", "ay": "forces", "az": "forces"}
SIGNAL_ENTITIES: dict[str, str] = {ch: f"signals/{_GROUP[ch]}/{ch}" for ch in CHANNELS}
"""Entity path of each live IMU channel."""


def build_blueprint(swing_index: int = 0, show_fit: bool = False):
    """The viewer layout: a live tab (rates, specific forces, swing state, log) and a tab for one fit.

    show_fit : open on the fit tab (after a fit) instead of the live tab

    Convergence views plot on the "iteration" timeline: pick it in the time panel to see them.
    """
    import rerun as rr
    import rerun.blueprint as rrb

    base = f"fit/{swing_index}"
    styles = {}
    for ch in CHANNELS:
        styles[f"{base}/measured/{ch}"] = rr.SeriesPoints(names=f"{ch} measured", marker_sizes=1.5)
        styles[f"{base}/model/{ch}"] = rr.SeriesLines(names=f"{ch} model")
    live = rrb.Vertical(
        rrb.TimeSeriesView(origin="signals/rates", name="rates [rad/s]"),
        rrb.TimeSeriesView(origin="signals/forces", name="specific forces [m/s^2]"),
        rrb.Horizontal(
            rrb.TimeSeriesView(origin="swing/amplitude", name="swing amplitude [rad]"),
            rrb.TextLogView(origin="/", contents=["+ swing/state", "+ log"], name="swing state and log"),
        ),
        name="live",
    )
    fit = rrb.Grid(
        rrb.TimeSeriesView(origin=base, contents=["+ $origin/measured/**", "+ $origin/model/**"],
                           name=f"swing {swing_index}: model vs measured", overrides=styles),
        rrb.TimeSeriesView(origin=f"{base}/residuals", name=f"swing {swing_index}: residuals"),
        rrb.TimeSeriesView(origin=f"{base}/convergence",
                           contents=["+ $origin/cost", "+ $origin/step"], name="convergence (iteration)"),
        rrb.TimeSeriesView(origin=f"{base}/convergence/params", name="parameters (iteration)"),
        rrb.TextDocumentView(origin=f"{base}/estimates", contents="+ $origin", name="estimates"),
        name=f"fit {swing_index}",
    )
    return rrb.Blueprint(rrb.Tabs(live, fit, active_tab=1 if show_fit else 0),
                         collapse_panels=False)
