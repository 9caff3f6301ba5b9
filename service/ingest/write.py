"""Writing imported samples as a recording like the recorder's: the configuration (from the spacecraft
file and the mapping's hinge state) at t = 0, then one telemetry message per sample, each with its row's
UTC time as log and publish time, into a file that appears only once it is whole.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterator
from pathlib import Path

from nutmon.schemas import codec
from nutmon.schemas.codec import config_key, telemetry_key
from nutmon.schemas.messages import Config, Telemetry
from nutmon.schemas.types import Model
from nutmon.service.ingest.mapping import Mapping
from nutmon.service.ingest.samples import ImportSummary, Samples
from nutmon.service.recording.mcap import RecordingWriter
from nutmon.sim.files.spacecraft_file import spacecraft_to_document
from nutmon.sim.model.spacecraft import Spacecraft

__all__ = ["IMPORT_METADATA", "import_traffic", "write_recording"]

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
    t, t_ns, seq, rates, beta = (samples.t.tolist(), samples.t_ns.tolist(), samples.seq.tolist(),
                                 samples.rates.tolist(), samples.beta.tolist())  # fmt: skip
    spring, locked = mapping.spring, mapping.locked
    for i in range(len(t)):
        w = rates[i]
        yield key, Telemetry(craft_id, t[i], seq[i], (w[0], w[1], w[2]), beta[i], spring, locked), t_ns[i]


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
    writer = RecordingWriter(partial, 1e9, 512 * 1024, "nutmon import", start_wall_ns=int(samples.t_ns[0]))
    try:
        writer.add_metadata(
            IMPORT_METADATA,
            {**source, **{k: str(v) for k, v in vars(summary).items()}},
        )
        traffic = import_traffic(samples, craft, mapping)
        key, config, log_ns = next(traffic)
        writer.add(key, codec.encode(config), log_time_ns=log_ns)  # checked, and described as a run
        n, batch = 1, 8192
        payloads: list[bytes] = []
        times: list[int] = []
        seqs: list[int] = []
        for key, msg, log_ns in traffic:
            # made here from checked values (normalise's bounds, the mapping's craft id): recorded
            # without the per-payload check the bus's messages get (a sixth of the cost)
            payloads.append(codec.encode_fast(msg))  # type: ignore[arg-type]
            times.append(log_ns)
            seqs.append(msg.seq)  # type: ignore[attr-defined]
            if len(payloads) == batch:
                writer.add_made(key, payloads, times, seqs)
                n += batch
                payloads, times, seqs = [], [], []
                if progress is not None:
                    progress(msg.t)  # type: ignore[attr-defined]
        if payloads:
            writer.add_made(key, payloads, times, seqs)
            n += len(payloads)
        writer.finish()
        os.replace(partial, out)
        return n
    except BaseException:
        writer.finish()
        with contextlib.suppress(OSError):
            partial.unlink()
        raise
