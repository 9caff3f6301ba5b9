"""Zenoh session configuration shared by every nutmon node (thin adapter; no message logic).

Default, with no endpoints given: loopback only, multicast scouting off, and the first node to start
listens on the hub port (tcp/127.0.0.1:7447) while later nodes connect to it; peers then find each
other through the hub (gossip). --listen/--connect endpoints or a zenoh config file replace that.
"""

from __future__ import annotations

import argparse
import json
import signal
import socket
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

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


class _Node(Protocol):
    def run(self) -> Any: ...

    def stop(self) -> None: ...


def run_node_until_signal(session_config: zenoh.Config, make_node: Callable[[zenoh.Session], _Node]) -> Any:
    """Open a session, build a node on it, run it until it returns or SIGINT/SIGTERM stops it, close the
    session. The handlers stay installed until the session is closed, so a second signal during the
    shutdown is ignored instead of interrupting it."""
    stop = threading.Event()
    nodes: list[_Node] = []

    def on_signal(*_: object) -> None:
        stop.set()
        if nodes:
            nodes[0].stop()

    previous = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, on_signal)
    try:
        with zenoh.open(session_config) as session:
            node = make_node(session)
            nodes.append(node)
            if stop.is_set():
                node.stop()
            return node.run()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
