"""station.viz: what is logged arrives in the .rrd, the views keep one unit family each, the rig moves
in 3-D, and an absent viewer falls back to a file (also through `station fit/diagnose/replay`)."""
from __future__ import annotations

import socket

import numpy as np
import pytest
import rerun as rr

from station.estimation.result import FitResult, Iteration, LabelledMatrix
from station.params import FIXED, Parameter, ParameterSet
from station.series import CHANNELS, ImuSeries
from rrd import read_component, read_rrd, read_scalars, read_views, series_names, view_entities
from station.io.presets import load_preset
from station.viz import Viz, VizError, open_sink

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
    # temporal rows; entities with a legend name carry one static row more
    for ch in ("p", "q", "r"):
        assert rows[f"signals/rates/{ch}"] == N + 1
    assert rows["signals/forces/ax"] == N + 1
    assert "signals/forces/az" not in rows  # all NaN: nothing logged
    assert rows["swing/amplitude"] == N + 1  # one A(t) per sample, not per state change
    assert not any("/measured/" in e for e in rows)  # the measurement is signals/, logged once
    assert rows["fit/3/model/q"] == N + 1
    assert rows["fit/3/band/q"] == N + 1
    assert rows["fit/3/residuals/ay"] == N + 1
    assert "fit/3/residuals/az" not in rows
    assert rows["fit/3/convergence/cost"] == 3 + 1
    assert rows["fit/3/convergence/step"] == 2 + 1  # iteration 0 has no step
    for name in INERTIA:
        assert rows[f"fit/3/convergence/params/{name}"] == 3 + 1
        assert rows[f"fit/3/convergence/normalised/{name}"] == 3 + 1
    assert "fit/3/convergence/params/L" not in rows  # fixed, not estimated
    for ch in ("p", "q", "r", "ax", "ay"):
        assert rows[f"fit/3/autocorrelation/{ch}"] > 1
    assert rows["fit/3/estimates"] == 1
    assert rows["swing/state"] == 2
    assert rows["log"] == 1

    t, q = read_scalars(path, "signals/rates/q")
    np.testing.assert_allclose(t, series.t, atol=1e-9)
    np.testing.assert_array_equal(q, series.y[:, 1])
    it, cost = read_scalars(path, "fit/3/convergence/cost", timeline="iteration")
    np.testing.assert_array_equal(it, [0, 1, 2])
    np.testing.assert_array_equal(cost, [10.0, 1.0, 0.5])
    _, iy = read_scalars(path, "fit/3/convergence/normalised/Iy_B", timeline="iteration")
    np.testing.assert_allclose(iy, [(0.8 * 1.9 - 1.9) / 0.019, (0.99 * 1.9 - 1.9) / 0.019, 0.0])
    _, band = read_scalars(path, "fit/3/band/q")
    q_model = fit.y_model[:, 1]
    np.testing.assert_allclose(band, np.column_stack([q_model + 2e-3, q_model - 2e-3]))


def test_two_sinks_in_one_process(tmp_path):
    a, b = open_sink("save", str(tmp_path / "a.rrd")), open_sink("save", str(tmp_path / "b.rrd"))
    a.log_samples(np.array([0.0, 0.1]), np.ones((2, 6)))
    b.log_samples(np.array([0.0]), np.ones((1, 6)))
    a.close()
    b.close()
    assert read_rrd(tmp_path / "a.rrd")["signals/rates/p"] == 2 + 1  # and its legend name
    assert read_rrd(tmp_path / "b.rrd")["signals/rates/p"] == 1 + 1


def test_connect_without_viewer_saves_instead(tmp_path):
    port = closed_port()
    fallback = tmp_path / "fallback.rrd"
    viz = open_sink("connect", f"rerun+http://127.0.0.1:{port}/proxy", fallback_path=fallback)
    assert viz.mode == "save"
    assert viz.path == fallback
    assert f"no viewer at 127.0.0.1:{port}" in viz.note and str(fallback) in viz.note and "instead" in viz.note
    viz.log_samples(np.array([0.0]), np.zeros(6))
    viz.close()
    assert read_rrd(fallback)["signals/rates/p"] == 1 + 1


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


# --------------------------------------------------------------------------- views, by entity

def unit_of(name: str) -> str:
    """The unit in a legend name "q model [rad/s]" -> "rad/s"."""
    assert name.endswith("]") and "[" in name, f"legend name without a unit: {name!r}"
    return name[name.rindex("[") + 1:-1]


RATE_UNIT, FORCE_UNIT = "rad/s", "m/s^2"


def check_views(path, k: int, diagnosed: bool = False) -> dict[str, list[str]]:
    """The .rrd's blueprint shows swing k with one unit family per time-series view; returns the
    entities of each view by view name."""
    rows = read_rrd(path)
    names = series_names(path)
    views = read_views(path)
    by_name = {}
    for view in views:
        taken = view_entities(view, rows)
        by_name[view["name"]] = taken
        if view["kind"] != "TimeSeries":
            continue
        assert taken, f"view {view['name']!r} shows nothing"
        units = {unit_of(n) for e in taken for n in names[e]}
        assert len(units) == 1, (view["name"], units)
        assert f"[{units.pop()}]" in view["name"], view["name"]   # the view's title names its unit
        groups = {e.split("/")[-1] in ("p", "q", "r") for e in taken if e.split("/")[-1] in CHANNELS}
        assert len(groups) <= 1, f"rates and forces together in {view['name']!r}"
    titles = list(by_name)

    def one(word: str) -> list[str]:
        found = [t for t in titles if word in t]
        assert len(found) == 1, (word, titles)
        return by_name[found[0]]

    assert one("cost") == [f"fit/{k}/convergence/cost"]
    assert one("largest step") == [f"fit/{k}/convergence/step"]
    assert set(one(f"swing {k}: rates")) >= {"signals/rates/q", f"fit/{k}/model/q", f"fit/{k}/band/q"}
    assert set(one(f"swing {k}: specific forces")) >= {"signals/forces/ax", f"fit/{k}/model/ax"}
    assert set(one(f"swing {k}: residuals of the rates")) == {f"fit/{k}/residuals/{c}" for c in "pqr"}
    assert f"fit/{k}/residuals/ax" in one(f"swing {k}: residuals of the specific forces")
    assert one("swing amplitude") == ["swing/amplitude"] and names["swing/amplitude"] == ["A [rad/s]"]
    acf_rates = one(f"swing {k}: residual autocorrelation of the rates")
    assert set(acf_rates) == {f"fit/{k}/autocorrelation/{c}" for c in "pqr"} | {f"fit/{k}/autocorrelation/band"}
    assert "fit/{k}/autocorrelation/band".format(k=k) in one(f"swing {k}: residual autocorrelation of the specific")
    assert one("(value - final) / sigma")   # every parameter normalised on one axis
    for e in rows:   # each parameter on its own plot in its own unit
        if e.startswith(f"fit/{k}/convergence/params/"):
            name = e.rsplit("/", 1)[1]
            [title] = [t for t in titles if t.startswith(f"{name} [")]
            assert by_name[title] == [e]
    rig_view = [v for v in views if v["kind"] == "3D"]
    assert len(rig_view) == 1 and rig_view[0]["origin"].strip("/") == "rig"
    if diagnosed:
        assert set(one(f"swing {k}: residual spectrum of the rates")) >= {
            f"fit/{k}/diagnosis/spectrum/before/q", f"fit/{k}/diagnosis/spectrum/after/q"}
        assert f"fit/{k}/diagnosis/spectrum/after/ay" in one(f"swing {k}: residual spectrum of the specific")
    return by_name


def check_rig_moves(path) -> None:
    """The 3-D rig: static knife edge, arms and body moving with the estimated motion."""
    rows = read_rrd(path)
    for e in ("rig", "rig/knife_edge", "rig/hinges", "rig/arms", "rig/body", "rig/body/beam", "rig/body/airframe",
              "rig/body/cg", "rig/body/imu", "rig/cg_path"):
        assert e in rows, e
    origin = np.array(read_component(path, "rig/body", "Transform3D:translation", static=False), float).reshape(-1, 3)
    assert origin.shape[0] > 10
    swing = np.ptp(origin, axis=0)
    assert swing[0] > 1e-4 and swing[1] > 1e-5, swing     # the body moves fore-aft and sideways
    rot = np.array(read_component(path, "rig/body", "Transform3D:mat3x3", static=False), float).reshape(-1, 9)
    assert np.ptp(rot, axis=0).max() > 1e-3              # and turns
    arms = read_component(path, "rig/arms", "LineStrips3D:strips", static=False)
    assert len(arms) == origin.shape[0] and all(len(row) == 2 for row in arms)


def test_views_keep_one_unit_family_each(tmp_path):
    series = fake_series()
    path = tmp_path / "views.rrd"
    with open_sink("save", str(path)) as viz:
        viz.log_samples(series.t, series.y)
        viz.log_fit(fake_fit(series), load_preset("beaver"), swing_index=2)
    check_views(path, 2)
    names = series_names(path)
    assert names["signals/rates/q"] == ["q [rad/s]"] and names["signals/forces/ax"] == ["ax [m/s^2]"]
    assert names["fit/2/convergence/cost"] == ["J [nats]"]
    assert names["fit/2/convergence/step"] == ["largest step [sigma]"]
    assert names["fit/2/convergence/params/Iz_B"] == ["Iz_B [kg m^2]"]
    assert names["fit/2/convergence/params/r"] == ["r [m]"]
    assert len(names["fit/2/band/q"]) == 2 and len(names["fit/2/autocorrelation/band"]) == 2


def test_the_check_sees_a_mixed_view(tmp_path):
    """The unit check can fail: a view holding a rate and a force is caught."""
    import rerun.blueprint as rrb
    path = tmp_path / "mixed.rrd"
    viz = open_sink("save", str(path))
    series = fake_series()
    viz.log_samples(series.t, series.y)
    viz._rec.send_blueprint(rrb.Blueprint(rrb.TimeSeriesView(origin="signals", name="all [rad/s]")),
                            make_active=True, make_default=True)
    viz.close()
    with pytest.raises(AssertionError, match=r"all \[rad/s\]"):
        check_views(path, 0)


def test_autocorrelation_and_its_band(tmp_path):
    """rho(k) of white residuals mostly inside +-1.96/sqrt(N); of a sinusoid, far outside."""
    series = fake_series()
    fit = fake_fit(series)
    rng = np.random.default_rng(3)
    res = fit.residuals.copy()
    res[:, 0] = rng.standard_normal(N)                       # p: white
    res[:, 1] = np.sin(2 * np.pi * 0.5 * series.t)           # q: coloured
    from dataclasses import replace
    path = tmp_path / "acf.rrd"
    with open_sink("save", str(path)) as viz:
        viz.log_fit(replace(fit, residuals=res), load_preset("beaver"))
    lag, band = read_scalars(path, "fit/0/autocorrelation/band", timeline="lag")
    np.testing.assert_allclose(band[0], [1.96 / np.sqrt(N), -1.96 / np.sqrt(N)])
    lag_p, rho_p = read_scalars(path, "fit/0/autocorrelation/p", timeline="lag")
    _, rho_q = read_scalars(path, "fit/0/autocorrelation/q", timeline="lag")
    np.testing.assert_allclose(lag_p[:3], [0.01, 0.02, 0.03])     # lag k dt [s]
    assert np.mean(np.abs(rho_p) > band[0, 0]) < 0.2
    assert rho_q[0] > 0.9


def test_the_rig_moves_in_3d(tmp_path):
    series = fake_series()
    path = tmp_path / "rig.rrd"
    with open_sink("save", str(path)) as viz:
        viz.log_fit(fake_fit(series), load_preset("beaver"))
    check_rig_moves(path)


# --------------------------------------------------------------------------- motion and amplitude

def linear_swing(seconds: float = 15.0, dt: float = 0.05):
    """The linear model's states and outputs for the Beaver truth (the reference the sink inverts)."""
    import scipy.integrate
    from station.io.presets import preset_truth
    from station.model.linear import LinearModel
    from station.simulation.simulate import truth_parameters
    rig = load_preset("beaver")
    values = truth_parameters(rig, preset_truth("beaver")).values()
    traj = LinearModel().trajectory(values, rig)
    t = np.arange(0.0, seconds, dt)
    sol = scipy.integrate.solve_ivp(traj.rhs, (0.0, t[-1]), traj.x0, t_eval=t, method="DOP853", rtol=1e-10, atol=1e-12)
    x = sol.y.T
    return rig, values, t, x, traj.observe(x)


def test_motion_is_the_linear_models_states():
    from station.viz.motion import body_motion
    rig, values, t, x, y = linear_swing()
    m = body_motion(t, y, values, rig)
    assert m.detrended == ()
    amp = np.ptp(x[:, :4], axis=0)
    err = np.abs(m.q - x[:, :4]).max(axis=0)
    assert np.all(err < 0.02 * amp), (err, amp)       # the trapezoid rule at 20 samples/s
    assert np.all(np.abs(m.q[:, 2:] - x[:, 2:4]).max(axis=0) < 1e-3 * amp[2:])


def test_motion_takes_a_drift_off():
    """A bias in the specific force along X_B (what the linearised output equation leaves out) is a
    drift c t^2 of sigma; it is taken off, and the motion stays the states'."""
    from station.viz.motion import body_motion, imu_dcm
    rig, values, t, x, y = linear_swing()
    y = y.copy()
    y[:, 3:] += imu_dcm(values, rig) @ np.array([0.01, 0.0, 0.0])   # 0.01 m/s^2 along X_B
    plain = body_motion(t, y, values, rig, detrend=False)
    m = body_motion(t, y, values, rig)
    amp = np.ptp(x[:, 0])
    assert np.abs(plain.q[:, 0] - x[:, 0]).max() > amp        # the drift: larger than the swing
    assert m.detrended == ("sigma",)
    assert np.abs(m.q[:, 0] - x[:, 0]).max() < 0.1 * amp


def test_pose_at_rest_is_the_rigs_geometry():
    from station.viz.motion import rig_pose
    rig = load_preset("beaver")
    pose = rig_pose(np.zeros((1, 4)), rig, r=0.4, e=0.02)
    R_o, d = rig.pendulum_length, rig.half_separation
    np.testing.assert_allclose(pose.origin[0], [0, 0, R_o])
    np.testing.assert_allclose(pose.lower_left[0], [0, -d, R_o])
    np.testing.assert_allclose(pose.cg[0], [0, 0.02, R_o + 0.4])
    tilted = rig_pose(np.array([[0.1, 0.0, 0.0, 0.0]]), rig, r=0.4, e=0.0)   # sigma: O swings forward
    assert tilted.origin[0, 0] == pytest.approx(R_o * np.sin(0.1))
    # the arms keep their length to the constraint's second order
    for left in (tilted.lower_left[0], rig_pose(np.array([[0.05, 0.03, 0.04, 0.02]]), rig, 0.4, 0.0).lower_left[0]):
        assert np.linalg.norm(left - [0, -d, 0]) == pytest.approx(R_o, rel=2e-3)


def test_amplitude_is_the_detectors():
    from station.swings import DetectorOptions, SwingDetector
    from station.viz.motion import AMPLITUDE_WINDOW_S, RunningAmplitude
    assert AMPLITUDE_WINDOW_S == DetectorOptions().window_s
    rng = np.random.default_rng(11)
    t = np.arange(400) * 0.02
    rates = np.column_stack([np.sin(t), 0.5 * np.cos(2 * t), rng.standard_normal(400) * 0.01])
    rates[50:60, 1] = np.nan
    det = SwingDetector()
    expected = []
    for ti, w in zip(t, rates):
        det.feed(ti, w)
        expected.append(det.amplitude)
    run = RunningAmplitude()
    got = np.concatenate([run.update(t[:1], rates[:1]), run.update(t[1:137], rates[1:137]),
                          *(run.update(t[i:i + 1], rates[i:i + 1]) for i in range(137, 150)),
                          run.update(t[150:], rates[150:])])
    np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-12)


# --------------------------------------------------------------------------- the commands

@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """A 15 s simulated Beaver swing (exact physics, 20 samples/s) in an MCAP recording."""
    from station.cli import main
    out = tmp_path_factory.mktemp("viz") / "swing.mcap"
    assert main(["simulate", "--preset", "beaver", "--seconds", "15", "--seed", "5", "-o", str(out)]) == 0
    return out


def test_fit_rerun_saves_the_views_beside_the_recording(recording, capsys, monkeypatch):
    from station.cli import main
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    rrd = recording.with_suffix(".fit.rrd")
    assert main(["fit", str(recording), "--rerun", "spawn", "--rerun-target", str(closed_port())]) == 0
    err = capsys.readouterr().err
    assert f"Rerun: no display (DISPLAY and WAYLAND_DISPLAY unset); saving to {rrd} instead" in err
    check_views(rrd, 0)
    check_rig_moves(rrd)
    rows = read_rrd(rrd)
    assert rows["signals/rates/q"] == 300 + 1 and rows["swing/amplitude"] == 300 + 1
    _, amplitude = read_scalars(rrd, "swing/amplitude")
    assert np.all(np.diff(amplitude[40:]) != 0)     # continuous: it changes sample by sample


def test_fit_rerun_save_to_a_named_file(recording, tmp_path, capsys):
    from station.cli import main
    rrd = tmp_path / "named.rrd"
    assert main(["fit", str(recording), "--rerun", "save", "--rerun-target", str(rrd), "--json"]) == 0
    assert f"Rerun: saving to {rrd}" in capsys.readouterr().err
    assert read_rrd(rrd)["fit/0/estimates"] == 1


def test_diagnose_rerun_adds_the_spectra(recording, tmp_path, capsys):
    from station.cli import main
    rrd = tmp_path / "diagnose.rrd"
    assert main(["diagnose", str(recording), "--rerun", "save", "--rerun-target", str(rrd)]) == 0
    assert f"Rerun: saving to {rrd}" in capsys.readouterr().err
    check_views(rrd, 0, diagnosed=True)
    check_rig_moves(rrd)
    rows = read_rrd(rrd)
    for which in ("before", "after"):
        assert rows[f"fit/0/diagnosis/autocorrelation/{which}/q"] > 10
    assert rows["fit/0/diagnosis/report"] == 1


def test_replay_shows_the_same_views(recording, tmp_path):
    from station.live.session import run_replay
    rrd = tmp_path / "replay.rrd"
    summary = run_replay(recording, None, "save", str(rrd), fits_out=tmp_path / "f.json", status_stream=None,
                         result_stream=None)
    assert [e["status"] for e in summary.swings] == ["fitted"]
    check_views(rrd, 0)
    check_rig_moves(rrd)
    assert read_rrd(rrd)["swing/amplitude"] == summary.samples + 1
