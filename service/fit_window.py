"""The fit's data for one spacecraft: what the estimators see since the last restart, and the baseline.

`Baseline` is what the theory predicts for the current spin rate and spring (re-made on a change).
`FitWindow` holds the block means since the last restart (after the settling wait), the recent cycles
(for the wobble and the stall check) and the estimator's warm start; a restart is a new `FitWindow`.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from nutmon.schemas.messages import FitState
from nutmon.service.estimators import BlockAverager, FitResult, fit_damped_mode, harmonic_fit, profile_scan
from nutmon.service.monitor_settings import Z95, MonitorSettings
from nutmon.sim import theory
from nutmon.sim.exact import exact_modes
from nutmon.sim.predict import Prediction, predict
from nutmon.sim.spacecraft import MassProperties, Spacecraft

__all__ = ["Baseline", "FitWindow", "Recent", "RecentCycles", "make_baseline"]


@dataclass(frozen=True)
class Baseline:
    """The predictions the estimates are compared with, for one spin rate (rad/s) and hinge state."""

    spin: float
    prediction: Prediction
    lam_pred: float  # rad/s: the frequency the gyros see oscillate (the rigid body's if there is none)
    alpha_seen: float  # 1/s: that oscillation's decay rate (0 if it does not decay): the fit's first guess
    settle: float  # s to wait after a restart for the other modes to die out

    @property
    def period(self) -> float:
        return 2 * math.pi / self.lam_pred


def make_baseline(
    craft: Spacecraft, K: float, locked: bool, spin: float, settings: MonitorSettings
) -> Baseline:
    h = craft.hinge
    mp = craft.mass_properties
    prediction = predict(mp, K, 0.0 if locked else h.damping, spin, craft.j0, h.stiction_torque, optima=False)
    modes = exact_modes(mp, K, h.damping, spin)
    # the fit follows what the gyros see oscillate: the oscillatory mode with the most rigid-body energy
    # (past the boundary the nutation root itself is real; the oscillation left is this mode)
    seen = complex(modes.oscillatory_eigenvalue)
    others = [
        -1.0 / z.real
        for z in modes.eigenvalues
        if z.real < 0 and abs(z - seen) > 1e-12 and abs(z - np.conj(seen)) > 1e-12
    ]
    # let the fast appendage mode die out before the fit starts
    settle = min(settings.settle_time_constants * max(others, default=0.0), settings.settle_cap)
    lam = seen.imag if math.isfinite(seen.imag) and seen.imag > 0 else float(theory.lambda_rigid(mp, spin))
    alpha = -seen.real if math.isfinite(seen.real) and seen.real < 0 else 0.0
    return Baseline(spin, prediction, max(lam, settings.min_lambda), alpha, settle)


class RecentCycles:
    """Block means (4 channels: w_x, w_y, beta, w_z) of the last `span` seconds: the recent cycles."""

    def __init__(self, span: float, length: int) -> None:
        self.span = span
        self.blocks = BlockAverager(length, channels=4)

    def add(self, t: float, y: tuple[float, ...]) -> None:
        self.blocks.add(t, y)
        while len(self.blocks.t) > 2 and self.blocks.t[0] < self.blocks.t[-1] - self.span:
            self.blocks.t.popleft()
            self.blocks.y.popleft()

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        return self.blocks.arrays()


@dataclass(frozen=True)
class Recent:
    """What the recent cycles say: the wobble (dc), the nutation's size and the hinge's response."""

    dc: np.ndarray  # (3,) w_x, w_y rad/s, beta rad
    dc_sigma: np.ndarray  # (3,)
    nutation_angle: float | None  # rad, Eq. 19 semi-major axis form
    residual_eq42: float | None  # rad, theta = B w_yn/(C Omega)
    beta_ratio: float | None  # hinge motion / Eq. 11's forced response
    a_y: float  # rad/s, w_y nutation amplitude
    noise_y: float  # rad/s, its noise

    @staticmethod
    def none() -> Recent:
        return Recent(np.full(3, np.nan), np.full(3, np.inf), None, None, None, 0.0, 0.0)


class FitWindow:
    """Everything a restart clears: the fit's block means, the recent cycles, the warm start; and the
    two fits over them (the damped mode over the window, a harmonic fit over the recent cycles)."""

    def __init__(self, t: float, baseline: Baseline, sample_rate: float, settings: MonitorSettings) -> None:
        period = baseline.period
        self.baseline = baseline
        self.settings = settings
        length = max(1, int(period / settings.blocks_per_period * sample_rate))
        self.start = t  # s: the restart
        self.settle = baseline.settle
        self.blocks = BlockAverager(length, 3, settings.max_blocks)
        self.recent = RecentCycles(settings.recent_periods * period, length)
        self.fit: FitResult | None = None
        self.fit_lam = baseline.lam_pred
        self.fit_alpha: float | None = None
        self.snr = 0.0
        self.next_rescan = t
        self.stalled = False
        # recent wobble estimates, to compare the newest with that of a window earlier (a wobble step)
        self.dc_history: deque = deque(
            maxlen=4 * int(settings.recent_periods * period / settings.estimate_period) + 8
        )

    def add(self, t: float, w_x: float, w_y: float, beta: float, w_z: float) -> None:
        self.recent.add(t, (w_x, w_y, beta, w_z))
        if t - self.start >= self.settle:
            self.blocks.add(t, (w_x, w_y, beta))

    def keep(self, fit: FitResult) -> None:
        self.fit, self.fit_lam, self.fit_alpha = fit, fit.lam, fit.alpha

    def recent_cycles(self, mp: MassProperties, locked: bool, spin: float) -> Recent:
        """A harmonic fit of the recent cycles at the fit's frequency and decay (the prediction's until
        there is a fit): the wobble, the nutation angle and the hinge's response to the nutation.
        spin: rad/s."""
        base, s = self.baseline, self.settings
        tw, Yw = self.recent.arrays()
        if not (len(tw) >= 8 and tw[-1] - tw[0] >= s.recent_min_share * self.recent.span):
            return Recent.none()
        lam_h = self.fit.lam if self.fit is not None else base.lam_pred
        alpha_h = self.fit.alpha if self.fit is not None else base.alpha_seen
        dc4, amp4, resid4 = harmonic_fit(tw, Yw, lam_h, alpha_h)
        a_x, a_y_c, a_b = amp4[0], amp4[1], amp4[2]
        a_y = abs(a_y_c)
        # H_t,n phasor (Eq. 19); beta_dot_n = i lam beta_n
        hx = mp.A * a_x + mp.Jp * 1j * lam_h * a_b
        hy = mp.B * a_y_c - mp.J * a_b * spin
        semi_major = math.sqrt(max((abs(hx) ** 2 + abs(hy) ** 2 + abs(hx * hx + hy * hy)) / 2.0, 0.0))
        pred = base.prediction
        # Eq. 11's forced hinge response per unit w_y: |g| / |u + i v|
        expected = abs(pred.g) / math.hypot(pred.u_improved, pred.v_improved) if not locked else 0
        noise_y = resid4[1] / math.sqrt(len(tw))
        self.snr = a_y / max(noise_y, 1e-15)
        beta_ratio = (abs(a_b) / a_y) / expected if a_y > s.snr_min * noise_y and expected > 0 else None
        return Recent(
            dc=dc4[:3],
            dc_sigma=resid4[:3] * math.sqrt(2.0 / len(tw)),  # ~ rms / sqrt(N/2) for a mean beside a sinusoid
            nutation_angle=math.atan2(semi_major, mp.C * spin),
            residual_eq42=math.atan2(mp.B * a_y, mp.C * spin),  # Eq. 42: theta = B w_yn/(C Omega)
            beta_ratio=beta_ratio,
            a_y=a_y,
            noise_y=noise_y,
        )

    def wobble_stepped(self, t: float, recent: Recent) -> bool:
        """A new constant torque (thruster, burn) shifts the wobble: compare the recent cycles' mean with
        that of the window before them; True for a shift far beyond both uncertainties."""
        s = self.settings
        dc, dc_sigma = recent.dc, recent.dc_sigma
        self.dc_history.append((t, dc[:2].copy(), dc_sigma[:2].copy()))
        earlier = [h for h in self.dc_history if h[0] <= t - self.recent.span]
        if not earlier:
            return False
        _, dc0, sig0 = earlier[-1]
        shift = np.abs(dc[:2] - dc0)
        scale = np.sqrt(dc_sigma[:2] ** 2 + sig0**2) + 1e-15
        size = s.step_share * (np.abs(dc[:2]) + recent.a_y) + 1e-12
        return bool(np.any((shift / scale > s.step_sigmas) & (shift > size)))

    def advance_fit(self, t: float) -> tuple[FitState, FitResult | None]:
        """Advance the damped-mode fit over the window: (its state, the fit or None)."""
        s, base = self.settings, self.baseline
        period = base.period
        if self.stalled:
            return FitState.STALLED, self.fit
        if self.fit is None and self.snr < s.snr_min:
            return FitState.NOT_ENOUGH_DATA, None  # no nutation above the noise: nothing to fit yet
        tb, Yb = self.blocks.arrays()
        if len(tb) < 8 or tb[-1] - tb[0] < s.min_cycles * period:
            return FitState.NOT_ENOUGH_DATA, None
        gyro = Yb[:, :2]
        alpha0 = self.fit_alpha if self.fit_alpha is not None else base.alpha_seen
        fit = fit_damped_mode(tb, gyro, np.ones(2), alpha0, self.fit_lam)
        if (
            fit is None or abs(fit.lam / self.fit_lam - 1) > s.rescan_lambda_change
        ) and t >= self.next_rescan:
            self.next_rescan = t + period  # a profile scan costs: at most once a period
            span = max(tb[-1] - tb[0], 1e-3)
            lo, hi = s.rescan_range
            lams = np.arange(lo * base.lam_pred, hi * base.lam_pred, math.pi / (4.0 * span))[
                : s.rescan_max_points
            ]
            fit = fit_damped_mode(
                tb, gyro, np.ones(2), alpha0, profile_scan(tb, gyro, alpha0, lams, base.lam_pred)
            )
        if fit is None:
            return FitState.NOT_ENOUGH_DATA, None
        self.keep(fit)
        sigma_alpha = math.sqrt(max(fit.cov[0, 0], 0.0))
        quality = float(np.mean(fit.sigma / np.maximum(np.abs(fit.amp[:2]), 1e-15)))
        if quality > s.fit_quality_limit:  # the model does not explain the data (yet): no verdict on tau
            return FitState.CONVERGING, fit
        if (
            fit.alpha < 0
            and fit.alpha + Z95 * sigma_alpha < 0
            and sigma_alpha < s.growing_max_rel_sigma * abs(fit.alpha)
        ):
            return FitState.GROWING, fit
        if fit.alpha > 0 and sigma_alpha / fit.alpha < s.converged_rel_sigma:
            return FitState.CONVERGED, fit
        return FitState.CONVERGING, fit
