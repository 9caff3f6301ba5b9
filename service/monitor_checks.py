"""The monitor's event conditions: each check turns estimates into raise/clear evaluations.

Pure functions over a spacecraft's `Conditions` (the persistence state of `EVENTS`' conditions) and the
numbers of one estimate; each returns the events it produced. Thresholds come from `MonitorSettings`.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from nutmon.service.events import (
    EVENTS,
    Condition,
    DamperStalledValues,
    Event,
    MarginValues,
    NutationGrowingValues,
    ResidualNutationValues,
    TauInconsistentValues,
    WobbleDivergingValues,
)
from nutmon.service.monitor_settings import Z95, MonitorSettings
from nutmon.sim.exact import REGIME_TEXT, Regime
from nutmon.sim.predict import Prediction

__all__ = [
    "CONDITIONS",
    "Conditions",
    "DriftTracker",
    "divergence_check",
    "fit_checks",
    "json_float",
    "margin_checks",
    "stall_checks",
]

# the conditions a restart of the estimators leaves alone: they do not depend on the fit
_KEPT_ACROSS_RESTARTS = ("STABILITY_MARGIN_LOW", "STABILITY_MARGIN_GONE", "WOBBLE_DIVERGING")
CONDITIONS = tuple(
    name for name, e in EVENTS.items() if e.persistence is not None and name != "TELEMETRY_STALE"
)


def json_float(x: float | None) -> float | None:
    """x as a float, None if absent or not finite (JSON has no inf/nan)."""
    return None if x is None or not math.isfinite(x) else float(x)


class Conditions(dict[str, Condition]):
    """One spacecraft's conditions, by event name."""

    def __init__(self) -> None:
        super().__init__((name, Condition(name)) for name in CONDITIONS)

    def restart(self, period: float, settings: MonitorSettings) -> None:
        """After an estimator restart: forget the fit-based evidence; growth must persist a period."""
        self["NUTATION_GROWING"].raise_after = max(
            settings.growing_min_estimates, math.ceil(period / settings.estimate_period)
        )
        for name, c in self.items():
            if name not in _KEPT_ACROSS_RESTARTS:
                c.reset()

    def active_names(self) -> list[str]:
        return sorted(n for n, c in self.items() if c.active)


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
    """TAU_INCONSISTENT (the converged tau against the exact prediction) and NUTATION_GROWING."""
    out = []
    exact = prediction.tau_exact if prediction is not None else math.nan
    inconsistent = False
    if state == "converged" and math.isfinite(exact) and exact > 0 and alpha > 0:
        sigma_tau = sigma_alpha / alpha**2
        allowed = Z95 * math.hypot(sigma_tau, settings.prediction_tolerance * exact)
        inconsistent = abs(1.0 / alpha - exact) > allowed
    e = conditions["TAU_INCONSISTENT"].update(
        t,
        inconsistent,
        f"measured tau {1 / alpha if alpha > 0 else math.inf:.4g} s, 95 % [{tau_lo or 0:.4g}, "
        f"{tau_hi if tau_hi is not None else math.inf:.4g}] s vs predicted {exact:.4g} s",
        TauInconsistentValues(
            json_float(1 / alpha if alpha > 0 else None),
            json_float(tau_lo),
            json_float(tau_hi),
            json_float(exact),
        ),
    )
    if e:
        out.append(e)
    e = conditions["NUTATION_GROWING"].update(
        t,
        state == "growing",
        f"nutation grows, e-folding time {(-1 / alpha) if alpha < 0 else math.inf:.4g} s",
        NutationGrowingValues(json_float(-1 / alpha if alpha < 0 else None), alpha),
    )
    if e:
        out.append(e)
    return out


def stall_checks(
    conditions: Conditions,
    t: float,
    locked: bool,
    stalled_before: bool,
    beta_ratio: float | None,
    residual: float | None,
    a_y: float,
    noise_y: float,
    requirement: float,
    settings: MonitorSettings,
) -> tuple[list[Event], bool]:
    """Damper stall (the hinge not moving while nutation remains) and the residual it leaves (Eq. 42
    form, to compare with Eq. 44). beta_ratio: the hinge's motion at the nutation frequency relative to
    Eq. 11's forced response. Returns (events, stalled now)."""
    out = []
    stalled = stalled_before
    nutating = a_y > settings.snr_min * noise_y and a_y > settings.nutating_min_rate
    stalling = nutating and (locked or (beta_ratio is not None and beta_ratio < settings.stall_ratio))
    moving = (not locked) and beta_ratio is not None and beta_ratio > settings.moving_ratio
    cond = conditions["DAMPER_STALLED"]
    why = "lockout" if locked else "stiction"
    e = cond.update(
        t,
        stalling if not cond.active else not moving,
        f"damper stalled ({why}) with {math.degrees(residual or 0):.3g} deg of nutation",
        DamperStalledValues(why, json_float(residual), json_float(beta_ratio)),
    )
    if e:
        out.append(e)
        stalled = e.state == "raised"
    e = conditions["RESIDUAL_NUTATION_HIGH"].update(
        t,
        stalled and residual is not None and residual > requirement,
        f"residual nutation {math.degrees(residual or 0):.3g} deg > requirement "
        f"{math.degrees(requirement):.3g} deg",
        ResidualNutationValues(json_float(residual), requirement),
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
            self._n, self._sum_t, self._sum_beta, self._sum_wy = 0, 0.0, 0.0, 0.0


def divergence_check(
    conditions: Conditions, t: float, drift: DriftTracker, settings: MonitorSettings
) -> list[Event]:
    """Static divergence: the means of beta and w_y drift away one way, each step larger than the last
    (an exponential, not an oscillation), over the last `drift_blocks` blocks."""
    diverging = False
    values = WobbleDivergingValues()
    blocks = list(drift.blocks)[-settings.drift_blocks :]
    if len(blocks) == settings.drift_blocks:
        arr = np.array(blocks)
        d_beta, d_wy = np.diff(arr[:, 1]), np.diff(arr[:, 2])
        one_way = np.all(np.sign(d_beta) == np.sign(d_beta[0])) and np.all(np.sign(d_wy) == np.sign(d_wy[0]))
        growing = np.all(np.abs(d_beta[1:]) > settings.drift_acceleration * np.abs(d_beta[:-1]))
        big = abs(arr[-1, 1] - arr[0, 1]) > settings.drift_min_beta
        diverging = bool(one_way and growing and big)
        if diverging:
            ratio = float(np.mean(np.abs(d_beta[1:] / d_beta[:-1])))
            dt = float(np.mean(np.diff(arr[:, 0])))
            values = WobbleDivergingValues(
                float(arr[-1, 1]), float(arr[-1, 2]), json_float(dt / math.log(ratio))
            )
    e = conditions["WOBBLE_DIVERGING"].update(
        t,
        diverging,
        f"wobble diverging: beta mean {math.degrees(values.beta_mean):.3g} deg, e-folding "  # type: ignore[arg-type]
        f"{values.growth_time or 0:.3g} s (static divergence)"
        if diverging
        else "wobble no longer diverging",
        values,
    )
    return [e] if e else []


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
    values = MarginValues(
        json_float(m), json_float(prediction.zeta), spin, K, REGIME_TEXT[Regime(prediction.regime)]
    )
    for name, cond in (
        ("STABILITY_MARGIN_GONE", m <= 0),
        ("STABILITY_MARGIN_LOW", 0 < m < settings.margin_warning),
    ):
        e = conditions[name].update(t, bool(cond), f"predicted stability margin {m:.3g} (Eq. 39)", values)
        if e:
            out.append(e)
    return out
