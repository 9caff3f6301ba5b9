"""MCAP recordings of nutmon traffic: writing (crash-tolerant), reading (also truncated files), repair,
and a summary, over the `mcap` package.

Every key is its own channel (topic = the Zenoh key), with the JSON Schema of its message type from
`schemas/` as the channel schema (encoding `jsonschema`, message encoding `json`), so the file opens in
Foxglove or any MCAP reader without this project.

One rule for bad payloads, on every key: a payload that is not a valid message of its key's type (the
contract's keys; any other key: a JSON object) is kept apart, not dropped and not mixed in: it goes to
the channel `invalid/<key>` (no schema, encoding `application/octet-stream`, metadata
`{"nutmon.invalid_for": key, "nutmon.reason": ...}` of its first), is counted per key, and `info`
shows the counts. The readers skip those channels unless asked (`include_invalid`).

Times are Unix-epoch ns: log_time = when the recorder received the message (wall clock),
publish_time = when it was sent (the sample's Zenoh timestamp, the sending session's clock); the
reference recordings (`make-reference`) have both at 2026-01-01T00:00:00Z + message time. The message
time itself stays in the payload's `t`; sequence = its `seq`. Chunks are zstd-compressed, small, and
flushed to disk at least every `flush_interval` seconds, so a recorder killed with SIGKILL loses at most
that much.
"""

from __future__ import annotations

import math
import mmap
import struct
import sys
import time
from collections import Counter, defaultdict
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import msgspec
from mcap.records import Channel, Message, Metadata, Schema
from mcap.writer import CompressionType

from nutmon.schemas import codec
from nutmon.schemas.errors import RecordingError
from nutmon.schemas.messages import Config, Stamp, Truth
from nutmon.schemas.version import nutmon_version
from nutmon.service.recording.chunks import BuiltChunk, ChunkWriter
from nutmon.service.recording.records import (
    MAGIC,
    MAX_CHUNK_BYTES,
    MAX_RECORD_BYTES,
    Cut,
    Damage,
    file_records,
    read_summary,
)

__all__ = [
    "CHUNK_SIZE",
    "FLUSH_INTERVAL",
    "FRAME_TRANSFORM",
    "INVALID_PREFIX",
    "LIBRARY",
    "MAX_CHUNK_BYTES",
    "MAX_RECORD_BYTES",
    "RECORDING_METADATA",
    "REPAIR_METADATA",
    "RUN_METADATA",
    "ReadReport",
    "RecordedMessage",
    "RecordingInfo",
    "RecordingWriter",
    "damage_status",
    "frame_topic",
    "frame_transform_schema",
    "frame_transforms",
    "payload_problem",
    "read_messages",
    "recording_info",
    "repair",
]

CHUNK_SIZE = 64 * 1024
FLUSH_INTERVAL = 0.5  # s of wall time
LIBRARY = f"nutmon {nutmon_version()}"
# Metadata records: one `RECORDING_METADATA` at the start (who wrote the file, when), one `RUN_METADATA`
# per spacecraft and run when its first configuration is recorded (what ran)
RECORDING_METADATA = "nutmon.recording"
RUN_METADATA = "nutmon.run"
REPAIR_METADATA = "nutmon.repair"  # written by `repair` into a file made from a damaged or cut one


_STAMP = msgspec.json.Decoder(Stamp)


INVALID_PREFIX = "invalid/"  # the quarantine channel of key K is INVALID_PREFIX + K
# Derived channels for Foxglove, beside the bus's: the spacecraft attitude and the boom hinge as the
# well-known foxglove.FrameTransform, from truth messages (topic /nutmon/<craft>/tf: not a bus key, so
# readers and replay leave it out unless asked)
FRAME_TRANSFORM = "foxglove.FrameTransform"


def frame_topic(craft: str) -> str:
    """The derived foxglove.FrameTransform topic of one spacecraft."""
    return f"/nutmon/{craft}/tf"


def frame_transform_schema() -> str:
    from importlib import resources

    return resources.files("nutmon.schemas").joinpath(f"{FRAME_TRANSFORM}.json").read_text(encoding="utf-8")


def frame_transforms(
    craft: str, truth: Truth, hinge_position: tuple[float, float, float], time_ns: int
) -> list[dict]:
    """foxglove.FrameTransform messages for one truth sample: world -> <craft>/body (the attitude, body 1
    to inertial) and <craft>/body -> <craft>/boom (at the hinge, rotated by beta about body X, the
    hinge axis). Empty where the truth carries no attitude (the linear model)."""
    if truth.quaternion is None:
        return []
    w, x, y, z = truth.quaternion
    stamp = {"sec": time_ns // 1_000_000_000, "nsec": time_ns % 1_000_000_000}
    half = 0.5 * truth.beta
    hx, hy, hz = hinge_position
    return [
        {
            "timestamp": stamp,
            "parent_frame_id": "world",
            "child_frame_id": f"{craft}/body",
            "translation": {"x": 0.0, "y": 0.0, "z": 0.0},
            "rotation": {"x": x, "y": y, "z": z, "w": w},
        },
        {
            "timestamp": stamp,
            "parent_frame_id": f"{craft}/body",
            "child_frame_id": f"{craft}/boom",
            "translation": {"x": hx, "y": hy, "z": hz},
            "rotation": {"x": math.sin(half), "y": 0.0, "z": 0.0, "w": math.cos(half)},
        },
    ]


def payload_problem(key: str, payload: bytes) -> str | None:
    """Why `payload` is not a valid message for `key` (its contract type, or a JSON object for a key
    outside the contract); None if it is one."""
    if codec.schema_for_key(key) is None:
        try:
            _STAMP.decode(payload)
        except (msgspec.ValidationError, msgspec.DecodeError, RecursionError) as exc:
            return f"not a JSON object with numeric t and seq: {exc}"
        return None
    try:
        codec.decode_for_key(key, payload)
    except codec.MessageError as exc:
        return str(exc)
    return None


class RecordingWriter:
    """Write messages to an MCAP file; `add` keeps invalid payloads apart (see the module docstring)."""

    def __init__(
        self,
        path: str | Path,
        flush_interval: float = FLUSH_INTERVAL,
        chunk_size: int = CHUNK_SIZE,
        writer: str | None = "nutmon record",
        start_wall_ns: int | None = None,
    ) -> None:
        """`writer` and `start_wall_ns` (Unix ns, default now) go into the file's recording metadata;
        writer None: no metadata records of its own (a copy brings the original's, `add_metadata`)."""
        self.path = Path(path)
        self._file: IO[bytes] = open(self.path, "wb")  # noqa: SIM115 (closed in finish)
        self._writer = ChunkWriter(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._chunk_size = chunk_size
        self._writer.start(profile="", library=LIBRARY)
        self._describes_runs = writer is not None
        self._hinges: dict[str, tuple[float, float, float]] = {}  # craft -> hinge position (configs)
        self._tf_channels: dict[str, int] = {}
        self._tf_schema = 0
        self.derived: Counter[str] = Counter()  # topic -> derived messages written
        self._runs: set[tuple[str, str]] = set()  # (craft, run) already described
        if writer is not None:
            start = time.time_ns() if start_wall_ns is None else start_wall_ns
            self.add_metadata(
                RECORDING_METADATA,
                {
                    "nutmon_version": nutmon_version(),
                    "writer": writer,
                    "start_wall_time": _iso_utc(start),
                    "start_wall_time_ns": str(start),
                },
            )
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self.flush_interval = flush_interval
        self._last_flush = time.monotonic()
        self.counts: Counter[str] = Counter()
        self.invalid: Counter[str] = Counter()  # key -> payloads kept apart as invalid
        self._quarantine: dict[str, int] = {}
        self._finished = False

    def _channel(self, key: str) -> int:
        cid = self._channels.get(key)
        if cid is None:
            name = codec.schema_for_key(key)
            sid = 0
            if name is not None:
                sid = self._schemas.get(name, 0)
                if not sid:
                    sid = self._writer.register_schema(
                        name=f"nutmon.{name}", encoding="jsonschema", data=codec.schema_text(name).encode()
                    )
                    self._schemas[name] = sid
            cid = self._writer.register_channel(topic=key, message_encoding="json", schema_id=sid)
            self._channels[key] = cid
        return cid

    def _quarantine_channel(self, key: str, reason: str) -> int:
        cid = self._quarantine.get(key)
        if cid is None:
            cid = self._writer.register_channel(
                topic=INVALID_PREFIX + key,
                message_encoding="application/octet-stream",
                schema_id=0,
                metadata={"nutmon.invalid_for": key, "nutmon.reason": reason[:500]},
            )
            self._quarantine[key] = cid
        return cid

    def add(
        self, key: str, payload: bytes, log_time_ns: int | None = None, publish_time_ns: int | None = None
    ) -> bool:
        """Record one message; False if it is not a valid message for its key: then it is kept apart on
        `invalid/<key>` and counted in `invalid`. Times are Unix-epoch ns: log_time when it was recorded
        (default now), publish_time when it was sent (default log_time); the message time stays in the
        payload."""
        log_time = time.time_ns() if log_time_ns is None else log_time_ns
        problem = payload_problem(key, payload)
        if problem is not None:
            self.invalid[key] += 1
            self._writer.add_message(
                channel_id=self._quarantine_channel(key, problem),
                log_time=log_time,
                data=bytes(payload),
                publish_time=log_time,
                sequence=self.invalid[key] & 0xFFFFFFFF,
            )
            self.flush_if_due()
            return False
        stamp = _STAMP.decode(payload)
        kind = codec.schema_for_key(key)
        if kind == "config":
            self._config(payload)
        elif kind == "truth":
            self._derive_frames(codec.decode_as(payload, Truth), log_time)
        self._writer.add_message(
            channel_id=self._channel(key),
            log_time=log_time,
            data=bytes(payload),
            publish_time=log_time if publish_time_ns is None else publish_time_ns,
            sequence=stamp.seq & 0xFFFFFFFF,
        )
        self.counts[key] += 1
        self.flush_if_due()
        return True

    def channel_for(self, key: str) -> int:
        """The channel id of `key` (registered with its schema the first time): for `build_chunks`."""
        return self._channel(key)

    def add_chunks(self, key: str, chunks: Iterable[BuiltChunk]) -> None:
        """Record whole chunks of `key`'s messages that nutmon made itself from checked values
        (`build_chunks` over `channel_for(key)`; an import's telemetry): a twentieth of `add`'s
        cost. With an mcap whose Writer does not take them, their messages one record at a time."""
        if codec.schema_for_key(key) in ("config", "truth"):
            raise ValueError(f"add_chunks: {key} needs add (its side records)")
        cid = self._channel(key)
        for chunk in chunks:
            if chunk.channel_id != cid:
                raise ValueError(f"add_chunks: a chunk of channel {chunk.channel_id}, not {key}'s {cid}")
            if self._writer.can_add_chunks:
                self._writer.add_chunk(chunk)
            else:
                self._add_records(cid, chunk)
            self.counts[key] += chunk.count
        self.flush_if_due()

    def _add_records(self, cid: int, chunk: BuiltChunk) -> None:
        """A built chunk's messages one by one through mcap's own `add_message`."""
        raw = chunk.raw
        ends = [*chunk.starts.tolist()[1:], len(raw)]
        for start, end in zip(chunk.starts.tolist(), ends, strict=True):
            seq, log_time, publish_time = struct.unpack_from("<IQQ", raw, start + 11)
            self._writer.add_message(
                channel_id=cid, log_time=log_time, data=raw[start + 31 : end], publish_time=publish_time,
                sequence=seq,
            )  # fmt: skip

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """A metadata record (MCAP `Metadata`: a name and string pairs)."""
        self._writer.add_metadata(name, data)

    def _derive_frames(self, truth: Truth, log_time: int) -> None:
        hinge = self._hinges.get(truth.craft)
        if hinge is None:
            return  # no description yet: no boom frame to place
        frames = frame_transforms(truth.craft, truth, hinge, log_time)
        if not frames:
            return  # no attitude in the truth (the linear model): no channel either, not an empty one
        topic = frame_topic(truth.craft)
        cid = self._tf_channels.get(truth.craft)
        if cid is None:
            if not self._tf_schema:
                self._tf_schema = self._writer.register_schema(
                    name=FRAME_TRANSFORM, encoding="jsonschema", data=frame_transform_schema().encode()
                )
            cid = self._tf_channels[truth.craft] = self._writer.register_channel(
                topic=topic,
                message_encoding="json",
                schema_id=self._tf_schema,
                metadata={"nutmon.derived": "truth"},
            )
        for i, doc in enumerate(frames):
            self._writer.add_message(
                channel_id=cid,
                log_time=log_time,
                data=codec.encode(doc),
                publish_time=log_time,
                sequence=(2 * truth.seq + i) & 0xFFFFFFFF,
            )
            self.derived[topic] += 1

    def _config(self, payload: bytes) -> None:
        """Keep the hinge position (for the boom frame); describe the run the first time."""
        config = codec.decode_as(payload, Config)
        self._hinges[config.craft] = config.spacecraft.body1.hinge_position
        if self._describes_runs:
            self._describe_run(config)

    def _describe_run(self, config: Config) -> None:
        """A metadata record for a spacecraft's run the first time one of its configurations is seen."""
        run = config.run or ""
        if (config.craft, run) in self._runs:
            return
        self._runs.add((config.craft, run))
        name = config.spacecraft.spacecraft.name
        self.add_metadata(
            RUN_METADATA,
            {
                "craft": config.craft,
                "run": run,
                "scenario": config.scenario.scenario.name if config.scenario is not None else "",
                "spacecraft_name": name if name is not None else "",
                "model": str(config.model),
                "first_message_time_s": repr(config.t),
            },
        )

    def flush_if_due(self) -> bool:
        """Flush if `flush_interval` wall seconds have passed since the last flush; True if it did."""
        now = time.monotonic()
        if now - self._last_flush < self.flush_interval:
            return False
        self.flush()
        return True

    def flush(self) -> None:
        """Close the open chunk and push it to the disk (what a SIGKILL cannot take back)."""
        self._writer.flush()
        self._file.flush()
        self._last_flush = time.monotonic()

    def finish(self) -> None:
        if not self._finished:
            self._finished = True
            self._writer.finish()
            self._file.close()


def _iso_utc(ns: int) -> str:
    from datetime import UTC, datetime

    return datetime.fromtimestamp(ns / 1e9, UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


@dataclass(frozen=True)
class RecordedMessage:
    key: str
    schema: str | None  # message type from schemas/ (None for other keys)
    log_time: int  # ns
    publish_time: int  # ns
    sequence: int
    data: bytes
    invalid: bool = False  # kept apart by the recorder as not a valid message for `key`


@dataclass
class ReadReport:
    """What reading a file found: complete; truncated (read as far as it goes: `error` says where);
    or with damaged chunks skipped (`damaged`, the messages they held in `lost_by_key`)."""

    messages: int = 0
    truncated: bool = False
    error: str = ""
    damaged: list[Damage] = field(default_factory=list)
    lost_by_key: Counter[str] = field(default_factory=Counter)  # messages of the damaged chunks, by key
    orphans: int = 0  # messages whose channel was defined only in a damaged chunk (no summary): skipped
    expected_messages: int | None = None  # the summary's statistics, where the file has them
    unknown_schema_channels: list[str] = field(default_factory=list)
    invalid: dict[str, int] = field(default_factory=dict)  # key -> payloads kept apart as invalid
    metadata: list[tuple[str, dict[str, str]]] = field(default_factory=list)  # the Metadata records read
    derived: dict[str, int] = field(default_factory=dict)  # topic -> messages derived for Foxglove

    @property
    def complete(self) -> bool:
        """Every record read: not cut, nothing damaged."""
        return not (self.truncated or self.damaged or self.orphans)

    @property
    def read(self) -> int:
        """Messages read, the invalid and derived channels' included (what the statistics count)."""
        return self.messages + sum(self.invalid.values()) + sum(self.derived.values())

    @property
    def lost(self) -> int | None:
        """Messages known lost: the statistics' count less what was read where the file has a summary,
        else what the damaged chunks' message indexes list (None: a cut file's loss is unknown)."""
        if self.expected_messages is not None:
            return max(self.expected_messages - self.read, 0)
        listed = sum(self.lost_by_key.values()) + self.orphans
        return listed if listed or not self.truncated else None

    def describe(self) -> str:
        """What was lost, in a sentence for an operator; "" for a complete file."""
        if self.complete:
            return ""
        parts = []
        if self.damaged:
            spans = "; ".join(_damage_text(d) for d in self.damaged[:3])
            more = f"; and {len(self.damaged) - 3} more" if len(self.damaged) > 3 else ""
            plural = "s" if len(self.damaged) > 1 else ""
            parts.append(f"{len(self.damaged)} damaged part{plural} skipped ({spans}{more})")
        if self.truncated:
            parts.append(f"cut: {self.error}")
        lost = self.lost
        if lost is None:
            parts.append("the messages after the cut are lost (how many is not known)")
        else:
            keys = ", ".join(f"{n} on {k}" for k, n in self.lost_by_key.most_common(4))
            parts.append(f"{lost} message{'s' if lost != 1 else ''} lost" + (f" ({keys})" if keys else ""))
        return "; ".join(parts) + f"; {self.read} messages read"


def damage_status(prog: str, path: str | Path, report: ReadReport) -> int:
    """A reader's exit status once it has done its work: 0 for a complete file; 2 for a damaged or cut
    one, after saying on stderr what was lost (the work is of every readable part)."""
    if report.complete:
        return 0
    print(f"{prog}: warning: {path} is damaged or cut: {report.describe()}", file=sys.stderr)
    return 2


def _damage_text(d: Damage) -> str:
    text = f"bytes {d.offset}-{d.offset + d.length - 1}: {d.reason}"
    if d.log_time is not None:
        text += f", log time {_utc(d.log_time[0])} to {_utc(d.log_time[1])}"
    return text


def _utc(ns: int) -> str:
    return (
        time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(ns // 1_000_000_000)) + f".{ns % 10**9 // 10**6:03d}Z"
    )


def read_messages(
    path: str | Path,
    report: ReadReport | None = None,
    include_invalid: bool = False,
    include_derived: bool = False,
) -> Iterator[RecordedMessage]:
    """Every message in file order (the recorder writes in arrival order). A truncated file is read as
    far as it goes (`report.truncated`); a damaged chunk is skipped and reading goes on after it
    (`report.damaged`: where, why, what it held), CRCs checked. The payloads kept apart as invalid
    (channels `invalid/<key>`) are counted in `report.invalid` and skipped, unless `include_invalid`;
    so are the channels derived for Foxglove (`report.derived`, `include_derived`). Raises
    RecordingError if it is not an MCAP file at all, or when a chunk would expand beyond
    MAX_CHUNK_BYTES."""
    report = report if report is not None else ReadReport()
    path = Path(path)
    try:
        with open(path, "rb") as f:
            head = f.read(8)
    except OSError as exc:
        raise RecordingError(f"{path}: cannot read: {exc}") from None
    if head != MAGIC:
        raise RecordingError(f"{path}: not an MCAP file (bad magic)")
    with open(path, "rb") as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as buf:
        summary = read_summary(buf)
        report.expected_messages = summary.message_count
        schemas: dict[int, Schema] = dict(summary.schemas)
        channels: dict[int, Channel] = {}
        for channel in summary.channels.values():
            _add_channel(channel, schemas, channels, report)
        try:
            for record in file_records(buf, summary.data_end or len(buf)):
                if isinstance(record, Metadata):
                    report.metadata.append((record.name, dict(record.metadata)))
                elif isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    _add_channel(record, schemas, channels, report)
                elif isinstance(record, Message):
                    channel = channels.get(record.channel_id)
                    if channel is None:
                        report.orphans += 1  # its channel was defined in a damaged chunk
                        continue
                    kept = _recorded(channel, schemas, record, report, include_invalid, include_derived)
                    if kept is not None:
                        yield kept
                elif isinstance(record, Damage):
                    report.damaged.append(record)  # its message indexes, read after it, fill its `lost`
                elif isinstance(record, Cut):
                    report.truncated = True
                    report.error = record.reason
        except RecordingError as exc:
            raise RecordingError(f"{path}: {exc}") from None
        for damage in report.damaged:
            for c, n in damage.lost.items():
                report.lost_by_key[channels[c].topic if c in channels else f"channel {c}"] += n


def _add_channel(
    record: Channel, schemas: dict[int, Schema], channels: dict[int, Channel], report: ReadReport
) -> None:
    if record.id not in channels and "nutmon.derived" not in record.metadata:
        schema = schemas.get(record.schema_id)
        name = schema.name.removeprefix("nutmon.") if schema is not None else None
        if schema is not None and (schema.encoding != "jsonschema" or name not in codec.SCHEMA_NAMES):
            report.unknown_schema_channels.append(record.topic)
    channels[record.id] = record


def _recorded(
    channel: Channel,
    schemas: dict[int, Schema],
    record: Message,
    report: ReadReport,
    include_invalid: bool,
    include_derived: bool,
) -> RecordedMessage | None:
    """One message as read, counted in `report`; None where it is not asked for."""
    if "nutmon.derived" in channel.metadata:  # made from the bus's, for Foxglove
        report.derived[channel.topic] = report.derived.get(channel.topic, 0) + 1
        if not include_derived:
            return None
        return RecordedMessage(
            channel.topic, None, record.log_time, record.publish_time, record.sequence, record.data
        )
    if channel.topic.startswith(INVALID_PREFIX):
        key = channel.topic.removeprefix(INVALID_PREFIX)
        report.invalid[key] = report.invalid.get(key, 0) + 1
        if not include_invalid:
            return None
        return RecordedMessage(key, None, record.log_time, record.publish_time, 0, record.data, True)
    schema = schemas.get(channel.schema_id)
    name = schema.name.removeprefix("nutmon.") if schema is not None else None
    report.messages += 1
    return RecordedMessage(
        channel.topic,
        name if name in codec.SCHEMA_NAMES else None,
        record.log_time,
        record.publish_time,
        record.sequence,
        record.data,
    )


def repair(src: str | Path, dst: str | Path) -> ReadReport:
    """Copy every recoverable message of a (truncated) recording into a new, finished file."""
    report = ReadReport()
    writer = RecordingWriter(dst, flush_interval=3600.0, chunk_size=1024 * 1024, writer=None)
    copied = 0
    try:
        for m in read_messages(src, report, include_invalid=True):
            for name, data in report.metadata[copied:]:  # the original's, where they were
                writer.add_metadata(name, data)
            copied = len(report.metadata)
            # one kept apart is judged again, and kept apart again
            writer.add(m.key, m.data, m.log_time, m.publish_time)
        for name, data in report.metadata[copied:]:
            writer.add_metadata(name, data)
        if not report.complete:  # the repaired file is whole; what it no longer holds is said in it
            writer.add_metadata(REPAIR_METADATA, {"source": str(src), "lost": report.describe()})
    finally:
        writer.finish()
    return report


@dataclass
class RecordingInfo:
    path: str
    spacecraft: list[str]
    scenario: str | None
    start_t: float | None
    end_t: float | None
    channels: dict[str, int]
    gaps: dict[str, int]  # key -> samples missing by sequence
    invalid: dict[str, int]  # key -> payloads kept apart as invalid, and configs that do not decode
    report: ReadReport

    def as_dict(self) -> dict[str, Any]:
        return {
            "path": self.path,
            "spacecraft": self.spacecraft,
            "scenario": self.scenario,
            "message_time": [self.start_t, self.end_t],
            "duration_s": None if self.start_t is None else self.end_t - self.start_t,
            "channels": self.channels,
            "gaps": self.gaps,
            "invalid": self.invalid,
            "truncated": self.report.truncated,
            "error": self.report.error,
            "complete": self.report.complete,
            "damaged": [
                {"offset": d.offset, "length": d.length, "reason": d.reason, "log_time": d.log_time}
                for d in self.report.damaged
            ],
            "lost": self.report.lost,
            "lost_by_key": dict(self.report.lost_by_key),
            "lost_summary": self.report.describe(),
            "metadata": [{"name": name, "data": data} for name, data in self.report.metadata],
            "derived": self.report.derived,
        }


def recording_info(path: str | Path) -> RecordingInfo:
    report = ReadReport()
    counts: Counter[str] = Counter()
    last_seq: dict[str, int] = {}
    gaps: dict[str, int] = defaultdict(int)
    invalid: dict[str, int] = defaultdict(int)
    crafts: set[str] = set()
    scenario = None
    t0 = t1 = None
    for m in read_messages(path, report):
        counts[m.key] += 1
        if m.schema == "telemetry":
            crafts.add(m.key.split("/")[1])
            prev = last_seq.get(m.key)
            if prev is not None and m.sequence > prev + 1:
                gaps[m.key] += m.sequence - prev - 1
            last_seq[m.key] = m.sequence
            try:
                t = _STAMP.decode(m.data).t  # message time, from the payload
            except (msgspec.ValidationError, msgspec.DecodeError, RecursionError):
                invalid[m.key] += 1  # not a JSON object with t and seq (a list, protobuf bytes): counted
                continue
            t0 = t if t0 is None else min(t0, t)
            t1 = t if t1 is None else max(t1, t)
        elif m.schema == "config" and scenario is None:
            try:
                config = codec.decode_as(m.data, Config)
            except codec.MessageError:
                invalid[m.key] += 1
            else:  # the scenario document as run: its [scenario] table's name
                scenario = config.scenario.scenario.name if config.scenario is not None else None
    for key, n in report.invalid.items():
        invalid[key] += n
    return RecordingInfo(
        str(path), sorted(crafts), scenario, t0, t1, dict(counts), dict(gaps), dict(invalid), report
    )
