"""The design tool's verbs: `nutmon predict` (the paper's predictions and the exact analysis per phase,
judged against the requirements), `nutmon design` (the Sec. VI procedure and the Fig. 2 trade-off) and
`nutmon presets` (the built-in spacecraft)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from nutmon.schemas.errors import InputFileError
from nutmon.service.cli.progress import Progress
from nutmon.sim.analysis.design import DEFAULT_POINTS, design
from nutmon.sim.analysis.predict import predict_phase, requirement_checks
from nutmon.sim.analysis.report import (
    design_document,
    design_text,
    prediction_document,
    prediction_text,
    spacecraft_header,
)
from nutmon.sim.files.spacecraft_file import PRESETS, load_spacecraft, preset_text

__all__ = [
    "PARSERS",
    "add_design_parser",
    "add_predict_parser",
    "add_presets_parser",
    "run_design",
    "run_predict",
    "run_presets",
]

# --- nutmon predict ----------------------------------------------------------------------------------------


def add_predict_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "predict",
        help="predictions per phase: closed form (paper) vs exact linear analysis, pass/fail",
        description="Every closed-form prediction of the paper for each mission phase, beside the exact "
        "eigen-analysis of the linear equations (Eqs. 7-9), and pass/fail against the requirements.",
    )
    p.add_argument("spacecraft", help=f"spacecraft TOML file or preset ({', '.join(PRESETS)})")
    p.add_argument("--phase", help="only this phase (default: all)")
    p.add_argument("--json", action="store_true", help="machine-readable output (SI units, null = none)")
    p.add_argument(
        "-K",
        "--spring",
        type=float,
        metavar="N_M_PER_RAD",
        help="what-if: use this spring constant instead of the phase's selected spring",
    )
    p.add_argument(
        "-b",
        "--damping",
        type=float,
        metavar="N_M_S_PER_RAD",
        help="what-if: use this dashpot constant instead of the hinge's",
    )
    p.add_argument("--strict", action="store_true", help="exit 1 if any requirement fails")
    p.set_defaults(run=run_predict)


def run_predict(args: argparse.Namespace) -> int:
    craft = load_spacecraft(args.spacecraft)
    if args.phase is not None:
        try:
            phases = [craft.phase(args.phase)]
        except KeyError as exc:
            raise InputFileError([f"--phase: {exc.args[0]}"], args.spacecraft) from None
    else:
        phases = list(craft.phases)
    for name, value in (("--spring", args.spring), ("--damping", args.damping)):
        if value is not None and not value >= 0:
            raise InputFileError([f"{name}: must be a non-negative number, got {value}"], args.spacecraft)
    items = []
    for phase in phases:
        pred = predict_phase(craft, phase, K=args.spring, b=args.damping)
        items.append((phase, pred, requirement_checks(pred, phase)))
    if args.json:
        json.dump(prediction_document(craft, items), sys.stdout, indent=2)
        print()
    else:
        print(spacecraft_header(craft))
        for phase, pred, checks in items:
            print()
            print(prediction_text(phase, pred, checks))
    all_met = all(c.passed for _, _, checks in items for c in checks)
    return 1 if (args.strict and not all_met) else 0


# --- nutmon design -----------------------------------------------------------------------------------------


def add_design_parser(sub: argparse._SubParsersAction) -> None:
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
    p.set_defaults(run=run_design)


def run_design(args: argparse.Namespace) -> int:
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


# --- nutmon presets ----------------------------------------------------------------------------------------


def add_presets_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "presets",
        help="list built-in spacecraft, or print one as TOML",
        description="Without NAME: list the presets. With NAME: print its TOML "
        "(e.g. `nutmon presets galileo-like > my.toml`).",
    )
    p.add_argument("name", nargs="?", help="preset to print")
    p.add_argument("--json", action="store_true", help="without NAME: the list as JSON")
    p.set_defaults(run=run_presets)


def run_presets(args: argparse.Namespace) -> int:
    if args.name:
        print(preset_text(args.name), end="")
        return 0
    rows = []
    for name in PRESETS:
        craft = load_spacecraft(name)
        rows.append({"name": name, "title": craft.name, "phases": [ph.name for ph in craft.phases]})
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    for row in rows:
        print(f"{row['name']}: {row['title']} (phases: {', '.join(row['phases'])})")
    return 0


PARSERS = {
    "predict": add_predict_parser,
    "design": add_design_parser,
    "presets": add_presets_parser,
}  # verb -> its parser's maker
