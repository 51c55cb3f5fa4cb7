"""The Rerun sink: signals, swing state and fits to a viewer or an .rrd (with station.viz.layout, the
only modules that import rerun).

Entities (all SI; time on the timeline "time" [s], a duration; fit convergence on "iteration", a sequence):

    signals/rates/{p,q,r}                 body rates in F_M [rad/s]
    signals/forces/{ax,ay,az}             specific forces in F_M [m/s^2]
    swing/state                           TextLog, one line per state change
    swing/amplitude                       Scalars [rad]
    fit/<k>/measured/<ch>                 y_meas of swing k, same time axis as signals/
    fit/<k>/model/<ch>                    y_model of swing k
    fit/<k>/residuals/<ch>                y_meas - y_model
    fit/<k>/convergence/{cost,step}       per Gauss-Newton iteration ("iteration" timeline)
    fit/<k>/convergence/params/<name>     value of r, e, Iy_B, Iz_B, Iyz_B after each iteration
    fit/<k>/estimates                     TextDocument (markdown): value, Cramer-Rao sigma, unit, status
    fit/<k>/estimates/<name>              Scalars, final value of each free parameter
    log                                   TextLog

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

from ..constants import INERTIA
from ..errors import StationError
from ..io.stamps import file_stamp
from ..report import fit_markdown
from ..series import CHANNELS
from .layout import SIGNAL_ENTITIES, build_blueprint

if TYPE_CHECKING:
    import rerun as rr

    from ..estimation import FitResult
    from ..rig import Rig

MODES = ("spawn", "connect", "save", "off")
DEFAULT_URL = "rerun+http://127.0.0.1:9876/proxy"
DEFAULT_PORT = 9876
CONNECT_TIMEOUT_S = 0.5
CONVERGENCE_PARAMS: tuple[str, ...] = INERTIA
"""Parameters whose path through the iterations is logged under fit/<k>/convergence/params/."""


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

    def __repr__(self) -> str:
        return f"Viz(mode={self.mode!r}, path={self.path!r}, note={self.note!r})"

    def __enter__(self) -> Viz:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # live -------------------------------------------------------------------

    def log_samples(self, t: np.ndarray | float, y: np.ndarray) -> None:
        """Live IMU samples.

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
        if t.size == 1:  # rr.log goes through rerun's batcher: one sample a call stays cheap
            import rerun as rr

            self._at(time=float(t[0]))
            for i, ch in enumerate(CHANNELS):
                if np.isfinite(y[0, i]):
                    self._rec.log(SIGNAL_ENTITIES[ch], rr.Scalars(y[0, i]))
            return
        for i, ch in enumerate(CHANNELS):
            self._send_scalars(SIGNAL_ENTITIES[ch], t, y[:, i])

    def log_swing_state(self, t: float, state: str, amplitude: float | None = None) -> None:
        """A change of swing state (e.g. "settling", "swinging", "fitting") at t [s]; amplitude [rad]."""
        if self._rec is None:
            return
        import rerun as rr

        self._t_last = float(t)
        self._at(time=float(t))
        self._rec.log("swing/state", rr.TextLog(state, level="INFO"))
        if amplitude is not None and np.isfinite(amplitude):
            self._rec.log("swing/amplitude", rr.Scalars(float(amplitude)))

    def log_text(self, msg: str, level: str = "INFO", t: float | None = None) -> None:
        """One line for the `log` entity at t [s] (default: the last time logged)."""
        if self._rec is None:
            return
        import rerun as rr

        self._at(time=self._t_last if t is None else float(t))
        self._rec.log("log", rr.TextLog(msg, level=level))

    # fits -------------------------------------------------------------------

    def log_fit(self, result: FitResult, rig: Rig, swing_index: int = 0) -> None:
        """Swing k's fit: model over measurement, residuals, convergence, estimates with sigma.

        rig : the rig of the swing (for the derived IMU angles of the estimates table)

        Also makes the blueprint's fit tab show this swing.
        """
        if self._rec is None:
            return
        import rerun as rr

        k = int(swing_index)
        base = f"fit/{k}"
        for i, ch in enumerate(CHANNELS):
            self._send_scalars(f"{base}/measured/{ch}", result.t, result.y_meas[:, i])
            self._send_scalars(f"{base}/model/{ch}", result.t, result.y_model[:, i])
            self._send_scalars(f"{base}/residuals/{ch}", result.t, result.residuals[:, i])

        iteration = np.arange(len(result.history))
        conv = f"{base}/convergence"
        self._send_scalars(f"{conv}/cost", iteration, np.array([h.cost for h in result.history]), "iteration")
        self._send_scalars(f"{conv}/step", iteration, np.array([h.step for h in result.history]), "iteration")
        for name in CONVERGENCE_PARAMS:
            path = np.array([h.values.get(name, np.nan) for h in result.history], dtype=float)
            self._send_scalars(f"{conv}/params/{name}", iteration, path, "iteration")

        # The estimates stand at the end of the swing and after the last iteration, so they show
        # on either timeline.
        t_end = float(result.t[-1]) if len(result.t) else self._t_last
        self._at(time=t_end, iteration=max(len(result.history) - 1, 0))
        self._rec.log(f"{base}/estimates",
                      rr.TextDocument(fit_markdown(result, rig, f"Swing {k}: {result.model}"),
                                      media_type=rr.MediaType.MARKDOWN))
        for name in result.params.free_names():
            value = result.params[name].value
            if np.isfinite(value):
                self._rec.log(f"{base}/estimates/{name}", rr.Scalars(float(value)))
        self._rec.send_blueprint(build_blueprint(k, show_fit=True), make_active=True, make_default=True)

    def log_diagnosis(self, diagnosis, rig: Rig, swing_index: int = 0) -> None:
        """Swing k's diagnosis: the residual spectra of the base and the final model, per channel, on
        the "frequency" timeline [mHz], and the report as markdown.

        Entities: fit/<k>/diagnosis/spectrum/{before,after}/<ch> (residual power [unit^2]),
        fit/<k>/diagnosis/report (TextDocument).
        """
        if self._rec is None:
            return
        import rerun as rr

        from ..diagnosis.report import diagnosis_text

        base = f"fit/{int(swing_index)}/diagnosis"
        for which, rep in (("before", diagnosis.residuals_before), ("after", diagnosis.residuals_after)):
            if rep is None:
                continue
            for c in rep.channels:
                if c.spectrum is None:
                    continue
                mhz = np.rint(1e3 * c.spectrum.frequency).astype(np.int64)
                self._rec.send_columns(f"{base}/spectrum/{which}/{c.channel}",
                                       indexes=[rr.TimeColumn("frequency", sequence=mhz)],
                                       columns=rr.Scalars.columns(scalars=np.asarray(c.spectrum.power, float)))
        self._at(time=self._t_last)
        self._rec.log(f"{base}/report", rr.TextDocument("```\n" + diagnosis_text(diagnosis, rig) + "\n```",
                                                        media_type=rr.MediaType.MARKDOWN))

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

    def _send_scalars(self, entity: str, index: np.ndarray, values: np.ndarray, timeline: str = "time") -> None:
        """One column of scalars; non-finite values are left out; nothing is sent if none is finite."""
        import rerun as rr

        keep = np.isfinite(values)
        if not keep.any():
            return
        if timeline == "time":
            column = rr.TimeColumn("time", duration=np.asarray(index, dtype=float)[keep])
        else:
            column = rr.TimeColumn(timeline, sequence=np.asarray(index, dtype=np.int64)[keep])
        self._rec.send_columns(entity, indexes=[column], columns=rr.Scalars.columns(scalars=values[keep]))
