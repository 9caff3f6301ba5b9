"""One spacecraft's monitor: its input tracking, fit window, checks and estimates, on message time.

`CraftMonitor.ingest` takes one validated telemetry sample and returns the estimates (one per
`estimate_period` of message time) and events it produced; it re-baselines on a spin, spring or lockout
change and restarts its estimators when the dynamics or the torques change.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from nutmon.schemas.events import (
    CONFIGURATION_CHANGED,
    ESTIMATOR_RESTARTED,
    WOBBLE_DIVERGING,
    ConfigurationValues,
    ReasonValues,
)
from nutmon.schemas.messages import Estimate, EstimatorStatus, Housekeeping, Telemetry
from nutmon.schemas.types import FitState, Spring
from nutmon.service.estimators import FitResult, TauInterval, tau_interval
from nutmon.service.monitor.checks import (
    Conditions,
    DriftTracker,
    damper_checks,
    divergence_check,
    fit_checks,
    margin_checks,
    stall_checks,
)
from nutmon.service.monitor.estimate import EstimateBuilder, HingeState
from nutmon.service.monitor.events import Event, report
from nutmon.service.monitor.fit_window import (
    Baseline,
    FitWindow,
    Recent,
    make_baseline,
)
from nutmon.service.monitor.settings import Z95, MonitorSettings
from nutmon.service.monitor.spin import SpinMean
from nutmon.service.monitor.telemetry_input import SequenceTracker
from nutmon.sim.model.spacecraft import Spacecraft

__all__ = ["CraftMonitor", "HingeState", "growth_of"]

_DEFAULT_RATE = 10.0  # Hz: sizes the averaging blocks when neither configured nor measured yet
_NO_ESTIMATES: tuple[Estimate, ...] = ()  # what most samples return (immutable: shared by every call)


def _decays_beside(fit: FitResult | None, interval: TauInterval | None, lam_pred: float) -> bool:
    """Whether a fit shows an oscillation that decays (its decay rate 95 % clear of zero) at the
    oscillation the exact analysis predicts beside a divergence (within a tenth of its frequency)."""
    return (
        fit is not None
        and interval is not None
        and interval.alpha - Z95 * interval.sigma_alpha > 0
        and abs(fit.lam / lam_pred - 1.0) < 0.1
    )


class CraftMonitor:
    """Estimation and checks for one spacecraft, and everything the monitor keeps for it: its
    description, hinge state, input tracking, conditions and the numbering of its outputs."""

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
        self.hinge_measured = True  # False once a sample of this run came without a hinge angle
        self.baseline: Baseline | None = None
        self.window: FitWindow | None = None
        self._next_estimate = self._next_housekeeping = 0.0
        self._spin_sum, self._spin_count = 0.0, 0
        self._last_repredict = -math.inf  # s: the last re-prediction for a spin change
        self.spin_mean = SpinMean()  # w_z over the last nutation period: what a spin change is judged on
        self._interval_of: tuple[FitResult, TauInterval] | None = None  # the last fit's (frozen both)
        self._messages = EstimateBuilder(craft, settings)
        self.event_seq = self.estimate_seq = self.housekeeping_seq = 0  # each output key's next number

    @property
    def K(self) -> float:
        return self.craft.hinge.spring(self.hinge.spring)

    @property
    def last_t(self) -> float | None:
        return self.input.last_t

    def _repredict(self, spin: float) -> None:
        self.baseline = make_baseline(self.craft, self.K, self.hinge.locked, spin, self.settings)

    def _restart(
        self, t: float, reason: str, same_dynamics: bool = False, keep_from: float | None = None
    ) -> list[Event]:
        """A new fit window. same_dynamics: the spacecraft's modes did not change (a new constant torque,
        a damper moving again), so the last converged tau is handed on, held, until the new fit converges;
        a converged tau is never thrown away for that. keep_from: the new window starts then (s, a step
        found inside the old one) and keeps the old one's blocks from then on, past the settling time."""
        assert self.baseline is not None
        self.counters.restarts += 1
        period = self.baseline.period
        old = self.window
        held = old.best_held() if same_dynamics and old is not None else None
        start = t if keep_from is None else keep_from
        rate = self.input.sample_rate or _DEFAULT_RATE
        self.window = FitWindow(start, self.baseline, rate, self.settings, self.hinge_measured)
        if keep_from is not None and old is not None:
            self.window.adopt_blocks(old.blocks, keep_from + self.window.settle)
        if same_dynamics and old is not None and old.fit_hinge is not None:
            self.window.follow_hinge(self.mp, None, old.fit_hinge)  # else identified again
        self.window.held = held
        lo, hi = self.settings.drift_block_range
        self.drift.block_len = min(max(period * self.settings.drift_block_periods, lo), hi)
        self.conditions.restart(period, self.settings, self.drift.block_len)
        return [report(ESTIMATOR_RESTARTED, t, ReasonValues(reason))]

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
        if msg.beta is None:  # telemetry without a hinge channel: the gyros alone, until a new run
            self.hinge_measured = self.window.hinge_measured = False  # type: ignore[union-attr]
        beta = 0.0 if msg.beta is None else msg.beta
        self.drift.add(t, beta, w_y)
        self.window.add(t, w_x, w_y, beta)  # type: ignore[union-attr]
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
            self._spin_sum, self._spin_count, self.hinge_measured = 0.0, 0, True
            self.spin_mean.clear()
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
            values = ConfigurationValues(
                "hinge",
                spring=hinge.spring,
                locked=hinge.locked,
                K=self.K,
                previous_spring=old.spring,
                previous_locked=old.locked,
            )
            events.append(report(CONFIGURATION_CHANGED, t, values))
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
        self.spin_mean.add(t, spin_now, self._spin_count)
        self._spin_sum, self._spin_count = 0.0, 0
        changed = self.baseline.spin and abs(spin_now / self.baseline.spin - 1) > self.settings.spin_restart
        if changed and self.conditions[WOBBLE_DIVERGING].active:
            # the spin falls because the boom swings out: re-predict, at most once a nutation period,
            # without restarting estimators that have nothing steady to fit
            if t - self._last_repredict < self.baseline.period:
                return spin_now, []
            self._repredict(spin_now)
            self._last_repredict = t
            values = ConfigurationValues("spin_diverging", spin_rate=spin_now)
            return spin_now, [report(CONFIGURATION_CHANGED, t, values)]
        if self.conditions[WOBBLE_DIVERGING].active:
            return spin_now, []
        # otherwise a change is judged on the spin over a nutation period (spin.py: w_z oscillates with
        # the nutation, by a per cent at a large cone)
        spin = self.spin_mean.mean_over(t, self.baseline.period)
        if (
            spin is not None
            and self.baseline.spin
            and abs(spin / self.baseline.spin - 1) > self.settings.spin_restart
        ):
            self._repredict(spin)
            self._last_repredict = t
            return spin_now, [
                report(CONFIGURATION_CHANGED, t, ConfigurationValues("spin", spin_rate=spin)),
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
        diverging = self.conditions[WOBBLE_DIVERGING].active  # a drifting wobble, not a step
        steady = not (w.stalled or diverging) and all(map(math.isfinite, recent.dc))
        if steady and w.wobble_stepped(t, recent):
            events += self._restart(t, "wobble step (a new constant torque)", same_dynamics=True)
        fit_state, fit = self.window.advance_fit(t)
        unsettled = fit_state in (FitState.MODEL_MISMATCH, FitState.CONVERGING)  # a step keeps it so
        if unsettled and steady and (t_step := self.window.step_in_window()) is not None:
            # a torque switched on before the recent cycles could see it: the window restarts at the step
            reason = f"wobble step (a new constant torque) at {t_step:.1f} s, found in the fit window"
            events += self._restart(t, reason, same_dynamics=True, keep_from=t_step)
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
        events += divergence_check(
            self.conditions, t, self.drift, self.settings, oscillation, good is not None
        )
        events += margin_checks(
            self.conditions, t, self.baseline.prediction, self.baseline.spin, self.K, self.settings
        )
        divergence = None
        if self.conditions[WOBBLE_DIVERGING].active:
            # past the boundary: the growth is the divergence's, refined every drift block, and a tau is
            # shown only for an oscillation the data show decaying beside it (the predicted one)
            fit_state, divergence = FitState.DIVERGING, growth_of(self.drift.rate, self.drift.var_rate)
            if not _decays_beside(shown, interval, base.lam_pred):
                shown, interval, held = None, None, False
        self.counters.estimates += 1
        age = t - held_at if held else 0.0
        # the hinge is identified at the spin over the last nutation period (w_z's oscillation averaged
        # out), its 1-sigma the gyro noise over the samples there
        spin_p = self.spin_mean.with_sigma(t, base.period, recent.noise_y)
        message = self._messages.message(
            t, spin, fit_state, shown, interval, recent, held, age, w, base, self.hinge, divergence, spin_p
        )
        h, other = self.craft.hinge, Spring.HIGH if self.hinge.spring == Spring.LOW else Spring.LOW
        events += damper_checks(
            self.conditions, t, message.identified, h.damping, self.K, h.spring(other), self.hinge.spring,
            base.prediction.stability_margin, self.settings,
        )  # fmt: skip
        if not self.hinge.locked:
            w.follow_hinge(self.mp, message.identified, (self.K, self.craft.hinge.damping))
        # (not on a hinge with stiction: stick-slip's apparent K and b change with the amplitude, and
        # the stall checks judge it; restarted, stick-slip lost its window 6-9 times a run)
        if self.craft.hinge.stiction_torque == 0 and (since := self._messages.hinge_changed(w)) is not None:
            # the window before then holds a hinge that is no more: its tau would blend the two
            events += self._restart(
                t, f"the hinge changed (another one since {since:.0f} s)", keep_from=since
            )
        return message, events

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
            self.craft.hinge.stiction_torque > 0,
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


def growth_of(rate: float | None, var: float | None) -> tuple[float, float | None, float | None] | None:
    """The divergence's e-folding time (s) with its 95 % interval, from the drift fit's growth rate
    (1/s) and its variance: None while the fit does not show growth."""
    if rate is None or var is None or not rate > 0:
        return None
    sd = math.sqrt(max(var, 0.0))
    lo_rate, hi_rate = rate - Z95 * sd, rate + Z95 * sd
    return 1.0 / rate, 1.0 / hi_rate, (1.0 / lo_rate if lo_rate > 0 else None)
