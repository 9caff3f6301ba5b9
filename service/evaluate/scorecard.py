"""The scorecard: the monitor run over scenario classes x gyro noise x seeds, scored against truth.

Truth never comes from the monitor's own theory calls: the decay time constants and growth times come
from the exact eigenvalues of the linear Eqs. 7-9 (`exact.exact_modes`), the hinge's sticking and the
hinge angle's growth from the simulator's truth channels (nonlinear model). Each seed draws its own
initial nutation angle and phase, so even noise-free runs differ.

Pure: `run_case` simulates and monitors one (class, noise, seed) in memory and returns a `CaseScore`;
`summarise` folds scores into one `ClassSummary` per (class, noise). The command (`nutmon evaluate`)
and the benchmark parallelise and print.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import statistics
import tomllib
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from nutmon.schemas.errors import UsageError
from nutmon.schemas.messages import Estimate, EventMessage, EventState, FitState
from nutmon.service.monitor import Monitor, MonitorSettings
from nutmon.sim.analysis import theory
from nutmon.sim.analysis.exact import Regime, exact_modes
from nutmon.sim.dynamics.messages import config_message, telemetry_messages
from nutmon.sim.dynamics.runner import Block, Simulation
from nutmon.sim.dynamics.sensors import SensorSpec
from nutmon.sim.files.scenario import (
    InitialState,
    Scenario,
    load_scenario,
    shipped_scenarios,
    transverse_rates_for_nutation,
)
from nutmon.sim.files.spacecraft_file import (
    PRESETS,
    load_spacecraft,
    spacecraft_from_dict,
    spacecraft_to_dict,
)
from nutmon.sim.model.spacecraft import RPM, Spacecraft

__all__ = [
    "ALARMS",
    "CLASSES",
    "NOISE_LEVELS",
    "CaseClass",
    "CaseScore",
    "ClassSummary",
    "Truth",
    "classes_for",
    "coverage_upper_bound",
    "run_case",
    "summarise",
    "verdict",
]

COVERAGE_BAR = 0.9  # the 95 % interval must hold the truth in at least 90 % of the converged estimates
# a row fails on coverage only when the runs show it below the bar at this one-sided confidence: a run's
# estimates share its noise (one run's interval can miss for its whole length), so the run is the unit
COVERAGE_CONFIDENCE = 0.975
GROWTH_BAR = 0.1  # a divergence's growth time within 10 % of the exact real root

NOISE_LEVELS = (0.0, 1e-5, 1e-4)  # rad/s per gyro sample at 10 Hz
RATE_HZ = 10.0
HINGE_NOISE_PER_GYRO = 2.0  # rad of hinge noise per rad/s of gyro noise: the noisy_sensors ratio
# the alarms an operator acts on: any raise of one the class does not expect is a false alarm
ALARMS = ("DAMPER_STALLED", "TAU_INCONSISTENT", "NUTATION_GROWING", "WOBBLE_DIVERGING")


@dataclass(frozen=True)
class Truth:
    """What is true for one run. Times in s. tau: the oscillating (nutation) mode's decay time constant;
    slow_tau: the slowest non-oscillating decaying mode (nan if none); governing_tau: the slowest mode
    that moves the spin axis; growth_time: e-folding time of a statically diverging mode (nan if none);
    onset: when the class's true alarm becomes true (nan if none); end: where scoring stops."""

    tau: float
    slow_tau: float
    governing_tau: float
    growth_time: float
    onset: float
    end: float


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


@dataclass(frozen=True)
class CaseScore:
    """The score of one run. coverage: (estimates whose 95 % tau interval holds the truth, converged
    estimates scored); slow_coverage: the same for the slow real mode. false_alarms: raises per alarm
    name. latency: s from onset to the first raise of each true alarm (None: missed). false_clears: true
    alarms cleared while their condition still held. raises: raises per true alarm (one per episode is
    right). growth_error: relative error of the divergence's reported growth time. final_tau_error:
    relative error of the last tau reported. converge_time: s from the start to the first converged
    estimate. held_unlabelled: estimates showing a tau during a stall without the held label."""

    cls: str
    noise: float
    seed: int
    truth: Truth
    coverage: tuple[int, int]
    slow_coverage: tuple[int, int]
    false_alarms: dict[str, int]
    latency: dict[str, float | None]
    false_clears: int
    raises: dict[str, int]
    growth_error: float | None
    final_tau_error: float | None
    slow_tau_error: float | None
    converge_time: float | None
    held_unlabelled: int
    estimates: int


# --- the classes ---------------------------------------------------------------------------------------


def _sensors(noise: float, seed: int) -> SensorSpec:
    return SensorSpec(
        rate_hz=RATE_HZ,
        truth_rate_hz=RATE_HZ,  # truth at every sample: the onsets come from it
        gyro_noise_density=noise / math.sqrt(RATE_HZ),
        hinge_noise=HINGE_NOISE_PER_GYRO * noise,
        seed=seed,
    )


def _initial(
    craft: Spacecraft, spin: float, rng: np.random.Generator, angle_deg: tuple[float, float]
) -> InitialState:
    angle = math.radians(rng.uniform(*angle_deg))
    wx, wy = transverse_rates_for_nutation(craft, spin, angle, rng.uniform(0, 2 * math.pi))
    return InitialState(spin, "low", False, (wx, wy), 0.0, 0.0)


def _with_hinge(craft: Spacecraft, K: float, b: float, stiction: float = 0.0) -> Spacecraft:
    high = max(craft.hinge.k_high, K)
    hinge = dataclasses.replace(craft.hinge, k_low=K, k_high=high, damping=b, stiction_torque=stiction)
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
    B chosen so that the composite A/B is `a_over_b` (None: body 1 unchanged)."""
    doc = spacecraft_to_dict(craft)
    b2 = doc["body2"]
    b2["mass"] *= boom_mass_factor
    b2["inertia"] = [float(np.asarray(v).flat[0]) * boom_mass_factor for v in _diag(b2["inertia"])]
    mp = spacecraft_from_dict(doc).mass_properties
    if a_over_b is None:
        doc["spacecraft"]["id"] = f"{craft.id}-boom{round(100 * boom_mass_factor)}"
        return spacecraft_from_dict(doc)
    I1 = _diag(doc["body1"]["inertia"])
    # body 1's B moves (not A): the boom adds to A and C, so a smaller A could break body 1's triangle
    doc["body1"]["inertia"] = [I1[0], I1[1] + (mp.A / a_over_b - mp.B), I1[2]]
    doc["spacecraft"]["id"] = f"{craft.id}-ab{round(100 * a_over_b)}"
    return spacecraft_from_dict(doc)


def _diag(inertia: object) -> list[float]:
    arr = np.asarray(inertia, dtype=float)
    return [float(v) for v in (np.diag(arr) if arr.ndim == 2 else arr)]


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
) -> CaseClass:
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
            initial=_initial(craft, spin, rng, angle_deg),
            sensors=_sensors(noise, seed),
            events=(),
            document={},
        )

    return CaseClass(name, text, build, stable=stable, true_alarms=true_alarms)


def _shipped_class(name: str, text: str, scenario: str, duration: float, **kw: object) -> CaseClass:
    def build(noise: float, seed: int) -> Scenario:
        sc = load_scenario(scenario)
        rng = np.random.default_rng([seed, 0x5C1])
        init = sc.initial
        if any(init.transverse_rates):  # vary the initial nutation like the other classes
            init = _initial(sc.spacecraft, init.spin_rate, rng, (0.5, 1.2))
        return dataclasses.replace(
            sc, duration=duration, initial=init, sensors=_sensors(noise, seed), name=name, description=text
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
            _sensors(noise, seed),
            (),
            {},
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


# --- truth -------------------------------------------------------------------------------------------


def _truth(sc: Scenario, noise: float, block: Block, cls: CaseClass) -> Truth:
    craft, init = sc.spacecraft, sc.initial
    mp = craft.mass_properties
    K, b = craft.hinge.k_low, craft.hinge.damping
    modes = exact_modes(mp, K, b, init.spin_rate)
    osc = complex(modes.oscillatory_eigenvalue)
    tau = -1.0 / osc.real if osc.real < 0 else math.inf
    period = 2 * math.pi / max(abs(osc.imag), 1e-6)
    onset = math.nan
    if "WOBBLE_DIVERGING" in cls.true_alarms or "NUTATION_GROWING" in cls.true_alarms:
        onset = 0.0  # unstable from the start
    if "DAMPER_STALLED" in cls.true_alarms:
        onset = _stall_onset(block, period, tau)
    end = sc.duration
    if noise > 0 and math.isfinite(tau) and cls.stable and cls.linear_decay:
        # scoring stops when the nutation is down in the noise (amplitude = one sample's sigma): its
        # amplitude is measured over the two periods after the start (or the first event)
        start = next((e.t for e in sc.events), 0.0)
        i0, i1 = np.searchsorted(block.t, [start + 1.0, start + 1.0 + 2 * period])
        xy = block.rates[i0:i1, :2]
        a0 = max(float(np.max(np.abs(xy - xy.mean(axis=0)))) if len(xy) else 0.0, noise)
        end = min(end, start + 60.0 + tau * math.log(a0 / noise))
    return Truth(
        tau=tau,
        slow_tau=float(modes.slow_real_tau),
        governing_tau=float(modes.governing_tau),
        growth_time=float(modes.divergence_time),
        onset=onset,
        end=end,
    )


def _stall_onset(block: Block, period: float, tau: float, share: float = 0.2) -> float:
    """When the damper stalls (s): the first time the true nutation's decay rate, over a nutation period,
    falls below `share` of the linear mode's 1/tau (stick-slip sticks for ever longer each cycle; the
    damper then does less than a fifth of its job)."""
    n = max(2, int(period * RATE_HZ))
    w_y = block.rates[:, 1]
    amps = [(block.t[k], float(np.ptp(w_y[k : k + n])) / 2) for k in range(0, len(w_y) - n, n)]
    for (_, a0), (t1, a1) in itertools.pairwise(amps):
        if a0 > 0 and a1 > 0 and math.log(a0 / a1) / period < share / tau:
            return float(t1)
    return math.nan


def _hinge_growing(block: Block, t: float, window: float) -> bool:
    """Whether |beta| (truth, mean over `window` s) is larger now than a window before t by more than
    1 % (an e-folding time of 100 windows: a hinge settling at a new angle is not diverging)."""
    i1 = np.searchsorted(block.t, t)
    n = max(1, int(window * RATE_HZ))
    if i1 < 2 * n:
        return True
    now = np.mean(block.beta[i1 - n : i1])
    before = np.mean(block.beta[i1 - 2 * n : i1 - n])
    return bool(abs(now) > abs(before) * 1.01)


# --- one run ----------------------------------------------------------------------------------------


def run_case(cls: CaseClass, noise: float, seed: int, settings: MonitorSettings | None = None) -> CaseScore:
    """Simulate one run of a class, monitor it, score it."""
    sc = cls.build(noise, seed)
    sim = Simulation(sc)
    monitor = Monitor(settings)
    rejected = [
        e.text
        for _, e in monitor.configure(config_message(sim, 0, "start")).events
        if e.name == "BAD_MESSAGE"
    ]
    if rejected:
        raise ValueError(f"{cls.name}: the monitor refused the configuration: {rejected[0]}")
    block = sim.advance(sim.total_samples)
    truth = _truth(sc, noise, block, cls)
    estimates: list[Estimate] = []
    events: list[EventMessage] = []
    for msg in telemetry_messages(sc.craft_id, block):
        if msg.t > truth.end:
            break
        out = monitor.telemetry(msg)
        estimates.extend(e for _, e in out.estimates)
        events.extend(e for _, e in out.events)
    return _score(cls, noise, seed, truth, estimates, events, block)


def _inside(x: float, lo: float | None, hi: float | None) -> bool:
    """x within [lo, hi], a missing bound being open."""
    return (lo if lo is not None else 0.0) <= x <= (hi if hi is not None else math.inf)


def _score(
    cls: CaseClass,
    noise: float,
    seed: int,
    truth: Truth,
    estimates: list[Estimate],
    events: list[EventMessage],
    block: Block,
) -> CaseScore:
    """Score one run's estimates and events against its truth (see `CaseScore`)."""
    covered = scored = slow_covered = slow_scored = 0
    converge_time = None
    for e in estimates:
        if e.state != FitState.CONVERGED or e.tau is None:
            continue
        if converge_time is None:
            converge_time = e.t
        if not cls.linear_decay:
            continue
        scored += 1
        lo, hi = e.tau_95
        covered += _inside(truth.tau, lo, hi)
        if e.slow_tau is not None and math.isfinite(truth.slow_tau):
            slow_scored += 1
            slow_covered += _inside(truth.slow_tau, *e.slow_tau_95)
    false_alarms = {a: 0 for a in ALARMS if a not in cls.true_alarms and a not in cls.allowed}
    raises = {a: 0 for a in cls.true_alarms}
    latency: dict[str, float | None] = {a: None for a in cls.true_alarms}
    false_clears = 0
    growth_error = None
    for ev in events:
        if ev.name in false_alarms and ev.state == EventState.RAISED:
            false_alarms[ev.name] += 1
        if ev.name not in cls.true_alarms:
            continue
        if ev.state == EventState.RAISED:
            raises[ev.name] += 1
            if latency[ev.name] is None:
                latency[ev.name] = ev.t - (truth.onset if math.isfinite(truth.onset) else 0.0)
            g = ev.values.get("growth_time") if isinstance(ev.values, dict) else None
            if (
                ev.name == "WOBBLE_DIVERGING"
                and g
                and growth_error is None
                and math.isfinite(truth.growth_time)
            ):
                growth_error = g / truth.growth_time - 1
        elif ev.state == EventState.CLEARED and ev.name == "WOBBLE_DIVERGING":
            false_clears += _hinge_growing(block, ev.t, 30.0)
    with_tau = [e for e in estimates if e.tau is not None]
    final = (
        with_tau[-1].tau / truth.tau - 1
        if with_tau and math.isfinite(truth.tau) and cls.linear_decay and cls.stable
        else None
    )
    # after the monitor says the damper stalled, a tau may be shown only as held
    stall_raised = next(
        (ev.t for ev in events if ev.name == "DAMPER_STALLED" and ev.state == EventState.RAISED), math.inf
    )
    held_unlabelled = sum(1 for e in with_tau if e.t >= stall_raised and e.damper_stalled and not e.tau_held)
    slow = [e.slow_tau for e in estimates if e.slow_tau is not None]
    slow_error = slow[-1] / truth.slow_tau - 1 if slow and math.isfinite(truth.slow_tau) else None
    return CaseScore(
        cls.name,
        noise,
        seed,
        truth,
        (covered, scored),
        (slow_covered, slow_scored),
        false_alarms,
        latency,
        false_clears,
        raises,
        growth_error,
        final,
        slow_error,
        converge_time,
        held_unlabelled,
        len(estimates),
    )


# --- the table ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ClassSummary:
    """One (class, noise) row: runs, coverage (share of converged estimates whose 95 % interval holds the
    truth; None when none converged), false alarms (total raises, by name), true-alarm latency (median s;
    misses), final |tau error| (median, max), median time to converge (s; runs that never did)."""

    cls: str
    noise: float
    runs: int
    covered: int
    scored: int
    slow_covered: int
    slow_scored: int
    false_alarms: dict[str, int]
    latency_median: float | None
    missed: int
    false_clears: int
    extra_raises: int
    growth_error_max: float | None
    final_error_median: float | None
    final_error_max: float | None
    slow_error_max: float | None
    converge_median: float | None
    never_converged: int
    held_unlabelled: int
    tau_truth: float
    notes: list[str] = field(default_factory=list)
    # (covered, scored) of each run, for the coverage's confidence bound; the same for the slow mode
    coverage_runs: tuple[tuple[int, int], ...] = ()
    slow_coverage_runs: tuple[tuple[int, int], ...] = ()

    @property
    def coverage(self) -> float | None:
        return self.covered / self.scored if self.scored else None

    @property
    def slow_coverage(self) -> float | None:
        """The same for the slow real mode's interval (converged estimates that report one)."""
        return self.slow_covered / self.slow_scored if self.slow_scored else None


def coverage_upper_bound(
    runs: Sequence[tuple[int, int]], confidence: float = COVERAGE_CONFIDENCE
) -> float | None:
    """One-sided upper confidence bound on the coverage of a row's intervals, from each run's (covered,
    scored): the pooled share plus Student's t times its standard error between runs (the ratio
    estimator's, with the run as the independent unit). None when nothing was scored.

    A run's estimates are not independent trials: they share the run's noise, and a run whose fit is 3
    sigma off misses for its whole length. Measured on medium-boom at 1e-4 rad/s over 100 seeds: the
    interval holds the truth in 95-96 % of the runs at every point of the run (first converged estimate
    to last), yet 12 % of single runs hold it in under 90 % of their estimates; seeds 0-2 pooled give
    71.5 %. A bar on the pooled share alone fails honest intervals by chance whenever runs are few.
    With one run there is no spread to measure: the bound is the share itself."""
    runs = [(c, n) for c, n in runs if n > 0]
    if not runs:
        return None
    covered, scored = sum(c for c, _ in runs), sum(n for _, n in runs)
    share = covered / scored
    if len(runs) < 2:
        return share
    from scipy.stats import t as student_t

    mean_n = scored / len(runs)
    spread = sum(((c - share * n) / mean_n) ** 2 for c, n in runs) / (len(runs) - 1)
    se = math.sqrt(spread / len(runs))
    return share + float(student_t.ppf(confidence, len(runs) - 1)) * se


def _median(xs: Iterable[float]) -> float | None:
    xs = list(xs)
    return statistics.median(xs) if xs else None


def summarise(scores: Iterable[CaseScore]) -> list[ClassSummary]:
    groups: dict[tuple[str, float], list[CaseScore]] = {}
    for s in scores:
        groups.setdefault((s.cls, s.noise), []).append(s)
    out = []
    for (cls, noise), runs in groups.items():
        fa: dict[str, int] = {}
        for r in runs:
            for k, v in r.false_alarms.items():
                fa[k] = fa.get(k, 0) + v
        lat = [v for r in runs for v in r.latency.values() if v is not None]
        missed = sum(v is None for r in runs for v in r.latency.values())
        finals = [abs(r.final_tau_error) for r in runs if r.final_tau_error is not None]
        growth = [abs(r.growth_error) for r in runs if r.growth_error is not None]
        slow = [abs(r.slow_tau_error) for r in runs if r.slow_tau_error is not None]
        out.append(
            ClassSummary(
                cls=cls,
                noise=noise,
                runs=len(runs),
                covered=sum(r.coverage[0] for r in runs),
                scored=sum(r.coverage[1] for r in runs),
                slow_covered=sum(r.slow_coverage[0] for r in runs),
                slow_scored=sum(r.slow_coverage[1] for r in runs),
                false_alarms=fa,
                latency_median=_median(lat),
                missed=missed,
                false_clears=sum(r.false_clears for r in runs),
                extra_raises=sum(max(n - 1, 0) for r in runs for n in r.raises.values()),
                growth_error_max=max(growth) if growth else None,
                final_error_median=_median(finals),
                final_error_max=max(finals) if finals else None,
                slow_error_max=max(slow) if slow else None,
                converge_median=_median(r.converge_time for r in runs if r.converge_time is not None),
                never_converged=sum(r.converge_time is None for r in runs),
                held_unlabelled=sum(r.held_unlabelled for r in runs),
                tau_truth=runs[0].truth.tau,
                coverage_runs=tuple(r.coverage for r in runs),
                slow_coverage_runs=tuple(r.slow_coverage for r in runs),
            )
        )
    return out


def verdict(row: ClassSummary) -> list[str]:
    """Why a row fails its bar (empty: it passes)."""
    why = []
    for label, share, runs in (
        ("coverage", row.coverage, row.coverage_runs),
        ("slow-mode coverage", row.slow_coverage, row.slow_coverage_runs),
    ):
        upper = coverage_upper_bound(runs)
        if share is not None and upper is not None and upper < COVERAGE_BAR:
            why.append(
                f"{label} {share:.1%} < {COVERAGE_BAR:.0%} (its {COVERAGE_CONFIDENCE:.1%} upper bound "
                f"{upper:.1%} over {len(runs)} runs)"
            )
    for name, n in row.false_alarms.items():
        if n:
            why.append(f"{n} false {name}")
    if row.missed:
        why.append(f"{row.missed} true alarms missed")
    if row.false_clears:
        why.append(f"{row.false_clears} cleared while the condition held")
    if row.extra_raises:
        why.append(f"{row.extra_raises} raises beyond one per episode")
    if row.growth_error_max is not None and row.growth_error_max > GROWTH_BAR:
        why.append(f"growth time off by {row.growth_error_max:.0%}")
    if row.held_unlabelled:
        why.append(f"{row.held_unlabelled} stale tau values not labelled held")
    return why
