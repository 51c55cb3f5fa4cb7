"""station.viz: what is logged arrives in the .rrd, and an absent viewer falls back to a file."""
from __future__ import annotations

import socket

import numpy as np
import pytest
import rerun as rr

from station.estimation.result import FitResult, Iteration, LabelledMatrix
from station.params import FIXED, Parameter, ParameterSet
from station.series import CHANNELS, ImuSeries
from rrd import read_rrd, read_scalars
from station.io.presets import load_preset
from station.viz import CONVERGENCE_PARAMS, Viz, VizError, open_sink

N = 50
INERTIA = ("r", "e", "Iy_B", "Iz_B", "Iyz_B")


@pytest.fixture(autouse=True)
def strict_rerun():
    """Make rerun raise on bad data instead of logging a warning and dropping it."""
    before = rr.strict_mode()
    rr.set_strict_mode(True)
    yield
    rr.set_strict_mode(before)


def fake_series() -> ImuSeries:
    """A gyro-and-accelerometer swing with the az channel missing (NaN)."""
    rng = np.random.default_rng(7)
    t = np.arange(N) * 0.01
    y = np.column_stack([np.sin(2 * np.pi * 0.5 * t + k) for k in range(6)]) + 1e-3 * rng.standard_normal((N, 6))
    y[:, 5] = np.nan
    return ImuSeries(t, y)


def fake_fit(series: ImuSeries) -> FitResult:
    values = {"r": 0.12, "e": 0.01, "Iy_B": 1.9, "Iz_B": 2.4, "Iyz_B": 0.05}
    params = ParameterSet([
        Parameter("r", values["r"], "m", description="c.g. depth below the knife-edge line"),
        Parameter("e", values["e"], "rad"),
        Parameter("Iy_B", values["Iy_B"], "kg m^2"),
        Parameter("Iz_B", values["Iz_B"], "kg m^2"),
        Parameter("Iyz_B", values["Iyz_B"], "kg m^2"),
        Parameter("L", 2.0, "m", status=FIXED, reason="measured with a tape"),
    ])
    names = tuple(values)
    history = [
        Iteration(cost=10.0, step=float("nan"), values={n: 0.8 * v for n, v in values.items()}),
        Iteration(cost=1.0, step=0.2, values={n: 0.99 * v for n, v in values.items()}),
        Iteration(cost=0.5, step=0.01, values=dict(values)),
    ]
    y_model = np.where(np.isfinite(series.y), series.y + 0.01, np.nan)
    sigma = {n: 0.01 * abs(v) for n, v in values.items()}
    return FitResult(
        model="linear", converged=True, reason="relative step < 1e-6", iterations=2, params=params,
        sigma=sigma, sigma_corrected={n: 2 * s for n, s in sigma.items()},
        covariance=LabelledMatrix(names, np.eye(5)), correlation=LabelledMatrix(names, np.eye(5)),
        history=history, t=series.t, y_meas=series.y, y_model=y_model, residuals=series.y - y_model,
        noise_std={c: 1e-3 for c in CHANNELS[:5]}, residual_rms={c: 0.01 for c in CHANNELS[:5]},
        warnings=["Iyz_B and e are correlated (0.97)"],
    )


def closed_port() -> int:
    """A local TCP port nothing listens on (bound, then released)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_save_round_trip(tmp_path):
    series = fake_series()
    fit = fake_fit(series)
    path = tmp_path / "run.rrd"
    viz = open_sink("save", str(path))
    assert (viz.mode, viz.path) == ("save", path)
    viz.log_samples(series.t[:-1], series.y[:-1])
    viz.log_samples(series.t[-1], series.y[-1])  # one sample, the live path
    viz.log_swing_state(0.0, "settling")
    viz.log_swing_state(0.2, "swinging", amplitude=0.05)
    viz.log_fit(fit, load_preset("beaver"), swing_index=3)
    viz.log_text("fit done", level="WARN")
    viz.close()

    rows = read_rrd(path)
    for ch in ("p", "q", "r"):
        assert rows[f"signals/rates/{ch}"] == N
    assert rows["signals/forces/ax"] == N
    assert "signals/forces/az" not in rows  # all NaN: nothing logged
    assert rows["fit/3/measured/q"] == N
    assert rows["fit/3/model/q"] == N
    assert rows["fit/3/residuals/ay"] == N
    assert "fit/3/residuals/az" not in rows
    assert rows["fit/3/convergence/cost"] == 3
    assert rows["fit/3/convergence/step"] == 2  # iteration 0 has no step
    for name in CONVERGENCE_PARAMS:
        assert rows[f"fit/3/convergence/params/{name}"] == 3
    assert rows["fit/3/estimates"] == 1
    for name in INERTIA:
        assert rows[f"fit/3/estimates/{name}"] == 1
    assert "fit/3/estimates/L" not in rows  # fixed, not estimated
    assert rows["swing/state"] == 2
    assert rows["swing/amplitude"] == 1
    assert rows["log"] == 1

    t, q = read_scalars(path, "signals/rates/q")
    np.testing.assert_allclose(t, series.t, atol=1e-9)
    np.testing.assert_array_equal(q, series.y[:, 1])
    it, cost = read_scalars(path, "fit/3/convergence/cost", timeline="iteration")
    np.testing.assert_array_equal(it, [0, 1, 2])
    np.testing.assert_array_equal(cost, [10.0, 1.0, 0.5])
    _, iy = read_scalars(path, "fit/3/estimates/Iy_B")
    np.testing.assert_array_equal(iy, [1.9])


def test_two_sinks_in_one_process(tmp_path):
    a, b = open_sink("save", str(tmp_path / "a.rrd")), open_sink("save", str(tmp_path / "b.rrd"))
    a.log_samples(np.array([0.0, 0.1]), np.ones((2, 6)))
    b.log_samples(np.array([0.0]), np.ones((1, 6)))
    a.close()
    b.close()
    assert read_rrd(tmp_path / "a.rrd")["signals/rates/p"] == 2
    assert read_rrd(tmp_path / "b.rrd")["signals/rates/p"] == 1


def test_connect_without_viewer_saves_instead(tmp_path):
    port = closed_port()
    fallback = tmp_path / "fallback.rrd"
    viz = open_sink("connect", f"rerun+http://127.0.0.1:{port}/proxy", fallback_path=fallback)
    assert viz.mode == "save"
    assert viz.path == fallback
    assert f"no viewer at 127.0.0.1:{port}" in viz.note and str(fallback) in viz.note and "instead" in viz.note
    viz.log_samples(np.array([0.0]), np.zeros(6))
    viz.close()
    assert read_rrd(fallback)["signals/rates/p"] == 1


def test_spawn_without_display_saves_instead(tmp_path, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr("sys.platform", "linux")
    fallback = tmp_path / "spawned.rrd"
    viz = open_sink("spawn", str(closed_port()), fallback_path=fallback)
    assert viz.mode == "save" and viz.path == fallback
    assert "no display" in viz.note and str(fallback) in viz.note
    viz.close()
    assert fallback.is_file()


def test_default_fallback_path_is_under_recordings(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    viz = open_sink("connect", f"rerun+http://127.0.0.1:{closed_port()}/proxy")
    viz.close()
    assert viz.path.parent.name == "recordings" and viz.path.suffix == ".rrd" and viz.path.is_file()


def test_off_does_nothing(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    series = fake_series()
    viz = open_sink("off")
    assert isinstance(viz, Viz) and viz.mode == "off" and viz.path is None
    viz.log_samples(series.t, series.y)
    viz.log_swing_state(0.0, "swinging", 0.1)
    viz.log_fit(fake_fit(series), load_preset("beaver"))
    viz.log_text("nothing")
    viz.flush()
    viz.close()
    assert list(tmp_path.iterdir()) == []


def test_wrong_arguments_say_what_was_found(tmp_path):
    with pytest.raises(VizError, match="mode must be one of"):
        open_sink("stream")
    with pytest.raises(VizError, match="found 'http://x:1'"):
        open_sink("connect", "http://x:1")
    viz = open_sink("save", str(tmp_path / "x.rrd"))
    with pytest.raises(VizError, match=r"found \(3,\) and \(3, 5\)"):
        viz.log_samples(np.zeros(3), np.zeros((3, 5)))
    viz.close()


def test_connect_to_a_listening_server_streams(tmp_path):
    """An in-process Rerun gRPC server stands in for a viewer."""
    server = rr.RecordingStream("viewer-stand-in")
    url = server.serve_grpc(grpc_port=closed_port())
    try:
        viz = open_sink("connect", url, fallback_path=tmp_path / "unused.rrd")
        assert viz.mode == "connect" and viz.path is None and url in viz.note
        viz.log_samples(np.array([0.0]), np.zeros(6))
        viz.close()
    finally:
        server.disconnect()
    assert not (tmp_path / "unused.rrd").exists()
