"""Scenario files: spacecraft, initial state, sensors, duration and the event timeline.

`scenario_from_dict` is pure; `load_scenario` reads a TOML file or a shipped scenario by name (see
`SHIPPED`). Bad files raise `ScenarioFileError` naming each field. Units are SI except where a key says
`_deg` or `_rpm`. The format:

    [scenario]  name, description, spacecraft (preset or path relative to the file), phase (optional),
                duration (s), model ("nonlinear" | "linear"), max_step (s, default 0.05), seed
    [hinge]     optional overrides: k_low, k_high, damping (number or "b0"), stiction_torque
    [initial]   spin_rate_rpm, spring, locked, nutation_angle_deg, nutation_phase_deg, beta_deg,
                beta_rate (rad/s), transverse_rates ([w_x, w_y] rad/s, instead of the nutation angle)
    [sensors]   rate_hz, truth_rate_hz, gyro_noise_density, gyro_bias, gyro_quantization,
                hinge_noise, hinge_quantization
    [[events]]  t (s) and type:
                "torque"  torque = [Tx, Ty, Tz] N m on body 1, duration (s, omitted = stays on)
                "burn"    acceleration (m/s^2 along body +Z), duration, cm_offset (optional, m: thrust
                          line offset from the system c.m.), torque (optional extra torque, N m)
                "spin"    torque_z (N m), duration
                "spring"  setting = "low" | "high"
                "lockout" locked = true | false
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import msgspec

from nutmon.schemas.documents import (
    BurnEvent,
    HingeFaultEvent,
    HingeOverrides,
    ScenarioDocument,
    ScenarioEvent,
    SpinEvent,
    SpringEvent,
    TorqueEvent,
)
from nutmon.schemas.documents import Sensors as SensorSpec
from nutmon.schemas.errors import InputFileError
from nutmon.schemas.types import SimModel, Spring
from nutmon.sim.analysis import theory
from nutmon.sim.files.spacecraft_file import PRESETS, load_spacecraft, parse_spacecraft_toml
from nutmon.sim.files.tables import Problems, problem, read_input_text, read_table, value_or_none
from nutmon.sim.model.spacecraft import RPM, Spacecraft

__all__ = [
    "MODELS",
    "SCENARIO_PACKAGE",
    "SCENARIO_RULES",
    "Event",
    "InitialState",
    "Scenario",
    "ScenarioFileError",
    "load_scenario",
    "scenario_from_dict",
    "shipped_scenarios",
    "transverse_rates_for_nutation",
]

SCENARIO_PACKAGE = "nutmon.sim.scenarios"
MODELS = tuple(m.value for m in SimModel)


class ScenarioFileError(InputFileError):
    """A scenario that cannot be run."""


@dataclass(frozen=True)
class Event:
    """One timeline entry. t, duration: s (duration None = stays on). torque: N m (body 1 axes).
    acceleration: m/s^2 along body +Z (burn), thrust line through the system c.m. shifted by cm_offset
    (m, body 1 axes). torque_z: N m (spin). setting: spring. locked: lockout. damping (N m s/rad), k_low,
    k_high (N m/rad), spring_stuck: a hinge fault (the physics only)."""

    t: float
    kind: str
    duration: float | None = None
    torque: tuple[float, float, float] = (0.0, 0.0, 0.0)
    acceleration: float = 0.0
    cm_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    torque_z: float = 0.0
    setting: Spring | None = None
    locked: bool | None = None
    # hinge_fault: the physical hinge from t on (None: unchanged); spring_stuck: commands acked, not obeyed
    damping: float | None = None
    k_low: float | None = None
    k_high: float | None = None
    spring_stuck: bool | None = None

    @property
    def end(self) -> float:
        return math.inf if self.duration is None else self.t + self.duration


@dataclass(frozen=True)
class InitialState:
    """spin_rate: rad/s. transverse_rates: (w_x, w_y) rad/s. beta: rad. beta_rate: rad/s."""

    spin_rate: float
    spring: Spring
    locked: bool
    transverse_rates: tuple[float, float]
    beta: float
    beta_rate: float


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    spacecraft: Spacecraft  # with the scenario's hinge overrides applied
    spacecraft_source: str
    duration: float
    model: str
    max_step: float
    initial: InitialState
    sensors: SensorSpec
    events: tuple[Event, ...]
    document: ScenarioDocument | None  # the scenario as read, for the config message (None: built in code)
    seed: int = 0  # the sensor noise streams

    @property
    def craft_id(self) -> str:
        return self.spacecraft.id


def transverse_rates_for_nutation(
    craft: Spacecraft, spin_rate: float, angle: float, phase: float
) -> tuple[float, float]:
    """Body rates (w_x, w_y) giving a rigid-body nutation half-cone angle (rad) between body Z and H.

    H = (A w_x, B w_y, C Omega): tan(angle) = |H_transverse| / (C Omega); phase sets its direction."""
    mp = craft.mass_properties
    h_t = mp.C * spin_rate * math.tan(angle)
    return h_t * math.cos(phase) / mp.A, h_t * math.sin(phase) / mp.B


_TOP_KEYS = frozenset({"scenario", "hinge", "initial", "sensors", "events"})


# --- the rules between fields ---------------------------------------------------------------------------


def _timeline_rules(d: ScenarioDocument) -> Iterator[str]:
    """The checks a type cannot make: events within the run, one way to give the nutation, sensor rates."""
    for i, e in enumerate(d.events):
        if e.t > d.scenario.duration:
            yield problem(
                f"events[{i}].t", f"is after the end of the run ({e.t:g} > {d.scenario.duration:g} s)"
            )
    if d.initial.transverse_rates is not None and d.initial.nutation_angle_deg is not None:
        yield problem(
            "initial.transverse_rates", "give either transverse_rates or nutation_angle_deg, not both"
        )
    if d.sensors.truth_rate_hz > d.sensors.rate_hz:
        yield problem(
            "sensors.truth_rate_hz",
            f"must not exceed rate_hz ({d.sensors.truth_rate_hz:g} > {d.sensors.rate_hz:g})",
        )


SCENARIO_RULES = (_timeline_rules,)


def _spacecraft(spec: str, base_dir: Path | None) -> tuple[Spacecraft, str]:
    if spec in PRESETS:
        return load_spacecraft(spec), spec
    if base_dir is None:  # a shipped scenario: its spacecraft files ship beside it
        text = resources.files(SCENARIO_PACKAGE).joinpath(spec).read_text(encoding="utf-8")
        return parse_spacecraft_toml(text, spec), spec
    path = base_dir / spec
    return load_spacecraft(path), str(path)


def _with_hinge(craft: Spacecraft, h: HingeOverrides | None, problems: Problems) -> Spacecraft:
    """The spacecraft with the scenario's hinge overrides ("b0" damping is resolved by the caller)."""
    if h is None:
        return craft
    values = {k: getattr(h, k) for k in ("k_low", "k_high", "stiction_torque") if getattr(h, k) is not None}
    if isinstance(h.damping, float):
        values["damping"] = h.damping
    hinge = msgspec.structs.replace(craft.hinge, **values)
    if hinge.k_high < hinge.k_low:
        problems.append(
            problem("hinge.k_high", f"must be at least k_low ({hinge.k_high:g} < {hinge.k_low:g})")
        )
    return dataclasses.replace(craft, hinge=hinge)


def _event(e: ScenarioEvent) -> Event:
    kind = e.__struct_config__.tag
    if isinstance(e, TorqueEvent):
        return Event(e.t, kind, e.duration, torque=e.torque)
    if isinstance(e, BurnEvent):
        return Event(
            e.t, kind, e.duration, torque=e.torque, acceleration=e.acceleration, cm_offset=e.cm_offset
        )
    if isinstance(e, SpinEvent):
        return Event(e.t, kind, e.duration, torque_z=e.torque_z)
    if isinstance(e, SpringEvent):
        return Event(e.t, kind, setting=e.setting)
    if isinstance(e, HingeFaultEvent):
        return Event(
            e.t, kind, damping=e.damping, k_low=e.k_low, k_high=e.k_high, spring_stuck=e.spring_stuck
        )
    return Event(e.t, kind, locked=e.locked)


def scenario_from_dict(
    doc: dict[str, Any], source: str = "scenario", base_dir: Path | None = None
) -> Scenario:
    """Validate a parsed scenario document; base_dir resolves a relative spacecraft path (None: shipped).
    Raises `ScenarioFileError` listing every problem as `field: message [rule]`."""
    problems: Problems = []
    if not isinstance(doc, dict):
        raise ScenarioFileError(["(document): must be a TOML table"], source)
    d = read_table(doc, ScenarioDocument, "", problems, _TOP_KEYS)
    craft, craft_source = None, ""
    spec = value_or_none(doc, ("scenario", "spacecraft"), str)
    if spec:
        try:
            craft, craft_source = _spacecraft(spec, base_dir)
        except InputFileError as exc:
            problems.extend(f"scenario.spacecraft: {p}" for p in exc.problems)
        except (OSError, UnicodeDecodeError) as exc:
            problems.append(problem("scenario.spacecraft", f"cannot read {spec!r}: {exc}"))
    phase = None
    phase_name = value_or_none(doc, ("scenario", "phase"), str)
    if craft is not None and phase_name is not None:
        try:
            phase = craft.phase(phase_name)
        except KeyError as exc:
            problems.append(problem("scenario.phase", exc.args[0]))
    if d is not None:
        for rule in SCENARIO_RULES:
            problems.extend(rule(d))
        if craft is not None:
            craft = _with_hinge(craft, d.hinge, problems)
    rpm = d.initial.spin_rate_rpm if d is not None else None
    if d is not None and rpm is None:
        if phase is None:
            problems.append(problem("initial.spin_rate_rpm", "required field missing"))
        else:
            rpm = phase.spin_rate_rpm
    if problems or d is None:
        raise ScenarioFileError(problems, source)
    assert craft is not None and rpm is not None
    init = d.initial
    spring = init.spring if init.spring is not None else (phase.spring if phase else Spring.LOW)
    spin = rpm * RPM
    if (
        d.hinge is not None and d.hinge.damping == "b0"
    ):  # Eq. 32 with the improved lambda, at the initial spring and spin
        mp = craft.mass_properties
        K = craft.hinge.spring(spring)
        b0 = float(theory.damping_b0(mp, K, spin, theory.lambda_improved(mp, K, spin)))
        craft = dataclasses.replace(craft, hinge=msgspec.structs.replace(craft.hinge, damping=b0))
    if init.transverse_rates is None:
        wx, wy = transverse_rates_for_nutation(
            craft, spin, math.radians(init.nutation_angle_deg or 0.0), math.radians(init.nutation_phase_deg)
        )
    else:
        wx, wy = init.transverse_rates
    sens, meta = d.sensors, d.scenario
    return Scenario(
        name=meta.name,
        description=meta.description,
        spacecraft=craft,
        spacecraft_source=craft_source,
        duration=meta.duration,
        model=meta.model.value,
        max_step=meta.max_step,
        initial=InitialState(
            spin, spring, init.locked, (wx, wy), math.radians(init.beta_deg), init.beta_rate
        ),
        sensors=sens,
        events=tuple(sorted((_event(e) for e in d.events), key=lambda e: e.t)),
        document=d,
        seed=meta.seed,
    )


def shipped_scenarios() -> list[str]:
    """Names of the scenarios that ship with nutmon (sim/scenarios/*.toml that have a [scenario])."""
    names = []
    for entry in resources.files(SCENARIO_PACKAGE).iterdir():
        if entry.name.endswith(".toml") and "[scenario]" in entry.read_text(encoding="utf-8"):
            names.append(entry.name[: -len(".toml")])
    return sorted(names)


def load_scenario(spec: str | Path) -> Scenario:
    """Load a scenario from a TOML file or a shipped scenario name (see `shipped_scenarios`)."""
    spec_str = str(spec)
    if spec_str in shipped_scenarios():
        text = resources.files(SCENARIO_PACKAGE).joinpath(f"{spec_str}.toml").read_text(encoding="utf-8")
        base_dir = None
        source = f"scenario {spec_str}"
    else:
        path = Path(spec)
        text = read_input_text(path, ScenarioFileError, f" (shipped: {', '.join(shipped_scenarios())})")
        base_dir = path.parent
        source = str(path)
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioFileError([f"(TOML syntax): {exc}"], source) from None
    return scenario_from_dict(doc, source, base_dir)
