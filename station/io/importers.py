"""Import IMU logs from other tools into an ImuSeries.

CSV: one header line, then one sample per row. Columns are found by header name (case-insensitive):
    t            acquisition time [s]
    p, q, r      body rates in F_M [rad/s]
    ax, ay, az   specific forces in F_M [m/s^2]
or mapped (CLI syntax ``--map t=Time:ms --map q=yGyro:deg/s``, see parse_map). The anti-aliasing
filter delay is removed on import: t = t_acq - rig.filter_delay.

Rows that hold no sample are dropped, not reported:
  - empty rows: every mapped channel field empty (blank lines, comment or status rows);
  - a trailing summary block (loggers append "Flip Data"/"Impact Data" rows with t = 0 or a small t):
    the rows at the end of the file whose t does not continue the time axis (t not a number, or not
    after the last sample's t), provided an empty row separates them from the samples, or their t
    is 0.0 after a positive t.
A channel column that is blank in every sample is taken as not measured (the channel is NaN).
Any other unusable field is a DataError naming the file, the line and the column.
"""
from __future__ import annotations

import csv
import math
from collections.abc import Mapping
from operator import itemgetter
from pathlib import Path

import numpy as np

from ..constants import G0, MIN_IMPORT_SECONDS, MIN_SAMPLES
from ..errors import DataError
from .files import open_input
from ..rig import Rig
from ..series import CHANNELS, ImuSeries

TIME_UNITS: dict[str, float] = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6}
RATE_UNITS: dict[str, float] = {"rad/s": 1.0, "deg/s": math.pi / 180.0}
FORCE_UNITS: dict[str, float] = {"m/s^2": 1.0, "m/s2": 1.0, "g": G0}
UNITS: dict[str, dict[str, float]] = {
    "t": TIME_UNITS,
    **{c: RATE_UNITS for c in ("p", "q", "r")},
    **{c: FORCE_UNITS for c in ("ax", "ay", "az")},
}
MAX_RATE = 20.0  # [rad/s] beyond this a swinging aircraft's rates are not plausible
MAX_FORCE = 100.0  # [m/s^2] likewise for specific forces

ColumnMap = dict[str, tuple[str, str | None]]


def parse_map(spec: str) -> tuple[str, tuple[str, str | None]]:
    """One ``--map CHANNEL=COLUMN[:UNIT]`` option as (channel, (column, unit or None)).

    channel : t, p, q, r, ax, ay or az (case-insensitive)
    unit : t: s, ms, us; p q r: rad/s, deg/s; ax ay az: m/s^2, g. None: the SI default.
    """
    name, eq, rest = spec.partition("=")
    channel = name.strip().lower()
    usage = f"--map {spec}: expected CHANNEL=COLUMN[:UNIT], e.g. q=yGyro:deg/s"
    if not eq or not channel or not rest.strip():
        raise DataError(usage)
    if channel not in UNITS:
        raise DataError(f"--map {spec}: unknown channel {name.strip()!r} "
                        f"(expected one of: t, {', '.join(CHANNELS)})")
    column, colon, unit = rest.rpartition(":")
    if not colon:
        column, unit = rest, None
    else:
        unit = unit.strip()
        if unit not in UNITS[channel]:
            raise DataError(f"--map {spec}: unknown unit {unit!r} for {channel} "
                            f"(expected one of: {', '.join(UNITS[channel])})")
    column = column.strip()
    if not column:
        raise DataError(usage)
    return channel, (column, unit)


def _default_unit(channel: str) -> str:
    return next(iter(UNITS[channel]))


def _column(fields: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Floats of one column's fields (NaN where a field is not a number) and where fields are blank."""
    try:
        # the fast path: float() rejects blank fields, so a column that converts holds none
        return np.fromiter(map(float, fields), float, len(fields)), np.zeros(len(fields), bool)
    except ValueError:
        pass
    text = np.array(fields, dtype=str)
    blank = np.strings.strip(text) == ""
    values = np.empty(len(fields))
    for i, field_ in enumerate(fields):
        try:
            values[i] = float(field_)
        except ValueError:
            values[i] = np.nan
    return values, blank


def _summary_start(t: np.ndarray, separated: np.ndarray) -> int:
    """Index of the first row of the trailing summary block (len(t) if there is none).

    t : time of each non-empty row, NaN where not a number
    separated : whether an empty row lies just before each row
    """
    start = t.size
    tail_max = -math.inf
    all_zero = True
    for s in range(t.size - 1, 0, -1):
        if math.isnan(t[s]):
            all_zero = False
        else:
            tail_max = max(tail_max, t[s])
            all_zero = all_zero and t[s] == 0.0
        prev = t[s - 1]
        if not (math.isfinite(prev) and tail_max <= prev):
            break
        if separated[s] or (all_zero and prev > 0.0):
            start = s
    return start


def import_csv(path: str | Path, rig: Rig, maps: Mapping[str, tuple[str, str | None]] | None = None,
               partial: bool = False) -> ImuSeries:
    """An ImuSeries from a CSV log, with the rig's filter delay removed.

    path : the CSV file (header line, then samples)
    rig : the rig; its filter_delay [s] is subtracted from the logged times
    maps : channel -> (column, unit or None), from parse_map; unmapped channels use their own names
    partial : drop the lines with a stray quote (listed in meta["dropped_bad_lines"]) instead of
        refusing the file
    Raises DataError (one line: file, line, column, what was expected and found) if the data are unusable.

    A log holds one sample per line: a quote that a line does not close would, read as CSV, run
    its field over the line ends and swallow every later row; such a line is refused by number.
    """
    where = str(path)
    maps = dict(maps or {})
    for channel in maps:
        if channel not in UNITS:
            raise DataError(f"{where}: unknown channel {channel!r} in the column map "
                            f"(expected one of: t, {', '.join(CHANNELS)})")
    f = open_input(path, DataError, "file", "a CSV file", "r", newline="", encoding="utf-8-sig",
                   errors="replace")
    with f:
        reader = csv.reader(f)
        try:
            header = next(reader, None)
            if header is None or not any(h.strip() for h in header):
                raise DataError(f"{where}: empty file (expected a header line naming the columns)")
            names = [h.strip() for h in header]
            columns, units = _resolve_columns(names, maps, where)
            idx = list(columns.values())
            width = max(idx) + 1
            get = itemgetter(*idx)
            pad = [""] * width
            rows: list[tuple[str, ...]] = []
            lines: list[int] = []
            first = prev = reader.line_num
            spanned = False
            for row in reader:
                if reader.line_num > prev + 1:
                    spanned = True     # a quoted field ran over a line end
                    break
                prev = reader.line_num
                if len(row) < width:
                    row = row + pad[len(row):]
                rows.append(get(row))
                lines.append(reader.line_num)
        except csv.Error as e:
            raise DataError(f"{where}: line {reader.line_num}: not valid CSV: {e}") from None
        dropped: list[int] = []
        if spanned:
            f.seek(0)
            rows, lines, dropped = _rows_by_line(f, first, width, get, where, partial)
    if not rows:
        raise DataError(f"{where}: header only, no data rows")
    labels = {c: names[i] for c, i in columns.items()}
    series = _series(list(zip(*rows)), np.array(lines), labels, units, rig, where)
    series.meta["dropped_bad_lines"] = dropped
    return series


def _rows_by_line(f, header_lines: int, width: int, get, where: str, partial: bool
                  ) -> tuple[list[tuple[str, ...]], list[int], list[int]]:
    """The mapped fields of each line after the header, each line read as CSV on its own; the
    numbers of the lines dropped for a stray quote (an odd number of '"'), or DataError unless partial."""
    rows: list[tuple[str, ...]] = []
    lines: list[int] = []
    dropped: list[int] = []
    pad = [""] * width
    for number, line in enumerate(f, start=1):
        if number <= header_lines:
            continue
        if line.count('"') % 2:
            if not partial:
                raise DataError(f'{where}: line {number}: a stray quote (") that the line does not close; '
                                "read as CSV it swallows every line after it: remove it, or --partial "
                                "drops the line")
            dropped.append(number)
            continue
        try:
            row = next(csv.reader([line]), [])
        except csv.Error as e:
            raise DataError(f"{where}: line {number}: not valid CSV: {e}") from None
        if len(row) < width:
            row = row + pad[len(row):]
        rows.append(get(row))
        lines.append(number)
    return rows, lines, dropped


def _resolve_columns(names: list[str], maps: ColumnMap, where: str
                     ) -> tuple[dict[str, int], dict[str, str]]:
    """Column index and unit of each channel found; t first."""
    lower = [n.lower() for n in names]
    shown = ", ".join(names)
    columns: dict[str, int] = {}
    units: dict[str, str] = {}
    for channel in ("t", *CHANNELS):
        column, unit = maps.get(channel, (channel, None))
        hits = [i for i, n in enumerate(lower) if n == column.lower()]
        if len(hits) > 1:
            raise DataError(f"{where}: column {column} appears {len(hits)} times in the header; "
                            f"map {channel} to one column by a unique name")
        if not hits:
            if channel in maps:
                raise DataError(f"{where}: mapped column {column} (--map {channel}={column}) "
                                f"not in the header (columns: {shown})")
            if channel == "t":
                raise DataError(f"{where}: no t column (columns: {shown}); "
                                "map the time column with --map t=COL[:s|ms|us]")
            continue
        columns[channel] = hits[0]
        units[channel] = unit or _default_unit(channel)
    if len(columns) == 1:
        raise DataError(f"{where}: no channel columns: expected one or more of "
                        f"{', '.join(CHANNELS)} (columns: {shown}); map them with --map p=COL")
    return columns, units


def _series(fields: list[tuple[str, ...]], lines: np.ndarray, labels: dict[str, str],
            units: dict[str, str], rig: Rig, where: str) -> ImuSeries:
    """Check and convert the mapped columns' fields (t, then the channels in `labels` order)."""
    names = list(labels)
    converted = [_column(col) for col in fields]
    values = np.column_stack([v for v, _ in converted])
    empty = np.logical_and.reduce([b for _, b in converted[1:]])
    kept = np.flatnonzero(~empty)
    if kept.size == 0:
        raise DataError(f"{where}: no data rows (every row has its channel fields empty)")
    separated = np.diff(kept, prepend=-1) > 1
    start = _summary_start(values[kept, 0], separated)
    dropped_empty = lines[empty].tolist()
    dropped_summary = lines[kept[start:]].tolist()
    rows = kept[:start]
    values, lines = values[rows], lines[rows]
    # a channel column left blank in every sample was not measured: the channel is absent
    cols = [0] + [j for j in range(1, len(names)) if not converted[j][1][rows].all()]
    blank_columns = [labels[names[j]] for j in range(len(names)) if j not in cols]
    names, fields, values = [names[j] for j in cols], [fields[j] for j in cols], values[:, cols]
    labels = {n: labels[n] for n in names}
    units = {n: units[n] for n in names}

    bad = ~np.isfinite(values)
    if bad.any():
        i, j = np.argwhere(bad)[0]  # the first bad field in file order
        text = fields[j][rows[i]].strip()
        found = f'"{text}"' if text else "an empty field"
        raise DataError(f"{where}: line {lines[i]}, column {labels[names[j]]} ({names[j]}): "
                        f"expected {'a time' if j == 0 else 'a number'}, found {found}")

    t_acq = values[:, 0] * TIME_UNITS[units["t"]]
    dt = np.diff(t_acq)
    back = np.flatnonzero(dt <= 0)
    if back.size:
        k = back[0]
        a, b = lines[k], lines[k + 1]
        if dt[k] == 0:
            raise DataError(f"{where}: duplicate time at line {b}: t = {t_acq[k + 1]:.9g} s "
                            f"on lines {a} and {b}")
        raise DataError(f"{where}: time goes backwards at line {b}: t = {t_acq[k + 1]:.9g} s "
                        f"after {t_acq[k]:.9g} s on line {a}")
    if t_acq.size < MIN_SAMPLES:
        raise DataError(f"{where}: too short: {t_acq.size} samples, need at least {MIN_SAMPLES}")
    span = t_acq[-1] - t_acq[0]
    if span < MIN_IMPORT_SECONDS:
        raise DataError(f"{where}: too short: {span:.3g} s of data, need at least {MIN_IMPORT_SECONDS:g} s")

    y = np.full((t_acq.size, len(CHANNELS)), np.nan)
    for j, name in enumerate(names[1:], start=1):
        y[:, CHANNELS.index(name)] = values[:, j] * UNITS[name][units[name]]
    _check_plausible(y, labels, units, where)
    meta = {
        "source": where,
        "format": "csv",
        "columns": dict(labels),
        "units": dict(units),
        "filter_delay": rig.filter_delay,
        "dropped_empty_lines": dropped_empty,
        "dropped_summary_lines": dropped_summary,
        "blank_columns": blank_columns,
    }
    return ImuSeries(t_acq - rig.filter_delay, y, t_acq, meta)


def _check_plausible(y: np.ndarray, labels: dict[str, str], units: dict[str, str], where: str) -> None:
    """DataError if rates or specific forces are too large to come from a swing: wrong units."""
    for group, limit, unit in ((("p", "q", "r"), MAX_RATE, "rad/s"), (("ax", "ay", "az"), MAX_FORCE, "m/s^2")):
        present = [c for c in group if c in labels]
        if not present:
            continue
        peaks = {c: float(np.max(np.abs(y[:, CHANNELS.index(c)]))) for c in present}
        c = max(peaks, key=peaks.get)
        if peaks[c] <= limit:
            continue
        col = labels[c]
        head = (f"{where}: {'rates' if unit == 'rad/s' else 'specific forces'} reach "
                f"{peaks[c]:.3g} {unit} in column {col} ({c}), more than {limit:g} {unit}")
        if unit == "rad/s" and units[c] == "rad/s":
            raise DataError(f"{head}: were they logged in deg/s? use --map {c}={col}:deg/s")
        if unit == "m/s^2" and units[c] != "g":
            raise DataError(f"{head}: check the units (mg or cm/s^2?); supported: m/s^2, g "
                            f"(--map {c}={col}:g)")
        raise DataError(f"{head}: implausible for a pendulum swing even in {units[c]}")
