"""The monitor's event conditions: each check turns estimates into raise/clear evaluations.

Pure functions over a spacecraft's `Conditions` (the persistence state of `EVENTS`' conditions) and the
numbers of one estimate; each returns the events it produced. Thresholds come from `MonitorSettings`.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from nutmon.schemas.events import (
    DAMPER_DEGRADED,
    DAMPER_STALLED,
    EVENTS,
    MEASURED_MARGIN_LOW,
    NUTATION_GROWING,
    RESIDUAL_NUTATION_HIGH,
    SPRING_MISMATCH,
    STABILITY_MARGIN_GONE,
    STABILITY_MARGIN_LOW,
    TAU_INCONSISTENT,
    TELEMETRY_STALE,
    WOBBLE_DIVERGING,
    DamperStalledValues,
    DamperValues,
    EventType,
    MarginValues,
    MeasuredMarginValues,
    NutationGrowingValues,
    ResidualNutationValues,
    SpringValues,
    TauInconsistentValues,
    WobbleDivergingValues,
)
from nutmon.schemas.messages import Identified
from nutmon.schemas.types import IdentificationState
from nutmon.service.estimators import RealModeFit, fit_real_mode
from nutmon.service.monitor.events import Condition, Event
from nutmon.service.monitor.settings import Z95, MonitorSettings
from nutmon.sim.analysis.exact import REGIME_TEXT, Regime
from nutmon.sim.analysis.predict import Prediction

__all__ = [
    "CONDITIONS",
    "Conditions",
    "DriftTracker",
    "damper_checks",
    "divergence_check",
    "fit_checks",
    "json_float",
    "margin_checks",
    "stall_checks",
]

# the conditions a restart of the estimators leaves alone: they do not depend on the fit
_KEPT_ACROSS_RESTARTS = (STABILITY_MARGIN_LOW, STABILITY_MARGIN_GONE, WOBBLE_DIVERGING)
CONDITIONS = tuple(e for e in EVENTS.values() if e.persistence is not None and e is not TELEMETRY_STALE)


def json_float(x: float | None) -> float | None:
    """x as a float, None if absent or not finite (JSON has no inf/nan)."""
    return None if x is None or not math.isfinite(x) else float(x)


class Conditions(dict[EventType, Condition]):
    """One spacecraft's conditions, by their declaration."""

    def __init__(self) -> None:
        super().__init__((e, Condition(e)) for e in CONDITIONS)

    def restart(self, period: float, settings: MonitorSettings, drift_block: float) -> None:
        """After an estimator restart: forget the fit-based evidence; growth must persist a period, a
        divergence (evaluated once per drift block of `drift_block` s) half a period: the first
        half-cycle of a torque's forced response rises like one."""
        self[NUTATION_GROWING].raise_after = max(
            settings.growing_min_estimates, math.ceil(period / settings.estimate_period)
        )
        self[WOBBLE_DIVERGING].raise_after = max(
            WOBBLE_DIVERGING.persistence.raise_after,  # type: ignore[union-attr]
            math.ceil(settings.divergence_persist_periods * period / drift_block),
        )
        for event, c in self.items():
            if event not in _KEPT_ACROSS_RESTARTS:
                c.reset()

    def active_names(self) -> list[str]:
        return sorted(e.name for e, c in self.items() if c.active)


def fit_checks(
    conditions: Conditions,
    t: float,
    prediction: Prediction | None,
    alpha: float,
    sigma_alpha: float,
    tau_lo: float | None,
    tau_hi: float | None,
    state: str,
    settings: MonitorSettings,
) -> list[Event]:
    """TAU_INCONSISTENT (the converged tau against the exact prediction) and NUTATION_GROWING.

    Each is evaluated only where the fit can say: tau's consistency only when converged (a wider interval
    is weaker evidence, "unknown", not "consistent"), growth is ended only by a decay significant at
    95 %."""
    out = []
    exact = prediction.tau_exact if prediction is not None else math.nan
    inconsistent: bool | None = None
    if state == "converged" and math.isfinite(exact) and exact > 0 and alpha > 0:
        sigma_tau = sigma_alpha / alpha**2
        allowed = settings.tau_sigmas * math.hypot(sigma_tau, settings.prediction_tolerance * exact)
        inconsistent = abs(1.0 / alpha - exact) > allowed
    growing: bool | None = None
    if state == "growing":
        growing = True
    elif alpha - Z95 * sigma_alpha > 0:
        growing = False
    e = conditions[TAU_INCONSISTENT].update(
        t,
        inconsistent,
        lambda: TauInconsistentValues(
            json_float(1 / alpha if alpha > 0 else None),
            json_float(tau_lo),
            json_float(tau_hi),
            json_float(exact),
        ),
    )
    if e:
        out.append(e)
    e = conditions[NUTATION_GROWING].update(
        t, growing, lambda: NutationGrowingValues(json_float(-1 / alpha if alpha < 0 else None), alpha)
    )
    if e:
        out.append(e)
    return out


def stall_checks(
    conditions: Conditions,
    t: float,
    locked: bool,
    sticks: bool,
    stalled_before: bool,
    beta_ratio: float | None,
    beta_ratio_sigma: float,
    nutation: float | None,
    a_y: float,
    noise_y: float,
    requirement: float,
    settings: MonitorSettings,
) -> tuple[list[Event], bool]:
    """Damper stall (the hinge not moving while nutation remains) and the nutation it leaves (the
    nutation angle measured, to compare with Eq. 44). beta_ratio: the hinge's motion at the nutation
    frequency relative to Eq. 11's forced response, with its 1-sigma from the sensor noise. Evidence
    either way must stand `stall_sigmas` clear of the thresholds: a hinge motion lost in the hinge
    sensor's noise is unknown, neither stalled nor moving. sticks: the hinge has stiction (a hinge
    without it and not locked cannot stall: one that moves less than Eq. 11 says is stiffer than its
    spring, which the hinge's identification says; as a stall the fit stopped and the stuck_spring run
    read as DAMPER_STALLED "stiction"). Returns (events, stalled now)."""
    out = []
    stalled = stalled_before
    k = settings.stall_sigmas
    nutating = a_y > settings.snr_min * noise_y and a_y > settings.nutating_min_rate
    known = beta_ratio is not None and math.isfinite(beta_ratio_sigma)
    stalling = nutating and (
        locked or (sticks and known and beta_ratio + k * beta_ratio_sigma < settings.stall_ratio)  # type: ignore[operator]
    )
    moving = (not locked) and known and beta_ratio - k * beta_ratio_sigma > settings.moving_ratio  # type: ignore[operator]
    cond = conditions[DAMPER_STALLED]
    why = "lockout" if locked else "stiction"
    if cond.active:
        evaluation: bool | None = False if moving else (True if stalling else None)
    else:
        evaluation = True if stalling else (False if moving or not nutating else None)
    e = cond.update(
        t, evaluation, lambda: DamperStalledValues(why, json_float(nutation), json_float(beta_ratio))
    )
    if e:
        out.append(e)
        stalled = e.state == "raised"
    # the residual: significantly above the requirement to raise; once raised, latched for the stall (a
    # stalled damper leaves the nutation as it is: what moves it then is noise and stick-slip), cleared
    # when the damper moves again
    residual = conditions[RESIDUAL_NUTATION_HIGH]
    sigma = None
    if nutation is not None and a_y > 0:
        sigma = nutation * math.sqrt(2.0) * noise_y / a_y  # an amplitude's 1-sigma, rms sqrt(2/N)
    verdict: bool | None = False
    if stalled and residual.active:
        verdict = None
    elif stalled:
        k = settings.residual_sigmas
        above = nutation is not None and sigma is not None and nutation - k * sigma > requirement
        verdict = True if above else None
    e = residual.update(
        t,
        verdict,
        lambda: ResidualNutationValues(
            json_float(nutation),
            requirement,
            json_float(sigma),
            None if stalled else "damper_moving",
        ),
    )
    if e:
        out.append(e)
    return out, stalled


@dataclass
class DriftTracker:
    """Block means of beta and w_y over `block_len` s, kept across restarts (a divergence is slow)."""

    block_len: float = 10.0
    blocks: deque = field(default_factory=lambda: deque(maxlen=16))  # (t, beta, w_y) means
    _t0: float = 0.0
    _n: int = 0
    _sum_t: float = 0.0
    _sum_beta: float = 0.0
    _sum_wy: float = 0.0
    added: int = 0  # blocks made so far
    evaluated: int = 0  # blocks seen by the last divergence evaluation
    rate: float | None = None  # the last fitted real rate, 1/s: the next fit's start
    var_rate: float | None = None  # its variance, 1/s^2

    def add(self, t: float, beta: float, w_y: float) -> None:
        if self._n == 0:
            self._t0 = t
        self._n += 1
        self._sum_t += t
        self._sum_beta += beta
        self._sum_wy += w_y
        if t - self._t0 >= self.block_len:
            n = self._n
            self.blocks.append((self._sum_t / n, self._sum_beta / n, self._sum_wy / n))
            self.added += 1
            self._n, self._sum_t, self._sum_beta, self._sum_wy = 0, 0.0, 0.0, 0.0


OSCILLATION_FACTORS = tuple(float(2.0 ** (k / 4)) for k in range(-4, 5) if k)  # x0.5 .. x2 of lambda


def divergence_check(
    conditions: Conditions,
    t: float,
    drift: DriftTracker,
    settings: MonitorSettings,
    oscillation: tuple[float, float] | None = None,
    measured: bool = True,
) -> list[Event]:
    """Static divergence: a constant plus one real exponential fitted to the block means of beta and w_y
    (`fit_real_mode`, with the nutation's damped oscillation, `oscillation` = (alpha, lambda), as a nuisance;
    not `measured` (the prediction's, before a fit converged): its frequency is fitted too, over
    OSCILLATION_FACTORS of it, since a hinge off design oscillates elsewhere), growing at a rate
    `drift_sigmas` clear of zero, by more than `drift_min_beta` of hinge angle, over at least
    `drift_min_efolds` of its e-folding time (a decaying slow mode looks alike over less), and better
    explained so than by a step to a new constant (a new torque's wobble). Evaluated once per new block.
    Latched: once raised it clears only on evidence that the growth ended (a rate that many sigmas below
    zero: the hinge settling at a new angle), not because a fit is unsure."""
    cond = conditions[WOBBLE_DIVERGING]
    blocks = drift.blocks
    if drift.added == drift.evaluated:
        return []  # nothing new to judge
    drift.evaluated = drift.added
    values = WobbleDivergingValues()
    evaluation: bool | None = False
    # a hinge mean that moved less than drift_min_beta over the blocks is steady: nothing to fit, and
    # the evidence that a divergence ended
    betas = [b[1] for b in blocks]
    if len(blocks) >= settings.drift_blocks and max(betas) - min(betas) >= settings.drift_min_beta:
        arr = np.array(blocks)
        Y = arr[:, 1:3]
        scale = np.ptp(Y, axis=0) + 1e-15  # each channel to unit range: comparable weights
        Yn = Y / scale
        fit, oscillation = _drift_fit(arr[:, 0], Yn, drift.rate, oscillation, measured)
        drift.rate = fit.rate if fit is not None else None
        drift.var_rate = fit.var_rate if fit is not None else None
        if fit is not None:
            k, sd = settings.drift_sigmas, math.sqrt(fit.var_rate)
            a_beta = abs(fit.a[0]) * scale[0]
            explained = fit.sigma[0] < settings.drift_fit_share * abs(fit.a[0])
            resolved = fit.rate * (arr[-1, 0] - arr[0, 0]) >= settings.drift_min_efolds
            growing = fit.rate - k * sd > 0 and a_beta > settings.drift_min_beta and explained and resolved
            rss = float(np.sum(fit.sigma**2))
            diverging = growing and rss < _step_rss(arr[:, 0], Yn, oscillation) / len(arr)
            ended = fit.rate + k * sd < 0
            if diverging:
                beta_now, w_y_now = (fit.d + fit.a) * scale
                values = WobbleDivergingValues(float(beta_now), float(w_y_now), 1.0 / fit.rate)
            evaluation = True if diverging else (False if ended or not cond.active else None)
    e = cond.update(t, evaluation, lambda: values)
    return [e] if e else []


def _drift_fit(
    t: np.ndarray,
    Yn: np.ndarray,
    rate0: float | None,
    oscillation: tuple[float, float] | None,
    measured: bool,
) -> tuple[RealModeFit | None, tuple[float, float] | None]:
    """The drift fit and the nuisance oscillation it was made with: the given one when measured, else
    the best (least residual) of OSCILLATION_FACTORS of its frequency (a 193-s nutation, a spring at
    half its design K, seen against the predicted 97-s one read as a 67-s divergence in 4 of 10 runs)."""
    fit = fit_real_mode(t, Yn, rate0, oscillation)
    if measured or oscillation is None or fit is None:
        return fit, oscillation
    best, rss = (fit, oscillation), float(np.sum(fit.sigma**2))
    for f in OSCILLATION_FACTORS:
        other = (oscillation[0], f * oscillation[1])
        candidate = fit_real_mode(t, Yn, rate0, other)
        if candidate is not None and (r := float(np.sum(candidate.sigma**2))) < rss:
            best, rss = (candidate, other), r
    return best


def _step_rss(t: np.ndarray, Y: np.ndarray, oscillation: tuple[float, float] | None) -> float:
    """The least residual sum of squares of a step between two constants (at any block), plus the
    damped oscillation: the other explanation of a wobble that moved (a torque switched on)."""
    tt = t - t[-1]
    cols = [np.ones(len(t))]
    if oscillation is not None:
        env = np.exp(-oscillation[0] * tt)
        cols += [env * np.cos(oscillation[1] * tt), env * np.sin(oscillation[1] * tt)]
    best = math.inf
    for k in range(1, len(t)):
        B = np.column_stack([*cols, (np.arange(len(t)) >= k).astype(float)])
        coef, *_ = np.linalg.lstsq(B, Y, rcond=None)
        best = min(best, float(np.sum((Y - B @ coef) ** 2)))
    return best


def margin_checks(
    conditions: Conditions,
    t: float,
    prediction: Prediction,
    spin: float | None,
    K: float,
    settings: MonitorSettings,
) -> list[Event]:
    """STABILITY_MARGIN_GONE / _LOW from the predicted margin of Eq. 39."""
    out = []
    m = prediction.stability_margin

    def values() -> MarginValues:
        return MarginValues(
            json_float(m), json_float(prediction.zeta), spin, K, REGIME_TEXT[Regime(prediction.regime)]
        )

    for event, cond in (
        (STABILITY_MARGIN_GONE, m <= 0),
        (STABILITY_MARGIN_LOW, 0 < m < settings.margin_warning),
    ):
        e = conditions[event].update(t, bool(cond), values)
        if e:
            out.append(e)
    return out


def _beyond(interval: tuple[float | None, float | None], design: float, tolerance: float) -> bool | None:
    """Whether a 95 % interval lies beyond `design` by more than `tolerance` of it (either side); None
    when an end is missing (the evidence is unknown)."""
    lo, hi = interval
    if lo is None or hi is None:
        return None
    return hi < design * (1.0 - tolerance) or lo > design * (1.0 + tolerance)


def damper_checks(
    conditions: Conditions,
    t: float,
    identified: Identified | None,
    design_b: float,
    design_K: float,
    other_K: float,
    setting: str,
    predicted_margin: float | None,
    settings: MonitorSettings,
) -> list[Event]:
    """DAMPER_DEGRADED, SPRING_MISMATCH and MEASURED_MARGIN_LOW from the identified hinge: evaluated only
    while it is `identified` (otherwise unknown: no evidence either way), each against the design of the
    setting in effect (N m s/rad, N m/rad) beyond its tolerance."""
    if identified is None or identified.state != IdentificationState.IDENTIFIED:
        return []  # unknown: neither raises nor clears (Condition.update with None)
    block = identified
    high = block.margin_95[1]
    checks = (
        (
            DAMPER_DEGRADED,
            _beyond(block.b_95, design_b, settings.damper_tolerance),
            lambda: DamperValues(block.b, *block.b_95, design_b),
        ),
        (
            SPRING_MISMATCH,
            _beyond(block.k_95, design_K, settings.spring_tolerance),
            lambda: SpringValues(block.k, *block.k_95, design_K, other_K, setting),
        ),
        (
            MEASURED_MARGIN_LOW,
            high is not None and high < settings.margin_warning,
            lambda: MeasuredMarginValues(block.margin, *block.margin_95, predicted_margin),
        ),
    )
    out = []
    for event, condition, values in checks:
        e = conditions[event].update(t, condition, values)
        if e:
            out.append(e)
    return out
