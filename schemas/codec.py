"""The message codec and the key expressions of the bus: one place for the wire format.

Messages are JSON objects (UTF-8, compact, no NaN/Infinity), each described by a JSON Schema in this
folder (`schema(name)`); the same schema is the MCAP channel schema. Keys are namespaced per spacecraft:
`nutmon/<craft>/<topic>`.
"""

from __future__ import annotations

import json
import math
from functools import cache
from importlib import resources
from typing import Any

SCHEMA_NAMES = ("telemetry", "truth", "config", "command", "ack", "estimate", "event", "housekeeping")
ROOT = "nutmon"


class MessageError(ValueError):
    """A payload that is not a valid message (not UTF-8 JSON, not an object, NaN/Infinity)."""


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


def encode(doc: dict[str, Any]) -> bytes:
    """A message as compact UTF-8 JSON; ValueError on NaN or Infinity (they are not JSON)."""
    return json.dumps(doc, separators=(",", ":"), allow_nan=False).encode()


def decode(payload: bytes | bytearray | memoryview | str) -> dict[str, Any]:
    """Parse a message; MessageError if it is not a JSON object or holds NaN/Infinity."""
    try:
        text = payload if isinstance(payload, str) else bytes(payload).decode("utf-8")
        doc = json.loads(text, parse_constant=_refuse_constant)
    except MessageError:
        raise
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise MessageError(f"not JSON: {exc}") from None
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
