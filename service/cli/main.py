"""The `nutmon` command: one verb, one module. `nutmon --help` lists the verbs."""

from __future__ import annotations

import argparse
import importlib
import signal
import sys
import threading
from collections.abc import Sequence
from types import ModuleType

from nutmon.schemas.errors import NutmonError
from nutmon.schemas.version import nutmon_version

# the verbs in `nutmon --help`'s order; verb V is module nutmon.service.cli.V. A command imports its own
# module only: `nutmon record` does not load the monitor's numba and scipy that `nutmon evaluate` needs
# (all verbs: 0.8 s and 107 MB of imports; the recorder's alone 0.06 s and 11 MB)
VERBS = (
    "up",
    "predict",
    "design",
    "evaluate",
    "presets",
    "sim",
    "monitor",
    "record",
    "replay",
    "recording",
    "view",
    "report",
    "cmd",
    "router",
    "deploy",
)


def verb_module(verb: str) -> ModuleType:
    return importlib.import_module(f"nutmon.service.cli.{verb}")


def build_parser(verbs: Sequence[str] = VERBS) -> argparse.ArgumentParser:
    """The `nutmon` parser with the subcommands of `verbs` (all of them by default)."""
    parser = argparse.ArgumentParser(
        prog="nutmon",
        description="Passive nutation damping with a large hinged appendage: design analysis "
        "(after Bernard's Galileo damper paper), simulation and monitoring.",
    )
    parser.add_argument("--version", action="version", version=f"nutmon {nutmon_version()}")
    sub = parser.add_subparsers(dest="verb", metavar="COMMAND", required=True)
    for verb in verbs:
        verb_module(verb).add_parser(sub)
    return parser


def verbs_needed(argv: Sequence[str]) -> Sequence[str]:
    """The one verb a command line names (its first word not an option: `nutmon` itself takes none with
    a value), or all of them for `nutmon --help`, no verb, or an unknown one (whose error lists all)."""
    for arg in argv:
        if not arg.startswith("-"):
            return (arg,) if arg in VERBS else VERBS
        if arg in ("-h", "--help"):  # the top level's help, before any verb
            break
        if arg == "--version":  # printed before any verb is looked for
            return ()
    return VERBS


class StopSignal(KeyboardInterrupt):
    """SIGTERM before a command has its own stop handling (its imports, its set-up): raised like Ctrl-C's
    KeyboardInterrupt, so that the command ends there quietly instead of being killed."""

    signum = int(signal.SIGTERM)


def _stop_signal(*_: object) -> None:
    raise StopSignal


def main(argv: Sequence[str] | None = None) -> int:
    """Run one command; its exit code. A stop signal that comes before the command handles stops itself
    (a node takes them as a flag once its set-up is done) ends it with 128 + the signal's number, the
    shell's convention, without a traceback: found by tests/test_stop_anytime.py (Ctrl-C while the
    simulator imported numba printed 40 lines of traceback; SIGTERM then killed it)."""
    previous = None
    if threading.current_thread() is threading.main_thread():
        # a command started from a background job inherits SIGINT ignored (a shell without job control
        # does that to `cmd &`), and Python keeps it so: a supervisor's SIGINT (nutmon up's, a test's)
        # would then be lost. Ctrl-C and SIGINT always stop a nutmon command.
        signal.signal(signal.SIGINT, signal.default_int_handler)
        previous = signal.signal(signal.SIGTERM, _stop_signal)
    try:
        argv = sys.argv[1:] if argv is None else list(argv)
        args = build_parser(verbs_needed(argv)).parse_args(argv)
        try:
            return int(args.run(args))
        except NutmonError as exc:
            print(f"nutmon {args.verb}: error: {exc}", file=sys.stderr)
            return 2
        except BrokenPipeError:  # `nutmon predict ... | head`
            return 0
    except KeyboardInterrupt as exc:
        return 128 + getattr(exc, "signum", int(signal.SIGINT))
    finally:
        if previous is not None:  # main() called in a process that lives on (a test)
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
