"""`nutmon router`: a Zenoh router (zenoh-python in router mode, the same protocol as `zenohd`).

A site's hub: nodes in peer or client mode connect to it, and two routers connected to each other join
two sites (a spacecraft side and a ground side). For production sites `zenohd` does the same job
(same configuration file format); this one needs nothing but the nutmon install.
"""

from __future__ import annotations

import argparse
import sys
import threading

from nutmon.schemas.bus import (
    HUB,
    add_bus_arguments,
    node_alive_key,
    on_stop_signals,
    open_session,
    read_credentials,
    session_config,
)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "router",
        help="run a Zenoh router (a site's hub; the same protocol as zenohd)",
        description="A Zenoh router on loopback (default tcp/127.0.0.1:7447, the nodes' default hub) or "
        "on the endpoints given. --connect joins another router (another site). A --zenoh-config file "
        "gives everything else (authentication, access control, TLS); listening beyond loopback is "
        "said on stderr. SIGINT/SIGTERM stop it.",
        epilog="examples: nutmon router | nutmon router --listen tcp/127.0.0.1:7500 --connect "
        "tcp/127.0.0.1:7447 | nutmon router --zenoh-config site.json5",
    )
    add_bus_arguments(p)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    listen = args.listen or ([] if args.zenoh_config else [HUB])
    cfg = session_config(
        args.zenoh_config,
        args.connect,
        listen,
        warn=lambda m: print(f"nutmon router: {m}", file=sys.stderr),
        credentials=read_credentials(args.credentials),  # its own, to the routers it connects to
    )
    cfg.insert_json5("mode", '"router"')
    stop = threading.Event()
    # the handlers first: opening takes 0.5 s with an unreachable --connect, and a stop then is honoured
    # (a port in use, an address not here: exit 2 with the reason)
    with on_stop_signals(stop.set), open_session(cfg) as session:
        token = session.liveliness().declare_token(node_alive_key("router"))
        endpoints = cfg.get_json("listen/endpoints")
        print(f"nutmon router: {session.info.zid()} listening on {endpoints}", file=sys.stderr, flush=True)
        while not stop.wait(0.5):
            pass
        token.undeclare()
    print("nutmon router: stopped", file=sys.stderr)
    return 0
