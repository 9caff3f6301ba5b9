"""The recordings' verbs: `nutmon record` (every message of the bus to MCAP), `nutmon replay` (a recording
back onto the bus with its timing) and `nutmon recording info|repair|make-reference|foxglove-layout`."""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

from nutmon.schemas import codec
from nutmon.schemas.bus import add_bus_arguments, config_from_args, on_stop_signals, open_session
from nutmon.schemas.errors import InputFileError
from nutmon.service.cli.progress import Progress
from nutmon.service.recording.mcap import (
    ReadReport,
    RecordingError,
    RecordingInfo,
    RecordingWriter,
    damage_status,
    read_messages,
    recording_info,
    repair,
)

__all__ = [
    "OUTPUT_SCHEMAS",
    "PARSERS",
    "REFERENCE_EPOCH_NS",
    "REPLAYED_SCHEMAS",
    "ReplaySelection",
    "add_record_parser",
    "add_recording_parser",
    "add_replay_parser",
    "left_out",
    "replay",
    "run_record",
    "run_recording",
    "run_replay",
]

# --- nutmon record -----------------------------------------------------------------------------------------


def add_record_parser(sub: argparse._SubParsersAction) -> None:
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
    p.set_defaults(run=run_record)


def run_record(args: argparse.Namespace) -> int:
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


# --- nutmon replay -----------------------------------------------------------------------------------------


def add_replay_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "replay",
        help="republish a recording's telemetry, truth and configuration on their keys and timing",
        description="Replays telemetry, truth and configuration (also answering configuration queries) "
        "with the recorded relative timing scaled by --speed. Commands are never sent unless "
        "--include-commands names the spacecraft they go to; the monitor's outputs and the acks only with "
        "--include-outputs. What is left out is counted on stderr.",
    )
    p.add_argument("file", type=Path, help="the MCAP recording to replay")
    pace = p.add_mutually_exclusive_group()
    pace.add_argument("--speed", type=float, default=1.0, help="recorded seconds per wall second (default 1)")
    pace.add_argument("--as-fast-as-possible", action="store_true", help="no pacing: publish at once")
    p.add_argument("--loop", action="store_true", help="start again at the end (until Ctrl-C)")
    p.add_argument("--only", default="", help="replay only keys containing this text (e.g. /telemetry)")
    p.add_argument(
        "--include-outputs",
        action="store_true",
        help="also the recorded monitor outputs (estimates, events, housekeeping) and command acks, "
        "e.g. for a viewer without a monitor",
    )
    p.add_argument(
        "--include-commands",
        metavar="CRAFT",
        default=None,
        help="also re-send the recorded commands to spacecraft CRAFT (its id, spelled out: a replay "
        "reaches a vehicle only when asked in so many words)",
    )
    add_bus_arguments(p)
    p.set_defaults(run=run_replay)


# what a replay sends by default: what a spacecraft and its ground model publish, never what commands it
REPLAYED_SCHEMAS = frozenset({"telemetry", "truth", "config"})
OUTPUT_SCHEMAS = frozenset({"estimate", "event", "housekeeping", "ack"})


@dataclass(frozen=True)
class ReplaySelection:
    """Which recorded messages a replay publishes: telemetry, truth and configuration always; the monitor's
    outputs and acks with `outputs`; commands only to the spacecraft `commands_to` names (None: none)."""

    only: str = ""
    outputs: bool = False
    commands_to: str | None = None

    def takes(self, key: str) -> bool:
        if self.only and self.only not in key:
            return False
        schema = codec.schema_for_key(key)
        if schema in REPLAYED_SCHEMAS:
            return True
        if schema in OUTPUT_SCHEMAS:
            return self.outputs
        if schema == "command":
            return self.commands_to is not None and key.split("/")[1] == self.commands_to
        return False  # keys outside the contract are nobody's to replay


def left_out(path: Path, selection: ReplaySelection) -> Counter[str]:
    """What `selection` leaves out of a recording, by message type ("command", "estimate", ...; "other"
    for keys outside the contract); keys that --only excludes are not counted."""
    counts: Counter[str] = Counter()
    for m in read_messages(path, include_invalid=True):
        if (not selection.only or selection.only in m.key) and not selection.takes(m.key):
            counts[codec.schema_for_key(m.key) or "other"] += 1
    return counts


def replay(
    session,
    path: Path,
    speed: float | None,
    stop: threading.Event,
    selection: ReplaySelection = ReplaySelection(),
    progress: bool = True,
) -> tuple[int, ReadReport]:
    """Publish one pass of the messages of a recording that `selection` takes; returns (messages
    published, read report)."""
    import zenoh

    # what was on the bus, the payloads the recorder kept apart as invalid included
    total = sum(1 for m in read_messages(path, include_invalid=True) if selection.takes(m.key))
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
        if not selection.takes(m.key):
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


def run_replay(args: argparse.Namespace) -> int:

    try:
        next(iter(read_messages(args.file)), None)
    except RecordingError as exc:
        raise InputFileError([str(exc)], str(args.file)) from None
    if not (args.as_fast_as_possible or args.speed > 0):
        raise InputFileError([f"--speed: must be positive, got {args.speed}"], str(args.file))
    selection = ReplaySelection(args.only, args.include_outputs, args.include_commands)
    if selection.commands_to is not None:
        _check_command_target(args.file, selection.commands_to)
    skipped = left_out(args.file, selection)
    if skipped:
        print(
            f"nutmon replay: leaving out {_counted(skipped)} (commands only with --include-commands CRAFT, "
            "outputs and acks with --include-outputs)",
            file=sys.stderr,
        )
    stop = threading.Event()
    with on_stop_signals(stop.set), open_session(config_from_args(args)) as session:
        time.sleep(0.5)  # let subscribers connect
        while True:
            sent, report = replay(
                session, args.file, None if args.as_fast_as_possible else args.speed, stop, selection
            )
            if not args.loop or stop.is_set():
                break
        time.sleep(0.3)  # let the last messages leave
    print(f"nutmon replay: {sent} messages replayed", file=sys.stderr)
    return damage_status("nutmon replay", args.file, report)


def _counted(counts: Counter[str]) -> str:
    return ", ".join(f"{n} {kind} message{'s' if n != 1 else ''}" for kind, n in sorted(counts.items()))


def _check_command_target(path: Path, craft: str) -> None:
    """--include-commands must name a spacecraft whose commands the recording holds (a typo would
    otherwise replay nothing and say nothing; a wrong id cannot reach another vehicle, since only that
    craft's keys are sent)."""
    targets = Counter(
        m.key.split("/")[1] for m in read_messages(path) if codec.schema_for_key(m.key) == "command"
    )
    if craft not in targets:
        held = ", ".join(sorted(targets)) or "none"
        raise InputFileError(
            [
                f"--include-commands {craft}: the recording holds no command to {craft!r} (it holds commands "
                f"to: {held})"
            ],
            str(path),
        )


# --- nutmon recording --------------------------------------------------------------------------------------


def add_recording_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "recording",
        help="recording info | repair | make-reference | foxglove-layout",
        description="Summarise, repair or (re)make MCAP recordings.",
    )
    verbs = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    info = verbs.add_parser("info", help="spacecraft, scenario, duration, channels, counts, gaps")
    info.add_argument("file", type=Path, help="the MCAP recording")
    info.add_argument("--json", action="store_true", help="print the summary as JSON")
    rep = verbs.add_parser("repair", help="recover a recording cut short or damaged: every readable chunk")
    rep.add_argument("file", type=Path, help="the damaged or cut MCAP recording")
    rep.add_argument("-o", "--output", type=Path, help="default: FILE with .repaired.mcap")
    ref = verbs.add_parser(
        "make-reference", help="(re)make the reference recordings of the shipped scenarios"
    )
    ref.add_argument(
        "-o", "--output", type=Path, default=Path("recordings"), help="directory (default recordings/)"
    )
    ref.add_argument("scenarios", nargs="*", help="only these scenarios (default: all shipped)")
    lay = verbs.add_parser(
        "foxglove-layout",
        help="a Foxglove layout (Import from file) for a recording's spacecraft",
        description="Write a Foxglove layout JSON: one tab per spacecraft with the nutation rates, spin, "
        "hinge, nutation angle against truth, tau with its interval against the prediction, the "
        "estimator state, the 3D attitude and boom, and the events.",
    )
    lay.add_argument("file", type=Path, nargs="?", help="take the spacecraft ids from this recording")
    lay.add_argument("--spacecraft", action="append", default=[], metavar="ID", help="(repeatable)")
    lay.add_argument("-o", "--output", type=Path, help="default: stdout")
    p.set_defaults(run=run_recording)


def run_recording(args: argparse.Namespace) -> int:
    try:
        if args.action == "info":
            return _info(args)
        if args.action == "repair":
            out = args.output or args.file.with_suffix(".repaired.mcap")
            report = repair(args.file, out)
            state = "complete" if report.complete else f"damaged or cut ({report.describe()})"
            print(f"{args.file}: {state}; {report.read} messages recovered into {out}")
            return 0
        if args.action == "foxglove-layout":
            return _foxglove_layout(args)
        return _make_reference(args)
    except RecordingError as exc:
        raise InputFileError([str(exc)], str(getattr(args, "file", "recording"))) from None


def _info(args: argparse.Namespace) -> int:
    """The summary; exit 2 (after it) when the file is truncated or damaged: what it shows is the good
    part only."""
    info = recording_info(args.file)
    status = _damaged(info)
    if args.json:
        json.dump(info.as_dict(), sys.stdout, indent=2)
        print()
        return status
    d = info.as_dict()
    print(f"{info.path}")
    print(f"  spacecraft: {', '.join(info.spacecraft) or '-'}; scenario: {info.scenario or '-'}")
    if info.start_t is not None:
        print(f"  message time {info.start_t:.3f} .. {info.end_t:.3f} s ({d['duration_s']:.3f} s)")
    print(f"  {'damaged or cut: ' + info.report.describe() if not info.report.complete else 'complete'}")
    for name, data in info.report.metadata:
        print(f"  metadata {name}: " + ", ".join(f"{k}={v}" for k, v in data.items()))
    for key in info.report.unknown_schema_channels:
        print(f"  note: {key} has a schema that is not nutmon's: replayed as is, not interpreted")
    for key, n in sorted(info.channels.items()):
        gap = info.gaps.get(key, 0)
        print(f"  {key:45s} {n:8d}" + (f"   {gap} missing by sequence" if gap else ""))
    for topic, n in sorted(info.report.derived.items()):
        print(f"  {topic:45s} {n:8d}   (foxglove.FrameTransform, derived from truth for Foxglove's 3D panel)")
    for key, n in sorted(info.invalid.items()):
        print(f"  invalid on {key}: {n} (kept apart on channel invalid/{key})")
    return status


def _foxglove_layout(args: argparse.Namespace) -> int:
    from nutmon.service.view.foxglove_layout import layout_json

    crafts = list(args.spacecraft)
    if args.file is not None:
        crafts += recording_info(args.file).spacecraft
    if not crafts:
        print("nutmon recording foxglove-layout: give a recording or --spacecraft ID", file=sys.stderr)
        return 2
    text = layout_json(crafts)
    if args.output is None:
        sys.stdout.write(text)
    else:
        args.output.write_text(text, encoding="utf-8")
        print(f"{args.output}: a Foxglove layout for {', '.join(dict.fromkeys(crafts))}")
    return 0


def _damaged(info: RecordingInfo) -> int:
    """2, with the reason on stderr, for a truncated or damaged file; 0 for a complete one."""
    if info.report.complete:
        return 0
    print(
        f"nutmon recording info: {info.path}: truncated or damaged ({info.report.describe()}); the summary "
        f"is of the readable part (`nutmon recording repair` rewrites that part whole)",
        file=sys.stderr,
    )
    return 2


REFERENCE_EPOCH_NS = 1_767_225_600 * 1_000_000_000  # 2026-01-01T00:00:00Z: a reference run's t = 0


def _make_reference(args: argparse.Namespace) -> int:
    from nutmon.schemas import codec
    from nutmon.sim.dynamics.messages import scenario_traffic
    from nutmon.sim.dynamics.runner import Simulation
    from nutmon.sim.files.scenario import load_scenario, shipped_scenarios

    args.output.mkdir(parents=True, exist_ok=True)
    for name in args.scenarios or shipped_scenarios():
        sc = load_scenario(name)
        path = args.output / f"{name}.mcap"
        writer = RecordingWriter(
            path, 1e9, 512 * 1024, "nutmon recording make-reference", start_wall_ns=REFERENCE_EPOCH_NS
        )
        with Progress(f"{path}", sc.duration) as progress:
            for key, msg in scenario_traffic(Simulation(sc)):
                # deterministic and a real date (Foxglove shows 0 as 1970): a fixed epoch plus message time
                writer.add(key, codec.encode(msg), log_time_ns=REFERENCE_EPOCH_NS + round(msg.t * 1e9))
                progress.update(msg.t)
        writer.finish()
        print(f"{path}: {sum(writer.counts.values())} messages, {path.stat().st_size / 1e6:.2f} MB")
    return 0


PARSERS = {
    "record": add_record_parser,
    "replay": add_replay_parser,
    "recording": add_recording_parser,
}  # verb -> its parser's maker
