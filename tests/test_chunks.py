"""Whole MCAP chunks built from arrays (service/recording/chunks.py), as the import writes its
telemetry: the file reads back the same through mcap's indexed and its streaming reader and through
nutmon's own, every value bit for bit, with the summary's counts; and where mcap's Writer would not take
a chunk, the same messages go in one by one."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader

from nutmon.schemas import codec
from nutmon.schemas.codec import config_key, telemetry_key
from nutmon.schemas.messages import Telemetry
from nutmon.schemas.types import Spring
from nutmon.service.ingest.samples import Samples
from nutmon.service.ingest.write import telemetry_pieces
from nutmon.service.recording.chunks import ChunkWriter, build_chunks
from nutmon.service.recording.mcap import RecordingWriter, read_messages, recording_info

EPOCH_NS = 1_767_225_600 * 10**9  # 2026-01-01T00:00:00Z


class _Mapping:
    spring = Spring.LOW
    locked = False


def _samples(n: int, seed: int = 4) -> Samples:
    """Rates and hinge angles of every size (1e-300 .. 9 rad/s, signs, exact zeros), irregular times."""
    rng = np.random.default_rng(seed)
    t_ns = np.cumsum(rng.integers(50_000_000, 150_000_000, n))
    rates = rng.normal(0, 1, (n, 3)) * 10.0 ** rng.integers(-300, 0, (n, 3))
    rates[::7, 0] = 0.0
    rates[::11, 1] = -0.0
    rates[::13, 2] = 9.999
    beta = rng.normal(0, 0.1, n)
    return Samples((t_ns - t_ns[0]) / 1e9, EPOCH_NS + t_ns, np.arange(n) * 2, rates, beta, 10.0)


def _write(path: Path, samples: Samples, chunk_size: int) -> None:
    writer = RecordingWriter(path, 1e9, chunk_size, "test", start_wall_ns=EPOCH_NS)
    key = telemetry_key("rig")
    cid = writer.channel_for(key)
    pieces = telemetry_pieces(samples, "rig", _Mapping())
    writer.add_chunks(key, build_chunks(cid, pieces, samples.t_ns, samples.seq, chunk_size))
    writer.finish()


def _expected(samples: Samples) -> list[Telemetry]:
    return [
        Telemetry("rig", float(samples.t[i]), int(samples.seq[i]), tuple(samples.rates[i].tolist()),
                  float(samples.beta[i]), Spring.LOW, False)
        for i in range(len(samples))
    ]  # fmt: skip


@pytest.mark.parametrize("whole_chunks", [True, False])
def test_built_chunks_read_back_bit_for_bit_through_every_reader(
    tmp_path: Path, whole_chunks: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    assert ChunkWriter(tmp_path / "probe.mcap").can_add_chunks  # the installed mcap takes them
    if not whole_chunks:  # as with an mcap whose Writer has no such way in: one record at a time
        monkeypatch.setattr(ChunkWriter, "can_add_chunks", property(lambda self: False))
    samples = _samples(5000)
    path = tmp_path / "run.mcap"
    _write(path, samples, 16 * 1024)
    want = _expected(samples)

    with open(path, "rb") as f:  # mcap's indexed reader: the summary's chunk and message indexes
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == len(want)
        assert summary.statistics.message_start_time == samples.t_ns[0]
        assert summary.statistics.message_end_time == samples.t_ns[-1]
        assert len(summary.chunk_indexes) >= 20  # about 16 kB each
        got = [(m.log_time, m.publish_time, m.sequence, m.data) for _, _, m in reader.iter_messages()]
    assert [g[0] for g in got] == samples.t_ns.tolist()
    assert [g[1] for g in got] == samples.t_ns.tolist()
    assert [g[2] for g in got] == samples.seq.tolist()
    decoded = [codec.decode_as(g[3], Telemetry) for g in got]
    assert decoded == want  # every float bit for bit (msgspec's == on floats)
    assert all(np.signbit(d.rates[1]) == np.signbit(w.rates[1]) for d, w in zip(decoded, want, strict=True))

    with open(path, "rb") as f:  # the streaming reader: chunks' CRCs checked, channel known before use
        records = list(StreamReader(f, skip_magic=False, validate_crcs=True).records)
    kinds = [type(r).__name__ for r in records]
    assert kinds.count("Message") == len(want)
    assert kinds.index("Channel") < kinds.index("Message")  # a reader without the summary knows it first
    ours = list(read_messages(path))
    assert [codec.decode_as(m.data, Telemetry) for m in ours] == want
    info = recording_info(path)
    assert info.channels.get(telemetry_key("rig")) == len(want)
    assert info.report.complete


def test_a_built_chunk_after_the_writers_own_keeps_the_order_and_the_channels(tmp_path: Path) -> None:
    """A configuration through `add` (mcap's own chunk), then the built chunks: read in that order."""
    from nutmon.service.ingest.write import import_traffic
    from nutmon.sim.files.spacecraft_file import load_spacecraft

    craft = load_spacecraft(Path(__file__).parent / "reference" / "basilisk_telemetry" / "rig_boom.toml")
    samples = _samples(300)
    mapping = _Mapping()
    mapping.craft = "rig"  # type: ignore[attr-defined]
    key, config, _ = next(import_traffic(samples, craft, mapping))  # type: ignore[arg-type]
    path = tmp_path / "run.mcap"
    writer = RecordingWriter(path, 1e9, 4096, "test", start_wall_ns=EPOCH_NS)
    writer.add(key, codec.encode(config), log_time_ns=EPOCH_NS)
    tkey = telemetry_key("rig")
    cid = writer.channel_for(tkey)
    writer.add_chunks(tkey, build_chunks(cid, telemetry_pieces(samples, "rig", mapping), samples.t_ns,
                                         samples.seq, 4096))  # fmt: skip
    writer.finish()
    keys = [m.key for m in read_messages(path)]
    assert keys == [config_key("rig")] + [tkey] * len(samples)
    assert isinstance(writer._writer, ChunkWriter)


def test_a_chunk_of_another_channel_or_of_a_config_key_is_refused(tmp_path: Path) -> None:
    samples = _samples(10)
    writer = RecordingWriter(tmp_path / "run.mcap", 1e9, 4096, "test", start_wall_ns=EPOCH_NS)
    cid = writer.channel_for(telemetry_key("rig"))
    chunks = list(build_chunks(cid + 7, telemetry_pieces(samples, "rig", _Mapping()), samples.t_ns,
                               samples.seq, 4096))  # fmt: skip
    with pytest.raises(ValueError, match="not"):
        writer.add_chunks(telemetry_key("rig"), chunks)
    with pytest.raises(ValueError, match="needs add"):
        writer.add_chunks(config_key("rig"), chunks)
    writer.finish()
