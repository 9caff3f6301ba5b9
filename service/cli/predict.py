"""`nutmon predict SPACECRAFT [--phase NAME] [--json]`: the paper's predictions beside the exact analysis."""

from __future__ import annotations

import argparse
import json
import sys

from nutmon.schemas.errors import InputFileError
from nutmon.sim.analysis.predict import predict_phase, requirement_checks
from nutmon.sim.analysis.report import prediction_document, prediction_text, spacecraft_header
from nutmon.sim.files.spacecraft_file import PRESETS, load_spacecraft


def add_parser(sub: argparse._SubParsersAction) -> None:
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
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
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
