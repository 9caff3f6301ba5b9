"""The monitor across the stability boundary from generic states: a sweep that no scorecard class
was tuned on. The 20 m boom at 3, 5 and 8 rpm, zeta 0.9, 0.95 and 0.97 at b = 0.5, 1 and 2 b0, and past
the boundary at zeta 1.02 and 1.05 with its own dashpot; every point from generic initial states
(`classes.generic_start`), at 0, 1e-5 and 1e-4 rad/s, scored as the scorecard scores (`runs.run_case`:
coverage, final tau and slow-mode errors, the growth time at the end, and what was untrue).

Run: .venv/bin/python tests/benchmarks/bench_boundary_sweep.py [--seeds 2] [--jobs 2]
Prints the card and a summary line per bar; written as a record (`records.py`).
"""

from __future__ import annotations

import argparse
import itertools
import sys
from concurrent.futures import ProcessPoolExecutor

from nutmon.service.cli.evaluate import table
from nutmon.service.evaluate import CaseScore, run_case, summarise, verdict
from nutmon.service.evaluate.classes import boundary_class
from records import Record

POINTS = [(rpm, z, f) for rpm, z, f in itertools.product((3, 5, 8), (0.9, 0.95, 0.97), (0.5, 1.0, 2.0))]
POINTS += [(rpm, z, None) for rpm, z in itertools.product((3, 5, 8), (1.02, 1.05))]
NOISES = (0.0, 1e-5, 1e-4)


def _job(work: tuple[float, float, float | None, float, int]) -> CaseScore | str:
    rpm, zeta, f, noise, seed = work
    try:
        return run_case(boundary_class(rpm, zeta, f), noise, seed, start="generic")
    except ValueError as exc:  # zeta out of reach at that spin, or a spacecraft the file rules refuse
        return f"{rpm} rpm zeta {zeta}: {exc}"


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--seeds", type=int, default=2)
    p.add_argument("--jobs", type=int, default=2)
    args = p.parse_args()
    work = [(*pt, n, s) for pt in POINTS for n in NOISES for s in range(args.seeds)]
    with ProcessPoolExecutor(args.jobs) as pool:
        results = list(pool.map(_job, work))
    skipped = sorted({r for r in results if isinstance(r, str)})
    scores = [r for r in results if not isinstance(r, str)]
    rows = summarise(scores)
    print(table(rows))
    failed = [r for r in rows if verdict(r)]
    for r in failed:
        print(f"FAIL {r.cls} noise {r.noise:g}: {'; '.join(verdict(r))}")
    for why in skipped:
        print(f"skipped {why}")
    tau = [abs(s.final_tau_error) for s in scores if s.final_tau_error is not None]
    slow = [abs(s.slow_tau_error) for s in scores if s.slow_tau_error is not None]
    untrue = sum(s.honesty.failures for s in scores if s.honesty is not None)
    growth = [
        abs(s.honesty.growth_final_error)
        for s in scores
        if s.honesty and s.honesty.growth_final_error is not None
    ]
    summary = {
        "runs": len(scores),
        "rows failing": len(failed),
        "final tau error max": max(tau, default=None),
        "slow mode error max (resolved)": max(slow, default=None),
        "final growth time error max": max(growth, default=None),
        "untrue statements": untrue,
    }
    print(summary)
    record = Record("boundary_sweep", {"seeds": args.seeds})
    for k, v in summary.items():
        record.add(k, f"{v}", "", "")
    record.write()
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
