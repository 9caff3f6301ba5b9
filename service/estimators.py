"""Nutation estimation from body rates and hinge angle: pure, incremental, causal, on message time.

Model (the linear Eqs. 3-9 after the fast appendage mode has died out): every channel c of
y = [w_x, w_y, beta] is a constant (the wobble of Eq. 6) plus the nutation mode,

    y_c(t) = d_c + Re(a_c exp(s (t - t0))),   s = -alpha + i lambda,   alpha = 1/tau,

with one s for all channels. The fit is the maximum-likelihood estimate for white Gaussian noise:
weighted Gauss-Newton on (alpha, lambda, d_c, Re a_c, Im a_c) over the gyro axes (equal noise, equal
weights); the hinge angle is used for the wobble and the stall check, not for tau.
Samples are first averaged in blocks of at most 1/16 of a nutation period: a block average scales
every sample of the mode by the same complex factor, so tau is unbiased and the information lost is
about 1 % (sinc^2(pi/16)). The covariance is sigma^2 (J^T W J)^-1, i.e. the Cramer-Rao bound evaluated
at the estimate, widened when the residuals are correlated (model error, not noise); tau's
interval comes from alpha's (tau = 1/alpha), so a decay too slow to resolve
reads as an interval open to infinity, and growth as alpha < 0, never as a negative tau.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

__all__ = [
    "BlockAverager",
    "FitResult",
    "TauInterval",
    "fit_damped_mode",
    "harmonic_fit",
    "profile_scan",
    "tau_interval",
]

Z95 = 1.959963984540054  # two-sided 95 % quantile of the normal distribution

MAX_BLOCKS = 4096  # default window cap (MonitorSettings.max_blocks): the oldest blocks drop out beyond it
_GN_ITERATIONS = 30


@dataclass(frozen=True)
class FitResult:
    """One fit. alpha (1/s) = 1/tau; lam rad/s; dc (3,) the wobble means; amp (3,) complex amplitudes at
    t_ref; cov (2, 2) covariance of (alpha, lam); sigma (3,) residual rms per channel; n blocks used."""

    alpha: float
    lam: float
    dc: np.ndarray
    amp: np.ndarray
    cov: np.ndarray
    cov_dc: np.ndarray
    sigma: np.ndarray
    t_ref: float
    t_span: float
    n: int
    converged: bool


@dataclass(frozen=True)
class TauInterval:
    """tau's estimate and 95 % interval from a fit's decay rate alpha = 1/tau (1/s): tau, its 1-sigma,
    lo/hi (s; lo None when alpha's interval reaches past +inf, hi inf when it reaches zero or below:
    a decay too slow to resolve), growth = -1/alpha (s) when alpha < 0. Never a negative tau."""

    alpha: float
    sigma_alpha: float
    tau: float | None
    sigma_tau: float | None
    lo: float | None
    hi: float
    growth: float | None


def tau_interval(fit: FitResult) -> TauInterval:
    alpha, sigma_alpha = fit.alpha, math.sqrt(max(fit.cov[0, 0], 0.0))
    lo_a, hi_a = alpha - Z95 * sigma_alpha, alpha + Z95 * sigma_alpha
    tau = sigma_tau = growth = None
    if alpha > 0:
        tau = 1.0 / alpha
        sigma_tau = sigma_alpha / alpha**2
    else:
        growth = -1.0 / alpha if alpha < 0 else None
    return TauInterval(
        alpha,
        sigma_alpha,
        tau,
        sigma_tau,
        1.0 / hi_a if hi_a > 0 else None,
        1.0 / lo_a if lo_a > 0 else math.inf,
        growth,
    )


def _correlation_inflation(R: np.ndarray) -> float:
    """Variance factor (1 + rho)/(1 - rho) for residuals with lag-1 autocorrelation rho (AR(1)).

    White noise gives ~1 (the covariance stays the Cramer-Rao bound); smooth residuals (model error
    rather than noise, e.g. a noise-free simulation or stiction) widen the interval accordingly."""
    num = float(np.sum(R[1:] * R[:-1]))
    den = float(np.sum(R * R))
    rho = min(max(num / den, 0.0), 0.999) if den > 0 else 0.0
    return (1.0 + rho) / (1.0 - rho)


def _basis(t: np.ndarray, alpha: float, lam: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    env = np.exp(-alpha * t)
    return env, env * np.cos(lam * t), env * np.sin(lam * t)


def _jacobian(
    tt: np.ndarray,
    ec: np.ndarray,
    es: np.ndarray,
    ar: np.ndarray,
    ai: np.ndarray,
    B: np.ndarray,
    sw: np.ndarray,
    R: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The weighted Jacobian of the model over (alpha, lam, then d, Re a, Im a per channel), (n m, 2 + 3 m),
    and the weighted residuals (n m,), channel after channel."""
    n, m = R.shape
    # derivatives of the model with respect to alpha and lam, per channel (n, m)
    dalpha = -tt[:, None] * (ec[:, None] * ar - es[:, None] * ai)
    dlam = -tt[:, None] * (es[:, None] * ar + ec[:, None] * ai)
    J = np.zeros((n * m, 2 + 3 * m))
    r = np.empty(n * m)
    for c in range(m):
        rows = slice(c * n, (c + 1) * n)
        J[rows, 0] = dalpha[:, c] * sw[c]
        J[rows, 1] = dlam[:, c] * sw[c]
        J[rows, 2 + 3 * c : 5 + 3 * c] = B * sw[c]
        r[rows] = R[:, c] * sw[c]
    return J, r


def fit_damped_mode(
    t: np.ndarray,
    Y: np.ndarray,
    weights: np.ndarray,
    alpha0: float,
    lam0: float,
    t_ref: float | None = None,
) -> FitResult | None:
    """Weighted ML fit of y_c = d_c + Re(a_c e^{(-alpha + i lam)(t - t_ref)}) to Y (n, m).

    weights (m,): 1/sigma_c^2 up to a common factor. Gauss-Newton from (alpha0, lam0) with the
    linear parameters solved exactly at each step (so only the two nonlinear ones need a start).
    Returns None if the data cannot support a fit."""
    n, m = Y.shape
    if n < 8:
        return None
    t_ref = float(t[-1]) if t_ref is None else t_ref
    tt = t - t_ref  # reference at the newest sample: amplitudes are "now"
    sw = np.sqrt(weights)
    alpha, lam = float(alpha0), float(lam0)
    converged = False
    lin = None
    span = max(float(t[-1] - t[0]), 1e-9)
    alpha_limit = 30.0 / span  # e^30 over the window: beyond it the basis is numerically meaningless
    for _ in range(_GN_ITERATIONS):
        if not (math.isfinite(alpha) and math.isfinite(lam)) or abs(alpha) > alpha_limit:
            return None
        _, ec, es = _basis(tt, alpha, lam)
        B = np.column_stack([np.ones(n), ec, -es])  # d + ar e cos - ai e sin
        try:
            lin, *_ = np.linalg.lstsq(B, Y, rcond=None)  # (3, m): d, ar, ai per channel
        except np.linalg.LinAlgError:
            return None
        d, ar, ai = lin
        R = Y - B @ lin
        J, r = _jacobian(tt, ec, es, ar, ai, B, sw, R)
        JTJ = J.T @ J
        try:
            step = np.linalg.solve(JTJ, J.T @ r)
            scale2 = np.diag(np.linalg.inv(JTJ))[:2] * float(r @ r) / max(len(r) - J.shape[1], 1)
        except np.linalg.LinAlgError:
            step, *_ = np.linalg.lstsq(J, r, rcond=None)
            scale2 = np.full(2, np.inf)
        d_alpha, d_lam = step[0], step[1]
        # keep the frequency step within a fraction of lam (no jumping to another mode)
        limit = 0.2 * max(abs(lam), 1e-6)
        if abs(d_lam) > limit:
            scale = limit / abs(d_lam)
            d_alpha, d_lam = d_alpha * scale, d_lam * scale
        alpha += d_alpha
        lam += d_lam
        # converged when the step is far inside the parameters' own uncertainty (or at machine precision)
        tiny = abs(d_alpha) < 1e-12 * max(abs(alpha), 1e-9) + 1e-15 and abs(d_lam) < 1e-13 * abs(lam)
        if tiny or (d_alpha**2 < 1e-6 * scale2[0] and d_lam**2 < 1e-6 * scale2[1]):
            converged = True
            break
    if lin is None or not (math.isfinite(alpha) and math.isfinite(lam)) or abs(alpha) > alpha_limit:
        return None
    _, ec, es = _basis(tt, alpha, lam)
    B = np.column_stack([np.ones(n), ec, -es])
    try:
        lin, *_ = np.linalg.lstsq(B, Y, rcond=None)
    except np.linalg.LinAlgError:
        return None
    d, ar, ai = lin
    R = Y - B @ lin
    dof = max(n * m - (2 + 3 * m), 1)
    # common noise scale from the weighted residuals; per-channel rms for reporting
    s2 = float(np.sum((R**2) * weights)) / dof
    J, _ = _jacobian(tt, ec, es, ar, ai, B, sw, R)
    try:
        cov_all = s2 * np.linalg.inv(J.T @ J) * _correlation_inflation(R)
    except np.linalg.LinAlgError:
        return None
    cov_dc = np.array([cov_all[2 + 3 * c, 2 + 3 * c] for c in range(m)])
    return FitResult(
        alpha=alpha,
        lam=abs(lam),
        dc=d.copy(),
        amp=ar + 1j * ai,
        cov=cov_all[:2, :2],
        cov_dc=cov_dc,
        sigma=np.sqrt(np.mean(R**2, axis=0)),
        t_ref=t_ref,
        t_span=float(t[-1] - t[0]),
        n=n,
        converged=converged,
    )


class BlockAverager:
    """Averages consecutive samples into blocks of `length` samples (the last partial block waits).

    Keeps at most `max_blocks` blocks (the oldest drop out). Per-sample work is a few float additions."""

    def __init__(self, length: int, channels: int = 3, max_blocks: int = MAX_BLOCKS) -> None:
        self.length = length
        self.channels = channels
        self.t: deque[float] = deque(maxlen=max_blocks)
        self.y: deque[tuple[float, ...]] = deque(maxlen=max_blocks)
        self._sum = [0.0] * (channels + 1)
        self._count = 0

    def add(self, t: float, y: tuple[float, ...]) -> None:
        acc = self._sum
        acc[0] += t
        for c in range(self.channels):
            acc[c + 1] += y[c]
        self._count += 1
        if self._count >= self.length:
            n = self._count
            self.t.append(acc[0] / n)
            self.y.append(tuple(v / n for v in acc[1:]))
            self._sum = [0.0] * (self.channels + 1)
            self._count = 0

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        if not self.t:
            return np.empty(0), np.empty((0, self.channels))
        return np.fromiter(self.t, float, len(self.t)), np.array(self.y, dtype=float)

    def __len__(self) -> int:
        return len(self.t)


def harmonic_fit(
    t: np.ndarray, Y: np.ndarray, lam: float, alpha: float = 0.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least squares of Y onto [1, e^(-alpha t) cos, e^(-alpha t) sin](lam t): (dc, complex amplitude at
    t[-1], residual rms) per column. alpha (1/s): the decay rate, so the amplitude refers to the newest
    sample. The constants are the wobble (Eq. 6), the amplitudes the nutation mode (Eqs. 7-9)."""
    tt = t - t[-1]
    env = np.exp(-alpha * tt)
    B = np.column_stack([np.ones(len(t)), env * np.cos(lam * tt), -env * np.sin(lam * tt)])
    coef, *_ = np.linalg.lstsq(B, Y, rcond=None)
    resid = Y - B @ coef
    return coef[0], coef[1] + 1j * coef[2], np.sqrt(np.mean(resid**2, axis=0))


def profile_scan(tb: np.ndarray, gyro: np.ndarray, alpha0: float, lams: np.ndarray, default: float) -> float:
    """The frequency of `lams` (rad/s) whose damped sinusoid plus constant fits `gyro` best (least RSS),
    `default` if none fits: a start for `fit_damped_mode` when its frequency is lost."""
    tt = tb - tb[-1]
    best, best_lam = math.inf, default
    for lam in lams:
        B = (
            np.column_stack([np.ones(len(tt)), np.cos(lam * tt), np.sin(lam * tt)])
            * np.exp(-alpha0 * tt)[:, None]
        )
        B[:, 0] = 1.0
        coef, *_ = np.linalg.lstsq(B, gyro, rcond=None)
        rss = float(np.sum((gyro - B @ coef) ** 2))
        if rss < best:
            best, best_lam = rss, lam
    return best_lam
