"""`nutmon record -o RUN.mcap [KEYEXPR ...]`: record the bus to MCAP."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from nutmon.schemas.bus import add_bus_arguments, config_from_args


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "record",
        help="record nutmon traffic to an MCAP file (Foxglove-compatible)",
        description="Subscribe to nutmon/** (or the given key expressions) and write every message "
        "to MCAP: one channel per key, the JSON Schema as channel schema, zstd chunks flushed "
        "every 0.5 s. SIGINT/SIGTERM finish the file; after a SIGKILL use `nutmon recording repair`.",
    )
    p.add_argument("-o", "--output", type=Path, required=True, help="the .mcap file to write")
    p.add_argument("keys", nargs="*", metavar="KEYEXPR", help="key expressions (default nutmon/**)")
    add_bus_arguments(p)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from nutmon.service.nodes.recorder_node import run_recorder

    writer = run_recorder(
        config_from_args(args),
        args.output,
        args.keys or ["nutmon/**"],
        lambda m: print(m, file=sys.stderr, flush=True),
    )
    total = sum(writer.counts.values())
    print(
        f"nutmon record: {args.output}: {total} messages on {len(writer.counts)} keys, "
        f"{sum(writer.invalid.values())} invalid payloads kept apart (channels invalid/<key>)",
        file=sys.stderr,
    )
    return 0
