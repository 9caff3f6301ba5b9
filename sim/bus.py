"""Zenoh session configuration shared by every nutmon node (thin adapter; no message logic).

Default, with no endpoints given: loopback only, multicast scouting off, and the first node to start
listens on the hub port (tcp/127.0.0.1:7447) while later nodes connect to it; peers then find each
other through the hub (gossip). --listen/--connect endpoints or a zenoh config file replace that.
"""

from __future__ import annotations

import argparse
import json
import socket
from pathlib import Path

import zenoh

HUB_PORT = 7447
HUB = f"tcp/127.0.0.1:{HUB_PORT}"


def add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("Zenoh bus")
    group.add_argument("--zenoh-config", type=Path, metavar="FILE", help="a zenoh JSON5 configuration file")
    group.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)",
    )
    group.add_argument(
        "--listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="endpoint to listen on, e.g. tcp/127.0.0.1:7448 (repeatable)",
    )


def _port_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
        return True


def session_config(
    zenoh_config: Path | None = None, connect: list[str] | None = None, listen: list[str] | None = None
) -> zenoh.Config:
    """A zenoh.Config from a file, explicit endpoints, or the loopback hub default."""
    if zenoh_config is not None:
        cfg = zenoh.Config.from_file(str(zenoh_config))
    else:
        cfg = zenoh.Config()
        cfg.insert_json5("mode", '"peer"')
        cfg.insert_json5("scouting/multicast/enabled", "false")
    connect, listen = list(connect or []), list(listen or [])
    if zenoh_config is None and not connect and not listen:
        if _port_free(HUB_PORT):
            listen = [HUB]
        else:
            connect = [HUB]
    if connect or zenoh_config is None:
        cfg.insert_json5("connect/endpoints", json.dumps(connect))
    if listen or zenoh_config is None:
        cfg.insert_json5("listen/endpoints", json.dumps(listen or ["tcp/127.0.0.1:0"]))
    return cfg


def config_from_args(args: argparse.Namespace) -> zenoh.Config:
    return session_config(args.zenoh_config, args.connect, args.listen)
