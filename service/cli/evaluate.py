"""`nutmon evaluate [CLASS|SPACECRAFT|SCENARIO ...]`: the monitor's scorecard against truth.

Runs the monitor over scenario classes x starts x gyro noise x seeds (in parallel processes) and prints
one row per (class, start, noise): interval coverage, false alarms, detection latency, final tau error,
time to converge, and what the monitor said that was not true (unexplained restarts, derived fields
outside their condition, flapping alarms, a residual verdict against predict's). With no argument it
runs the built-in classes; a spacecraft (preset or file) gives one class per mission phase, a scenario
one class. Exit 1 when a row fails its bar (`--strict`).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import asdict

from nutmon.service.cli.progress import Progress
from nutmon.service.evaluate import (
    CLASSES,
    COVERAGE_BAR,
    NOISE_LEVELS,
    STARTS,
    CaseScore,
    ClassSummary,
    classes_for,
    coverage_upper_bound,
    honesty_text,
    run_case,
    summarise,
    verdict,
)

__all__ = ["PARSERS", "add_parser", "run", "table"]


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "evaluate",
        help="the monitor's scorecard: coverage, false alarms, latency, tau error, per scenario class",
        description="Run the monitor over scenario classes x gyro noise x seeds and score it against the "
        "exact linear analysis and the nonlinear simulation's truth. Built-in classes: "
        + ", ".join(c.name for c in CLASSES)
        + ". A spacecraft (preset or TOML file) gives one class per phase; a scenario runs as one class.",
    )
    p.add_argument(
        "what", nargs="*", help="class names, spacecraft or scenarios (default: the built-in classes)"
    )
    p.add_argument("--seeds", type=int, default=10, help="runs per class and noise level (default 10)")
    p.add_argument(
        "--first-seed",
        type=int,
        default=0,
        help="seeds run are FIRST .. FIRST+SEEDS-1 (default 0): extends a card",
    )
    p.add_argument(
        "--noise",
        type=float,
        nargs="+",
        default=list(NOISE_LEVELS),
        metavar="RAD_S",
        help="gyro white noise per sample at 10 Hz, rad/s (default: 0 1e-5 1e-4)",
    )
    p.add_argument(
        "--jobs", type=int, default=os.cpu_count() or 1, help="parallel processes (default: all cores)"
    )
    p.add_argument(
        "--scheduler", help="a Dask scheduler's address (tcp://HOST:PORT): the runs on its cluster instead"
    )
    p.add_argument(
        "--start",
        choices=(*STARTS, "both"),
        default="both",
        help="initial states: pure nutation, generic (all four coordinates drawn per seed) or both "
        "(default both)",
    )
    p.add_argument("--json", metavar="FILE", help="also write every run's score to FILE (JSON)")
    p.add_argument("--strict", action="store_true", help="exit 1 if any row fails its bar")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    # each class travels to the worker as (the spec it came from, its name): classes hold closures
    specs = args.what or [c.name for c in CLASSES]
    named = [(spec, c.name) for spec in specs for c in classes_for([spec])]
    starts = STARTS if args.start == "both" else (args.start,)
    work = [
        (spec, name, start, n, s)
        for spec, name in named
        for start in starts
        for n in args.noise
        for s in range(args.first_seed, args.first_seed + args.seeds)
    ]
    scores = []
    # the campaigns' executor: the local pool, or a Dask cluster (a stop drops the queued runs)
    from nutmon.service.campaign.executor import CampaignStoppedError, map_ordered

    try:
        with Progress("runs", len(work)) as meter:
            for i, score in enumerate(map_ordered(_job, work, args.jobs, args.scheduler), 1):
                scores.append(score)
                meter.update(i)
    except CampaignStoppedError as exc:
        print(f"nutmon evaluate: {exc}", file=sys.stderr)
        return 2
    rows = summarise(scores)
    print(table(rows))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump([asdict(s) for s in scores], f, indent=1, default=str)
    failed = [r for r in rows if verdict(r)]
    for r in failed:
        print(f"FAIL {r.cls} ({r.start} start) noise {r.noise:g}: {'; '.join(verdict(r))}")
    return 1 if failed and args.strict else 0


def _job(work: tuple[str, str, str, float, int]) -> CaseScore:
    spec, name, start, noise, seed = work
    (cls,) = [c for c in classes_for([spec]) if c.name == name]
    return run_case(cls, noise, seed, start=start)


def _fmt(x: float | None, f: str = ".3g") -> str:
    return "-" if x is None else format(x, f)


def table(rows: list[ClassSummary]) -> str:
    """The scorecard as a Markdown table."""
    head = (
        "| class | start | noise rad/s | runs | coverage | false alarms | latency s (missed) | final tau err "
        "median / max | converge s (never) | untrue |\n|---|---|---|---|---|---|---|---|---|---|"
    )
    lines = [head]
    for r in rows:
        fa = ", ".join(f"{k} {v}" for k, v in r.false_alarms.items() if v) or "0"
        cov = f"{r.coverage:.1%} of {r.scored}" if r.coverage is not None else "-"
        upper = coverage_upper_bound(r.coverage_runs)
        if r.coverage is not None and r.coverage < COVERAGE_BAR and upper is not None:
            cov += f" (runs' bound {min(upper, 1.0):.0%})"  # what the runs allow: the bar is on it
        lat = f"{_fmt(r.latency_median)} ({r.missed})" if r.latency_median is not None or r.missed else "-"
        if r.false_clears or r.extra_raises:
            lat += f", {r.false_clears} false clears, {r.extra_raises} re-raises"
        if r.growth_error_max is not None:
            lat += f", growth err max {r.growth_error_max:.1%}"
        if r.growth_final_error_max is not None:
            lat += f", at the end {r.growth_final_error_max:.1%}"
        err = (
            f"{r.final_error_median:.2%} / {r.final_error_max:.2%}"
            if r.final_error_median is not None
            else "-"
        )
        if r.slow_coverage is not None:
            cov += f"; slow mode {r.slow_coverage:.1%} of {r.slow_scored}"
        if r.slow_error_max is not None:
            err += f"; slow mode max {r.slow_error_max:.1%}"
        if r.hinge_coverage is not None:
            cov += f"; K and b {r.hinge_coverage:.1%} of {r.hinge_scored}"
        if r.k_error_max is not None and r.b_error_max is not None:
            err += f"; K max {r.k_error_max:.1%}, b max {r.b_error_max:.1%}"
        lines.append(
            f"| {r.cls} | {r.start} | {r.noise:g} | {r.runs} | {cov} | {fa} | {lat} | {err} | "
            f"{_fmt(r.converge_median, '.0f')} ({r.never_converged}) | {honesty_text(r)} |"
        )
    return "\n".join(lines)


PARSERS = {"evaluate": add_parser}  # verb -> its parser's maker
