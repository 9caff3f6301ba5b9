"""`nutmon replay RUN.mcap`: republish a recording on its original keys with its original timing."""

from __future__ import annotations

import argparse
import sys
import threading
import time
from pathlib import Path

from nutmon.schemas.bus import add_bus_arguments, config_from_args, on_stop_signals, open_session
from nutmon.schemas.errors import InputFileError
from nutmon.service.cli.progress import Progress
from nutmon.service.recording.mcap import ReadReport, RecordingError, read_messages


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "replay",
        help="republish a recording on its original keys and timing",
        description="Replays telemetry, truth, configuration (also answering configuration "
        "queries) with the recorded relative timing scaled by --speed.",
    )
    p.add_argument("file", type=Path)
    pace = p.add_mutually_exclusive_group()
    pace.add_argument("--speed", type=float, default=1.0, help="recorded seconds per wall second (default 1)")
    pace.add_argument("--as-fast-as-possible", action="store_true")
    p.add_argument("--loop", action="store_true", help="start again at the end (until Ctrl-C)")
    p.add_argument("--only", default="", help="replay only keys containing this text (e.g. /telemetry)")
    add_bus_arguments(p)
    p.set_defaults(run=run)


def replay(
    session, path: Path, speed: float | None, stop: threading.Event, only: str = "", progress: bool = True
) -> tuple[int, ReadReport]:
    """Publish one pass of a recording; returns (messages published, read report)."""
    import zenoh

    from nutmon.schemas import codec

    # what was on the bus, the payloads the recorder kept apart as invalid included
    total = sum(1 for m in read_messages(path, include_invalid=True) if not only or only in m.key)
    report = ReadReport()
    pubs: dict[str, zenoh.Publisher] = {}
    latest_config: dict[str, bytes] = {}
    queryables = {}
    t_first = None
    meter = Progress(f"replay {path.name}", total) if progress else None
    wall0 = time.monotonic()
    sent = 0
    for m in read_messages(path, report, include_invalid=True):
        if stop.is_set():
            break
        if only and only not in m.key:
            continue
        if t_first is None:
            t_first = m.log_time
        if speed is not None:
            due = wall0 + (m.log_time - t_first) * 1e-9 / speed
            while (wait := due - time.monotonic()) > 0 and not stop.is_set():
                stop.wait(min(wait, 0.05))
        if m.schema == "config" and not m.invalid:
            craft = m.key.split("/")[1]
            latest_config[craft] = m.data
            if craft not in queryables:
                queryables[craft] = session.declare_queryable(m.key, zenoh.handlers.FifoChannel(16))
        for craft, q in queryables.items():
            while (query := q.try_recv()) is not None:
                query.reply(codec.config_key(craft), latest_config[craft])
        pub = pubs.get(m.key)
        if pub is None:
            pub = pubs[m.key] = session.declare_publisher(
                m.key, congestion_control=zenoh.CongestionControl.BLOCK
            )
        pub.put(m.data)
        sent += 1
        if meter is not None:
            meter.update(sent)
    for q in queryables.values():
        q.undeclare()
    if meter is not None:
        meter.close()
    return sent, report


def run(args: argparse.Namespace) -> int:

    try:
        next(iter(read_messages(args.file)), None)
    except RecordingError as exc:
        raise InputFileError([str(exc)], str(args.file)) from None
    if not (args.as_fast_as_possible or args.speed > 0):
        raise InputFileError([f"--speed: must be positive, got {args.speed}"], str(args.file))
    stop = threading.Event()
    with on_stop_signals(stop.set), open_session(config_from_args(args)) as session:
        time.sleep(0.5)  # let subscribers connect
        while True:
            sent, report = replay(
                session, args.file, None if args.as_fast_as_possible else args.speed, stop, args.only
            )
            if report.truncated:
                print(
                    f"nutmon replay: {args.file} is truncated ({report.error}); replayed the {sent} "
                    "valid messages before the cut",
                    file=sys.stderr,
                )
            if not args.loop or stop.is_set():
                break
        time.sleep(0.3)  # let the last messages leave
    return 0
