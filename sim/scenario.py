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
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from nutmon.schemas.errors import InputFileError
from nutmon.sim import theory
from nutmon.sim.sensors import SensorSpec
from nutmon.sim.spacecraft import RPM, Spacecraft, SpringSetting
from nutmon.sim.spacecraft_file import PRESETS, load_spacecraft, parse_spacecraft_toml
from nutmon.sim.tomlcheck import Checker, read_input_text

EVENT_TYPES = ("torque", "burn", "spin", "spring", "lockout")
MODELS = ("nonlinear", "linear")
SCENARIO_PACKAGE = "nutmon.sim.scenarios"


class ScenarioFileError(InputFileError):
    """A scenario that cannot be run."""


@dataclass(frozen=True)
class Event:
    """One timeline entry. t, duration: s (duration None = stays on). torque: N m (body 1 axes).
    acceleration: m/s^2 along body +Z (burn), thrust line through the system c.m. shifted by cm_offset
    (m, body 1 axes). torque_z: N m (spin). setting: spring. locked: lockout."""

    t: float
    kind: str
    duration: float | None = None
    torque: tuple[float, float, float] = (0.0, 0.0, 0.0)
    acceleration: float = 0.0
    cm_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    torque_z: float = 0.0
    setting: SpringSetting | None = None
    locked: bool | None = None

    @property
    def end(self) -> float:
        return math.inf if self.duration is None else self.t + self.duration


@dataclass(frozen=True)
class InitialState:
    """spin_rate: rad/s. transverse_rates: (w_x, w_y) rad/s. beta: rad. beta_rate: rad/s."""

    spin_rate: float
    spring: SpringSetting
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
    document: dict[str, Any]  # the scenario as parsed, for the config message and recordings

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


def _spacecraft(chk: Checker, spec: Any, base_dir: Path | None) -> tuple[Spacecraft | None, str]:
    if not isinstance(spec, str) or not spec:
        chk.fail("scenario.spacecraft", f"must be a preset name ({', '.join(PRESETS)}) or a file path")
        return None, ""
    if spec in PRESETS:
        return load_spacecraft(spec), spec
    if base_dir is None:  # a shipped scenario: its spacecraft files ship beside it
        text = resources.files(SCENARIO_PACKAGE).joinpath(spec).read_text(encoding="utf-8")
        return parse_spacecraft_toml(text, spec), spec
    path = base_dir / spec
    return load_spacecraft(path), str(path)


def _hinge_overrides(chk: Checker, data: dict[str, Any] | None, craft: Spacecraft, spin: float) -> Spacecraft:
    if not data:
        return craft
    chk.unknown(data, {"k_low", "k_high", "damping", "stiction_torque"}, "hinge")
    values = {}
    for key in ("k_low", "k_high", "stiction_torque"):
        if key in data:
            values[key] = chk.number(data, key, "hinge", minimum=0)
    if "damping" in data:
        if data["damping"] == "b0":
            values["damping"] = None  # resolved below, once the spring is known
        else:
            values["damping"] = chk.number(data, "damping", "hinge", minimum=0)
    if any(v is None and k != "damping" for k, v in values.items()):
        return craft
    hinge = dataclasses.replace(craft.hinge, **{k: v for k, v in values.items() if v is not None})
    if hinge.k_high < hinge.k_low:
        chk.fail("hinge.k_high", f"must be at least k_low ({hinge.k_high:g} < {hinge.k_low:g})")
    return dataclasses.replace(craft, hinge=hinge)


def _event(chk: Checker, raw: Any, path: str, duration: float) -> Event | None:
    e = chk.table(raw, path)
    if e is None:
        return None
    kind = e.get("type")
    if kind not in EVENT_TYPES:
        chk.fail(f"{path}.type", f"must be one of {', '.join(EVENT_TYPES)}, got {kind!r}")
        return None
    allowed = {
        "torque": {"torque", "duration"},
        "burn": {"acceleration", "duration", "torque", "cm_offset"},
        "spin": {"torque_z", "duration"},
        "spring": {"setting"},
        "lockout": {"locked"},
    }[kind] | {"t", "type"}
    chk.unknown(e, allowed, path)
    t = chk.number(e, "t", path, minimum=0)
    if t is not None and t > duration:
        chk.fail(f"{path}.t", f"is after the end of the run ({t:g} > {duration:g} s)")
    if kind in ("burn", "spin") or "duration" in e:
        dur = chk.number(e, "duration", path, minimum=0, exclusive=True)
    else:
        dur = None
    torque = (0.0, 0.0, 0.0)
    if "torque" in e or kind == "torque":
        vec = chk.vector(e, "torque", path, 3)
        torque = tuple(float(v) for v in vec) if vec is not None else None  # type: ignore[assignment]
    fields: dict[str, Any] = {}
    if kind == "burn":
        fields["acceleration"] = chk.number(e, "acceleration", path)
        if "cm_offset" in e:
            off = chk.vector(e, "cm_offset", path, 3)
            fields["cm_offset"] = None if off is None else tuple(float(v) for v in off)
    if kind == "spin":
        fields["torque_z"] = chk.number(e, "torque_z", path)
    if kind == "spring":
        if e.get("setting") not in ("low", "high"):
            chk.fail(f"{path}.setting", f'must be "low" or "high", got {e.get("setting")!r}')
            return None
        fields["setting"] = e["setting"]
    if kind == "lockout":
        if not isinstance(e.get("locked"), bool):
            chk.fail(f"{path}.locked", f"must be true or false, got {e.get('locked')!r}")
            return None
        fields["locked"] = e["locked"]
    if t is None or torque is None or any(v is None for v in fields.values()):
        return None
    if (kind in ("burn", "spin") or "duration" in e) and dur is None:
        return None
    return Event(t=t, kind=kind, duration=dur, torque=torque, **fields)


def scenario_from_dict(
    doc: dict[str, Any], source: str = "scenario", base_dir: Path | None = None
) -> Scenario:
    """Validate a parsed scenario document; base_dir resolves a relative spacecraft path (None: shipped)."""
    chk = Checker({"scenario", "hinge", "initial", "sensors", "events"})
    if not isinstance(doc, dict):
        raise ScenarioFileError(["(document): must be a TOML table"], source)
    chk.unknown(doc, {"scenario", "hinge", "initial", "sensors", "events"}, "")
    meta = chk.table(doc.get("scenario"), "scenario")
    if meta is None:
        raise ScenarioFileError(chk.problems, source)
    chk.unknown(
        meta,
        {"name", "description", "spacecraft", "phase", "duration", "model", "max_step", "seed"},
        "scenario",
    )
    name = meta.get("name")
    if not (isinstance(name, str) and name):
        chk.fail("scenario.name", f"must be a non-empty string, got {name!r}")
    try:
        craft, craft_source = _spacecraft(chk, meta.get("spacecraft"), base_dir)
    except InputFileError as exc:
        chk.problems.extend(f"scenario.spacecraft: {p}" for p in exc.problems)
        craft, craft_source = None, ""
    except (OSError, UnicodeDecodeError) as exc:
        chk.fail("scenario.spacecraft", f"cannot read {meta.get('spacecraft')!r}: {exc}")
        craft, craft_source = None, ""
    duration = chk.number(meta, "duration", "scenario", minimum=0, exclusive=True)
    model = meta.get("model", "nonlinear")
    if model not in MODELS:
        chk.fail("scenario.model", f"must be one of {', '.join(MODELS)}, got {model!r}")
    max_step = chk.number(meta, "max_step", "scenario", minimum=0, exclusive=True, default=0.05)
    seed = meta.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        chk.fail("scenario.seed", f"must be a non-negative integer, got {seed!r}")
        seed = 0

    phase = None
    if craft is not None and "phase" in meta:
        try:
            phase = craft.phase(str(meta["phase"]))
        except KeyError as exc:
            chk.fail("scenario.phase", exc.args[0])

    init = chk.table(doc.get("initial"), "initial", required=False) or {}
    chk.unknown(
        init,
        {
            "spin_rate_rpm",
            "spring",
            "locked",
            "nutation_angle_deg",
            "nutation_phase_deg",
            "beta_deg",
            "beta_rate",
            "transverse_rates",
        },
        "initial",
    )
    rpm = chk.number(
        init,
        "spin_rate_rpm",
        "initial",
        minimum=0,
        exclusive=True,
        default=phase.spin_rate_rpm if phase else None,
    )
    spring = init.get("spring", phase.spring if phase else "low")
    if spring not in ("low", "high"):
        chk.fail("initial.spring", f'must be "low" or "high", got {spring!r}')
    locked = init.get("locked", False)
    if not isinstance(locked, bool):
        chk.fail("initial.locked", f"must be true or false, got {locked!r}")
    nut_deg = chk.number(init, "nutation_angle_deg", "initial", minimum=0, default=0.0)
    if nut_deg is not None and nut_deg >= 60:
        chk.fail("initial.nutation_angle_deg", f"must be below 60 deg, got {nut_deg:g}")
    nut_phase = chk.number(init, "nutation_phase_deg", "initial", default=0.0)
    beta_deg = chk.number(init, "beta_deg", "initial", default=0.0)
    beta_rate = chk.number(init, "beta_rate", "initial", default=0.0)
    rates = chk.vector(init, "transverse_rates", "initial", 2) if "transverse_rates" in init else None
    if rates is not None and "nutation_angle_deg" in init:
        chk.fail("initial.transverse_rates", "give either transverse_rates or nutation_angle_deg, not both")

    sens = chk.table(doc.get("sensors"), "sensors", required=False) or {}
    chk.unknown(
        sens,
        {
            "rate_hz",
            "truth_rate_hz",
            "gyro_noise_density",
            "gyro_bias",
            "gyro_quantization",
            "hinge_noise",
            "hinge_quantization",
        },
        "sensors",
    )
    rate_hz = chk.number(sens, "rate_hz", "sensors", minimum=0, exclusive=True, default=10.0)
    truth_hz = chk.number(sens, "truth_rate_hz", "sensors", minimum=0, exclusive=True, default=1.0)
    if rate_hz is not None and truth_hz is not None and truth_hz > rate_hz:
        chk.fail("sensors.truth_rate_hz", f"must not exceed rate_hz ({truth_hz:g} > {rate_hz:g})")
    bias = chk.vector(sens, "gyro_bias", "sensors", 3) if "gyro_bias" in sens else np.zeros(3)
    sensor_numbers = {
        k: chk.number(sens, k, "sensors", minimum=0, default=0.0)
        for k in ("gyro_noise_density", "gyro_quantization", "hinge_noise", "hinge_quantization")
    }

    raw_events = doc.get("events", [])
    if not isinstance(raw_events, list):
        chk.fail("events", "must be an array of tables ([[events]])")
        raw_events = []
    events = [
        _event(chk, raw, f"events[{i}]", duration if duration is not None else math.inf)
        for i, raw in enumerate(raw_events)
    ]

    if craft is not None and rpm is not None:
        craft = _hinge_overrides(chk, chk.table(doc.get("hinge"), "hinge", required=False), craft, rpm * RPM)
    if chk.problems:
        raise ScenarioFileError(chk.problems, source)
    assert craft is not None and rpm is not None and duration is not None and max_step is not None
    assert rate_hz is not None and truth_hz is not None and bias is not None
    spin = rpm * RPM
    hinge_doc = doc.get("hinge") or {}
    if hinge_doc.get("damping") == "b0":  # Eq. 32 with the improved lambda, at the initial spring and spin
        mp = craft.mass_properties
        K = craft.hinge.spring(spring)
        b0 = float(theory.damping_b0(mp, K, spin, theory.lambda_improved(mp, K, spin)))
        craft = dataclasses.replace(craft, hinge=dataclasses.replace(craft.hinge, damping=b0))
    if rates is None:
        wx, wy = transverse_rates_for_nutation(
            craft, spin, math.radians(nut_deg or 0.0), math.radians(nut_phase or 0.0)
        )
    else:
        wx, wy = float(rates[0]), float(rates[1])
    return Scenario(
        name=str(name),
        description=str(meta.get("description", "")),
        spacecraft=craft,
        spacecraft_source=craft_source,
        duration=duration,
        model=str(model),
        max_step=max_step,
        initial=InitialState(
            spin, spring, bool(locked), (wx, wy), math.radians(beta_deg or 0.0), beta_rate or 0.0
        ),
        sensors=SensorSpec(
            rate_hz=rate_hz,
            truth_rate_hz=truth_hz,
            gyro_noise_density=sensor_numbers["gyro_noise_density"] or 0.0,
            gyro_bias=(float(bias[0]), float(bias[1]), float(bias[2])),
            gyro_quantization=sensor_numbers["gyro_quantization"] or 0.0,
            hinge_noise=sensor_numbers["hinge_noise"] or 0.0,
            hinge_quantization=sensor_numbers["hinge_quantization"] or 0.0,
            seed=int(seed),
        ),
        events=tuple(sorted((e for e in events if e is not None), key=lambda e: e.t)),
        document=doc,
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
