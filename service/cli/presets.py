"""`nutmon presets [NAME]`: list the built-in spacecraft, or print one as TOML to start a file from."""

from __future__ import annotations

import argparse

from nutmon.sim.files.spacecraft_file import PRESETS, load_spacecraft, preset_text


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "presets",
        help="list built-in spacecraft, or print one as TOML",
        description="Without NAME: list the presets. With NAME: print its TOML "
        "(e.g. `nutmon presets galileo-like > my.toml`).",
    )
    p.add_argument("name", nargs="?", help="preset to print")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if args.name:
        print(preset_text(args.name), end="")
        return 0
    for name in PRESETS:
        craft = load_spacecraft(name)
        print(f"{name}: {craft.name}")
    return 0
