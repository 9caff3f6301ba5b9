"""The monitor core: per-spacecraft estimation, predictions, checks and events, on message time.

`Monitor` takes messages (telemetry and configuration, from the bus or a recording) and returns what to
publish as message structs: estimates (every `estimate_period` of message time), events and
housekeeping. It is pure in the sense that matters: no I/O, no wall clock, deterministic; live,
accelerated and replayed runs give the same outputs for the same messages.

The parts, one job each: `telemetry_input` (decoding, sequence tracking), `fit_window` (the
baseline and the data since the last restart), `estimators` (the fits), `monitor_checks` (the event
conditions), `monitor_settings` (every threshold). `CraftMonitor` runs them for one spacecraft.

Nutation angle, precisely: the half-cone angle of body 1's Z axis about H due to the nutation alone,
theta = atan(|H_t,n|_max / (C Omega)), with H_t,n = (A w_xn + J' beta_dot_n, B w_yn - J beta_n Omega)
(Eq. 19) and |.|_max the semi-major axis of the ellipse it traces over a cycle. The wobble (the constant
parts, Eq. 6) is reported separately.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import msgspec

from nutmon.schemas.codec import CraftPattern, MessageError, convert_as, decode_as
from nutmon.schemas.errors import InputFileError
from nutmon.schemas.messages import (
    Config,
    Estimate,
    EstimatorStatus,
    EventMessage,
    FitState,
    Housekeeping,
    Predicted,
    Spring,
    Telemetry,
    Window,
    Wobble,
)
from nutmon.service.estimators import FitResult, TauInterval, tau_interval
from nutmon.service.monitor.checks import (
    Conditions,
    DriftTracker,
    divergence_check,
    fit_checks,
    json_float,
    margin_checks,
    stall_checks,
)
from nutmon.service.monitor.events import (
    ConfigurationValues,
    CraftValues,
    Event,
    ReasonValues,
    report,
)
from nutmon.service.monitor.fit_window import Baseline, FitWindow, Recent, make_baseline
from nutmon.service.monitor.settings import Z95, MonitorSettings
from nutmon.service.monitor.telemetry_input import SequenceTracker, decode_telemetry, parse_telemetry
from nutmon.sim.analysis import theory
from nutmon.sim.analysis.exact import Regime
from nutmon.sim.files.spacecraft_file import spacecraft_from_dict
from nutmon.sim.model.spacecraft import Spacecraft

__all__ = [
    "CraftMonitor",
    "HingeState",
    "Monitor",
    "MonitorSettings",
    "Outputs",
    "check_telemetry",
    "decode_telemetry",
    "parse_telemetry",
]

_DEFAULT_RATE = 10.0  # Hz: sizes the averaging blocks when neither configured nor measured yet


@dataclass(frozen=True)
class HingeState:
    spring: Spring
    locked: bool


def check_telemetry(doc: Any) -> str | None:
    """Why a decoded telemetry document is unusable (the contract's checks), or None if it is fine."""
    return parse_telemetry(doc)[1]


class _Fitted(NamedTuple):
    """An estimate's fields from its fit and tau interval (JSON floats: None where absent or not
    finite)."""

    nutation_frequency: float | None
    tau: float | None
    tau_sigma: float | None
    tau_95: tuple[float | None, float | None]
    decay_rate: float | None
    decay_rate_sigma: float | None
    growth_time: float | None
    t_span: float | None
    tau_sigma_model: float | None
    has_tau: bool  # a tau to show (held or fresh)
    slow_tau: float | None
    slow_tau_95: tuple[float | None, float | None]


class CraftMonitor:
    """Estimation and checks for one spacecraft."""

    def __init__(
        self,
        craft: Spacecraft,
        hinge: HingeState,
        settings: MonitorSettings,
        sample_rate: float | None = None,
    ) -> None:
        self.craft = craft
        self.mp = craft.mass_properties
        self.settings = settings
        self.hinge = hinge
        self.input = SequenceTracker(sample_rate=sample_rate)
        self.counters = self.input.counters
        self.conditions = Conditions()
        self.drift = DriftTracker()
        self.baseline: Baseline | None = None
        self.window: FitWindow | None = None
        self._next_estimate = 0.0
        self._next_housekeeping = 0.0
        self._spin_sum, self._spin_count = 0.0, 0
        self._last_repredict = -math.inf  # s: the last re-prediction for a spin change
        self._predicted_for: tuple[Baseline, HingeState, Predicted] | None = None  # (frozen) per baseline
        self._interval_of: tuple[FitResult, TauInterval] | None = None  # the last fit's (frozen both)
        self._fitted_for: tuple[FitResult | None, TauInterval | None, _Fitted] | None = None

    @property
    def K(self) -> float:
        return self.craft.hinge.spring(self.hinge.spring)

    @property
    def last_t(self) -> float | None:
        return self.input.last_t

    def _repredict(self, spin: float) -> None:
        self.baseline = make_baseline(self.craft, self.K, self.hinge.locked, spin, self.settings)

    def _restart(self, t: float, reason: str, same_dynamics: bool = False) -> list[Event]:
        """A new fit window. same_dynamics: the spacecraft's modes did not change (a new constant torque,
        a damper moving again), so the last converged tau is handed on, held, until the new fit converges;
        a converged tau is never thrown away for that."""
        assert self.baseline is not None
        self.counters.restarts += 1
        period = self.baseline.period
        held = self.window.best_held() if same_dynamics and self.window is not None else None
        self.window = FitWindow(t, self.baseline, self.input.sample_rate or _DEFAULT_RATE, self.settings)
        self.window.held = held
        lo, hi = self.settings.drift_block_range
        self.drift.block_len = min(max(period * self.settings.drift_block_periods, lo), hi)
        self.conditions.restart(period, self.settings, self.drift.block_len)
        return [report(t, "ESTIMATOR_RESTARTED", f"estimators restarted: {reason}", ReasonValues(reason))]

    # --- input -----------------------------------------------------------------------------------

    def ingest(self, msg: Telemetry) -> tuple[Sequence[Estimate], list[Event]]:
        """One validated telemetry message; returns (estimates, events)."""
        accepted, events, resynced = self.input.accept(msg)
        if not accepted:
            return [], events
        hinge = self.hinge
        if resynced or self.baseline is None or msg.spring != hinge.spring or msg.locked != hinge.locked:
            events = self._transitions(msg, events, resynced)
        t = msg.t
        w_x, w_y, w_z = msg.rates
        self._spin_sum += w_z
        self._spin_count += 1
        self.drift.add(t, msg.beta, w_y)
        self.window.add(t, w_x, w_y, msg.beta)  # type: ignore[union-attr]
        if t < self._next_estimate:
            if events:
                self.counters.events += len(events)
            return _NO_ESTIMATES, events  # most samples
        est, more = self._estimate(t)
        events += more
        p = self.settings.estimate_period
        self._next_estimate += p * max(1, math.floor((t - self._next_estimate) / p) + 1)
        self.counters.events += len(events)
        return [est], events

    def _transitions(self, msg: Telemetry, events: list[Event], resynced: bool) -> list[Event]:
        """A new run, the first sample, a hinge change: re-baseline and restart (`events` extended)."""
        if resynced and self.baseline is not None:  # a new run: what came before says nothing now
            self._spin_sum, self._spin_count = 0.0, 0
            self.drift = DriftTracker()
            events += self._restart(msg.t, "telemetry sequence resynchronised")
            self._schedule(msg.t)
        t, w_z = msg.t, msg.rates[2]
        if self.baseline is None:
            self._repredict(abs(w_z))
            events += self._restart(t, "first telemetry")
            self._schedule(t)
        if msg.spring != self.hinge.spring or msg.locked != self.hinge.locked:
            hinge = HingeState(msg.spring, msg.locked)
            old = self.hinge
            self.hinge = hinge
            self._repredict(self.baseline.spin if self.baseline.spin else abs(w_z))  # type: ignore[union-attr]
            events.append(
                report(
                    t,
                    "CONFIGURATION_CHANGED",
                    f"hinge {old.spring}{' locked' if old.locked else ''} -> "
                    f"{hinge.spring}{' locked' if hinge.locked else ''}: predictions re-baselined",
                    ConfigurationValues(spring=hinge.spring, locked=hinge.locked, K=self.K),
                )
            )
            events += self._restart(t, "spring or lockout change")
        return events

    def _schedule(self, t: float) -> None:
        """The next estimate on the estimate-period grid after t, housekeeping a period after t."""
        p = self.settings.estimate_period
        self._next_estimate = (math.floor(t / p) + 1) * p
        self._next_housekeeping = t + self.settings.housekeeping_period

    def housekeeping_due(self, t: float) -> bool:
        if self.baseline is not None and t >= self._next_housekeeping:
            self._next_housekeeping += self.settings.housekeeping_period
            return True
        return False

    # --- estimation ------------------------------------------------------------------------------

    def _spin_change(self, t: float) -> tuple[float, list[Event]]:
        """The mean spin rate since the last estimate (rad/s); re-baseline and restart on a change."""
        assert self.baseline is not None
        spin_now = self._spin_sum / self._spin_count if self._spin_count else (self.baseline.spin or 0.0)
        self._spin_sum, self._spin_count = 0.0, 0
        if self.baseline.spin and abs(spin_now / self.baseline.spin - 1) > self.settings.spin_restart:
            if self.conditions["WOBBLE_DIVERGING"].active:
                # the spin falls because the boom swings out: re-predict, at most once a nutation period,
                # without restarting estimators that have nothing steady to fit
                if t - self._last_repredict < self.baseline.period:
                    return spin_now, []
                self._repredict(spin_now)
                self._last_repredict = t
                text = f"spin rate now {spin_now:.5g} rad/s (diverging): re-predicted"
                return spin_now, [
                    report(t, "CONFIGURATION_CHANGED", text, ConfigurationValues(spin_rate=spin_now))
                ]
            self._repredict(spin_now)
            self._last_repredict = t
            return spin_now, [
                report(
                    t,
                    "CONFIGURATION_CHANGED",
                    f"spin rate now {spin_now:.5g} rad/s: re-baselined",
                    ConfigurationValues(spin_rate=spin_now),
                ),
                *self._restart(t, "spin rate change"),
            ]
        return spin_now, []

    def _estimate(self, t: float) -> tuple[Estimate, list[Event]]:
        spin, events = self._spin_change(t)
        assert self.window is not None and self.baseline is not None
        base = self.baseline
        recent = self.window.recent_cycles(self.mp, self.hinge.locked, spin)
        if recent.nutation_angle is not None:
            events += self._stall(t, recent)
        w = self.window
        diverging = self.conditions["WOBBLE_DIVERGING"].active  # a drifting wobble, not a step
        steady = not (w.stalled or diverging) and all(map(math.isfinite, recent.dc))
        if steady and w.wobble_stepped(t, recent):
            events += self._restart(t, "wobble step (a new constant torque)", same_dynamics=True)
        fit_state, fit = self.window.advance_fit(t)
        if diverging and fit_state in (FitState.CONVERGING, FitState.CONVERGED, FitState.GROWING):
            # a static divergence: the wobble grows, so the damped-mode model (a constant wobble) does not
            # hold, whatever its fit says (the fit follows a frequency near 0 there and its verdict would
            # follow rounding)
            fit_state = FitState.MODEL_MISMATCH
        fresh = fit_state in (FitState.CONVERGED, FitState.GROWING)
        shown, held_at = fit, (self.window.fit_t if fit_state == FitState.STALLED else t)
        if not fresh and (best := self.window.best_held()) is not None:
            shown, held_at = best  # a stall, or a restart not converged again: the last good tau, held
        interval = self._tau_interval(shown) if shown is not None else None
        held = shown is not fit or fit_state == FitState.STALLED
        if fit is not None and not held:
            i = interval if shown is fit and interval is not None else self._tau_interval(fit)
            events += fit_checks(
                self.conditions,
                t,
                self.baseline.prediction,
                i.alpha,
                i.sigma_alpha,
                i.lo,
                i.hi,
                fit_state,
                self.settings,
            )
        w = self.window
        # the nutation as the divergence fit's nuisance: as measured once converged, else as predicted
        good = w.last_converged[0] if w.last_converged is not None else None
        oscillation = (good.alpha, good.lam) if good is not None else (base.alpha_seen, base.lam_pred)
        events += divergence_check(self.conditions, t, self.drift, self.settings, oscillation)
        events += margin_checks(
            self.conditions, t, self.baseline.prediction, self.baseline.spin, self.K, self.settings
        )
        self.counters.estimates += 1
        age = t - held_at if held else 0.0
        return self._message(t, spin, fit_state, shown, interval, recent, held, age), events

    def _tau_interval(self, fit: FitResult) -> TauInterval:
        """`tau_interval` of a fit, once per fit (a fit is kept for many estimates between refits)."""
        cached = self._interval_of
        if cached is not None and cached[0] is fit:
            return cached[1]
        interval = tau_interval(fit)
        self._interval_of = (fit, interval)
        return interval

    def _stall(self, t: float, recent: Recent) -> list[Event]:
        """The stall checks; a damper moving again restarts the fit."""
        assert self.window is not None
        events, stalled = stall_checks(
            self.conditions,
            t,
            self.hinge.locked,
            self.window.stalled,
            recent.beta_ratio,
            recent.beta_ratio_sigma,
            recent.nutation_angle,
            recent.a_y,
            recent.noise_y,
            self.craft.requirements.max_residual_nutation,
            self.settings,
        )
        if stalled != self.window.stalled:
            self.window.stalled = stalled
            if not stalled:
                events += self._restart(t, "damper moving again", same_dynamics=True)
        return events

    def _message(
        self,
        t: float,
        spin: float,
        fit_state: FitState,
        fit: FitResult | None,
        i: TauInterval | None,
        recent: Recent,
        held: bool,
        age: float,
    ) -> Estimate:
        """The estimate message (craft and seq are set by `Monitor`)."""
        assert self.window is not None
        # Python floats: numpy's per-operation overhead on 3-vectors is most of a message's cost
        dc, dc_sigma = recent.dc, recent.dc_sigma
        finite = all(map(math.isfinite, dc))
        zeta_w = None
        significant = (
            finite
            and abs(dc[1]) > self.settings.zeta_wobble_sigmas * dc_sigma[1]
            and abs(dc[2]) > self.settings.zeta_wobble_sigmas * dc_sigma[2]
        )
        if significant:
            # Eq. 46: beta_w / w_yw = -J Omega/(K + J Omega^2), so zeta = -J Omega (beta_w/w_yw)/(C - B)
            zeta_w = -self.mp.J * spin * (dc[2] / dc[1]) / (self.mp.C - self.mp.B)
        wobble_angle = float(theory.wobble_angle(self.mp, spin, *dc)) if finite else None
        stalled = self.window.stalled
        fitted = self._fitted(fit, i)
        return Estimate(
            craft="",
            seq=0,
            t=t,
            state=fit_state,
            spin_rate=spin,
            spring=self.hinge.spring,
            locked=self.hinge.locked,
            nutation_angle=json_float(recent.nutation_angle),
            nutation_frequency=fitted.nutation_frequency,
            tau=fitted.tau,
            tau_sigma=fitted.tau_sigma,
            tau_95=fitted.tau_95,
            decay_rate=fitted.decay_rate,
            decay_rate_sigma=fitted.decay_rate_sigma,
            growth_time=fitted.growth_time,
            wobble=Wobble(json_float(dc[0]), json_float(dc[1]), json_float(dc[2]), json_float(wobble_angle)),
            zeta_from_wobble=json_float(zeta_w),
            damper_stalled=stalled,
            residual_nutation=json_float(recent.nutation_angle) if stalled else None,
            window=Window(self.window.start, len(self.window.blocks), fitted.t_span),
            predicted=self._predicted(),
            tau_sigma_model=fitted.tau_sigma_model,
            tau_held=held and fitted.has_tau,
            tau_age=json_float(age) if fitted.has_tau else None,
            slow_tau=fitted.slow_tau,
            slow_tau_95=fitted.slow_tau_95,
        )

    def _fitted(self, fit: FitResult | None, i: TauInterval | None) -> _Fitted:
        """The estimate's fields that come from the fit and its interval alone: the same for every
        estimate until the next refit (a fit is kept for many estimates), so made once per (fit, i)."""
        cached = self._fitted_for
        if cached is not None and cached[0] is fit and cached[1] is i:
            return cached[2]
        hi = i.hi if i is not None else None
        slow = _slow_mode(fit)
        fitted = _Fitted(
            nutation_frequency=json_float(fit.lam if fit is not None else None),
            tau=json_float(i.tau if i else None),
            tau_sigma=json_float(i.sigma_tau if i else None),
            tau_95=(
                json_float(i.lo if i else None),
                json_float(hi) if hi is not None and math.isfinite(hi) else None,
            ),
            decay_rate=json_float(i.alpha if i else None),
            decay_rate_sigma=json_float(i.sigma_alpha if i else None),
            growth_time=json_float(i.growth if i else None),
            t_span=json_float(fit.t_span if fit is not None else None),
            tau_sigma_model=json_float(_model_sigma_tau(fit) if fit is not None and i is not None else None),
            has_tau=i is not None and i.tau is not None,
            slow_tau=json_float(slow[0]),
            slow_tau_95=(json_float(slow[1]), json_float(slow[2])),
        )
        self._fitted_for = (fit, i, fitted)
        return fitted

    def _predicted(self) -> Predicted:
        """The predictions in the estimate: the same (frozen) struct until a re-baseline or hinge change."""
        assert self.baseline is not None
        cached = self._predicted_for
        if cached is not None and cached[0] is self.baseline and cached[1] == self.hinge:
            return cached[2]
        predicted = self._make_predicted()
        self._predicted_for = (self.baseline, self.hinge, predicted)
        return predicted

    def _make_predicted(self) -> Predicted:
        assert self.baseline is not None
        p = self.baseline.prediction
        return Predicted(
            tau_exact=json_float(p.tau_exact),
            tau_eq30_lambda0=json_float(p.tau_eq30_lambda0),
            tau_eq30_improved=json_float(p.tau_eq30_improved),
            nutation_frequency=json_float(p.lambda_exact),
            zeta=json_float(p.zeta),
            stability_margin=json_float(p.stability_margin),
            wobble_amplification=json_float(p.wobble_amplification_eq38),
            # Eq. 44's theta_xnR is one axis of the nutation cone; the monitor's nutation angle is the
            # cone's half-angle (semi-major axis): the same definition on both sides
            residual_nutation=json_float(p.residual_nutation * float(theory.nutation_axis_ratio(self.mp))),
            regime=Regime(p.regime).name,  # type: ignore[arg-type]
            K=self.K,
            b=0.0 if self.hinge.locked else self.craft.hinge.damping,
            slow_real_tau=json_float(p.slow_real_tau),
            tau_governing=json_float(p.tau_governing),
        )

    def housekeeping(self, t: float) -> Housekeeping:
        w = self.window
        assert w is not None
        return Housekeeping(
            craft="",
            seq=0,
            t=t,
            counters=self.counters.message(),
            estimator=EstimatorStatus(w.start, len(w.blocks), w.stalled, self.conditions.active_names()),
        )


@dataclass
class Outputs:
    """What one input produced, per spacecraft: lists of (craft, message) for each output topic."""

    estimates: list[tuple[str, Estimate]] = field(default_factory=list)
    events: list[tuple[str, EventMessage]] = field(default_factory=list)
    housekeeping: list[tuple[str, Housekeeping]] = field(default_factory=list)

    def by_topic(self) -> tuple[tuple[str, list[tuple[str, Any]]], ...]:
        """(topic, items) for the three output keys nutmon/<craft>/monitor/<topic>."""
        return (("estimate", self.estimates), ("event", self.events), ("housekeeping", self.housekeeping))


_NO_ESTIMATES: tuple[Estimate, ...] = ()  # what most samples return (immutable: shared by every call)
# what most inputs produce: shared, so immutable (tuples)
_NOTHING = Outputs((), (), ())  # type: ignore[arg-type]


class BoundedDict(OrderedDict):
    """A dict that keeps at most `limit` entries, least recently used first out: setting or `touch`ing a
    key makes it the newest; inserting one more evicts the oldest (handed to `on_evict(key, value)`,
    e.g. to undeclare a publisher) and `evicted` counts them. State per spacecraft id must not grow with
    the ids a hostile or misconfigured publisher can invent."""

    def __init__(self, limit: int, on_evict: Callable[[Any, Any], None] | None = None) -> None:
        super().__init__()
        self.limit = max(int(limit), 1)
        self.evicted = 0
        self._on_evict = on_evict

    def __setitem__(self, key: Any, value: Any) -> None:
        if key in self:
            self.move_to_end(key)
        else:
            while len(self) >= self.limit:
                old_key, old_value = self.popitem(last=False)
                self.evicted += 1
                if self._on_evict is not None:
                    self._on_evict(old_key, old_value)
        super().__setitem__(key, value)

    def touch(self, key: Any) -> None:
        """Mark `key` as just used (the last to be evicted)."""
        if key in self:
            self.move_to_end(key)


class _Numbering:
    """Per-spacecraft sequence numbers of one output topic (for at most `limit` ids)."""

    def __init__(self, limit: int) -> None:
        self._next: BoundedDict = BoundedDict(limit)

    def __call__(self, craft: str) -> int:
        seq = self._next.get(craft, 0)
        self._next[craft] = seq + 1
        return seq


class Monitor:
    """Many spacecraft: routes messages to per-craft monitors; reports bad input; never raises on it."""

    def __init__(
        self, settings: MonitorSettings | None = None, only: str | CraftPattern | None = None
    ) -> None:
        self.settings = settings or MonitorSettings()
        # the spacecraft served: an id or a pattern (a shard of a fleet), or None for all
        self.only = CraftPattern(only) if isinstance(only, str) else only
        s = self.settings
        # every map keyed by spacecraft id is bounded: the least recently heard craft is evicted first
        self.crafts: BoundedDict = BoundedDict(s.max_crafts)  # id -> CraftMonitor
        self.descriptions: BoundedDict = BoundedDict(s.max_crafts)  # id -> Spacecraft
        self.unknown: BoundedDict = BoundedDict(s.max_unknown_crafts)  # id -> messages before a config
        self.rejected = 0
        # ids whose description comes from a file (--spacecraft-file): the bus's configs do not replace
        # it (the hinge state comes with the telemetry)
        self.pinned: dict[str, bool] = {}  # id -> whether the bus's differing description was reported
        ids = s.max_crafts + s.max_unknown_crafts
        self._event_seq, self._estimate_seq, self._hk_seq = _Numbering(ids), _Numbering(ids), _Numbering(ids)

    @property
    def evicted(self) -> int:
        """Spacecraft (configured or unknown) forgotten to keep the state bounded."""
        return self.crafts.evicted + self.unknown.evicted

    def emit(self, out: Outputs, craft: str, events: list[Event]) -> None:
        """Number and add events of `craft` to `out` (also for events made outside the core)."""
        for e in events:
            out.events.append((craft, e.as_message(craft, self._event_seq(craft))))

    def bad_message(self, craft: str, t: float, reason: str) -> Outputs:
        """A message that could not even be decoded or attributed."""
        self.rejected += 1
        out = Outputs()
        self.emit(out, craft, [report(t, "BAD_MESSAGE", reason, ReasonValues(reason))])
        return out

    def configure_bytes(self, payload: bytes, craft: str) -> Outputs:
        """A config payload from the key nutmon/<craft>/config: accepted only for that craft (a config
        naming another craft on this key would replace that craft's description)."""
        try:
            config = decode_as(payload, Config)
        except MessageError as exc:
            return self.bad_message(craft, 0.0, f"config not decodable: {exc}")
        if config.craft != craft:
            return self.bad_message(
                craft, config.t, f"config names craft {config.craft!r} but came on {craft!r}'s key"
            )
        return self.configure(config)

    def configure(self, config: Config | dict[str, Any]) -> Outputs:
        """A config message (the simulator's); a dict is validated against the contract first."""
        if not isinstance(config, Config):
            craft = config.get("craft") if isinstance(config, dict) else None
            try:
                config = convert_as(config, Config)
            except MessageError as exc:
                return self.bad_message(
                    craft if isinstance(craft, str) else "unknown", 0.0, f"unusable config: {exc}"
                )
        if self.only and not self.only.matches(config.craft):
            return Outputs()
        try:
            craft = spacecraft_from_dict(config.spacecraft, f"config of {config.craft}")
        except InputFileError as exc:
            return self.bad_message(config.craft, config.t, f"unusable config: {exc}")
        hinge = HingeState(config.spring, config.locked)
        if config.craft in self.pinned and config.craft in self.descriptions:
            kept = self.descriptions[config.craft]
            out = self.describe(config.craft, kept, hinge, config.t, config.sample_rate)
            if craft != kept and not self.pinned[config.craft]:
                self.pinned[config.craft] = True
                text = "the bus's spacecraft description differs from --spacecraft-file's: the file's is kept"
                self.emit(
                    out,
                    config.craft,
                    [report(config.t, "CONFIGURATION_CHANGED", text, ConfigurationValues())],
                )
            return out
        return self.describe(config.craft, craft, hinge, config.t, config.sample_rate)

    def pin(self, craft_id: str, craft: Spacecraft) -> Outputs:
        """Take `craft_id`'s description from a file (--spacecraft-file) for good: a config from the bus
        does not replace it; one that differs is reported once."""
        self.pinned[craft_id] = False
        return self.describe(craft_id, craft, HingeState(Spring.LOW, False))

    def describe(
        self,
        craft_id: str,
        craft: Spacecraft,
        hinge: HingeState,
        t: float = 0.0,
        sample_rate: float | None = None,
    ) -> Outputs:
        """The description of a spacecraft (from its config, or a file): start or re-start its monitor."""
        out = Outputs()
        previous = self.descriptions.get(craft_id)
        self.descriptions[craft_id] = craft
        if craft_id not in self.crafts:
            self.crafts[craft_id] = CraftMonitor(craft, hinge, self.settings, sample_rate)
            self.unknown.pop(craft_id, None)
            values = ConfigurationValues(spring=hinge.spring, locked=hinge.locked)
            self.emit(out, craft_id, [report(t, "CONFIGURATION_CHANGED", "configuration received", values)])
        elif previous is not None and previous != craft:
            self.crafts[craft_id] = CraftMonitor(craft, hinge, self.settings, sample_rate)
            self.emit(
                out,
                craft_id,
                [report(t, "CONFIGURATION_CHANGED", "spacecraft description changed", ConfigurationValues())],
            )
        return out

    def telemetry(self, doc: dict[str, Any] | Telemetry) -> Outputs:
        """A telemetry message, typed or a parsed document (e.g. from a test)."""
        if isinstance(doc, Telemetry):
            return self._telemetry(doc, None, doc.craft, doc.t)
        craft_id = (
            doc.get("craft") if isinstance(doc, dict) and isinstance(doc.get("craft"), str) else "unknown"
        )
        t = doc.get("t") if isinstance(doc, dict) else None
        t = float(t) if isinstance(t, int | float) and not isinstance(t, bool) and math.isfinite(t) else 0.0
        msg, problem = parse_telemetry(doc)
        return self._telemetry(msg, problem, craft_id, t)

    def telemetry_bytes(self, payload: bytes, craft: str, t_hint: float = 0.0) -> Outputs:
        """A telemetry payload from the key nutmon/<craft>/telemetry (decoded and validated in one pass)."""
        # a configured craft's id was validated with its configuration, and the message must equal it
        msg, problem = decode_telemetry(payload, craft in self.crafts and craft not in self.pinned)
        if msg is not None and msg.craft != craft:
            msg, problem = None, f"message names craft {msg.craft!r} but came on {craft!r}'s key"
        return self._telemetry(msg, problem, craft, msg.t if msg else t_hint)

    def _telemetry(self, msg: Telemetry | None, problem: str | None, craft_id: str, t: float) -> Outputs:
        if self.only and not self.only.matches(craft_id):
            return _NOTHING
        if msg is None:
            if craft_id in self.crafts:
                self.crafts[craft_id].counters.rejected += 1
            return self.bad_message(craft_id, t, f"telemetry rejected: {problem}")
        monitor = self.crafts.get(craft_id)
        if monitor is None:
            n = self.unknown.get(craft_id, 0)
            self.unknown[craft_id] = n + 1
            if n:
                return _NOTHING
            out = Outputs()
            text = f"telemetry for {craft_id!r} before its configuration"
            self.emit(out, craft_id, [report(t, "UNKNOWN_SPACECRAFT", text, CraftValues(craft_id))])
            return out
        # the least recently heard is evicted first (move_to_end directly: this runs on every sample)
        self.crafts.move_to_end(craft_id)
        if craft_id in self.descriptions:
            self.descriptions.move_to_end(craft_id)
        estimates, events = monitor.ingest(msg)
        housekeeping = monitor.housekeeping_due(t)
        if not (estimates or events or housekeeping):
            return _NOTHING  # most samples
        out = Outputs()
        self.emit(out, craft_id, events)
        for est in estimates:
            out.estimates.append((craft_id, _numbered(est, craft_id, self._estimate_seq(craft_id))))
        if housekeeping:
            hk = monitor.housekeeping(t)
            out.housekeeping.append((craft_id, _numbered(hk, craft_id, self._hk_seq(craft_id))))
        return out


def _slow_mode(fit: FitResult | None) -> tuple[float | None, float | None, float | None]:
    """(tau, 95 % low, high) s of the slow real mode fitted beside the nutation; None where absent, high
    None when its rate's interval reaches zero."""
    if fit is None or fit.real_rate is None or fit.real_rate >= 0 or fit.real_var is None:
        return None, None, None
    decay, sd = -fit.real_rate, math.sqrt(max(fit.real_var, 0.0) + (fit.real_model_var or 0.0))
    lo_rate, hi_rate = decay - Z95 * sd, decay + Z95 * sd
    return 1.0 / decay, 1.0 / hi_rate, (1.0 / lo_rate if lo_rate > 0 else None)


def _model_sigma_tau(fit: FitResult) -> float | None:
    """The model-error part of tau's 1-sigma, s (sigma_alpha_model / alpha^2); None if not assessed."""
    if fit.model_var is None or fit.alpha <= 0:
        return None
    return math.sqrt(fit.model_var) / fit.alpha**2


def _numbered(msg: Any, craft: str, seq: int) -> Any:
    return msgspec.structs.replace(msg, craft=craft, seq=seq)
