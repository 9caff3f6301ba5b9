"""Writing imported samples as a recording like the recorder's: the configuration (from the spacecraft
file and the mapping's hinge state) at t = 0, then one telemetry message per sample, each with its row's
UTC time as log and publish time, into a file that appears only once it is whole.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import msgspec
import numpy as np

from nutmon.schemas import codec
from nutmon.schemas.codec import config_key, telemetry_key
from nutmon.schemas.messages import Config, Telemetry
from nutmon.schemas.types import Model
from nutmon.service.ingest.mapping import Mapping
from nutmon.service.ingest.samples import ImportSummary, Samples
from nutmon.service.recording.chunks import BuiltChunk, build_chunks
from nutmon.service.recording.mcap import RecordingWriter
from nutmon.sim.files.spacecraft_file import spacecraft_to_document
from nutmon.sim.model.spacecraft import Spacecraft

__all__ = ["IMPORT_METADATA", "import_traffic", "telemetry_pieces", "write_recording"]

_ENCODER = msgspec.json.Encoder()
CHUNK = 512 * 1024  # bytes of records per chunk: large, the file is written at once
IMPORT_METADATA = "nutmon.import"  # the metadata record that says where an imported recording came from


def import_traffic(
    samples: Samples, craft: Spacecraft, mapping: Mapping
) -> Iterator[tuple[str, object, int]]:
    """(key, message, log time Unix ns) of an imported run, in time order: its configuration, then the
    telemetry; what `write_recording` writes and `monitor --input` reads from a table directly."""
    craft_id = mapping.craft or craft.id
    h = craft.hinge
    config = Config(
        craft=craft_id,
        t=0.0,
        seq=0,
        reason="start",  # type: ignore[arg-type]
        spacecraft=spacecraft_to_document(craft),
        scenario=None,
        spring=mapping.spring,
        locked=mapping.locked,
        K=h.spring(mapping.spring),
        b=h.damping,
        stiction_torque=h.stiction_torque,
        sample_rate=samples.rate_hz,
        model=Model.MEASURED,
    )
    yield config_key(craft_id), config, int(samples.t_ns[0])
    key = telemetry_key(craft_id)
    beta_of = samples.beta.tolist() if samples.beta is not None else [None] * len(samples)
    t, t_ns, seq, rates, beta = (samples.t.tolist(), samples.t_ns.tolist(), samples.seq.tolist(),
                                 samples.rates.tolist(), beta_of)  # fmt: skip
    spring, locked = mapping.spring, mapping.locked
    for i in range(len(t)):
        w = rates[i]
        yield key, Telemetry(craft_id, t[i], seq[i], (w[0], w[1], w[2]), beta[i], spring, locked), t_ns[i]


def telemetry_pieces(samples: Samples, craft_id: str, mapping: Mapping) -> list[Any]:
    """The telemetry messages' JSON documents of `samples` as pieces for `build_chunks`: Arrow string
    columns (each float in Arrow's shortest round-trip text: 0.00001 where msgspec writes 1e-5, the same
    numbers bit for bit) between constant texts, the contract's fields in `codec.encode`'s order.
    Arrow's kernels let the GIL go, so two threads format at once (msgspec's own texts, made a column at
    a time, cost as much CPU and hold the GIL: the import was 30 % slower with them)."""
    import pyarrow as pa
    import pyarrow.compute as pc

    def text(values: np.ndarray) -> pa.Array:
        if values.dtype.kind == "f" and not np.isfinite(values).all():
            raise ValueError("telemetry_pieces: a value is not finite (normalise drops those rows)")
        texts = pc.cast(pa.array(values), pa.string())
        if values.dtype.kind == "f" and np.any(np.signbit(values) & (values == 0)):
            texts = pc.if_else(pc.equal(texts, "-0"), "-0.0", texts)  # "-0" would read as the integer 0
        return texts

    rates = samples.rates
    spring = _ENCODER.encode(mapping.spring).decode()
    locked = "true" if mapping.locked else "false"
    return [
        '{"craft":' + _ENCODER.encode(craft_id).decode() + ',"t":', text(samples.t),
        ',"seq":', text(samples.seq), ',"rates":[', text(rates[:, 0]), ",", text(rates[:, 1]), ",",
        text(rates[:, 2]), '],"beta":', text(samples.beta) if samples.beta is not None else "null",
        f',"spring":{spring},"locked":{locked}}}',
    ]  # fmt: skip


def write_recording(
    out: str | Path,
    samples: Samples,
    summary: ImportSummary,
    craft: Spacecraft,
    mapping: Mapping,
    source: dict[str, str],
    progress: Callable[[float], None] | None = None,
) -> int:
    """Write the recording to `out` (through `out`.partial, renamed when whole: an interrupted import
    leaves nothing); the messages written. `source`: what the import read (file, mapping, spacecraft),
    kept with the summary's counts in the `nutmon.import` metadata record."""
    out = Path(out)
    partial = out.with_name(out.name + ".partial")
    writer = RecordingWriter(partial, 1e9, CHUNK, "nutmon import", start_wall_ns=int(samples.t_ns[0]))
    try:
        writer.add_metadata(
            IMPORT_METADATA,
            {**source, **{k: str(v) for k, v in vars(summary).items()}},
        )
        traffic = import_traffic(samples, craft, mapping)
        key, config, _ = next(traffic)
        writer.add(key, codec.encode(config), log_time_ns=int(samples.t_ns[0]))  # checked, describes the run
        craft_id = config.craft  # type: ignore[attr-defined]
        key = telemetry_key(craft_id)
        cid = writer.channel_for(key)
        step = 65_536  # rows formatted at a time: memory bounded, progress shown

        def chunks(lo: int) -> tuple[float, list[BuiltChunk]]:
            # made here from checked values (normalise's bounds, the mapping's craft id): recorded
            # without the per-payload check the bus's messages get
            part = samples.rows(lo, lo + step)
            pieces = telemetry_pieces(part, craft_id, mapping)
            return float(part.t[-1]), list(build_chunks(cid, pieces, part.t_ns, part.seq, CHUNK))

        # Arrow's kernels, numpy and zstd let the GIL go: two threads make the chunks of the next rows
        # while this one writes (in order) those made
        with ThreadPoolExecutor(2) as pool:
            for t_last, made in pool.map(chunks, range(0, len(samples), step)):
                writer.add_chunks(key, made)
                if progress is not None:
                    progress(t_last)
        n = 1 + len(samples)
        writer.finish()
        os.replace(partial, out)
        return n
    except BaseException:
        writer.finish()
        with contextlib.suppress(OSError):
            partial.unlink()
        raise
