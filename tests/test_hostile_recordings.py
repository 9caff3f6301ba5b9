"""Hostile recordings and payloads: a zstd bomb, damaged chunks, deep nesting, and a mutation fuzz of
damaged files through every reader. Each gives a clear outcome (an error with exit 2, or the good part
read and the damage reported), never a traceback or a hang, with memory and time bounded."""

from __future__ import annotations

import contextlib
import io
import os
import random
import resource
import struct
import time
from pathlib import Path

import pytest
import zstandard

from nutmon.schemas import codec
from nutmon.schemas.errors import RecordingError
from nutmon.service.cli import main
from nutmon.service.monitor import Monitor, MonitorSettings
from nutmon.service.recording.mcap import read_messages, recording_info
from nutmon.service.recording.offline import monitor_recording
from nutmon.service.view.rerun_view import SHOWN, ViewState

RECORDINGS = Path(__file__).resolve().parents[1] / "recordings"
SMALL = RECORDINGS / "unstable_appendage.mcap"  # 6601 messages, 600 s
MUTANTS = int(os.environ.get("NUTMON_MUTANTS", "40"))  # damaged copies (a campaign: NUTMON_MUTANTS=1000)
MUTANT_SECONDS = 30.0  # s: a hang guard on one damaged file through all readers (they take well under 1 s)


def _first_chunk(data: bytes) -> int:
    """Offset of the first Chunk record (opcode 0x06) after the magic and the header."""
    pos = 8
    while pos < len(data):
        opcode, length = data[pos], struct.unpack_from("<Q", data, pos + 1)[0]
        if opcode == 0x06:
            return pos
        pos += 9 + length
    raise AssertionError("no chunk")


def test_a_zstd_bomb_is_refused_without_expanding_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = bytearray(SMALL.read_bytes())
    chunk = _first_chunk(data)
    struct.pack_into("<Q", data, chunk + 9 + 16, 2**30)  # uncompressed_size: 1 GiB
    bomb = tmp_path / "bomb.mcap"
    bomb.write_bytes(bytes(data))
    with pytest.raises(RecordingError, match="declares 1073741824 bytes uncompressed"):
        list(read_messages(bomb))
    for args in (["recording", "info", str(bomb)], ["monitor", "--input", str(bomb)]):
        t0 = time.perf_counter()
        assert main(args) == 2
        assert time.perf_counter() - t0 < MUTANT_SECONDS  # a hang guard
        assert "refused" in capsys.readouterr().err


def test_a_damaged_chunk_is_detected_by_its_crc_and_the_good_part_is_kept(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = bytearray(SMALL.read_bytes())
    chunk = _first_chunk(data)
    # past the first chunk: damage the second one's compressed bytes
    second = chunk + 9 + struct.unpack_from("<Q", data, chunk + 1)[0]
    while data[second] != 0x06:
        second += 9 + struct.unpack_from("<Q", data, second + 1)[0]
    data[second + 200] ^= 0xFF
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    info = recording_info(damaged)
    assert not info.report.complete and not info.report.truncated and len(info.report.damaged) == 1
    assert "chunk CRC mismatch" in info.report.damaged[0].reason
    # the chunks after the damaged one are read too: only its messages are lost, and they are counted
    lost = info.report.lost
    assert lost is not None and 0 < lost < 6601 and sum(info.report.lost_by_key.values()) == lost
    assert sum(info.channels.values()) + sum(info.report.derived.values()) == 7801 - lost
    # the command shows the readable part and exits 2, saying why
    assert main(["recording", "info", str(damaged)]) == 2
    out, err = capsys.readouterr()
    assert "damaged or cut: " in out and "truncated or damaged" in err and "repair" in err
    assert f"{lost} messages lost" in err
    assert main(["recording", "info", str(SMALL)]) == 0


def test_a_deeply_nested_payload_is_a_bad_message_not_a_recursion_error() -> None:
    """The typed contract refuses a nesting at its first field out of place; the untyped decoder (any
    JSON object: `recording info`, the recorder's other keys) at its depth limit."""
    deep = b'{"craft":"x","spacecraft":' + b'{"a":' * 200_000 + b"1" + b"}" * 200_000 + b"}"
    monitor = Monitor()
    (event,) = [e for _, e in monitor.configure_bytes(deep, "x").events]
    assert event.name == "BAD_MESSAGE" and "config not decodable" in event.text
    with pytest.raises(codec.MessageError, match="nested too deeply"):
        codec.decode(deep)
    with pytest.raises(codec.MessageError, match="nested too deeply"):
        codec.decode(b"[" * 200_000 + b"]" * 200_000)
    (event,) = [e for _, e in monitor.telemetry_bytes(deep, "x").events]
    assert event.name == "BAD_MESSAGE"


def _mutate(data: bytes, rng: random.Random) -> bytes:
    out = bytearray(data)
    kind = rng.randrange(4)
    if kind == 0:  # flip bytes
        for _ in range(rng.randint(1, 20)):
            out[rng.randrange(8, len(out))] ^= 1 << rng.randrange(8)
    elif kind == 1:  # cut
        del out[rng.randrange(9, len(out)) :]
    elif kind == 2:  # insert garbage
        at = rng.randrange(8, len(out))
        out[at:at] = rng.randbytes(rng.randint(1, 64))
    else:  # overwrite a length field with a large value
        at = rng.randrange(8, len(out) - 8)
        struct.pack_into("<Q", out, at, rng.choice([2**31, 2**40, 2**63 - 1, rng.randrange(2**32)]))
    return bytes(out)


def _through_every_reader(path: Path) -> None:
    try:
        recording_info(path)
        for _ in monitor_recording(path, MonitorSettings()):
            pass
        state = ViewState()
        for m in read_messages(path):
            if m.schema in SHOWN:
                with contextlib.suppress(codec.MessageError):
                    state.add(m.key, codec.decode_for_key(m.key, m.data))
    except RecordingError:
        pass  # a clear refusal: the CLI says it and exits 2


def test_mutated_recordings_never_crash_or_hang_a_reader(tmp_path: Path) -> None:
    data = SMALL.read_bytes()
    rng = random.Random(20261216)
    for i in range(MUTANTS):
        path = tmp_path / f"m{i}.mcap"
        path.write_bytes(_mutate(data, rng))
        t0 = time.perf_counter()
        _through_every_reader(path)
        assert time.perf_counter() - t0 < MUTANT_SECONDS, i


def _zstd_bomb(expanded: int) -> bytes:
    """A zstd frame of `expanded` zero bytes without a content size in its header (~32 KB per GiB)."""
    compressor = zstandard.ZstdCompressor(level=3, write_content_size=False)
    out = io.BytesIO()
    block = bytes(1 << 24)
    with compressor.stream_writer(out, closefd=False) as writer:
        for _ in range(expanded // len(block)):
            writer.write(block)
    return out.getvalue()


def test_a_real_zstd_bomb_in_a_chunk_that_lies_about_its_size_is_not_expanded(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Finding 8: a small file holding a 1 GiB zstd bomb hung every reader at 1.1 GB RSS. Here the bomb
    is real (1 GiB of zeros in 32 KB), inside a chunk that declares 64 KiB: the reader decompresses
    at most the declared size, calls the chunk damaged and keeps what came before it."""
    data = SMALL.read_bytes()
    at = _first_chunk(data)
    length = struct.unpack_from("<Q", data, at + 1)[0]
    bomb = _zstd_bomb(1 << 30)
    body = struct.pack("<QQQI", 0, 10**9, 64 * 1024, 0) + struct.pack("<I", 4) + b"zstd"
    body += struct.pack("<Q", len(bomb)) + bomb
    lying = data[:at] + bytes([0x06]) + struct.pack("<Q", len(body)) + body + data[at + 9 + length :]
    path = tmp_path / "real_bomb.mcap"
    path.write_bytes(lying)
    assert len(lying) < 1_000_000
    t0 = time.perf_counter()
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    info = recording_info(path)
    grew_mb = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) / 1024
    assert time.perf_counter() - t0 < MUTANT_SECONDS  # a hang guard: a bomb is never expanded
    assert grew_mb < 200, grew_mb  # not the 1 GiB
    assert not info.report.complete and "decompress" in info.report.describe()
    assert main(["recording", "info", str(path)]) == 2
    assert "truncated or damaged" in capsys.readouterr().err


def _foreign_telemetry(path: Path, payloads: list[bytes]) -> None:
    """An MCAP written by someone else's tool: a nutmon telemetry channel whose payloads are whatever
    that tool wrote (a JSON list, protobuf bytes), beside one valid configuration-less message."""
    from mcap.writer import Writer

    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        schema = w.register_schema("nutmon.telemetry", "jsonschema", b"{}")
        ch = w.register_channel("nutmon/alien/telemetry", "json", schema)
        good = b'{"craft":"alien","t":0.0,"seq":0,"rates":[0,0,0.3],"beta":0,"spring":"low","locked":false}'
        for i, data in enumerate([good, *payloads]):
            w.add_message(ch, log_time=i, data=data, publish_time=i, sequence=i)
        w.finish()


def test_payloads_that_are_not_json_objects_are_counted_not_a_traceback(tmp_path: Path, capsys) -> None:
    path = tmp_path / "alien.mcap"
    payloads = [b"[1, 2, 3]", b"\x08\x96\x01\x12\x04nut", b'"text"', b"42"] * 30
    _foreign_telemetry(path, payloads)
    info = recording_info(path)
    assert info.invalid["nutmon/alien/telemetry"] == len(payloads) and info.start_t == info.end_t == 0.0
    assert main(["recording", "info", str(path)]) == 0
    # the monitor over the same file: every bad payload an event in the outputs, but the log on stderr
    # prints the first few of them and then counts
    assert main(["monitor", "--input", str(path)]) == 0
    out, err = capsys.readouterr()
    bad_out = sum('"BAD_MESSAGE"' in line for line in out.splitlines())
    bad_err = sum("BAD_MESSAGE report" in line for line in err.splitlines())
    assert bad_out == len(payloads) and bad_err == 5, (bad_out, bad_err)
    assert f"BAD_MESSAGE: {len(payloads)} reports in all" in err and "100 reports so far" in err
