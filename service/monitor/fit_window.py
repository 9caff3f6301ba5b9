"""The fit's data for one spacecraft: what the estimators see since the last restart, and the baseline.

`Baseline` is what the theory predicts for the current spin rate and spring (re-made on a change).
`FitWindow` holds the block means since the last restart (after the settling wait), the recent cycles
(for the wobble and the stall check) and the estimator's warm start; a restart is a new `FitWindow`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from nutmon.schemas.messages import Identified
from nutmon.schemas.types import FitState
from nutmon.service.estimators import (
    BlockAverager,
    FitResult,
    RecentCycles,
    fit_damped_mode,
    profile_scan,
    with_model_error,
)
from nutmon.service.monitor.damper import hinge_moved
from nutmon.service.monitor.settings import MonitorSettings
from nutmon.service.monitor.wobble import (
    Means,
    StepSearch,
    WobbleSteps,
    constant_wobble,
    place_step,
    slow_mean,
)
from nutmon.sim.analysis import theory
from nutmon.sim.analysis.exact import exact_modes, hinge_model
from nutmon.sim.analysis.identify import hinge_amplitude_from_rates
from nutmon.sim.analysis.predict import Prediction, predict
from nutmon.sim.model.spacecraft import MassProperties, Spacecraft

__all__ = [
    "Baseline",
    "FitWindow",
    "Recent",
    "RecentCycles",
    "identified_modes",
    "implied_hinge",
    "make_baseline",
]


@dataclass(frozen=True)
class Baseline:
    """The predictions the estimates are compared with, for one spin rate (rad/s) and hinge state."""

    spin: float
    prediction: Prediction
    lam_pred: float  # rad/s: the frequency the gyros see oscillate (the rigid body's if there is none)
    alpha_seen: float  # 1/s: that oscillation's decay rate (0 if it does not decay): the fit's first guess
    settle: float  # s to wait after a restart for the fast modes to die out
    slow_rate: float | None  # 1/s (< 0): a slow real mode to fit beside the oscillation, None if none
    drifts: bool = False  # a real root grows (static divergence): the wobble is predicted to drift
    # the other decaying modes (eigenvalues, Im >= 0, 1/s): neither the oscillation seen nor the slow mode
    other_modes: tuple[complex, ...] = ()
    # the hinge of the model (K N m/rad, b N m s/rad; locked: stiff): what the gyros alone imply of the
    # hinge's motion where the telemetry has no hinge angle (Eqs. 9 and 46)
    model_hinge: tuple[float, float] = (math.nan, math.nan)

    @property
    def period(self) -> float:
        return 2 * math.pi / self.lam_pred


class _Structure(NamedTuple):
    """The modes the fit is built around for one hinge (`_structure`)."""

    seen: complex  # 1/s: the oscillatory mode the gyros see
    settle: float  # s
    slow_rate: float | None  # 1/s
    drifts: bool
    other: tuple[complex, ...]  # 1/s (Im >= 0)


def _structure(
    mp: MassProperties, K_model: float, b_model: float, spin: float, settings: MonitorSettings
) -> _Structure:
    """Which of the exact modes (Eqs. 7-9 at K_model N m/rad, b_model N m s/rad, spin rad/s) the fit
    follows, which it waits out after a restart and which it fits beside the oscillation."""
    modes = exact_modes(mp, K_model, b_model, spin)
    # the fit follows what the gyros see oscillate: the oscillatory mode with the most rigid-body energy
    # (past the boundary the nutation root itself is real; the oscillation left is this mode)
    seen = complex(modes.oscillatory_eigenvalue)
    alpha = -seen.real if math.isfinite(seen.real) and seen.real < 0 else 0.0
    tau_seen = 1.0 / alpha if alpha > 0 else math.inf
    others = [
        z
        for z in modes.eigenvalues
        if z.real < 0 and abs(z - seen) > 1e-12 and abs(z - np.conj(seen)) > 1e-12
    ]
    # modes much faster than the oscillation are waited out; a slower real one is fitted beside it
    # (waiting it out would wait out the signal)
    fast = [-1.0 / z.real for z in others if -1.0 / z.real < settings.fast_mode_share * tau_seen]
    slow = [z.real for z in others if z.imag == 0 and -1.0 / z.real >= settings.fast_mode_share * tau_seen]
    settle = min(settings.settle_time_constants * max(fast, default=0.0), settings.settle_cap)
    slow_rate = max(slow) if slow and math.isfinite(tau_seen) else None  # the slowest
    drifts = any(z.imag == 0 and z.real > 0 for z in modes.eigenvalues)
    other = tuple(complex(z) for z in others if z.imag >= 0 and not (z.imag == 0 and z.real == slow_rate))
    return _Structure(seen, settle, slow_rate, drifts, other)


def make_baseline(
    craft: Spacecraft, K: float, locked: bool, spin: float, settings: MonitorSettings
) -> Baseline:
    h = craft.hinge
    mp = craft.mass_properties
    K_model, b_model = hinge_model(mp, K, h.damping, spin, locked)  # one model for both analyses
    prediction = predict(mp, K_model, b_model, spin, craft.j0, h.stiction_torque, optima=False)
    st = _structure(mp, K_model, b_model, spin, settings)
    seen = st.seen
    alpha = -seen.real if math.isfinite(seen.real) and seen.real < 0 else 0.0
    lam = seen.imag if math.isfinite(seen.imag) and seen.imag > 0 else float(theory.lambda_rigid(mp, spin))
    return Baseline(
        spin,
        prediction,
        max(lam, settings.min_lambda),
        alpha,
        st.settle,
        st.slow_rate,
        st.drifts,
        st.other,
        (K_model, b_model),
    )


def identified_modes(
    mp: MassProperties, baseline: Baseline, K: float, b: float, settings: MonitorSettings
) -> tuple[complex, ...] | None:
    """The other modes (1/s) of the hinge as identified (K N m/rad, b N m s/rad), for the fast-mode trim
    in place of the design's; None where its structure differs from the baseline's (a slow real mode
    appears or goes: the fit's model would change, not only what it waits out).

    A hinge off design has other hinge modes: on soft-spring (K 0.7x) the design's 5.1-s boom mode is a
    7.3-s one, its leftover after a generic start was trimmed against the wrong exponential and biased
    tau by 3e-4 (1.2 sigma at 1e-5 rad/s): coverage 69-79 %."""
    st = _structure(mp, K, b, baseline.spin, settings)
    if (st.slow_rate is None) != (baseline.slow_rate is None) or st.drifts != baseline.drifts:
        return None
    return st.other


class Recent(NamedTuple):
    """What the recent cycles say: the wobble (dc), the nutation's size and the hinge's response. (A
    NamedTuple, not a frozen dataclass: one is made every estimate, and its construction cost a tenth of
    the recent cycles' time.)"""

    dc: tuple[float, float, float]  # w_x, w_y rad/s, beta rad
    dc_sigma: tuple[float, float, float]
    nutation_angle: float | None  # rad, Eq. 19 semi-major axis form
    beta_ratio: float | None  # hinge motion / Eq. 11's forced response
    beta_ratio_sigma: float  # its 1-sigma (hinge and gyro noise)
    a_y: float  # rad/s, w_y nutation amplitude
    noise_y: float  # rad/s, its noise

    @staticmethod
    def none() -> Recent:
        return _NO_RECENT


_NO_RECENT = Recent((math.nan,) * 3, (math.inf,) * 3, None, None, math.inf, 0.0, 0.0)
FAST_MODES_BIAS = 0.3  # sigmas: the most a fast modes' leftover may bias the fit by
FAST_MODES_LOOKED = 10.0  # their slowest time constants: a window this long found clean stays clean
_MIN_BLOCKS = 8  # the fewest blocks a fit is made from (and a step inside a window must leave either side)


def implied_hinge(
    mp: MassProperties,
    spin: float,
    s: complex,
    a_x: complex,
    a_y: complex,
    dc: Means,
    hinge: tuple[float, float],
) -> tuple[complex, Means]:
    """Where the telemetry has no hinge angle: the hinge's complex amplitude (rad) in the mode s (1/s)
    whose rate amplitudes are a_x, a_y (rad/s) (Eq. 9), and the wobble `dc` (w_x, w_y rad/s, beta rad)
    with its beta as the wobble's w_y implies (Eq. 46); hinge (K N m/rad, b N m s/rad), spin rad/s."""
    K, b = hinge
    a_beta = hinge_amplitude_from_rates(mp, spin, s, a_x, a_y, K, b)  # Eq. 9
    return a_beta, (dc[0], dc[1], theory.wobble_hinge_angle(mp, spin, dc[1], K))  # Eq. 46


def linearisation_eps2(tb: np.ndarray, Yb: np.ndarray, fit: FitResult, spin: float) -> float:
    """eps^2, the relative accuracy of the linear model over the window: eps the largest of the
    transverse rate over the spin rate (rad/s; the nutation at the window start, and the wobble) and the
    hinge angle (rad)."""
    spin = max(spin, 1e-9)
    growth = math.exp(min(fit.alpha * (tb[-1] - tb[0]), 50.0))
    rates = float(np.max(np.abs(fit.amp[:2]))) * growth + float(np.max(np.abs(fit.dc[:2])))
    eps = max(rates / spin, float(np.max(np.abs(Yb[:, 2]))))
    return eps**2


def linear_start(tb: np.ndarray, Yb: np.ndarray, fit: FitResult, spin: float, eps2_max: float) -> int:
    """The first block from which on the linear model holds to eps2_max (`linearisation_eps2`'s eps^2
    over the blocks from there): 0 if from the start, len(tb) if nowhere (a nutation that does not
    decay, a wobble or hinge angle too large on its own)."""
    if not fit.alpha > 0:
        return len(tb)
    spin = max(spin, 1e-9)
    decay = np.exp(np.minimum(fit.alpha * (fit.t_ref - tb), 50.0))
    rates = float(np.max(np.abs(fit.amp[:2]))) * decay + float(np.max(np.abs(fit.dc[:2])))
    beta_after = np.maximum.accumulate(np.abs(Yb[::-1, 2]))[::-1]  # |beta| max from each block on
    ok = np.flatnonzero(np.maximum(rates / spin, beta_after) ** 2 <= eps2_max)
    return int(ok[0]) if len(ok) else len(tb)


def fast_modes_start(
    tb: np.ndarray, Y: np.ndarray, fit: FitResult, modes: tuple[complex, ...], eps2: float
) -> int:
    """The first block from which on what is left of the analysis's other modes (eigenvalues, 1/s: a
    restart's fast modes), fitted to the fit's residual Y - model, can bias the fit by at most
    `FAST_MODES_BIAS` of a sigma; 0 where they are not significant (their fitted part no larger than
    the noise alone would give it, at 3 sigma of its chi-square) or there are none.

    A leftover d in the data biases any fitted parameter by at most ||d|| / sigma of its own sigma
    (Cauchy-Schwarz on the least-squares normal equations), so the blocks go until the leftover's
    energy over the rest of the window, in units of the residual's per-block sigma (and at least the
    linear model's own accuracy, eps2 of the nutation's amplitude: without noise the residual is that),
    is under FAST_MODES_BIAS^2. Below the noise in every block was not enough: a 21-s real mode of a
    generic start, one block sigma over several blocks, left a 0.5-sigma tau bias on average."""
    if not modes or len(tb) < 2 * _MIN_BLOCKS:
        return 0
    tt, t0 = tb - fit.t_ref, tb - tb[0]
    nut = np.exp(complex(-fit.alpha, fit.lam) * tt)
    model = fit.dc[None, : Y.shape[1]] + (fit.amp[None, : Y.shape[1]] * nut[:, None]).real
    if fit.real_rate is not None and fit.real_amp is not None:
        model = model + fit.real_amp[None, : Y.shape[1]] * np.exp(fit.real_rate * tt)[:, None]
    R = Y - model
    cols = []
    for z in modes:
        e = np.exp(np.clip(z.real * t0, -50.0, 50.0))
        cols += [e] if z.imag == 0 else [e * np.cos(z.imag * t0), e * np.sin(z.imag * t0)]
    F = np.column_stack(cols)
    coef, *_ = np.linalg.lstsq(F, R, rcond=None)
    fast = F @ coef  # (n, channels): the fast modes' part of the residual
    floor = eps2 * np.abs(fit.amp[: Y.shape[1]]) * float(np.exp(np.clip(-fit.alpha * tt[0], -50.0, 50.0)))
    sigma = np.maximum(np.sqrt(np.mean((R - fast) ** 2, axis=0)), floor) + 1e-300
    energy = np.sum((fast / sigma) ** 2, axis=1)  # per block, in sigma^2
    tail = np.cumsum(energy[::-1])[::-1]  # from each block to the window's end
    dof = F.shape[1] * Y.shape[1]  # what noise alone puts into the fitted part: chi-square(dof)
    if tail[0] <= dof + 3.0 * math.sqrt(2.0 * dof):
        return 0
    under = np.flatnonzero(tail < FAST_MODES_BIAS**2)
    return int(under[0]) if len(under) else len(tb)


def fit_verdict(tb: np.ndarray, fit: FitResult, converged_span: float, s: MonitorSettings) -> FitState:
    """What a fit over the blocks at tb (s) says: converged, converging, growing or a model mismatch;
    converged_span: s of data before a fit may be called converged."""
    sigma_alpha = math.sqrt(fit.var_alpha)
    # does the mode explain the data? residual against the mode's rms over the window (not against
    # its newest amplitude, which the decay makes small while the fit stays good)
    tt = tb - fit.t_ref
    mode_rms = np.abs(fit.amp[:2]) * math.sqrt(float(np.mean(np.exp(-2.0 * fit.alpha * tt))) / 2.0)
    quality = float(np.mean(fit.sigma[:2] / np.maximum(mode_rms, 1e-15)))
    if quality > s.fit_quality_limit:  # the model does not explain the data (yet): no verdict on tau
        return FitState.CONVERGING
    if fit.alpha + s.growing_sigmas * sigma_alpha < 0:
        return FitState.GROWING
    if fit.model_var is None:
        return FitState.CONVERGING  # the model check has not been possible yet
    if math.sqrt(fit.model_var) > s.converged_rel_sigma * abs(fit.alpha):
        return FitState.MODEL_MISMATCH  # model error alone keeps tau from converging
    if fit.t_span < converged_span:
        return FitState.CONVERGING  # too few cycles for the covariance to be the whole story
    if fit.alpha > 0 and sigma_alpha / fit.alpha < s.converged_rel_sigma:
        return FitState.CONVERGED
    return FitState.CONVERGING


class FitWindow:
    """Everything a restart clears: the fit's block means, the recent cycles, the warm start; and the
    two fits over them (the damped mode over the window, a harmonic fit over the recent cycles)."""

    def __init__(
        self, t: float, baseline: Baseline, sample_rate: float, settings: MonitorSettings, hinge: bool = True
    ) -> None:
        period = baseline.period
        self.baseline = baseline
        self.settings = settings
        length = max(1, int(period / settings.blocks_per_period * sample_rate))
        self.start = t  # s: the restart
        self.settle = baseline.settle
        self.blocks = BlockAverager(length, 3, settings.max_blocks)
        recent_span = settings.recent_periods * period
        if baseline.alpha_seen > 0:  # a nutation that dies within two periods: its own life is enough
            recent_span = min(recent_span, settings.min_decay_times / baseline.alpha_seen)
        # the span holds recent_periods x blocks_per_period blocks at most; twice that bounds the ring
        recent_blocks = 2 * math.ceil(settings.recent_periods * settings.blocks_per_period) + 16
        self.recent = RecentCycles(recent_span, length, recent_blocks)
        self.fit: FitResult | None = None
        self.fit_lam = baseline.lam_pred
        self.fit_alpha: float | None = None
        self.fit_t = t  # s: when the last fit was made
        self._model_rel: float | None = None  # the last model-error judgement, 1-sigma over alpha
        self._real_model_rel: float | None = None  # the same for the slow real mode's rate
        self.fit_rate: float | None = baseline.slow_rate
        self.channel_sigma: np.ndarray | None = None  # the last slow-mode fit's residual rms per channel
        self.snr: float | None = None  # the recent cycles' nutation over noise; None until they fill
        self.next_rescan = t
        self.rescan_wait = baseline.period  # s between profile scans (doubled by each fruitless one)
        self.stalled = False
        self.hinge_measured = hinge  # False: gyros alone, the hinge's motion the model's (`implied_hinge`)
        # the last converged fit and when it was made (s): what is shown, held, during a stall; a restart
        # that leaves the dynamics alone hands it to the next window as `held`
        self.last_converged: tuple[FitResult, float] | None = None
        self.held: tuple[FitResult, float] | None = None
        self._last: tuple[tuple[int, bool], tuple[FitState, FitResult | None]] | None = None
        self._harmonic: tuple[tuple, tuple[tuple[float, ...], list[complex], list[float]]] | None = None
        # recent wobble estimates, to compare the newest with that of a window earlier (a wobble step)
        self._fast_trimmed = False  # the window's start was moved past the restart's fast modes
        self.fit_hinge: tuple[float, float] | None = None  # (K, b) identified whose modes are trimmed
        self._step_checked: float | None = None  # the fit time the window was last searched for a step
        self.steps = WobbleSteps(
            settings, 4 * int(settings.recent_periods * period / settings.estimate_period) + 8
        )

    def add(self, t: float, w_x: float, w_y: float, beta: float) -> None:
        self.recent.add(t, w_x, w_y, beta)
        if t - self.start >= self.settle:
            self.blocks.add(t, (w_x, w_y, beta))

    def follow_hinge(self, mp: MassProperties, ident: Identified | None, ref: tuple[float, float]) -> None:
        """Trim the identified hinge's other modes (`identified_modes`) from the next fit on, looked for
        again even where the design's were trimmed already, once the identification `ident` says the
        hinge is off `ref` (K N m/rad, b N m s/rad: the design's, or those the modes were made for;
        `damper.hinge_moved`). ident None: take `ref` as identified (a restart that kept the hinge)."""
        moved = (
            ref if ident is None else hinge_moved(ident, self.fit_hinge or ref, self.settings.fit_modes_share)
        )
        if moved is None:
            return
        self.fit_hinge = moved
        modes = identified_modes(mp, self.baseline, *moved, self.settings)
        if modes is not None:
            self.baseline = dataclasses.replace(self.baseline, other_modes=modes)
            self._fast_trimmed = False
            self._last = None  # the next advance refits

    def keep(self, fit: FitResult, t: float) -> None:
        self.fit, self.fit_lam, self.fit_alpha, self.fit_t = fit, fit.lam, fit.alpha, t
        if fit.real_rate is not None:
            self.fit_rate = fit.real_rate

    def best_held(self) -> tuple[FitResult, float] | None:
        """The converged fit to hand on (at a restart) or to show held (in a stall), with its time (s)."""
        return self.last_converged or self.held

    def recent_cycles(self, mp: MassProperties, locked: bool, spin: float) -> Recent:
        """A harmonic fit of the recent cycles at the fit's frequency and decay (the prediction's until
        there is a fit): the wobble, the nutation angle and the hinge's response to the nutation.
        spin: rad/s."""
        base, s = self.baseline, self.settings
        recent_blocks = self.recent
        n = len(recent_blocks)
        if not (n >= 8 and recent_blocks.time_span() >= s.recent_min_share * recent_blocks.span):
            return Recent.none()
        lam_h = self.fit.lam if self.fit is not None else base.lam_pred
        alpha_h = self.fit.alpha if self.fit is not None else base.alpha_seen
        if self.stalled:
            alpha_h = 0.0  # a stalled damper no longer damps: the nutation left stays as it is
        # the same blocks at the same frequency and decay give the same fit: once per new block, not
        # once per estimate (blocks longer than the estimate period)
        key = (recent_blocks.added, n, lam_h, alpha_h)
        if self._harmonic is None or self._harmonic[0] != key:
            dc3, amp3, resid3 = self.recent.harmonic(lam_h, alpha_h)
            self._harmonic = (key, (tuple(dc3), amp3, resid3))
        dc, (a_x, a_y_c, a_b), (r_x, r_y, r_b) = self._harmonic[1]
        a_y = abs(a_y_c)
        if not self.hinge_measured:  # r_b inf: not measured, no hinge ratio, no zeta from the wobble
            hinge = self.fit_hinge or base.model_hinge
            a_b, dc, r_b = *implied_hinge(mp, spin, complex(-alpha_h, lam_h), a_x, a_y_c, dc, hinge), math.inf
        pred = base.prediction
        # Eq. 11's forced hinge response per unit w_y
        expected = theory.forced_hinge_response(pred.g, pred.u_improved, pred.v_improved) if not locked else 0
        noise_y = r_y / math.sqrt(n)
        self.snr = a_y / max(noise_y, 1e-15)
        beta_ratio = ratio_sigma = None
        # amplitude 1-sigmas ~ rms sqrt(2/N) (a sinusoid's amplitude from N points); the same for a mean
        # beside a sinusoid
        root = math.sqrt(2.0 / n)
        if a_y > s.snr_min * noise_y and expected > 0 and self.hinge_measured:
            beta_ratio = (abs(a_b) / a_y) / expected
            sigma_b, sigma_y = r_b * root, r_y * root
            ratio_sigma = math.hypot(sigma_b / (a_y * expected), beta_ratio * sigma_y / a_y)
        return Recent(  # dc, dc_sigma, nutation_angle, beta_ratio, beta_ratio_sigma, a_y, noise_y
            dc,
            (r_x * root, r_y * root, r_b * root),
            theory.nutation_cone_angle(mp, spin, lam_h, a_x, a_y_c, a_b),  # Eq. 19
            beta_ratio,
            ratio_sigma if ratio_sigma is not None else math.inf,
            a_y,
            noise_y,
        )

    def step_in_window(self) -> float | None:
        """The time (s) of a step to a new wobble inside the fit window, once per fit (wobble.window_step):
        a torque switched on before the recent cycles had a mean to compare with; None if none."""
        fit = self.fit
        if fit is None or self._step_checked == self.fit_t:
            return None
        self._step_checked = self.fit_t
        tb, Yb = self.blocks.arrays()
        search = StepSearch(self.settings, _MIN_BLOCKS, self.settle, self.baseline.other_modes)
        return place_step(tb, Yb[:, :2], fit, search)

    def adopt_blocks(self, blocks: BlockAverager, after: float) -> None:
        """Take over another window's blocks from `after` (s) on (a restart at a step found inside it)."""
        tb, _ = blocks.arrays()
        blocks.drop_oldest(int(np.searchsorted(tb, after)))
        self.blocks = blocks

    def wobble_stepped(self, t: float, recent: Recent) -> bool:
        """A new constant torque shifts the wobble beyond what the fitted modes explain (wobble.py)."""
        span = self.recent.span
        return self.steps.stepped(t, recent.dc, recent.dc_sigma, recent.a_y, span, self.slow_mean)

    def slow_mean(self, t: float) -> Means | None:
        """The fitted slow real mode's share of the recent cycles' mean at t (s) (wobble.slow_mean)."""
        base = self.baseline
        return slow_mean(base.slow_rate is not None, base.drifts, self.fit, self.recent.span, t)

    def constant_wobble(self, t: float, recent: Recent) -> tuple[Means, Means] | None:
        """The wobble's constant part at t (s) with 1-sigmas (wobble.constant_wobble); None also while the
        fast modes of a restart are not yet waited out of the recent cycles."""
        if t - self.recent.span < self.start + self.settle:
            return None
        return constant_wobble(recent.dc, recent.dc_sigma, self.slow_mean(t), self.settings.step_model_share)

    def _fit(
        self, tb: np.ndarray, Yb: np.ndarray, alpha0: float, lam0: float
    ) -> tuple[FitResult | None, np.ndarray, np.ndarray]:
        """The damped-mode fit, with its data and channel weights: (fit, Y, weights).

        Where the baseline has a slow real mode it is fitted beside the oscillation over the rates and
        the hinge angle (the slow mode is mostly the boom's: beta carries it best), each channel weighted
        by 1/sigma^2 of its last residuals. Without a slow mode, or when the data cannot support it (a
        slow mode not excited, or one that grows), the oscillation alone over the two gyro axes."""
        gyro = Yb[:, :2]
        if self.fit_rate is not None and self.hinge_measured:
            weights = self._channel_weights(tb, Yb, alpha0, lam0)
            fit = fit_damped_mode(tb, Yb, weights, alpha0, lam0, rate0=self.fit_rate)
            if fit is not None and fit.real_rate is not None and fit.real_rate < 0:
                self.channel_sigma = fit.sigma
                return fit, Yb, weights
        return fit_damped_mode(tb, gyro, np.ones(2), alpha0, lam0), gyro, np.ones(2)

    def _channel_weights(self, tb: np.ndarray, Yb: np.ndarray, alpha0: float, lam0: float) -> np.ndarray:
        """1/sigma_c^2 for w_x, w_y, beta, normalised to the gyros' mean: from the last slow-mode fit's
        residual rms per channel (iteratively reweighted, one step per refit); the first time, from a
        fit weighted by each channel's own spread. A floor keeps a noise-free channel from taking all the
        weight (its residual is then the linear model's error, not noise)."""
        sigma = self.channel_sigma
        if sigma is None or len(sigma) != Yb.shape[1]:
            spread = np.std(Yb, axis=0) + 1e-15
            first = fit_damped_mode(tb, Yb, 1.0 / spread**2, alpha0, lam0, rate0=self.fit_rate)
            sigma = first.sigma if first is not None else spread
        sigma = np.maximum(sigma, self.settings.channel_sigma_floor * (np.std(Yb, axis=0) + 1e-15))
        w = 1.0 / sigma**2
        return w / float(np.mean(w[:2]))

    def advance_fit(self, t: float) -> tuple[FitState, FitResult | None]:
        """Advance the damped-mode fit over the window: (its state, the fit or None). Without a new block
        since the last call the data are the same, and so is the answer."""
        if self.stalled:
            return FitState.STALLED, self.fit
        # refit when the window has grown by 1/refit_divisor of itself (at least a block): new data
        # worth that little information cannot move the answer, and the cost per block stays bounded
        # however long the window (O(window) per refit, a refit per window/refit_divisor blocks)
        due = max(1, len(self.blocks) // self.settings.refit_divisor)
        snr_ok = self.snr is None or self.snr >= self.settings.snr_min
        if self._last is not None:
            (added, was_ok), result = self._last
            if self.blocks.added - added < due and was_ok == snr_ok:
                return result
        result = self._advance_fit(t)
        self._last = ((self.blocks.added, snr_ok), result)
        return result

    def _advance_fit(self, t: float) -> tuple[FitState, FitResult | None]:
        s, base = self.settings, self.baseline
        period = base.period
        if self.fit is None and self.snr is not None and self.snr < s.snr_min:
            return FitState.NOT_ENOUGH_DATA, None  # no nutation above the noise: nothing to fit yet
        tb, Yb = self.blocks.arrays()
        # 1.5 periods, or 3 predicted decay times if the nutation dies sooner (the two gyro axes are in
        # quadrature, so a fraction of a cycle still shows the phase; waiting longer waits out the signal)
        span_needed = s.min_cycles * period
        if base.alpha_seen > 0:
            span_needed = min(span_needed, s.min_decay_times / base.alpha_seen)
        if len(tb) < 8 or tb[-1] - tb[0] < span_needed:
            return FitState.NOT_ENOUGH_DATA, None
        alpha0 = self.fit_alpha if self.fit_alpha is not None else base.alpha_seen
        fit, Y, weights = self._fit(tb, Yb, alpha0, self.fit_lam)
        # a scan needs a nutation above the noise in the recent cycles: one damped into the noise has
        # nothing left to find (every such scan in a 2-hour run found nothing), and a fleet whose craft
        # all damp at once would scan all at once (the loop stalled: bench_monitor.py fleet)
        signal = self.snr is None or self.snr >= s.snr_min
        if (
            (fit is None or abs(fit.lam / self.fit_lam - 1) > s.rescan_lambda_change)
            and signal
            and t >= self.next_rescan
        ):
            # a profile scan costs O(window x frequencies) (bench_monitor.py cost): at most once
            # a period, and each one that finds nothing doubles the wait, to 64 periods
            self.next_rescan = t + self.rescan_wait
            span = max(tb[-1] - tb[0], 1e-3)
            lo, hi = s.rescan_range
            lams = np.arange(lo * base.lam_pred, hi * base.lam_pred, math.pi / (4.0 * span))[
                : s.rescan_max_points
            ]
            lam_scan = profile_scan(tb, Yb[:, :2], alpha0, lams, base.lam_pred)
            fit, Y, weights = self._fit(tb, Yb, alpha0, lam_scan)
            self.rescan_wait = period if fit is not None else min(2.0 * self.rescan_wait, 64.0 * period)
        if fit is None:
            return FitState.NOT_ENOUGH_DATA, None
        eps2 = linearisation_eps2(tb, Yb, fit, self.baseline.spin)
        # the window starts where the linear model (eps^2 of the decay rate: a large start, a big boom's
        # first swing) or the restart's fast modes (waited out for three of their time constants, but
        # from a large start not yet under the noise) do not hold: a bias tau's interval does not see, for
        # as long as those blocks stay; they go, and the fit is made again without them
        first = (
            linear_start(tb, Yb, fit, self.baseline.spin, s.linear_eps2_max)
            if eps2 > s.linear_eps2_max
            else 0
        )
        fast = 0
        if not self._fast_trimmed:  # once a window: what is left of them after that is under the noise
            fast = fast_modes_start(tb, Y, fit, self.baseline.other_modes, eps2)
            first = max(first, fast)
            slowest = max((-1.0 / z.real for z in self.baseline.other_modes if z.real < 0), default=0.0)
            if fast == 0 and tb[-1] - tb[0] >= FAST_MODES_LOOKED * slowest:
                # nothing there in a window this long: the modes' part sits in its first blocks, which
                # later blocks do not change; looked at again each refit, it was a tenth of a run's cost
                self._fast_trimmed = True
        if 0 < first <= len(tb) - _MIN_BLOCKS and tb[-1] - tb[first] >= span_needed:
            # trimmed only once it is done: a window still too short to lose those blocks tries again at
            # the next fit (marked at the first look, the fast modes of a generic start stayed in the
            # window for good, a 0.1 % tau bias on every later fit of the run)
            self._fast_trimmed = self._fast_trimmed or fast > 0
            self.blocks.drop_oldest(first)
            tb, Yb = self.blocks.arrays()
            fit, Y, weights = self._fit(tb, Yb, fit.alpha, fit.lam)
            if fit is None:
                return FitState.NOT_ENOUGH_DATA, None
            eps2 = linearisation_eps2(tb, Yb, fit, self.baseline.spin)
        # once the recent cycles are in the noise, new data cannot change the model verdict: it is held
        judge = self._model_rel is None or self.snr is None or self.snr >= s.snr_min
        fit = with_model_error(
            tb, Y, weights, fit, s.model_check_share, eps2, self._model_rel, judge, self._real_model_rel
        )
        # the parts beyond the linearisation term: what the next fit falls back on
        if fit.model_var is not None and fit.alpha:
            self._model_rel = math.sqrt(max(fit.model_var / fit.alpha**2 - eps2**2, 0.0))
        if fit.real_model_var is not None and fit.real_rate:
            self._real_model_rel = math.sqrt(max(fit.real_model_var / fit.real_rate**2 - eps2**2, 0.0))
        self.keep(fit, t)
        state = fit_verdict(tb, fit, self._converged_span(), self.settings)
        if state == FitState.CONVERGED:
            self.last_converged = (fit, t)
        return state, fit

    def _converged_span(self) -> float:
        """s of data before a fit may be called converged: `converged_min_cycles` periods, or twice the
        decay times the fit may start after when the nutation dies sooner."""
        s, base = self.settings, self.baseline
        span = s.converged_min_cycles * base.period
        if base.alpha_seen > 0:
            span = min(span, 2.0 * s.min_decay_times / base.alpha_seen)
        return span
