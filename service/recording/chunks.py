"""Whole MCAP chunks built from arrays: the message records of many payloads of one channel at numpy's
speed, for an import's telemetry (a million rows), where mcap's `Writer.add_message` costs ~5 us a
message in Python (most of an import's time).

`ChunkWriter` is mcap's `Writer` with one more way in, `add_chunk`: a chunk made here is written
between the writer's own chunks, and indexed and counted in the file's summary exactly as the writer's
own (chunk index, message index, statistics), so a reader cannot tell them apart. It reaches into the
writer's private state (mcap 1.x's `_Writer__*` attributes); where those are missing (another mcap),
`can_add_chunks` is False and the caller adds the messages one by one instead.

Record layouts are the MCAP specification's (https://mcap.dev/spec): a Message record is opcode 0x05,
a uint64 length, then channel_id u16, sequence u32, log_time u64, publish_time u64 and the data; a
MessageIndex is opcode 0x07, a uint64 length, channel_id u16 and a u32-prefixed array of
(log_time u64, offset u64) pairs, the offsets into the chunk's uncompressed records.
"""

from __future__ import annotations

import zlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.records import Chunk, ChunkIndex
from mcap.writer import Writer

if TYPE_CHECKING:
    import pyarrow as pa

__all__ = ["BuiltChunk", "ChunkWriter", "build_chunks", "message_index", "message_records"]

_MESSAGE_OP, _MESSAGE_INDEX_OP = 0x05, 0x07
_HEADER = np.dtype(
    [
        ("op", "u1"),
        ("length", "<u8"),
        ("channel", "<u2"),
        ("sequence", "<u4"),
        ("log_time", "<u8"),
        ("publish_time", "<u8"),
    ]
)  # fmt: skip  (packed: 31 bytes, the opcode, the length and the fields before the data)
_FIELDS = _HEADER.itemsize - 9  # the record's length counts what follows the opcode and the length
_PRIVATE = ("_Writer__stream", "_Writer__statistics", "_Writer__chunk_indices", "_Writer__chunk_builder")


def message_index(channel_id: int, log_times: np.ndarray, starts: np.ndarray) -> bytes:
    """A MessageIndex record: each message's log time and record start in its chunk."""
    pairs = np.empty((len(starts), 2), "<u8")
    pairs[:, 0], pairs[:, 1] = log_times, starts
    body = pairs.tobytes()
    head = np.array([2 + 4 + len(body)], "<u8").tobytes()
    fields = np.array([channel_id], "<u2").tobytes() + np.array([len(body)], "<u4").tobytes()
    return bytes([_MESSAGE_INDEX_OP]) + head + fields + body


@dataclass(frozen=True)
class BuiltChunk:
    """One chunk of one channel's messages, ready to write: `record` the Chunk record (zstd), `index`
    its MessageIndex record; `raw` the uncompressed Message records, `starts` each one's start in them;
    log times (Unix ns) of the first and last message."""

    channel_id: int
    record: bytes
    index: bytes
    raw: memoryview
    starts: np.ndarray
    first: int
    last: int
    compressed_size: int

    @property
    def count(self) -> int:
        return len(self.starts)


def message_records(
    channel_id: int, pieces: Sequence[pa.Array | str], log_times: np.ndarray, sequences: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """MCAP Message records (log time = publish time `log_times`, Unix ns; `sequences` mod 2**32) of the
    payloads that Arrow's `binary_join_element_wise` makes of `pieces` (string arrays of equal length
    and constant texts, joined row by row): (the records as uint8, each record's start and end (n + 1,)).
    The records' headers are joined in as one more piece: no Python per message, no copy after."""
    import pyarrow as pa
    import pyarrow.compute as pc

    arrays = [p for p in pieces if not isinstance(p, str)]
    n = len(arrays[0])
    lead = pieces[0].encode() if isinstance(pieces[0], str) else b""  # goes in with the headers
    rest = pieces[1:] if lead else pieces
    lengths = np.full(n, sum(len(p.encode()) for p in pieces if isinstance(p, str)), np.int64)
    for array in arrays:
        lengths += np.asarray(pc.binary_length(array), np.int64)
    width = _HEADER.itemsize + len(lead)
    head = np.empty((n, width), np.uint8)
    fields = head[:, : _HEADER.itemsize].view(_HEADER)[:, 0]
    fields["op"] = _MESSAGE_OP
    fields["length"] = _FIELDS + lengths
    fields["channel"] = channel_id
    fields["sequence"] = np.asarray(sequences, np.int64) & 0xFFFFFFFF
    fields["log_time"] = log_times
    fields["publish_time"] = log_times
    head[:, _HEADER.itemsize :] = np.frombuffer(lead, np.uint8)
    # a string array of the raw header bytes, unchecked (Arrow checks UTF-8 only when asked): no cast of
    # every piece to binary, one piece less to join
    starts = pa.py_buffer(np.arange(0, (n + 1) * width, width, dtype=np.int32))
    heads = pa.StringArray.from_buffers(n, starts, pa.py_buffer(head))
    joined = pc.binary_join_element_wise(heads, *rest, "")
    _, offsets, data = joined.buffers()
    ends = np.frombuffer(offsets, np.int32, n + 1, joined.offset * 4).astype(np.int64)
    return np.frombuffer(data, np.uint8), ends


def build_chunks(
    channel_id: int, pieces: Sequence[pa.Array | str], log_times: np.ndarray, sequences: np.ndarray,
    chunk_size: int, level: int = 1,
) -> Iterator[BuiltChunk]:  # fmt: skip
    """The chunks (records of about `chunk_size` bytes each) of `message_records`' messages, in time
    order. zstd `level` 1: on telemetry JSON as small as level 3's (4.3 vs 3.9 times smaller here) at
    half its time. Pure: runs in any thread (Arrow, zstd and most of numpy let the others go on)."""
    n = len(log_times)
    if n == 0:
        return
    data, ends = message_records(channel_id, pieces, log_times, sequences)
    # level 1 with a 4-kB hash table: on telemetry JSON 10 % faster than level 1's own and as small
    compressor = zstandard.ZstdCompressor(
        compression_params=zstandard.ZstdCompressionParameters(
            compression_level=level, hash_log=12, min_match=7, window_log=19
        )
    )
    per_chunk = max(1, int(chunk_size * n / (ends[-1] - ends[0])))
    view = memoryview(data)
    for lo in range(0, n, per_chunk):
        hi = min(n, lo + per_chunk)
        times = log_times[lo:hi]
        raw = view[ends[lo] : ends[hi]]
        starts = ends[lo:hi] - ends[lo]
        packed = compressor.compress(raw)
        first, last = int(times[0]), int(times[-1])
        builder = RecordBuilder()
        Chunk(
            compression="zstd",
            data=packed,
            message_start_time=first,
            message_end_time=last,
            uncompressed_crc=zlib.crc32(raw),
            uncompressed_size=len(raw),
        ).write(builder)
        index = message_index(channel_id, times, starts)
        yield BuiltChunk(channel_id, builder.end(), index, raw, starts, first, last, len(packed))


class ChunkWriter(Writer):
    """mcap's Writer that also takes whole chunks built from arrays (`build_chunks`)."""

    @property
    def can_add_chunks(self) -> bool:
        return all(hasattr(self, name) for name in _PRIVATE)

    def add_chunk(self, chunk: BuiltChunk) -> None:
        """Write `chunk` after everything added so far, with its message index, and count it in the
        summary as the writer counts its own."""
        self.flush()  # the writer's open chunk first: its messages come before these
        stream = self._Writer__stream  # type: ignore[attr-defined]
        pending = self._Writer__chunk_builder  # type: ignore[attr-defined]
        if pending.count:  # schema and channel records with no message yet (mcap holds them back):
            stream.write(pending.end())  # in the data section outside any chunk, as the spec allows
            pending.reset()
        offset = stream.tell()
        stream.write(chunk.record)
        stream.write(chunk.index)
        self._Writer__chunk_indices.append(  # type: ignore[attr-defined]
            ChunkIndex(
                message_start_time=chunk.first,
                message_end_time=chunk.last,
                chunk_start_offset=offset,
                chunk_length=len(chunk.record),
                message_index_offsets={chunk.channel_id: offset + len(chunk.record)},
                message_index_length=len(chunk.index),
                compression="zstd",
                compressed_size=chunk.compressed_size,
                uncompressed_size=len(chunk.raw),
            )
        )
        stats = self._Writer__statistics  # type: ignore[attr-defined]
        first = chunk.first if stats.message_count == 0 else min(chunk.first, stats.message_start_time)
        stats.message_start_time = first
        stats.message_end_time = max(chunk.last, stats.message_end_time)
        stats.channel_message_counts[chunk.channel_id] += chunk.count
        stats.message_count += chunk.count
        stats.chunk_count += 1
