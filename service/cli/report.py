"""`nutmon report RUN.mcap [-o REPORT.html]`: the post-pass report of a run, one self-contained HTML file."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from nutmon.schemas.errors import InputFileError, RecordingError


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "report",
        help="a post-pass report of a recording (one self-contained HTML file)",
        description="Per spacecraft: the nutation decay with the fitted envelope, tau's convergence with its "
        "95 %% interval against the predictions, the wobble, the events on a timeline and the summary "
        "numbers (also printed). A recording without monitor outputs gets them from the monitor run "
        "offline.",
        epilog="example: nutmon report run-galileo_low_spin.mcap -o report.html",
    )
    p.add_argument("recording", type=Path)
    p.add_argument("-o", "--output", type=Path, help="the HTML file (default: RUN-report.html here)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from nutmon.service.view.report import report_recording

    out = args.output or Path(f"{args.recording.stem}-report.html")
    try:
        text, runs, offline = report_recording(args.recording)
    except RecordingError as exc:
        raise InputFileError([str(exc)], str(args.recording)) from None
    out.write_text(text, encoding="utf-8")
    if offline:
        print("nutmon report: the recording has no monitor outputs: the monitor ran offline", file=sys.stderr)
    for craft, craft_run in runs.items():
        print(craft)
        for name, value in craft_run.summary():
            print(f"  {name:34s} {value}")
    print(f"nutmon report: {out} ({len(text) / 1e3:.0f} kB)", file=sys.stderr)
    return 0
