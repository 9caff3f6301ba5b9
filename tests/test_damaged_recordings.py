"""A recording with one damaged chunk in the middle, or cut short: `repair` keeps every other chunk, and
every reader (info, monitor --input, view, report, replay) does its work on the readable part, says
what was lost (how many messages, on which keys, over which log time) and exits 2."""

from __future__ import annotations

import dataclasses
import struct
from pathlib import Path

import pytest

from nutmon.schemas import codec
from nutmon.service.cli import main
from nutmon.service.recording.mcap import (
    REPAIR_METADATA,
    ReadReport,
    RecordingWriter,
    read_messages,
    repair,
)
from nutmon.sim.dynamics.messages import scenario_traffic
from nutmon.sim.dynamics.runner import Simulation
from nutmon.sim.files.scenario import load_scenario
from support import free_port

CHUNKS = 10


def _chunks(data: bytes) -> list[tuple[int, int]]:
    """(offset, length) of every Chunk record in the data section."""
    out, pos = [], 8
    while pos < len(data):
        opcode, length = data[pos], struct.unpack_from("<Q", data, pos + 1)[0]
        if opcode == 0x0F:  # data end
            break
        if opcode == 0x06:
            out.append((pos, length))
        pos += 9 + length
    return out


@pytest.fixture(scope="module")
def whole(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 300-s run written in about ten equal chunks."""
    path = tmp_path_factory.mktemp("damage") / "whole.mcap"
    sim = Simulation(dataclasses.replace(load_scenario("galileo_low_spin"), duration=300.0))
    traffic = list(scenario_traffic(sim))
    raw = sum(len(codec.encode(m)) + 40 for _, m in traffic)
    writer = RecordingWriter(path, flush_interval=3600.0, chunk_size=raw // CHUNKS, writer="test")
    for key, msg in traffic:
        writer.add(key, codec.encode(msg), round(msg.t * 1e9))
    writer.finish()
    assert CHUNKS - 2 <= len(_chunks(path.read_bytes())) <= CHUNKS + 3  # with the derived channels
    return path


def _damaged(whole: Path, out: Path, where: str) -> Path:
    """A copy with one byte of the middle chunk flipped: in its compressed data, or its length field."""
    data = bytearray(whole.read_bytes())
    offset, length = _chunks(bytes(data))[len(_chunks(bytes(data))) // 2]
    data[offset + (length // 2 if where == "data" else 3)] ^= 0x5A
    out.write_bytes(bytes(data))
    return out


def _count(path: Path) -> tuple[int, ReadReport]:
    report = ReadReport()
    n = sum(1 for _ in read_messages(path, report, include_invalid=True, include_derived=True))
    return n, report


@pytest.mark.parametrize("where", ["data", "frame"])
def test_repair_keeps_every_chunk_but_the_damaged_one(whole: Path, tmp_path: Path, where: str) -> None:
    total, full = _count(whole)
    assert full.complete and full.expected_messages == total
    damaged = _damaged(whole, tmp_path / "damaged.mcap", where)
    read, report = _count(damaged)
    assert not report.complete and not report.truncated and report.damaged
    assert report.lost == total - read and 0.05 * total < report.lost < 0.2 * total  # one chunk of ten
    if where == "data":  # the message indexes after it say what it held
        assert sum(report.lost_by_key.values()) == report.lost
        assert report.lost_by_key[codec.telemetry_key("galileo-like")] > 0
        assert report.damaged[0].log_time is not None
    fixed = tmp_path / "fixed.mcap"
    repair(damaged, fixed)
    kept, again = _count(fixed)
    assert kept == read and again.complete  # 9/10 of the messages, in a whole file
    said = dict(again.metadata)[REPAIR_METADATA]
    assert said["source"] == str(damaged) and f"{report.lost} messages lost" in said["lost"]


def test_every_reader_says_what_a_damaged_file_lost_and_exits_2(
    whole: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    damaged = _damaged(whole, tmp_path / "damaged.mcap", "data")
    _, report = _count(damaged)
    lost = f"{report.lost} messages lost"
    hub = f"tcp/127.0.0.1:{free_port()}"
    html = tmp_path / "report.html"
    commands = {
        "info": ["recording", "info", str(damaged)],
        "monitor": ["monitor", "--quiet", "--input", str(damaged)],
        "view": ["view", str(damaged), "-o", str(tmp_path / "run.rrd")],
        "report": ["report", str(damaged), "-o", str(html)],
        "replay": ["replay", str(damaged), "--as-fast-as-possible", "--listen", hub],
    }
    for name, argv in commands.items():
        assert main(argv) == 2, name
        out, err = capsys.readouterr()
        assert lost in err and "damaged" in err, (name, err)
        if name == "monitor":  # the work is done on the readable part
            assert out.count('/monitor/estimate"') > 200
    assert (tmp_path / "run.rrd").stat().st_size > 10_000
    text = html.read_text()
    assert "damaged or cut" in text and lost in text
    # a whole file: exit 0, no warning
    assert main(["recording", "info", str(whole)]) == 0
    assert "damaged" not in capsys.readouterr().err


def test_a_cut_file_s_report_says_where_it_was_cut(
    whole: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = whole.read_bytes()
    offset, length = _chunks(data)[6]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: offset + length // 2])  # a writer killed inside chunk 7
    html = tmp_path / "cut.html"
    assert main(["report", str(cut), "-o", str(html)]) == 2
    err = capsys.readouterr().err
    assert "is cut at the file's end" in err and "how many is not known" in err
    assert "cut: a record of" in html.read_text()
    read, report = _count(cut)
    assert report.truncated and 0.3 * _count(whole)[0] < read < 0.7 * _count(whole)[0]
