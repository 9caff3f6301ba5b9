"""What an operator looks at: `nutmon view` (the Rerun view, live or of a recording) and `nutmon report`
(a recording's post-pass report, one HTML file)."""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import threading
import time
from pathlib import Path

from nutmon.schemas.bus import (
    DeclaredKeys,
    add_bus_arguments,
    config_from_args,
    node_alive_key,
    on_stop_signals,
    open_session,
)
from nutmon.schemas.errors import InputFileError, RecordingError
from nutmon.service.cli.progress import Progress
from nutmon.service.nodes.processes import has_display, rerun_cli, start_child, stop_child

__all__ = [
    "FILE_BATCH_S",
    "GRPC_PORT",
    "LIVE_BATCH_S",
    "PARSERS",
    "SERVER_MEMORY_LIMIT",
    "VIEWER_MEMORY_LIMIT",
    "WEB_PORT",
    "add_report_parser",
    "add_view_parser",
    "run_report",
    "run_view",
    "web_viewer_url",
]

# --- nutmon view -------------------------------------------------------------------------------------------

WEB_PORT, GRPC_PORT = 9090, 9876  # Rerun's own defaults for its web page and its gRPC server


# Rerun drops the oldest data beyond these, so a long live run levels off instead of growing (the browser's
# web viewer has its own fixed budget, wasm32).
VIEWER_MEMORY_LIMIT = "2GB"
SERVER_MEMORY_LIMIT = "1GB"
LIVE_BATCH_S = 2.0  # s of message time between sends to a viewer (and at least 1 s of wall time)
FILE_BATCH_S = 10.0  # the same for a live .rrd file (-o)
_VIEWER_POLL_S = 0.1  # wall s between looks at a stop while a recording's viewer runs


def add_view_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "view",
        help="Rerun view of the bus (live) or of a recording: viewer, .rrd or web",
        description="Time series of rates, hinge angle, nutation (with the envelopes of the exact "
        "and Eq. 30 time constants), tau against its prediction, wobble, margin, events, and a 3D "
        "view of the spacecraft, boom, H and the nutation cone, laid out by a blueprint.",
    )
    p.add_argument("recording", nargs="?", type=Path, help="an MCAP recording (default: live from the bus)")
    p.add_argument("-o", "--output", type=Path, help="write an .rrd file instead of opening a viewer")
    p.add_argument(
        "--web", action="store_true", help="serve the web viewer (the printed address opens it on the data)"
    )
    p.add_argument("--bind", default="127.0.0.1", help="address for --web (default 127.0.0.1)")
    p.add_argument(
        "--web-port", type=int, default=WEB_PORT, help=f"--web: the page's port (default {WEB_PORT})"
    )
    p.add_argument(
        "--grpc-port", type=int, default=GRPC_PORT, help=f"--web: the data's gRPC port (default {GRPC_PORT})"
    )
    p.add_argument("--rate", type=float, default=10.0, help="live: rows per entity per message-time second")
    p.add_argument(
        "--memory-limit",
        default=VIEWER_MEMORY_LIMIT,
        help=f"native viewer: drop the oldest data beyond this (default {VIEWER_MEMORY_LIMIT}; or 25%%)",
    )
    p.add_argument(
        "--server-memory-limit",
        default=SERVER_MEMORY_LIMIT,
        help=f"--web: the server's buffer for late-joining viewers (default {SERVER_MEMORY_LIMIT})",
    )
    p.add_argument("--duration", type=float, help="live: stop after this many wall seconds")
    add_bus_arguments(p)
    p.set_defaults(run=run_view)


def web_viewer_url(bind: str, web_port: int, grpc_port: int) -> str:
    """The address that opens Rerun's web viewer on the data: the page on WEB_PORT told (its `url`
    parameter) to read the gRPC proxy on GRPC_PORT. The bare page is Rerun's empty welcome screen.
    A wildcard bind is printed as loopback (the browser needs an address, not a wildcard)."""
    from urllib.parse import quote

    host = "127.0.0.1" if bind in ("0.0.0.0", "::", "") else bind
    host = f"[{host}]" if ":" in host else host
    source = quote(f"rerun+http://{host}:{grpc_port}/proxy", safe="")
    return f"http://{host}:{web_port}/?url={source}"


def _serve_web(args: argparse.Namespace) -> list[str]:
    """The `rerun --serve-web` command line: web viewer on BIND:WEB_PORT, gRPC on GRPC_PORT."""
    return [
        rerun_cli(),
        "--serve-web",
        "--bind",
        args.bind,
        "--web-viewer-port",
        str(args.web_port),
        "--port",
        str(args.grpc_port),
    ]


def _check_web_ports(args: argparse.Namespace) -> None:
    """--web needs its two ports free on BIND: a clear refusal (exit 2) before anything is converted or
    started, not the server's exit status later."""
    import socket

    taken = []
    for option, port in (("--web-port", args.web_port), ("--grpc-port", args.grpc_port)):
        family = socket.AF_INET6 if ":" in args.bind else socket.AF_INET
        with socket.socket(family, socket.SOCK_STREAM) as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                s.bind((args.bind, port))
            except OSError as exc:
                taken.append(
                    f"{option} {port}: cannot listen on {args.bind}:{port} ({exc.strerror}); choose another"
                )
    if taken:
        raise InputFileError(taken, "nutmon view --web")


def run_view(args: argparse.Namespace) -> int:
    if args.web and args.output is None:
        _check_web_ports(args)
    if args.recording is not None:
        return _from_recording(args)
    return _live(args)


class _StoppedError(Exception):
    """SIGINT or SIGTERM during a recording's conversion: it is given up at its next progress report."""


def _from_recording(args: argparse.Namespace) -> int:
    from nutmon.service.recording.mcap import damage_status
    from nutmon.service.view.rerun_view import convert_recording

    out = args.output
    if out is None and not (args.web or has_display()):
        raise InputFileError(["no display: give -o RUN.rrd or --web"], "nutmon view")
    temp = None
    viewer = None
    # SIGTERM ends the command like Ctrl-C does: the viewer is stopped and the temporary .rrd removed.
    # The signals set a flag, looked at where stopping is safe (each progress report, the wait for the
    # viewer): an exception raised by a handler at any bytecode could escape the try (exit -2, the file
    # left behind).
    stop = threading.Event()
    with on_stop_signals(stop.set):
        try:
            if out is None:
                temp = tempfile.TemporaryDirectory(prefix="nutmon-view-")
                out = Path(temp.name) / f"{args.recording.stem}.rrd"
            try:
                with Progress(f"nutmon view: converting {args.recording.name}", 1) as progress:

                    def tell(done: float, total: float) -> None:
                        if stop.is_set():
                            raise _StoppedError
                        progress.total = max(total, 1.0)
                        progress.update(done)

                    stats = convert_recording(args.recording, out, tell)
            except RecordingError as exc:
                raise InputFileError([str(exc)], str(args.recording)) from None
            print(
                f"nutmon view: {args.recording} -> {out} in {stats['seconds']:.2f} s "
                f"({stats['scalar_rows']} scalar rows, {stats['events']} events, {stats['truth']} 3D frames"
                f"{', monitor run offline' if stats['monitor_offline'] else ''})",
                file=sys.stderr,
            )
            # the work is of every readable part; a damaged or cut file is said (and exits 2 at the end)
            damaged = damage_status("nutmon view", args.recording, stats["read_report"])
            if args.output is not None or stop.is_set():
                return damaged
            if args.web:
                print(
                    f"nutmon view: web viewer at {web_viewer_url(args.bind, args.web_port, args.grpc_port)} "
                    "(Ctrl-C to stop)",
                    file=sys.stderr,
                )
                cmd = [*_serve_web(args), str(out)]
            else:
                cmd = [rerun_cli(), "--memory-limit", args.memory_limit, str(out)]
            viewer = start_child(cmd)
            while viewer.poll() is None:
                if stop.wait(_VIEWER_POLL_S):
                    return damaged
            return viewer.returncode or damaged
        except _StoppedError:
            return 0
        finally:
            if viewer is not None:
                stop_child(viewer)
            if temp is not None:
                temp.cleanup()


def _live(args: argparse.Namespace) -> int:
    import rerun as rr
    import zenoh

    from nutmon.schemas import codec
    from nutmon.service.view.rerun_view import SHOWN, LiveLogger, blueprint

    rec = rr.RecordingStream("nutmon", recording_id=f"live-{int(time.time())}")
    stop = threading.Event()
    # the stop signals set a flag from the start, as for a recording (an exception raised anywhere could
    # escape; a SIGTERM before the handlers killed the command and left nothing flushed)
    with on_stop_signals(stop.set):
        server = None
        if args.output is not None:
            rec.save(str(args.output), default_blueprint=blueprint())
        elif args.web:
            # the server drops the oldest data rather than grow without bound
            server = start_child([*_serve_web(args), "--server-memory-limit", args.server_memory_limit])
            if stop.wait(2.0):  # the server's start; stopped before anything was shown
                stop_child(server)
                return 0
            rec.connect_grpc(f"rerun+http://127.0.0.1:{args.grpc_port}/proxy", default_blueprint=blueprint())
            url = web_viewer_url(args.bind, args.web_port, args.grpc_port)
            print(f"nutmon view: web viewer at {url}", file=sys.stderr)
        elif has_display():
            rec.spawn(default_blueprint=blueprint(), memory_limit=args.memory_limit)
        else:
            raise InputFileError(["no display: give -o LIVE.rrd or --web"], "nutmon view")
        # a file has no one watching: larger chunks, as an .rrd file's index keeps a fixed cost per chunk
        logger = LiveLogger(rec, rate_hz=args.rate, batch_s=FILE_BATCH_S if args.output else LIVE_BATCH_S)
        t_end = None if args.duration is None else time.monotonic() + args.duration
        try:
            with open_session(config_from_args(args)) as session:
                # A ring, not a FIFO: a viewer that falls behind drops the oldest samples instead of
                # slowing the bus (publishers BLOCK) or pinning receive buffers; the recorder keeps all.
                sub = session.declare_subscriber("nutmon/**", zenoh.handlers.RingChannel(4096))
                # ready once subscribed: `nutmon up --view` starts the simulator only then, so the view
                # has the run from its first sample and the monitor's first events
                token = session.liveliness().declare_token(node_alive_key("view"))
                keys = DeclaredKeys(session)  # a fleet's recurring keys, routed in constant time
                while not stop.is_set() and (t_end is None or time.monotonic() < t_end):
                    busy = False
                    while (s := sub.try_recv()) is not None:
                        busy = True
                        key = str(s.key_expr)
                        keys.seen(key)
                        if codec.schema_for_key(key) in SHOWN:
                            try:
                                logger.add(key, codec.decode_for_key(key, s.payload.to_bytes()))
                            except codec.MessageError:
                                continue  # the viewer shows what it can; the monitor reports bad input
                    if not busy:
                        logger.idle()
                        stop.wait(0.01)
                keys.close()
                token.undeclare()
                sub.undeclare()
        finally:
            try:
                logger.flush()
                rec.flush()
                rec.disconnect()
            except RuntimeError as exc:  # the viewer went away first: what was sent is kept
                print(f"nutmon view: viewer connection lost: {exc}", file=sys.stderr)
            if server is not None:
                stop_child(server)
    print(f"nutmon view: {logger.rows} rows logged", file=sys.stderr)
    return 0


# --- nutmon report -----------------------------------------------------------------------------------------


def add_report_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "report",
        help="a post-pass report of a recording (one self-contained HTML file)",
        description="Per spacecraft: the nutation decay with the fitted envelope, tau's convergence with its "
        "95 % interval against the predictions, the wobble, the events on a timeline and the summary "
        "numbers (also printed). A recording without monitor outputs gets them from the monitor run "
        "offline.",
        epilog="example: nutmon report run-galileo_low_spin.mcap -o report.html",
    )
    p.add_argument("recording", type=Path, help="the MCAP recording to report on")
    p.add_argument("--json", action="store_true", help="print the summary numbers as JSON (SI units)")
    p.add_argument("-o", "--output", type=Path, help="the HTML file (default: RUN-report.html here)")
    p.set_defaults(run=run_report)


def run_report(args: argparse.Namespace) -> int:
    from nutmon.service.recording.mcap import ReadReport, damage_status
    from nutmon.service.view.report import report_recording

    out = args.output or Path(f"{args.recording.stem}-report.html")
    try:
        report = ReadReport()
        text, runs, offline = report_recording(args.recording, report)
    except RecordingError as exc:
        raise InputFileError([str(exc)], str(args.recording)) from None
    out.write_text(text, encoding="utf-8")
    if offline:
        print("nutmon report: the recording has no monitor outputs: the monitor ran offline", file=sys.stderr)
    if args.json:
        doc = {
            "recording": str(args.recording),
            "report": str(out),
            "monitor_offline": offline,
            "complete": report.complete,
            "lost": report.describe() or None,
            "spacecraft": {craft: craft_run.summary_document() for craft, craft_run in runs.items()},
        }
        print(json.dumps(doc, indent=2))
    else:
        for craft, craft_run in runs.items():
            print(craft)
            for name, value in craft_run.summary():
                print(f"  {name:34s} {value}")
    print(f"nutmon report: {out} ({len(text) / 1e3:.0f} kB)", file=sys.stderr)
    return damage_status("nutmon report", args.recording, report)


PARSERS = {"view": add_view_parser, "report": add_report_parser}  # verb -> its parser's maker
