"""The wobble's constant part and its steps: the recent cycles' mean less what the window's fitted modes
explain of it.

The recent cycles' mean of w_x, w_y, beta is the wobble plus the share of any slow real mode that
settles within them (near the stability boundary a 71-s mode beside a 20-s nutation moves it as much as
a torque would). A step test on the raw mean restarts the estimators on that mode every span, and Eq.
46's zeta from the raw mean reads the mode's own ratio (about 1, "at the boundary"). Both use the mean
less the fitted mode's share; where the analysis predicts a slow mode the fit does not hold yet, or one
that grows, the mean cannot be split and neither is done."""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from nutmon.service.estimators import FitResult, fit_damped_mode
from nutmon.service.monitor.settings import MonitorSettings

__all__ = ["Means", "StepSearch", "WobbleSteps", "constant_wobble", "place_step", "slow_mean", "window_step"]

Means = tuple[float, float, float]  # w_x, w_y rad/s, beta rad


def slow_mean(
    slow_predicted: bool, drifts: bool, fit: FitResult | None, span: float, t: float
) -> Means | None:
    """The fitted slow real mode's mean over the `span` s before t (s): its share of the recent cycles'
    mean. Zeros where the analysis predicts no slow mode (`slow_predicted` False); None where it predicts
    one the fit does not hold, or a real root that grows (`drifts`: the wobble drifts)."""
    if drifts:
        return None
    if not slow_predicted:
        return 0.0, 0.0, 0.0
    if fit is None or fit.real_rate is None or fit.real_amp is None or not fit.real_rate < 0:
        return None
    r, span = fit.real_rate, max(span, 1e-9)
    mean = math.exp(r * (t - fit.t_ref)) * -math.expm1(-r * span) / (r * span)  # of e^(r (tau - t_ref))
    a = fit.real_amp
    return float(a[0]) * mean, float(a[1]) * mean, float(a[2]) * mean


def constant_wobble(
    dc: Means, dc_sigma: Means, slow: Means | None, model_share: float
) -> tuple[Means, Means] | None:
    """The wobble's constant part: the recent mean `dc` less the slow mode's share `slow`, with 1-sigmas
    (the mean's and `model_share` of the slow mode's share); None without a split (`slow` None) or a mean."""
    if slow is None or not all(map(math.isfinite, dc)):
        return None
    const = (dc[0] - slow[0], dc[1] - slow[1], dc[2] - slow[2])
    sigma = tuple(math.hypot(sd, model_share * m) for sd, m in zip(dc_sigma, slow, strict=True))
    return const, sigma  # type: ignore[return-value]


class WobbleSteps:
    """A new constant torque (thruster, burn) shifts the wobble: the recent cycles' mean against that of
    a span earlier, less the shift the fitted slow mode explains."""

    def __init__(self, settings: MonitorSettings, entries: int) -> None:
        self.settings = settings
        self.history: deque[tuple[float, float, float, float, float]] = deque(maxlen=entries)

    def stepped(
        self,
        t: float,
        dc: Means,
        dc_sigma: Means,
        a_y: float,
        span: float,
        slow_at: Callable[[float], Means | None],
    ) -> bool:
        """True for a shift of the w_x or w_y mean (rad/s) since `span` s before t (s) far beyond both
        means' 1-sigmas and the slow mode's explained shift (`slow_at(t)`: its share at t) and bigger
        than `step_share` of the wobble plus the nutation amplitude `a_y` (rad/s)."""
        s = self.settings
        history = self.history
        history.append((t, dc[0], dc[1], dc_sigma[0], dc_sigma[1]))
        # the newest entry at least a span old is the comparison: older ones are never needed again
        # (times only grow), so the history holds about a span's worth and the search is O(1)
        cutoff = t - span
        while len(history) > 1 and history[1][0] <= cutoff:
            history.popleft()
        if history[0][0] > cutoff:
            return False
        t0, dx0, dy0, sx0, sy0 = history[0]
        now, then = slow_at(t), slow_at(t0)
        if now is None or then is None:
            return False
        pairs = (
            (dc[0], dx0, dc_sigma[0], sx0, now[0] - then[0]),
            (dc[1], dy0, dc_sigma[1], sy0, now[1] - then[1]),
        )
        for d, d0, sd, sd0, m in pairs:
            shift = abs(d - d0 - m)
            scale = math.sqrt(sd * sd + sd0 * sd0) + 1e-15
            size = s.step_share * (abs(d) + a_y) + s.step_model_share * abs(m) + 1e-12
            if shift / scale > s.step_sigmas and shift > size:
                return True
        return False


class StepSearch(NamedTuple):
    """Where a step may be placed in a window: `min_blocks` from either end and, after it, `settle` s
    for the fast modes it excites; `modes`, the analysis's other modes (eigenvalues, 1/s)."""

    settings: MonitorSettings
    min_blocks: int
    settle: float
    modes: tuple[complex, ...] = ()


def window_step(
    t: np.ndarray,
    Y: np.ndarray,
    fit: FitResult,
    search: StepSearch,
    explains: float | None = None,
    noise_var: float = 0.0,
) -> tuple[int, np.ndarray] | None:
    """A step to a new constant inside the fit window (a torque switched on before the recent cycles had
    a mean to compare with): the block k, at least `min_blocks` from either end, from which on a new
    constant and a new oscillation (a torque step starts a nutation of its own) beside the fitted modes
    (the damped oscillation and any slow real mode, at the fit's rates) remove the most residual of the
    gyro means Y ((n, 2), rad/s). (k, the constant's step per channel, rad/s) when that removal is
    `step_sigmas`^2 times the residual variance left, at least `explains` (default `step_explains`) of the
    fit's residual (the misfit is a step's, not a smooth one's: a nonlinear decay, stick-slip), and the
    step is above `step_share` of the wobble plus the nutation amplitude there; None otherwise. The fit's
    rates are taken as they are: a fit over a window with a step in it has them a little off, so the
    caller places a step with a lower `explains` and judges it with rates fitted after it
    (`place_step`). `modes`: the analysis's other modes (eigenvalues, 1/s), in the basis beside the
    fitted ones: a restart's fast modes, waited out but not quite gone, must not look like a step.
    `noise_var`: the blocks' noise variance per channel ((rad/s)^2): the share is of the residual beyond
    it (with noise, most of a small window's residual is noise, which no step explains).

    All k at once in O(n p^2): with r the fit's residual (orthogonal to the basis Q) and S_k = h_k C the
    step columns (h_k = 1 from block k on, C = [1, e cos, e sin]), the removal is b^T G^-1 b per channel,
    b = S_k^T r and G = S_k^T (I - Q Q^T) S_k, both suffix sums."""
    settings, min_blocks, settle, modes = search
    n = len(t)
    if n < 2 * min_blocks + 4:
        return None
    tt = t - fit.t_ref
    env = np.exp(np.clip(-fit.alpha * tt, -50.0, 50.0))
    C = np.column_stack([np.ones(n), env * np.cos(fit.lam * tt), env * np.sin(fit.lam * tt)])
    cols = [C] if fit.real_rate is None else [C, np.exp(np.clip(fit.real_rate * tt, -50.0, 50.0))[:, None]]
    t0 = t - t[0]  # the other modes from the window's start, where they are largest
    for z in modes:
        e = np.exp(np.clip(z.real * t0, -50.0, 50.0))
        cols.append(
            (
                e if z.imag == 0 else np.column_stack([e * np.cos(z.imag * t0), e * np.sin(z.imag * t0)])
            ).reshape(n, -1)
        )
    Q, sv, _ = np.linalg.svd(np.hstack(cols), full_matrices=False)
    Q = Q[:, sv > 1e-9 * sv[0]]  # a mode already dead within the window adds nothing
    R = Y - Q @ (Q.T @ Y)

    def suffix(a: np.ndarray) -> np.ndarray:
        return np.cumsum(a[::-1], axis=0)[::-1]

    b = suffix(C[:, :, None] * R[:, None, :])  # (n, 3, channels)
    SQC = suffix(Q[:, :, None] * C[:, None, :])  # (n, p, 3)
    G = suffix(C[:, :, None] * C[:, None, :]) - np.einsum("kai,kaj->kij", SQC, SQC)
    # after the step, the fast modes it excites die out over `settle` s: only a step with `min_blocks`
    # blocks beyond that can be placed (before, the transient blurs where it is)
    valid = np.zeros(n, dtype=bool)
    valid[min_blocks : n - min_blocks] = True
    valid &= t <= t[-1] - settle - min_blocks * (t[-1] - t[0]) / max(n - 1, 1)
    valid &= np.linalg.det(G) > 1e-12 * np.einsum("kii->k", G) ** 3
    if not valid.any():
        return None
    coef = np.zeros_like(b)
    coef[valid] = np.linalg.solve(G[valid], b[valid])
    gain = np.where(valid, np.einsum("kic,kic->k", b, coef), 0.0)
    k = int(np.argmax(gain))
    if k == int(np.flatnonzero(valid)[-1]):
        return (
            None  # the best place is the last one allowed: the step may be later, seen when it is placeable
        )
    rss = float(np.sum(R**2))
    left = max(rss - float(gain[k]), 1e-300) / (Y.shape[1] * (n - Q.shape[1] - 3))
    excess = max(rss - noise_var * Y.shape[1] * (n - Q.shape[1]), 0.0)  # the residual beyond the noise
    s = settings
    share = s.step_explains if explains is None else explains
    if gain[k] < s.step_sigmas**2 * left or gain[k] < share * excess:
        return None
    step = coef[k, 0]  # the constant's step per channel
    amplitude = float(np.max(np.abs(fit.amp[:2]))) * float(env[k])
    size = s.step_share * (float(np.max(np.abs(fit.dc[:2]))) + amplitude)
    return (k, step) if float(np.max(np.abs(step))) > size else None


def place_step(t: np.ndarray, Y: np.ndarray, fit: FitResult, search: StepSearch) -> float | None:
    """The time (s) of a step to a new wobble inside a fit window of gyro block means Y ((n, 2), rad/s at
    times t): placed with the window's fitted rates (a step in the window pulls them a little) at half
    the `step_explains` bar, then judged (`window_step`) with rates fitted to the blocks from `settle` s
    after it, and their residual as the noise: a real step then explains nearly all the misfit beyond
    the noise, a smooth misfit still little of it.
    None without one. (The hinge angle cannot tell a torque from the rest: a body-fixed torque moves it
    by Eq. 46's ratio, an axial acceleration by Eq. 48's, a burn by any mix of the two.)"""
    placed = window_step(t, Y, fit, search, search.settings.step_explains / 2)
    if placed is None:
        return None
    after = t >= t[placed[0]] + search.settle
    tail = fit_damped_mode(t[after], Y[after], np.ones(Y.shape[1]), fit.alpha, fit.lam, rate0=fit.real_rate)
    if tail is None:
        return None
    noise = float(np.mean(tail.sigma[: Y.shape[1]] ** 2))
    found = window_step(t, Y, tail, search, None, noise)
    return None if found is None else 0.5 * float(t[found[0] - 1] + t[found[0]])
