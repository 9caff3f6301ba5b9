"""The message contract: every message of the bus, once, as a typed struct with its constraints.

The JSON Schema files beside this module (`<name>.schema.json`, the MCAP channel schemas) are generated
from these structs by `schemas/generate.py` and committed; a test fails when they differ. Decoding a
payload into its struct validates it (shape, types, ranges, enums); building a struct is how every node
writes a message. Units are SI and in each field's description.

    Telemetry, Truth, Config              simulator -> bus        nutmon/<craft>/{telemetry,truth,config}
    SpringCommand, LockoutCommand, Ack    operator <-> simulator  nutmon/<craft>/cmd/<name>[/ack]
    Estimate, EventMessage, Housekeeping  monitor -> bus          nutmon/<craft>/monitor/<topic>
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

import msgspec
from msgspec import Meta

from nutmon.schemas.documents import ScenarioDocument, SpacecraftDocument
from nutmon.schemas.types import (
    SEQ_MAX,
    T_MAX,
    CraftId,
    EventState,
    FitState,
    HingeAngle,
    HingeMode,
    IdentificationState,
    MessageTime,
    Model,
    NonNegative,
    OptFloat,
    Quaternion,
    Rate,
    RegimeName,
    RunId,
    Seq,
    Severity,
    Spring,
    Vector3,
)

__all__ = [
    "COMMAND_ID_MAX",
    "MESSAGE_TYPES",
    "Ack",
    "CommandMessage",
    "Config",
    "Counters",
    "Estimate",
    "EventMessage",
    "EventValues",
    "Housekeeping",
    "Identified",
    "LockoutCommand",
    "Predicted",
    "ProcessStats",
    "SpringCommand",
    "Stamp",
    "Telemetry",
    "Truth",
    "WhatIf",
    "Window",
    "Wobble",
]

_STRUCT = {"forbid_unknown_fields": True, "frozen": True}

# --- simulator -> bus --------------------------------------------------------------------------------


class Telemetry(msgspec.Struct, omit_defaults=True, **_STRUCT):
    """One sensor sample from the spacecraft bus, key nutmon/<craft>/telemetry.
    Published per sample by the simulator (or a flight computer)."""

    craft: CraftId
    t: Annotated[
        float, Meta(ge=0.0, le=T_MAX, description="Message time of the sample, s since the start of the run.")
    ]
    seq: Annotated[int, Meta(ge=0, le=SEQ_MAX, description="Sample number, +1 per sample; a jump is a gap.")]
    rates: Annotated[
        tuple[Rate, Rate, Rate],
        Meta(
            description="Measured body 1 angular rates [w_x, w_y, w_z] about the body 1 axes, rad/s "
            "(X along the hinge line, Z the spin axis); |w| <= 10 rad/s."
        ),
    ]
    beta: Annotated[
        HingeAngle | None,
        Meta(
            description="Measured hinge angle of the appendage, rad, positive toward +Z1; null where the "
            "telemetry has no hinge channel (an imported archive: the monitor then reads the gyros alone)."
        ),
    ]
    spring: Annotated[Spring, Meta(description="Selected position of the two-position spring.")]
    locked: Annotated[bool, Meta(description="Damper lockout engaged (hinge held rigidly).")]
    run: RunId | None = None


class Truth(msgspec.Struct, **_STRUCT):
    """The true state at a lower rate than telemetry, key nutmon/<craft>/truth.
    Not available from a real spacecraft."""

    craft: CraftId
    t: MessageTime
    seq: Annotated[int, Meta(ge=0, le=SEQ_MAX, description="Truth message number, +1 per message.")]
    model: Annotated[Model, Meta(description="Dynamics model of the run.")]
    quaternion: Annotated[
        Quaternion | None,
        Meta(
            description="Attitude of body 1, scalar-first unit quaternion body -> inertial; null in the "
            "linear model."
        ),
    ]
    rates: Annotated[Vector3, Meta(description="True body 1 rates, rad/s.")]
    beta: Annotated[float, Meta(description="True hinge angle, rad.")]
    beta_rate: Annotated[float, Meta(description="True hinge rate, rad/s.")]
    h_body: Annotated[
        Vector3,
        Meta(description="Angular momentum about the system centre of mass in body 1 axes, kg m^2/s."),
    ]
    h_inertial: Annotated[
        Vector3 | None,
        Meta(description="Angular momentum in inertial axes, kg m^2/s; null in the linear model."),
    ]
    h_norm: Annotated[NonNegative, Meta(description="|H|, kg m^2/s.")]
    energy: Annotated[
        float, Meta(description="Mechanical energy about the system centre of mass (rotation + spring), J.")
    ]
    nutation_angle: Annotated[
        NonNegative, Meta(description="Angle between body 1's Z axis and H, rad (nutation plus wobble).")
    ]
    hinge: Annotated[HingeMode, Meta(description="Hinge state: moving, held by stiction, or locked out.")]
    spring: Spring
    locked: bool


ConfigReason = Literal["start", "spring", "lockout", "query"]


class Config(msgspec.Struct, omit_defaults=True, **_STRUCT):
    """The spacecraft description and run configuration, key
    nutmon/<craft>/config; published on start and on every change, and answered to queries on the same
    key (late joiners)."""

    craft: CraftId
    t: Annotated[
        float, Meta(ge=0.0, le=T_MAX, description="Message time at which this configuration took effect, s.")
    ]
    seq: Annotated[int, Meta(ge=0, le=SEQ_MAX, description="Configuration number, +1 per change.")]
    reason: Annotated[ConfigReason, Meta(description="Why it was published.")]
    spacecraft: Annotated[
        SpacecraftDocument,
        Meta(
            description="The spacecraft description in the TOML format of `nutmon presets` (SI units; "
            "spin rates in rpm, residual nutation in deg)."
        ),
    ]
    scenario: Annotated[
        ScenarioDocument | None,
        Meta(description="The scenario document as run, defaults in place; null for a run built in code."),
    ]
    spring: Annotated[Spring, Meta(description="Selected spring.")]
    locked: Annotated[bool, Meta(description="Damper lockout engaged.")]
    K: Annotated[NonNegative, Meta(description="Spring constant now in effect, N m/rad.")]
    b: Annotated[NonNegative, Meta(description="Dashpot constant, N m s/rad.")]
    stiction_torque: Annotated[NonNegative, Meta(description="Hinge stiction torque, N m.")]
    sample_rate: Annotated[float, Meta(gt=0.0, description="Telemetry rate, Hz.")]
    model: Model
    run: RunId | None = None


# --- operator <-> simulator --------------------------------------------------------------------------

COMMAND_ID_MAX = 128  # characters of a command id
CommandId = Annotated[
    str, Meta(min_length=1, max_length=COMMAND_ID_MAX, description="Caller's command id, echoed in the ack.")
]


class SpringCommand(msgspec.Struct, **_STRUCT):
    """nutmon/<craft>/cmd/spring: select a spring position; acknowledged on .../cmd/spring/ack."""

    id: CommandId
    setting: Annotated[Spring, Meta(description="The spring position to select.")]


class LockoutCommand(msgspec.Struct, **_STRUCT):
    """nutmon/<craft>/cmd/lockout: lock or release the damper; acknowledged on .../cmd/lockout/ack."""

    id: CommandId
    locked: Annotated[bool, Meta(description="true locks the damper, false releases it.")]


CommandMessage = SpringCommand | LockoutCommand
COMMANDS: dict[str, type[SpringCommand] | type[LockoutCommand]] = {
    "spring": SpringCommand,
    "lockout": LockoutCommand,
}


class Ack(msgspec.Struct, **_STRUCT):
    """Answer to a command, key nutmon/<craft>/cmd/<name>/ack: accepted (and applied from
    message time t) or rejected with the reason."""

    craft: CraftId
    t: Annotated[
        float,
        Meta(ge=0.0, le=T_MAX, description="Message time at which the command was applied or rejected, s."),
    ]
    seq: Annotated[int, Meta(ge=0, le=SEQ_MAX, description="Ack number, +1 per ack on this ack key.")]
    command: Annotated[str, Meta(description="Command name (the last key segment before /ack).")]
    id: Annotated[str | None, Meta(description="The command's id; null when the command was unreadable.")]
    accepted: bool
    reason: Annotated[str, Meta(description="What was done, or why not.")]


# --- monitor -> bus ----------------------------------------------------------------------------------


class Wobble(msgspec.Struct, **_STRUCT):
    """The constant (wobble) parts of the motion (Eq. 6)."""

    w_x: Annotated[OptFloat, Meta(description="Wobble (DC) part of w_x, rad/s (Eq. 6).")]
    w_y: Annotated[OptFloat, Meta(description="Wobble part of w_y, rad/s.")]
    beta: Annotated[
        OptFloat, Meta(description="Wobble part of beta, rad; null where the telemetry has no hinge angle.")
    ]
    angle: Annotated[OptFloat, Meta(description="Wobble angle between body Z and H, rad (Eq. 19).")]


class Window(msgspec.Struct, **_STRUCT):
    start: Annotated[float, Meta(description="Message time of the last estimator restart, s.")]
    blocks: Annotated[int, Meta(ge=0, description="Block means in the fit window.")]
    span: Annotated[OptFloat, Meta(description="Time span of the data in the fit, s.")]


class Predicted(msgspec.Struct, **_STRUCT):
    """The predictions for the current spin rate and spring."""

    tau_exact: Annotated[
        OptFloat,
        Meta(
            description="Exact nutation tau of Eqs. 7-9 at the current spin and spring, s; negative where "
            "the nutation mode grows (past the stability boundary, split in two real roots): -tau is its "
            "e-folding time."
        ),
    ]
    tau_eq30_lambda0: Annotated[OptFloat, Meta(description="Eq. 30 with lambda0, s.")]
    tau_eq30_improved: Annotated[OptFloat, Meta(description="Eq. 30 with the improved lambda, s.")]
    nutation_frequency: Annotated[
        OptFloat,
        Meta(description="Exact lambda, rad/s; null where the nutation has split in two real roots."),
    ]
    zeta: Annotated[OptFloat, Meta(description="Eq. 40.")]
    stability_margin: Annotated[OptFloat, Meta(description="1 - zeta - J0/(C-B), Eq. 39.")]
    wobble_amplification: Annotated[OptFloat, Meta(description="A_w11, Eq. 38 (null past the boundary).")]
    residual_nutation: Annotated[
        OptFloat,
        Meta(
            description="Nutation left by stiction, as a cone half-angle (the estimate's definition): Eq. "
            "44's theta_xnR times the cone's axis ratio sqrt(A (C - B)/(B (C - A))), rad."
        ),
    ]
    regime: Annotated[
        RegimeName,
        Meta(description="Exact regime of Eqs. 7-9."),
    ]
    K: Annotated[float, Meta(description="N m/rad.")]
    b: Annotated[float, Meta(description="N m s/rad (0 when locked).")]
    slow_real_tau: Annotated[
        OptFloat,
        Meta(description="Time constant of the slowest non-oscillating mode (exact), s; null if none."),
    ] = None
    tau_governing: Annotated[
        OptFloat,
        Meta(
            description="Time constant of the slowest mode that moves the spin axis (exact), s: what "
            "governs settling; the nutation's tau or a slow real mode's."
        ),
    ] = None


Interval = Annotated[
    tuple[OptFloat, OptFloat], Meta(description="95 % interval [low, high]; null where it has no bound.")
]


class WhatIf(msgspec.Struct, **_STRUCT):
    """The exact linear analysis (Eqs. 7-9) of the identified hinge at another operating point: the
    operator's next decision ("what if I command the spring high")."""

    case: Annotated[
        str,
        Meta(
            description="'now' (this spin and spring), 'other_spring' (this spin, the other setting) or "
            "'phase:<name>' (a phase of the spacecraft file, at its spin rate and spring)."
        ),
    ]
    spin_rate: Annotated[float, Meta(description="rad/s.")]
    spring: Spring
    K: Annotated[
        float,
        Meta(
            description="N m/rad: the identified K at the setting in effect now, the design value of the "
            "other setting (the data say nothing of a spring not in use)."
        ),
    ]
    b: Annotated[float, Meta(description="The identified dashpot constant, N m s/rad.")]
    tau_exact: Annotated[
        OptFloat, Meta(description="Exact nutation tau, s (negative: -tau is its e-folding time).")
    ]
    stability_margin: Annotated[OptFloat, Meta(description="1 - zeta - J0/(C-B), Eq. 39, with this K.")]
    regime: RegimeName


class Identified(msgspec.Struct, **_STRUCT):
    """The hinge's spring and damping identified from the measured nutation mode (its eigenvalue, and
    with the hinge angle its shape through Eq. 9), the stiction torque from a stall (Eq. 44), and the
    stability margin (Eqs. 39-40) they give, each with its 95 % interval (noise and model error)."""

    state: Annotated[IdentificationState, Meta(description="How far K and b are identified.")]
    reason: Annotated[str, Meta(description="Why (not) identified, or what limits the intervals.")]
    k: Annotated[OptFloat, Meta(description="Identified spring constant K, N m/rad.")]
    k_95: Interval
    b: Annotated[OptFloat, Meta(description="Identified dashpot constant b, N m s/rad.")]
    b_95: Interval
    zeta: Annotated[OptFloat, Meta(description="Eq. 40 with the identified K.")]
    zeta_95: Interval
    margin: Annotated[
        OptFloat, Meta(description="Measured stability margin 1 - zeta - J0/(C-B) (Eq. 39), identified K.")
    ]
    margin_95: Interval
    stiction_torque: Annotated[
        OptFloat,
        Meta(
            description="Stiction torque from the stalled nutation (Eq. 44 inverted), N m; null unless "
            "the damper is stalled."
        ),
    ]
    stiction_torque_95: Interval
    consistency: Annotated[
        OptFloat,
        Meta(
            description="chi^2 (2 degrees of freedom) of the two identifications' difference (mode shape "
            "vs eigenvalue); null with one of them only. Beyond 2 the mode shape weighs less (its errors "
            "widened until the two agree); state inconsistent where they would have to be 10x its noise."
        ),
    ]
    what_if: Annotated[
        tuple[WhatIf, ...], Meta(description="The identified hinge now, at the other spring, per phase.")
    ]


class Estimate(msgspec.Struct, **_STRUCT):
    """The monitor's estimates for one spacecraft, key
    nutmon/<craft>/monitor/estimate, about once per second of message time. null = not available (yet)."""

    craft: CraftId
    seq: Annotated[int, Meta(ge=0, le=SEQ_MAX, description="Estimate number, +1 per estimate.")]
    t: Annotated[
        float, Meta(ge=0.0, le=T_MAX, description="Message time of the newest telemetry sample used, s.")
    ]
    state: Annotated[
        FitState,
        Meta(
            description="Estimator state: not enough data (under 1.5 nutation periods), converging, "
            "converged (tau 1-sigma < 3 %, noise and model error), growing (negative damping, significant), "
            "stalled (damper not moving; tau held), model_mismatch (one damped mode does not explain the "
            "data: a second mode, a decay that is not exponential; the interval says so by its width), "
            "diverging (the wobble diverges statically, WOBBLE_DIVERGING: growth_time is its e-folding "
            "time; a tau is shown only for an oscillation the data show decaying beside it)."
        ),
    ]
    spin_rate: Annotated[float, Meta(description="Mean w_z since the previous estimate, rad/s.")]
    spring: Spring
    locked: bool
    nutation_angle: Annotated[
        OptFloat,
        Meta(
            description="Nutation half-cone angle of body Z about H (nutation part only; semi-major axis of "
            "the cone), rad."
        ),
    ]
    nutation_frequency: Annotated[
        OptFloat, Meta(description="Body-frame nutation frequency lambda from the fit, rad/s.")
    ]
    tau: Annotated[
        OptFloat,
        Meta(
            description="Nutation decay time constant, s (null if not decaying; while diverging, the "
            "oscillation's that decays beside the divergence, if the data show one)."
        ),
    ]
    tau_sigma: Annotated[OptFloat, Meta(description="1-sigma of tau, s.")]
    tau_95: Annotated[
        tuple[OptFloat, OptFloat],
        Meta(
            description="95 % interval of tau [low, high], s, noise and model error; high null = unbounded "
            "(decay too slow to resolve)."
        ),
    ]
    decay_rate: Annotated[OptFloat, Meta(description="alpha = 1/tau, 1/s; negative = growing.")]
    decay_rate_sigma: Annotated[OptFloat, Meta(description="1-sigma of alpha, 1/s.")]
    growth_time: Annotated[
        OptFloat,
        Meta(
            description="e-folding time of what grows, s: the nutation's (state growing) or the wobble's "
            "static divergence (state diverging, refined as it goes); null when nothing grows."
        ),
    ]
    wobble: Wobble
    zeta_from_wobble: Annotated[
        OptFloat,
        Meta(
            description="Stability parameter measured from the wobble during a body-fixed torque: "
            "-J Omega (beta_w/w_yw)/(C-B) (Eq. 46), from the wobble's constant part (the recent mean less "
            "the fitted slow mode's share); null without a constant wobble clear of its noise (no torque), "
            "while fast modes or an unresolved slow mode still move the mean, and while the wobble diverges."
        ),
    ]
    damper_stalled: Annotated[
        bool, Meta(description="Hinge not moving (stiction or lockout) while nutation remains.")
    ]
    residual_nutation: Annotated[
        OptFloat,
        Meta(
            description="Nutation left while stalled, rad: the nutation_angle measured then (compare with "
            "Eq. 44's prediction)."
        ),
    ]
    window: Window
    predicted: Predicted
    tau_sigma_model: Annotated[
        OptFloat,
        Meta(
            description="The model-error part of tau_sigma, s: the fit's sensitivity to the window start "
            "beyond noise, and the linear model's own accuracy (tau_sigma^2 = noise^2 + model^2)."
        ),
    ] = None
    tau_held: Annotated[
        bool,
        Meta(
            description="tau and its interval are held from earlier data (damper stalled, or the estimators "
            "restarted and have not converged again), not measured from the current window."
        ),
    ] = False
    tau_age: Annotated[
        OptFloat, Meta(description="s since the tau shown was measured (0: from this estimate's data).")
    ] = None
    slow_tau: Annotated[
        OptFloat,
        Meta(
            description="Time constant of a slow non-oscillating mode measured beside the nutation (fitted "
            "where the prediction has one comparable with tau: near the stability boundary), s."
        ),
    ] = None
    slow_tau_95: Annotated[
        tuple[OptFloat, OptFloat], Meta(description="95 % interval of slow_tau [low, high], s.")
    ] = (None, None)
    growth_time_95: Annotated[
        tuple[OptFloat, OptFloat],
        Meta(description="95 % interval of growth_time [low, high], s; high null = unbounded."),
    ] = (None, None)
    zeta_from_wobble_95: Annotated[
        tuple[OptFloat, OptFloat],
        Meta(description="95 % interval of zeta_from_wobble (its wobble's noise and the slow mode's share)."),
    ] = (None, None)
    identified: Annotated[
        Identified | None,
        Meta(
            description="The hinge identified from the data (K, b, stiction, the measured margin); null in "
            "recordings made before it was."
        ),
    ] = None


class EventValues(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """Base of the numbers behind an event (SI): each event's own struct is declared with it in
    nutmon.schemas.events."""


class EventMessage(msgspec.Struct, **_STRUCT):
    """An event, key nutmon/<craft>/monitor/event: raised/cleared conditions (with
    persistence and hysteresis) and one-shot reports. Severities after F Prime; the events are declared
    in nutmon.schemas.events, where each event's message is this struct with its own values (decode
    an event with `codec.decode_as(payload, EventMessage)`: it takes the struct its name says)."""

    craft: Annotated[str, Meta(description="Spacecraft id (as it came, for a message that was rejected).")]
    t: Annotated[float, Meta(ge=0.0, le=T_MAX, description="Message time, s.")]
    seq: Annotated[int, Meta(ge=0, le=SEQ_MAX)]
    id: Annotated[int, Meta(description="Event id (0x1xx physics, 0x2xx input, 0x3xx activity).")]
    name: Annotated[str, Meta(description="The event's name: it says which struct `values` is.")]
    severity: Severity
    state: EventState
    text: str
    values: Annotated[EventValues, Meta(description="The numbers behind the event (SI).")]


class Counters(msgspec.Struct, **_STRUCT):
    """Per-spacecraft input and output counts since the monitor first saw the spacecraft."""

    received: int
    rejected: int
    gaps: int
    missing_samples: int
    repeated: int
    backwards: int
    events: int
    estimates: int
    restarts: int


class EstimatorStatus(msgspec.Struct, **_STRUCT):
    window_start: Annotated[float, Meta(description="Message time of the last restart, s.")]
    blocks: int
    stalled: bool
    active_events: list[str]


class ProcessStats(msgspec.Struct, **_STRUCT):
    """Node-level counts, added by the live monitor node (absent offline)."""

    uptime_s: Annotated[float, Meta(description="Wall seconds since the node started.")]
    decode_errors: int
    crafts: int
    evicted_crafts: Annotated[
        int,
        Meta(
            description="Spacecraft ids forgotten to keep the state bounded (configured ones beyond "
            "max_crafts, unknown ones beyond max_unknown_crafts), least recently heard first."
        ),
    ] = 0


class Housekeeping(msgspec.Struct, omit_defaults=True, **_STRUCT):
    """Monitor housekeeping for one spacecraft, key nutmon/<craft>/monitor/housekeeping, every
    10 s of message time."""

    craft: CraftId
    seq: Seq
    t: MessageTime
    counters: Counters
    estimator: EstimatorStatus
    process: ProcessStats | None = None


class Stamp(msgspec.Struct, frozen=True):
    """What every message of the contract carries, whatever its type: its time stamp and its number on
    its key (the recorder's MCAP publish_time and sequence). Unknown fields are ignored."""

    t: float = 0.0
    seq: int = 0


# The message types by schema name (the MCAP schema is "nutmon.<name>").
MESSAGE_TYPES: dict[str, Any] = {
    "telemetry": Telemetry,
    "truth": Truth,
    "config": Config,
    "command": CommandMessage,
    "ack": Ack,
    "estimate": Estimate,
    "event": EventMessage,
    "housekeeping": Housekeeping,
}
