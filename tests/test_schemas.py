"""The contract: the committed JSON Schemas are the ones the structs generate, and every message the
simulator and the monitor build validates against them."""

from __future__ import annotations

import dataclasses
import json

import jsonschema
import pytest

from nutmon.schemas import codec
from nutmon.schemas.generate import generated_text
from nutmon.schemas.messages import MESSAGE_TYPES, EventMessage, LockoutCommand, SpringCommand
from nutmon.sim.dynamics.messages import scenario_traffic
from nutmon.sim.dynamics.runner import Simulation
from nutmon.sim.files.scenario import load_scenario
from support import contract_validator


@pytest.mark.parametrize("name", list(MESSAGE_TYPES))
def test_committed_schema_is_the_generated_one(name: str) -> None:
    assert codec.schema_text(name) == generated_text(name), "run: python -m nutmon.schemas.generate"


def test_simulator_messages_validate_against_their_schema_and_decode_back() -> None:
    sim = Simulation(dataclasses.replace(load_scenario("spring_switch"), duration=320.0))
    seen = set()
    for key, msg in scenario_traffic(sim, block_samples=400):
        name = codec.schema_for_key(key)
        payload = codec.encode(msg)
        if name not in seen or msg.seq % 997 == 0:
            contract_validator(name).validate(codec.decode(payload))
            seen.add(name)
        assert codec.decode_for_key(key, payload) == msg
    assert seen == {"telemetry", "truth", "config"}


@pytest.mark.parametrize(
    ("key", "payload", "valid"),
    [
        ("nutmon/x/cmd/spring", b'{"id": "c1", "setting": "high"}', True),
        ("nutmon/x/cmd/lockout", b'{"id": "c2", "locked": true}', True),
        ("nutmon/x/cmd/spring", b'{"id": "c3", "setting": "medium"}', False),
        ("nutmon/x/cmd/spring", b'{"id": "", "setting": "low"}', False),
        ("nutmon/x/cmd/lockout", b'{"id": "c4", "locked": true, "setting": "low"}', False),
    ],
)
def test_commands_follow_one_contract_in_the_schema_and_the_decoder(
    key: str, payload: bytes, valid: bool
) -> None:
    schema_ok = jsonschema.Draft202012Validator(codec.schema("command")).is_valid(codec.decode(payload))
    try:
        msg = codec.decode_for_key(key, payload)
        decoder_ok = True
    except codec.MessageError:
        decoder_ok = False
    assert schema_ok == decoder_ok == valid
    if valid:
        assert isinstance(msg, SpringCommand if key.endswith("spring") else LockoutCommand)


def test_a_key_outside_the_contract_is_a_message_error() -> None:
    with pytest.raises(codec.MessageError, match="not a key of the contract"):
        codec.decode_for_key("other/thing", b"{}")


def test_the_contracts_reference_is_generated_from_the_structs_and_lists_every_event() -> None:
    """schemas/README.md is the generator's (the structs' descriptions, every event's id, severity and
    persistence); an event declared but missing from it, or a stale file, fails."""
    from pathlib import Path

    from nutmon.schemas.events import EVENTS
    from nutmon.schemas.generate import generated_readme

    committed = (Path(__file__).resolve().parents[1] / "schemas" / "README.md").read_text(encoding="utf-8")
    assert committed == generated_readme(), "run: python -m nutmon.schemas.generate"
    for e in EVENTS.values():
        assert f"| 0x{e.id:03x} | {e.name} | {e.severity} |" in committed


def test_an_event_decodes_as_its_own_struct_and_its_schema_tags_values_by_name() -> None:
    """The contract types an event's values: decoding takes the struct its name says, a name outside the
    declarations is not an event, and the schema's values follow the name (JSON Schema's if/then)."""
    from nutmon.schemas.events import EVENTS, ReasonValues

    doc = {
        "craft": "x",
        "t": 1.0,
        "seq": 0,
        "id": 0x301,
        "name": "ESTIMATOR_RESTARTED",
        "severity": "ACTIVITY_LO",
        "state": "report",
        "text": "estimators restarted: first telemetry",
        "values": {"reason": "first telemetry"},
    }
    event = codec.decode_as(json.dumps(doc), EventMessage)
    assert isinstance(event.values, ReasonValues) and event.values.reason == "first telemetry"
    with pytest.raises(codec.MessageError, match="no event named"):
        codec.decode_as(json.dumps({**doc, "name": "NOT_AN_EVENT"}), EventMessage)
    with pytest.raises(codec.MessageError):
        codec.decode_as(json.dumps({**doc, "values": {"reason": 3}}), EventMessage)
    schema = codec.schema("event")
    jsonschema.validate(doc, schema)
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate({**doc, "values": {"missing": 1}}, schema)
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate({**doc, "id": 0x100}, schema)  # the id is the name's
    assert len(schema["allOf"]) == len(EVENTS)


def test_to_builtins_is_json_safe_of_msgspec_s_builtins() -> None:
    """to_builtins goes through msgspec's C encoder (the monitor calls it on every output); it must give
    exactly the plain types json_safe(msgspec.to_builtins(...)) gave: non-finite floats as None, tuples
    as lists, numpy scalars as Python numbers, fields in declared order, and so the same bytes."""
    import msgspec
    import numpy as np

    from nutmon.schemas.codec import encode, json_safe, to_builtins

    doc = {
        "a": np.float64(1.25),
        "b": (1, float("nan"), float("inf"), -float("inf")),
        "c": [np.int64(7), {"d": np.float32(0.5), "e": "é"}],
        "f": 1e-05,
        "g": 1.5e20,
        "h": None,
        "i": True,
    }
    reference = json_safe(msgspec.to_builtins(doc, enc_hook=lambda o: o.item()))
    assert to_builtins(doc) == reference
    assert list(to_builtins(doc)) == list(reference)
    assert encode(to_builtins(doc)) == json.dumps(reference, separators=(",", ":")).encode()


def test_the_fast_encoder_writes_the_document_encode_writes() -> None:
    """The monitor's outputs are encoded by msgspec's C encoder alone (a twentieth of the cost): its
    floats are written in msgspec's shortest form (1e-5, not 1e-05), but the document is encode's, value
    for value, with non-finite floats as null, and it is what the schema accepts."""
    from nutmon.schemas.codec import encode, encode_fast
    from nutmon.schemas.messages import Wobble
    from nutmon.service.monitor import Monitor

    wobble = Wobble(float("nan"), 1e-05, 1.5e20, None)
    assert json.loads(encode_fast(wobble)) == {"w_x": None, "w_y": 1e-05, "beta": 1.5e20, "angle": None}
    assert json.loads(encode_fast(wobble)) == json.loads(encode(wobble))
    monitor = Monitor()
    outputs = []
    sim = Simulation(dataclasses.replace(load_scenario("noisy_sensors"), duration=60.0))
    for key, doc in scenario_traffic(sim):
        if key.endswith("/config"):
            monitor.configure(doc)
        elif key.endswith("/telemetry"):
            out = monitor.telemetry(doc)
            outputs += [(topic, msg) for topic, items in out.by_topic() for _, msg in items]
    assert {topic for topic, _ in outputs} == {"estimate", "event", "housekeeping"}
    for topic, msg in outputs:
        doc = json.loads(encode_fast(msg))
        assert doc == json.loads(encode(msg))
        contract_validator(topic).validate(doc)
