"""The Rerun sink: signals, swing state and fits to a viewer or an .rrd (with station.viz.layout, the
only modules that import rerun).

Entities (all SI; time on the timeline "time" [s], a duration; fit convergence on "iteration", a
sequence; autocorrelation on "lag" [s], a duration; spectra on "frequency" [mHz], a sequence). Every
series carries its legend name with its unit (a static SeriesLines on the entity):

    signals/rates/{p,q,r}                  body rates in F_M [rad/s] (the measurement, logged once)
    signals/forces/{ax,ay,az}              specific forces in F_M [m/s^2]
    swing/amplitude                        A(t), the swing detector's rate amplitude, per sample [rad/s]
    swing/state                            TextLog, one line per state change
    coach/sigma/{r,Iy_B,Iz_B,Iyz_B}        the swing coach's predicted sigma relative to the value, at the
                                           last sample it used (station.diagnosis.coach) [%]
    coach/mode/<mode>                      each mode's excitation relative to the most excited wanted one
                                           (longitudinal_sway, lateral_sway, yaw, pitch) [-]
    coach/advice                           TextLog: the coach's line (sigma, modes, good enough, push)
    fit/<k>/model/<ch>                     y_model of swing k [unit of ch]
    fit/<k>/band/<ch>                      y_model + 2 sigma_noise, y_model - 2 sigma_noise (two series; the
                                           fit's noise estimate) [unit of ch]
    fit/<k>/residuals/<ch>                 y_meas - y_model [unit of ch]
    fit/<k>/convergence/cost               J = -log L + const after each iteration [nats]
    fit/<k>/convergence/step               largest parameter step of each iteration [sigma]
    fit/<k>/convergence/normalised/<name>  (value - final) / sigma of each free parameter [-]
    fit/<k>/convergence/params/<name>      value of each free parameter [its unit]
    fit/<k>/autocorrelation/<ch>           rho(k) of the residuals at lag k dt [-]
    fit/<k>/autocorrelation/band           +-1.96 / sqrt(N), the 95 % band of white noise (two series) [-]
    fit/<k>/estimates                      TextDocument (markdown): value, Cramer-Rao sigma, unit, status
    fit/<k>/diagnosis/...                  spectra, autocorrelations and report of a diagnosis
    rig                                    3-D, F_I (X forward, Y right, Z down) [m]:
    rig/knife_edge, rig/hinges               the fixed upper knife edge and hinges P, Q (static)
    rig/arms                                 the two arms P-P', Q-Q' over time
    rig/body                                 Transform3D: O and R_IB over time (station.viz.motion)
    rig/body/{beam,airframe,cg,imu,axes}     the body's parts in F_B axes from O
    rig/cg_path                              the c.g.'s path over the swing
    log                                    TextLog

A viewer that is not there is detected before rerun is asked to reach it (rerun would otherwise
stall silently for seconds): `open_sink` then saves to a file instead and says so in `Viz.note`.
"""
from __future__ import annotations

import os
import shutil
import socket
import sys
from pathlib import Path
from typing import TYPE_CHECKING
from urllib.parse import urlsplit

import numpy as np

from ..errors import StationError
from ..io.stamps import file_stamp
from ..report import fit_markdown
from ..series import CHANNEL_UNITS, CHANNELS
from .layout import (AMPLITUDE_ENTITY, COACH_ADVICE, COACH_SIGMA, RIG_ENTITY, SIGNAL_ENTITIES, build_blueprint,
                     coach_mode_entity, fit_entities)
from .motion import RunningAmplitude, body_motion, rig_pose

if TYPE_CHECKING:
    import rerun as rr

    from ..estimation import FitResult
    from ..rig import Rig
    from ..series import ImuSeries

MODES = ("spawn", "connect", "save", "off")
DEFAULT_URL = "rerun+http://127.0.0.1:9876/proxy"
DEFAULT_PORT = 9876
CONNECT_TIMEOUT_S = 0.5
DURATION_TIMELINES = ("time", "lag")
"""Timelines whose index is a duration [s]; the others ("iteration", "frequency" [mHz]) are sequences."""
BAND_SIGMAS = 2.0
"""Half-width of the band drawn about the model, in the channel's estimated noise sigma [-]."""
BAND_COLOUR = (150, 150, 150)
MIN_ACF_SAMPLES = 20
"""Fewest finite residuals of a channel for its autocorrelation to be drawn."""
MOTION_RATE_S = 0.02
"""Time step of the 3-D motion logged [s] (the samples are thinned to it)."""


class VizError(StationError, ValueError):
    """A visualisation sink was asked for with a wrong mode or target."""


# --------------------------------------------------------------------------- detection


def why_cannot_spawn(env: dict[str, str] | None = None) -> str | None:
    """Why a viewer cannot be spawned here (no display, no `rerun` binary), or None if it can."""
    env = os.environ if env is None else env
    if sys.platform not in ("darwin", "win32") and not (env.get("DISPLAY") or env.get("WAYLAND_DISPLAY")):
        return "no display (DISPLAY and WAYLAND_DISPLAY unset)"
    if _viewer_binary(env) is None:
        return "no `rerun` viewer binary on PATH"
    return None


def _viewer_binary(env: dict[str, str]) -> str | None:
    # The venv's bin/ is not on PATH when python is run by its full path; rerun-sdk installs the
    # viewer there.
    found = shutil.which("rerun", path=env.get("PATH"))
    if found:
        return found
    beside = Path(sys.executable).parent / ("rerun.exe" if sys.platform == "win32" else "rerun")
    return str(beside) if beside.is_file() and os.access(beside, os.X_OK) else None


def grpc_address(url: str) -> tuple[str, int]:
    """Host and TCP port of a Rerun gRPC url (rerun+http://HOST:PORT/proxy)."""
    parts = urlsplit(url)
    if parts.scheme not in ("rerun", "rerun+http", "rerun+https") or not parts.hostname:
        raise VizError(f"viz: connect address must look like {DEFAULT_URL}, found {url!r}")
    default = 443 if parts.scheme == "rerun+https" else DEFAULT_PORT
    return parts.hostname, parts.port or default


def _port(target: str | None) -> int:
    if target is None:
        return DEFAULT_PORT
    if not str(target).isdigit() or not 0 < int(target) < 65536:
        raise VizError(f"viz: spawn target must be a TCP port (1-65535), found {target!r}")
    return int(target)


def listening(host: str, port: int, timeout: float = CONNECT_TIMEOUT_S) -> bool:
    """True if something accepts a TCP connection at host:port within timeout [s]."""
    try:
        with socket.create_connection((host, port), timeout=timeout):
            return True
    except OSError:
        return False


def default_recording_path(directory: str | Path = "recordings") -> Path:
    """recordings/<UTC time stamp>.rrd, with a -1, -2 … suffix if that name is taken."""
    stem = file_stamp()
    path = Path(directory) / f"{stem}.rrd"
    n = 0
    while path.exists():
        n += 1
        path = Path(directory) / f"{stem}-{n}.rrd"
    return path


# --------------------------------------------------------------------------- opening


def open_sink(
    mode: str,
    target: str | None = None,
    application_id: str = "station",
    recording_id: str | None = None,
    fallback_path: str | Path | None = None,
) -> Viz:
    """A Viz that logs to a viewer or a file.

    mode : "spawn" (start a viewer; target = its port, default 9876), "connect" (target = gRPC url,
        default rerun+http://127.0.0.1:9876/proxy), "save" (target = .rrd path), "off" (no-ops)
    fallback_path : where spawn/connect save instead when no viewer can be reached
        (default recordings/<timestamp>.rrd); also the default target of "save"
    """
    if mode not in MODES:
        raise VizError(f"viz: mode must be one of {MODES}, found {mode!r}")
    if mode == "off":
        return Viz(None, "off", None, "visualisation off")

    if mode == "spawn":
        port = _port(target)
    elif mode == "connect":
        url = target or DEFAULT_URL
        host, port = grpc_address(url)

    import rerun as rr

    rec = rr.RecordingStream(application_id, recording_id=recording_id)
    blueprint = build_blueprint()
    reason = None
    if mode == "spawn":
        if listening("127.0.0.1", port):  # a viewer is already up: no display needed to use it
            rec.connect_grpc(f"rerun+http://127.0.0.1:{port}/proxy", default_blueprint=blueprint)
            return Viz(rec, "connect", None, f"viewer already running on port {port}; streaming to it")
        reason = why_cannot_spawn()
        if reason is None:
            try:
                rr.spawn(port=port, executable_path=_viewer_binary(dict(os.environ)),
                         default_blueprint=blueprint, recording=rec)
                return Viz(rec, "spawn", None, f"viewer spawned on port {port}")
            except Exception as exc:  # the binary ran but no viewer came up
                reason = f"viewer did not start ({exc})"
    elif mode == "connect":
        if listening(host, port):
            rec.connect_grpc(url, default_blueprint=blueprint)
            return Viz(rec, "connect", None, f"streaming to viewer at {url}")
        reason = f"no viewer at {host}:{port}"

    path = Path(target if mode == "save" and target else fallback_path or default_recording_path())
    path.parent.mkdir(parents=True, exist_ok=True)
    rec.save(path, default_blueprint=blueprint)
    note = f"saving to {path}" if reason is None else f"{reason}; saving to {path} instead"
    return Viz(rec, "save", path, note)


def show_fit(mode: str, target: str | None, fallback_path: str | Path, series: ImuSeries, result: FitResult,
             rig: Rig, swing_index: int = 0, diagnosis=None) -> Viz:
    """`station fit/diagnose --rerun`: one recording's samples, a fit (and its diagnosis) to a viewer
    or an .rrd; returns the closed Viz (its note says where the data went).

    mode, target : as open_sink;  fallback_path : the .rrd written when no viewer can be reached
    series : the samples to show as signals/ (the recording, or the part fitted) [s; rad/s, m/s^2]
    diagnosis : a station.diagnosis Diagnosis of the fit's swing, or None
    """
    viz = open_sink(mode, target, fallback_path=fallback_path)
    with viz:
        viz.log_samples(series.t, series.y)
        viz.log_fit(result, rig, swing_index)
        if diagnosis is not None:
            viz.log_diagnosis(diagnosis, rig, swing_index)
    return viz


# --------------------------------------------------------------------------- the sink


class Viz:
    """Logs the station's signals, swing state and fits to one Rerun recording stream.

    mode : "spawn", "connect", "save" or "off" (what actually happened, after any fallback)
    path : the .rrd being written, or None
    note : one line saying where the data go (and why, after a fallback)
    """

    def __init__(self, rec: rr.RecordingStream | None, mode: str, path: Path | None, note: str):
        self._rec = rec
        self.mode = mode
        self.path = path
        self.note = note
        self._t_last = 0.0
        self._amplitude = RunningAmplitude()
        self._styled: set[str] = set()
        self._rig_static = False
        self._shown: dict | None = None   # what the blueprint shows: swing, parameters, window, diagnosis
        self._coach_shown = False         # the live tab has the coach's views

    def __repr__(self) -> str:
        return f"Viz(mode={self.mode!r}, path={self.path!r}, note={self.note!r})"

    def __enter__(self) -> Viz:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # live -------------------------------------------------------------------

    def log_samples(self, t: np.ndarray | float, y: np.ndarray) -> None:
        """Live IMU samples, and the swing amplitude A(t) [rad/s] at each of them.

        t : (N,) or scalar sample time [s]
        y : (N, 6) or (6,) in F_M, columns CHANNELS [rad/s, m/s^2]; NaN samples are not logged
        """
        if self._rec is None:
            return
        t = np.atleast_1d(np.asarray(t, dtype=float))
        y = np.asarray(y, dtype=float)
        y = y[np.newaxis, :] if y.ndim == 1 else y
        if y.shape != (t.size, len(CHANNELS)):
            raise VizError(f"viz.log_samples: expected t (N,) and y (N, 6), found {t.shape} and {y.shape}")
        if t.size == 0:
            return
        self._t_last = float(t[-1])
        amplitude = self._amplitude.update(t, y[:, :3])
        if t.size == 1:  # rr.log goes through rerun's batcher: one sample a call stays cheap
            import rerun as rr

            self._at(time=float(t[0]))
            for i, ch in enumerate(CHANNELS):
                if np.isfinite(y[0, i]):
                    self._style(SIGNAL_ENTITIES[ch], f"{ch} [{CHANNEL_UNITS[ch]}]")
                    self._rec.log(SIGNAL_ENTITIES[ch], rr.Scalars(y[0, i]))
            self._style(AMPLITUDE_ENTITY, f"A [{CHANNEL_UNITS['p']}]")
            self._rec.log(AMPLITUDE_ENTITY, rr.Scalars(float(amplitude[0])))
            return
        for i, ch in enumerate(CHANNELS):
            self._send_scalars(SIGNAL_ENTITIES[ch], t, y[:, i], name=f"{ch} [{CHANNEL_UNITS[ch]}]")
        self._send_scalars(AMPLITUDE_ENTITY, t, amplitude, name=f"A [{CHANNEL_UNITS['p']}]")

    def log_swing_state(self, t: float, state: str, amplitude: float | None = None) -> None:
        """A change of swing state (e.g. "settling", "swinging", "fitting") at t [s]; amplitude A [rad/s]
        is written into the line (the continuous A(t) comes with the samples)."""
        if self._rec is None:
            return
        import rerun as rr

        self._t_last = float(t)
        self._at(time=float(t))
        if amplitude is not None and np.isfinite(amplitude):
            state = f"{state}, A = {float(amplitude):.3g} {CHANNEL_UNITS['p']}"
        self._rec.log("swing/state", rr.TextLog(state, level="INFO"))

    def log_text(self, msg: str, level: str = "INFO", t: float | None = None) -> None:
        """One line for the `log` entity at t [s] (default: the last time logged)."""
        if self._rec is None:
            return
        import rerun as rr

        self._at(time=self._t_last if t is None else float(t))
        self._rec.log("log", rr.TextLog(msg, level=level))

    def log_coach(self, coaching) -> None:
        """The swing coach's answer (station.diagnosis.coach.Coaching) at the last sample it used: the
        predicted relative sigma [%], each mode's relative excitation [-] and its line (TextLog,
        WARN while not good enough). The first answer adds the coach's views to the live tab."""
        if self._rec is None:
            return
        import rerun as rr

        self._at(time=float(coaching.t_end))
        for name, value in coaching.relative.items():
            if np.isfinite(value):
                self._style(f"{COACH_SIGMA}/{name}", f"{name} sigma [%]")
                self._rec.log(f"{COACH_SIGMA}/{name}", rr.Scalars(float(value)))
        for mode, value in coaching.relative_excitation.items():
            self._style(coach_mode_entity(mode), f"{mode} [-]")
            self._rec.log(coach_mode_entity(mode), rr.Scalars(float(value)))
        self._rec.log(COACH_ADVICE, rr.TextLog(coaching.text(), level="INFO" if coaching.good else "WARN"))
        if not self._coach_shown:
            self._coach_shown = True
            self._send_blueprint("fit {k}" if self._shown is not None else "live")

    # fits -------------------------------------------------------------------

    def log_fit(self, result: FitResult, rig: Rig, swing_index: int = 0) -> None:
        """Swing k's fit: model with its noise band over the measurement (logged by log_samples, not
        again), residuals, convergence, every free parameter's path, residual autocorrelation, the
        rig's estimated motion in 3-D, and the estimates with sigma.

        rig : the rig of the swing (geometry of the 3-D view, derived IMU angles of the estimates)

        Also makes the blueprint's fit tab show this swing.
        """
        if self._rec is None:
            return
        import rerun as rr

        k = int(swing_index)
        e = fit_entities(k)
        t = np.asarray(result.t, dtype=float)
        for i, ch in enumerate(CHANNELS):
            unit = CHANNEL_UNITS[ch]
            model = result.y_model[:, i]
            self._send_scalars(f"{e['model']}/{ch}", t, model, name=f"{ch} model [{unit}]", width=2.0)
            noise = result.noise_std.get(ch, np.nan)
            if np.isfinite(noise):   # one entity, two series (upper, lower): one row per sample
                band = model[:, None] + np.array([BAND_SIGMAS, -BAND_SIGMAS]) * noise
                self._send_scalars(f"{e['band']}/{ch}", t, band, width=0.5, color=BAND_COLOUR,
                                   name=[f"{ch} model {sign} {BAND_SIGMAS:g} sigma_noise [{unit}]" for sign in "+-"])
            self._send_scalars(f"{e['residuals']}/{ch}", t, result.residuals[:, i],
                               name=f"{ch} measured - model [{unit}]")

        iteration = np.arange(len(result.history))
        self._send_scalars(e["cost"], iteration, np.array([h.cost for h in result.history]), "iteration",
                           name="J [nats]")
        self._send_scalars(e["step"], iteration, np.array([h.step for h in result.history]), "iteration",
                           name="largest step [sigma]")
        for name, unit in self._free(result):
            path = np.array([h.values.get(name, np.nan) for h in result.history], dtype=float)
            self._send_scalars(f"{e['params']}/{name}", iteration, path, "iteration", name=f"{name} [{unit}]")
            sigma = result.sigma.get(name)
            final = result.params[name].value
            if sigma is not None and np.isfinite(sigma) and sigma > 0 and np.isfinite(final):
                self._send_scalars(f"{e['normalised']}/{name}", iteration, (path - final) / sigma, "iteration",
                                   name=f"{name}: (value - final) / sigma [-]")

        self._log_autocorrelation(e["acf"], t, result.residuals)
        self._log_motion(result, rig, k)

        # static: the estimates show at any time cursor, on every timeline
        self._rec.log(e["estimates"], rr.TextDocument(fit_markdown(result, rig, f"Swing {k}: {result.model}"),
                                                      media_type=rr.MediaType.MARKDOWN), static=True)
        self._shown = dict(k=k, params=tuple(self._free(result)),
                           t_span=(float(t[0]), float(t[-1])) if len(t) else None,
                           diagnosis=False, eye=_camera(rig, self._cg_depth(result, rig)),
                           channels=tuple(c for i, c in enumerate(CHANNELS) if np.isfinite(result.residuals[:, i]).any()))
        self._send_blueprint("fit {k}")

    def log_diagnosis(self, diagnosis, rig: Rig, swing_index: int = 0) -> None:
        """Swing k's diagnosis: the residual spectra and autocorrelations of the base ("before") and the
        final ("after") model per channel, and the report as markdown.

        Entities: fit/<k>/diagnosis/spectrum/{before,after}/<ch> (periodogram ordinates [unit^2], on
        the "frequency" timeline [mHz]), fit/<k>/diagnosis/autocorrelation/{before,after}/<ch> (rho [-]
        on the "lag" timeline [s]), fit/<k>/diagnosis/report (TextDocument).
        """
        if self._rec is None:
            return
        import rerun as rr

        from ..diagnosis.report import diagnosis_text

        k = int(swing_index)
        e = fit_entities(k)
        dt = _median_step(diagnosis.fit.t)
        for which, rep in (("before", diagnosis.residuals_before), ("after", diagnosis.residuals_after)):
            if rep is None:
                continue
            for c in rep.channels:
                unit = CHANNEL_UNITS.get(c.channel, c.unit)
                if c.spectrum is not None:
                    mhz = np.rint(1e3 * c.spectrum.frequency).astype(np.int64)
                    self._send_scalars(f"{e['spectrum']}/{which}/{c.channel}", mhz,
                                       np.asarray(c.spectrum.power, float), "frequency",
                                       name=f"{c.channel} {which} [({unit})^2]")
                if c.whiteness is not None:
                    self._send_scalars(f"{e['diag_acf']}/{which}/{c.channel}", c.whiteness.lags * dt,
                                       np.asarray(c.whiteness.rho, float), "lag", name=f"{c.channel} {which} [-]")
        self._rec.log(e["report"], rr.TextDocument("```\n" + diagnosis_text(diagnosis, rig) + "\n```",
                                                   media_type=rr.MediaType.MARKDOWN), static=True)
        if self._shown is None or self._shown["k"] != k:
            self._shown = dict(k=k, params=(), t_span=None, diagnosis=True, eye=None, channels=CHANNELS)
        self._shown["diagnosis"] = True
        self._send_blueprint("fit {k}")

    def screenshot_blueprint(self, tab: str, collapse_panels: bool = True) -> None:
        """Make the blueprint open on `tab` ("fit {k}", "fit {k}: convergence", ...; see
        station.viz.layout.TAB_NAMES) with its timeline selected, for a picture of that tab."""
        self._send_blueprint(tab, collapse_panels)

    # parts of a fit -----------------------------------------------------------

    @staticmethod
    def _free(result: FitResult) -> list[tuple[str, str]]:
        """(name, unit) of each free parameter whose path the history holds."""
        seen = set().union(*(h.values for h in result.history)) if result.history else set()
        return [(n, result.params[n].unit) for n in result.params.free_names() if n in seen]

    @staticmethod
    def _cg_depth(result: FitResult, rig: Rig) -> float:
        r = result.params.values().get("r", 0.2 * rig.pendulum_length)
        return float(r) if np.isfinite(r) else 0.2 * rig.pendulum_length

    def _log_autocorrelation(self, base: str, t: np.ndarray, residuals: np.ndarray) -> None:
        """rho(k) of each channel's residuals on the "lag" timeline [s], with the 95 % band +-1.96/sqrt(N)
        of white noise (station.diagnosis.residuals.whiteness)."""
        from ..diagnosis.residuals import whiteness

        dt = _median_step(t)
        widest, lags = 0.0, None
        for i, ch in enumerate(CHANNELS):
            x = residuals[:, i]
            if np.count_nonzero(np.isfinite(x)) < MIN_ACF_SAMPLES:
                continue
            w = whiteness(x[np.isfinite(x)])
            self._send_scalars(f"{base}/{ch}", w.lags * dt, np.asarray(w.rho, float), "lag", name=f"{ch} rho [-]")
            if w.band > widest:
                widest, lags = w.band, w.lags
        if lags is not None:
            lag = np.concatenate([[0], lags]) * dt
            self._send_scalars(f"{base}/band", lag, np.outer(np.ones(lag.size), [widest, -widest]), "lag",
                               name=[f"{sign}1.96 / sqrt(N), 95 % band of white noise [-]" for sign in "+-"],
                               width=1.0, color=BAND_COLOUR)

    def _log_motion(self, result: FitResult, rig: Rig, k: int) -> None:
        """The rig in 3-D (entities under rig/, F_I with Z down): knife edge and hinges (static), the arms
        and the body moving as the fitted model says (station.viz.motion) over the swing's time."""
        import rerun as rr

        y = np.array(result.y_model, dtype=float)
        y[:, ~np.isfinite(y).any(axis=0)] = 0.0     # an absent channel: the motion is drawn without it
        ok = np.all(np.isfinite(y), axis=1)
        t = np.asarray(result.t, dtype=float)[ok]
        if t.size < 2:
            return
        values = result.params.values()
        motion = body_motion(t, y[ok], values, rig)
        step = max(1, int(np.ceil(MOTION_RATE_S / max(_median_step(t), 1e-9))))
        t, q = motion.t[::step], motion.q[::step]
        r, e_off = self._cg_depth(result, rig), float(values.get("e", 0.0))
        pose = rig_pose(q, rig, r, e_off)
        d, R_o = rig.half_separation, rig.pendulum_length
        P, Q = np.array([0.0, -d, 0.0]), np.array([0.0, d, 0.0])
        root = RIG_ENTITY
        if not self._rig_static:
            self._rig_static = True
            self._rec.log(root, rr.ViewCoordinates.FRD, static=True)
            overhang = 0.25 * d
            self._rec.log(f"{root}/knife_edge", rr.LineStrips3D([[P - [0, overhang, 0], Q + [0, overhang, 0]]],
                                                                 radii=0.03, colors=[200, 200, 200],
                                                                 labels="knife edge"), static=True)
            self._rec.log(f"{root}/hinges", rr.Points3D([P, Q], radii=0.06, colors=[230, 230, 230],
                                                         labels=["P", "Q"]), static=True)
        col = rr.TimeColumn("time", duration=t)
        self._rec.send_columns(f"{root}/body", indexes=[col],
                               columns=rr.Transform3D.columns(translation=pose.origin, mat3x3=pose.rotation))
        strips = np.stack([np.stack([np.broadcast_to(P, pose.lower_left.shape), pose.lower_left], 1),
                           np.stack([np.broadcast_to(Q, pose.lower_right.shape), pose.lower_right], 1)], 1)
        self._rec.send_columns(f"{root}/arms", indexes=[col],
                               columns=rr.LineStrips3D.columns(strips=strips.reshape(-1, 2, 3)).partition(
                                   np.full(t.size, 2)))
        self._rec.log(f"{root}/arms", rr.LineStrips3D.from_fields(radii=[0.02], colors=[[255, 170, 60]]), static=True)
        # the body's parts, in F_B axes from O; logged at the swing's start, so each swing shows its own
        self._at(time=float(t[0]))
        cg = np.array([0.0, e_off, r])
        length = _airframe_length(result, rig)
        self._rec.log(f"{root}/body/beam", rr.LineStrips3D([[P, Q]], radii=0.04, colors=[255, 170, 60],
                                                            labels="P'Q'"))
        self._rec.log(f"{root}/body/airframe", rr.Boxes3D(
            centers=[cg, cg], half_sizes=[[0.5 * length, 0.05 * length, 0.05 * length],
                                          [0.07 * length, 0.5 * length, 0.008 * length]],
            colors=[[90, 140, 220, 70], [90, 140, 220, 45]], fill_mode="solid"))
        self._rec.log(f"{root}/body/cg", rr.Points3D([cg], radii=0.08, colors=[255, 80, 80],
                                                      labels=f"c.g. (r = {r:.3g} m, e = {e_off:.3g} m)"))
        imu = [float(values.get(n, x)) for n, x in zip(("x_M", "y_M", "z_M"), rig.imu_position)]
        self._rec.log(f"{root}/body/imu", rr.Points3D([imu], radii=0.06, colors=[80, 220, 120], labels="IMU"))
        self._rec.log(f"{root}/body/axes", rr.Arrows3D(origins=[cg] * 3, vectors=np.eye(3) * 0.3 * R_o,
                                                        colors=[[255, 60, 60], [60, 255, 60], [60, 120, 255]]))
        self._rec.log(f"{root}/cg_path", rr.LineStrips3D([pose.cg], radii=0.01, colors=[255, 80, 80]))

    def _send_blueprint(self, tab: str, collapse_panels: bool = False) -> None:
        s = self._shown or dict(k=0, params=(), t_span=None, diagnosis=False, eye=None, channels=CHANNELS)
        self._rec.send_blueprint(build_blueprint(s["k"], show_fit=True, params=s["params"], t_span=s["t_span"],
                                                 diagnosis=s["diagnosis"], active=tab.format(k=s["k"]),
                                                 collapse_panels=collapse_panels, eye=s["eye"],
                                                 channels=s["channels"], coach=self._coach_shown),
                                 make_active=True, make_default=True)

    # lifetime ---------------------------------------------------------------

    def flush(self, timeout: float = 5.0) -> None:
        """Push what is batched to the sink, waiting at most timeout [s]."""
        if self._rec is not None:
            self._rec.flush(timeout_sec=timeout)

    def close(self) -> None:
        """Flush and close the sink: a saved .rrd is complete (footer written) after this."""
        if self._rec is None:
            return
        rec, self._rec = self._rec, None
        try:
            rec.flush(timeout_sec=5.0)
        finally:
            rec.disconnect()

    # helpers ----------------------------------------------------------------

    def _at(self, **times: float | int) -> None:
        """Set the stream's time for the next rr.log calls: time= [s], iteration= (sequence)."""
        self._rec.reset_time()
        for timeline, value in times.items():
            if timeline == "time":
                self._rec.set_time("time", duration=value)
            else:
                self._rec.set_time(timeline, sequence=int(value))

    def _style(self, entity: str, name: str | list[str], width: float | None = None, color=None) -> None:
        """The series' legend name (with its unit; one per series of the entity) and line style, once
        per entity (static)."""
        if entity in self._styled:
            return
        import rerun as rr

        self._styled.add(entity)
        self._rec.log(entity, rr.SeriesLines(names=name, widths=width, colors=color), static=True)

    def _send_scalars(self, entity: str, index: np.ndarray, values: np.ndarray, timeline: str = "time",
                      name: str | list[str] | None = None, width: float | None = None, color=None) -> None:
        """One column of scalars (values (N,), or (N, m) for m series on one entity); rows with a
        non-finite value are left out; nothing is sent if none is finite.

        timeline : "time" or "lag" (durations, index in [s]), else a sequence (index an integer)
        name : the legend name with its unit (logged once per entity, static)
        """
        import rerun as rr

        values = np.asarray(values, dtype=float)
        keep = np.isfinite(values) if values.ndim == 1 else np.all(np.isfinite(values), axis=1)
        if not keep.any():
            return
        if name is not None:
            self._style(entity, name, width, color)
        if timeline in DURATION_TIMELINES:
            column = rr.TimeColumn(timeline, duration=np.asarray(index, dtype=float)[keep])
        else:
            column = rr.TimeColumn(timeline, sequence=np.asarray(index, dtype=np.int64)[keep])
        kept = values[keep]
        scalars = rr.Scalars.columns(scalars=kept.ravel())
        if kept.ndim == 2:
            scalars = scalars.partition(np.full(kept.shape[0], kept.shape[1]))
        self._rec.send_columns(entity, indexes=[column], columns=scalars)


def _median_step(t: np.ndarray) -> float:
    """Median sample interval [s] (1 for fewer than two samples)."""
    dt = np.diff(np.asarray(t, dtype=float))
    return float(np.median(dt)) if dt.size else 1.0


def _airframe_length(result: FitResult, rig: Rig) -> float:
    """Length [m] of the box drawn for the airframe: a slender rod with the fitted yaw inertia,
    L = sqrt(12 Iz_B / m), within [d, 4 R_o] so that it stays in the picture."""
    iz = result.params.values().get("Iz_B", np.nan)
    length = np.sqrt(12.0 * iz / rig.mass) if np.isfinite(iz) and iz > 0 else 2.0 * rig.half_separation
    return float(np.clip(length, rig.half_separation, 4.0 * rig.pendulum_length))


def _camera(rig: Rig, r: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """A 3-D camera (position, look target) in F_I [m] that frames the rig: behind, to the right, above."""
    R_o, d = rig.pendulum_length, rig.half_separation
    size = max(R_o + r, 2.0 * d)
    target = (0.0, 0.0, 0.55 * (R_o + r))
    return (-1.6 * size, 1.3 * size, -0.3 * size), target
