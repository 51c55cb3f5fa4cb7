"""The fits of a recording as an MCAP file beside it, for MCAP tools: `<recording>.fits.mcap`.

The recording is never modified (the fits live beside it, as `<recording>.fits.json` does); this
file holds the same swing entries (station.io.results) in a form Foxglove and Lichtblick decode
(JSON schemas with one type per field, no null: a value that is not there is left out), on the same
clock as the recording, so that opening both shows each fit at the end of its swing:

    log_time = log_time_origin_ns + round(t_end * 1e9)   [ns; the recording's station.recording
                                                            origin, 0 for a format-1 recording]

Channels (message encoding json, schema encoding jsonschema), one message per swing entry:

    /fit/swings       station.FitSwing: swing, t_start, t_end [s], reason, samples, status, error,
                      model, converged, iterations
    /fit/parameters   station.FitParameters: swing, parameters = [{name, value, sigma, sigma_corrected,
                      sigma_total, unit, status}] (SI; psi_M, theta_M, phi_M [deg])
    /fit/residuals    station.FitResidualRms: swing, channels = [{channel, rms, unit}]

Metadata station.fits: recording (file name), recording_sha256, format_version, software_version,
log_time_origin_ns. Attachment fits.json: the entries as JSON text (every key, nulls included).
The file is created exclusively: an existing file is never replaced.
"""
from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from mcap.writer import CompressionType, Writer

from .. import __version__
from ..errors import RecordingError
from ..series import CHANNEL_UNITS

FITS_MCAP_SUFFIX = ".fits.mcap"
FITS_FORMAT_VERSION = "1"

_S = {"type": "string"}
_N = {"type": "number"}
_I = {"type": "integer"}
_B = {"type": "boolean"}


def _schema(title: str, description: str, properties: dict[str, Any], required: Sequence[str]) -> dict[str, Any]:
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": title,
            "description": description, "type": "object", "properties": properties,
            "required": list(required)}


FIT_SCHEMAS: dict[str, tuple[str, dict[str, Any]]] = {
    "/fit/swings": ("station.FitSwing", _schema(
        "station.FitSwing", "One swing of the recording and how its fit went; times [s] on the recording's axis.",
        {"swing": _I, "t_start": _N, "t_end": _N, "reason": _S, "samples": _I, "status": _S, "error": _S,
         "model": _S, "converged": _B, "iterations": _I},
        ("swing", "status"))),
    "/fit/parameters": ("station.FitParameters", _schema(
        "station.FitParameters", "The estimates of one swing's fit: SI units (psi_M, theta_M, phi_M [deg]).",
        {"swing": _I, "parameters": {"type": "array", "items": {
            "type": "object",
            "properties": {"name": _S, "value": _N, "sigma": _N, "sigma_corrected": _N, "sigma_total": _N,
                           "unit": _S, "status": _S},
            "required": ["name", "unit", "status"]}}},
        ("swing", "parameters"))),
    "/fit/residuals": ("station.FitResidualRms", _schema(
        "station.FitResidualRms", "The residual RMS of one swing's fit per channel, in the channel's unit.",
        {"swing": _I, "channels": {"type": "array", "items": {
            "type": "object", "properties": {"channel": _S, "rms": _N, "unit": _S},
            "required": ["channel", "unit"]}}},
        ("swing", "channels"))),
}


def fits_mcap_path(recording: str | Path) -> Path:
    """<recording>.fits.mcap beside the recording."""
    p = Path(recording)
    return p.with_name(p.name + FITS_MCAP_SUFFIX)


def _present(d: Mapping[str, Any]) -> dict[str, Any]:
    """d without its None values (a JSON null is not decodable by Foxglove: left out instead)."""
    return {k: v for k, v in d.items() if v is not None}


def entry_messages(entry: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """The three messages (by topic) of one .fits.json swing entry."""
    fit = entry.get("fit") or {}
    swing = int(entry["swing"])
    head = _present({
        "swing": swing, "t_start": entry.get("t_start"), "t_end": entry.get("t_end"),
        "reason": entry.get("reason"), "samples": entry.get("samples"), "status": entry.get("status"),
        "error": entry.get("error"), "model": fit.get("model"), "converged": fit.get("converged"),
        "iterations": fit.get("iterations")})
    params = [_present({"name": name, "value": p.get("value"), "sigma": p.get("sigma"),
                        "sigma_corrected": p.get("sigma_corrected"), "sigma_total": p.get("sigma_total"),
                        "unit": p.get("unit", ""), "status": p.get("status", "")})
              for name, p in (fit.get("parameters") or {}).items()]
    rms = [_present({"channel": c, "rms": v, "unit": CHANNEL_UNITS.get(c, "")})
           for c, v in (fit.get("residual_rms") or {}).items()]
    return {"/fit/swings": head, "/fit/parameters": {"swing": swing, "parameters": params},
            "/fit/residuals": {"swing": swing, "channels": rms}}


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def write_fits_mcap(recording: str | Path, entries: Sequence[Mapping[str, Any]], origin_ns: int,
                    out: str | Path | None = None) -> Path:
    """Write the swing entries of a recording as a companion MCAP; returns the path written.

    recording : the recording the fits are of (read for its hash only; never modified)
    entries : .fits.json swing entries (station.io.results.swing_entry)
    origin_ns : the recording's log_time_origin_ns [ns] (0 for a format-1 recording)
    out : the file to create (default <recording>.fits.mcap); RecordingError if it exists
    """
    rec = Path(recording)
    dst = Path(out) if out is not None else fits_mcap_path(rec)
    if dst.resolve() == rec.resolve():
        raise RecordingError(f"{dst}: is the recording itself; the fits go beside it, choose another file")
    try:
        fd = os.open(dst, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0), 0o666)
    except FileExistsError:
        raise RecordingError(f"{dst}: already exists; it is never replaced (remove it or choose another file)") from None
    except OSError as e:
        raise RecordingError(f"{dst}: cannot create: {e.strerror}") from None
    try:
        with os.fdopen(fd, "wb") as f:
            w = Writer(f, compression=CompressionType.NONE)
            w.start(profile="", library=f"station/{__version__}")
            channels = {}
            for topic, (name, schema) in FIT_SCHEMAS.items():
                sid = w.register_schema(name, "jsonschema", json.dumps(schema).encode())
                channels[topic] = w.register_channel(topic, "json", sid)
            w.add_metadata("station.fits", {
                "recording": rec.name, "recording_sha256": _sha256(rec),
                "format_version": FITS_FORMAT_VERSION, "software_version": __version__,
                "log_time_origin_ns": str(int(origin_ns))})
            w.add_attachment(origin_ns, origin_ns, "fits.json", "application/json",
                             (json.dumps(list(entries), indent=1, allow_nan=False) + "\n").encode())
            for k, entry in enumerate(entries):
                t_end = entry.get("t_end")
                stamp = max(0, int(origin_ns) + round(float(t_end) * 1e9)) if t_end is not None else int(origin_ns)
                for topic, message in entry_messages(entry).items():
                    w.add_message(channels[topic], stamp, json.dumps(message, allow_nan=False).encode(),
                                  stamp, k)
            w.finish()
            f.flush()
            os.fsync(f.fileno())
    except BaseException:
        os.unlink(dst)
        raise
    return dst


def recording_origin_ns(metadata: Mapping[str, Mapping[str, str]]) -> int:
    """The log_time origin [ns] of a recording's metadata (station.recording); 0 for format 1."""
    text = metadata.get("station.recording", {}).get("log_time_origin_ns", "")
    return int(text) if text.isdigit() else 0
