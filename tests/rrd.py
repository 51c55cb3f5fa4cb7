"""Reading Rerun .rrd files back, for the tests: rows per entity, scalar and component columns, the
legend names, and the views of the blueprint with the entities each takes in."""
from __future__ import annotations

from pathlib import Path

import numpy as np


def read_rrd(path: str | Path) -> dict[str, int]:
    """Rows logged per entity path (without the leading "/") in the recording store of an .rrd."""
    from rerun.chunk import RrdReader

    rows: dict[str, int] = {}
    for chunk in RrdReader(str(path)).stream():
        entity = chunk.entity_path.lstrip("/")
        rows[entity] = rows.get(entity, 0) + chunk.num_rows
    return rows


def read_scalars(path: str | Path, entity: str, timeline: str = "time") -> tuple[np.ndarray, np.ndarray]:
    """Index and value of every scalar logged to one entity, sorted by index.

    Returns (index, value): index in [s] for "time" and "lag", the sequence number for "iteration" and
    "frequency" [mHz]; value (N,), or (N, m) for an entity with m series.
    """
    import pyarrow as pa
    from rerun.chunk import RrdReader

    want = "/" + entity.lstrip("/")
    index, value = [], []
    for chunk in RrdReader(str(path)).stream():
        if chunk.entity_path != want:
            continue
        batch = chunk.to_record_batch()
        if timeline not in batch.schema.names or "Scalars:scalars" not in batch.schema.names:
            continue
        idx = batch.column(timeline).cast(pa.int64()).to_numpy().astype(float)
        index.append(idx / 1e9 if pa.types.is_duration(batch.schema.field(timeline).type) else idx)
        value.append(np.array(batch.column("Scalars:scalars").to_pylist(), dtype=float))
    if not index:
        return np.empty(0), np.empty(0)
    i, v = np.concatenate(index), np.concatenate(value)
    v = v[:, 0] if v.ndim == 2 and v.shape[1] == 1 else v
    order = np.argsort(i, kind="stable")
    return i[order], v[order]


def _last(column) -> object:
    """The last row's value of a component column, unwrapped from its one-element list."""
    value = column.to_pylist()[-1]
    return value[0] if isinstance(value, list) and len(value) == 1 else value


def read_views(path: str | Path) -> list[dict]:
    """The views of the blueprint sent last to an .rrd: [{"name", "kind" (e.g. "TimeSeries", "3D"),
    "origin", "contents" (the query lines, "$origin" substituted)}]."""
    from rerun.chunk import RrdReader

    import pyarrow as pa

    reader = RrdReader(str(path))

    def sent(store) -> int:   # the store's latest log_time: the blueprint sent last is the one shown
        latest = 0
        for chunk in reader.stream(store=store):
            batch = chunk.to_record_batch()
            if "log_time" in batch.schema.names:
                latest = max(latest, max(batch.column("log_time").cast(pa.int64()).to_pylist()))
        return latest

    blueprint = max(reader.blueprints(), key=sent)
    views: dict[str, dict] = {}
    queries: dict[str, list[str]] = {}
    for chunk in reader.stream(store=blueprint):
        entity = chunk.entity_path
        batch = chunk.to_record_batch()
        names = batch.schema.names
        if entity.startswith("/view/") and "ViewBlueprint:class_identifier" in names:
            view = views.setdefault(entity, {})
            view["kind"] = _last(batch.column("ViewBlueprint:class_identifier"))
            view["origin"] = _last(batch.column("ViewBlueprint:space_origin")) if "ViewBlueprint:space_origin" in names else "/"
            view["name"] = _last(batch.column("ViewBlueprint:display_name")) if "ViewBlueprint:display_name" in names else ""
        if entity.endswith("/ViewContents") and "ViewContents:query" in names:
            queries[entity[: -len("/ViewContents")]] = list(batch.column("ViewContents:query").to_pylist()[-1])
    out = []
    for entity, view in views.items():
        origin = "/" + str(view["origin"]).strip("/")
        lines = queries.get(entity, ["$origin/**"])
        view["contents"] = [line.replace("$origin", origin.rstrip("/") or "") for line in lines]
        out.append(view)
    return out


def view_entities(view: dict, entities) -> list[str]:
    """The entities (paths without the leading "/") a view's contents take in, by its query lines
    ("+ PATH", "- PATH", "PATH/**" for a subtree; the last matching line decides)."""
    def matches(pattern: str, entity: str) -> bool:
        pattern = "/" + pattern.strip().lstrip("/")
        entity = "/" + entity
        if pattern.endswith("/**"):
            root = pattern[:-3]
            return entity == root or entity.startswith(root.rstrip("/") + "/")
        return entity == pattern

    taken = []
    for entity in entities:
        keep = False
        for line in view["contents"]:
            line = line.strip()
            sign, pattern = ("-", line[1:]) if line.startswith("-") else ("+", line.lstrip("+"))
            if matches(pattern.strip(), entity):
                keep = sign == "+"
        if keep:
            taken.append(entity)
    return taken


def read_component(path: str | Path, entity: str, column: str, static: bool | None = None) -> list:
    """Every row of one component column ("Archetype:field") of one entity, in store order (static
    rows only, temporal rows only, or both for static None)."""
    from rerun.chunk import RrdReader

    want = "/" + entity.lstrip("/")
    rows: list = []
    for chunk in RrdReader(str(path)).stream():
        if chunk.entity_path != want or (static is not None and chunk.is_static != static):
            continue
        batch = chunk.to_record_batch()
        if column in batch.schema.names:
            rows.extend(batch.column(column).to_pylist())
    return rows


def series_names(path: str | Path) -> dict[str, list[str]]:
    """The legend names (SeriesLines/SeriesPoints names, static) of every entity that has them."""
    from rerun.chunk import RrdReader

    out: dict[str, list[str]] = {}
    for chunk in RrdReader(str(path)).stream():
        if not chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        for column in ("SeriesLines:names", "SeriesPoints:names"):
            if column in batch.schema.names:
                out[chunk.entity_path.lstrip("/")] = list(batch.column(column).to_pylist()[-1])
    return out
