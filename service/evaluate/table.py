"""The scorecard's table: runs folded into one row per (class, start, noise), and each row's verdict."""

from __future__ import annotations

import math
import statistics
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

from nutmon.service.evaluate.runs import CaseScore

__all__ = [
    "COVERAGE_BAR",
    "COVERAGE_CONFIDENCE",
    "GROWTH_BAR",
    "GROWTH_FINAL_BAR",
    "ClassSummary",
    "coverage_upper_bound",
    "honesty_text",
    "summarise",
    "verdict",
]

COVERAGE_BAR = 0.9  # the 95 % interval must hold the truth in at least 90 % of the converged estimates
# a row fails on coverage only when the runs show it below the bar at this one-sided confidence: a run's
# estimates share its noise (one run's interval can miss for its whole length), so the run is the unit
COVERAGE_CONFIDENCE = 0.975
GROWTH_BAR = 0.1  # a divergence's growth time when first raised within 10 % of the exact real root
GROWTH_FINAL_BAR = 0.05  # and the last one (the hinge within 5 deg) within 5 %

# --- the table ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ClassSummary:
    """One (class, start, noise) row: runs, coverage (share of converged estimates whose 95 % interval
    holds the truth; None when none converged), false alarms (total raises, by name), true-alarm latency
    (median s; misses), final |tau error| (median, max), median time to converge (s; runs that never
    did), and what the monitor said that was not true (`honesty.Honesty`, summed over the runs)."""

    cls: str
    noise: float
    runs: int
    covered: int
    scored: int
    slow_covered: int
    slow_scored: int
    false_alarms: dict[str, int]
    latency_median: float | None
    missed: int
    false_clears: int
    extra_raises: int
    growth_error_max: float | None
    final_error_median: float | None
    final_error_max: float | None
    slow_error_max: float | None
    converge_median: float | None
    never_converged: int
    held_unlabelled: int
    tau_truth: float
    start: str = "pure"
    unexplained_restarts: dict[str, int] = field(default_factory=dict)
    outside: dict[str, int] = field(default_factory=dict)
    flaps: dict[str, int] = field(default_factory=dict)
    residual_disagrees: int = 0
    residual_per_stall: int = 0
    diverging_without_data: int = 0
    growth_final_error_max: float | None = None
    notes: list[str] = field(default_factory=list)
    # (covered, scored) of each run, for the coverage's confidence bound; the same for the slow mode
    coverage_runs: tuple[tuple[int, int], ...] = ()
    slow_coverage_runs: tuple[tuple[int, int], ...] = ()
    # the hinge's identification: identified estimates whose K and b intervals both hold the physical
    # hinge's, per run; the largest last-identified K and b errors (relative)
    hinge_coverage_runs: tuple[tuple[int, int], ...] = ()
    k_error_max: float | None = None
    b_error_max: float | None = None

    @property
    def hinge_coverage(self) -> float | None:
        scored = sum(n for _, n in self.hinge_coverage_runs)
        return sum(c for c, _ in self.hinge_coverage_runs) / scored if scored else None

    @property
    def hinge_scored(self) -> int:
        return sum(n for _, n in self.hinge_coverage_runs)

    @property
    def coverage(self) -> float | None:
        return self.covered / self.scored if self.scored else None

    @property
    def slow_coverage(self) -> float | None:
        """The same for the slow real mode's interval (converged estimates that report one)."""
        return self.slow_covered / self.slow_scored if self.slow_scored else None


def coverage_upper_bound(
    runs: Sequence[tuple[int, int]], confidence: float = COVERAGE_CONFIDENCE
) -> float | None:
    """One-sided upper confidence bound on the coverage of a row's intervals, from each run's (covered,
    scored): the pooled share plus Student's t times its standard error between runs (the ratio
    estimator's, with the run as the independent unit). None when nothing was scored.

    A run's estimates are not independent trials: they share the run's noise, and a run whose fit is 3
    sigma off misses for its whole length. Measured on medium-boom at 1e-4 rad/s over 100 seeds: the
    interval holds the truth in 95-96 % of the runs at every point of the run (first converged estimate
    to last), yet 12 % of single runs hold it in under 90 % of their estimates; seeds 0-2 pooled give
    71.5 %. A bar on the pooled share alone fails honest intervals by chance whenever runs are few.
    With one run there is no spread to measure: the bound is the share itself."""
    runs = [(c, n) for c, n in runs if n > 0]
    if not runs:
        return None
    covered, scored = sum(c for c, _ in runs), sum(n for _, n in runs)
    share = covered / scored
    if len(runs) < 2:
        return share
    from scipy.stats import t as student_t

    mean_n = scored / len(runs)
    spread = sum(((c - share * n) / mean_n) ** 2 for c, n in runs) / (len(runs) - 1)
    se = math.sqrt(spread / len(runs))
    return share + float(student_t.ppf(confidence, len(runs) - 1)) * se


def _median(xs: Iterable[float]) -> float | None:
    xs = list(xs)
    return statistics.median(xs) if xs else None


def _sum_counts(counts: Iterable[dict[str, int]]) -> dict[str, int]:
    out: dict[str, int] = {}
    for c in counts:
        for k, v in c.items():
            out[k] = out.get(k, 0) + v
    return out


def honesty_text(row: ClassSummary) -> str:
    """The row's untrue statements in a few words ("0" when none)."""
    counts = [(n, f"restarts ({k})") for k, n in row.unexplained_restarts.items()]
    counts += [(n, f"{k} outside its condition") for k, n in row.outside.items()]
    counts += [(n, f"{k} flaps") for k, n in row.flaps.items()]
    counts += [
        (row.residual_disagrees, "residual verdicts against predict"),
        (row.residual_per_stall, "residual raises beyond one a stall"),
        (row.diverging_without_data, "not_enough_data while diverging"),
    ]
    return "; ".join(f"{n} {what}" for n, what in counts if n) or "0"


def summarise(scores: Iterable[CaseScore]) -> list[ClassSummary]:
    groups: dict[tuple[str, str, float], list[CaseScore]] = {}
    for s in scores:
        groups.setdefault((s.cls, s.start, s.noise), []).append(s)
    out = []
    for (cls, start, noise), runs in groups.items():
        honest = [r.honesty for r in runs if r.honesty is not None]
        final_growth = [abs(h.growth_final_error) for h in honest if h.growth_final_error is not None]
        fa: dict[str, int] = {}
        for r in runs:
            for k, v in r.false_alarms.items():
                fa[k] = fa.get(k, 0) + v
        lat = [v for r in runs for v in r.latency.values() if v is not None]
        missed = sum(v is None for r in runs for v in r.latency.values())
        finals = [abs(r.final_tau_error) for r in runs if r.final_tau_error is not None]
        growth = [abs(r.growth_error) for r in runs if r.growth_error is not None]
        slow = [abs(r.slow_tau_error) for r in runs if r.slow_tau_error is not None]
        k_err = [abs(r.k_error) for r in runs if r.k_error is not None]
        b_err = [abs(r.b_error) for r in runs if r.b_error is not None]
        out.append(
            ClassSummary(
                cls=cls,
                noise=noise,
                runs=len(runs),
                covered=sum(r.coverage[0] for r in runs),
                scored=sum(r.coverage[1] for r in runs),
                slow_covered=sum(r.slow_coverage[0] for r in runs),
                slow_scored=sum(r.slow_coverage[1] for r in runs),
                false_alarms=fa,
                latency_median=_median(lat),
                missed=missed,
                false_clears=sum(r.false_clears for r in runs),
                extra_raises=sum(max(n - 1, 0) for r in runs for n in r.raises.values()),
                growth_error_max=max(growth) if growth else None,
                final_error_median=_median(finals),
                final_error_max=max(finals) if finals else None,
                slow_error_max=max(slow) if slow else None,
                converge_median=_median(r.converge_time for r in runs if r.converge_time is not None),
                never_converged=sum(r.converge_time is None for r in runs),
                held_unlabelled=sum(r.held_unlabelled for r in runs),
                tau_truth=runs[0].truth.tau,
                start=start,
                unexplained_restarts=_sum_counts(h.unexplained_restarts for h in honest),
                outside=_sum_counts(h.outside for h in honest),
                flaps=_sum_counts(h.flaps for h in honest),
                residual_disagrees=sum(bool(h.residual_disagrees) for h in honest),
                residual_per_stall=sum(h.residual_per_stall for h in honest),
                diverging_without_data=sum(h.diverging_without_data for h in honest),
                growth_final_error_max=max(final_growth) if final_growth else None,
                coverage_runs=tuple(r.coverage for r in runs),
                slow_coverage_runs=tuple(r.slow_coverage for r in runs),
                hinge_coverage_runs=tuple(r.hinge_coverage for r in runs),
                k_error_max=max(k_err) if k_err else None,
                b_error_max=max(b_err) if b_err else None,
            )
        )
    return out


def verdict(row: ClassSummary) -> list[str]:
    """Why a row fails its bar (empty: it passes)."""
    why = []
    for label, share, runs in (
        ("coverage", row.coverage, row.coverage_runs),
        ("slow-mode coverage", row.slow_coverage, row.slow_coverage_runs),
        ("K and b coverage", row.hinge_coverage, row.hinge_coverage_runs),
    ):
        upper = coverage_upper_bound(runs)
        if share is not None and upper is not None and upper < COVERAGE_BAR:
            why.append(
                f"{label} {share:.1%} < {COVERAGE_BAR:.0%} (its {COVERAGE_CONFIDENCE:.1%} upper bound "
                f"{upper:.1%} over {len(runs)} runs)"
            )
    for name, n in row.false_alarms.items():
        if n:
            why.append(f"{n} false {name}")
    if row.missed:
        why.append(f"{row.missed} true alarms missed")
    if row.false_clears:
        why.append(f"{row.false_clears} cleared while the condition held")
    if row.extra_raises:
        why.append(f"{row.extra_raises} raises beyond one per episode")
    if row.growth_error_max is not None and row.growth_error_max > GROWTH_BAR:
        why.append(f"growth time off by {row.growth_error_max:.0%}")
    if row.held_unlabelled:
        why.append(f"{row.held_unlabelled} stale tau values not labelled held")
    if row.growth_final_error_max is not None and row.growth_final_error_max > GROWTH_FINAL_BAR:
        why.append(f"final growth time off by {row.growth_final_error_max:.1%}")
    if (text := honesty_text(row)) != "0":
        why.append(text)
    return why
