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
from nutmon.service.recording.mcap import ReadReport, RecordedMessage, RecordingWriter, read_messages

__all__ = ["MONITOR_OUTPUTS", "StaticDescription", "monitor_into_recording", "monitor_recording"]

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
    for _, outputs in _monitored(path, settings, only, static, report):
        yield from outputs


def _monitored(
    path: Path,
    settings: MonitorSettings,
    only: str | CraftPattern | None,
    static: list[StaticDescription] | None,
    report: ReadReport | None,
) -> Iterator[tuple[RecordedMessage | None, list[tuple[str, Any]]]]:
    """(the recorded message, the outputs it gave) in recorded order; (None, ...) for the pinned
    descriptions' outputs before the first message."""
    monitor = Monitor(settings, only)
    for craft_id, craft in static or []:
        yield None, list(output_items(monitor.pin(craft_id, craft)))
    # the payloads the recorder kept apart as invalid too: the live monitor saw them (and said so)
    for m in read_messages(path, report, include_invalid=True):
        craft = m.key.split("/")[1] if m.key.count("/") >= 2 else "unknown"
        kind = codec.schema_for_key(m.key)
        if kind == "config":
            yield m, list(output_items(monitor.configure_bytes(m.data, craft)))
        elif kind == "telemetry":
            yield m, list(output_items(monitor.telemetry_bytes(m.data, craft)))
        else:
            yield m, []


MONITOR_OUTPUTS = frozenset({"estimate", "event", "housekeeping"})


def monitor_into_recording(
    src: Path,
    dst: Path,
    settings: MonitorSettings,
    only: str | CraftPattern | None = None,
    static: list[StaticDescription] | None = None,
    report: ReadReport | None = None,
) -> int:
    """A copy of a recording with the monitor's outputs in it, each at the log time of the message that
    gave it (so Foxglove plots them beside the telemetry, and a layout's monitor panels fill); the
    source's own monitor outputs, if any, are replaced. Returns the outputs written."""
    writer = RecordingWriter(dst, flush_interval=3600.0, chunk_size=1024 * 1024, writer=None)
    report = report if report is not None else ReadReport()
    copied = written = 0
    first_ns: int | None = None
    pending: list[tuple[str, Any]] = []  # the pinned descriptions' outputs, at the first message's time
    try:
        for m, outputs in _monitored(src, settings, only, static, report):
            for name, data in report.metadata[copied:]:  # the original's, where they were
                writer.add_metadata(name, data)
            copied = len(report.metadata)
            if m is None:
                pending += outputs
                continue
            if first_ns is None:
                first_ns = m.log_time
                outputs = pending + outputs
            if m.schema not in MONITOR_OUTPUTS:
                writer.add(m.key, m.data, m.log_time, m.publish_time)
            for key, msg in outputs:
                writer.add(key, codec.encode(msg), m.log_time, m.log_time)
                written += 1
        for name, data in report.metadata[copied:]:
            writer.add_metadata(name, data)
    finally:
        writer.finish()
    return written
