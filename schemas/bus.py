"""The bus plumbing every nutmon node shares, simulator and service alike (thin adapter; no message logic).

It lives beside the contract (`nutmon.schemas`) because both sides of the bus import it and neither owns
it: the session configuration and its command-line options, the signal-aware node runner, the node
liveliness tokens that order start-up, and free loopback ports.

Default, with no endpoints given: loopback only, multicast scouting off, and the first node to start
listens on the hub port (tcp/127.0.0.1:7447) while later nodes connect to it; peers then find each
other through the hub (gossip). --listen/--connect endpoints or a zenoh config file replace that.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import socket
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, Protocol

import zenoh

from nutmon.schemas.codec import ROOT

__all__ = [
    "HUB",
    "HUB_PORT",
    "add_bus_arguments",
    "config_from_args",
    "free_port",
    "node_alive_key",
    "on_stop_signals",
    "port_free",
    "run_node_until_signal",
    "session_config",
    "wait_for_node",
]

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


def port_free(port: int) -> bool:
    """Whether TCP `port` on 127.0.0.1 can be bound now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
        return True


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def node_alive_key(role: str, instance: str | int | None = None) -> str:
    """The liveliness token of a running node: nutmon/.nodes/<role>/<pid>; '.' keeps it apart from the
    spacecraft ids (letters, digits, '-', '_'). `instance` None gives the key expression of any."""
    return f"{ROOT}/.nodes/{role}/{os.getpid() if instance is None else instance}"


def wait_for_node(
    session: zenoh.Session, role: str, timeout: float, alive: Callable[[], bool] = lambda: True
) -> bool:
    """Wait until some node of `role` has declared its liveliness token (True), the time runs out or
    `alive()` says the process that should declare it has gone (False)."""
    key = f"{ROOT}/.nodes/{role}/*"
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and alive():
        for reply in session.liveliness().get(key, timeout=0.25):
            if reply.ok is not None:
                return True
        time.sleep(0.05)
    return False


@contextlib.contextmanager
def on_stop_signals(callback: Callable[[], None]) -> Iterator[None]:
    """Call `callback` on SIGINT or SIGTERM inside the block (main thread only); restore the handlers
    after it, so that a second signal during a shutdown does not interrupt it."""
    previous = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, lambda *_: callback())
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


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
        if port_free(HUB_PORT):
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
    shutdown is ignored instead of interrupting it. Each node declares its own `node_alive_key` token
    once its subscribers exist, so that others can wait for it to be ready."""
    stop = threading.Event()
    nodes: list[_Node] = []

    def on_signal() -> None:
        stop.set()
        if nodes:
            nodes[0].stop()

    with on_stop_signals(on_signal), zenoh.open(session_config) as session:
        node = make_node(session)
        nodes.append(node)
        if stop.is_set():
            node.stop()
        return node.run()
