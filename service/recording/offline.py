"""The monitor over a recording, offline: the same core, in recorded order, as `nutmon monitor --input`.

Pure apart from reading the file: the outputs are those a live monitor would have published for the
same messages.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

from nutmon.schemas import codec
from nutmon.schemas.codec import CraftPattern
from nutmon.service.monitor import Monitor, MonitorSettings, Outputs
from nutmon.service.recording.mcap import ReadReport, read_messages

__all__ = ["StaticDescription", "monitor_recording"]

StaticDescription = tuple[str, Any]  # (craft id, Spacecraft): a description from a file, not the bus


def output_items(out: Outputs) -> Iterator[tuple[str, Any]]:
    """(key, message struct) for every output, in the order estimates, events, housekeeping."""
    for topic, items in out.by_topic():
        for craft, msg in items:
            yield codec.monitor_key(craft, topic), msg


def monitor_recording(
    path: Path,
    settings: MonitorSettings,
    only: str | CraftPattern | None = None,
    static: list[StaticDescription] | None = None,
    report: ReadReport | None = None,
) -> Iterator[tuple[str, Any]]:
    """Run the monitor core over a recording in recorded order; yields (key, message struct) outputs.
    `static` descriptions are pinned (`Monitor.pin`): the recording's configurations do not replace them.
    `report` is told what the reading found (damage, a cut)."""
    monitor = Monitor(settings, only)
    for craft_id, craft in static or []:
        yield from output_items(monitor.pin(craft_id, craft))
    # the payloads the recorder kept apart as invalid too: the live monitor saw them (and said so)
    for m in read_messages(path, report, include_invalid=True):
        craft = m.key.split("/")[1] if m.key.count("/") >= 2 else "unknown"
        kind = codec.schema_for_key(m.key)
        if kind == "config":
            yield from output_items(monitor.configure_bytes(m.data, craft))
        elif kind == "telemetry":
            yield from output_items(monitor.telemetry_bytes(m.data, craft))
