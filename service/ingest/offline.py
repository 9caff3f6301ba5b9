"""The monitor run over a telemetry table directly (`nutmon monitor --input DATA --mapping MAP`): the
same messages `nutmon import` would write, fed to the monitor in the same order, so that its outputs are
those of the imported recording."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

from nutmon.schemas import codec
from nutmon.service.ingest.mapping import Mapping
from nutmon.service.ingest.samples import ImportSummary, normalise
from nutmon.service.ingest.tables import read_columns
from nutmon.service.ingest.write import import_traffic
from nutmon.service.monitor import Monitor, MonitorSettings
from nutmon.service.recording.offline import output_items
from nutmon.sim.model.spacecraft import Spacecraft

__all__ = ["monitor_table", "read_samples"]


def read_samples(path: str | Path, mapping: Mapping):  # -> tuple[Samples, ImportSummary]
    """A table's samples and what was found (`tables.read_columns`, then `samples.normalise`)."""
    return normalise(read_columns(path, mapping), mapping, str(path))


def monitor_table(
    path: str | Path, mapping: Mapping, craft: Spacecraft, settings: MonitorSettings
) -> tuple[ImportSummary, Iterator[tuple[str, Any]]]:
    """What the table holds, and the monitor's outputs over it: (key, message struct), as
    `recording.offline.monitor_recording` gives them over the imported recording."""
    samples, summary = read_samples(path, mapping)

    def outputs() -> Iterator[tuple[str, Any]]:
        monitor = Monitor(settings)
        for key, msg, _ in import_traffic(samples, craft, mapping):
            data = codec.encode(msg)
            craft_id = key.split("/")[1]
            if codec.schema_for_key(key) == "config":
                yield from output_items(monitor.configure_bytes(data, craft_id))
            else:
                yield from output_items(monitor.telemetry_bytes(data, craft_id))

    return summary, outputs()
