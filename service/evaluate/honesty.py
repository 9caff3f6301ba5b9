"""Whether a run's monitor said only what was true: restarts that something explains, derived fields
only where their condition holds, no alarm flapping, the residual alarm as `nutmon predict` judges it,
and past the boundary a growth time that holds to the end.

Each condition comes from the scenario (its events, its spacecraft) and the exact analysis, never from
the monitor's own verdicts."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from nutmon.schemas.messages import Estimate, EventMessage
from nutmon.schemas.types import EventState, FitState
from nutmon.sim.analysis import theory
from nutmon.sim.files.scenario import Scenario

__all__ = ["RESIDUAL_MARGIN", "Honesty", "honesty"]

# the residual alarm is judged against `nutmon predict`'s verdict only where the prediction is this share
# clear of the requirement (Eq. 44 is the residual at which the hinge sticks; stick-slip leaves the
# measured cone a few per cent either side of it)
RESIDUAL_MARGIN = 0.1
_TORQUES = ("torque", "burn")  # events that change the constant torque (a new wobble)
_FLAPPING = (
    "DAMPER_STALLED",
    "TAU_INCONSISTENT",
    "NUTATION_GROWING",
    "WOBBLE_DIVERGING",
    "RESIDUAL_NUTATION_HIGH",
)


@dataclass(frozen=True)
class Honesty:
    """unexplained_restarts: estimator restarts that no scenario event explains (by reason); outside:
    estimates carrying a derived field where its condition does not hold (by field: zeta_from_wobble
    without a torque acting, growth_time on a stable spacecraft); flaps: alarms raised again within a
    nutation period of clearing (by name); residual_disagrees: the residual alarm raised where `nutmon
    predict` passes the requirement or not raised where it fails (None: not judged); residual_per_stall:
    its raises beyond one per stall; diverging_without_data: estimates after the divergence's raise that
    say not_enough_data; growth_final_error: past the boundary, the relative error of the last growth
    time while the hinge is within 5 deg (None if the divergence was raised after that)."""

    unexplained_restarts: dict[str, int] = field(default_factory=dict)
    outside: dict[str, int] = field(default_factory=dict)
    flaps: dict[str, int] = field(default_factory=dict)
    residual_disagrees: bool | None = None
    residual_per_stall: int = 0
    diverging_without_data: int = 0
    growth_final_error: float | None = None

    @property
    def failures(self) -> int:
        """Everything here that is wrong, counted once per occurrence."""
        return (
            sum(self.unexplained_restarts.values())
            + sum(self.outside.values())
            + sum(self.flaps.values())
            + bool(self.residual_disagrees)
            + self.residual_per_stall
            + self.diverging_without_data
        )


def honesty(
    sc: Scenario,
    stable: bool,
    period: float,
    growth_truth: tuple[float, float],
    spin_changes: int,
    estimates: list[Estimate],
    events: list[EventMessage],
) -> Honesty:
    """Score one run (see `Honesty`): its scenario, whether the spacecraft is stable (exact analysis),
    the nutation period (s), the divergence's true e-folding time (s; nan if none) and until when (s) the
    linear analysis holds it (the hinge within 5 deg), and how often the true spin rate (w_z over a
    nutation period) moved by the monitor's restart threshold (a large nutation's decay raises it)."""
    torque_from = min((e.t for e in sc.events if e.kind in _TORQUES), default=math.inf)
    outside = {
        "zeta_from_wobble": sum(1 for e in estimates if e.zeta_from_wobble is not None and e.t < torque_from),
        "growth_time": sum(1 for e in estimates if e.growth_time is not None) if stable else 0,
    }
    diverging_at = next(
        (ev.t for ev in events if ev.name == "WOBBLE_DIVERGING" and ev.state == EventState.RAISED), math.inf
    )
    growth_time, linear_end = growth_truth
    growth = [
        e.growth_time for e in estimates if diverging_at < e.t <= linear_end and e.growth_time is not None
    ]
    return Honesty(
        unexplained_restarts=_unexplained_restarts(sc, events, spin_changes),
        outside={k: v for k, v in outside.items() if v},
        flaps=_flaps(events, period),
        residual_disagrees=_residual_disagrees(sc, events),
        residual_per_stall=_residual_per_stall(events),
        diverging_without_data=sum(
            1 for e in estimates if e.t > diverging_at and e.state == FitState.NOT_ENOUGH_DATA
        ),
        growth_final_error=growth[-1] / growth_time - 1 if growth and math.isfinite(growth_time) else None,
    )


def _unexplained_restarts(sc: Scenario, events: list[EventMessage], spin_changes: int) -> dict[str, int]:
    """Restarts per reason beyond what the scenario explains: a wobble step per change of a constant
    torque (an event's start and its end), a spring or lockout change per such event, a spin change per
    spin event (one per its start and end) or true spin change, a hinge change per mid-run hinge fault,
    a damper moving again only on a hinge
    with stiction or a lockout; the first telemetry always. On a hinge with stiction a wobble step is
    also true without a torque: a hinge that sticks at a new angle holds the boom displaced, and the
    wobble with it."""
    changes = {
        "wobble step": sum(1 + (e.duration is not None) for e in sc.events if e.kind in _TORQUES),
        "spring or lockout change": sum(1 for e in sc.events if e.kind in ("spring", "lockout")),
        "spin rate change": spin_changes
        + sum(1 + (e.duration is not None) for e in sc.events if e.kind == "spin"),
        "the hinge changed": sum(1 for e in sc.events if e.kind == "hinge_fault" and e.t > 0),
    }
    sticky = sc.spacecraft.hinge.stiction_torque > 0 or any(e.kind == "lockout" for e in sc.events)
    seen: dict[str, int] = {}
    for ev in events:
        if ev.name != "ESTIMATOR_RESTARTED":
            continue
        reason = ev.values.reason  # type: ignore[union-attr]
        key = next((k for k in changes if reason.startswith(k)), reason)
        seen[key] = seen.get(key, 0) + 1
    out = {}
    for key, n in seen.items():
        if key in ("first telemetry", "telemetry sequence resynchronised"):
            continue
        allowed = n if sticky and key in ("damper moving again", "wobble step") else changes.get(key, 0)
        if n > allowed:
            out[key] = n - allowed
    return out


def _flaps(events: list[EventMessage], period: float) -> dict[str, int]:
    """Raises of an alarm within a nutation period (s) of its last clear."""
    cleared: dict[str, float] = {}
    out: dict[str, int] = {}
    for ev in events:
        if ev.name not in _FLAPPING:
            continue
        if ev.state == EventState.CLEARED:
            cleared[ev.name] = ev.t
        elif ev.state == EventState.RAISED and ev.t - cleared.get(ev.name, -math.inf) < period:
            out[ev.name] = out.get(ev.name, 0) + 1
    return out


def _residual_disagrees(sc: Scenario, events: list[EventMessage]) -> bool | None:
    """Whether the residual alarm disagrees with `nutmon predict`'s verdict on the requirement (the
    stiction residual as a cone half-angle, Eq. 44 times the axis ratio): None where the damper never
    stalled, or the prediction is within RESIDUAL_MARGIN of the requirement."""
    craft = sc.spacecraft
    if craft.hinge.stiction_torque <= 0 or not any(
        ev.name == "DAMPER_STALLED" and ev.state == EventState.RAISED for ev in events
    ):
        return None
    predicted = float(
        theory.residual_nutation_cone(
            craft.mass_properties, sc.initial.spin_rate, craft.hinge.stiction_torque
        )
    )
    required = craft.requirements.max_residual_nutation
    if abs(predicted / required - 1) < RESIDUAL_MARGIN:
        return None
    raised = any(ev.name == "RESIDUAL_NUTATION_HIGH" and ev.state == EventState.RAISED for ev in events)
    return raised != (predicted > required)


def _residual_per_stall(events: list[EventMessage]) -> int:
    """Raises of the residual alarm beyond one per stall (a DAMPER_STALLED raise)."""
    stalls = raises = 0
    for ev in events:
        if ev.state != EventState.RAISED:
            continue
        stalls += ev.name == "DAMPER_STALLED"
        raises += ev.name == "RESIDUAL_NUTATION_HIGH"
    return max(raises - stalls, 0)
