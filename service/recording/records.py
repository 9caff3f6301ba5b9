"""An MCAP file's records, read past damage: a chunk whose bytes are damaged is skipped and named, and
reading goes on at the next record, as `mcap recover` does; where a record's own frame (opcode, length)
is damaged, reading resumes at the next chunk found by its structure. Pure over the file's bytes.

Every chunk of a file is read by itself here, so one bad byte loses one chunk (64 KiB live, 1 MiB after
`repair`), not the rest of the file. What a damaged chunk held is counted from the message indexes that
follow it in the file (each lists its chunk's messages per channel), so a reader can say how many
messages, on which keys, and over which span of time were lost.
"""

from __future__ import annotations

import io
import mmap
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Message, Metadata, Schema, Statistics

from nutmon.schemas.errors import RecordingError

__all__ = [
    "MAGIC",
    "MAX_CHUNK_BYTES",
    "MAX_RECORD_BYTES",
    "Cut",
    "Damage",
    "Summary",
    "chunk_records",
    "file_records",
    "read_summary",
]

MAGIC = b"\x89MCAP0\r\n"
MAX_CHUNK_BYTES = 64 * 1024 * 1024  # uncompressed; nutmon writes 64 KiB (live) to 1 MiB (repair) chunks
MAX_RECORD_BYTES = 64 * 1024 * 1024  # any one record as stored
_FRAME = struct.Struct("<BQ")  # opcode, length
_FOOTER_BYTES = 9 + 8 + 8 + 4
_COMPRESSIONS = (b"zstd", b"", b"lz4")
_KNOWN_OPCODES = frozenset(int(op) for op in Opcode)


@dataclass
class Damage:
    """An unreadable span of the file: `offset` and `length` in bytes, why, the message-time span of
    what it held (log_time ns, from the chunk's header where that is readable) and the messages it
    held per channel id (from the message indexes after it; empty when those are lost too)."""

    offset: int
    length: int
    reason: str
    log_time: tuple[int, int] | None = None
    lost: dict[int, int] = field(default_factory=dict)  # channel id -> messages

    @property
    def messages(self) -> int:
        return sum(self.lost.values())


@dataclass(frozen=True)
class Cut:
    """The file ends inside a record (a writer killed mid-write): everything before `offset` was read."""

    offset: int
    reason: str


@dataclass
class Summary:
    """What a finished file's summary section holds: every schema and channel (so a message whose
    channel was defined in a damaged chunk is still read) and the statistics' message count."""

    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    message_count: int | None = None
    data_end: int | None = None  # where the data section ends (the summary starts), bytes


def chunk_records(chunk: Chunk) -> list[object]:
    """The records inside a chunk, decompressed within its declared size (a zstd bomb is refused, not
    expanded) and checked against its CRC. RecordingError for a chunk that declares more than
    MAX_CHUNK_BYTES (the whole file is refused); ValueError for a damaged chunk."""
    if chunk.uncompressed_size > MAX_CHUNK_BYTES:
        size = chunk.uncompressed_size
        raise RecordingError(f"a chunk declares {size} bytes uncompressed (limit {MAX_CHUNK_BYTES}): refused")
    if chunk.compression == "zstd":
        try:
            data = zstandard.ZstdDecompressor().decompress(
                chunk.data, max_output_size=chunk.uncompressed_size
            )
        except zstandard.ZstdError as exc:  # e.g. more data than declared (a bomb): not expanded
            raise ValueError(
                f"a chunk does not decompress within its declared {chunk.uncompressed_size} bytes: {exc}"
            ) from None
    elif chunk.compression == "":
        data = chunk.data
    else:
        raise ValueError(f"unsupported chunk compression {chunk.compression!r}")
    if len(data) != chunk.uncompressed_size:
        raise ValueError(f"chunk size {len(data)} bytes, declared {chunk.uncompressed_size}")
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise ValueError("chunk CRC mismatch: the chunk is damaged")
    return list(_inner_records(data))


def _inner_records(data: bytes) -> Iterator[object]:
    stream = ReadDataStream(io.BytesIO(data))
    while stream.count < len(data):
        if len(data) - stream.count < _FRAME.size:
            raise ValueError("a record header overruns its chunk")
        opcode, length = stream.read1(), stream.read8()
        if length > len(data) - stream.count:
            raise ValueError(f"a record of {length} bytes overruns its chunk")
        record = _parse(opcode, stream, length)
        if record is not None:
            yield record


def _parse(opcode: int, stream: ReadDataStream, length: int) -> object | None:
    """The records a reader of nutmon files needs; None for the others (their bytes consumed)."""
    if opcode == Opcode.CHANNEL:
        return Channel.read(stream)
    if opcode == Opcode.MESSAGE:
        return Message.read(stream, length)
    if opcode == Opcode.SCHEMA:
        return Schema.read(stream)
    if opcode == Opcode.METADATA:
        return Metadata.read(stream)
    stream.read(length)
    return None


def _body(buf: mmap.mmap | bytes, pos: int, length: int) -> ReadDataStream:
    return ReadDataStream(io.BytesIO(buf[pos + _FRAME.size : pos + _FRAME.size + length]))


def read_summary(buf: mmap.mmap | bytes) -> Summary:
    """The summary section of a finished file (its footer at the end, before the closing magic); an
    empty Summary for a cut file or one whose summary is damaged."""
    summary = Summary()
    n = len(buf)
    at = n - len(MAGIC) - _FOOTER_BYTES
    if at < len(MAGIC) or buf[n - len(MAGIC) :] != MAGIC or buf[at] != Opcode.FOOTER:
        return summary
    summary_start = struct.unpack_from("<Q", buf, at + _FRAME.size)[0]
    if not len(MAGIC) <= summary_start <= at:
        return summary
    found = Summary(data_end=summary_start)
    pos = summary_start
    try:
        while pos < at:
            opcode, length = _FRAME.unpack_from(buf, pos)
            if length > at - pos - _FRAME.size:
                return summary
            stream = _body(buf, pos, length)
            if opcode == Opcode.SCHEMA:
                s = Schema.read(stream)
                found.schemas[s.id] = s
            elif opcode == Opcode.CHANNEL:
                c = Channel.read(stream)
                found.channels[c.id] = c
            elif opcode == Opcode.STATISTICS:
                found.message_count = Statistics.read(stream).message_count
            pos += _FRAME.size + length
    except Exception:  # a damaged summary: read the data section without it
        return summary
    return found


def _chunk_at(buf: mmap.mmap | bytes, pos: int, end: int) -> bool:
    """Whether a chunk record starts at `pos`: its opcode, and a length that its own fields add up to."""
    if pos + _FRAME.size + 40 > end or buf[pos] != Opcode.CHUNK:
        return False
    length = struct.unpack_from("<Q", buf, pos + 1)[0]
    head = pos + _FRAME.size + 8 + 8 + 8 + 4
    comp_len = struct.unpack_from("<I", buf, head)[0]
    if comp_len > 8 or head + 4 + comp_len + 8 > end:
        return False
    if bytes(buf[head + 4 : head + 4 + comp_len]) not in _COMPRESSIONS:
        return False
    records_len = struct.unpack_from("<Q", buf, head + 4 + comp_len)[0]
    return length == 8 + 8 + 8 + 4 + 4 + comp_len + 8 + records_len and pos + _FRAME.size + length <= end


def _next_chunk(buf: mmap.mmap | bytes, start: int, end: int) -> int | None:
    pos = start
    while (pos := buf.find(bytes([Opcode.CHUNK]), pos, end)) != -1:
        if _chunk_at(buf, pos, end):
            return pos
        pos += 1
    return None


def _chunk_times(buf: mmap.mmap | bytes, pos: int, length: int) -> tuple[int, int] | None:
    if length < 16:
        return None
    start, end = struct.unpack_from("<QQ", buf, pos + _FRAME.size)
    return (start, end) if start <= end else None


def _message_index_count(buf: mmap.mmap | bytes, pos: int, length: int) -> tuple[int, int] | None:
    """(channel id, entries) of a MessageIndex record, or None if it does not parse."""
    if length < 6:
        return None
    channel_id, records_len = struct.unpack_from("<HI", buf, pos + _FRAME.size)
    if records_len != length - 6 or records_len % 16:
        return None
    return channel_id, records_len // 16


def file_records(buf: mmap.mmap | bytes, end: int) -> Iterator[object]:
    """The Schema, Channel, Message and Metadata records of a file's data section up to byte `end`, each
    chunk checked and unpacked by itself; a Damage for each unreadable span (reading goes on after it)
    and a Cut where the file ends inside a record. `buf` starts with the magic."""
    pos = len(MAGIC)
    damage: Damage | None = None  # the last damaged chunk, while its message indexes follow it
    while pos < end:
        if end - pos < _FRAME.size:
            yield Cut(pos, f"the file ends {end - pos} bytes into a record's header")
            return
        opcode, length = _FRAME.unpack_from(buf, pos)
        remaining = end - pos - _FRAME.size
        if opcode not in _KNOWN_OPCODES or length > remaining or length > MAX_RECORD_BYTES:
            resume = _next_chunk(buf, pos + 1, end)
            if resume is None:
                if opcode in _KNOWN_OPCODES and length > remaining and length <= MAX_RECORD_BYTES:
                    yield Cut(pos, f"a record of {length} bytes at byte {pos} is cut at the file's end")
                else:
                    yield Cut(pos, f"unreadable from byte {pos} (opcode {opcode:#04x}, length {length})")
                return
            damage = None
            yield Damage(
                pos, resume - pos, f"unreadable record frame (opcode {opcode:#04x}, length {length})"
            )
            pos = resume
            continue
        if opcode == Opcode.MESSAGE_INDEX and damage is not None:
            entry = _message_index_count(buf, pos, length)
            if entry is not None:
                damage.lost[entry[0]] = damage.lost.get(entry[0], 0) + entry[1]
        elif opcode != Opcode.MESSAGE_INDEX:
            damage = None
        if opcode == Opcode.CHUNK:
            try:
                records = chunk_records(Chunk.read(_body(buf, pos, length)))
            except RecordingError:
                raise
            except Exception as exc:
                reason = str(exc) if isinstance(exc, ValueError) else f"{type(exc).__name__}: {exc}"
                damage = Damage(pos, _FRAME.size + length, reason, _chunk_times(buf, pos, length))
                yield damage
            else:
                yield from records
        elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE, Opcode.METADATA):
            try:
                record = _parse(opcode, _body(buf, pos, length), length)
            except Exception as exc:
                yield Damage(pos, _FRAME.size + length, f"{type(exc).__name__}: {exc}")
            else:
                yield record
        elif opcode == Opcode.DATA_END:
            return
        pos += _FRAME.size + length
    # every record whole, but no data end, summary or footer: the writer was stopped before it finished
    yield Cut(pos, f"the file ends at byte {pos} without its data-end record: its writer did not finish")
