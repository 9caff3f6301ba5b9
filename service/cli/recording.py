"""`nutmon recording info|repair|make-reference|foxglove-layout`: look into, mend and make recordings,
and lay them out for Foxglove."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from nutmon.schemas.errors import InputFileError
from nutmon.service.cli.progress import Progress
from nutmon.service.recording.mcap import (
    RecordingError,
    RecordingInfo,
    RecordingWriter,
    recording_info,
    repair,
)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "recording",
        help="recording info | repair | make-reference | foxglove-layout",
        description="Summarise, repair or (re)make MCAP recordings.",
    )
    verbs = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    info = verbs.add_parser("info", help="spacecraft, scenario, duration, channels, counts, gaps")
    info.add_argument("file", type=Path)
    info.add_argument("--json", action="store_true")
    rep = verbs.add_parser("repair", help="recover a recording cut short (e.g. the recorder was killed)")
    rep.add_argument("file", type=Path)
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
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    try:
        if args.action == "info":
            return _info(args)
        if args.action == "repair":
            out = args.output or args.file.with_suffix(".repaired.mcap")
            report = repair(args.file, out)
            state = f"truncated ({report.error})" if report.truncated else "complete"
            print(f"{args.file}: {state}; {report.messages} messages recovered into {out}")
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
    print(f"  {'truncated: ' + info.report.error if info.report.truncated else 'complete'}")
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
    if not info.report.truncated:
        return 0
    print(
        f"nutmon recording info: {info.path}: truncated or damaged ({info.report.error}); the summary is "
        f"of the good part before it (`nutmon recording repair` rewrites that part whole)",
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
