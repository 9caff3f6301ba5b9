"""`nutmon design SPACECRAFT [-o DIR]`: the paper's Sec. VI design procedure, with plots."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from nutmon.schemas.errors import InputFileError
from nutmon.service.cli.progress import Progress
from nutmon.sim.analysis.design import DEFAULT_POINTS, design
from nutmon.sim.analysis.report import design_document, design_text
from nutmon.sim.files.spacecraft_file import PRESETS, load_spacecraft


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "design",
        help="Sec. VI design: tau vs wobble trade-off (Fig. 2), K ranges, springs, damping, stiction",
        description="For each phase: the time constant vs wobble amplification trade-off with K as the "
        "parameter (the paper's Fig. 2), the admissible K range, whether one K serves all phases or a "
        "two-position spring is needed, the optimal dashpot and the stiction specification.",
    )
    p.add_argument(
        "spacecraft",
        nargs="?",
        default="galileo-like",
        help=f"spacecraft TOML file or preset ({', '.join(PRESETS)}; default galileo-like)",
    )
    p.add_argument("-o", "--output", type=Path, help="directory for the PNG plots (default design-<id>)")
    p.add_argument("--points", type=int, default=DEFAULT_POINTS, help="K sweep points (default %(default)s)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--no-plots", action="store_true", help="summary only")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    craft = load_spacecraft(args.spacecraft)
    if args.points < 10:
        raise InputFileError([f"--points: need at least 10, got {args.points}"], args.spacecraft)
    steps = 1 if args.no_plots else 3 + len(craft.phases)  # the sweep, then each plot
    with Progress(f"design {craft.id}", steps) as progress:
        result = design(craft, args.points)
        progress.update(1)
        paths: list[Path] = []
        if not args.no_plots:
            from nutmon.sim.analysis.plots import write_design_plots  # matplotlib only when plotting

            out = args.output or Path(f"design-{craft.id}")
            paths = write_design_plots(craft, result, out, lambda n: progress.update(1 + n))
    if args.json:
        doc = design_document(craft, result)
        doc["plots"] = [str(p) for p in paths]
        json.dump(doc, sys.stdout, indent=2)
        print()
    else:
        print(design_text(craft, result))
        if paths:
            print("\nPlots:")
            for path in paths:
                print(f"  {path}")
    return 0
