"""The message codec and the key expressions of the bus: one place for the wire format.

Messages are JSON objects (UTF-8, compact, no NaN/Infinity), each a typed struct of `messages.py`
whose generated JSON Schema is in this folder (`schema(name)`); the same schema is the MCAP channel
schema. Keys are namespaced per spacecraft: `nutmon/<craft>/<topic>`.

`encode` writes a struct; `decode_as` / `convert_as` read a payload or a parsed document into one,
raising `MessageError` with a readable reason.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from functools import cache, cached_property
from importlib import resources
from typing import Any, TypeVar

import msgspec

from nutmon.schemas.errors import MessageError
from nutmon.schemas.events import EVENT_MESSAGES
from nutmon.schemas.messages import COMMAND_ID_MAX, MESSAGE_TYPES, EventMessage

__all__ = [
    "ROOT",
    "SCHEMA_NAMES",
    "MessageError",
    "command_id_of",
    "convert_as",
    "decode",
    "decode_as",
    "decode_for_key",
    "encode",
    "json_safe",
    "key",
    "output_line",
    "schema",
    "schema_for_key",
    "schema_text",
    "to_builtins",
]

SCHEMA_NAMES = tuple(MESSAGE_TYPES)
_TOO_DEEP = "not a message: nested too deeply"
ROOT = "nutmon"
T = TypeVar("T")


def json_safe(obj: Any) -> Any:
    """Replace non-finite floats by None (JSON has no inf/nan) and tuples by lists, recursively."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_safe(v) for v in obj]
    if hasattr(obj, "item") and not isinstance(obj, str):  # numpy scalars
        return json_safe(obj.item())
    return obj


def _refuse_constant(name: str) -> None:
    raise MessageError(f"non-finite number {name} is not allowed")


def _numpy_scalar(obj: Any) -> Any:
    if hasattr(obj, "item"):
        return obj.item()
    raise TypeError(f"cannot encode {type(obj).__name__}")


_ENCODER = msgspec.json.Encoder(enc_hook=_numpy_scalar)


def to_builtins(msg: Any) -> Any:
    """A struct (or anything holding structs and numpy scalars) as plain JSON types, fields in their
    declared order, UNSET fields left out, non-finite floats as None."""
    # msgspec's encoder writes non-finite floats as null and tuples as arrays, in C; parsed back, the
    # plain types are exactly json_safe(msgspec.to_builtins(msg)), at a fraction of its cost
    return json.loads(_ENCODER.encode(msg))


def encode(msg: msgspec.Struct | dict[str, Any]) -> bytes:
    """A message as compact UTF-8 JSON; ValueError on NaN or Infinity in a dict (they are not JSON).
    The text is Python's JSON, so the simulator's bytes are those of earlier versions (the reference
    recordings' traffic is compared byte for byte)."""
    doc = to_builtins(msg) if isinstance(msg, msgspec.Struct) else msg
    return json.dumps(doc, separators=(",", ":"), allow_nan=False).encode()


def encode_fast(msg: msgspec.Struct) -> bytes:
    """The same document as `encode`, by msgspec's C encoder alone: floats in its shortest round-trip
    form (1e-5 where Python writes 1e-05: the same numbers), non-finite ones as null. A twentieth of the
    cost: the monitor's outputs, one per craft per estimate period."""
    return _ENCODER.encode(msg)


class _Output(msgspec.Struct):
    key: str
    message: Any


def output_line(key: str, msg: msgspec.Struct) -> str:
    """One output as the JSON line `nutmon monitor --input` prints, {"key": ..., "message": ...}: the
    message's text is `encode_fast`'s, byte for byte the payload the live monitor publishes (and a
    fraction of the cost of Python's json over the plain types)."""
    return _ENCODER.encode(_Output(key, msg)).decode()


def _readable(exc: Exception) -> str:
    return str(exc).replace("Object contains unknown field", "unknown field")


@cache
def _decoder(cls: Any) -> msgspec.json.Decoder:
    return msgspec.json.Decoder(cls)


class _EventName(msgspec.Struct):
    name: Any = None


def _event_struct(name: Any) -> type[EventMessage]:
    """The message struct of the event `name` (each event's values are its own struct)."""
    struct = EVENT_MESSAGES.get(name) if isinstance(name, str) else None
    if struct is None:
        raise MessageError(f"not an event message: no event named {name!r}")
    return struct


def decode_as(payload: bytes | bytearray | memoryview | str, cls: type[T]) -> T:
    """Decode and validate a payload as message struct `cls`; MessageError says why it is not one. An
    `EventMessage` is decoded as the struct of the event its name says (its values typed)."""
    try:
        if cls is EventMessage:
            cls = _event_struct(_decoder(_EventName).decode(payload).name)  # type: ignore[assignment]
        return _decoder(cls).decode(payload)
    except msgspec.ValidationError as exc:
        raise MessageError(f"not a {cls.__name__.lower()} message: {_readable(exc)}") from None
    except msgspec.DecodeError as exc:
        raise MessageError(f"not JSON: {exc}") from None
    except RecursionError:
        raise MessageError(_TOO_DEEP) from None


def decode_for_key(key_expr: str, payload: bytes | bytearray | memoryview | str) -> Any:
    """Decode a payload as the message type its key carries (`schema_for_key`); MessageError if the key
    is outside the contract or the payload is not a valid message of that type."""
    from nutmon.schemas.messages import COMMANDS

    name = schema_for_key(key_expr)
    if name is None:
        raise MessageError(f"{key_expr}: not a key of the contract")
    if name == "command":
        command = COMMANDS.get(key_expr.rsplit("/", 1)[-1])
        if command is None:
            raise MessageError(f"{key_expr}: no such command (commands: {', '.join(COMMANDS)})")
        return decode_as(payload, command)
    return decode_as(payload, MESSAGE_TYPES[name])


class _CommandId(msgspec.Struct):
    id: Any = None


def command_id_of(payload: bytes | bytearray | memoryview | str) -> str | None:
    """The id of a command payload that failed validation, when it has a readable one (to echo in the
    ack, so that the operator can match the rejection to the command)."""
    try:
        found = _decoder(_CommandId).decode(payload).id
    except (msgspec.ValidationError, msgspec.DecodeError, RecursionError):
        return None
    # the contract's bound: a longer id (1 MB, say) is not echoed back into the ack
    return found if isinstance(found, str) and 0 < len(found) <= COMMAND_ID_MAX else None


def convert_as(doc: Any, cls: type[T]) -> T:
    """Validate an already parsed document (a recording, a test) as message struct `cls` (an event: as its
    own struct, see `decode_as`)."""
    try:
        if cls is EventMessage:
            cls = _event_struct(doc.get("name") if isinstance(doc, dict) else None)  # type: ignore[assignment]
        return msgspec.convert(doc, cls, strict=True)
    except msgspec.ValidationError as exc:
        raise MessageError(f"not a {cls.__name__.lower()} message: {_readable(exc)}") from None
    except RecursionError:
        raise MessageError(_TOO_DEEP) from None


def decode(payload: bytes | bytearray | memoryview | str) -> dict[str, Any]:
    """Parse a message; MessageError if it is not a JSON object or holds NaN/Infinity."""
    try:
        text = payload if isinstance(payload, str) else bytes(payload).decode("utf-8")
        doc = json.loads(text, parse_constant=_refuse_constant)
    except MessageError:
        raise
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise MessageError(f"not JSON: {exc}") from None
    except RecursionError:
        raise MessageError(_TOO_DEEP) from None
    if not isinstance(doc, dict):
        raise MessageError(f"a message must be a JSON object, got {type(doc).__name__}")
    return doc


@cache
def schema_text(name: str) -> str:
    """The JSON Schema of a message type, as text (for MCAP channel schemas)."""
    if name not in SCHEMA_NAMES:
        raise KeyError(f"no schema {name!r}; schemas: {', '.join(SCHEMA_NAMES)}")
    return resources.files("nutmon.schemas").joinpath(f"{name}.schema.json").read_text(encoding="utf-8")


def schema(name: str) -> dict[str, Any]:
    """The JSON Schema of a message type."""
    return json.loads(schema_text(name))


def key(craft: str, *topic: str) -> str:
    """`nutmon/<craft>/<topic...>`, e.g. key("galileo-like", "telemetry")."""
    return "/".join((ROOT, craft, *topic))


def telemetry_key(craft: str) -> str:
    return key(craft, "telemetry")


def truth_key(craft: str) -> str:
    return key(craft, "truth")


def config_key(craft: str) -> str:
    return key(craft, "config")


def command_key(craft: str, name: str) -> str:
    return key(craft, "cmd", name)


def ack_key(craft: str, name: str) -> str:
    return key(craft, "cmd", name, "ack")


def monitor_key(craft: str, topic: str) -> str:
    """nutmon/<craft>/monitor/<estimate|event|housekeeping>."""
    return key(craft, "monitor", topic)


def alive_key(craft: str, node: str) -> str:
    return key(craft, "alive", node)


@dataclass(frozen=True)
class CraftPattern:
    """The spacecraft a node serves: an id, or a glob with `*` (any run of id characters), e.g.
    `fleet-a-*`: the shard of a fleet one monitor process takes. `chunk` is the Zenoh key chunk that
    selects the same ids (`*` alone, else `$*` for the sub-chunk wildcard), so Zenoh does the routing."""

    text: str

    def __post_init__(self) -> None:
        if not self.text or not re.fullmatch(r"[A-Za-z0-9_*-]+", self.text) or len(self.text) > 64:
            raise MessageError(
                f"not a spacecraft id or pattern (letters, digits, '_', '-', and '*' as a wildcard): "
                f"{self.text!r}"
            )

    @property
    def is_id(self) -> bool:
        return "*" not in self.text

    @property
    def chunk(self) -> str:
        return "*" if set(self.text) == {"*"} else self.text.replace("*", "$*")

    def matches(self, craft: str) -> bool:
        return self._regex.fullmatch(craft) is not None

    @cached_property
    def _regex(self) -> re.Pattern:
        # compiled once per pattern (it is matched on every message); cached_property writes the
        # instance's __dict__ directly, so it works on a frozen dataclass
        return _pattern_regex(self.text)


@cache
def _pattern_regex(text: str) -> re.Pattern:
    """A spacecraft pattern's regular expression, compiled once (it is matched on every message)."""
    return re.compile(re.escape(text).replace(r"\*", "[A-Za-z0-9_-]*"))


def schema_for_key(key_expr: str) -> str | None:
    """The message type carried on a key, or None for keys outside the contract."""
    parts = key_expr.split("/")
    if len(parts) < 3 or parts[0] != ROOT:
        return None
    topic = parts[2:]
    if topic in (["telemetry"], ["truth"], ["config"]):
        return topic[0]
    if len(topic) == 2 and topic[0] == "cmd":
        return "command"
    if len(topic) == 2 and topic[0] == "monitor" and topic[1] in ("estimate", "event", "housekeeping"):
        return topic[1]
    if len(topic) == 3 and topic[0] == "cmd" and topic[2] == "ack":
        return "ack"
    return None
