"""The scorecard: the monitor run over scenario classes x gyro noise x seeds, scored against the
exact analysis and the simulator's truth.

May import: nutmon.service.monitor, nutmon.sim, nutmon.schemas.
"""

from nutmon.service.evaluate.classes import ALARMS, CLASSES, NOISE_LEVELS, STARTS, CaseClass, classes_for
from nutmon.service.evaluate.honesty import Honesty
from nutmon.service.evaluate.runs import CaseScore, Truth, run_case
from nutmon.service.evaluate.table import (
    COVERAGE_BAR,
    ClassSummary,
    coverage_upper_bound,
    honesty_text,
    summarise,
    verdict,
)

__all__ = [
    "ALARMS",
    "CLASSES",
    "COVERAGE_BAR",
    "NOISE_LEVELS",
    "STARTS",
    "CaseClass",
    "CaseScore",
    "ClassSummary",
    "Honesty",
    "Truth",
    "classes_for",
    "coverage_upper_bound",
    "honesty_text",
    "run_case",
    "summarise",
    "verdict",
]
