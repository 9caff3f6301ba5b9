"""The scorecard as a regression test: a small fixed subset of `nutmon evaluate` must meet every bar.

Truth is the exact linear analysis and the nonlinear simulation (see service/evaluate/). The full
scorecard (all classes x 3 noise levels x 50 seeds) is tests/benchmarks/bench_scorecard.py.
"""

from __future__ import annotations

import json
import math

import pytest

from nutmon.service import evaluate as scorecard
from nutmon.service.cli import main
from nutmon.service.evaluate import classes_for, coverage_upper_bound, run_case, summarise, verdict
from nutmon.service.monitor import MonitorSettings

# (class, start, gyro noise rad/s, seed): one run per behaviour the scorecard guards
SUBSET = [
    ("medium-boom", "pure", 1e-4, 3),  # the false late-decay stall of the noisy runs
    ("elliptical", "pure", 0.0, 4),  # noise-free coverage: model error in the interval
    ("near-boundary", "pure", 1e-5, 5),  # the slow real mode fitted, not waited out
    ("static-divergence", "pure", 1e-4, 6),  # latched, one raise, growth time within 10 %
    ("stick-slip", "pure", 0.0, 7),  # stall detected, tau held with its age
    ("torque-step", "pure", 0.0, 8),  # a new wobble is not a divergence
    ("large-boom-high-spin", "pure", 1e-5, 0),  # w_z swings 1 % with the nutation: not a spin change
    ("near-boundary", "generic", 1e-4, 1),  # no false wobble step on the slow mode; zeta_w stays null
    ("near-boundary", "generic", 0.0, 2),
    ("past-boundary", "generic", 1e-4, 3),  # the growth time refined to the end, never not_enough_data
    ("stick-slip", "generic", 1e-5, 4),  # the residual alarm once a stall, as predict judges it
    ("torque-step", "generic", 1e-5, 5),  # zeta from the wobble only once the torque acts
    ("degraded-damping", "generic", 1e-5, 6),  # DAMPER_DEGRADED, K and b identified with honest intervals
    ("soft-spring", "pure", 0.0, 7),  # SPRING_MISMATCH; noise-free: the model floor in K's and b's intervals
    ("degraded-damping", "generic", 0.0, 4),  # truth at the spin the start leaves (w_z 9e-5 below)
    ("soft-spring", "generic", 1e-5, 0),  # the identified hinge's boom mode trimmed, not the design's
    ("mid-run-leak", "pure", 1e-5, 1),  # the window restarted at the change: tau of the new hinge after
    ("stuck-spring", "generic", 1e-4, 1),  # acked, not obeyed: SPRING_MISMATCH from the command's time
    ("margin-eroded", "pure", 0.0, 3),  # MEASURED_MARGIN_LOW; no false divergence on the 2x-long period
]


@pytest.mark.parametrize(("name", "start", "noise", "seed"), SUBSET)
def test_scorecard_subset_meets_every_bar(name: str, start: str, noise: float, seed: int) -> None:
    (cls,) = classes_for([name])
    score = run_case(cls, noise, seed, start=start)
    (row,) = summarise([score])
    assert verdict(row) == [], verdict(row)
    assert score.estimates > 100 and score.start == start and score.honesty is not None
    if cls.linear_decay and cls.stable:
        assert row.scored > 0 and row.final_error_max is not None and row.final_error_max < 0.01
    if cls.name == "near-boundary":
        assert row.slow_error_max is None or row.slow_error_max < 0.05
        assert start == "generic" or row.slow_error_max is not None  # a pure start resolves the mode
    if cls.true_alarms:
        assert row.missed == 0 and row.latency_median is not None
    if cls.name == "past-boundary":
        assert row.growth_final_error_max is not None and row.growth_final_error_max < 0.05
    if cls.name == "stick-slip":
        assert score.honesty.residual_disagrees is False  # judged (the prediction is far from the limit)
    if cls.name in ("degraded-damping", "soft-spring", "mid-run-leak", "stuck-spring", "margin-eroded"):
        limit = 0.01 if noise <= 1e-5 else 0.05  # at 1e-4 rad/s the intervals are honest, not narrow
        assert row.hinge_scored > 0 and row.k_error_max < limit and row.b_error_max < limit


def test_the_scorecard_catches_a_monitor_that_says_untrue_things() -> None:
    """Settings that break the monitor's own conditions: a step test with no bar restarts on noise, and
    zeta from any wobble at all is published without a torque. The scorecard must see both (it can
    fail)."""
    (cls,) = classes_for(["near-boundary"])
    bad = MonitorSettings(step_sigmas=0.5, step_share=0.0, step_model_share=0.0, zeta_wobble_sigmas=0.0)
    score = run_case(cls, 0.0, 1, bad, start="generic")
    (row,) = summarise([score])
    assert score.honesty is not None and score.honesty.unexplained_restarts.get("wobble step", 0) > 0
    assert any("restarts (wobble step)" in why for why in verdict(row))
    assert score.honesty.outside.get("zeta_from_wobble", 0) > 0


def test_flaps_and_residual_raises_are_counted_from_the_events() -> None:
    from types import SimpleNamespace as Ev

    from nutmon.service.evaluate.honesty import _flaps, _residual_per_stall

    events = [
        Ev(name="DAMPER_STALLED", state="raised", t=10.0),
        Ev(name="RESIDUAL_NUTATION_HIGH", state="raised", t=14.0),
        Ev(name="RESIDUAL_NUTATION_HIGH", state="cleared", t=20.0),
        Ev(name="RESIDUAL_NUTATION_HIGH", state="raised", t=25.0),  # 5 s after its clear: a flap
        Ev(name="DAMPER_STALLED", state="cleared", t=100.0),
        Ev(name="DAMPER_STALLED", state="raised", t=200.0),  # a period after: a new episode
    ]
    assert _flaps(events, period=60.0) == {"RESIDUAL_NUTATION_HIGH": 1}
    assert _residual_per_stall(events) == 0  # two raises, two stalls
    assert _residual_per_stall(events[:4]) == 1


def test_coverage_is_judged_with_the_run_as_the_unit() -> None:
    """A run's estimates share its noise: a run whose fit is 3 sigma off misses for its whole length, so
    the pooled share of a few runs says little. The bound on it takes the spread between runs."""
    # medium-boom at 1e-4 rad/s, seeds 0-2: (covered, scored) per run; seed 1 is 3.0 sigma off
    honest = [(1442, 1442), (475, 1445), (969, 1147)]
    assert sum(c for c, _ in honest) / sum(n for _, n in honest) < scorecard.COVERAGE_BAR
    assert coverage_upper_bound(honest) > scorecard.COVERAGE_BAR  # three runs cannot show it below
    narrow = [(600, 1000), (550, 1000), (650, 1000)]  # every run short of the bar: it fails
    assert coverage_upper_bound(narrow) < scorecard.COVERAGE_BAR
    assert coverage_upper_bound([(800, 1000)]) == 0.8  # one run: no spread to measure, the share itself
    assert coverage_upper_bound([(0, 0)]) is None


def _synthetic_rows(rng, rows: int, runs: int, half_width: float) -> list[list[tuple[int, int]]]:
    """Rows of runs of 400 estimates each, every estimate's error in sigmas = a persistent per-run part
    (correlation 0.95 within a run, as a growing window gives) + its own; covered when inside
    +-half_width (1.96: honest 95 % intervals)."""
    import numpy as np

    z = 0.95 * rng.standard_normal((rows, runs, 1)) + math.sqrt(1 - 0.95**2) * rng.standard_normal(
        (rows, runs, 400)
    )
    covered = (np.abs(z) < half_width).sum(axis=2)
    return [[(int(c), 400) for c in row] for row in covered]


def test_the_coverage_bound_passes_honest_intervals_and_fails_narrow_ones() -> None:
    """Honest 95 % intervals over 3 runs: the pooled share alone fails 16 % of the rows (15 % at 10 runs,
    3 % at 50); the bound fails none of them here (it may fail 2.5 %). Intervals half as wide as they
    should be (about 67 % coverage) over 50 runs, the full card: the bound fails every row."""
    import numpy as np

    rng = np.random.default_rng(20261220)
    honest = _synthetic_rows(rng, 2000, 3, 1.96)
    pooled_fails = np.mean(
        [sum(c for c, _ in r) / sum(n for _, n in r) < scorecard.COVERAGE_BAR for r in honest]
    )
    bound_fails = np.mean([coverage_upper_bound(r) < scorecard.COVERAGE_BAR for r in honest])
    assert pooled_fails > 0.1, pooled_fails
    assert bound_fails < 0.03, bound_fails
    # the runs are nearly independent trials, so the power is theirs: 0.3 at 10 runs, 1.0 at 50 here
    narrow = _synthetic_rows(rng, 100, 50, 0.98)
    assert np.mean([coverage_upper_bound(r) < scorecard.COVERAGE_BAR for r in narrow]) > 0.9


def test_a_row_of_honest_runs_one_three_sigma_off_passes() -> None:
    """The 3-seed card's medium-boom row at 1e-4 rad/s: 71.5 % of its estimates covered (seed 1's fit is
    3.0 sigma off for the whole run), while over 100 seeds the interval holds the truth in 95-96 % of
    the runs at every point of a run. It is not a failure the runs can show."""
    (cls,) = classes_for(["medium-boom"])
    (row,) = summarise([run_case(cls, 1e-4, seed) for seed in range(3)])
    assert row.coverage is not None and row.coverage < scorecard.COVERAGE_BAR
    assert verdict(row) == [], verdict(row)


def test_the_scorecard_catches_a_monitor_that_cries_stall() -> None:
    """A monitor whose stall threshold is above the damper's normal motion raises false stalls: the
    scorecard must see them (it can fail). The medium boom's hinge given a trace of stiction (1e-6 N m,
    far below what could hold it): a hinge without any cannot stall, whatever the threshold."""
    import dataclasses

    import msgspec

    (medium,) = classes_for(["medium-boom"])

    def sticky(noise: float, seed: int):
        sc = medium.build(noise, seed)
        hinge = msgspec.structs.replace(sc.spacecraft.hinge, stiction_torque=1e-6)
        return dataclasses.replace(sc, spacecraft=dataclasses.replace(sc.spacecraft, hinge=hinge))

    cls = dataclasses.replace(medium, build=sticky)
    bad = MonitorSettings(stall_ratio=5.0, moving_ratio=6.0, stall_sigmas=0.0)
    (row,) = summarise([run_case(cls, 1e-4, 3, bad)])
    assert any("false DAMPER_STALLED" in why for why in verdict(row))


def test_truth_onsets_come_from_the_simulation() -> None:
    """The stall onset is where the true decay rate falls below a fifth of the linear mode's; the classes
    expect what the exact analysis says."""
    (stick,) = classes_for(["stick-slip"])
    score = run_case(stick, 0.0, 7)
    assert 100.0 < score.truth.onset < 1000.0
    (div,) = classes_for(["static-divergence"])
    assert not div.stable and div.true_alarms == ("WOBBLE_DIVERGING",)
    (shipped,) = classes_for(["unstable_appendage"])  # a shipped scenario: expectations from the theory
    assert shipped.true_alarms == ("WOBBLE_DIVERGING",) and not shipped.stable
    (medium,) = classes_for(["medium-boom"])
    t = run_case(medium, 1e-4, 3).truth
    assert math.isfinite(t.tau) and t.end < 2400.0  # scoring stops once the nutation is in the noise
    assert set(scorecard.ALARMS) >= {"DAMPER_STALLED", "WOBBLE_DIVERGING"}


def test_the_truth_is_the_exact_tau_at_the_spin_the_spacecraft_has() -> None:
    """A generic start's boom swing leaves w_z off the initial spin (H kept, energy dissipated): the
    truth follows it, the exact tau at each nutation period's mean true w_z."""
    from nutmon.service.evaluate.classes import build_run
    from nutmon.sim.analysis.exact import exact_modes
    from nutmon.sim.dynamics.runner import Simulation

    (cls,) = classes_for(["degraded-damping"])
    score = run_case(cls, 0.0, 4, start="generic")
    truth = score.truth
    sim = Simulation(build_run(cls, 0.0, 4, "generic"))
    block = sim.advance(sim.total_samples)
    n = round(truth.period * 10.0)
    w_end = float(block.rates[-n:, 2].mean())  # the last period's mean spin
    z = complex(exact_modes(sim.mp, truth.K, truth.b, w_end).oscillatory_eigenvalue)
    assert truth.tau_at(block.t[-1]) == pytest.approx(-1.0 / z.real, rel=2e-6)
    assert abs(truth.tau_at(block.t[-1]) / truth.tau - 1) > 2e-4  # far beyond tau's interval here
    assert score.coverage[0] == score.coverage[1] > 1000


def test_a_spacecraft_gives_one_class_per_phase() -> None:
    classes = classes_for(["galileo-like"])
    assert [c.name for c in classes] == ["galileo-like/science", "galileo-like/orbit-insertion"]
    assert all(c.true_alarms == ("DAMPER_STALLED",) for c in classes)  # the preset's hinge is sticky


def test_evaluate_command_prints_the_card_and_writes_the_runs(tmp_path, capsys) -> None:
    out = tmp_path / "runs.json"
    code = main(["evaluate", "fast-decay", "--seeds", "1", "--noise", "1e-4", "--jobs", "1", "--strict"])
    assert code == 0
    text = capsys.readouterr().out
    assert "| fast-decay | pure | 0.0001 | 1 |" in text and "| fast-decay | generic | 0.0001 | 1 |" in text
    assert "FAIL" not in text
    assert (
        main(
            [
                *("evaluate", "fast-decay", "--seeds", "1", "--noise", "0"),
                *("--start", "generic", "--json", str(out)),
            ]
        )
        == 0
    )
    runs = json.loads(out.read_text())
    assert len(runs) == 1 and runs[0]["cls"] == "fast-decay" and runs[0]["noise"] == 0.0
    assert runs[0]["start"] == "generic" and runs[0]["honesty"]["unexplained_restarts"] == {}


def test_evaluate_names_what_it_can_run_when_given_nonsense(capsys) -> None:
    assert main(["evaluate", "no-such-class"]) == 2
    err = capsys.readouterr().err
    assert "not a built-in class (medium-boom" in err and "galileo-like" in err and "stiction" in err
