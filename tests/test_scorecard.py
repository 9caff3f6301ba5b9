"""The scorecard as a regression test: a small fixed subset of `nutmon evaluate` must meet every bar.

Truth is the exact linear analysis and the nonlinear simulation (see service/scorecard.py). The full
scorecard (all classes x 3 noise levels x 50 seeds) is tests/benchmarks/bench_scorecard.py.
"""

from __future__ import annotations

import json
import math

import pytest

from nutmon.service import scorecard
from nutmon.service.cli import main
from nutmon.service.monitor import MonitorSettings
from nutmon.service.scorecard import classes_for, run_case, summarise, verdict

# (class, gyro noise rad/s, seed): one run per behaviour the scorecard guards
SUBSET = [
    ("medium-boom", 1e-4, 3),  # the false late-decay stall of the noisy runs
    ("elliptical", 0.0, 4),  # noise-free coverage: model error in the interval
    ("near-boundary", 1e-5, 5),  # the slow real mode fitted, not waited out
    ("static-divergence", 1e-4, 6),  # latched, one raise, growth time within 10 %
    ("stick-slip", 0.0, 7),  # stall detected, tau held with its age
    ("torque-step", 0.0, 8),  # a new wobble is not a divergence
]


@pytest.mark.parametrize(("name", "noise", "seed"), SUBSET)
def test_scorecard_subset_meets_every_bar(name: str, noise: float, seed: int) -> None:
    (cls,) = classes_for([name])
    score = run_case(cls, noise, seed)
    (row,) = summarise([score])
    assert verdict(row) == [], verdict(row)
    assert score.estimates > 100
    if cls.linear_decay and cls.stable:
        assert row.scored > 0 and row.final_error_max is not None and row.final_error_max < 0.01
    if cls.name == "near-boundary":
        assert row.slow_error_max is not None and row.slow_error_max < 0.05
    if cls.true_alarms:
        assert row.missed == 0 and row.latency_median is not None


def test_the_scorecard_catches_a_monitor_that_cries_stall() -> None:
    """A monitor whose stall threshold is above the damper's normal motion raises false stalls: the
    scorecard must see them (it can fail)."""
    (cls,) = classes_for(["medium-boom"])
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


def test_a_spacecraft_gives_one_class_per_phase() -> None:
    classes = classes_for(["galileo-like"])
    assert [c.name for c in classes] == ["galileo-like/science", "galileo-like/orbit-insertion"]
    assert all(c.true_alarms == ("DAMPER_STALLED",) for c in classes)  # the preset's hinge is sticky


def test_evaluate_command_prints_the_card_and_writes_the_runs(tmp_path, capsys) -> None:
    out = tmp_path / "runs.json"
    code = main(["evaluate", "fast-decay", "--seeds", "1", "--noise", "1e-4", "--jobs", "1", "--strict"])
    assert code == 0
    text = capsys.readouterr().out
    assert "| fast-decay | 0.0001 | 1 |" in text and "FAIL" not in text
    assert (
        main(["evaluate", "fast-decay", "--seeds", "1", "--noise", "0", "--jobs", "1", "--json", str(out)])
        == 0
    )
    runs = json.loads(out.read_text())
    assert len(runs) == 1 and runs[0]["cls"] == "fast-decay" and runs[0]["noise"] == 0.0


def test_evaluate_names_what_it_can_run_when_given_nonsense(capsys) -> None:
    assert main(["evaluate", "no-such-class"]) == 2
    err = capsys.readouterr().err
    assert "not a built-in class (medium-boom" in err and "galileo-like" in err and "stiction" in err
