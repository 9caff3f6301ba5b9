"""Flight-software style events, each declared once: id, name, severity, text, typed values, persistence.

As F Prime declares a component's events, `EVENTS` is the one table: an `EventType` names the event's
id and severity, says what it means for an operator, gives the struct its values are built from, and,
for a raise/clear condition, its persistence (raised after `raise_after` consecutive true evaluations,
cleared after `clear_after` false ones, so a marginal quantity does not chatter). One-shot events
(bad message, gap, configuration change) have no persistence and are emitted as they happen.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import msgspec
from msgspec import UNSET, UnsetType

from nutmon.schemas.codec import to_builtins
from nutmon.schemas.messages import EventMessage, EventState, Severity

__all__ = [
    "EVENTS",
    "Condition",
    "Event",
    "EventType",
    "Persistence",
    "Severity",
    "event_line",
    "report",
]

Opt = float | None


class _Values(msgspec.Struct, frozen=True):
    """Base of the typed values of an event; UNSET fields are left out of the message."""


class TauInconsistentValues(_Values):
    tau: Opt  # s, measured
    tau_lo: Opt  # s, 95 % interval
    tau_hi: Opt
    tau_predicted: Opt  # s, exact (Eqs. 7-9)


class NutationGrowingValues(_Values):
    growth_time: Opt  # s, e-folding time
    decay_rate: Opt  # 1/s, alpha (< 0)


class WobbleDivergingValues(_Values):
    beta_mean: float | UnsetType = UNSET  # rad
    w_y_mean: float | UnsetType = UNSET  # rad/s
    growth_time: Opt | UnsetType = UNSET  # s


class MarginValues(_Values):
    stability_margin: Opt  # Eq. 39
    zeta: Opt  # Eq. 40
    spin_rate: Opt  # rad/s
    K: float  # N m/rad
    regime: str


class DamperStalledValues(_Values):
    reason: str  # "lockout" | "stiction"
    nutation_angle: Opt  # rad, the nutation angle measured (the estimate's definition)
    beta_ratio: Opt  # hinge motion / Eq. 11's forced response


class ResidualNutationValues(_Values):
    residual_nutation: Opt  # rad
    requirement: float  # rad


class StaleValues(_Values):
    silent_s: float  # wall s
    limit_s: float


class GapValues(_Values):
    missing: int
    from_seq: int
    to_seq: int


class RepeatedValues(_Values):
    seq: int
    last_seq: int
    suppressed: int = 0  # like reports held back since the last one (throttle)


class BackwardsValues(_Values):
    t: float  # s
    last_t: float
    suppressed: int = 0


class ReasonValues(_Values):
    reason: str


class CraftValues(_Values):
    craft: str


class ResyncValues(_Values):
    reason: str
    seq: int
    last_seq: int | None
    run: str | None


class ConfigurationValues(_Values):
    spring: str | UnsetType = UNSET
    locked: bool | UnsetType = UNSET
    K: float | UnsetType = UNSET  # N m/rad
    spin_rate: float | UnsetType = UNSET  # rad/s


@dataclass(frozen=True)
class Persistence:
    """Consecutive evaluations (one per estimate) to raise and to clear."""

    raise_after: int
    clear_after: int


@dataclass(frozen=True)
class EventType:
    id: int
    name: str
    severity: Severity
    text: str  # what it means, for an operator
    values: type[_Values]
    persistence: Persistence | None = None  # None: a one-shot report


EVENTS: dict[str, EventType] = {
    e.name: e
    for e in (
        EventType(
            0x100,
            "TAU_INCONSISTENT",
            Severity.WARNING_LO,
            "the measured decay time constant's 95 % interval excludes the predicted (exact) tau",
            TauInconsistentValues,
            Persistence(5, 5),
        ),
        EventType(
            0x101,
            "NUTATION_GROWING",
            Severity.WARNING_HI,
            "the nutation grows (negative damping): the damper is destabilising",
            NutationGrowingValues,
            # raise_after is lengthened to a nutation period by the monitor (a nutation that a torque
            # step starts from rest looks like growth until the wobble-step check catches the step)
            Persistence(3, 5),
        ),
        EventType(
            0x102,
            "WOBBLE_DIVERGING",
            Severity.FATAL,
            "the wobble (beta and w_y mean) drifts away exponentially: static divergence past the "
            "stability boundary",
            WobbleDivergingValues,
            Persistence(2, 10),
        ),
        EventType(
            0x103,
            "STABILITY_MARGIN_LOW",
            Severity.WARNING_LO,
            "predicted margin 1 - zeta - J0/(C-B) (Eq. 39) below its threshold",
            MarginValues,
            Persistence(1, 1),
        ),
        EventType(
            0x104,
            "STABILITY_MARGIN_GONE",
            Severity.FATAL,
            "predicted margin <= 0: Eq. 39 fails at this spin rate and spring",
            MarginValues,
            Persistence(1, 1),
        ),
        EventType(
            0x105,
            "DAMPER_STALLED",
            Severity.WARNING_LO,
            "the hinge does not move (stiction or lockout) while nutation remains",
            DamperStalledValues,
            Persistence(3, 3),
        ),
        EventType(
            0x106,
            "RESIDUAL_NUTATION_HIGH",
            Severity.WARNING_LO,
            "the nutation left with the damper stalled is above the requirement",
            ResidualNutationValues,
            Persistence(5, 5),
        ),
        EventType(
            0x200,
            "TELEMETRY_STALE",
            Severity.WARNING_HI,
            "no telemetry for longer than the stale limit",
            StaleValues,
            Persistence(1, 1),
        ),
        EventType(
            0x201,
            "SEQUENCE_GAP",
            Severity.WARNING_LO,
            "telemetry samples are missing (sequence jump)",
            GapValues,
        ),
        EventType(
            0x202,
            "SEQUENCE_REPEATED",
            Severity.WARNING_LO,
            "a telemetry sample came again or out of order; it was dropped",
            RepeatedValues,
        ),
        EventType(
            0x203,
            "TIME_BACKWARDS",
            Severity.WARNING_LO,
            "a telemetry time stamp went backwards; the sample was dropped",
            BackwardsValues,
        ),
        EventType(
            0x204,
            "BAD_MESSAGE",
            Severity.WARNING_LO,
            "a message could not be used (malformed, schema violation, non-finite or absurd values)",
            ReasonValues,
        ),
        EventType(
            0x205,
            "UNKNOWN_SPACECRAFT",
            Severity.WARNING_LO,
            "telemetry for a spacecraft without a configuration; held until one arrives",
            CraftValues,
        ),
        EventType(
            0x206,
            "SEQUENCE_RESYNCED",
            Severity.ACTIVITY_HI,
            "the telemetry sequence started again (a new run id, or consistent samples after repeated or "
            "backward ones): tracking resynchronised and the estimators restarted",
            ResyncValues,
        ),
        EventType(
            0x300,
            "CONFIGURATION_CHANGED",
            Severity.ACTIVITY_HI,
            "spring, lockout or spacecraft description changed: predictions re-baselined",
            ConfigurationValues,
        ),
        EventType(
            0x301,
            "ESTIMATOR_RESTARTED",
            Severity.ACTIVITY_LO,
            "the estimators restarted (spin rate, spring or lockout change, or a wobble step)",
            ReasonValues,
        ),
    )
}


@dataclass(frozen=True)
class Event:
    """One emitted event: raised, cleared, or a one-shot report, at message time t (s)."""

    t: float
    type: EventType
    state: EventState
    message: str
    values: _Values

    def __post_init__(self) -> None:
        if not isinstance(self.values, self.type.values):
            raise TypeError(f"{self.type.name} takes {self.type.values.__name__}, not {self.values!r}")

    def as_message(self, craft: str, seq: int) -> EventMessage:
        return EventMessage(
            craft=craft,
            t=self.t,
            seq=seq,
            id=self.type.id,
            name=self.type.name,
            severity=self.type.severity,
            state=self.state,
            text=self.message,
            values=to_builtins(self.values),
        )


class Condition:
    """Persistence and hysteresis for one raise/clear event of `EVENTS`."""

    def __init__(self, name: str, raise_after: int | None = None) -> None:
        self.type = EVENTS[name]
        persistence = self.type.persistence
        if persistence is None:
            raise ValueError(f"{name} is a one-shot event, not a condition")
        self.raise_after = raise_after if raise_after is not None else persistence.raise_after
        self.clear_after = persistence.clear_after
        self.active = False
        self._true_run = 0
        self._false_run = 0

    @property
    def name(self) -> str:
        return self.type.name

    def update(
        self, t: float, condition: bool | None, describe: Callable[[], tuple[str, _Values]]
    ) -> Event | None:
        """Feed one evaluation; returns the event when the state changes. None: unknown (the evidence is
        too weak either way): it neither raises nor clears, and leaves both counts as they are, so a
        condition clears only on evidence that it ended, never because the evidence got weaker.
        describe: the event's (text, values), called only when there is an event (conditions are
        evaluated every estimate; their text and values are needed at a change only)."""
        if condition is None:
            return None
        if condition:
            self._true_run += 1
            self._false_run = 0
            if not self.active and self._true_run >= self.raise_after:
                self.active = True
                return Event(t, self.type, EventState.RAISED, *describe())
        else:
            self._false_run += 1
            self._true_run = 0
            if self.active and self._false_run >= self.clear_after:
                self.active = False
                return Event(t, self.type, EventState.CLEARED, *describe())
        return None

    def reset(self) -> None:
        self._true_run = self._false_run = 0


def report(t: float, name: str, message: str, values: _Values) -> Event:
    """A one-shot event."""
    return Event(t, EVENTS[name], EventState.REPORT, message, values)


def event_line(event: EventMessage | dict[str, Any]) -> str:
    """The one-line form of an event for an operator's log: `craft t=12.3 SEVERITY NAME state: text`."""
    e = event if isinstance(event, EventMessage) else msgspec.convert(event, EventMessage)
    return f"{e.craft} t={e.t:.1f} {e.severity} {e.name} {e.state}: {e.text}"
