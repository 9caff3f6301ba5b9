"""One scorecard run: simulate a class's scenario, monitor it in memory, score it against the truth.

Truth never comes from the monitor's own theory calls: the decay time constants and growth times come
from the exact eigenvalues of the linear Eqs. 7-9 (`exact.exact_modes`), the hinge's sticking and the
hinge angle's growth from the simulator's truth channels (nonlinear model).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass

import numpy as np

from nutmon.schemas.events import WobbleDivergingValues
from nutmon.schemas.messages import Estimate, EventMessage
from nutmon.schemas.types import EventState, FitState, IdentificationState, Spring
from nutmon.service.evaluate.classes import ALARMS, RATE_HZ, CaseClass, build_run
from nutmon.service.evaluate.honesty import Honesty, honesty
from nutmon.service.monitor import Monitor, MonitorSettings
from nutmon.sim.analysis.exact import exact_modes
from nutmon.sim.dynamics.hinge import PhysicalHinge
from nutmon.sim.dynamics.messages import config_message, telemetry_messages
from nutmon.sim.dynamics.runner import Block, Simulation
from nutmon.sim.files.scenario import (
    Scenario,
)
from nutmon.sim.model.spacecraft import MassProperties

__all__ = ["DIVERGED_BETA", "SLOW_RESOLVED", "CaseScore", "Truth", "run_case"]

DIVERGED_BETA = math.radians(5.0)  # past the boundary scoring ends when the true hinge angle reaches it
SLOW_RESOLVED = 0.1  # a slow mode's error is scored when its 95 % interval is within this share of it
SETTLING_TAUS = 3.0  # after a mid-run hinge change, tau, K and b are scored again after 3 new tau


@dataclass(frozen=True)
class Truth:
    """What is true for one run. Times in s. tau: the oscillating (nutation) mode's decay time constant;
    slow_tau: the slowest non-oscillating decaying mode (nan if none); governing_tau: the slowest mode
    that moves the spin axis; growth_time: e-folding time of a statically diverging mode (nan if none);
    onset: when the class's true alarm becomes true (nan if none); end: where scoring stops; linear_end:
    past the boundary, where the true hinge angle reaches DIVERGED_BETA (the linear roots hold no
    further: the growth time is scored there); period: the oscillation's period; stable: the exact
    analysis's verdict."""

    tau: float
    slow_tau: float
    governing_tau: float
    growth_time: float
    onset: float
    end: float
    period: float = math.nan
    stable: bool = True
    linear_end: float = math.inf
    K: float = math.nan  # N m/rad: the hinge's physical spring (a class's hinge_fault at t = 0 applied)
    b: float = math.nan  # N m s/rad: its physical dashpot
    # per hinge of hinge_track, (t s, tau s): its tau at the spin the spacecraft has at t (`_tau_track`);
    # empty: tau all run
    tau_track: tuple[tuple[tuple[float, float], ...], ...] = ()
    # (from s, K, b): the physical hinge from each change on (`_hinge_track`); empty: K and b all run
    hinge_track: tuple[tuple[float, float, float], ...] = ()
    settling: tuple[tuple[float, float], ...] = ()  # (from, to) s after a mid-run change: not scored

    def tau_at(self, t: float) -> float:
        """The oscillating mode's decay time constant (s) at the true spin and hinge of time t (s)."""
        if not self.tau_track:
            return self.tau
        now = sum(1 for t0, _, _ in self.hinge_track[1:] if t0 <= t)  # the hinge in effect at t
        ts, taus = zip(*self.tau_track[now], strict=True)
        return float(np.interp(t, ts, taus))

    def hinge_at(self, t: float) -> tuple[float, float]:
        """The physical (K N m/rad, b N m s/rad) at t (s)."""
        now = [(K, b) for t0, K, b in self.hinge_track if t0 <= t]
        return now[-1] if now else (self.K, self.b)

    def scored_at(self, t: float) -> bool:
        """Whether an estimate at t (s) is scored on tau, K and b (not while settling after a change)."""
        return not any(t0 <= t < t1 for t0, t1 in self.settling)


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
    start: str = "pure"
    honesty: Honesty | None = None  # None: not scored (a run made before the honesty checks)
    # the hinge's identification: (identified estimates whose K and b intervals both hold the truth,
    # identified estimates), and the last identified K's and b's relative errors (None: never identified)
    hinge_coverage: tuple[int, int] = (0, 0)
    k_error: float | None = None
    b_error: float | None = None


# --- truth -------------------------------------------------------------------------------------------


DAMPER_ALARMS = ("DAMPER_DEGRADED", "SPRING_MISMATCH", "MEASURED_MARGIN_LOW")


def _hinge_track(sc: Scenario) -> tuple[tuple[tuple[float, float, float], ...], float]:
    """((t s, K N m/rad, b N m s/rad) from each time the physical hinge changes on, starting at t = 0;
    the first time it differs from what the monitor is told, the design of the setting commanded (s,
    nan if never): a hinge_fault, or a spring command that a stuck spring acks and does not obey."""
    craft = sc.spacecraft
    hinge = PhysicalHinge.of(craft.hinge, sc.initial.spring)
    told = Spring(sc.initial.spring)
    track = [(0.0, hinge.K, hinge.damping)]
    onset = math.nan
    for e in sorted(sc.events, key=lambda e: e.t):
        if e.kind == "hinge_fault":
            hinge.broken(e)
        elif e.kind == "spring" and e.setting is not None:
            hinge.commanded(e.setting)
            told = Spring(e.setting)
        else:
            continue
        if (hinge.K, hinge.damping) != track[-1][1:]:
            if track[-1][0] == e.t:
                track.pop()
            track.append((e.t, hinge.K, hinge.damping))
        if math.isnan(onset) and (hinge.K, hinge.damping) != (craft.hinge.spring(told), craft.hinge.damping):
            onset = e.t
    return tuple(track), onset


def _truth(sc: Scenario, noise: float, block: Block, cls: CaseClass) -> Truth:
    craft, init = sc.spacecraft, sc.initial
    mp = craft.mass_properties
    track, mismatch = _hinge_track(sc)  # the physics': a damper class breaks it at t = 0 or mid-run
    _, K, b = track[0]
    modes = exact_modes(mp, K, b, init.spin_rate)
    osc = complex(modes.oscillatory_eigenvalue)
    tau = -1.0 / osc.real if osc.real < 0 else math.inf
    period = 2 * math.pi / max(abs(osc.imag), 1e-6)
    onset = math.nan
    if "WOBBLE_DIVERGING" in cls.true_alarms or "NUTATION_GROWING" in cls.true_alarms:
        onset = 0.0  # unstable from the start
    if "DAMPER_STALLED" in cls.true_alarms:
        onset = _stall_onset(block, period, tau)
    if any(a in DAMPER_ALARMS for a in cls.true_alarms):
        onset = mismatch
    end = sc.duration
    if noise > 0 and math.isfinite(tau) and cls.stable and cls.linear_decay:
        # scoring stops when the nutation is down in the noise (amplitude = one sample's sigma): its
        # amplitude is measured over the two periods after the start (or the first event that excites
        # one: not a hinge's fault or a spring command), then decays with each physical hinge's tau
        start = next((e.t for e in sc.events if e.kind not in _QUIET_EVENTS), 0.0)
        i0, i1 = np.searchsorted(block.t, [start + 1.0, start + 1.0 + 2 * period])
        xy = block.rates[i0:i1, :2]
        a0 = max(float(np.max(np.abs(xy - xy.mean(axis=0)))) if len(xy) else 0.0, noise)
        end = min(end, _in_the_noise(mp, track, init.spin_rate, start, a0, noise) + 60.0)
    far = np.flatnonzero(np.abs(block.beta) >= DIVERGED_BETA)
    linear_end = (
        float(block.t[far[0]]) if math.isfinite(float(modes.divergence_time)) and len(far) else math.inf
    )
    return Truth(
        tau=tau,
        tau_track=_tau_track(mp, track, block, period, init.spin_rate),
        hinge_track=track,
        settling=_settling(mp, track, init.spin_rate, end),
        slow_tau=float(modes.slow_real_tau),
        governing_tau=float(modes.governing_tau),
        growth_time=float(modes.divergence_time),
        onset=onset,
        end=end,
        period=period,
        stable=bool(modes.stable),
        linear_end=linear_end,
        K=K,
        b=b,
    )


_QUIET_EVENTS = ("hinge_fault", "spring")  # events that change the hinge but excite no nutation


def _in_the_noise(
    mp: MassProperties,
    track: tuple[tuple[float, float, float], ...],
    spin: float,
    start: float,
    a0: float,
    noise: float,
) -> float:
    """When (s) a nutation of amplitude a0 (rad/s) at `start` decays to `noise` (rad/s), each stretch
    of the run at its physical hinge's exact tau (`_hinge_track`)."""
    a, t = a0, start
    for i, (_, K, b) in enumerate(track):
        t_next = track[i + 1][0] if i + 1 < len(track) else math.inf
        if t_next <= t:
            continue
        tau = _tau_of(mp, K, b, spin)
        if not math.isfinite(tau):
            return math.inf
        t_down = t + tau * math.log(max(a / noise, 1.0))
        if t_down <= t_next:
            return t_down
        a, t = a * math.exp(-(t_next - t) / tau), t_next
    return t


def _tau_of(mp: MassProperties, K: float, b: float, spin: float) -> float:
    """The exact oscillating mode's decay time constant (s; inf if it does not decay)."""
    z = complex(exact_modes(mp, K, b, spin).oscillatory_eigenvalue)
    return -1.0 / z.real if z.real < 0 else math.inf


def _tau_track(
    mp: MassProperties,
    track: tuple[tuple[float, float, float], ...],
    block: Block,
    period: float,
    spin0: float,
) -> tuple[tuple[tuple[float, float], ...], ...]:
    """Per physical hinge of `_hinge_track`: (t, tau) at the end of each nutation period of the run, the
    exact tau of that hinge at the period's mean true w_z (rad/s). One track per hinge over the whole
    run, so that an estimate is judged on its own hinge's (a period that straddles a change would
    otherwise blend the two).

    The spin is not the initial one all run: a generic start's boom swing and the nutation's decay move
    w_z by ~eps^2 (H is kept while energy goes), and tau moves with it. On degraded-damping from a
    generic start w_z settled 9e-5 below its initial value, and the exact tau there is 624.76 s against
    624.55 s at the start's spin, while the monitor said 624.78 [624.66, 624.90]: truth at the start's
    spin called an honest interval a miss for the whole run. Over spin changes under 1e-3 tau is linear
    in the spin (one slope per hinge); beyond that it is interpolated between exact points."""
    if not math.isfinite(period) or spin0 == 0.0:
        return ()
    n = max(1, round(period * RATE_HZ))
    k = len(block.t) // n
    if k < 2:
        return ()
    ends = block.t[n - 1 : k * n : n]
    spins = block.rates[: k * n, 2].reshape(k, n).mean(axis=1)
    lo, hi = float(spins.min()), float(spins.max())
    linear = max(abs(lo / spin0 - 1), abs(hi / spin0 - 1)) < 1e-3
    tracks = []
    for _, K, b in track:
        if linear:
            d = 1e-4 * spin0
            slope = (_tau_of(mp, K, b, spin0 + d) - _tau_of(mp, K, b, spin0 - d)) / (2 * d)
            taus = _tau_of(mp, K, b, spin0) + slope * (spins - spin0)
        else:
            grid = np.linspace(lo, hi, 9)
            taus = np.interp(spins, grid, [_tau_of(mp, K, b, float(w)) for w in grid])
        if not np.all(np.isfinite(taus)):
            return ()
        tracks.append(tuple(zip(ends.tolist(), taus.tolist(), strict=True)))
    return tuple(tracks)


def _settling(
    mp: MassProperties, track: tuple[tuple[float, float, float], ...], spin: float, end: float
) -> tuple[tuple[float, float], ...]:
    """(from, to) s after each mid-run change of the physical hinge: SETTLING_TAUS of the new hinge's
    tau, within which the monitor is not scored on tau, K and b (its window still holds the old hinge;
    the change itself is scored by its alarm's latency)."""
    spans = []
    for t, K, b in track[1:]:
        spans.append((t, min(t + SETTLING_TAUS * _tau_of(mp, K, b, spin), end)))
    return tuple(spans)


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


def _true_spin_changes(block: Block, period: float, threshold: float) -> int:
    """How often the true w_z, averaged over a nutation period, moved by half the monitor's spin-restart
    threshold from where it last did (half: the monitor compares a period's mean with its baseline, which
    may sit either side)."""
    n = max(1, int(period * RATE_HZ)) if math.isfinite(period) else len(block.t)
    w_z = block.rates[:, 2]
    means = [float(np.mean(w_z[i : i + n])) for i in range(0, len(w_z) - n + 1, n)]
    count, ref = 0, means[0] if means else 0.0
    for m in means[1:]:
        if ref and abs(m / ref - 1) > 0.5 * threshold:
            count, ref = count + 1, m
    return count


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


def run_case(
    cls: CaseClass, noise: float, seed: int, settings: MonitorSettings | None = None, start: str = "pure"
) -> CaseScore:
    """Simulate one run of a class from a start (`classes.STARTS`), monitor it, score it."""
    sc = build_run(cls, noise, seed, start)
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
    score = _score(cls, noise, seed, truth, estimates, events, block)
    spin_changes = _true_spin_changes(block, truth.period, (settings or MonitorSettings()).spin_restart)
    growth = (truth.growth_time, truth.linear_end)
    h = honesty(sc, truth.stable, truth.period, growth, spin_changes, estimates, events)
    return dataclasses.replace(score, start=start, honesty=h)


def _slow_error(estimates: list[Estimate], truth: float) -> float | None:
    """The last slow-mode time constant's relative error, where its interval resolves it (95 % bounds
    within SLOW_RESOLVED of it: a mode the start barely excites has an interval that says so, and its
    value is not scored); None otherwise."""
    slow = [e for e in estimates if e.slow_tau is not None]
    if not slow or not math.isfinite(truth):
        return None
    last = slow[-1]
    lo, hi = last.slow_tau_95
    if lo is None or hi is None or max(hi / last.slow_tau - 1, 1 - lo / last.slow_tau) > SLOW_RESOLVED:
        return None
    return last.slow_tau / truth - 1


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
        if not cls.linear_decay or not truth.scored_at(e.t):
            continue
        scored += 1
        lo, hi = e.tau_95
        covered += _inside(truth.tau_at(e.t), lo, hi)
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
        if ev.state == EventState.RAISED and ev.name in DAMPER_ALARMS and ev.t < truth.onset:
            false_alarms[ev.name] = false_alarms.get(ev.name, 0) + 1  # the hinge was still as designed
            continue
        if ev.state == EventState.RAISED:
            raises[ev.name] += 1
            if latency[ev.name] is None:
                latency[ev.name] = ev.t - (truth.onset if math.isfinite(truth.onset) else 0.0)
            g = ev.values.growth_time if isinstance(ev.values, WobbleDivergingValues) else None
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
        with_tau[-1].tau / truth.tau_at(with_tau[-1].t) - 1
        if with_tau and math.isfinite(truth.tau) and cls.linear_decay and cls.stable
        else None
    )
    # after the monitor says the damper stalled, a tau may be shown only as held
    stall_raised = next(
        (ev.t for ev in events if ev.name == "DAMPER_STALLED" and ev.state == EventState.RAISED), math.inf
    )
    held_unlabelled = sum(1 for e in with_tau if e.t >= stall_raised and e.damper_stalled and not e.tau_held)
    slow_error = _slow_error(estimates, truth.slow_tau)
    hinge_coverage, k_error, b_error = _hinge_score(estimates, truth)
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
        hinge_coverage=hinge_coverage,
        k_error=k_error,
        b_error=b_error,
    )


def _hinge_score(
    estimates: list[Estimate], truth: Truth
) -> tuple[tuple[int, int], float | None, float | None]:
    """(identified estimates whose K and b intervals hold the physical hinge's, identified estimates),
    and the last identified estimate's K and b relative errors."""
    ids = [
        (e.t, e.identified)
        for e in estimates
        if e.identified is not None
        and e.identified.state == IdentificationState.IDENTIFIED
        and truth.scored_at(e.t)
    ]
    if not ids or not (math.isfinite(truth.K) and math.isfinite(truth.b)):
        return (0, 0), None, None
    covered = sum(
        _inside(truth.hinge_at(t)[0], *i.k_95) and _inside(truth.hinge_at(t)[1], *i.b_95) for t, i in ids
    )
    t_last, last = ids[-1]
    K, b = truth.hinge_at(t_last)
    k_error = last.k / K - 1 if last.k is not None and K else None
    b_error = last.b / b - 1 if last.b is not None and b else None
    return (covered, len(ids)), k_error, b_error
