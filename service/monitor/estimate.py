"""The estimate message of one spacecraft, from its fit, its tau interval, the recent cycles and the
predictions: the fields that change only at a refit or a re-baseline are made once and kept.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import msgspec

from nutmon.schemas.messages import Estimate, Identified, Predicted, Window, Wobble
from nutmon.schemas.types import FitState, IdentificationState, RegimeName, Spring
from nutmon.service.estimators import Z95, FitResult, TauInterval, with_channel
from nutmon.service.monitor.checks import json_float
from nutmon.service.monitor.damper import (
    HingeChange,
    changed_hinge,
    identified_message,
    identify_hinge,
    not_identified,
    stiction_from_stall,
)
from nutmon.service.monitor.fit_window import Baseline, FitWindow, Recent
from nutmon.service.monitor.settings import MonitorSettings
from nutmon.sim.analysis import theory
from nutmon.sim.analysis.exact import Regime
from nutmon.sim.model.spacecraft import Spacecraft

__all__ = ["EstimateBuilder", "HingeState"]


@dataclass(frozen=True)
class HingeState:
    """The hinge as the telemetry says it is: the spring selected and the lockout."""

    spring: Spring
    locked: bool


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
    growth_time_95: tuple[float | None, float | None]
    t_span: float | None
    tau_sigma_model: float | None
    has_tau: bool  # a tau to show (held or fresh)
    slow_tau: float | None
    slow_tau_95: tuple[float | None, float | None]


class EstimateBuilder:
    """Makes one spacecraft's estimate messages; keeps the fields that last (per fit, per baseline)."""

    def __init__(self, craft: Spacecraft, settings: MonitorSettings) -> None:
        self.craft = craft
        self.mp = craft.mass_properties
        self.settings = settings
        self._predicted_for: tuple[Baseline, HingeState, Predicted] | None = None  # (frozen) per baseline
        self._fitted_for: tuple[FitResult | None, TauInterval | None, _Fitted] | None = None
        self._identified_for: tuple[FitResult, bool, Spring, float, Identified] | None = None
        # the newest third's identification: (the window's start, when it was made, what it found)
        self._change_checked: tuple[float, float, HingeChange | None] | None = None
        self._reference: tuple[float, Identified] | None = None  # (window start, last identified there)

    def message(
        self,
        t: float,
        spin: float,
        fit_state: FitState,
        fit: FitResult | None,
        i: TauInterval | None,
        recent: Recent,
        held: bool,
        age: float,
        window: FitWindow,
        baseline: Baseline,
        hinge: HingeState,
        divergence: tuple[float, float | None, float | None] | None = None,
        spin_period: tuple[float, float] | None = None,
    ) -> Estimate:
        """The estimate message (craft and seq are set by `Monitor`): at message time t (s), spin (rad/s),
        the fit shown with its tau interval, the recent cycles, whether tau is held and its age (s), and
        while the wobble diverges its e-folding time with its 95 % interval (s); spin_period: the spin rate
        over the last nutation period with its 1-sigma (rad/s), what the hinge is identified at."""
        # Python floats: numpy's per-operation overhead on 3-vectors is most of a message's cost
        dc = recent.dc
        finite = all(map(math.isfinite, dc))
        zeta_w: tuple[float | None, tuple[float | None, float | None]] = (None, (None, None))
        ratio, k = recent.beta_ratio, self.settings.stall_sigmas
        # free: following the nutation as Eq. 11 says within k sigma, and shown moving (k sigma clear of
        # moving_ratio): a hinge that sticks part of each cycle fits no sinusoid, and its ratio's wide
        # sigma let it pass (stick-slip from a generic start: zeta 1.03 before the stall was declared)
        free = ratio is None or (
            ratio + k * recent.beta_ratio_sigma >= self.settings.free_ratio
            and ratio - k * recent.beta_ratio_sigma >= self.settings.moving_ratio
        )
        if divergence is None and free and not (window.stalled or hinge.locked):
            # Eq. 46 holds for a hinge free on its spring and dashpot: a stuck, sticking or locked one
            # holds any angle, and its ratio says nothing of zeta
            zeta_w = self._zeta_from_wobble(spin, window.constant_wobble(t, recent), recent.a_y)
        wobble_angle = float(theory.wobble_angle(self.mp, spin, *dc)) if finite else None
        stalled = window.stalled
        fitted = self.fitted(fit, i)
        return Estimate(
            craft="",
            seq=0,
            t=t,
            state=fit_state,
            spin_rate=spin,
            spring=hinge.spring,
            locked=hinge.locked,
            nutation_angle=json_float(recent.nutation_angle),
            nutation_frequency=fitted.nutation_frequency,
            tau=fitted.tau,
            tau_sigma=fitted.tau_sigma,
            tau_95=fitted.tau_95,
            decay_rate=fitted.decay_rate,
            decay_rate_sigma=fitted.decay_rate_sigma,
            growth_time=fitted.growth_time if divergence is None else json_float(divergence[0]),
            growth_time_95=fitted.growth_time_95
            if divergence is None
            else _pair(divergence[1], divergence[2]),
            wobble=Wobble(
                json_float(dc[0]),
                json_float(dc[1]),
                json_float(dc[2]) if window.hinge_measured else None,  # the model's, not a measurement
                json_float(wobble_angle),
            ),
            zeta_from_wobble=zeta_w[0],
            zeta_from_wobble_95=zeta_w[1],
            damper_stalled=stalled,
            residual_nutation=json_float(recent.nutation_angle) if stalled else None,
            window=Window(window.start, len(window.blocks), fitted.t_span),
            predicted=self.predicted(baseline, hinge),
            tau_sigma_model=fitted.tau_sigma_model,
            tau_held=held and fitted.has_tau,
            tau_age=json_float(age) if fitted.has_tau else None,
            slow_tau=fitted.slow_tau,
            slow_tau_95=fitted.slow_tau_95,
            # from the window's own fit, not one shown held: a held fit is of data gone by (after a leak
            # the fit turned model_mismatch and the identification stayed the held fit's for 1900 s)
            identified=self._identified(
                t,
                baseline.period,
                fit_state,
                window.fit,
                recent,
                window,
                hinge,
                divergence,
                spin,
                spin_period,
            ),
        )

    def _identified(
        self,
        t: float,
        period: float,
        fit_state: FitState,
        fit: FitResult | None,
        recent: Recent,
        window: FitWindow,
        hinge: HingeState,
        divergence: tuple[float, float | None, float | None] | None,
        spin: float,
        spin_period: tuple[float, float] | None,
    ) -> Identified:
        """The damper-health block at message time t (s): K and b from a free nutation (made at most once
        per fit and per nutation period `period` s of message time, at the spin of the estimate that
        makes it: a refit every estimate identified anew cost 40 % of the monitor's time; the damper's
        health changes over time constants, not seconds), the stiction torque from a stall, or why
        neither."""
        if hinge.locked:
            return not_identified("the damper is locked: a rigid hinge shows no spring or dashpot")
        if window.stalled:
            cone, a_y = recent.nutation_angle, recent.a_y
            stiction = None
            if cone is not None and math.isfinite(cone) and a_y > 0:
                stiction = stiction_from_stall(  # Eq. 44
                    self.craft, spin, cone, recent.noise_y / a_y, self.settings
                )
            return not_identified(
                "the damper is stalled: the hinge does not move, K and b do not show", stiction
            )
        if divergence is not None:
            return not_identified("the wobble diverges: no decaying nutation to read the hinge from")
        if fit is None:
            return not_identified("no nutation fit yet")
        settled = fit_state == FitState.CONVERGED
        cached = self._identified_for
        if (
            cached is not None
            # once per nutation period, and in a long window once per identify_span_share of its span:
            # a hinge identified once a period cost a quarter of a 7200-s run's estimates
            and (
                cached[0] is fit
                or t - cached[3] < max(period, self.settings.identify_span_share * fit.t_span)
            )
            and cached[1] == settled
            and cached[2] == hinge.spring
        ):
            return cached[4]
        spin_id, spin_sd = spin_period if spin_period is not None else (spin, 0.0)
        shaped = fit
        tb, Yb = window.blocks.arrays()
        inside = (tb >= fit.t_ref - fit.t_span - 1e-9) & (tb <= fit.t_ref + 1e-9)
        tb, Yb = tb[inside], Yb[inside]
        if len(fit.amp) == 2 and len(tb) >= 8 and window.hinge_measured:  # beta's amplitude of the mode
            shaped = with_channel(fit, tb, Yb[:, 2])
        est = identify_hinge(self.craft, spin_id, spin_sd, shaped)
        changed = None
        if est is not None:  # the newest part of the window identified apart where it shows another hinge
            # looked at once a tenth of the window's span (at least a period): its newest third changes
            # that slowly, and a fit of it at every identification cost the monitor 40 % more
            checked = self._change_checked
            if (
                checked is None
                or checked[0] != window.start
                or t - checked[1] >= max(period, 0.1 * fit.t_span)
            ):
                ref = self._reference
                reference = ref[1] if ref is not None and ref[0] == window.start else None
                found = changed_hinge(
                    self.craft, spin_id, spin_sd, fit, tb, Yb, est, self.settings, reference, hinge.spring
                )
                self._change_checked = checked = (window.start, t, found)
            changed = checked[2]
            if changed is not None:
                est, settled = changed.estimate, changed.settled
        if est is None:
            block = not_identified(f"no decaying oscillation in the fit (state {fit_state})")
        else:
            previous = cached[4] if cached is not None else None
            block = identified_message(
                self.craft, spin_id, hinge.spring, est, settled, self.settings, previous
            )
            if changed is not None:
                block = msgspec.structs.replace(
                    block,
                    reason=f"from the newest third of the window, which shows another hinge: {block.reason}",
                )
            elif not settled and block.state != "inconsistent":
                block = msgspec.structs.replace(
                    block, reason=f"the nutation fit is {fit_state}; {block.reason}"
                )
        self._identified_for = (fit, fit_state == FitState.CONVERGED, hinge.spring, t, block)
        if changed is None and block.state == IdentificationState.IDENTIFIED:
            self._reference = (window.start, block)  # what a change is judged against
        return block

    def hinge_changed(self, window: FitWindow) -> float | None:
        """Since when (s) the newest part of `window` shows another hinge, its fit converged: the window's
        data before then are of a hinge that is no more; None if it shows none."""
        checked = self._change_checked
        if checked is None or checked[0] != window.start or checked[2] is None or not checked[2].confirmed:
            return None
        return checked[2].since

    def _zeta_from_wobble(
        self, spin: float, wobble: tuple[tuple[float, ...], tuple[float, ...]] | None, a_y: float
    ) -> tuple[float | None, tuple[float | None, float | None]]:
        """zeta measured from a constant wobble (Eq. 46) with its 95 % interval: only where the wobble's
        w_y and beta are each `zeta_wobble_sigmas` clear of their 1-sigmas (a body-fixed torque's
        wobble) and w_y as far above the nutation's rectified mean (a_y: its w_y amplitude, rad/s); None
        otherwise. spin rad/s."""
        if wobble is None:
            return None, (None, None)
        (_, w_y, beta), (_, s_y, s_beta) = wobble
        k = self.settings.zeta_wobble_sigmas
        # also k times the nutation's own second-order mean (~ a_y^2/Omega): without noise the sigmas
        # vanish and that rectified mean would pass for a wobble
        rectified = k * a_y * a_y / max(spin, 1e-9)
        if not (abs(w_y) > max(k * s_y, rectified) and abs(beta) > k * s_beta):
            return None, (None, None)
        zeta = theory.zeta_from_wobble(self.mp, spin, beta, w_y)  # Eq. 46
        sigma = abs(zeta) * math.hypot(s_y / w_y, s_beta / beta)
        return json_float(zeta), _pair(zeta - Z95 * sigma, zeta + Z95 * sigma)

    def fitted(self, fit: FitResult | None, i: TauInterval | None) -> _Fitted:
        """The estimate's fields that come from the fit and its interval alone: the same for every
        estimate until the next refit (a fit is kept for many estimates), so made once per (fit, i)."""
        cached = self._fitted_for
        if cached is not None and cached[0] is fit and cached[1] is i:
            return cached[2]
        hi = i.hi if i is not None else None
        slow = _slow_mode(fit)
        grows = _grows(i, self.settings.growing_sigmas)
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
            growth_time=json_float(i.growth if grows else None),
            growth_time_95=_growth_interval(i) if grows else (None, None),
            t_span=json_float(fit.t_span if fit is not None else None),
            tau_sigma_model=json_float(_model_sigma_tau(fit) if fit is not None and i is not None else None),
            has_tau=i is not None and i.tau is not None,
            slow_tau=json_float(slow[0]),
            slow_tau_95=(json_float(slow[1]), json_float(slow[2])),
        )
        self._fitted_for = (fit, i, fitted)
        return fitted

    def predicted(self, baseline: Baseline, hinge: HingeState) -> Predicted:
        """The predictions in the estimate: the same (frozen) struct until a re-baseline or hinge change."""
        cached = self._predicted_for
        if cached is not None and cached[0] is baseline and cached[1] == hinge:
            return cached[2]
        predicted = self._make_predicted(baseline, hinge)
        self._predicted_for = (baseline, hinge, predicted)
        return predicted

    def _make_predicted(self, baseline: Baseline, hinge: HingeState) -> Predicted:
        p = baseline.prediction
        return Predicted(
            tau_exact=json_float(p.tau_exact),
            tau_eq30_lambda0=json_float(p.tau_eq30_lambda0),
            tau_eq30_improved=json_float(p.tau_eq30_improved),
            nutation_frequency=json_float(p.lambda_exact),
            zeta=json_float(p.zeta),
            stability_margin=json_float(p.stability_margin),
            wobble_amplification=json_float(p.wobble_amplification_eq38),
            # Eq. 44 as the cone's half-angle, the monitor's nutation angle: the same definition on both sides
            residual_nutation=json_float(
                float(theory.residual_nutation_cone(self.mp, p.Omega, self.craft.hinge.stiction_torque))
            ),
            regime=RegimeName(Regime(p.regime).name),
            K=self.craft.hinge.spring(hinge.spring),
            b=0.0 if hinge.locked else self.craft.hinge.damping,
            slow_real_tau=json_float(p.slow_real_tau),
            tau_governing=json_float(p.tau_governing),
        )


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


def _pair(lo: float | None, hi: float | None) -> tuple[float | None, float | None]:
    return json_float(lo), json_float(hi)


def _grows(i: TauInterval | None, sigmas: float) -> bool:
    """Whether a fit shows growth: its decay rate `sigmas` below zero (a growth time only then, as the
    fit's GROWING state; a decay rate that is negative within its noise is no growth)."""
    return i is not None and i.growth is not None and i.alpha + sigmas * i.sigma_alpha < 0


def _growth_interval(i: TauInterval | None) -> tuple[float | None, float | None]:
    """A growing nutation's e-folding time's 95 % interval (s), from its decay rate's (alpha < 0)."""
    if i is None or i.growth is None:
        return None, None
    lo_a, hi_a = i.alpha - Z95 * i.sigma_alpha, i.alpha + Z95 * i.sigma_alpha
    return json_float(-1.0 / lo_a if lo_a < 0 else None), json_float(-1.0 / hi_a if hi_a < 0 else None)
