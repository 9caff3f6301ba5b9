"""The `nutmon` command: one verb, one module. `nutmon --help` lists the verbs."""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Sequence

from nutmon.schemas.errors import NutmonError
from nutmon.schemas.version import nutmon_version
from nutmon.service import (
    cmd_cmd,
    cmd_deploy,
    cmd_design,
    cmd_evaluate,
    cmd_monitor,
    cmd_predict,
    cmd_presets,
    cmd_record,
    cmd_recording,
    cmd_replay,
    cmd_report,
    cmd_router,
    cmd_sim,
    cmd_up,
    cmd_view,
)

VERBS = (
    cmd_up,
    cmd_predict,
    cmd_design,
    cmd_evaluate,
    cmd_presets,
    cmd_sim,
    cmd_monitor,
    cmd_record,
    cmd_replay,
    cmd_recording,
    cmd_view,
    cmd_report,
    cmd_cmd,
    cmd_router,
    cmd_deploy,
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="nutmon",
        description="Passive nutation damping with a large hinged appendage: design analysis "
        "(after Bernard's Galileo damper paper), simulation and monitoring.",
    )
    parser.add_argument("--version", action="version", version=f"nutmon {nutmon_version()}")
    sub = parser.add_subparsers(dest="verb", metavar="COMMAND", required=True)
    for verb in VERBS:
        verb.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    if threading.current_thread() is threading.main_thread():
        # a command started from a background job inherits SIGINT ignored (a shell without job control
        # does that to `cmd &`), and Python keeps it so: a supervisor's SIGINT (nutmon up's, a test's)
        # would then be lost. Ctrl-C and SIGINT always stop a nutmon command.
        signal.signal(signal.SIGINT, signal.default_int_handler)
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.run(args))
    except NutmonError as exc:
        print(f"nutmon {args.verb}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # `nutmon predict ... | head`
        return 0


if __name__ == "__main__":
    sys.exit(main())
