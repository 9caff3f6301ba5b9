"""`nutmon monitor`: the real-time nutation monitor on Zenoh."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

from nutmon.schemas.bus import add_bus_arguments, config_from_args
from nutmon.schemas.errors import InputFileError, RecordingError, UsageError
from nutmon.sim.files.spacecraft_file import load_spacecraft

__all__ = ["PARSERS", "add_parser", "run"]


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "monitor",
        help="real-time monitor: nutation, tau, wobble estimates vs predictions, events",
        description="Subscribes to nutmon/<craft>/telemetry and .../config, estimates nutation angle, "
        "frequency, decay time constant and wobble, compares them with the paper's and the exact "
        "predictions, and publishes nutmon/<craft>/monitor/{estimate,event,housekeeping}.",
    )
    p.add_argument(
        "--spacecraft",
        default="all",
        metavar="ID|PATTERN|all",
        help="serve one spacecraft id, the ids a pattern matches ('fleet-a-*': a shard of a fleet, "
        "routed by Zenoh), or all (default)",
    )
    p.add_argument(
        "--spacecraft-file",
        metavar="TOML",
        help="take the description from this file (or preset) instead of the bus; needs --spacecraft ID",
    )
    p.add_argument(
        "--estimate-period", type=float, default=1.0, metavar="S", help="s of message time (default 1)"
    )
    p.add_argument(
        "--stale-after", type=float, default=5.0, metavar="S", help="wall s without telemetry (default 5)"
    )
    p.add_argument(
        "--margin-warning", type=float, default=0.1, help="Eq. 39 margin warning threshold (default 0.1)"
    )
    p.add_argument(
        "--output-cache",
        type=float,
        metavar="S",
        help="message s of outputs each output key keeps for a paused recorder or viewer to recover "
        "(default 32; a fleet's memory is mostly these caches: see service/nodes/README.md)",
    )
    p.add_argument("--quiet", action="store_true", help="do not print events")
    p.add_argument(
        "--input",
        type=Path,
        metavar="RUN.mcap",
        help="offline: run the monitor over a recording and print its outputs as JSON lines "
        '({"key": ..., "message": ...}) on stdout; the same estimates as live. With --mapping: a '
        "telemetry table (CSV, Parquet, .npz) instead, as `nutmon import` reads it",
    )
    p.add_argument(
        "--mapping",
        type=Path,
        metavar="MAP.toml",
        help="with --input DATA: the table's mapping (service/ingest/README.md); the spacecraft from "
        "--spacecraft SC.toml|PRESET (or --spacecraft-file)",
    )
    p.add_argument(
        "-o",
        "--output",
        type=Path,
        metavar="OUT.mcap",
        help="with --input: write the recording with the monitor's outputs in it (at the log times of the "
        "messages that gave them: Foxglove's monitor panels fill) instead of printing them",
    )
    add_bus_arguments(p)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from nutmon.schemas.codec import CraftPattern, MessageError
    from nutmon.service.monitor import MonitorSettings

    try:
        only = None if args.spacecraft == "all" or args.mapping is not None else CraftPattern(args.spacecraft)
    except MessageError as exc:
        raise UsageError([f"--spacecraft: {exc}"], "nutmon monitor") from None
    static = []
    if args.spacecraft_file and args.mapping is None:
        if only is None or not only.is_id:
            raise UsageError(["--spacecraft-file: also give --spacecraft ID (one id)"], "nutmon monitor")
        static.append((only.text, load_spacecraft(args.spacecraft_file)))
    if args.output_cache is not None and not args.output_cache >= 0:
        raise UsageError([f"--output-cache: must be 0 or more, got {args.output_cache}"], "nutmon monitor")
    if not args.estimate_period > 0:
        raise UsageError(
            [f"--estimate-period: must be positive, got {args.estimate_period}"], "nutmon monitor"
        )
    settings = MonitorSettings(
        estimate_period=args.estimate_period, stale_after=args.stale_after, margin_warning=args.margin_warning
    )
    log = (lambda m: None) if args.quiet else (lambda m: print(m, file=sys.stderr, flush=True))
    if args.output is not None and args.input is None:
        raise UsageError(
            ["--output: needs --input RUN.mcap (a recording to add the outputs to)"], "nutmon monitor"
        )
    if args.mapping is not None:
        return _table(args, settings, log)  # (before --spacecraft is read as an id pattern)
    if args.input is not None and args.output is not None:
        return _into_recording(args.input, args.output, settings, only, static)
    if args.input is not None:
        return _offline(args.input, settings, only, static, log)
    from nutmon.service.nodes.monitor_node import run_monitor

    print(f"nutmon monitor: serving {args.spacecraft}", file=sys.stderr, flush=True)
    counters = run_monitor(
        config_from_args(args),
        {"settings": settings, "only": only, "static_descriptions": static}
        | ({} if args.output_cache is None else {"output_cache": args.output_cache})
        | {"before_loop": _prepare_kernels},
        log,
    )
    print(
        f"nutmon monitor: stopped: {counters.received} messages in, {counters.published} out, "
        f"{counters.decode_errors} undecodable; longest meeting of new craft in a turn "
        f"{1e3 * counters.longest_meeting:.0f} ms",
        file=sys.stderr,
    )
    return 0


def _prepare_kernels(stopping: Callable[[], bool]) -> None:
    """A live monitor lives long: a child compiles its kernels when numba's cache lacks them, and the
    compiler's memory goes with the child (a monitor compiling in place keeps it for life);
    then they are loaded here, not in the loop's first fit. Run once the node is ready, as the
    compile in place ran at the first fit: the loop waits as long at a first start; a stop ends
    the child at once."""
    from nutmon.service.nodes.kernel_cache import prepare_kernels

    prepare_kernels("monitor", "nutmon monitor", stopping)


def _table(args: argparse.Namespace, settings, log) -> int:
    """The monitor over a telemetry table (`ingest.offline.monitor_table`): JSON lines as `_offline`."""
    from nutmon.schemas.codec import output_line
    from nutmon.schemas.messages import EventMessage
    from nutmon.service.ingest import load_mapping
    from nutmon.service.ingest.offline import monitor_table
    from nutmon.service.monitor.events import EventLog

    problems = []
    # the spacecraft the data are of: --spacecraft-file, or with a table --spacecraft SC.toml|PRESET
    craft = args.spacecraft_file or (args.spacecraft if args.spacecraft != "all" else None)
    if args.input is None:
        problems.append("--mapping: needs --input DATA (a telemetry table)")
    if not craft:
        problems.append("--mapping: needs --spacecraft SC.toml|PRESET (the spacecraft the data are of)")
    if args.output is not None:
        problems.append("--output: not with --mapping (import the table first: nutmon import)")
    if problems:
        raise UsageError(problems, "nutmon monitor")
    mapping = load_mapping(args.mapping)
    summary, outputs = monitor_table(args.input, mapping, load_spacecraft(craft), settings)
    for line in summary.lines():
        print(f"nutmon monitor: {args.input}: {line.strip()}", file=sys.stderr)
    events = EventLog(log)
    try:
        for key, msg in outputs:
            print(output_line(key, msg))
            if isinstance(msg, EventMessage):
                events(msg)
    except BrokenPipeError:
        return 0
    finally:
        events.close()
    return 0


def _into_recording(path: Path, out: Path, settings, only, static) -> int:
    """The recording copied to `out` with the monitor's outputs in it."""
    from nutmon.service.recording.mcap import ReadReport, damage_status
    from nutmon.service.recording.offline import monitor_into_recording

    if out.resolve() == path.resolve():
        raise UsageError([f"--output: {out} is the input; write another file"], "nutmon monitor")
    report = ReadReport()
    try:
        written = monitor_into_recording(path, out, settings, only, static, report)
    except RecordingError as exc:
        raise InputFileError([str(exc)], str(path)) from None
    print(
        f"nutmon monitor: {out}: {report.read} messages of {path} and {written} monitor outputs",
        file=sys.stderr,
    )
    return damage_status("nutmon monitor", path, report)


def _offline(path: Path, settings, only, static, log) -> int:
    """The outputs as JSON lines {"key": ..., "message": ...} on stdout; events also to `log`."""
    from nutmon.schemas.codec import output_line
    from nutmon.schemas.messages import EventMessage
    from nutmon.service.monitor.events import EventLog
    from nutmon.service.recording.mcap import ReadReport, damage_status
    from nutmon.service.recording.offline import monitor_recording

    events = EventLog(log)  # every raise and clear; repeated reports (a file of bad payloads) counted
    report = ReadReport()
    try:
        for key, msg in monitor_recording(path, settings, only, static, report):
            print(output_line(key, msg))
            if isinstance(msg, EventMessage):
                events(msg)
    except RecordingError as exc:
        raise InputFileError([str(exc)], str(path)) from None
    except BrokenPipeError:
        return 0
    finally:
        events.close()
    return damage_status("nutmon monitor", path, report)


PARSERS = {"monitor": add_parser}  # verb -> its parser's maker
