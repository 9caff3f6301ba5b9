"""The `nutmon` command: `main` runs one verb, importing only its own module. `nutmon --help` lists them."""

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

__all__ = ["VERBS", "StopSignal", "build_parser", "main", "verb_module", "verbs_needed"]

# the verbs in `nutmon --help`'s order, each with the module (nutmon.service.cli.<module>) that adds its
# subcommand. A command imports its own module only: `nutmon record` does not load the monitor's numba and
# scipy that `nutmon evaluate` needs
VERBS = {
    "up": "up",
    "predict": "design",
    "design": "design",
    "evaluate": "evaluate",
    "dispersion": "campaign",
    "presets": "design",
    "sim": "sim",
    "monitor": "monitor",
    "import": "ingest",
    "export": "ingest",
    "record": "recording",
    "replay": "recording",
    "recording": "recording",
    "view": "view",
    "report": "view",
    "cmd": "cmd",
    "router": "deploy",
    "deploy": "deploy",
}


def verb_module(verb: str) -> ModuleType:
    """The module of a verb's subcommand (it has `PARSERS[verb]`)."""
    return importlib.import_module(f"nutmon.service.cli.{VERBS[verb]}")


def build_parser(verbs: Sequence[str] = tuple(VERBS)) -> argparse.ArgumentParser:
    """The `nutmon` parser with the subcommands of `verbs` (all of them by default)."""
    parser = argparse.ArgumentParser(
        prog="nutmon",
        description="Passive nutation damping with a large hinged appendage: design analysis "
        "(after Bernard's Galileo damper paper), simulation and monitoring.",
    )
    parser.add_argument("--version", action="version", version=f"nutmon {nutmon_version()}")
    sub = parser.add_subparsers(dest="verb", metavar="COMMAND", required=True)
    for verb in verbs:
        verb_module(verb).PARSERS[verb](sub)
    return parser


def verbs_needed(argv: Sequence[str]) -> Sequence[str]:
    """The one verb a command line names (its first word not an option: `nutmon` itself takes none with
    a value), or all of them for `nutmon --help`, no verb, or an unknown one (whose error lists all)."""
    for arg in argv:
        if not arg.startswith("-"):
            return (arg,) if arg in VERBS else tuple(VERBS)
        if arg in ("-h", "--help"):  # the top level's help, before any verb
            break
        if arg == "--version":  # printed before any verb is looked for
            return ()
    return tuple(VERBS)


class StopSignal(KeyboardInterrupt):
    """SIGTERM before a command has its own stop handling (its imports, its set-up): raised like Ctrl-C's
    KeyboardInterrupt, so that the command ends there quietly instead of being killed."""

    signum = int(signal.SIGTERM)


def _stop_signal(*_: object) -> None:
    # the flag first: a handler that runs inside a callback of the import system (a module lock's weakref
    # callback) has its exception printed as "ignored" and lost, and the command went on to wait for
    # ever (CI: `nutmon view` SIGTERMed 0.21 s after its start, killed 30 s later); the flag is not lost:
    # `on_stop_signals` sees it and stops the command as soon as it takes stops itself
    _stop_signal.pending = True  # type: ignore[attr-defined]
    raise StopSignal


_stop_signal.pending = False  # type: ignore[attr-defined]


def main(argv: Sequence[str] | None = None) -> int:
    """Run one command; its exit code. A stop signal that comes before the command handles stops itself
    (a node takes them as a flag once its set-up is done) ends it with 128 + the signal's number, the
    shell's convention, without a traceback: found by tests/test_stop_anytime.py (Ctrl-C while the
    simulator imported numba printed 40 lines of traceback; SIGTERM then killed it)."""
    previous = None
    _stop_signal.pending = False  # type: ignore[attr-defined]  # a stop of an earlier main() in this process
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
