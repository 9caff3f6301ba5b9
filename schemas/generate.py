"""Generate the contract's files from its structs: the JSON Schemas and the reference (README.md).

    python -m nutmon.schemas.generate          # rewrite schemas/*.schema.json and schemas/README.md
    python -m nutmon.schemas.generate --check  # exit 1 if a committed file differs from the structs

The files are committed (the schemas are the MCAP channel schemas, so a recording describes itself
without this project); `tests/test_schemas.py` fails when one is out of date.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import msgspec

from nutmon.schemas.documents import ScenarioDocument, SpacecraftDocument
from nutmon.schemas.events import EVENTS
from nutmon.schemas.messages import COMMANDS, MESSAGE_TYPES

__all__ = ["generated_readme", "generated_schema", "generated_text"]

HERE = Path(__file__).resolve().parent
DRAFT = "https://json-schema.org/draft/2020-12/schema"
TITLES = {
    "telemetry": "nutmon telemetry sample",
    "truth": "nutmon simulator truth",
    "config": "nutmon spacecraft configuration",
    "command": "nutmon command",
    "ack": "nutmon command acknowledgement",
    "estimate": "nutmon monitor estimate",
    "event": "nutmon monitor event",
    "housekeeping": "nutmon monitor housekeeping",
}


def _one(struct: Any) -> tuple[dict[str, Any], dict[str, Any]]:
    """(the struct's own schema, the $defs it refers to)."""
    (schema,), components = msgspec.json.schema_components([struct], ref_template="#/$defs/{name}")
    name = schema["$ref"].rsplit("/", 1)[-1]
    body = components.pop(name)
    return body, components


def generated_schema(name: str) -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of message type `name`, generated from its struct."""
    if name == "command":
        variants, defs = [], {}
        for cmd, struct in COMMANDS.items():
            body, more = _one(struct)
            defs.update(more)
            body["title"] = f"cmd/{cmd}"
            variants.append(body)
        doc: dict[str, Any] = {
            "title": TITLES[name],
            "description": "A command to the spacecraft: nutmon/<craft>/cmd/spring ({id, setting}) or "
            "nutmon/<craft>/cmd/lockout ({id, locked}). Each is acknowledged on .../cmd/<name>/ack.",
            "oneOf": variants,
        }
    else:
        body, defs = _one(MESSAGE_TYPES[name])
        description = " ".join(body.pop("description", "").split())
        body.pop("title", None)
        if name == "event":
            _tag_event_values(body, defs)
        doc = {"title": TITLES[name], "description": description, **body}
    out = {"$schema": DRAFT, "$id": f"nutmon/{name}", **doc}
    if defs:
        out["$defs"] = dict(sorted(defs.items()))
    return out


def _tag_event_values(body: dict[str, Any], defs: dict[str, Any]) -> None:
    """The event's `values` as a union tagged by its `name`: for each declared event, its id, its
    severity and the struct of its values (JSON Schema's if/then on the sibling field)."""
    props = body["properties"]
    props["name"] = {**props["name"], "enum": list(EVENTS)}
    props["values"] = {"type": "object", "description": props["values"].get("description", "")}
    defs.pop("EventValues", None)
    cases = []
    for event_name, e in EVENTS.items():
        values, more = _one(e.values)
        values["description"] = " ".join(values.get("description", "").split())
        defs.update(more)
        defs[e.values.__name__] = values
        cases.append(
            {
                "if": {"properties": {"name": {"const": event_name}}, "required": ["name"]},
                "then": {
                    "properties": {
                        "id": {"const": e.id},
                        "severity": {"const": str(e.severity)},
                        "values": {"$ref": f"#/$defs/{e.values.__name__}"},
                    }
                },
            }
        )
    body["allOf"] = cases


def generated_text(name: str) -> str:
    return json.dumps(generated_schema(name), indent=2) + "\n"


KEYS = {  # message type -> (its keys, who writes it)
    "telemetry": ("nutmon/<craft>/telemetry", "simulator (flight computer), per sample"),
    "truth": ("nutmon/<craft>/truth", "simulator, at a lower rate (not on a real spacecraft)"),
    "config": ("nutmon/<craft>/config (and its queryable)", "simulator, at start and on every change"),
    "command": ("nutmon/<craft>/cmd/spring, .../cmd/lockout", "an operator (`nutmon cmd`)"),
    "ack": ("nutmon/<craft>/cmd/<name>/ack", "simulator, one per command"),
    "estimate": ("nutmon/<craft>/monitor/estimate", "monitor, every estimate period of message time"),
    "event": ("nutmon/<craft>/monitor/event", "monitor: conditions raised and cleared, reports"),
    "housekeeping": ("nutmon/<craft>/monitor/housekeeping", "monitor, every 10 s of message time"),
}


def _type_text(prop: dict[str, Any]) -> str:
    """A JSON Schema property's type in a few words."""
    if "$ref" in prop:
        return prop["$ref"].rsplit("/", 1)[-1]
    if "anyOf" in prop:
        return " or ".join(_type_text(p) for p in prop["anyOf"])
    if "enum" in prop:
        return " | ".join(f"`{v}`" for v in prop["enum"])
    kind = prop.get("type", "any")
    if kind == "array":
        items = prop.get("prefixItems") or ([prop["items"]] if "items" in prop else [])
        inner = ", ".join(_type_text(i) for i in items)
        return f"[{inner}]" if "prefixItems" in prop else f"list of {inner or 'any'}"
    bounds = [
        f"{op} {prop[k]:g}"
        for k, op in (("minimum", ">="), ("exclusiveMinimum", ">"), ("maximum", "<="))
        if k in prop and isinstance(prop[k], int | float)
    ]
    return kind + (f" ({', '.join(bounds)})" if bounds else "")


def _fields_table(schema: dict[str, Any]) -> list[str]:
    required = set(schema.get("required", []))
    rows = ["| field | type | description |", "|---|---|---|"]
    for name, prop in schema.get("properties", {}).items():
        text = prop.get("description") or next((v.get("description", "") for v in prop.get("anyOf", [])), "")
        description = " ".join(text.split()).replace("|", "\\|")
        optional = "" if name in required else " (optional)"
        rows.append(f"| `{name}`{optional} | {_type_text(prop)} | {description} |")
    return rows


def _persistence_text(e: Any) -> str:
    return (
        "one-shot" if e.persistence is None else f"{e.persistence.raise_after} / {e.persistence.clear_after}"
    )


def generated_readme() -> str:
    """The contract's reference, from the structs and the event declarations."""
    out = [
        "# The message contract",
        "",
        "Generated by `python -m nutmon.schemas.generate` from the structs in `types.py`, `documents.py`,",
        "`messages.py` and `events.py`; do not edit (a test fails when it differs). Every message is one",
        "compact UTF-8 JSON object; its JSON Schema (draft 2020-12, the MCAP channel schema) is beside this",
        "file. `t` is message time (s since the run's start), `seq` counts messages on a key. A payload that",
        "does not decode into its struct is not a message: the monitor reports it as `BAD_MESSAGE`.",
        "",
        "## Keys",
        "",
        "| message | key | written by | schema |",
        "|---|---|---|---|",
    ]
    for name, (key, who) in KEYS.items():
        out.append(f"| {name} | {key} | {who} | [`{name}.schema.json`]({name}.schema.json) |")
    for name in MESSAGE_TYPES:
        schema = generated_schema(name)
        out += ["", f"## {name}", "", schema["description"] or schema["title"], ""]
        if name == "command":
            for variant in schema["oneOf"]:
                out += [f"`{variant['title']}`:", "", *_fields_table(variant), ""]
            continue
        out += _fields_table(schema)
        for def_name, body in schema.get("$defs", {}).items():
            # the event's values are in the events' table, the config's documents in their own section
            if body.get("type") == "object" and name not in ("event", "config"):
                text = " ".join(body.get("description", "").split())
                out += ["", f"`{def_name}`: {text}", "", *_fields_table(body)]
    out += [
        "",
        "## Events",
        "",
        "Declared once each in `events.py` (id, name, severity, meaning, values, text, persistence);",
        "`values` is the struct the event's name says. Persistence: consecutive evaluations to raise / to",
        "clear (one per estimate; the monitor lengthens NUTATION_GROWING's and WOBBLE_DIVERGING's to a",
        "nutation period).",
        "",
        "| id | name | severity | raise / clear | meaning | values |",
        "|---|---|---|---|---|---|",
    ]
    for e in EVENTS.values():
        fields = ", ".join(f"`{f}`" for f in e.values.__struct_fields__)
        out.append(
            f"| 0x{e.id:03x} | {e.name} | {e.severity} | {_persistence_text(e)} | {e.meaning} | {fields} |"
        )
    out += ["", "## The documents", ""]
    for doc in (SpacecraftDocument, ScenarioDocument):
        (schema,), defs = msgspec.json.schema_components([doc], ref_template="#/$defs/{name}")
        body = defs[schema["$ref"].rsplit("/", 1)[-1]]
        out += [
            f"### {doc.__name__}",
            "",
            " ".join(body.get("description", "").split()),
            "",
            *_fields_table(body),
        ]
        for def_name in sorted(defs):
            inner = defs[def_name]
            if def_name != doc.__name__ and inner.get("type") == "object":
                text = " ".join(inner.get("description", "").split())
                out += ["", f"`{def_name}`: {text}", "", *_fields_table(inner)]
        out.append("")
    return "\n".join(out).rstrip() + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--check", action="store_true", help="compare instead of writing")
    args = parser.parse_args(argv)
    stale = []
    files = [(HERE / f"{name}.schema.json", generated_text(name)) for name in MESSAGE_TYPES]
    files.append((HERE / "README.md", generated_readme()))
    for path, text in files:
        if args.check:
            if not path.exists() or path.read_text(encoding="utf-8") != text:
                stale.append(path.name)
        else:
            path.write_text(text, encoding="utf-8")
    if stale:
        print(f"out of date (run python -m nutmon.schemas.generate): {', '.join(stale)}", file=sys.stderr)
    return 1 if stale else 0


if __name__ == "__main__":
    sys.exit(main())
