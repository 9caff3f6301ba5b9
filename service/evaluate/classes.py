"""The scorecard's scenario classes: what runs, at which noise and seed, and what is true there.

Each class builds the run's scenario for (noise, seed) and says which alarms are true, which neither
true nor false, and whether the decay is the linear mode's. Each seed draws its own initial nutation
angle and phase, so even noise-free runs differ. A spacecraft (preset or file) gives one class per
mission phase; a scenario runs as a class of its own.

Every class runs from two kinds of start (`STARTS`): "pure", a nutation of the rigid spacecraft with
the hinge at rest (beta = 0, beta_dot = 0), and "generic" (`generic_start`), all four coordinates of
Eqs. 7-9 drawn at random (both transverse rates, the hinge angle and its rate, as after a burn or a
deployment), scaled to the paper's small-angle range: every mode of the linear system excited.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgspec
import numpy as np

from nutmon.schemas.errors import UsageError
from nutmon.schemas.types import Spring
from nutmon.sim.analysis import theory
from nutmon.sim.analysis.exact import Regime, exact_modes, state_matrix
from nutmon.sim.dynamics.sensors import SensorSpec
from nutmon.sim.files.scenario import (
    Event,
    InitialState,
    Scenario,
    load_scenario,
    shipped_scenarios,
    transverse_rates_for_nutation,
)
from nutmon.sim.files.spacecraft_file import (
    PRESETS,
    load_spacecraft,
    spacecraft_from_document,
    spacecraft_to_document,
)
from nutmon.sim.model.spacecraft import RPM, Spacecraft

__all__ = [
    "ALARMS",
    "CLASSES",
    "HINGE_NOISE_PER_GYRO",
    "NOISE_LEVELS",
    "RATE_HZ",
    "STARTS",
    "CaseClass",
    "boundary_class",
    "build_run",
    "classes_for",
    "generic_start",
]

NOISE_LEVELS = (0.0, 1e-5, 1e-4)  # rad/s per gyro sample at 10 Hz
RATE_HZ = 10.0
HINGE_NOISE_PER_GYRO = 2.0  # rad of hinge noise per rad/s of gyro noise: the noisy_sensors ratio
# the alarms an operator acts on: any raise of one the class does not expect is a false alarm
ALARMS = (
    "DAMPER_STALLED",
    "TAU_INCONSISTENT",
    "NUTATION_GROWING",
    "WOBBLE_DIVERGING",
    "DAMPER_DEGRADED",
    "SPRING_MISMATCH",
)
STARTS = ("pure", "generic")
# a generic start's size: the largest nutation cone angle its linear motion reaches over its first two
# nutation periods (drawn per seed), and the most the hinge swings meanwhile (deg): small angles
GENERIC_CONE_DEG = (0.3, 1.0)
GENERIC_BETA_MAX_DEG = 1.0


@dataclass(frozen=True)
class CaseClass:
    """One class of scenario. `build(noise, seed)` makes the run's scenario. `true_alarms`: alarms that are
    true here (their detection latency is measured from the truth's onset); `allowed`: alarms neither true
    nor false (e.g. TAU_INCONSISTENT under stiction, whose decay is not the linear one). `linear_decay`:
    the nutation decays as the linear mode does, so tau's intervals and final value are scored against
    it (not under stiction: there the decay slows as the hinge sticks longer each cycle)."""

    name: str
    text: str
    build: Callable[[float, int], Scenario]
    stable: bool = True
    true_alarms: tuple[str, ...] = ()
    allowed: tuple[str, ...] = ()
    linear_decay: bool = True


# --- the starts ----------------------------------------------------------------------------------------


def generic_start(sc: Scenario, seed: int) -> Scenario:
    """The scenario from a generic state: w_x, w_y, beta and beta_dot drawn at random (seeded) in units
    that make them comparable (rates as the cone angle they tilt H by, beta_dot as beta times the
    nutation frequency), then scaled so that the linear motion (the exact solution of Eqs. 7-9 from that
    state) reaches a cone angle drawn from GENERIC_CONE_DEG over its first two nutation periods, and the
    hinge no more than GENERIC_BETA_MAX_DEG."""
    craft, init = sc.spacecraft, sc.initial
    mp, spin = craft.mass_properties, init.spin_rate
    K = craft.hinge.spring(init.spring)
    F = state_matrix(mp, K, 0.0 if init.locked else craft.hinge.damping, spin)
    rng = np.random.default_rng([seed, 0x6E7])
    lam = float(theory.lambda_rigid(mp, spin))
    unit = np.array([mp.C * spin / mp.A, mp.C * spin / mp.B, 1.0, lam])  # per rad of tilt or swing
    x0 = rng.normal(size=4) * unit
    s, V = np.linalg.eig(F)
    c = np.linalg.solve(V, x0.astype(complex))
    t = np.linspace(0.0, 2 * (2 * math.pi / lam), 801)
    X = ((V[None, :, :] * (c * np.exp(np.outer(t, s)))[:, None, :]).sum(axis=2)).real  # (n, 4)
    w_x, w_y, beta, beta_dot = X.T
    # the cone's tangent (Eq. 19's |H_t|/(C Omega)): linear in the state, so the scale is exact (the angle
    # itself saturates at 90 deg for the unscaled draw)
    tan_cone = np.hypot(mp.A * w_x + mp.Jp * beta_dot, mp.B * w_y - mp.J * beta * spin) / (mp.C * spin)
    target = math.tan(math.radians(rng.uniform(*GENERIC_CONE_DEG)))
    scale = min(
        target / float(np.max(tan_cone)), math.radians(GENERIC_BETA_MAX_DEG) / float(np.max(np.abs(beta)))
    )
    w0 = x0 * scale
    new = dataclasses.replace(
        init, transverse_rates=(float(w0[0]), float(w0[1])), beta=float(w0[2]), beta_rate=float(w0[3])
    )
    return dataclasses.replace(sc, initial=new)


def build_run(cls: CaseClass, noise: float, seed: int, start: str = "pure") -> Scenario:
    """The scenario of one run of a class: its own start ("pure") or a generic one."""
    if start not in STARTS:
        raise ValueError(f"start {start!r}: one of {', '.join(STARTS)}")
    sc = cls.build(noise, seed)
    return generic_start(sc, seed) if start == "generic" else sc


# --- the classes ---------------------------------------------------------------------------------------


def _sensors(noise: float) -> SensorSpec:
    return SensorSpec(
        rate_hz=RATE_HZ,
        truth_rate_hz=RATE_HZ,  # truth at every sample: the onsets come from it
        gyro_noise_density=noise / math.sqrt(RATE_HZ),
        hinge_noise=HINGE_NOISE_PER_GYRO * noise,
    )


def _initial(
    craft: Spacecraft, spin: float, rng: np.random.Generator, angle_deg: tuple[float, float]
) -> InitialState:
    angle = math.radians(rng.uniform(*angle_deg))
    wx, wy = transverse_rates_for_nutation(craft, spin, angle, rng.uniform(0, 2 * math.pi))
    return InitialState(spin, Spring.LOW, False, (wx, wy), 0.0, 0.0)


def _with_hinge(craft: Spacecraft, K: float, b: float, stiction: float = 0.0) -> Spacecraft:
    high = max(craft.hinge.k_high, K)
    hinge = msgspec.structs.replace(craft.hinge, k_low=K, k_high=high, damping=b, stiction_torque=stiction)
    return dataclasses.replace(craft, hinge=hinge)


def _spring_for_zeta(craft: Spacecraft, spin: float, zeta: float) -> float:
    """The spring K (N m/rad) giving Eq. 40's zeta at this spin: zeta (K + J W^2)(C - B) = J^2 W^2."""
    mp = craft.mass_properties
    K = mp.J**2 * spin**2 / (zeta * (mp.C - mp.B)) - mp.J * spin**2
    if K <= 0:
        raise ValueError(f"zeta {zeta} is out of reach for {craft.id} (J/(C-B) = {mp.J / (mp.C - mp.B):.3g})")
    return K


def _b0(craft: Spacecraft, K: float, spin: float) -> float:
    mp = craft.mass_properties
    return float(theory.damping_b0(mp, K, spin, theory.lambda_improved(mp, K, spin)))  # Eq. 32


def _reshaped(craft: Spacecraft, a_over_b: float | None = None, boom_mass_factor: float = 1.0) -> Spacecraft:
    """The spacecraft with its boom's mass (and inertia) scaled by `boom_mass_factor`, then body 1's A
    B chosen so that the composite A/B is `a_over_b` (None: body 1 unchanged); validated as a file is."""
    I2 = np.diag(np.diag(np.asarray(craft.body2.inertia, dtype=float)) * boom_mass_factor)
    body2 = dataclasses.replace(craft.body2, mass=craft.body2.mass * boom_mass_factor, inertia=_rows(I2))
    scaled = dataclasses.replace(craft, body2=body2)
    if a_over_b is None:
        return _validated(dataclasses.replace(scaled, id=f"{craft.id}-boom{round(100 * boom_mass_factor)}"))
    mp = scaled.mass_properties
    I1 = np.diag(np.asarray(craft.body1.inertia, dtype=float)).copy()
    # body 1's B moves (not A): the boom adds to A and C, so a smaller A could break body 1's triangle
    I1[1] += mp.A / a_over_b - mp.B
    body1 = dataclasses.replace(craft.body1, inertia=_rows(np.diag(I1)))
    return _validated(dataclasses.replace(scaled, id=f"{craft.id}-ab{round(100 * a_over_b)}", body1=body1))


def _rows(matrix: np.ndarray) -> tuple[tuple[float, float, float], ...]:
    return tuple(tuple(float(x) for x in row) for row in matrix)  # type: ignore[return-value]


def _validated(craft: Spacecraft) -> Spacecraft:
    """The spacecraft as its document makes it: the file's rules checked, its warnings worked out."""
    return spacecraft_from_document(spacecraft_to_document(craft), craft.id)


def _linear_class(
    name: str,
    text: str,
    craft_of: Callable[[], Spacecraft],
    rpm: float,
    zeta: float,
    b_over_b0: float | None,
    duration: float,
    model: str = "nonlinear",
    angle_deg: tuple[float, float] = (0.3, 1.0),
    stable: bool = True,
    true_alarms: tuple[str, ...] = (),
    fault: tuple[float, float] | None = None,
    allowed: tuple[str, ...] = (),
    timeline: Callable[[float, float], tuple[Event, ...]] | None = None,
    spring: Spring = Spring.LOW,
) -> CaseClass:
    """A class on a spring for Eq. 40's `zeta` at `rpm` and b = `b_over_b0` b0; `fault` (k_factor,
    b_factor): the hinge physically that far off the design from t = 0 (a hinge_fault event: the monitor
    is told the design, as a flight computer would tell it); `timeline(K, b)`: events instead (a fault
    mid-run, a spring command), from the initial `spring` setting."""

    def build(noise: float, seed: int) -> Scenario:
        base = craft_of()
        spin = rpm * RPM
        K = _spring_for_zeta(base, spin, zeta)
        # b0 (Eq. 32) does not exist past the boundary: there the spacecraft's own dashpot is used
        b = base.hinge.damping if b_over_b0 is None else b_over_b0 * _b0(base, K, spin)
        craft = _with_hinge(base, K, b)
        rng = np.random.default_rng([seed, 0x5C0])
        return Scenario(
            name=name,
            description=text,
            spacecraft=craft,
            spacecraft_source="scorecard",
            duration=duration,
            model=model,
            max_step=0.05,
            initial=dataclasses.replace(_initial(craft, spin, rng, angle_deg), spring=spring),
            sensors=_sensors(noise),
            events=timeline(K, b)
            if timeline is not None
            else ()
            if fault is None
            else (Event(0.0, "hinge_fault", damping=fault[1] * b, k_low=fault[0] * K),),
            document=None,
            seed=seed,
        )

    return CaseClass(name, text, build, stable=stable, true_alarms=true_alarms, allowed=allowed)


def _shipped_class(name: str, text: str, scenario: str, duration: float, **kw: object) -> CaseClass:
    def build(noise: float, seed: int) -> Scenario:
        sc = load_scenario(scenario)
        rng = np.random.default_rng([seed, 0x5C1])
        init = sc.initial
        if any(init.transverse_rates):  # vary the initial nutation like the other classes (its hinge kept)
            varied = _initial(sc.spacecraft, init.spin_rate, rng, (0.5, 1.2))
            init = dataclasses.replace(varied, spring=init.spring, locked=init.locked)
        return dataclasses.replace(
            sc,
            duration=duration,
            initial=init,
            sensors=_sensors(noise),
            seed=seed,
            name=name,
            description=text,
        )

    return CaseClass(name, text, build, **kw)  # type: ignore[arg-type]


def _galileo() -> Spacecraft:
    return load_spacecraft("galileo-like")


def _big_boom() -> Spacecraft:
    return _shipped_craft("unstable_appendage")


def _shipped_craft(scenario: str) -> Spacecraft:
    return load_scenario(scenario).spacecraft


CLASSES: tuple[CaseClass, ...] = (
    _linear_class(
        "medium-boom",
        "Galileo-like boom on a nearly axisymmetric spacecraft (A = 1.02 B), 5 rpm, zeta 0.15, b = 0.5 b0",
        lambda: _reshaped(_galileo(), 1.02),
        5.0,
        0.15,
        0.5,
        2400.0,
    ),
    _linear_class(
        "large-boom-high-spin",
        "20 m boom at 6 rpm, zeta 0.4, b = 2 b0: the appendage roots are real (a 21-s real mode)",
        _big_boom,
        6.0,
        0.4,
        2.0,
        2400.0,
    ),
    _linear_class(
        "elliptical",
        "the medium boom with elliptical nutation: A = 1.4 B",
        lambda: _reshaped(_galileo(), 1.4),
        5.0,
        0.15,
        0.5,
        2400.0,
    ),
    _linear_class(
        "near-boundary",
        "20 m boom at 3 rpm, zeta 0.92, b = b0: a slow real mode governs settling (regime SLOW_REAL_MODE)",
        _big_boom,
        3.0,
        0.92,
        1.0,
        1200.0,
    ),
    _linear_class(
        "fast-decay",
        "20 m boom at 6 rpm, zeta 0.92, b = 0.5 b0: the nutation (tau 26 s) dies in less than its period "
        "(68 s) beside a 22-s real mode",
        _big_boom,
        6.0,
        0.92,
        0.5,
        300.0,
    ),
    _linear_class(
        "static-divergence",
        "a lighter 20 m boom (x0.7) at 3 rpm, zeta 1.05, b = 3000 N m s: the wobble diverges statically",
        lambda: _reshaped(_big_boom(), boom_mass_factor=0.7),
        3.0,
        1.05,
        None,
        600.0,
        stable=False,
        true_alarms=("WOBBLE_DIVERGING",),
    ),
    _shipped_class(
        "past-boundary",
        "the shipped unstable_appendage: a 20 m boom past the boundary (zeta 1.03, b = 3000 N m s), a 97-s "
        "static divergence beside a heavily damped nutation (160-s period)",
        "unstable_appendage",
        600.0,
        stable=False,
        true_alarms=("WOBBLE_DIVERGING",),
    ),
    _shipped_class(
        "stick-slip",
        "Galileo-like science phase with a sticky hinge (0.5 N m): decay, then the damper stalls",
        "stiction",
        1500.0,
        true_alarms=("DAMPER_STALLED",),
        allowed=("TAU_INCONSISTENT", "RESIDUAL_NUTATION_HIGH"),
        linear_decay=False,
    ),
    _shipped_class(
        "torque-step",
        "Galileo-like science phase at rest, 0.5 N m about X from t = 60 s (a new wobble and a nutation)",
        "thruster_step",
        1500.0,
    ),
    # damper health: the medium boom's hinge physically off its design from the start, the monitor told
    # the design (tau is then not the predicted one: TAU_INCONSISTENT is true there too, and allowed)
    *(
        _linear_class(
            name,
            f"the medium boom (5 rpm, zeta 0.15, b = 0.5 b0 by design) with {what}",
            lambda: _reshaped(_galileo(), 1.02),
            5.0,
            0.15,
            0.5,
            2400.0,
            true_alarms=(alarm,),
            fault=fault,
            allowed=("TAU_INCONSISTENT",),
        )
        for name, what, fault, alarm in (
            ("degraded-damping", "its dashpot at half its design b (a leak)", (1.0, 0.5), "DAMPER_DEGRADED"),
            ("stiff-spring", "its spring 1.6x its design K", (1.6, 1.0), "SPRING_MISMATCH"),
            ("soft-spring", "its spring 0.7x its design K", (0.7, 1.0), "SPRING_MISMATCH"),
        )
    ),
    _linear_class(
        "margin-eroded",
        "the medium boom at 5 rpm designed for zeta 0.7 (b = 0.05 b0, margin 0.285) with its spring at half "
        "its design K: zeta 0.93, the measured margin 0.06 below the 0.1 warning while the design's is not",
        lambda: _reshaped(_galileo(), 1.02),
        5.0,
        0.7,
        0.05,
        2400.0,
        true_alarms=("MEASURED_MARGIN_LOW", "SPRING_MISMATCH"),
        fault=(0.5, 1.0),
        allowed=("TAU_INCONSISTENT",),
    ),
    _linear_class(
        "stuck-spring",
        "the medium boom on its high spring, the low one commanded and acked at 200 s but the spring stuck "
        "on high",
        lambda: _reshaped(_galileo(), 1.02),
        5.0,
        0.15,
        0.5,
        2400.0,
        true_alarms=("SPRING_MISMATCH",),
        allowed=("TAU_INCONSISTENT",),
        timeline=lambda K, b: (
            Event(0.0, "hinge_fault", spring_stuck=True),
            Event(200.0, "spring", setting=Spring.LOW),
        ),
        spring=Spring.HIGH,
    ),
    _linear_class(
        "mid-run-leak",
        "the medium boom (5 rpm, zeta 0.15, b = 0.5 b0 by design), its dashpot halved at 300 s (a leak)",
        lambda: _reshaped(_galileo(), 1.02),
        5.0,
        0.15,
        0.5,
        2400.0,
        true_alarms=("DAMPER_DEGRADED",),
        allowed=("TAU_INCONSISTENT",),
        timeline=lambda K, b: (Event(300.0, "hinge_fault", damping=0.5 * b),),
    ),
)


def boundary_class(rpm: float, zeta: float, b_over_b0: float | None, duration: float = 1200.0) -> CaseClass:
    """A class of the 20 m boom (the shipped unstable_appendage's spacecraft) at `rpm`, Eq. 40's `zeta`
    and b = `b_over_b0` x b0 (None: the spacecraft's own dashpot, past the boundary where b0 does not
    exist): a point of a sweep across the stability boundary. Stable and its true alarms from the exact
    analysis."""
    craft = _big_boom()
    spin = rpm * RPM
    K = _spring_for_zeta(craft, spin, zeta)
    b = craft.hinge.damping if b_over_b0 is None else b_over_b0 * _b0(craft, K, spin)
    expect = _expectations(_with_hinge(craft, K, b), K, spin)
    name = f"big-boom {rpm:g} rpm zeta {zeta:g} " + ("b own" if b_over_b0 is None else f"b {b_over_b0:g} b0")
    text = f"the 20 m boom at {rpm:g} rpm, zeta {zeta:g}, " + (
        "its own dashpot" if b_over_b0 is None else f"b = {b_over_b0:g} b0"
    )
    return _linear_class(
        name,
        text,
        _big_boom,
        rpm,
        zeta,
        b_over_b0,
        duration,
        stable=expect["stable"],
        true_alarms=expect["true_alarms"],
    )


def _phase_class(craft: Spacecraft, phase_name: str) -> CaseClass:
    """A class for one phase of an operator's spacecraft: its spin, spring, dashpot and stiction."""
    phase = craft.phase(phase_name)

    def build(noise: float, seed: int) -> Scenario:
        spin = phase.spin_rate_rpm * RPM
        rng = np.random.default_rng([seed, 0x5C2])
        init = dataclasses.replace(_initial(craft, spin, rng, (0.3, 1.0)), spring=phase.spring)
        mp = craft.mass_properties
        modes = exact_modes(mp, craft.hinge.spring(phase.spring), craft.hinge.damping, spin)
        tau = float(modes.governing_tau)
        duration = min(max(6 * tau, 600.0), 6 * 3600.0) if math.isfinite(tau) and tau > 0 else 1200.0
        return Scenario(
            f"{craft.id}-{phase.name}",
            f"{craft.name}, phase {phase.name}",
            craft,
            "spacecraft",
            duration,
            "nonlinear",
            0.05,
            init,
            _sensors(noise),
            (),
            None,
            seed,
        )

    return CaseClass(
        f"{craft.id}/{phase.name}",
        f"{craft.name}, phase {phase.name} ({phase.spin_rate_rpm:g} rpm, {phase.spring} spring)",
        build,
        **_expectations(craft, craft.hinge.spring(phase.spring), phase.spin_rate_rpm * RPM),
    )


def _expectations(craft: Spacecraft, K: float, spin: float) -> dict[str, Any]:
    """What is true for a spacecraft at (K, spin), from the exact analysis and its hinge: which alarms
    are true alarms, which are neither true nor false, whether the decay is the linear mode's."""
    modes = exact_modes(craft.mass_properties, K, craft.hinge.damping, spin)
    regime = Regime(int(modes.regime))
    stiction = craft.hinge.stiction_torque > 0
    true_alarms: tuple[str, ...] = ()
    if regime == Regime.STATIC_DIVERGENCE:
        true_alarms = ("WOBBLE_DIVERGING",)
    elif regime == Regime.OSCILLATORY_INSTABILITY:
        true_alarms = ("NUTATION_GROWING",)
    elif stiction:
        true_alarms = ("DAMPER_STALLED",)
    return {
        "stable": bool(modes.stable),
        "true_alarms": true_alarms,
        "allowed": ("TAU_INCONSISTENT", "RESIDUAL_NUTATION_HIGH") if stiction else (),
        "linear_decay": not stiction,
    }


def _is_spacecraft(spec: str) -> bool:
    if spec in PRESETS:
        return True
    path = Path(spec)
    if path.suffix != ".toml" or not path.is_file():
        return False
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return False  # load_scenario reports it
    return "spacecraft" in doc and "scenario" not in doc


def classes_for(names: Sequence[str] | None) -> list[CaseClass]:
    """The classes to run: built-in classes by name (all if none given); a spacecraft (preset or file)
    gives one class per mission phase; a scenario (shipped name or file) runs as a class of its own."""
    if not names:
        return list(CLASSES)
    out = []
    by_name = {c.name: c for c in CLASSES}
    for n in names:
        if n in by_name:
            out.append(by_name[n])
        elif _is_spacecraft(n):
            craft = load_spacecraft(n)
            out.extend(_phase_class(craft, p.name) for p in craft.phases)
        else:
            if not Path(n).exists() and n not in shipped_scenarios():
                raise UsageError(
                    [
                        f"{n!r} is not a built-in class ({', '.join(by_name)}), a spacecraft preset "
                        f"({', '.join(PRESETS)}), a shipped scenario ({', '.join(shipped_scenarios())}) "
                        "or a file"
                    ],
                    "nutmon evaluate",
                )
            sc = load_scenario(n)  # a bad file: a ScenarioFileError naming each problem
            K = sc.spacecraft.hinge.spring(sc.initial.spring)
            expect = _expectations(sc.spacecraft, K, sc.initial.spin_rate)
            out.append(_shipped_class(sc.name, sc.description, n, sc.duration, **expect))
    return out
