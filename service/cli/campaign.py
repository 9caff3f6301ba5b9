"""`nutmon dispersion SPACECRAFT|SCENARIO --dispersions DISP.toml --runs N [-o DIR]`: a Monte-Carlo
campaign over a dispersed spacecraft (service/campaign/README.md): each run's exact linear analysis and
nonlinear simulation (and with --monitor the monitor over its telemetry), every run's inputs and
outputs in DIR/runs.parquet, the probability of meeting each requirement with its 95 % interval, the
quantiles and the sensitivity ranking in DIR/summary.json and DIR/report.html. On a local process pool,
or with --scheduler on a Dask cluster; run again to resume a stopped campaign.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

from nutmon.schemas.errors import InputFileError
from nutmon.service.cli.progress import Progress

__all__ = ["PARSERS", "add_parser", "nominal_scenario", "run"]

DEFAULT_DURATION = 600.0  # s of the free nutation run for a spacecraft given without a scenario


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "dispersion",
        help="a Monte-Carlo campaign: dispersed spacecraft, the odds of meeting each requirement",
        description=__doc__.split("\n\n")[0],
    )
    p.add_argument(
        "what",
        help="a spacecraft (preset or TOML: a free nutation of 1 deg in its damping phase) or a scenario "
        "(shipped name or TOML)",
    )
    p.add_argument("--dispersions", required=True, type=Path, help="the dispersion file (TOML)")
    p.add_argument("--runs", type=int, required=True, help="the number of runs (0 .. N-1)")
    p.add_argument(
        "-o", "--output", type=Path, default=Path("campaign"), help="the directory (default campaign)"
    )
    p.add_argument("--monitor", action="store_true", help="also run the monitor over each run's telemetry")
    p.add_argument("--duration", type=float, help=f"s of a spacecraft's run (default {DEFAULT_DURATION:g})")
    p.add_argument("--jobs", type=int, help="local processes (default: all cores)")
    p.add_argument("--scheduler", help="a Dask scheduler's address (tcp://HOST:PORT) to run on instead")
    p.add_argument("--batch", type=int, help="runs per task (default: about 8 tasks per worker, at most 25)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(run=run)


class _RunsProgress(Progress):
    """Runs done, with runs/s and the time left."""

    def _line(self) -> str:
        elapsed = self.clock() - self.start
        rate = (self.done - self.first) / elapsed if elapsed > 0 else 0.0
        left = (self.total - self.done) / rate if rate > 0 else math.inf
        eta = f", {left:.0f} s left" if math.isfinite(left) else ""
        return f"\r{self.label}: {self.done:.0f}/{self.total:.0f} runs, {rate:.2f} runs/s{eta}   "

    def update(self, done: float) -> None:
        if not hasattr(self, "first"):
            self.first = done  # resumed runs are not this session's rate
        super().update(done)


def nominal_scenario(what: str, duration: float | None):  # -> Scenario
    """A scenario by name or file; or a spacecraft's free nutation of 1 deg in its damping phase."""
    from nutmon.sim.files.scenario import ScenarioFileError, load_scenario, scenario_from_dict
    from nutmon.sim.files.spacecraft_file import load_spacecraft

    try:
        sc = load_scenario(what)
    except (ScenarioFileError, FileNotFoundError, KeyError, InputFileError):
        craft = load_spacecraft(what)
        doc = {
            "scenario": {"name": f"{craft.id}-free-nutation", "spacecraft": what,
                         "phase": craft.damping_phase.name, "duration": duration or DEFAULT_DURATION},
            "initial": {"nutation_angle_deg": 1.0},
        }  # fmt: skip
        base = Path(what).parent if Path(what).suffix == ".toml" else None
        return scenario_from_dict(doc, f"{craft.id} free nutation", base)
    if duration is not None:
        import dataclasses

        sc = dataclasses.replace(sc, duration=duration)
    return sc


def run(args: argparse.Namespace) -> int:
    from nutmon.service.campaign.dispersions import load_dispersions
    from nutmon.service.campaign.executor import CampaignStoppedError, run_campaign
    from nutmon.service.campaign.report import campaign_html
    from nutmon.service.campaign.summary import requirements_of, summarise

    if args.runs < 1:
        print("nutmon dispersion: --runs must be at least 1", file=sys.stderr)
        return 2
    try:
        campaign = load_dispersions(args.dispersions)
        nominal = nominal_scenario(args.what, args.duration)
    except (InputFileError, FileNotFoundError, KeyError) as exc:
        print(f"nutmon dispersion: {exc}", file=sys.stderr)
        return 2
    out: Path = args.output
    t0 = time.monotonic()
    with _RunsProgress(f"nutmon dispersion {nominal.name}", args.runs) as progress:
        try:
            table = run_campaign(nominal, campaign, args.runs, out, args.monitor, args.jobs, args.scheduler,
                                 args.batch, progress.update)  # fmt: skip
        except ValueError as exc:
            print(f"\nnutmon dispersion: {exc}", file=sys.stderr)
            return 2
        except (CampaignStoppedError, KeyboardInterrupt) as exc:
            from nutmon.service.campaign.executor import done_runs

            kept = len(done_runs(out))
            why = exc or "interrupted"
            print(f"\nnutmon dispersion: stopped ({why}); {kept} of {args.runs} runs kept in {out}: run the "
                  "same command again to go on", file=sys.stderr)  # fmt: skip
            return 1
    wall = time.monotonic() - t0
    table.to_parquet(out / "runs.parquet", index=False)
    requirements = requirements_of(nominal, campaign.requirements)
    summary = {
        "scenario": nominal.name,
        "seed": campaign.seed,
        "wall_s": wall,
        **summarise(table, requirements),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=1, allow_nan=True))
    title = f"nutmon dispersion: {nominal.name}, {args.runs} runs, seed {campaign.seed}"
    (out / "report.html").write_text(campaign_html(title, table, summary, requirements))
    if args.json:
        print(json.dumps(summary, allow_nan=True))
    else:
        _print(summary, out)
    return 0


def _print(summary: dict, out: Path) -> None:
    print(
        f"{summary['runs']} runs ({summary['unphysical']} unphysical draws left out), "
        f"{summary['wall_s']:.1f} s"
    )
    for r in summary["requirements"]:
        lo, hi = r["ci95"]
        print(f"  P({r['requirement']} {r['limit']:g}, {r['measured_by']}) = {r['probability']:.4f}"
              f"  95 % [{lo:.4f}, {hi:.4f}]  ({r['met']}/{r['runs']})")  # fmt: skip
    for col, ranking in summary["sensitivity"].items():
        significant = [r for r in ranking if r["p"] < 0.01][:3]  # the others are the draws' noise
        if significant:
            top = ", ".join(f"{r['input']} {r['rho']:+.2f}" for r in significant)
            print(f"  {col}: most sensitive to {top}")
    if "monitor" in summary:
        m = summary["monitor"]
        held, false = m["tau_interval_holds_exact"], m["false_alarms"]
        lo, hi = held["ci95"]
        print(f"  the monitor: its tau interval held the exact tau in {held['runs']}/{held['of']} runs "
              f"(95 % [{lo:.3f}, {hi:.3f}]); false alarms in {false['runs']}/{false['of']}")  # fmt: skip
    print(f"  tables and report in {out}/ (runs.parquet, summary.json, report.html)")


PARSERS = {"dispersion": add_parser}  # verb -> its parser's maker
