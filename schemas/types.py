"""The contract's field types and enums, each defined once: every message, document and model uses these.

Units are SI and in each type's description where it has one. The bounds keep every consumer out of
overflow and nonsense (a rate gyro does not read 10 rad/s on a spinning spacecraft of this class).
"""

from __future__ import annotations

from enum import IntEnum, StrEnum
from typing import Annotated

from msgspec import Meta

__all__ = [
    "ABSURD_BETA",
    "ABSURD_RATE",
    "CRAFT_ID_PATTERN",
    "SEQ_MAX",
    "T_MAX",
    "CraftId",
    "EventState",
    "FitState",
    "HingeAngle",
    "HingeMode",
    "IdentificationState",
    "Mass",
    "MessageTime",
    "Model",
    "NonNegative",
    "OptFloat",
    "Positive",
    "Quaternion",
    "Rate",
    "Rates",
    "Regime",
    "RegimeName",
    "RunId",
    "Seq",
    "Severity",
    "SimModel",
    "Spring",
    "Vector2",
    "Vector3",
]

CRAFT_ID_PATTERN = "^[A-Za-z0-9_-]+$"
ABSURD_RATE = 10.0  # rad/s: no spinning spacecraft of this class turns this fast
ABSURD_BETA = 3.141592653589793  # rad: a hinge angle beyond +/- pi is not an angle
# seq is an unsigned integer; 2**63 - 1 is the largest bound the decoder can enforce (msgspec checks
# bounds in int64), and at 1 kHz it lasts 292 million years
SEQ_MAX = 2**63 - 1
# message time is finite: bounded by 10^12 s (31,700 years of mission), which also keeps it out of
# overflow in every consumer (nanosecond log times, plots)
T_MAX = 1e12

CraftId = Annotated[
    str, Meta(pattern=CRAFT_ID_PATTERN, min_length=1, max_length=64, description="Spacecraft id.")
]
RunId = Annotated[
    str,
    Meta(
        pattern=CRAFT_ID_PATTERN,
        max_length=64,
        description="Identity of the run (one start of the simulator or flight software): a new run id "
        "restarts sequence tracking and the estimators at once. Absent in the reference recordings.",
    ),
]
Seq = Annotated[int, Meta(ge=0, le=SEQ_MAX, description="Message number on its key, +1 per message.")]
MessageTime = Annotated[
    float, Meta(ge=0.0, le=T_MAX, description="Message time, s since the start of the run.")
]
Rate = Annotated[float, Meta(ge=-ABSURD_RATE, le=ABSURD_RATE)]
Rates = Annotated[tuple[Rate, Rate, Rate], Meta(description="[w_x, w_y, w_z], rad/s, body 1 axes.")]
HingeAngle = Annotated[float, Meta(ge=-ABSURD_BETA, le=ABSURD_BETA)]
NonNegative = Annotated[float, Meta(ge=0.0)]
Positive = Annotated[float, Meta(gt=0.0)]
Mass = Annotated[float, Meta(gt=0.0)]  # kg
Vector2 = tuple[float, float]
Vector3 = tuple[float, float, float]
Quaternion = tuple[float, float, float, float]
OptFloat = float | None


class Spring(StrEnum):
    """Position of the two-position spring."""

    LOW = "low"
    HIGH = "high"


class Model(StrEnum):
    """The simulator's dynamics model; `measured` for telemetry that no nutmon model made (a flight
    archive or another simulator's output, brought in by `nutmon import`)."""

    NONLINEAR = "nonlinear"
    LINEAR = "linear"
    MEASURED = "measured"


class SimModel(StrEnum):
    """The models the simulator can run (a scenario file's `model`)."""

    NONLINEAR = "nonlinear"
    LINEAR = "linear"


class HingeMode(StrEnum):
    """Hinge state in the simulator: moving, held by stiction, or locked out."""

    SLIP = "slip"
    STUCK = "stuck"
    LOCKED = "locked"


class FitState(StrEnum):
    """The monitor's estimator state (estimate.state)."""

    NOT_ENOUGH_DATA = "not_enough_data"
    CONVERGING = "converging"
    CONVERGED = "converged"
    GROWING = "growing"
    STALLED = "stalled"
    MODEL_MISMATCH = "model_mismatch"
    DIVERGING = "diverging"


class IdentificationState(StrEnum):
    """How far the hinge's K and b are identified from the measured nutation (estimate.identified)."""

    NOT_IDENTIFIABLE = "not_identifiable"  # no free, oscillating nutation to read them from (reason says)
    CONVERGING = "converging"  # a value, but an interval too wide to judge the hinge by (yet)
    IDENTIFIED = "identified"  # K and b each within identified_rel_sigma (1-sigma) of their values
    INCONSISTENT = "inconsistent"  # the mode's shape and its eigenvalue give different hinges: the
    # geometry or spin in the configuration are not the spacecraft's (intervals widened by the misfit)


class Severity(StrEnum):
    """Event severities, after F Prime."""

    DIAGNOSTIC = "DIAGNOSTIC"
    ACTIVITY_LO = "ACTIVITY_LO"
    ACTIVITY_HI = "ACTIVITY_HI"
    WARNING_LO = "WARNING_LO"
    WARNING_HI = "WARNING_HI"
    FATAL = "FATAL"


class EventState(StrEnum):
    """An event's state: a condition raised or cleared, or a one-shot report."""

    RAISED = "raised"
    CLEARED = "cleared"
    REPORT = "report"


class Regime(IntEnum):
    """What the linear system of Eqs. 7-9 does, from its eigenvalues (the exact analysis)."""

    NOMINAL = 0  # stable; the nutation mode is the slowest mode: Eq. 30 describes the decay
    SLOW_REAL_MODE = 1  # stable, but a non-oscillating mode decays slower than the nutation
    UNDAMPED = 2  # no dissipation: marginally stable, nutation does not decay
    STATIC_DIVERGENCE = 3  # a real eigenvalue > 0: wobble (beta, w_y) drifts away, no oscillation
    OSCILLATORY_INSTABILITY = 4  # a complex pair with Re > 0: growing oscillation
    NO_NUTATION_MODE = 5  # stable, but no oscillatory mode with rigid-body character remains


# the regime by name, as messages carry it: made from Regime, so the two cannot differ
RegimeName = StrEnum("RegimeName", {r.name: r.name for r in Regime}, module=__name__)
RegimeName.__doc__ = "The exact regime of Eqs. 7-9, by name (`Regime`'s names)."
