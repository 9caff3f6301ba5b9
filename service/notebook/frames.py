"""pandas DataFrames of recordings and of the monitor's outputs (see the package docstring)."""

from __future__ import annotations

from collections.abc import Iterable
from collections.abc import Mapping as MappingType
from pathlib import Path
from typing import Any

from nutmon.schemas import codec
from nutmon.schemas.codec import to_builtins
from nutmon.service.ingest.mapping import Mapping, load_mapping, mapping_from_document
from nutmon.service.ingest.samples import normalise
from nutmon.service.ingest.tables import read_columns, table_columns
from nutmon.service.ingest.write import import_traffic
from nutmon.service.monitor import Monitor, MonitorSettings
from nutmon.service.recording.export import TABLES, flatten, recording_tables, unit_of
from nutmon.service.recording.offline import monitor_recording, output_items
from nutmon.sim.files.spacecraft_file import load_spacecraft
from nutmon.sim.model.spacecraft import Spacecraft

__all__ = ["monitor_frame", "read_recording"]


def read_recording(path: str | Path) -> dict[str, Any]:
    """{"telemetry", "estimate", "event", "housekeeping": pandas.DataFrame} of a recording (those it
    holds), flattened as `nutmon export` writes them; each frame's `attrs["units"]` maps its columns to
    their units."""
    frames = {}
    for name, table in recording_tables(path).items():
        df = table.to_pandas()
        df.attrs["units"] = {f.name: (f.metadata or {}).get(b"unit", b"").decode() for f in table.schema}
        frames[name] = df
    return frames


def monitor_frame(
    data: Any,
    spacecraft: Spacecraft | str | Path | None = None,
    mapping: Mapping | MappingType[str, Any] | str | Path | None = None,
    settings: MonitorSettings | None = None,
) -> dict[str, Any]:
    """The monitor over telemetry: {"estimate", "event", "housekeeping": pandas.DataFrame}.

    data: a pandas DataFrame with the columns the mapping names, a table file (CSV, Parquet, .npz),
    or a recording (.mcap: no mapping). spacecraft: a Spacecraft, a spacecraft file or a preset name
    (for a recording: None takes its own configuration, else this one is pinned). mapping: a Mapping, a
    mapping file, or its document as a dict (the TOML's tables as dicts)."""
    settings = settings or MonitorSettings()
    craft = spacecraft if isinstance(spacecraft, Spacecraft | None) else load_spacecraft(spacecraft)
    if isinstance(data, str | Path) and str(data).endswith(".mcap"):
        static = [(craft.id, craft)] if craft is not None else None
        return _frames(monitor_recording(Path(data), settings, None, static))
    if mapping is None or craft is None:
        raise ValueError("monitor_frame: a table needs its mapping and its spacecraft")
    m = mapping if isinstance(mapping, Mapping) else (
        mapping_from_document(dict(mapping)) if isinstance(mapping, MappingType) else load_mapping(mapping)
    )  # fmt: skip
    if isinstance(data, str | Path):
        cols, source = read_columns(data, m), str(data)
    else:
        import pyarrow as pa

        cols, source = (
            table_columns(pa.Table.from_pandas(data, preserve_index=False), m, "DataFrame"),
            "DataFrame",
        )
    samples, _ = normalise(cols, m, source)

    def run() -> Iterable[tuple[str, Any]]:
        monitor = Monitor(settings)
        for key, msg, _ in import_traffic(samples, craft, m):
            payload, craft_id = codec.encode_fast(msg), key.split("/")[1]  # type: ignore[arg-type]
            if codec.schema_for_key(key) == "config":
                yield from output_items(monitor.configure_bytes(payload, craft_id))
            else:
                yield from output_items(monitor.telemetry_bytes(payload, craft_id))

    return _frames(run())


def _frames(outputs: Iterable[tuple[str, Any]]) -> dict[str, Any]:
    import pandas as pd

    rows: dict[str, list[dict[str, Any]]] = {name: [] for name in TABLES if name != "telemetry"}
    for key, msg in outputs:
        kind = codec.schema_for_key(key)
        if kind in rows:
            rows[kind].append(flatten(to_builtins(msg)))
    frames = {}
    for name, items in rows.items():
        df = pd.DataFrame(items)
        df.attrs["units"] = {c: unit_of(c) or "" for c in df.columns}
        frames[name] = df
    return frames
