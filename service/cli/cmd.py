"""`nutmon cmd CRAFT spring low|high` and `nutmon cmd CRAFT lockout on|off`: send one command to a
spacecraft, wait for its ack, print it; the exit status is the outcome.

Exit status: 0 accepted, 1 rejected (the ack's reason is printed), 3 no ack within --timeout (nothing
reachable, or no spacecraft of that id listening), 2 a usage or bus error.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import uuid

from nutmon.schemas import codec
from nutmon.schemas.bus import add_bus_arguments, config_from_args, open_session, wait_for_peers
from nutmon.schemas.errors import UsageError
from nutmon.schemas.messages import Ack, LockoutCommand, SpringCommand
from nutmon.schemas.types import Spring

__all__ = ["PARSERS", "ack_text", "add_parser", "command_message", "run"]

ACCEPTED, REJECTED, NO_ACK = 0, 1, 3
_LOCKOUT = {"on": True, "off": False}


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "cmd",
        help="send a command to a spacecraft and wait for its ack",
        description="Send `spring low|high` or `lockout on|off` to spacecraft CRAFT on the bus, wait for "
        "the ack on nutmon/CRAFT/cmd/<name>/ack and print it. Exit status: 0 accepted, 1 rejected, "
        "3 no ack within --timeout, 2 usage or bus error.",
        epilog="examples: nutmon cmd galileo-like spring high | nutmon cmd galileo-like lockout on "
        "--connect tcp/127.0.0.1:7447",
    )
    p.add_argument("craft", help="spacecraft id (as in its telemetry keys)")
    p.add_argument("command", choices=("spring", "lockout"), help="which command: spring | lockout")
    p.add_argument("value", help="spring: low | high; lockout: on | off")
    p.add_argument("--timeout", type=float, default=10.0, help="wall s to wait for the ack (default 10)")
    p.add_argument("--id", dest="command_id", help="command id (default: a fresh random one)")
    p.add_argument("--json", action="store_true", help="print the ack as its JSON message")
    add_bus_arguments(p)
    p.set_defaults(run=run)


def command_message(name: str, value: str, command_id: str) -> SpringCommand | LockoutCommand:
    """The command struct for `name value`; UsageError if the value does not fit the command."""
    if name == "spring":
        if value not in {s.value for s in Spring}:
            raise UsageError([f"spring takes low or high, not {value!r}"], "nutmon cmd")
        return SpringCommand(id=command_id, setting=Spring(value))
    if value not in _LOCKOUT:
        raise UsageError([f"lockout takes on or off, not {value!r}"], "nutmon cmd")
    return LockoutCommand(id=command_id, locked=_LOCKOUT[value])


def ack_text(ack: Ack) -> str:
    verdict = "accepted" if ack.accepted else "REJECTED"
    reason = f": {ack.reason}" if ack.reason else ""
    return f"{ack.craft} cmd/{ack.command} {ack.id}: {verdict} at t = {ack.t:.2f} s (ack {ack.seq}){reason}"


def run(args: argparse.Namespace) -> int:
    import zenoh

    codec.CraftPattern(args.craft)  # a usage error for an id that cannot be a key segment
    if "*" in args.craft:
        raise UsageError(["a command goes to one spacecraft: no wildcards in CRAFT"], "nutmon cmd")
    if not args.timeout > 0:
        raise UsageError(["--timeout must be > 0"], "nutmon cmd")
    command_id = args.command_id or f"cli-{uuid.uuid4().hex[:12]}"
    message = command_message(args.command, args.value, command_id)
    deadline = time.monotonic() + args.timeout
    with open_session(config_from_args(args)) as session:
        acks = session.declare_subscriber(
            codec.ack_key(args.craft, args.command), zenoh.handlers.FifoChannel(256)
        )
        if not wait_for_peers(session, args.timeout):
            print(f"nutmon cmd: no ack: nothing reachable on the bus in {args.timeout:g} s", file=sys.stderr)
            return NO_ACK
        session.put(codec.command_key(args.craft, args.command), codec.encode(message))
        while (left := deadline - time.monotonic()) > 0:
            sample = acks.try_recv()
            if sample is None:
                time.sleep(min(0.01, left))
                continue
            try:
                ack = codec.decode_as(sample.payload.to_bytes(), Ack)
            except codec.MessageError:
                continue  # not ours to judge; the monitor reports malformed traffic
            if ack.id != command_id:
                continue  # another client's command
            print(json.dumps(codec.to_builtins(ack)) if args.json else ack_text(ack))
            return ACCEPTED if ack.accepted else REJECTED
    print(
        f"nutmon cmd: no ack from {args.craft} within {args.timeout:g} s (is its simulator or flight "
        "computer on this bus?)",
        file=sys.stderr,
    )
    return NO_ACK


PARSERS = {"cmd": add_parser}  # verb -> its parser's maker
