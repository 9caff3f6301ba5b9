"""Fuzz: every decoder of the contract against hostile payloads, through the monitor and the viewer.

Generated documents mix the contract's own field names (so many get deep into validation) with wrong
types, huge and non-finite numbers, deep nesting and random bytes. Nothing may raise: a bad payload is
a BAD_MESSAGE (monitor) or a MessageError (the codec). The default run generates a few thousand; set
NUTMON_FUZZ_EXAMPLES (e.g. 100000) for a campaign.
"""

from __future__ import annotations

import json
import math
import os

import msgspec
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from nutmon.schemas import codec
from nutmon.schemas.messages import MESSAGE_TYPES, Telemetry
from nutmon.service.monitor import Monitor
from nutmon.service.monitor.telemetry_input import decode_telemetry
from nutmon.service.view.rerun_view import ViewState
from nutmon.sim.dynamics.messages import config_message
from nutmon.sim.dynamics.runner import Simulation
from nutmon.sim.files.scenario import load_scenario

EXAMPLES = int(os.environ.get("NUTMON_FUZZ_EXAMPLES", "300"))
# a campaign runs in batches, each a Hypothesis run of its own: one run's bookkeeping of what it has
# generated grows with it (5,000 examples cost 15.6 ms each, 1,000 12.5 ms; a single run of 100,000 had
# not finished one test in 45 min), batches keep the cost per example flat
BATCH = 5000
batches = pytest.mark.parametrize("batch", range(max(1, math.ceil(EXAMPLES / BATCH))))
PER_BATCH = min(EXAMPLES, BATCH)
FIELDS = sorted(
    {
        f.encode_name
        for t in (Telemetry, *[v for v in MESSAGE_TYPES.values() if isinstance(v, type)])
        for f in msgspec.structs.fields(t)
    }
    | {"setting", "locked", "id", "body1", "body2", "hinge", "phases", "mass", "inertia"}
)
scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(2**80), max_value=2**80),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([1e308, -1e308, 5e-324, 0.0, -0.0, 10.0, 3.15]),
    st.text(max_size=12),
    st.sampled_from(["low", "high", "medium", "nonlinear", "galileo-like", "slip"]),
)
values = st.recursive(
    scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=5),
        st.dictionaries(st.sampled_from(FIELDS) | st.text(max_size=6), inner, max_size=6),
    ),
    max_leaves=20,
)
documents = st.dictionaries(st.sampled_from(FIELDS), values, max_size=12)
KEYS = [
    "nutmon/galileo-like/telemetry",
    "nutmon/galileo-like/config",
    "nutmon/galileo-like/truth",
    "nutmon/galileo-like/monitor/estimate",
    "nutmon/galileo-like/monitor/event",
    "nutmon/galileo-like/monitor/housekeeping",
    "nutmon/galileo-like/cmd/spring",
    "nutmon/galileo-like/cmd/lockout",
    "nutmon/galileo-like/cmd/spring/ack",
]


def _payload(doc: dict, raw: bytes, kind: int) -> bytes:
    if kind == 0:
        return raw
    if kind == 1:
        return ("[" * 5000 + "]" * 5000).encode()  # deep nesting
    return json.dumps(doc, allow_nan=True, default=str).encode()


_SIM = Simulation(load_scenario("galileo_low_spin"))
_CONFIG = codec.encode(config_message(_SIM, 0, "start"))


@batches
@settings(max_examples=PER_BATCH, deadline=None, suppress_health_check=list(HealthCheck))
@given(
    doc=documents,
    raw=st.binary(max_size=64),
    kind=st.sampled_from([0, 1, 2, 2, 2, 2]),
    key=st.sampled_from(KEYS),
)
def test_no_payload_crashes_a_decoder(batch: int, doc: dict, raw: bytes, kind: int, key: str) -> None:
    payload = _payload(doc, raw, kind)
    monitor = Monitor()
    monitor.configure_bytes(_CONFIG, "galileo-like")
    if key.endswith("/telemetry"):
        out = monitor.telemetry_bytes(payload, "galileo-like")
        assert all(e.name in ("BAD_MESSAGE", "ESTIMATOR_RESTARTED") for _, e in out.events)
    elif key.endswith("/config"):
        monitor.configure_bytes(payload, "galileo-like")
    try:
        msg = codec.decode_for_key(key, payload)
    except codec.MessageError:
        return
    ViewState().add(key, msg)  # a valid message of the contract: the viewer draws it


@batches
@settings(max_examples=PER_BATCH, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.lists(
        st.tuples(
            st.sampled_from([1, 1, 1, 1, 2, 5, 0, -1, -3, 40]),  # seq step: mostly the next sample
            st.sampled_from([0.1, 0.1, 0.1, 0.2, 0.0, -0.1, 3.0]),  # t step, s
            st.sampled_from([None, None, "a", "a", "b"]),  # run id
        ),
        max_size=60,
    )
)
def test_the_sequence_trackers_fast_path_agrees_with_the_general_one(batch: int, steps: list) -> None:
    """`SequenceTracker.accept` takes a fast path for the next sample in order; over any sequence of
    repeats, gaps, reordering, time going back and new runs it must decide, report and count exactly as
    the general path (`_accept`) alone does."""
    from nutmon.schemas.types import Spring
    from nutmon.service.monitor.telemetry_input import SequenceTracker

    fast, general = SequenceTracker(), SequenceTracker()
    seq, t = 10, 5.0
    for d_seq, d_t, run in steps:
        seq, t = max(seq + d_seq, 0), round(max(t + d_t, 0.0), 6)
        msg = Telemetry(craft="c", t=t, seq=seq, rates=(0.0, 0.0, 1.0), beta=0.0, spring=Spring.LOW,
                        locked=False, run=run)  # fmt: skip
        a, b = fast.accept(msg), general._accept(msg)
        assert a == b  # (accepted, the events themselves, resynchronised)
        assert fast == general  # the whole state: counters, last seq and t, rate, candidates


@batches
@settings(max_examples=PER_BATCH, deadline=None, suppress_health_check=list(HealthCheck))
@given(doc=documents, craft=st.sampled_from(["galileo-like", "fleet-0001", "a b", "", "x" * 65, 3]))
def test_a_configured_crafts_decoder_agrees_with_the_contracts(batch: int, doc: dict, craft: object) -> None:
    """The known-craft decoder leaves the id's pattern out; for a message naming the configured craft it
    must accept and reject exactly what the contract's decoder does (the monitor checks the name)."""
    sample = {"t": 1.0, "seq": 2, "rates": [0.0, 0.01, 1.0], "beta": 0.0, "spring": "low", "locked": False}
    payload = json.dumps({**sample, **doc, "craft": craft}, allow_nan=True, default=str).encode()
    full, why_full = decode_telemetry(payload)
    fast, why_fast = decode_telemetry(payload, known_craft=True)
    if craft in ("galileo-like", "fleet-0001"):  # valid ids: the same answer
        assert (why_full is None) == (why_fast is None), (why_full, why_fast)
        if full is not None:
            assert codec.to_builtins(full) == codec.to_builtins(fast)
    elif fast is not None:  # an invalid id got through: the craft's key (a valid id) must differ from it
        assert fast.craft != "galileo-like"
    monitor = Monitor()
    monitor.configure_bytes(_CONFIG, "galileo-like")
    out = monitor.telemetry_bytes(payload, "galileo-like")
    if craft != "galileo-like":
        assert [e.name for _, e in out.events] == ["BAD_MESSAGE"]
