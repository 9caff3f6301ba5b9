"""A recording's messages as tables: telemetry, estimates, events and housekeeping, one row per
message, nested fields flattened (`identified.k` -> `identified_k`, an interval `tau_95` -> `tau_95_lo`,
`tau_95_hi`, a 3-vector `rates` -> `rates_x`, `rates_y`, `rates_z`), each with its log time; the unit of
each column in `UNITS` (the Parquet schema's field metadata, a CSV's `.units.csv` beside it).

`nutmon export` writes them; `nutmon.service.notebook.read_recording` gives them as pandas DataFrames.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from nutmon.service.recording.mcap import ReadReport, read_messages

__all__ = ["TABLES", "UNITS", "export_recording", "flatten", "recording_tables", "unit_of"]

TABLES = ("telemetry", "estimate", "event", "housekeeping")  # the message types exported, a table each

# column (or its prefix, the longest that matches) -> unit; "" dimensionless, absent: not a quantity
UNITS: dict[str, str | None] = {
    "t": "s",
    "log_time_ns": "ns since 1970-01-01T00:00:00Z",
    "rates": "rad/s",
    "beta": "rad",
    "spin_rate": "rad/s",
    "nutation_angle": "rad",
    "nutation_frequency": "rad/s",
    "tau": "s",
    "slow_tau": "s",
    "growth_time": "s",
    "decay_rate": "1/s",
    "wobble_w": "rad/s",
    "wobble_beta": "rad",
    "wobble_angle": "rad",
    "zeta_from_wobble": "",
    "identified_k": "N m/rad",
    "identified_b": "N m s/rad",
    "identified_zeta": "",
    "identified_margin": "",
    "identified_stiction_torque": "N m",
    "identified_consistency": "",
    "predicted_tau": "s",
    "predicted_nutation_frequency": "rad/s",
    "predicted_zeta": "",
    "predicted_stability_margin": "",
    "predicted_wobble_amplification": "",
    "predicted_residual_nutation": "rad",
    "predicted_K": "N m/rad",
    "predicted_b": "N m s/rad",
    "predicted_slow_real_tau": "s",
    "estimator_window_start": "s",
    "tau_held": None,  # a flag, not a time
    "window_span": "s",
    "window_start": "s",
    "tau_age": "s",
    "values_tau": "s",
    "values_growth_time": "s",
    "values_beta": "rad",
    "values_w_y": "rad/s",
    "values_K": "N m/rad",
    "values_b": "N m s/rad",
    "values_spin_rate": "rad/s",
}
_AXES = ("x", "y", "z")


def unit_of(column: str) -> str | None:
    """The unit of a flattened column: that of the longest `UNITS` key it starts with (None: none)."""
    best = None
    for key in UNITS:
        if (column == key or column.startswith(key + "_")) and (best is None or len(key) > len(best)):
            best = key
    return UNITS[best] if best is not None else None


def flatten(doc: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """A message document as one flat row (see the module docstring); lists of anything else (the
    what-ifs) as JSON text."""
    row: dict[str, Any] = {}
    for key, value in doc.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            row.update(flatten(value, name + "_"))
        elif isinstance(value, list | tuple) and all(v is None or isinstance(v, int | float) for v in value):
            if len(value) == 2:
                for part, v in zip(("lo", "hi") if name.endswith("95") else ("0", "1"), value, strict=True):
                    row[f"{name}_{part}"] = v
            elif len(value) == 3:
                for axis, v in zip(_AXES, value, strict=True):
                    row[f"{name}_{axis}"] = v
            else:
                row[name] = json.dumps(value)
        elif isinstance(value, list | tuple):
            row[name] = json.dumps(value)
        else:
            row[name] = value
    return row


def _rows(path: str | Path, report: ReadReport | None) -> Iterator[tuple[str, dict[str, Any]]]:
    for m in read_messages(path, report):
        if m.schema in TABLES:
            row = flatten(json.loads(m.data))
            row["log_time_ns"] = m.log_time
            yield m.schema, row


def recording_tables(path: str | Path, report: ReadReport | None = None) -> dict[str, Any]:
    """{table name: pyarrow.Table} of a recording (`TABLES`; a type the recording lacks: no table).
    Columns are the union over the rows in first-seen order (an event's values differ by event)."""
    import pyarrow as pa

    rows: dict[str, list[dict[str, Any]]] = {name: [] for name in TABLES}
    for name, row in _rows(path, report):
        rows[name].append(row)
    out = {}
    for name, items in rows.items():
        if not items:
            continue
        columns: dict[str, None] = {}
        for r in items:
            columns.update(dict.fromkeys(r))
        fields = []
        arrays = []
        for c in columns:
            values = [r.get(c) for r in items]
            arr = pa.array(values) if any(v is not None for v in values) else pa.nulls(len(values))
            if pa.types.is_integer(arr.type) and any(isinstance(v, float) for v in values):
                arr = pa.array(values, type=pa.float64())
            unit = unit_of(c)
            fields.append(pa.field(c, arr.type, metadata={"unit": unit} if unit is not None else None))
            arrays.append(arr)
        out[name] = pa.Table.from_arrays(arrays, schema=pa.schema(fields))
    return out


def export_recording(
    path: str | Path, out_dir: str | Path, fmt: str, report: ReadReport | None = None
) -> dict[str, Path]:
    """Write a recording's tables to `out_dir` as `<name>.parquet` (units in the fields' metadata) or
    `<name>.csv` with `<name>.units.csv` (column, unit); {name: path}."""
    import pyarrow.csv as pcsv
    import pyarrow.parquet as pq

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = {}
    for name, table in recording_tables(path, report).items():
        if fmt == "parquet":
            target = out_dir / f"{name}.parquet"
            pq.write_table(table, target)
        else:
            target = out_dir / f"{name}.csv"
            pcsv.write_csv(table, target)
            with open(out_dir / f"{name}.units.csv", "w", newline="") as f:
                w = csv.writer(f)
                w.writerow(["column", "unit"])
                for field in table.schema:
                    meta = field.metadata or {}
                    w.writerow([field.name, meta.get(b"unit", b"").decode()])
        written[name] = target
    return written
