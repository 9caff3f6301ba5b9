"""Generate the JSON Schema files of the contract from the structs in `messages.py`.

    python -m nutmon.schemas.generate          # rewrite schemas/*.schema.json
    python -m nutmon.schemas.generate --check  # exit 1 if a committed file differs from the structs

The files are committed (they are the MCAP channel schemas, so a recording describes itself without
this project); `tests/test_schemas.py` fails when one is out of date.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import msgspec

from nutmon.schemas.messages import COMMANDS, MESSAGE_TYPES

__all__ = ["generated_schema", "generated_text"]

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
        doc = {"title": TITLES[name], "description": description, **body}
    out = {"$schema": DRAFT, "$id": f"nutmon/{name}", **doc}
    if defs:
        out["$defs"] = dict(sorted(defs.items()))
    return out


def generated_text(name: str) -> str:
    return json.dumps(generated_schema(name), indent=2) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--check", action="store_true", help="compare instead of writing")
    args = parser.parse_args(argv)
    stale = []
    for name in MESSAGE_TYPES:
        path = HERE / f"{name}.schema.json"
        text = generated_text(name)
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
