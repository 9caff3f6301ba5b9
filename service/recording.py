"""MCAP recordings of nutmon traffic: writing (crash-tolerant), reading (also truncated files), repair,
and a summary. A thin adapter over the `mcap` package.

Every key is its own channel (topic = the Zenoh key), with the JSON Schema of its message type from
`schemas/` as the channel schema (encoding `jsonschema`, message encoding `json`), so the file opens in
Foxglove or any MCAP reader without this project.

One rule for bad payloads, on every key: a payload that is not a valid message of its key's type (the
contract's keys; any other key: a JSON object) is kept apart, not dropped and not mixed in: it goes to
the channel `invalid/<key>` (no schema, encoding `application/octet-stream`, metadata
`{"nutmon.invalid_for": key, "nutmon.reason": ...}` of its first), is counted per key, and `info`
shows the counts. The readers skip those channels unless asked (`include_invalid`).

log_time = receive time (ns, wall clock; for
generated reference recordings, message time), publish_time = the message's own time stamp t (ns),
sequence = its seq. Chunks are zstd-compressed, small, and flushed to disk at least every
`flush_interval` seconds, so a recorder killed with SIGKILL loses at most that much.
"""

from __future__ import annotations

import io
import time
import zlib
from collections import Counter, defaultdict
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import msgspec
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from nutmon.schemas import codec
from nutmon.schemas.errors import RecordingError
from nutmon.schemas.messages import Config, Stamp

CHUNK_SIZE = 64 * 1024
FLUSH_INTERVAL = 0.5  # s of wall time
LIBRARY = "nutmon"


_STAMP = msgspec.json.Decoder(Stamp)


INVALID_PREFIX = "invalid/"  # the quarantine channel of key K is INVALID_PREFIX + K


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
        self, path: str | Path, flush_interval: float = FLUSH_INTERVAL, chunk_size: int = CHUNK_SIZE
    ) -> None:
        self.path = Path(path)
        self._file: IO[bytes] = open(self.path, "wb")  # noqa: SIM115 (closed in finish)
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library=LIBRARY)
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

    def add(self, key: str, payload: bytes, log_time_ns: int | None = None) -> bool:
        """Record one message; False if it is not a valid message for its key: then it is kept apart on
        `invalid/<key>` and counted in `invalid`."""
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
        self._writer.add_message(
            channel_id=self._channel(key),
            log_time=log_time,
            data=bytes(payload),
            publish_time=max(0, round(stamp.t * 1e9)),
            sequence=stamp.seq & 0xFFFFFFFF,
        )
        self.counts[key] += 1
        self.flush_if_due()
        return True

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
    """What reading a file found: complete, or truncated (read as far as valid)."""

    messages: int = 0
    truncated: bool = False
    error: str = ""
    unknown_schema_channels: list[str] = field(default_factory=list)
    invalid: dict[str, int] = field(default_factory=dict)  # key -> payloads kept apart as invalid


MAX_CHUNK_BYTES = 64 * 1024 * 1024  # uncompressed; nutmon writes 64 KiB (live) to 512 KiB (reference) chunks
MAX_RECORD_BYTES = 64 * 1024 * 1024  # any one record as stored


def _chunk_records(chunk: Chunk) -> Iterator[object]:
    """The records inside a chunk, decompressed within its declared size (a zstd bomb is refused, not
    expanded) and checked against its CRC."""
    if chunk.uncompressed_size > MAX_CHUNK_BYTES:
        size = chunk.uncompressed_size
        raise RecordingError(f"a chunk declares {size} bytes uncompressed (limit {MAX_CHUNK_BYTES}): refused")
    if chunk.compression == "zstd":
        try:
            data = zstandard.ZstdDecompressor().decompress(
                chunk.data, max_output_size=chunk.uncompressed_size
            )
        except zstandard.ZstdError as exc:  # e.g. more data than declared (a bomb): not expanded
            raise McapError(
                f"a chunk does not decompress within its declared {chunk.uncompressed_size} bytes: {exc}"
            ) from None
    elif chunk.compression == "":
        data = chunk.data
    else:
        raise McapError(f"unsupported chunk compression {chunk.compression!r}")
    if len(data) != chunk.uncompressed_size:
        raise McapError(f"chunk size {len(data)} bytes, declared {chunk.uncompressed_size}")
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise McapError("chunk CRC mismatch: the chunk is damaged")
    stream = ReadDataStream(io.BytesIO(data))
    while stream.count < len(data):
        opcode, length = stream.read1(), stream.read8()
        if length > len(data) - stream.count:
            raise McapError(f"a record of {length} bytes overruns its chunk")
        if opcode == Opcode.CHANNEL:
            yield Channel.read(stream)
        elif opcode == Opcode.MESSAGE:
            yield Message.read(stream, length)
        elif opcode == Opcode.SCHEMA:
            yield Schema.read(stream)
        else:
            stream.read(length)


def read_messages(
    path: str | Path, report: ReadReport | None = None, include_invalid: bool = False
) -> Iterator[RecordedMessage]:
    """Every message in file order (the recorder writes in arrival order); reads truncated or damaged
    files as far as their last good chunk (CRCs checked). The payloads kept apart as invalid (channels
    `invalid/<key>`) are counted in `report.invalid` and skipped, unless `include_invalid`. Raises
    RecordingError if it is not an MCAP file at all, or when a chunk would expand beyond
    MAX_CHUNK_BYTES."""
    report = report if report is not None else ReadReport()
    path = Path(path)
    try:
        with open(path, "rb") as f:
            head = f.read(8)
    except OSError as exc:
        raise RecordingError(f"{path}: cannot read: {exc}") from None
    if head != b"\x89MCAP0\r\n":
        raise RecordingError(f"{path}: not an MCAP file (bad magic)")
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    with open(path, "rb") as f:
        reader = StreamReader(f, emit_chunks=True, validate_crcs=True, record_size_limit=MAX_RECORD_BYTES)
        try:
            for outer in reader.records:
                for record in _chunk_records(outer) if isinstance(outer, Chunk) else (outer,):
                    if isinstance(record, Schema):
                        schemas[record.id] = record
                    elif isinstance(record, Channel):
                        if record.id not in channels:
                            schema = schemas.get(record.schema_id)
                            name = schema.name.removeprefix("nutmon.") if schema is not None else None
                            if schema is not None and (
                                schema.encoding != "jsonschema" or name not in codec.SCHEMA_NAMES
                            ):
                                report.unknown_schema_channels.append(record.topic)
                        channels[record.id] = record
                    elif isinstance(record, Message):
                        channel = channels.get(record.channel_id)
                        if channel is None:
                            raise McapError(f"message on unknown channel {record.channel_id}")
                        if channel.topic.startswith(INVALID_PREFIX):
                            key = channel.topic.removeprefix(INVALID_PREFIX)
                            report.invalid[key] = report.invalid.get(key, 0) + 1
                            if include_invalid:
                                yield RecordedMessage(
                                    key, None, record.log_time, record.publish_time, 0, record.data, True
                                )
                            continue
                        schema = schemas.get(channel.schema_id)
                        name = schema.name.removeprefix("nutmon.") if schema is not None else None
                        report.messages += 1
                        yield RecordedMessage(
                            channel.topic,
                            name if name in codec.SCHEMA_NAMES else None,
                            record.log_time,
                            record.publish_time,
                            record.sequence,
                            record.data,
                        )
        except RecordingError as exc:
            raise RecordingError(f"{path}: {exc}") from None
        except Exception as exc:  # a cut or damaged record: what came before it is good
            report.truncated = True
            report.error = f"{type(exc).__name__}: {exc}"


def repair(src: str | Path, dst: str | Path) -> ReadReport:
    """Copy every recoverable message of a (truncated) recording into a new, finished file."""
    report = ReadReport()
    writer = RecordingWriter(dst, flush_interval=3600.0, chunk_size=1024 * 1024)
    try:
        for m in read_messages(src, report, include_invalid=True):
            writer.add(m.key, m.data, m.log_time)  # one kept apart is judged again, and kept apart again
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
            t = m.publish_time * 1e-9
            t0 = t if t0 is None else min(t0, t)
            t1 = t if t1 is None else max(t1, t)
        elif m.schema == "config" and scenario is None:
            try:
                config = codec.decode_as(m.data, Config)
            except codec.MessageError:
                invalid[m.key] += 1
            else:  # the scenario document as run: its [scenario] table's name
                table = config.scenario.get("scenario")
                scenario = table.get("name") if isinstance(table, dict) else None
    for key, n in report.invalid.items():
        invalid[key] += n
    return RecordingInfo(
        str(path), sorted(crafts), scenario, t0, t1, dict(counts), dict(gaps), dict(invalid), report
    )
