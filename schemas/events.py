"""The monitor's events, each declared once: id, name, severity, meaning, typed values, text, persistence.

As F Prime declares a component's events, every event is one `EventType` constant of this module: its
id and severity, what it means for an operator, the struct its values are (`values`), how its text
reads (`text`, from the values and the state: the text is never composed where the event is raised),
and for a raise/clear condition its persistence (raised after `raise_after` consecutive true
evaluations, cleared after `clear_after` false ones, so a marginal quantity does not chatter).
One-shot events (bad message, gap, configuration change) have no persistence.

Raising goes through the constants (`ESTIMATOR_RESTARTED.report(t, ReasonValues(...))` in the monitor),
so a misspelt event is a NameError at import and a wrong values struct a TypeError, not a KeyError at
run time. The event message of each is its own struct (`EVENT_MESSAGES[name]`: an `EventMessage` whose
`values` is that event's struct), and the generated schema (`event.schema.json`) says so: `values` is
a union tagged by `name`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, TypeVar

import msgspec
from msgspec import UNSET, UnsetType

from nutmon.schemas.messages import EventMessage, EventValues
from nutmon.schemas.types import EventState, Severity

__all__ = [
    "BAD_MESSAGE",
    "CONFIGURATION_CHANGED",
    "DAMPER_DEGRADED",
    "DAMPER_STALLED",
    "ESTIMATOR_RESTARTED",
    "EVENTS",
    "EVENT_MESSAGES",
    "MEASURED_MARGIN_LOW",
    "NUTATION_GROWING",
    "RESIDUAL_NUTATION_HIGH",
    "SEQUENCE_GAP",
    "SEQUENCE_REPEATED",
    "SEQUENCE_RESYNCED",
    "SPRING_MISMATCH",
    "STABILITY_MARGIN_GONE",
    "STABILITY_MARGIN_LOW",
    "TAU_INCONSISTENT",
    "TELEMETRY_STALE",
    "TIME_BACKWARDS",
    "UNKNOWN_SPACECRAFT",
    "WOBBLE_DIVERGING",
    "BackwardsValues",
    "ConfigurationValues",
    "CraftValues",
    "DamperStalledValues",
    "DamperValues",
    "EventType",
    "GapValues",
    "MarginValues",
    "MeasuredMarginValues",
    "NutationGrowingValues",
    "Persistence",
    "ReasonValues",
    "RepeatedValues",
    "ResidualNutationValues",
    "ResyncValues",
    "SpringValues",
    "StaleValues",
    "TauInconsistentValues",
    "WobbleDivergingValues",
]

Opt = float | None


# --- the values of each event (SI units; UNSET fields are left out of the message) --------------------


class TauInconsistentValues(EventValues):
    """The measured tau (s) and its 95 % interval against the exact prediction of Eqs. 7-9 (s)."""

    tau: Opt
    tau_lo: Opt
    tau_hi: Opt
    tau_predicted: Opt


class NutationGrowingValues(EventValues):
    """The nutation's e-folding time (s) and its decay rate alpha (1/s, < 0)."""

    growth_time: Opt
    decay_rate: Opt


class WobbleDivergingValues(EventValues):
    """The hinge angle's mean (rad) and w_y's (rad/s) now, and the divergence's e-folding time (s)."""

    beta_mean: float | UnsetType = UNSET
    w_y_mean: float | UnsetType = UNSET
    growth_time: Opt | UnsetType = UNSET


class MarginValues(EventValues):
    """The predicted margin 1 - zeta - J0/(C-B) (Eq. 39), zeta (Eq. 40), the spin rate (rad/s), the
    spring (N m/rad) and the exact regime."""

    stability_margin: Opt
    zeta: Opt
    spin_rate: Opt
    K: float
    regime: str


class DamperValues(EventValues):
    """The identified dashpot constant b with its 95 % interval against the design value, N m s/rad."""

    b: Opt
    b_lo: Opt
    b_hi: Opt
    b_design: float


class SpringValues(EventValues):
    """The identified spring constant K with its 95 % interval, the design K of the setting in effect
    and of the other setting (N m/rad), and that setting's name."""

    K: Opt
    K_lo: Opt
    K_hi: Opt
    K_design: float
    K_other: float
    setting: str


class MeasuredMarginValues(EventValues):
    """The stability margin of Eq. 39 with the identified K, its 95 % interval, and the predicted one."""

    margin: Opt
    margin_lo: Opt
    margin_hi: Opt
    margin_predicted: Opt


class DamperStalledValues(EventValues):
    """Why ("lockout" or "stiction"), the nutation angle measured (rad) and the hinge's motion over
    Eq. 11's forced response."""

    reason: str
    nutation_angle: Opt
    beta_ratio: Opt


class ResidualNutationValues(EventValues):
    """The nutation left with the damper stalled (rad, the cone's half-angle, with its 1-sigma) and the
    requirement (rad, on the same cone); `reason` of a clear: the damper moves again (`damper_moving`)."""

    residual_nutation: Opt
    requirement: float
    residual_nutation_sigma: Opt = None
    reason: str | None = None


class StaleValues(EventValues):
    """Wall seconds without telemetry, and the limit."""

    silent_s: float
    limit_s: float


class GapValues(EventValues):
    """How many samples are missing, and the first and last missing sequence numbers."""

    missing: int
    from_seq: int
    to_seq: int


class RepeatedValues(EventValues):
    """The sample's seq after the last one taken; `suppressed`: like reports held back since the last."""

    seq: int
    last_seq: int
    suppressed: int = 0


class BackwardsValues(EventValues):
    """The sample's time (s) after the last one taken; `suppressed` as for a repeat."""

    t: float
    last_t: float
    suppressed: int = 0


class ReasonValues(EventValues):
    """Why, in words."""

    reason: str


class CraftValues(EventValues):
    """The spacecraft id the telemetry named."""

    craft: str


class ResyncValues(EventValues):
    """Why the sequence was resynchronised, at which seq, after which, and the run id."""

    reason: str
    seq: int
    last_seq: int | None
    run: str | None


ConfigurationChange = str  # one of CONFIGURATION_REASONS


class ConfigurationValues(EventValues):
    """What changed (`reason`, one of CONFIGURATION_REASONS) and the new hinge state or spin rate:
    spring, locked, K (N m/rad), spin_rate (rad/s); for a hinge change the state before it too."""

    reason: ConfigurationChange
    spring: str | UnsetType = UNSET
    locked: bool | UnsetType = UNSET
    K: float | UnsetType = UNSET
    spin_rate: float | UnsetType = UNSET
    previous_spring: str | UnsetType = UNSET
    previous_locked: bool | UnsetType = UNSET


# the reasons of CONFIGURATION_CHANGED and the text of each
CONFIGURATION_REASONS: dict[str, Callable[[ConfigurationValues], str]] = {
    "received": lambda v: "configuration received",
    "description_changed": lambda v: "spacecraft description changed",
    "file_description_kept": lambda v: (
        "the bus's spacecraft description differs from --spacecraft-file's: the file's is kept"
    ),
    "hinge": lambda v: (
        f"hinge {v.previous_spring}{' locked' if v.previous_locked else ''} -> "
        f"{v.spring}{' locked' if v.locked else ''}: predictions re-baselined"
    ),
    "spin": lambda v: f"spin rate now {v.spin_rate:.5g} rad/s: re-baselined",
    "spin_diverging": lambda v: f"spin rate now {v.spin_rate:.5g} rad/s (diverging): re-predicted",
}


# --- the declaration -----------------------------------------------------------------------------------

V = TypeVar("V", bound=EventValues)


@dataclass(frozen=True)
class Persistence:
    """Consecutive evaluations (one per estimate) to raise and to clear."""

    raise_after: int
    clear_after: int


@dataclass(frozen=True, eq=False)  # one object per event: compared and hashed by identity
class EventType(Generic[V]):
    """One event: `text(values, state)` is its message text; `persistence` None makes it a one-shot
    report."""

    id: int
    name: str
    severity: Severity
    meaning: str  # what it means, for an operator
    values: type[V]
    text: Callable[[V, EventState], str]
    persistence: Persistence | None = None


def _deg(rad: float | None) -> float:
    return math.degrees(rad or 0.0)


def _or(x: float | None, default: float) -> float:
    return default if x is None else x


TAU_INCONSISTENT: EventType[TauInconsistentValues] = EventType(
    0x100,
    "TAU_INCONSISTENT",
    Severity.WARNING_LO,
    "the measured decay time constant differs from the predicted (exact) tau by more than 3 sigma (its "
    "own and the prediction's 2 %)",
    TauInconsistentValues,
    lambda v, _: (
        f"measured tau {_or(v.tau, math.inf):.4g} s, 95 % [{v.tau_lo or 0:.4g}, "
        f"{_or(v.tau_hi, math.inf):.4g}] s vs predicted {_or(v.tau_predicted, math.nan):.4g} s"
    ),
    Persistence(5, 5),
)
NUTATION_GROWING: EventType[NutationGrowingValues] = EventType(
    0x101,
    "NUTATION_GROWING",
    Severity.WARNING_HI,
    "the nutation grows (negative damping): the damper is destabilising",
    NutationGrowingValues,
    lambda v, _: f"nutation grows, e-folding time {_or(v.growth_time, math.inf):.4g} s",
    # raise_after is lengthened to a nutation period by the monitor (a nutation that a torque step starts
    # from rest looks like growth until the wobble-step check catches the step)
    Persistence(3, 5),
)
WOBBLE_DIVERGING: EventType[WobbleDivergingValues] = EventType(
    0x102,
    "WOBBLE_DIVERGING",
    Severity.FATAL,
    "the wobble (beta and w_y mean) drifts away exponentially: static divergence past the stability boundary",
    WobbleDivergingValues,
    lambda v, state: (
        f"wobble diverging: beta mean {_deg(v.beta_mean):.3g} deg, e-folding "  # type: ignore[arg-type]
        f"{v.growth_time or 0:.3g} s (static divergence)"
        if state == EventState.RAISED
        else "wobble no longer diverging (the hinge angle settles)"
    ),
    Persistence(2, 10),
)
STABILITY_MARGIN_LOW: EventType[MarginValues] = EventType(
    0x103,
    "STABILITY_MARGIN_LOW",
    Severity.WARNING_LO,
    "predicted margin 1 - zeta - J0/(C-B) (Eq. 39) below its threshold",
    MarginValues,
    lambda v, _: f"predicted stability margin {_or(v.stability_margin, math.nan):.3g} (Eq. 39)",
    Persistence(1, 1),
)
STABILITY_MARGIN_GONE: EventType[MarginValues] = EventType(
    0x104,
    "STABILITY_MARGIN_GONE",
    Severity.FATAL,
    "predicted margin <= 0: Eq. 39 fails at this spin rate and spring",
    MarginValues,
    STABILITY_MARGIN_LOW.text,
    Persistence(1, 1),
)
DAMPER_STALLED: EventType[DamperStalledValues] = EventType(
    0x105,
    "DAMPER_STALLED",
    Severity.WARNING_LO,
    "the hinge does not move (stiction or lockout) while nutation remains",
    DamperStalledValues,
    lambda v, _: f"damper stalled ({v.reason}) with {_deg(v.nutation_angle):.3g} deg of nutation",
    Persistence(3, 3),
)
RESIDUAL_NUTATION_HIGH: EventType[ResidualNutationValues] = EventType(
    0x106,
    "RESIDUAL_NUTATION_HIGH",
    Severity.WARNING_LO,
    "the nutation left with the damper stalled is significantly above the requirement (the cone's "
    "half-angle, as nutmon predict judges it); latched for the stall: it clears when the damper moves",
    ResidualNutationValues,
    lambda v, state: (
        f"residual nutation {_deg(v.residual_nutation):.3g} deg > requirement {_deg(v.requirement):.3g} deg "
        "(damper stalled)"
        if state == EventState.RAISED
        else f"damper moving again: residual nutation {_deg(v.residual_nutation):.3g} deg, requirement "
        f"{_deg(v.requirement):.3g} deg"
    ),
    Persistence(5, 1),
)
DAMPER_DEGRADED: EventType[DamperValues] = EventType(
    0x107,
    "DAMPER_DEGRADED",
    Severity.WARNING_LO,
    "the dashpot identified from the nutation is off its design value: its 95 % interval lies beyond the "
    "design b by more than the damper tolerance (a fluid leak, a cold or a clogged dashpot)",
    DamperValues,
    lambda v, state: (
        f"dashpot b {_or(v.b, math.nan):.4g} N m s/rad, 95 % [{_or(v.b_lo, math.nan):.4g}, "
        f"{_or(v.b_hi, math.nan):.4g}], design {v.b_design:.4g}"
        if state == EventState.RAISED
        else f"dashpot b {_or(v.b, math.nan):.4g} N m s/rad consistent with its design {v.b_design:.4g}"
    ),
    Persistence(5, 5),
)
SPRING_MISMATCH: EventType[SpringValues] = EventType(
    0x108,
    "SPRING_MISMATCH",
    Severity.WARNING_HI,
    "the spring identified from the nutation is not the commanded setting's: its 95 % interval lies "
    "beyond that setting's design K by more than the spring tolerance (a stiffened or softened spring, "
    "or a two-position spring that did not move when commanded)",
    SpringValues,
    lambda v, state: (
        f"spring K {_or(v.K, math.nan):.4g} N m/rad, 95 % [{_or(v.K_lo, math.nan):.4g}, "
        f"{_or(v.K_hi, math.nan):.4g}], the {v.setting} setting's design {v.K_design:.4g}"
        + (
            f": it reads as the other setting ({v.K_other:.4g})"
            if v.K_lo is not None and v.K_hi is not None and v.K_lo <= v.K_other <= v.K_hi
            else ""
        )
        if state == EventState.RAISED
        else f"spring K {_or(v.K, math.nan):.4g} N m/rad consistent with the {v.setting} setting"
    ),
    Persistence(5, 5),
)
MEASURED_MARGIN_LOW: EventType[MeasuredMarginValues] = EventType(
    0x109,
    "MEASURED_MARGIN_LOW",
    Severity.WARNING_LO,
    "the stability margin with the identified K (Eq. 39) is below the warning threshold: even its 95 % "
    "interval's upper end (the hinge as it is, not as designed)",
    MeasuredMarginValues,
    lambda v, _: (
        f"measured stability margin {_or(v.margin, math.nan):.3g}, 95 % [{_or(v.margin_lo, math.nan):.3g}, "
        f"{_or(v.margin_hi, math.nan):.3g}] (predicted {_or(v.margin_predicted, math.nan):.3g})"
    ),
    Persistence(5, 5),
)
TELEMETRY_STALE: EventType[StaleValues] = EventType(
    0x200,
    "TELEMETRY_STALE",
    Severity.WARNING_HI,
    "no telemetry for longer than the stale limit",
    StaleValues,
    lambda v, _: f"no telemetry for {v.silent_s:.1f} s (wall)",
    Persistence(1, 1),
)


def _more(n: int) -> str:
    return f" ({n} more since the last report)" if n else ""


SEQUENCE_GAP: EventType[GapValues] = EventType(
    0x201,
    "SEQUENCE_GAP",
    Severity.WARNING_LO,
    "telemetry samples are missing (sequence jump)",
    GapValues,
    lambda v, _: f"{v.missing} sample(s) missing before {v.to_seq + 1}",
)
SEQUENCE_REPEATED: EventType[RepeatedValues] = EventType(
    0x202,
    "SEQUENCE_REPEATED",
    Severity.WARNING_LO,
    "a telemetry sample came again or out of order; it was dropped",
    RepeatedValues,
    lambda v, _: f"sample {v.seq} after {v.last_seq}: dropped{_more(v.suppressed)}",
)
TIME_BACKWARDS: EventType[BackwardsValues] = EventType(
    0x203,
    "TIME_BACKWARDS",
    Severity.WARNING_LO,
    "a telemetry time stamp went backwards; the sample was dropped",
    BackwardsValues,
    lambda v, _: f"t = {v.t} after {v.last_t}: dropped{_more(v.suppressed)}",
)
BAD_MESSAGE: EventType[ReasonValues] = EventType(
    0x204,
    "BAD_MESSAGE",
    Severity.WARNING_LO,
    "a message could not be used (malformed, schema violation, non-finite or absurd values)",
    ReasonValues,
    lambda v, _: v.reason,
)
UNKNOWN_SPACECRAFT: EventType[CraftValues] = EventType(
    0x205,
    "UNKNOWN_SPACECRAFT",
    Severity.WARNING_LO,
    "telemetry for a spacecraft without a configuration; held until one arrives",
    CraftValues,
    lambda v, _: f"telemetry for {v.craft!r} before its configuration",
)
SEQUENCE_RESYNCED: EventType[ResyncValues] = EventType(
    0x206,
    "SEQUENCE_RESYNCED",
    Severity.ACTIVITY_HI,
    "the telemetry sequence started again (a new run id, or consistent samples after repeated or "
    "backward ones): tracking resynchronised and the estimators restarted",
    ResyncValues,
    lambda v, _: f"telemetry sequence resynchronised at sample {v.seq} ({v.reason}): estimators restarted",
)
CONFIGURATION_CHANGED: EventType[ConfigurationValues] = EventType(
    0x300,
    "CONFIGURATION_CHANGED",
    Severity.ACTIVITY_HI,
    "spring, lockout or spacecraft description changed: predictions re-baselined",
    ConfigurationValues,
    lambda v, _: CONFIGURATION_REASONS[v.reason](v),
)
ESTIMATOR_RESTARTED: EventType[ReasonValues] = EventType(
    0x301,
    "ESTIMATOR_RESTARTED",
    Severity.ACTIVITY_LO,
    "the estimators restarted (spin rate, spring or lockout change, or a wobble step)",
    ReasonValues,
    lambda v, _: f"estimators restarted: {v.reason}",
)

EVENTS: dict[str, EventType] = {
    e.name: e
    for e in (
        TAU_INCONSISTENT,
        NUTATION_GROWING,
        WOBBLE_DIVERGING,
        STABILITY_MARGIN_LOW,
        STABILITY_MARGIN_GONE,
        DAMPER_STALLED,
        RESIDUAL_NUTATION_HIGH,
        DAMPER_DEGRADED,
        SPRING_MISMATCH,
        MEASURED_MARGIN_LOW,
        TELEMETRY_STALE,
        SEQUENCE_GAP,
        SEQUENCE_REPEATED,
        TIME_BACKWARDS,
        BAD_MESSAGE,
        UNKNOWN_SPACECRAFT,
        SEQUENCE_RESYNCED,
        CONFIGURATION_CHANGED,
        ESTIMATOR_RESTARTED,
    )
}

# each event's message: an EventMessage whose values are that event's struct (decoded by name)
EVENT_MESSAGES: dict[str, type[EventMessage]] = {
    name: msgspec.defstruct(
        f"{name.title().replace('_', '')}Event",
        [("values", e.values)],
        bases=(EventMessage,),
        module=__name__,
    )
    for name, e in EVENTS.items()
}
