"""The input documents as typed structs: the spacecraft file and the scenario file.

Each is read once at its edge into these structs, from a TOML file (`nutmon.sim.files`, which says
every problem as `field: message [rule]`) or from the wire (the `spacecraft` and `scenario` of a
configuration message, decoded by msgspec), and the same structs are what the spacecraft model is
built from. `Hinge`, `Loads` and `Sensors` are the model's own types too: one definition each.

Units are SI except where a key says `_deg` or `_rpm`. The `x-*` entries of a field's `extra` are the
file reader's wording (`x-expect`: what the value must be; `x-missing`: the message for a missing
field; `x-rule`: the paper's rule it enforces; `x-non-empty`: an empty array of tables is a problem);
JSON Schema ignores them.

A document on the wire carries every default in place: the spacecraft and the scenario as run.
"""

from __future__ import annotations

from typing import Annotated, Literal

import msgspec
from msgspec import Meta

from nutmon.schemas.types import (
    CRAFT_ID_PATTERN,
    Mass,
    NonNegative,
    Positive,
    SimModel,
    Spring,
    Vector2,
    Vector3,
)

__all__ = [
    "Body1Table",
    "Body2Table",
    "BurnEvent",
    "Hinge",
    "HingeOverrides",
    "Inertia",
    "InitialTable",
    "Loads",
    "LockoutEvent",
    "PhaseTable",
    "RequirementsOverride",
    "RequirementsTable",
    "ScenarioDocument",
    "ScenarioEvent",
    "ScenarioTable",
    "Sensors",
    "SpacecraftDocument",
    "SpacecraftTable",
    "SpinEvent",
    "SpringEvent",
    "TorqueEvent",
]

_TABLE = {"frozen": True, "forbid_unknown_fields": True}
CRAFT_ID = "a non-empty string of letters, digits, '-' or '_'"

# an inertia: 3 principal moments, or a 3 x 3 table (rows of 3); which of the two, and that it is a
# rigid body's, the file's rules check
InertiaRow = float | Vector3
Inertia = Annotated[
    tuple[InertiaRow, InertiaRow, InertiaRow],
    Meta(
        description="kg m^2: 3 principal moments or a 3x3 table, about the body's own centre of mass, in "
        "its own axes.",
        extra={"x-expect": "3 numbers or a 3x3 table of finite numbers"},
    ),
]


# --- the spacecraft file -----------------------------------------------------------------------------


class SpacecraftTable(msgspec.Struct, **_TABLE):
    """[spacecraft]: its id (the bus's key segment), name and description."""

    id: Annotated[
        str,
        Meta(
            pattern=CRAFT_ID_PATTERN,
            max_length=64,
            extra={"x-expect": CRAFT_ID, "x-missing": f"must be {CRAFT_ID}, got None"},
        ),
    ]
    name: str | None = None
    description: str = ""


class Body1Table(msgspec.Struct, **_TABLE):
    """[body1]: the spacecraft without the appendage."""

    mass: Annotated[Mass, Meta(description="kg")]
    inertia: Inertia
    hinge_position: Annotated[Vector3, Meta(description="m, the hinge point from body 1's c.m. (= -R1).")]


class Body2Table(msgspec.Struct, **_TABLE):
    """[body2]: the appendage (boom)."""

    mass: Annotated[Mass, Meta(description="kg")]
    inertia: Inertia
    cm_from_hinge: Annotated[Vector3, Meta(description="m, R2: the hinge point to body 2's c.m.")]


class Hinge(msgspec.Struct, **_TABLE):
    """[hinge]: the damper. k_low, k_high: N m/rad, the two commandable spring constants (spring torque
    -K beta); damping: N m s/rad, the dashpot b (torque -b beta_dot); stiction_torque: N m, T_ST."""

    k_low: NonNegative
    k_high: NonNegative
    damping: NonNegative
    stiction_torque: NonNegative

    def spring(self, setting: Spring | str) -> float:
        """Spring constant K for a spring setting, N m/rad."""
        return self.k_low if setting == Spring.LOW else self.k_high


class RequirementsTable(msgspec.Struct, **_TABLE):
    """[requirements] (Sec. VI): wobble amplification A_w11, time constant (s), residual nutation."""

    max_wobble_amplification: Annotated[float, Meta(gt=1.0)]
    max_time_constant: Annotated[Positive, Meta(description="s")]
    max_residual_nutation_deg: Annotated[Positive, Meta(description="deg, as a cone half-angle")]


class RequirementsOverride(msgspec.Struct, omit_defaults=True, **_TABLE):
    """A phase's [phases.requirements]: missing fields inherit the spacecraft's."""

    max_wobble_amplification: Annotated[float, Meta(gt=1.0)] | None = None
    max_time_constant: Positive | None = None
    max_residual_nutation_deg: Positive | None = None


class Loads(msgspec.Struct, **_TABLE):
    """[phases.loads]: a phase's design loads for the BFT and TAL wobble (Eqs. 46-48).
    transverse_torque: N m, body-fixed [T_x, T_y]; axial_acceleration: m/s^2, Vdot_z during a burn."""

    transverse_torque: Vector2 = (0.0, 0.0)
    axial_acceleration: float = 0.0


class PhaseTable(msgspec.Struct, omit_defaults=True, **_TABLE):
    """[[phases]]: a mission phase, its spin rate, spring, and optional requirements and loads."""

    name: Annotated[str, Meta(min_length=1)]
    spin_rate_rpm: Annotated[Positive, Meta(description="rpm")]
    spring: Spring
    optimize_damping: bool = False
    requirements: RequirementsOverride | None = None
    loads: Loads | None = None


class SpacecraftDocument(msgspec.Struct, kw_only=True, **_TABLE):
    """A spacecraft file (the TOML format of `nutmon presets`): j0 (kg m^2, Eq. 38) before the first
    [table], then the tables."""

    j0: Annotated[NonNegative, Meta(description="kg m^2, other flexibility on A_w's (1,1) term, Eq. 38.")] = (
        0.0
    )
    spacecraft: SpacecraftTable
    body1: Body1Table
    body2: Body2Table
    hinge: Hinge
    requirements: RequirementsTable
    phases: Annotated[
        list[PhaseTable],
        Meta(
            min_length=1,
            extra={
                "x-missing": "required: at least one [[phases]] entry",
                "x-non-empty": "must be a non-empty array of tables ([[phases]])",
            },
        ),
    ]


# --- the scenario file -------------------------------------------------------------------------------


class ScenarioTable(msgspec.Struct, **_TABLE):
    """[scenario]: what runs: its name, the spacecraft (a preset or a file path relative to the scenario
    file), the phase whose spin and spring it starts from, the duration (s), the dynamics model, the
    integration step bound (s) and the seed of the sensor noise."""

    name: Annotated[str, Meta(min_length=1)]
    spacecraft: Annotated[str, Meta(min_length=1, extra={"x-expect": "a preset name or a file path"})]
    duration: Annotated[Positive, Meta(description="s")]
    description: str = ""
    phase: str | None = None
    model: SimModel = SimModel.NONLINEAR
    max_step: Annotated[Positive, Meta(description="s, the integration step bound")] = 0.05
    seed: Annotated[int, Meta(ge=0, extra={"x-expect": "a non-negative integer"})] = 0


class HingeOverrides(msgspec.Struct, omit_defaults=True, **_TABLE):
    """[hinge]: overrides of the spacecraft's hinge (absent: the spacecraft's); damping a number
    (N m s/rad) or "b0" (Eq. 32 at the initial spring and spin)."""

    k_low: NonNegative | None = None
    k_high: NonNegative | None = None
    damping: (
        Annotated[NonNegative | Literal["b0"], Meta(extra={"x-expect": 'a number (N m s/rad) or "b0"'})]
        | None
    ) = None
    stiction_torque: NonNegative | None = None


class InitialTable(msgspec.Struct, omit_defaults=True, **_TABLE):
    """[initial]: the initial state. spin_rate_rpm and spring: the phase's when absent (spring: else
    low); the nutation as a half-cone angle (deg) and phase (deg), or as transverse_rates [w_x, w_y]
    (rad/s); beta_deg and beta_rate (rad/s): the hinge."""

    spin_rate_rpm: Positive | None = None
    spring: Spring | None = None
    locked: bool = False
    nutation_angle_deg: Annotated[float, Meta(ge=0.0, lt=60.0)] | None = None
    nutation_phase_deg: float = 0.0
    beta_deg: float = 0.0
    beta_rate: float = 0.0
    transverse_rates: Vector2 | None = None


class Sensors(msgspec.Struct, **_TABLE):
    """[sensors]: rate_hz the telemetry rate (Hz); truth_rate_hz the truth messages' (Hz);
    gyro_noise_density rad/s/sqrt(Hz) (per-sample 1-sigma = density * sqrt(rate_hz)); gyro_bias rad/s
    per axis; gyro_quantization rad/s per count (0 = none); hinge_noise rad, 1-sigma per sample;
    hinge_quantization rad per count (0 = none)."""

    rate_hz: Positive = 10.0
    truth_rate_hz: Positive = 1.0
    gyro_noise_density: NonNegative = 0.0
    gyro_bias: Vector3 = (0.0, 0.0, 0.0)
    gyro_quantization: NonNegative = 0.0
    hinge_noise: NonNegative = 0.0
    hinge_quantization: NonNegative = 0.0

    @property
    def gyro_sigma(self) -> float:
        """Per-sample 1-sigma of the gyro white noise, rad/s."""
        return self.gyro_noise_density * self.rate_hz**0.5


_EVENT = {"tag_field": "type", **_TABLE}


class TorqueEvent(msgspec.Struct, tag="torque", **_EVENT):
    """A body-fixed torque on body 1 (N m) from t (s), for `duration` s (null: for good)."""

    t: NonNegative
    torque: Vector3
    duration: Positive | None = None


class BurnEvent(msgspec.Struct, tag="burn", **_EVENT):
    """An axial burn: acceleration (m/s^2 along +Z) for `duration` s, the thrust line `cm_offset` (m) off
    the system c.m., with an extra torque (N m)."""

    t: NonNegative
    acceleration: float
    duration: Positive
    torque: Vector3 = (0.0, 0.0, 0.0)
    cm_offset: Vector3 = (0.0, 0.0, 0.0)


class SpinEvent(msgspec.Struct, tag="spin", **_EVENT):
    """A spin torque torque_z (N m) for `duration` s."""

    t: NonNegative
    torque_z: float
    duration: Positive


class SpringEvent(msgspec.Struct, tag="spring", **_EVENT):
    """The two-position spring commanded to `setting`."""

    t: NonNegative
    setting: Spring


class LockoutEvent(msgspec.Struct, tag="lockout", **_EVENT):
    """The damper locked or released."""

    t: NonNegative
    locked: bool


class HingeFaultEvent(msgspec.Struct, tag="hinge_fault", **_EVENT):
    """The hinge breaks from t on, in the physics only (the spacecraft file, the configuration the
    simulator publishes and its acks stay the design's, as a flight computer's would): a new dashpot
    constant (a fluid leak, a cold dashpot), new spring constants, or a two-position spring that acks
    its commands but stays where it is."""

    t: NonNegative
    damping: Annotated[NonNegative | None, Meta(description="The dashpot's b from t on, N m s/rad.")] = None
    k_low: Annotated[NonNegative | None, Meta(description="The low spring's K from t on, N m/rad.")] = None
    k_high: Annotated[NonNegative | None, Meta(description="The high spring's K from t on, N m/rad.")] = None
    spring_stuck: Annotated[
        bool | None,
        Meta(
            description="true: spring commands from t on are acked but the spring stays; false: it "
            "moves again."
        ),
    ] = None


ScenarioEvent = TorqueEvent | BurnEvent | SpinEvent | SpringEvent | LockoutEvent | HingeFaultEvent


class ScenarioDocument(msgspec.Struct, **_TABLE):
    """A scenario file: [scenario], and the optional [hinge], [initial], [sensors] and [[events]], with
    every default in place (the scenario as run)."""

    scenario: ScenarioTable
    hinge: HingeOverrides | None = None
    initial: InitialTable = InitialTable()
    sensors: Sensors = Sensors()
    events: list[ScenarioEvent] = []
