"""Flight-software style events: ids, severities (after F Prime), persistence and hysteresis.

A `Condition` is raised after `raise_after` consecutive true evaluations and cleared after
`clear_after` consecutive false ones, so a marginal quantity does not chatter. One-shot events
(bad message, gap, configuration change) are emitted as they happen.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any


class Severity(StrEnum):
    DIAGNOSTIC = "DIAGNOSTIC"
    ACTIVITY_LO = "ACTIVITY_LO"
    ACTIVITY_HI = "ACTIVITY_HI"
    WARNING_LO = "WARNING_LO"
    WARNING_HI = "WARNING_HI"
    FATAL = "FATAL"


@dataclass(frozen=True)
class EventType:
    id: int
    name: str
    severity: Severity
    text: str  # what it means, for an operator


EVENT_TYPES = {
    e.name: e
    for e in (
        EventType(
            0x100,
            "TAU_INCONSISTENT",
            Severity.WARNING_LO,
            "the measured decay time constant's 95 % interval excludes the predicted (exact) tau",
        ),
        EventType(
            0x101,
            "NUTATION_GROWING",
            Severity.WARNING_HI,
            "the nutation grows (negative damping): the damper is destabilising",
        ),
        EventType(
            0x102,
            "WOBBLE_DIVERGING",
            Severity.FATAL,
            "the wobble (beta and w_y mean) drifts away exponentially: static divergence past the "
            "stability boundary",
        ),
        EventType(
            0x103,
            "STABILITY_MARGIN_LOW",
            Severity.WARNING_LO,
            "predicted margin 1 - zeta - J0/(C-B) (Eq. 39) below its threshold",
        ),
        EventType(
            0x104,
            "STABILITY_MARGIN_GONE",
            Severity.FATAL,
            "predicted margin <= 0: Eq. 39 fails at this spin rate and spring",
        ),
        EventType(
            0x105,
            "DAMPER_STALLED",
            Severity.WARNING_LO,
            "the hinge does not move (stiction or lockout) while nutation remains",
        ),
        EventType(
            0x106,
            "RESIDUAL_NUTATION_HIGH",
            Severity.WARNING_LO,
            "the nutation left with the damper stalled is above the requirement",
        ),
        EventType(
            0x200, "TELEMETRY_STALE", Severity.WARNING_HI, "no telemetry for longer than the stale limit"
        ),
        EventType(
            0x201, "SEQUENCE_GAP", Severity.WARNING_LO, "telemetry samples are missing (sequence jump)"
        ),
        EventType(
            0x202,
            "SEQUENCE_REPEATED",
            Severity.WARNING_LO,
            "a telemetry sample came again or out of order; it was dropped",
        ),
        EventType(
            0x203,
            "TIME_BACKWARDS",
            Severity.WARNING_LO,
            "a telemetry time stamp went backwards; the sample was dropped",
        ),
        EventType(
            0x204,
            "BAD_MESSAGE",
            Severity.WARNING_LO,
            "a message could not be used (malformed, schema violation, non-finite or absurd values)",
        ),
        EventType(
            0x205,
            "UNKNOWN_SPACECRAFT",
            Severity.WARNING_LO,
            "telemetry for a spacecraft without a configuration; held until one arrives",
        ),
        EventType(
            0x300,
            "CONFIGURATION_CHANGED",
            Severity.ACTIVITY_HI,
            "spring, lockout or spacecraft description changed: predictions re-baselined",
        ),
        EventType(
            0x301,
            "ESTIMATOR_RESTARTED",
            Severity.ACTIVITY_LO,
            "the estimators restarted (spin rate, spring or lockout change, or a wobble step)",
        ),
    )
}


@dataclass(frozen=True)
class Event:
    """One emitted event: raised, cleared, or a one-shot report, at message time t (s)."""

    t: float
    type: EventType
    state: str  # "raised" | "cleared" | "report"
    message: str
    values: dict[str, Any]

    def as_dict(self, craft: str, seq: int) -> dict[str, Any]:
        return {
            "craft": craft,
            "t": self.t,
            "seq": seq,
            "id": self.type.id,
            "name": self.type.name,
            "severity": self.type.severity.value,
            "state": self.state,
            "text": self.message,
            "values": self.values,
        }


@dataclass
class Condition:
    """Persistence and hysteresis for one raise/clear event."""

    name: str
    raise_after: int = 3
    clear_after: int = 5
    active: bool = False
    _true_run: int = 0
    _false_run: int = 0
    raised_count: int = field(default=0)

    def update(self, t: float, condition: bool, message: str, values: dict[str, Any]) -> Event | None:
        """Feed one evaluation; returns the event when the state changes."""
        if condition:
            self._true_run += 1
            self._false_run = 0
            if not self.active and self._true_run >= self.raise_after:
                self.active = True
                self.raised_count += 1
                return Event(t, EVENT_TYPES[self.name], "raised", message, values)
        else:
            self._false_run += 1
            self._true_run = 0
            if self.active and self._false_run >= self.clear_after:
                self.active = False
                return Event(t, EVENT_TYPES[self.name], "cleared", message, values)
        return None

    def reset(self) -> None:
        self._true_run = self._false_run = 0


def report(t: float, name: str, message: str, values: dict[str, Any] | None = None) -> Event:
    """A one-shot event."""
    return Event(t, EVENT_TYPES[name], "report", message, values or {})
