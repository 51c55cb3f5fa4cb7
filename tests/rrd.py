"""Reading Rerun .rrd files back, for the tests: rows per entity and scalar columns."""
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

    Returns (index, value): index in [s] for "time", iteration number for "iteration".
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
        value.append(batch.column("Scalars:scalars").flatten().to_numpy(zero_copy_only=False))
    if not index:
        return np.empty(0), np.empty(0)
    i, v = np.concatenate(index), np.concatenate(value)
    order = np.argsort(i, kind="stable")
    return i[order], v[order]
