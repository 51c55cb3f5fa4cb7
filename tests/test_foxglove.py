"""MCAP viewers decode the station's files: the /imu channel, its clock, and the fits beside it.

Foxglove Studio (open source, up to v1) and its fork Lichtblick decode a JSON-encoded MCAP channel
through its JSON schema with `parseJsonSchema` (packages/mcap-support/src/parseJsonSchema.ts). Its
rules, applied here by `viewer_datatypes` (written from that source, not imported):

  1. a schema, the root and every nested object, must say "type": "object" (the string; a list of
     types is not accepted);
  2. it must have "properties" (the parser iterates over them unconditionally);
  3. every property is either a "oneOf" whose alternatives all have numeric "const" values (an
     enum), or has "type" equal to exactly one of the strings "boolean", "string", "number",
     "integer", "object", "array"; "null", a type list such as ["number", "null"], or no type at
     all is an error ("Unsupported type");
  4. a "string" may carry "contentEncoding" only "base64";
  5. an "array" must give "items" whose "type" is one of "boolean", "string" (no
     contentEncoding), "number", "integer", "object" (itself under rules 1-5).

number and integer become float64, boolean bool, string string. The parser does not check the
values; the viewer then reads each message's keys by the declared types, so the check of each
message here is ours: every key is declared, and its value has the declared JSON type (a null
would be neither a float64 nor anything else).
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from station.cli import main
from station.errors import RecordingError
from station.io.fitsmcap import FIT_SCHEMAS, fits_mcap_path, write_fits_mcap
from station.io.presets import load_preset
from station.io.recording import (FORMAT_VERSION, IMU_SAMPLE_SCHEMA, IMU_SAMPLE_SCHEMA_V1, SCHEMA_NAME,
                                  RecordingWriter, read_recording)

SCALARS = {"boolean": "bool", "string": "string", "number": "float64", "integer": "float64"}


class Unsupported(ValueError):
    """What parseJsonSchema throws."""


def viewer_datatypes(schema: dict, type_name: str, key_path: tuple[str, ...] = ()) -> dict[str, list]:
    """{type name: [(field, type, is_array)]} as parseJsonSchema builds it; Unsupported if it throws."""
    if schema.get("type") != "object":                                              # rule 1
        raise Unsupported(f'Expected "type": "object" for schema {type_name}, got {schema.get("type")!r}')
    props = schema.get("properties")
    if not isinstance(props, dict):                                                 # rule 2
        raise Unsupported(f"{type_name}: no properties")
    out: dict[str, list] = {}
    fields = []
    for name, field in props.items():
        where = ".".join(key_path + (name,))
        if isinstance(field.get("oneOf"), list):                                    # rule 3, enums
            if not all(isinstance(a.get("const"), (int, float)) for a in field["oneOf"]):
                raise Unsupported(f"Unsupported type for {where}: oneOf alternatives must have number values")
            fields.append((name, "uint32", False))
            continue
        kind = field.get("type")
        if not isinstance(kind, str):                                               # rule 3: one string
            raise Unsupported(f"Unsupported type {json.dumps(kind)} for {where}")
        if kind in SCALARS:
            if kind == "string" and field.get("contentEncoding") not in (None, "base64"):   # rule 4
                raise Unsupported(f"Unsupported contentEncoding {field['contentEncoding']!r} in {where}")
            fields.append((name, SCALARS[kind], False))
        elif kind == "object":
            out |= viewer_datatypes(field, f"{type_name}.{name}", key_path + (name,))
            fields.append((name, f"{type_name}.{name}", False))
        elif kind == "array":                                                       # rule 5
            items = field.get("items") or {}
            ik = items.get("type")
            plain = not (ik == "string" and items.get("contentEncoding") is not None)
            if isinstance(ik, str) and ik in SCALARS and plain:
                fields.append((name, SCALARS[ik], True))
            elif ik == "object":
                out |= viewer_datatypes(items, f"{type_name}.{name}", key_path + (name,))
                fields.append((name, f"{type_name}.{name}", True))
            else:
                raise Unsupported(f"Unsupported type {json.dumps(ik)} for array item {where}")
        else:                                                                       # "null" and the rest
            raise Unsupported(f"Unsupported type {json.dumps(kind)} for {where}")
    out[type_name] = fields
    return out


JSON_TYPES = {"float64": (int, float), "bool": (bool,), "string": (str,), "uint32": (int,)}


def check_message(value: dict, datatypes: dict, type_name: str) -> None:
    """Every key of a message declared, with a value of its declared type (no null)."""
    declared = {f: (t, arr) for f, t, arr in datatypes[type_name]}
    for key, v in value.items():
        assert key in declared, f"{type_name}: key {key} not in the schema"
        t, is_array = declared[key]
        for item in (v if is_array else [v]):
            assert item is not None, f"{type_name}.{key}: null"
            if t in datatypes:
                check_message(item, datatypes, t)
            else:
                ok = JSON_TYPES[t]
                assert isinstance(item, ok) and not (t == "float64" and isinstance(item, bool)), \
                    f"{type_name}.{key}: {item!r} is not {t}"


def read_mcap(path: Path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        messages = list(reader.iter_messages())
        attachments = list(reader.iter_attachments())
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    return summary, messages, attachments, metadata


@pytest.fixture
def rig():
    return load_preset("beaver")


# --- the rules themselves --------------------------------------------------------------------------

def test_the_rules_reject_what_the_viewer_rejects():
    """The format-1 schema (type lists with "null") fails, as it did in Foxglove; so do the others."""
    with pytest.raises(Unsupported, match=r'Unsupported type \["integer", "null"\] for seq'):
        viewer_datatypes(IMU_SAMPLE_SCHEMA_V1, SCHEMA_NAME)
    for bad in ({"type": ["object"], "properties": {}}, {"type": "object"},
                {"type": "object", "properties": {"x": {"type": "null"}}},
                {"type": "object", "properties": {"x": {}}},
                {"type": "object", "properties": {"x": {"type": "array", "items": {"type": ["number", "null"]}}}},
                {"type": "object", "properties": {"x": {"type": "string", "contentEncoding": "hex"}}}):
        with pytest.raises(Unsupported):
            viewer_datatypes(bad, "T")


def test_the_imu_schema_decodes():
    types = viewer_datatypes(IMU_SAMPLE_SCHEMA, SCHEMA_NAME)
    assert types == {SCHEMA_NAME: [("t", "float64", False), ("t_acq", "float64", False),
                                   ("seq", "float64", False)] + [(c, "float64", False)
                                                                 for c in ("p", "q", "r", "ax", "ay", "az")]}
    assert IMU_SAMPLE_SCHEMA["required"] == ["t", "t_acq"]


# --- a recording as a viewer reads it ---------------------------------------------------------------

def test_a_recording_decodes_with_absent_channels_left_out(tmp_path, rig):
    path = tmp_path / "a.mcap"
    with RecordingWriter(path, rig) as w:
        w.write(0.0, 0.05, [0.1, np.nan, 0.0, np.nan, np.nan, np.nan], seq=None)
        w.write(0.05, 0.1, [0.1, 0.2, 0.0, 1.0, 2.0, -9.8], seq=4)
    summary, messages, _, _ = read_mcap(path)
    (channel,) = summary.channels.values()
    schema = summary.schemas[channel.schema_id]
    assert (schema.encoding, channel.message_encoding) == ("jsonschema", "json")
    types = viewer_datatypes(json.loads(schema.data), schema.name)
    decoded = [json.loads(m.data) for _, _, m in messages]
    for d in decoded:
        check_message(d, types, schema.name)
    assert decoded[0] == {"t": 0.0, "t_acq": 0.05, "p": 0.1, "r": 0.0}
    rec = read_recording(path)
    assert np.isnan(rec.series.y[0, 1]) and rec.series.meta["seq"] == [None, 4]
    assert rec.metadata["station.recording"]["format_version"] == FORMAT_VERSION == "2"


def test_one_absolute_clock_and_no_clamping(tmp_path, rig):
    """log_time = origin + t for every sample, negative t too: at 1 kHz from t = -0.05 s no two
    samples share a log_time (before: ~50 at 0); publish_time <= log_time; the rig attachment and
    the origin are the same wall-clock instant."""
    import time
    path = tmp_path / "a.mcap"
    before = time.time_ns()
    t = np.arange(-50, 200) / 1000.0
    with RecordingWriter(path, rig) as w:
        for k, tk in enumerate(t):
            w.write(float(tk), float(tk) + 0.05, [0.0] * 6, seq=k)
    after = time.time_ns()
    _, messages, attachments, metadata = read_mcap(path)
    origin = int(metadata["station.recording"]["log_time_origin_ns"])
    assert before <= origin <= after                 # the Unix time the file was opened, not 1970
    log = np.array([m.log_time for _, _, m in messages])
    assert list(log) == [origin + round(tk * 1e9) for tk in t]
    assert len(set(log)) == len(t) and np.all(np.diff(log) > 0)
    assert all(m.publish_time <= m.log_time for _, _, m in messages)
    assert attachments[0].log_time == origin
    # the device's clock stays in the message
    assert [json.loads(m.data)["t_acq"] for _, _, m in messages][:2] == [-0.05 + 0.05, -0.049 + 0.05]


def test_a_format_1_recording_still_reads(tmp_path, rig):
    """Written as the format-1 writer did: nulls, every key present, log_time from 0 clamped,
    publish_time = t_acq."""
    path = tmp_path / "old.mcap"
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.NONE)
        w.start()
        w.add_attachment(0, 0, "rig.toml", "application/toml", rig.text.encode())
        w.add_metadata("station.recording", {"format_version": "1", "filter_delay_removed": "true"})
        sid = w.register_schema(SCHEMA_NAME, "jsonschema", json.dumps(IMU_SAMPLE_SCHEMA_V1).encode())
        cid = w.register_channel("/imu", "json", sid)
        for k in range(3):
            t = -0.05 + 0.05 * k
            sample = {"t": t, "t_acq": t + 0.05, "seq": None if k == 0 else k, "p": 0.1 * k, "q": None,
                      "r": 0.0, "ax": 1.0, "ay": None, "az": -9.8}
            w.add_message(cid, max(0, round(t * 1e9)), json.dumps(sample).encode(), round((t + 0.05) * 1e9))
        w.finish()
    rec = read_recording(path)
    assert rec.complete and len(rec.series) == 3
    assert rec.series.meta["seq"] == [None, 1, 2]
    assert np.isnan(rec.series.y[:, 1]).all() and np.isnan(rec.series.y[:, 4]).all()
    assert rec.series.y[2, 0] == pytest.approx(0.2) and rec.series.t[0] == -0.05
    assert rec.series.present == ("p", "r", "ax", "az")


# --- the fits beside it ------------------------------------------------------------------------------

def test_fit_schemas_decode():
    for topic, (name, schema) in FIT_SCHEMAS.items():
        viewer_datatypes(schema, name)


def test_fits_mcap_decodes_on_the_recording_clock_and_never_replaces(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["simulate", "--physics", "linear", "--seconds", "15", "-o", "sw.mcap"]) == 0
    digest = hashlib.sha256(Path("sw.mcap").read_bytes()).hexdigest()
    out = fits_mcap_path("sw.mcap")
    assert out.name == "sw.mcap.fits.mcap"
    assert main(["fit", "sw.mcap", "--model", "linear", "--fits-mcap", str(out)]) == 0
    capsys.readouterr()
    summary, messages, attachments, metadata = read_mcap(out)
    origin = int(read_recording("sw.mcap").metadata["station.recording"]["log_time_origin_ns"])
    assert metadata["station.fits"]["recording_sha256"] == digest
    assert metadata["station.fits"]["log_time_origin_ns"] == str(origin)
    topics = {c.id: c.topic for c in summary.channels.values()}
    assert sorted(topics.values()) == ["/fit/parameters", "/fit/residuals", "/fit/swings"]
    seen = {}
    for schema, channel, m in messages:
        types = viewer_datatypes(json.loads(schema.data), schema.name)
        value = json.loads(m.data)
        check_message(value, types, schema.name)
        seen[channel.topic] = (m.log_time, value)
    log_time, swing = seen["/fit/swings"]
    assert swing["status"] == "fitted" and swing["converged"] is True and "error" not in swing
    assert log_time == origin + round(swing["t_end"] * 1e9)
    params = {p["name"]: p for p in seen["/fit/parameters"][1]["parameters"]}
    assert params["Iy_B"]["unit"] == "kg m^2" and params["Iy_B"]["value"] == pytest.approx(7000, rel=1e-3)
    assert [a.name for a in attachments] == ["fits.json"]
    # created exclusively: a second run is one line, exit 2, and the file and the recording are unchanged
    before = out.read_bytes()
    assert main(["fit", "sw.mcap", "--model", "linear", "--fits-mcap", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "exists already" in err
    assert out.read_bytes() == before
    assert hashlib.sha256(Path("sw.mcap").read_bytes()).hexdigest() == digest
    with pytest.raises(RecordingError, match="is the recording itself"):
        write_fits_mcap("sw.mcap", [], origin, "sw.mcap")
