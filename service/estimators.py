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

import dataclasses
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

__all__ = [
    "BlockAverager",
    "FitResult",
    "RealModeFit",
    "RecentCycles",
    "TauInterval",
    "fit_damped_mode",
    "fit_real_mode",
    "harmonic_fit",
    "profile_scan",
    "tau_interval",
    "with_model_error",
]

Z95 = 1.959963984540054  # two-sided 95 % quantile of the normal distribution

MAX_BLOCKS = 4096  # default window cap (MonitorSettings.max_blocks): the oldest blocks drop out beyond it
_GN_ITERATIONS = 30
# the scaled condition number (of B^T B and of the Schur complement) beyond which the fast (blockwise)
# Gauss-Newton algebra gives way to the SVD of the full Jacobian: galileo_high_spin's long fits, the
# reference recording's that take this path, stay below 1.1 (measured, 1,838 projections)
_MAX_SCALED_COND = 1e4
# points from which the blockwise algebra is used: all, since it is compiled (`_projection_kernel`: a
# whole fit takes 0.2-0.45 x the numpy version's time at 32 to 4,096 points, A/B in one process); the
# full Jacobian stays the reference path, for numerically singular systems (and for the tests)
_BLOCKWISE_MIN_POINTS = 0
# the real-mode fit is warm-started from the last block's rate, so a few steps a block suffice; a cold or
# mis-specified start that has not converged in this many goes on from there at the next block
_REAL_ITERATIONS = 12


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
    # alpha's model-error variance (1/s^2) from the sensitivity to the window start; None: not assessed
    model_var: float | None = None
    # the non-oscillating mode fitted beside it (rate0 given): its rate (1/s, < 0 decays), the rate's
    # variance and the amplitudes per channel at t_ref
    real_rate: float | None = None
    real_var: float | None = None
    real_amp: np.ndarray | None = None
    real_model_var: float | None = None  # the real rate's model-error variance, as model_var for alpha

    @property
    def var_alpha(self) -> float:
        """alpha's total variance (1/s^2): the noise part (Cramer-Rao) plus the model-error part."""
        return max(self.cov[0, 0], 0.0) + (self.model_var or 0.0)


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
    alpha, sigma_alpha = fit.alpha, math.sqrt(fit.var_alpha)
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
    return _inflation(float(np.sum(R[1:] * R[:-1])), float(np.sum(R * R)))


@njit(cache=True)
def _inflation(lag: float, squares: float) -> float:
    """`_correlation_inflation` from the residuals' sums: of lag-1 products and of squares (compiled:
    the divergence kernel calls it too)."""
    rho = min(max(lag / squares, 0.0), 0.999) if squares > 0 else 0.0
    return (1.0 + rho) / (1.0 - rho)


def _basis(t: np.ndarray, alpha: float, lam: float) -> tuple[np.ndarray, np.ndarray]:
    """(e cos, e sin)(lam t), e = e^(-alpha t). Not one complex exponential, though it would be faster:
    its last-bit differences flip unstable_appendage's fit states (in static divergence the fit follows
    a frequency near 0, where the model check sits on a knife edge)."""
    env = np.exp(-alpha * t)
    return env * np.cos(lam * t), env * np.sin(lam * t)


def _mode_basis(
    tt: np.ndarray, alpha: float, lam: float, rate: float | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """The damped mode's linear basis B = [1, e cos, -e sin(, e^(rate t))], e = e^(-alpha t), with
    e cos, e sin and e^(rate t) (None without a rate) for the derivatives."""
    ec, es = _basis(tt, alpha, lam)
    cols = [np.ones(len(tt)), ec, -es]
    er = np.exp(rate * tt) if rate is not None else None
    if er is not None:
        cols.append(er)
    return np.column_stack(cols), ec, es, er


def _full_jacobian(
    derivs: list[np.ndarray], B: np.ndarray, sw: np.ndarray, R: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The reference path (numerically singular systems: see `_project`; and the tests'): the
    weighted Jacobian over (the nonlinear parameters, then the linear ones channel by channel),
    (n m, k + p m), and the weighted residuals (n m,). derivs: k arrays (n, m), the model's derivative
    with respect to each nonlinear parameter; B (n, p): the linear basis."""
    n, m = R.shape
    k, p = len(derivs), B.shape[1]
    J = np.zeros((n * m, k + p * m))
    r = np.empty(n * m)
    for c in range(m):
        rows = slice(c * n, (c + 1) * n)
        for j, d in enumerate(derivs):
            J[rows, j] = d[:, c] * sw[c]
        J[rows, k + p * c : k + p * (c + 1)] = B * sw[c]
        r[rows] = R[:, c] * sw[c]
    return J, r


def _full_model(tt: np.ndarray, Y: np.ndarray, alpha: float, lam: float, rate: float | None):
    """Basis, linear solution, residuals and nonlinear derivatives at (alpha, lam[, rate]): the basis is
    [1, e cos, -e sin(, e^(rate t))], e = e^(-alpha t)."""
    B, ec, es, er = _mode_basis(tt, alpha, lam, rate)
    lin, *_ = np.linalg.lstsq(B, Y, rcond=None)
    ar, ai = lin[1], lin[2]
    derivs = [
        -tt[:, None] * (ec[:, None] * ar - es[:, None] * ai),  # d/d alpha
        -tt[:, None] * (es[:, None] * ar + ec[:, None] * ai),  # d/d lam
    ]
    if rate is not None:
        derivs.append((tt * er)[:, None] * lin[3][None, :])  # d/d rate
    return B, lin, Y - B @ lin, derivs


class _Projection(NamedTuple):
    """The damped-mode model at fixed nonlinear parameters, the linear ones solved exactly: what a
    Gauss-Newton step and the covariance need, in O(n) compiled work and k x k / p x p algebra only
    (`_projection_kernel`'s outputs, by name; a tuple, so a step builds no dataclass).

    The Jacobian over (nonlinear, then linear per channel) parameters is never formed: J^T J is
    [[A, U], [U^T, blockdiag(w_c G)]] with G = B^T B, A = sum_c w_c D_c^T D_c, U_c = w_c D_c^T B, and the
    residuals are orthogonal to B, so the nonlinear step is that of the Schur complement
    S = A - sum_c w_c (D_c^T B) G^-1 (B^T D_c) (variable projection), and inv(J^T J) is had blockwise."""

    status: int  # _OK (the only one `_project` returns)
    lin: np.ndarray  # (p, m) linear parameters: dc, Re a, Im a[, real-mode amplitude] per channel
    R: np.ndarray  # (n, m) residuals
    S: np.ndarray  # (k, k) Schur complement
    g: np.ndarray  # (k,) J^T r on the nonlinear parameters
    G: np.ndarray  # (p, p) B^T B
    A: np.ndarray  # (k, k) sum_c w_c D_c^T D_c
    Ginv: np.ndarray  # (p, p)
    DB: np.ndarray  # (m, k, p) D_c^T B
    rss: float  # sum_c w_c sum_t R^2
    well: bool  # S is well conditioned (see `well_conditioned`)
    Sinv: np.ndarray  # (k, k) S^-1 when well conditioned
    ss: np.ndarray  # (m,) sum_t R_c^2
    lag: float  # sum_c w_c sum_t R_c(t) R_c(t - 1): the weighted residuals' lag-1 products
    step: np.ndarray  # (k,) the Gauss-Newton step S^-1 g (when well conditioned)
    sinv_diag: np.ndarray  # (k,) diag S^-1
    dc_terms: np.ndarray  # (m,) each channel's dc variance's second term (see `fit_damped_mode`)

    def well_conditioned(self) -> bool:
        """Whether the projected nonlinear directions are far from collinear: the Schur complement S,
        scaled by A's diagonal (how much of each nonlinear direction survives the projection off the
        linear basis), has a condition number below _MAX_SCALED_COND. Then the blockwise algebra is as
        good as an SVD; beyond it (a mode that is not there) the fit takes the reference path. The basis
        itself was checked by `_project`."""
        return self.well


def _project(
    tt: np.ndarray, Y: np.ndarray, w: np.ndarray, alpha: float, lam: float, rate: float | None
) -> _Projection | None:
    """The projection at (alpha, lam[, rate]): basis [1, e cos, -e sin(, e^(rate t))], e = e^(-alpha t);
    w (m,) the channel weights. None when the basis is nearly collinear (B^T B scaled to a unit
    diagonal worse than _MAX_SCALED_COND conditioned: a frequency near 0 over the window, a slow real
    mode beside the constant): that takes the reference path. Raises LinAlgError for a non-finite model.
    The work is `_projection_kernel`'s (compiled); inputs already contiguous float arrays are not copied."""
    out = _projection_kernel(
        np.ascontiguousarray(tt, dtype=float),
        np.ascontiguousarray(Y, dtype=float),
        np.ascontiguousarray(w, dtype=float),
        float(alpha),
        float(lam),
        float(rate) if rate is not None else 0.0,
        rate is not None,
        _MAX_SCALED_COND,
    )
    if out[0] == _COLLINEAR:
        return None
    if out[0] == _NON_FINITE:
        raise np.linalg.LinAlgError("non-finite model")
    return _Projection._make(out)


_OK, _COLLINEAR, _NON_FINITE = 0, 1, 2


@njit(cache=True)
def _scaled_condition_ok(X: np.ndarray, scale_from: np.ndarray, max_cond: float) -> tuple[bool, np.ndarray]:
    """(whether X, symmetric, scaled by d = 1/sqrt(diag scale_from) on both sides is positive definite
    with a condition number below max_cond; d)."""
    q = X.shape[0]
    d = np.empty(q)
    for i in range(q):
        if not scale_from[i, i] > 0.0:
            return False, d
        d[i] = 1.0 / math.sqrt(scale_from[i, i])
    Xs = np.empty((q, q))
    for i in range(q):
        for j in range(q):
            Xs[i, j] = X[i, j] * d[i] * d[j]
    lo, hi = _eigen_range(Xs)
    return bool(lo > 0.0 and hi < max_cond * lo), d


@njit(cache=True)
def _eigen_range(X: np.ndarray) -> tuple[float, float]:
    """(smallest, largest) eigenvalue of a small symmetric matrix, by cyclic Jacobi rotations (accurate
    to rounding of its norm; a few sweeps at 2 x 2 to 4 x 4). X is overwritten."""
    q = X.shape[0]
    for _ in range(50):
        off = 0.0
        norm = 0.0
        for i in range(q):
            norm += X[i, i] * X[i, i]
            for j in range(i + 1, q):
                off += X[i, j] * X[i, j]
        if not off > 1e-32 * (norm + 2.0 * off):  # also ends on a nan
            break
        for i in range(q - 1):
            for j in range(i + 1, q):
                if X[i, j] == 0.0:
                    continue
                theta = (X[j, j] - X[i, i]) / (2.0 * X[i, j])
                t = math.copysign(1.0, theta) / (abs(theta) + math.sqrt(theta * theta + 1.0))
                c = 1.0 / math.sqrt(t * t + 1.0)
                sn = t * c
                for r in range(q):  # columns i, j
                    xi, xj = X[r, i], X[r, j]
                    X[r, i], X[r, j] = c * xi - sn * xj, sn * xi + c * xj
                for r in range(q):  # rows i, j
                    xi, xj = X[i, r], X[j, r]
                    X[i, r], X[j, r] = c * xi - sn * xj, sn * xi + c * xj
    lo, hi = X[0, 0], X[0, 0]
    for i in range(1, q):
        lo, hi = min(lo, X[i, i]), max(hi, X[i, i])
    return lo, hi


@njit(cache=True)
def _spd_inverse(X: np.ndarray) -> np.ndarray:
    """The inverse of a small symmetric positive definite (and well conditioned) matrix, by Cholesky:
    X = L L^T, X^-1 = L^-T L^-1."""
    q = X.shape[0]
    L = np.zeros((q, q))
    for j in range(q):
        v = X[j, j]
        for r in range(j):
            v -= L[j, r] * L[j, r]
        L[j, j] = math.sqrt(v)
        for i in range(j + 1, q):
            v = X[i, j]
            for r in range(j):
                v -= L[i, r] * L[j, r]
            L[i, j] = v / L[j, j]
    Li = np.zeros((q, q))  # L^-1, lower triangular
    for j in range(q):
        Li[j, j] = 1.0 / L[j, j]
        for i in range(j + 1, q):
            v = 0.0
            for r in range(j, i):
                v -= L[i, r] * Li[r, j]
            Li[i, j] = v / L[i, i]
    inv = np.zeros((q, q))
    for i in range(q):
        for j in range(i, q):
            v = 0.0
            for r in range(j, q):
                v += Li[r, i] * Li[r, j]
            inv[i, j] = v
            inv[j, i] = v
    return inv


@njit(cache=True)
def _projection_kernel(tt, Y, w, alpha, lam, rate, has_rate, max_cond):
    """`_project`'s algebra, compiled: every derivative of the model is a combination of the same k
    columns, E = (tt e cos, tt e sin(, tt e^(rate t))), with the amplitudes as coefficients (D_c = E C_c),
    so the window's work is the basis V = [B, E], the products V^T V, V^T Y and V^T R (BLAS) and the
    residuals R with their squares and lag-1 products, and everything else is algebra on (p + k)-square
    matrices, in plain loops (numba compiles those in a second; np.outer and matrix products of every
    layout took half a minute). Returns (status, lin (p, m), R (n, m), S (k, k), g (k,), G (p, p),
    A (k, k), G^-1, DB (m, k, p), rss, S well conditioned, S^-1, sum R_c^2 (m,), sum_c w_c sum R R_lag1,
    the step S^-1 g, diag S^-1, and the dc variances' second terms (m,))."""
    n, m = Y.shape
    p = 4 if has_rate else 3
    k = 3 if has_rate else 2
    q = p + k
    V = np.empty((n, q))  # [1, e cos, -e sin(, e^(rate t)), tt e cos, tt e sin(, tt e^(rate t))]
    for i in range(n):
        t = tt[i]
        e = math.exp(-alpha * t)
        c = e * math.cos(lam * t)
        s = e * math.sin(lam * t)
        V[i, 0] = 1.0
        V[i, 1] = c
        V[i, 2] = -s
        V[i, p] = t * c
        V[i, p + 1] = t * s
        if has_rate:
            er = math.exp(rate * t)
            V[i, 3] = er
            V[i, p + 2] = t * er
    Vt = V.T  # the products over the window are BLAS's (loops were 5 times slower at 4,096 points)
    VV = Vt @ V
    VY = Vt @ Y
    G = VV[:p, :p].copy()
    empty_k = np.zeros((k, k))
    lin = np.zeros((p, m))
    R = np.zeros((n, m))
    DB = np.zeros((m, k, p))
    ss = np.zeros(m)
    ok, dg = _scaled_condition_ok(G, G, max_cond)
    if not ok:
        zk = np.zeros(k)
        return _COLLINEAR, lin, R, empty_k, zk, G, empty_k, G, DB, 0.0, False, empty_k, ss, 0.0, zk, zk, ss
    # well conditioned, so the normal equations lose at most ~1e-12 relative: no QR of B
    Gs = np.empty((p, p))
    for a in range(p):
        for b in range(p):
            Gs[a, b] = G[a, b] * dg[a] * dg[b]
    Ginv = _spd_inverse(Gs)
    for a in range(p):
        for b in range(p):
            Ginv[a, b] *= dg[a] * dg[b]
    for a in range(p):
        for ch in range(m):
            v = 0.0
            for b in range(p):
                v += Ginv[a, b] * VY[b, ch]
            lin[a, ch] = v
    rss = 0.0
    lag = 0.0
    for i in range(n):
        for ch in range(m):
            r = Y[i, ch]
            for a in range(p):
                r -= V[i, a] * lin[a, ch]
            R[i, ch] = r
            ss[ch] += r * r
            if i > 0:
                lag += w[ch] * r * R[i - 1, ch]
    VR = Vt @ R  # B^T R (zero in exact arithmetic, not quite when nearly collinear), E^T R
    for ch in range(m):
        rss += w[ch] * ss[ch]
    # per channel: C_c (k, k), the derivatives' coefficients on E; columns d/d alpha, d/d lam(, d/d rate):
    # -tt (e cos ar - e sin ai) = -ar (tt e cos) + ai (tt e sin); -tt (e sin ar + e cos ai) likewise.
    # Then D_c^T B = C_c^T E^T B, D_c^T D_c = C_c^T E^T E C_c, D_c^T R_c = C_c^T E^T R_c.
    A = np.zeros((k, k))
    S = np.zeros((k, k))
    g = np.zeros(k)
    C = np.zeros((k, k))
    EEC = np.zeros((k, k))
    GBR = np.zeros(p)
    for ch in range(m):
        ar, ai = lin[1, ch], lin[2, ch]
        C[0, 0], C[1, 0], C[0, 1], C[1, 1] = -ar, ai, -ai, -ar
        if has_rate:
            C[2, 2] = lin[3, ch]
        for j in range(k):
            for b in range(p):
                v = 0.0
                for i in range(k):
                    v += C[i, j] * VV[p + i, b]
                DB[ch, j, b] = v
            for jj in range(k):
                v = 0.0
                for i in range(k):
                    v += VV[p + j, p + i] * C[i, jj]
                EEC[j, jj] = v
        for j in range(k):
            for jj in range(k):
                v = 0.0
                for i in range(k):
                    v += C[i, j] * EEC[i, jj]
                A[j, jj] += w[ch] * v
                # D_c^T B G^-1 B^T D_c
                v = 0.0
                for a in range(p):
                    for b in range(p):
                        v += DB[ch, j, a] * Ginv[a, b] * DB[ch, jj, b]
                S[j, jj] -= w[ch] * v
        for a in range(p):
            v = 0.0
            for b in range(p):
                v += Ginv[a, b] * VR[b, ch]
            GBR[a] = v
        for j in range(k):
            v = 0.0
            for i in range(k):
                v += C[i, j] * VR[p + i, ch]
            for a in range(p):
                v -= DB[ch, j, a] * GBR[a]
            g[j] += w[ch] * v  # D_c^T R_c, less its part along B
    total = rss
    for j in range(k):
        total += g[j]
        for jj in range(k):
            S[j, jj] += A[j, jj]
            total += S[j, jj]
    for a in range(p):
        for ch in range(m):
            total += lin[a, ch]
    if not math.isfinite(total):
        return _NON_FINITE, lin, R, S, g, G, A, Ginv, DB, rss, False, empty_k, ss, lag, g, g, ss
    # the projected nonlinear directions far from collinear: S scaled by A's diagonal (how much of each
    # direction survives the projection off the linear basis)
    well, _ = _scaled_condition_ok(S, A, max_cond)
    Sinv = _spd_inverse(S) if well else empty_k
    # what a Gauss-Newton step and the covariance take from it: the step S^-1 g, diag S^-1, and per
    # channel GD S^-1 GD^T with GD = row 0 of G^-1 (D_c^T B)^T (the dc variance's second term)
    step = np.zeros(k)
    sdiag = np.zeros(k)
    dcq = np.zeros(m)
    if well:
        for j in range(k):
            sdiag[j] = Sinv[j, j]
            for jj in range(k):
                step[j] += Sinv[j, jj] * g[jj]
        gd = np.zeros(k)
        for ch in range(m):
            for j in range(k):
                v = 0.0
                for b in range(p):
                    v += DB[ch, j, b] * Ginv[0, b]
                gd[j] = v
            v = 0.0
            for j in range(k):
                for jj in range(k):
                    v += gd[j] * Sinv[j, jj] * gd[jj]
            dcq[ch] = v
    return _OK, lin, R, S, g, G, A, Ginv, DB, rss, well, Sinv, ss, lag, step, sdiag, dcq


def fit_damped_mode(
    t: np.ndarray,
    Y: np.ndarray,
    weights: np.ndarray,
    alpha0: float,
    lam0: float,
    t_ref: float | None = None,
    rate0: float | None = None,
) -> FitResult | None:
    """Weighted ML fit of y_c = d_c + Re(a_c e^{(-alpha + i lam)(t - t_ref)}) to Y (n, m), and with
    rate0 given, also + r_c e^{rate (t - t_ref)}: a non-oscillating mode (a slow real root near the
    stability boundary) with the same rate in every channel.

    weights (m,): 1/sigma_c^2 up to a common factor. Gauss-Newton from (alpha0, lam0[, rate0]) with the
    linear parameters solved exactly at each step (so only the nonlinear ones need a start).
    Returns None if the data cannot support a fit."""
    n, m = Y.shape
    k = 2 if rate0 is None else 3
    if n < 8 + (k - 2) * 4:
        return None
    t_ref = float(t[-1]) if t_ref is None else t_ref
    tt = t - t_ref  # reference at the newest sample: amplitudes are "now"
    sw = np.sqrt(weights)
    # the nonlinear parameters as Python floats: the loop's scalar logic costs a tenth of numpy's
    theta = [float(alpha0), float(lam0)] + ([float(rate0)] if rate0 is not None else [])
    converged = False
    span = max(float(t[-1] - t[0]), 1e-9)
    limit_rate = 30.0 / span  # e^30 over the window: beyond it the basis is numerically meaningless

    def rates(theta: list[float]) -> tuple[float, float, float | None]:
        return theta[0], theta[1], (theta[2] if k == 3 else None)

    def sane(theta: list[float]) -> bool:
        return (
            all(map(math.isfinite, theta))
            and abs(theta[0]) <= limit_rate
            and (k == 2 or abs(theta[2]) <= limit_rate)
        )

    weights = np.asarray(weights, dtype=float)
    p_lin = 3 if k == 2 else 4
    dof = max(n * m - (k + p_lin * m), 1)
    blockwise = n >= _BLOCKWISE_MIN_POINTS
    iterated = False
    # a step far inside the uncertainty ends the fit at the point it was taken from, with that point's
    # model and covariance: no evaluation more (a third of a warm-started refit's cost), for a change of
    # at most 1e-3 sigma
    at_last_point = False
    last_size = 0.0  # the last step's size in sigmas (0: none yet, or a limited one)
    # the compiled projection's inputs, contiguous once for every step
    tt_c, Y_c, w_c = (np.ascontiguousarray(x, dtype=float) for x in (tt, Y, weights))

    def project(theta: list[float]) -> _Projection | None:
        """The projection at theta when the blockwise algebra holds there, else None."""
        if not blockwise:
            return None
        proj = _project(tt_c, Y_c, w_c, *rates(theta))
        return proj if proj is not None and proj.well else None

    for _ in range(_GN_ITERATIONS):
        if not sane(theta):
            return None
        try:
            iterated = True
            proj = project(theta)
            fast = proj is not None
            if fast:
                assert proj is not None
                step_v = proj.step
                scale2_v = proj.sinv_diag * proj.rss / dof
            else:
                B, lin_full, R_full, derivs = _full_model(tt, Y, *rates(theta))
                J, r = _full_jacobian(derivs, B, sw, R_full)
                JTJ = J.T @ J
                step_v = np.linalg.solve(JTJ, J.T @ r)[:k]
                JTJ_inv = np.linalg.inv(JTJ)
                scale2_v = np.diag(JTJ_inv)[:k] * float(r @ r) / max(len(r) - J.shape[1], 1)
        except np.linalg.LinAlgError:
            return None
        step, scale2 = step_v.tolist(), scale2_v.tolist()
        # keep the frequency step within a fraction of lam (no jumping to another mode), and the real
        # rate's within one e-fold over the window
        limit = 0.2 * max(abs(theta[1]), 1e-6)
        shrink = min(1.0, limit / abs(step[1]) if step[1] else 1.0)
        if k == 3 and step[2]:
            shrink = min(shrink, (1.0 / span) / abs(step[2]))
        step = [x * shrink for x in step]
        # converged when the step is far inside the parameters' own uncertainty (or at machine precision)
        tiny = abs(step[0]) < 1e-12 * max(abs(theta[0] + step[0]), 1e-9) + 1e-15 and abs(
            step[1]
        ) < 1e-13 * abs(theta[1] + step[1])
        if tiny or all(x * x < 1e-6 * v for x, v in zip(step, scale2, strict=True)):
            converged = at_last_point = True
            break
        # the step in sigmas; with the last one's, the contraction r of the iteration. Its remaining
        # steps sum to at most this one's r / (1 - r): below the same 1e-3 sigma, the step is taken and
        # the fit ends with the model and covariance of the point it was taken from (0.02 sigma away,
        # typically: one evaluation fewer, a third of a long refit)
        size = math.sqrt(max(x * x / max(v, 1e-300) for x, v in zip(step, scale2, strict=True)))
        rate_seen = size / last_size if shrink == 1.0 and last_size > 0 else 1.0
        theta = [x + d for x, d in zip(theta, step, strict=True)]
        if rate_seen < 0.5 and size * rate_seen / (1.0 - rate_seen) < 1e-3:
            converged = at_last_point = True
            break
        last_size = size if shrink == 1.0 else 0.0
    if not iterated or not sane(theta):
        return None
    try:
        if not at_last_point:
            proj = project(theta)
            fast = proj is not None
            if not fast:
                B, lin_full, R_full, derivs = _full_model(tt, Y, *rates(theta))
                J, _ = _full_jacobian(derivs, B, sw, R_full)
                JTJ_inv = np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        return None
    if fast:
        assert proj is not None
        lin, rss, Sinv, Ginv = proj.lin, proj.rss, proj.Sinv, proj.Ginv
        # common noise scale from the weighted residuals; per-channel rms for reporting; the residuals'
        # correlation in the weighted (noise-normalised) channels: a channel on another scale (the
        # hinge angle beside the rates) must not dominate it
        scale = rss / dof * _inflation(proj.lag, rss)
        sigma = np.sqrt(proj.ss / n)
        cov_nl = scale * Sinv
        # each channel's dc variance: the (0, 0) element of its block of inv(J^T J),
        # G^-1 / w_c + G^-1 (D_c^T B)^T S^-1 (D_c^T B) G^-1 (the second term from the kernel)
        cov_dc = scale * (Ginv[0, 0] / weights + proj.dc_terms)
    else:
        R, lin = R_full, lin_full
        s2 = float(np.sum((R**2) * weights)) / dof
        cov_all = s2 * JTJ_inv * _correlation_inflation(R * sw)
        cov_nl = cov_all[:k, :k]
        p_cols = B.shape[1]
        cov_dc = np.array([cov_all[k + p_cols * c, k + p_cols * c] for c in range(m)])
        sigma = np.sqrt(np.mean(R**2, axis=0))
    alpha, lam, rate = rates(theta)
    return FitResult(
        alpha=alpha,
        lam=abs(lam),
        dc=lin[0].copy(),
        amp=lin[1] + 1j * lin[2],
        cov=cov_nl[:2, :2],
        cov_dc=cov_dc,
        sigma=sigma,
        t_ref=t_ref,
        t_span=float(t[-1] - t[0]),
        n=n,
        converged=converged,
        real_rate=rate,
        real_var=float(cov_nl[2, 2]) if k == 3 else None,
        real_amp=lin[3].copy() if k == 3 else None,
    )


# a sub-window fit whose decay rate is less certain than this (relative 1-sigma) is outside the Gaussian
# regime its covariance assumes (the signal there is near the noise): it cannot judge the model
_SUBWINDOW_MAX_REL_SIGMA = 0.3
_MODEL_SIGNIFICANCE = 3.0  # sigmas of the sub-window difference's noise before it counts as model error


def _excess(difference: float, noise_var: float, sigmas: float = _MODEL_SIGNIFICANCE) -> float:
    """The variance a sub-window difference has beyond its noise, counted only beyond `sigmas` of it."""
    noise_var = max(noise_var, 0.0)
    d2 = difference**2
    return max(d2 - noise_var, 0.0) if d2 > sigmas**2 * noise_var else 0.0


def with_model_error(
    t: np.ndarray,
    Y: np.ndarray,
    weights: np.ndarray,
    fit: FitResult,
    share: float,
    linearisation: float,
    fallback_rel: float | None = None,
    judge: bool = True,
    fallback_real_rel: float | None = None,
) -> FitResult:
    """The fit with alpha's model-error variance from its sensitivity to the window's ends.

    The fit is repeated without the oldest `share` of the span (the window start: a decay that changes
    with amplitude, a second mode, friction show there). For white noise and the right model the two
    estimates differ only by noise, with variance var_sub - var_full (the full window's estimate is the
    efficient one, so the difference is independent of it: the Hausman form); what the difference has
    beyond that is model error: model_var = d_alpha^2 - (var_sub - var_full) when d_alpha is beyond 3
    sigmas of that noise, else 0 (a slow real mode's rate, a small signal outside the Gaussian regime
    sooner: the whole difference). Once the nutation has decayed into the noise the newest part carries
    no signal: then the sub-window without the newest `share` is used instead, and when neither can
    judge, the last judgement `fallback_rel` (model 1-sigma over alpha; `fallback_real_rel` the same for
    the slow mode's rate). judge False (the newest data are in the noise: they cannot change the
    verdict) keeps the last judgement. Added to it: the linear model's own accuracy, `linearisation` =
    eps^2 relative (eps the largest small quantity Eqs. 3-9 neglect the square of, e.g. w_t/Omega or
    beta), a bias every sub-window shares. Without any judgement model_var is None: not assessed."""
    span = t[-1] - t[0]
    for keep in (t >= t[0] + share * span, t <= t[-1] - share * span) if judge else ():
        sub = fit_damped_mode(t[keep], Y[keep], weights, fit.alpha, fit.lam, fit.t_ref, fit.real_rate)
        if sub is None or not sub.alpha:
            continue
        if math.sqrt(max(sub.cov[0, 0], 0.0)) > _SUBWINDOW_MAX_REL_SIGMA * abs(sub.alpha):
            continue
        # only a difference beyond noise at 3 sigma is model error: the check is repeated on overlapping
        # data every estimate, and a 2-sigma fluctuation of the sub-window would otherwise persist as a
        # spurious model error for the rest of the run
        excess = _excess(sub.alpha - fit.alpha, sub.cov[0, 0] - fit.cov[0, 0])
        real_model_var = None
        if fit.real_rate is not None and sub.real_rate is not None and fit.real_var is not None:
            d_rate = sub.real_rate - fit.real_rate
            # the slow mode is a small signal beside the nutation, its rate estimate outside the Gaussian
            # regime well before tau's: the whole sub-window difference counts, nothing subtracted
            real_model_var = d_rate**2 + (linearisation * fit.real_rate) ** 2
        return dataclasses.replace(
            fit, model_var=excess + (linearisation * fit.alpha) ** 2, real_model_var=real_model_var
        )
    if fallback_rel is None:
        return fit
    real_model_var = None
    if fit.real_rate is not None and fallback_real_rel is not None:
        real_model_var = (fallback_real_rel**2 + linearisation**2) * fit.real_rate**2
    return dataclasses.replace(
        fit, model_var=(fallback_rel**2 + linearisation**2) * fit.alpha**2, real_model_var=real_model_var
    )


@dataclass(frozen=True)
class RealModeFit:
    """y_c(t) = d_c + a_c exp(rate (t - t_ref)) fitted to every channel with one real rate (1/s; > 0
    grows, < 0 decays). var_rate: its variance (1/s^2); a (m,) amplitudes at t_ref (the newest time);
    d (m,) the constants; sigma (m,) residual rms per channel."""

    rate: float
    var_rate: float
    a: np.ndarray
    d: np.ndarray
    sigma: np.ndarray
    t_ref: float


def fit_real_mode(
    t: np.ndarray,
    Y: np.ndarray,
    rate0: float | None = None,
    oscillation: tuple[float, float] | None = None,
) -> RealModeFit | None:
    """Least squares of a constant plus one real exponential, common to the channels of Y (n, m), by
    variable projection (the linear d, a solved at each step; Gauss-Newton on the rate from rate0, or
    from one e-fold over the window either way when None: a rate of 0 makes the exponential a constant).
    oscillation: (alpha 1/s, lambda rad/s) of a damped oscillation also present (the nutation), fitted
    as a nuisance with free amplitude and phase per channel. Channels should be scaled to comparable
    noise. None if the data cannot support a fit."""
    n = Y.shape[0]
    if n < 5 + (2 if oscillation else 0):
        return None
    span = max(float(t[-1] - t[0]), 1e-9)
    if rate0 is None or abs(rate0) < 0.1 / span:
        starts = (1.0 / span, -1.0 / span)
        fits = [f for f in (_real_mode(t, Y, r, oscillation) for r in starts) if f is not None]
        return min(fits, key=lambda f: float(np.sum(f.sigma**2)), default=None)
    return _real_mode(t, Y, rate0, oscillation)


def _real_basis(tt: np.ndarray, rate: float, oscillation: tuple[float, float] | None) -> np.ndarray:
    """[1, e^(rate t)(, the oscillation's e cos, e sin)] (n, 2 or 4)."""
    fixed = _fixed_columns(tt, oscillation)
    return np.column_stack([fixed[0], np.exp(rate * tt), *fixed[1:]])


def _fixed_columns(tt: np.ndarray, oscillation: tuple[float, float] | None) -> list[np.ndarray]:
    """The columns of `_real_basis` that do not depend on the rate: 1(, e cos, e sin)."""
    return [np.ones(len(tt)), *(_basis(tt, *oscillation) if oscillation is not None else ())]


@njit(cache=True)
def _real_rate_steps(
    tt: np.ndarray, Y: np.ndarray, fixed: np.ndarray, rate: float, span: float, iterations: int
) -> tuple[float, bool]:
    """`_real_mode`'s Gauss-Newton steps on the rate (1/s) from `rate`: (rate, False if the data
    cannot support it). fixed (n, f): the columns that do not depend on the rate, orthonormalised here
    (`_orthonormalise`) so that each step is projections on the few block means."""
    n, m = Y.shape
    f = fixed.shape[1]
    ok, Q, _ = _orthonormalise(fixed)
    if not ok:
        return rate, False

    def off_fixed(v: np.ndarray) -> np.ndarray:
        out = v.copy()
        for j in range(f):
            d = 0.0
            for r in range(n):
                d += Q[r, j] * v[r]
            for r in range(n):
                out[r] -= d * Q[r, j]
        return out

    Y_off = np.empty((n, m))
    for ch in range(m):
        Y_off[:, ch] = off_fixed(Y[:, ch].copy())
    e = np.empty(n)
    te = np.empty(n)
    a = np.empty(m)
    for _ in range(iterations):
        for r in range(n):
            e[r] = math.exp(rate * tt[r])
            te[r] = tt[r] * e[r]
        e_off = off_fixed(e)
        ee = 0.0
        for r in range(n):
            ee += e_off[r] * e_off[r]
        if not ee > 1e-300:
            return rate, False
        for ch in range(m):  # the amplitudes
            v = 0.0
            for r in range(n):
                v += e_off[r] * Y_off[r, ch]
            a[ch] = v / ee
        h = off_fixed(te)  # d(exponential)/d(rate) off the whole basis (Kaufman)
        eh = 0.0
        for r in range(n):
            eh += e_off[r] * h[r]
        hh = 0.0
        for r in range(n):
            h[r] -= e_off[r] * (eh / ee)
            hh += h[r] * h[r]
        aa = 0.0
        for ch in range(m):
            aa += a[ch] * a[ch]
        den = hh * aa  # sum of g*g for g = outer(h, a)
        if den <= 0.0:
            return rate, False
        hra = 0.0  # h^T R a, R = Y_off - e_off a^T
        rr = 0.0
        for r in range(n):
            for ch in range(m):
                res = Y_off[r, ch] - e_off[r] * a[ch]
                hra += h[r] * res * a[ch]
                rr += res * res
        step = max(min(hra / den, 1.0 / span), -1.0 / span)  # <= one e-fold per step
        rate += step
        # converged when the step is far inside the rate's own uncertainty
        s2 = rr / max(n * m - 1, 1)
        if step * step < 1e-6 * s2 / den or abs(step) < 1e-12 / span:
            break
    return rate, True


def _real_mode(
    t: np.ndarray, Y: np.ndarray, rate0: float, oscillation: tuple[float, float] | None
) -> RealModeFit | None:
    t_ref = float(t[-1])
    tt = t - t_ref
    span = max(float(t[-1] - t[0]), 1e-9)
    rate = float(rate0)
    # The Gauss-Newton steps project off the columns that do not depend on the rate (the constant and
    # the oscillation) once, then off the exponential's own remainder (Gram-Schmidt): the same
    # projection as a factorisation of the whole basis per step; the result is one factorisation of the
    # whole basis. Compiled: in numpy this fit was a fifth of a spacecraft's start-up cost (profiled),
    # though over 16 block means
    osc_alpha, osc_lam = oscillation if oscillation is not None else (0.0, 0.0)
    ok, rate, var, a, d, sigma = _real_mode_kernel(
        tt,
        np.ascontiguousarray(Y, dtype=float),
        oscillation is not None,
        float(osc_alpha),
        float(osc_lam),
        rate,
        span,
        _REAL_ITERATIONS,
    )
    return RealModeFit(rate, var, a, d, sigma, t_ref) if ok else None


@njit(cache=True)
def _real_mode_kernel(
    tt: np.ndarray,
    Y: np.ndarray,
    has_osc: bool,
    osc_alpha: float,
    osc_lam: float,
    rate: float,
    span: float,
    iterations: int,
) -> tuple[bool, float, float, np.ndarray, np.ndarray, np.ndarray]:
    """`_real_mode`'s work: (ok, rate 1/s, its variance, amplitudes a (m,), constants d (m,), residual
    rms (m,)); the basis [1, e^(rate t)(, e cos, e sin)], e = e^(-osc_alpha t), lambda osc_lam."""
    n, m = Y.shape
    f = 3 if has_osc else 1
    fixed = np.empty((n, f))  # the columns that do not depend on the rate: 1(, e cos, e sin)
    for r in range(n):
        fixed[r, 0] = 1.0
        if has_osc:
            env = math.exp(-osc_alpha * tt[r])
            fixed[r, 1] = env * math.cos(osc_lam * tt[r])
            fixed[r, 2] = env * math.sin(osc_lam * tt[r])
    empty = np.zeros(m)
    rate, ok = _real_rate_steps(tt, Y, fixed, rate, span, iterations)
    if not ok or not math.isfinite(rate) or abs(rate) > 30.0 / span:
        return False, rate, math.inf, empty, empty, empty
    B = np.empty((n, f + 1))
    for r in range(n):
        B[r, 0] = 1.0
        B[r, 1] = math.exp(rate * tt[r])
        for j in range(1, f):
            B[r, j + 1] = fixed[r, j]
    ok, lin, R, den = _real_mode_result(tt, Y, B)
    if not ok:
        return False, rate, math.inf, empty, empty, empty
    squares, lag = 0.0, 0.0
    sigma = np.zeros(m)
    for r in range(n):
        for ch in range(m):
            squares += R[r, ch] * R[r, ch]
            sigma[ch] += R[r, ch] * R[r, ch]
            if r > 0:
                lag += R[r, ch] * R[r - 1, ch]
    for ch in range(m):
        sigma[ch] = math.sqrt(sigma[ch] / n)
    s2 = squares / max(n * m - (1 + (f + 1) * m), 1)
    # the residuals' lag-1 correlation widens the variance
    var = s2 / den * _inflation(lag, squares) if den > 0 else math.inf
    return True, rate, var, lin[1].copy(), lin[0].copy(), sigma


@njit(cache=True)
def _orthonormalise(B: np.ndarray) -> tuple[bool, np.ndarray, np.ndarray]:
    """B = Q T with Q's columns orthonormal, T upper triangular: modified Gram-Schmidt, repeated once
    (twice is orthogonal to rounding). (False, ...) if a column is in the span of those before it."""
    n, p = B.shape
    Q = B.copy()
    T = np.eye(p)
    for _ in range(2):
        step = np.zeros((p, p))
        for j in range(p):
            for i in range(j):
                d = 0.0
                for r in range(n):
                    d += Q[r, i] * Q[r, j]
                step[i, j] = d
                for r in range(n):
                    Q[r, j] -= d * Q[r, i]
            norm = 0.0
            for r in range(n):
                norm += Q[r, j] * Q[r, j]
            norm = math.sqrt(norm)
            if not norm > 0.0:
                return False, Q, T
            step[j, j] = norm
            for r in range(n):
                Q[r, j] /= norm
        T = step @ T
    return True, Q, T


@njit(cache=True)
def _real_mode_result(
    tt: np.ndarray, Y: np.ndarray, B: np.ndarray
) -> tuple[bool, np.ndarray, np.ndarray, float]:
    """The least squares of Y (n, m) on the basis B = [1, e^(rate t)(, e cos, e sin)] (n, p):
    (ok, coefficients (p, m), residuals (n, m), sum g^2 for the rate's variance, g the derivative by
    the rate off the basis)."""
    n, m = Y.shape
    p = B.shape[1]
    ok, Q, T = _orthonormalise(B)
    lin = np.zeros((p, m))
    R = Y.copy()
    if not ok:
        return False, lin, R, 0.0
    QtY = Q.T @ Y
    for ch in range(m):  # T lin = Q^T Y, back substitution
        for i in range(p - 1, -1, -1):
            v = QtY[i, ch]
            for j in range(i + 1, p):
                v -= T[i, j] * lin[j, ch]
            lin[i, ch] = v / T[i, i]
    R -= B @ lin
    g = np.empty((n, m))
    for r in range(n):
        for ch in range(m):
            g[r, ch] = tt[r] * B[r, 1] * lin[1, ch]
    g -= Q @ (Q.T @ g)
    return True, lin, R, float(np.sum(g * g))


class BlockAverager:
    """Averages consecutive samples into blocks of `length` samples (the last partial block waits).

    Keeps at most `max_blocks` blocks (the oldest drop out; 0 keeps none: the averaging only) in fixed
    numpy ring buffers: the memory is (channels + 1) x max_blocks floats from the start, whatever the run
    length (4096 blocks of 3 channels: 131 KB, where a deque of tuples took 0.9 MB). Per-sample work is
    a few float additions."""

    def __init__(self, length: int, channels: int = 3, max_blocks: int = MAX_BLOCKS) -> None:
        self.length = length
        self.channels = channels
        self._t = np.empty(max_blocks)
        self._y = np.empty((max_blocks, channels))
        self._first = 0  # ring index of the oldest block
        self._n = 0  # blocks held
        self._sum = [0.0] * (channels + 1)
        self._count = 0
        self.added = 0  # blocks made so far (the ring keeps the newest max_blocks)
        self.newest = math.nan  # s: the newest block's time

    def add(self, t: float, y: tuple[float, ...]) -> tuple[float, list[float] | tuple[float, ...]] | None:
        """One sample (t s, y per channel); the block it completed, (t s, means per channel), or None."""
        if self.length == 1:  # every sample a block (a slow sample rate): no sums to keep
            self._store(t, y)
            return t, y
        acc = self._sum
        acc[0] += t
        if self.channels == 3:  # the monitor's (a loop costs a third of a sample's averaging)
            acc[1] += y[0]
            acc[2] += y[1]
            acc[3] += y[2]
        else:
            for c in range(self.channels):
                acc[c + 1] += y[c]
        self._count += 1
        if self._count < self.length:
            return None
        n = self._count
        block = acc[0] / n, [v / n for v in acc[1:]]
        self._store(*block)
        self._sum = [0.0] * (self.channels + 1)
        self._count = 0
        return block

    def _store(self, t: float, y: tuple[float, ...] | list[float]) -> None:
        cap = len(self._t)
        if not cap:  # max_blocks 0: the averaging only (the caller keeps the blocks)
            self.newest = t
            self.added += 1
            return
        i = (self._first + self._n) % cap
        if self._n < cap:
            self._n += 1
        else:
            self._first = (self._first + 1) % cap
        self._t[i] = t
        self._y[i] = y
        self.newest = t
        self.added += 1

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(t (n,), y (n, channels)) of the blocks held, oldest first (copies)."""
        end = self._first + self._n
        if end <= len(self._t):
            return self._t[self._first : end].copy(), self._y[self._first : end].copy()
        idx = np.arange(self._first, end) % len(self._t)
        return self._t[idx], self._y[idx]

    def oldest_t(self) -> float:
        return float(self._t[self._first])

    def drop_oldest(self) -> None:
        if self._n:
            self._first = (self._first + 1) % len(self._t)
            self._n -= 1

    def __len__(self) -> int:
        return self._n


def harmonic_fit(
    t: np.ndarray, Y: np.ndarray, lam: float, alpha: float = 0.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least squares of Y onto [1, e^(-alpha t) cos, e^(-alpha t) sin](lam t): (dc, complex amplitude at
    t[-1], residual rms) per column. alpha (1/s): the decay rate, so the amplitude refers to the newest
    sample. The constants are the wobble (Eq. 6), the amplitudes the nutation mode (Eqs. 7-9).

    Run once per estimate over a few dozen blocks, so its cost is numpy's per-call overhead: one complex
    exponential for the basis, the 3 x 3 normal equations solved by their adjugate in Python floats (the
    recent cycles span most of two periods, so the columns are far from collinear)."""
    n = len(t)
    z = np.exp(complex(-alpha, lam) * (t - t[-1]))  # e^(-alpha tt) (cos + i sin)(lam tt)
    B = np.empty((n, 3))
    B[:, 0] = 1.0
    B[:, 1] = z.real
    B[:, 2] = -z.imag
    inverse = _inverse3(B.T @ B)
    if inverse is not None:
        coef = inverse @ (B.T @ Y)
    else:  # degenerate (no oscillation over the span): the minimum-norm answer
        coef, *_ = np.linalg.lstsq(B, Y, rcond=None)
    resid = Y - B @ coef
    return coef[0], coef[1] + 1j * coef[2], np.sqrt(np.einsum("ij,ij->j", resid, resid) / n)


# a 3 x 3 normal matrix whose determinant, relative to its diagonal's product, is below this is treated
# as singular (a condition number of order 1e12 or worse): its adjugate would be rounding
_MIN_RELATIVE_DET = 1e-12


def _inverse3(G: np.ndarray) -> np.ndarray | None:
    """The inverse of a symmetric positive (semi)definite 3 x 3 matrix by its adjugate, None when it is
    numerically singular. In Python floats: a tenth of np.linalg.solve's overhead at this size."""
    (a, b, c), (_, e, f), (_, _, i) = G.tolist()
    ca, cb, cc = e * i - f * f, c * f - b * i, b * f - c * e  # cofactors of the first row
    det = a * ca + b * cb + c * cc
    if not (math.isfinite(det) and det > _MIN_RELATIVE_DET * abs(a * e * i)):
        return None
    return (
        np.array([[ca, cb, cc], [cb, a * i - c * c, b * c - a * f], [cc, b * c - a * f, a * e - b * b]]) / det
    )


def profile_scan(tb: np.ndarray, gyro: np.ndarray, alpha0: float, lams: np.ndarray, default: float) -> float:
    """The frequency of `lams` (rad/s) whose damped sinusoid plus constant fits `gyro` best (least RSS),
    `default` if none fits: a start for `fit_damped_mode` when its frequency is lost.

    Every candidate's least squares comes from its 3 x 3 normal equations, whose sums are
    sum e^(i lam t) (e, e y_c) and sum e^(2 i lam t) e^2 (e = e^(-alpha0 t)): complex matrix products over
    blocks of 64 frequencies, not a solve per frequency (a scan of 2,000 over 4,096 points took 0.5 s
    that way; it stalled the loop)."""
    if len(lams) == 0:
        return default
    tt = tb - tb[-1]
    e = np.exp(-alpha0 * tt)
    V = np.column_stack([e, gyro * e[:, None]])  # (n, 1 + m)
    e2 = e * e
    sum_e2, yy = float(np.sum(e2)), np.sum(gyro * gyro, axis=0)
    s1 = np.empty((len(lams), V.shape[1]), dtype=complex)  # sum e^(i lam t) V
    s2 = np.empty(len(lams), dtype=complex)  # sum e^(2 i lam t) e^2
    step = np.diff(lams)
    uniform = len(lams) > 1 and bool(np.allclose(step, step[0], rtol=1e-9, atol=0.0))
    # on a uniform grid a block's e^(i lam t) are e^(i lam_0 t) times one fixed block of e^(i k dlam t):
    # a product, where an exponential per entry costs 20 times more
    shifts = np.exp(1j * np.outer(np.arange(_SCAN_BLOCK) * step[0], tt)) if uniform else None
    for start in range(0, len(lams), _SCAN_BLOCK):
        block = lams[start : start + _SCAN_BLOCK]
        if shifts is not None:
            Z = shifts[: len(block)] * np.exp(1j * block[0] * tt)[None, :]
        else:
            Z = np.exp(1j * np.outer(block, tt))
        s1[start : start + len(Z)] = Z @ V
        s2[start : start + len(Z)] = (Z * Z) @ e2
    c, sn = s1[:, 0].real, s1[:, 0].imag  # sum e cos, sum e sin
    G = np.empty((len(lams), 3, 3))
    G[:, 0, 0] = len(tt)
    G[:, 0, 1] = G[:, 1, 0] = c
    G[:, 0, 2] = G[:, 2, 0] = sn
    G[:, 1, 1] = (sum_e2 + s2.real) / 2.0  # sum e^2 cos^2
    G[:, 2, 2] = (sum_e2 - s2.real) / 2.0  # sum e^2 sin^2
    G[:, 1, 2] = G[:, 2, 1] = s2.imag / 2.0  # sum e^2 cos sin
    rhs = np.empty((len(lams), 3, gyro.shape[1]))
    rhs[:, 0, :] = np.sum(gyro, axis=0)[None, :]
    rhs[:, 1, :] = s1[:, 1:].real
    rhs[:, 2, :] = s1[:, 1:].imag
    # a candidate whose basis is (nearly) singular (no oscillation over the span: a frequency near 0) has
    # normal equations that cannot be trusted: its RSS comes from its own least squares instead
    d = np.sqrt(np.abs(np.einsum("ljj->lj", G))) + 1e-300
    eig = np.linalg.eigvalsh(G / d[:, :, None] / d[:, None, :])
    singular = ~(eig[:, 0] > _SCAN_MAX_COND_INV * eig[:, -1])
    G[singular] = np.eye(3)  # solved below, one at a time
    coef = np.linalg.solve(G, rhs)
    rss = np.sum(yy[None, :] - np.sum(coef * rhs, axis=1), axis=1)
    for i in np.flatnonzero(singular):
        rss[i] = _scan_rss(tt, gyro, alpha0, float(lams[i]))
    rss[~np.isfinite(rss)] = np.inf
    best = int(np.argmin(rss))
    return float(lams[best]) if math.isfinite(rss[best]) else default


_SCAN_BLOCK = 64  # frequencies per block of the profile scan (a 64 x n complex matrix)


_SCAN_MAX_COND_INV = 1e-8  # a candidate's scaled normal matrix worse conditioned than 1e8: singular


def _scan_rss(tt: np.ndarray, gyro: np.ndarray, alpha0: float, lam: float) -> float:
    """One profile-scan candidate's residual sum of squares, by SVD (minimum norm if singular)."""
    B = (
        np.column_stack([np.ones(len(tt)), np.cos(lam * tt), np.sin(lam * tt)])
        * np.exp(-alpha0 * tt)[:, None]
    )
    B[:, 0] = 1.0
    coef, *_ = np.linalg.lstsq(B, gyro, rcond=None)
    return float(np.sum((gyro - B @ coef) ** 2))


def _profile_scan_each(
    tt: np.ndarray, gyro: np.ndarray, alpha0: float, lams: np.ndarray, default: float
) -> float:
    """`profile_scan` one frequency at a time, by SVD: the reference the batched scan is tested against."""
    best, best_lam = math.inf, default
    for lam in lams:
        rss = _scan_rss(tt, gyro, alpha0, float(lam))
        if rss < best:
            best, best_lam = rss, lam
    return best_lam


# RecentCycles' state: integers and floats in two small arrays (one compiled call a sample or an estimate;
# a Python object per field would be a numpy scalar read each)
_R_FIRST, _R_N, _R_COUNT, _R_VALID, _R_UPDATES = range(5)  # ring start, blocks held, samples averaged, ...
_R_ACC = 0  # floats 0-3: the block being averaged (sums of t and the 3 channels)
_R_G = 4  # 4-9: n, sum c, sum q, sum c^2, sum q^2, sum c q (c - i q = e^(s (t - t_o)))
_R_B = 10  # 10-21: per channel sum y, y c, y q, y^2 (y offset by y_o)
_R_TO, _R_LAM, _R_ALPHA, _R_YO = 22, 23, 24, 25  # 22 t_o, 23 lam, 24 alpha, 25-27 y_o
_R_FLOATS = 28


@njit(cache=True)
def _ring_update(fs: np.ndarray, t: float, y: np.ndarray, sign: float) -> None:
    """Add (sign 1) or remove (-1) one block (t s, y (3,)) from the harmonic sums."""
    dt = t - fs[_R_TO]
    e = math.exp(-fs[_R_ALPHA] * dt)
    c = e * math.cos(fs[_R_LAM] * dt)
    q = -e * math.sin(fs[_R_LAM] * dt)
    fs[_R_G] += sign
    fs[_R_G + 1] += sign * c
    fs[_R_G + 2] += sign * q
    fs[_R_G + 3] += sign * c * c
    fs[_R_G + 4] += sign * q * q
    fs[_R_G + 5] += sign * c * q
    for ch in range(3):
        d = y[ch] - fs[_R_YO + ch]
        b = _R_B + 4 * ch
        fs[b] += sign * d
        fs[b + 1] += sign * d * c
        fs[b + 2] += sign * d * q
        fs[b + 3] += sign * d * d


@njit(cache=True)
def _ring_push(
    ring_t: np.ndarray,
    ring_y: np.ndarray,
    ints: np.ndarray,
    fs: np.ndarray,
    t: float,
    y0: float,
    y1: float,
    y2: float,
    length: int,
    span: float,
) -> float:
    """One sample into `RecentCycles`: averaged into blocks of `length` samples; a completed block goes
    into the ring (the oldest out when it is full: the sums lose track) and the sums, and blocks older
    than `span` s before it leave both (two stay). Returns the blocks' time span (s) when the sample
    completed a block, else -1."""
    fs[_R_ACC] += t
    fs[_R_ACC + 1] += y0
    fs[_R_ACC + 2] += y1
    fs[_R_ACC + 3] += y2
    ints[_R_COUNT] += 1
    if ints[_R_COUNT] < length:
        return -1.0
    cnt = ints[_R_COUNT]
    cap = len(ring_t)
    first, n = ints[_R_FIRST], ints[_R_N]
    i = (first + n) % cap
    if n < cap:
        n += 1
    else:
        first = (first + 1) % cap
        ints[_R_VALID] = 0  # the ring overwrote a block the sums still hold
    bt = fs[_R_ACC] / cnt
    ring_t[i] = bt
    for ch in range(3):
        ring_y[i, ch] = fs[_R_ACC + 1 + ch] / cnt
        fs[_R_ACC + 1 + ch] = 0.0
    fs[_R_ACC] = 0.0
    ints[_R_COUNT] = 0
    if ints[_R_VALID]:
        _ring_update(fs, bt, ring_y[i], 1.0)
        ints[_R_UPDATES] += 1
    cutoff = bt - span
    while n > 2 and ring_t[first] < cutoff:
        if ints[_R_VALID]:
            _ring_update(fs, ring_t[first], ring_y[first], -1.0)
        first = (first + 1) % cap
        n -= 1
    ints[_R_FIRST], ints[_R_N] = first, n
    return ring_t[(first + n - 1) % cap] - ring_t[first]


@njit(cache=True)
def _ring_rebuild(ring_t: np.ndarray, ring_y: np.ndarray, ints: np.ndarray, fs: np.ndarray) -> None:
    """The sums over the blocks held, from the newest block, at fs's (lam, alpha)."""
    cap = len(ring_t)
    first, n = ints[_R_FIRST], ints[_R_N]
    newest = (first + n - 1) % cap
    fs[_R_TO] = ring_t[newest]
    for ch in range(3):
        fs[_R_YO + ch] = ring_y[newest, ch]
    fs[_R_G : _R_B + 12] = 0.0
    for j in range(n):
        i = (first + j) % cap
        _ring_update(fs, ring_t[i], ring_y[i], 1.0)
    ints[_R_VALID] = 1
    ints[_R_UPDATES] = 0


@njit(cache=True)
def _ring_solve(ring_t: np.ndarray, ints: np.ndarray, fs: np.ndarray, out: np.ndarray) -> bool:
    """`harmonic_fit` from the sums into out (12,): dc (3), amplitude at the newest block (re, im) x 3,
    residual rms (3); False when the normal equations are numerically singular."""
    n, sc, sq, scc, sqq, scq = fs[_R_G : _R_G + 6]
    # the adjugate of [[n, sc, sq], [sc, scc, scq], [sq, scq, sqq]]
    ca, cb, cc = scc * sqq - scq * scq, sq * scq - sc * sqq, sc * scq - sq * scc
    det = n * ca + sc * cb + sq * cc
    if not (math.isfinite(det) and det > _MIN_RELATIVE_DET * abs(n * scc * sqq)):
        return False
    cd, ce, cf = n * sqq - sq * sq, sc * sq - n * scq, n * scc - sc * sc
    newest = (ints[_R_FIRST] + ints[_R_N] - 1) % len(ring_t)
    dt = ring_t[newest] - fs[_R_TO]  # the amplitude from t_o to the newest block
    e = math.exp(-fs[_R_ALPHA] * dt)
    shift_re, shift_im = e * math.cos(fs[_R_LAM] * dt), e * math.sin(fs[_R_LAM] * dt)
    for ch in range(3):
        b = _R_B + 4 * ch
        b0, b1, b2, yy = fs[b], fs[b + 1], fs[b + 2], fs[b + 3]
        x0 = (ca * b0 + cb * b1 + cc * b2) / det
        x1 = (cb * b0 + cd * b1 + ce * b2) / det
        x2 = (cc * b0 + ce * b1 + cf * b2) / det
        out[ch] = x0 + fs[_R_YO + ch]
        out[3 + 2 * ch] = x1 * shift_re - x2 * shift_im
        out[4 + 2 * ch] = x1 * shift_im + x2 * shift_re
        out[9 + ch] = math.sqrt(max(yy - (x0 * b0 + x1 * b1 + x2 * b2), 0.0) / n)
    return True


class RecentCycles:
    """The recent cycles' blocks and `harmonic_fit` over them at a fixed (lam, alpha), kept up to date
    in O(1) per block: samples are averaged into blocks of `length`, the blocks of the last `span` s kept
    in a fixed ring of `max_blocks`, and the fit's normal-equation sums updated as blocks come and go, so
    an estimate costs a 3 x 3 solve, not a fit over the blocks. All of it compiled, on two small state
    arrays: one call a sample (a tenth of the Python version's cost at one sample a block).

    The sums are over e^(s (t - t_o)), s = -alpha + i lam, from an origin t_o, and over y - y_o, offsets
    that take out the wobble, so the residual sums (y^2 minus the fitted part) lose no more than the
    nutation's own digits. They are rebuilt from the blocks at a new (lam, alpha) and once per turnover of
    the blocks, which bounds both the rounding the removals accumulate and how far the newest block's
    exponential gets from the origin; a ring overwrite (more blocks in the span than it holds) forces a
    rebuild. Fixed memory: (max_blocks x 4 + 45) numbers."""

    def __init__(self, span: float, length: int, max_blocks: int) -> None:
        self.span = span  # s
        self.length = length  # samples a block
        self.added = 0  # blocks made so far
        self._t = np.zeros(max_blocks)
        self._y = np.zeros((max_blocks, 3))
        self._ints = np.zeros(5, dtype=np.int64)
        self._fs = np.zeros(_R_FLOATS)
        self._out = np.zeros(12)
        self._key: tuple[float, float] | None = None  # the (lam, alpha) of the sums
        self._n, self._span = 0, 0.0  # blocks held, s from the oldest to the newest

    def add(self, t: float, y0: float, y1: float, y2: float) -> bool:
        """One sample (t s, 3 channels); True when it completed a block."""
        span = _ring_push(self._t, self._y, self._ints, self._fs, t, y0, y1, y2, self.length, self.span)
        if span < 0:
            return False
        self.added += 1
        self._n, self._span = int(self._ints[_R_N]), span  # read once a block, not at every estimate
        return True

    def __len__(self) -> int:
        return self._n

    def time_span(self) -> float:
        """s from the oldest block to the newest (0 with fewer than two)."""
        return self._span

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(t (n,), y (n, 3)) of the blocks, oldest first (copies)."""
        first, n = int(self._ints[_R_FIRST]), int(self._ints[_R_N])
        idx = (first + np.arange(n)) % len(self._t)
        return self._t[idx], self._y[idx]

    def harmonic(self, lam: float, alpha: float) -> tuple[list[float], list[complex], list[float]]:
        """`harmonic_fit` of the blocks at (lam rad/s, alpha 1/s): (dc, amplitude at the newest block,
        residual rms) per channel."""
        ints, fs = self._ints, self._fs
        if self._key != (lam, alpha) or not ints[_R_VALID] or ints[_R_UPDATES] >= ints[_R_N]:
            self._key = (lam, alpha)
            fs[_R_LAM], fs[_R_ALPHA] = lam, alpha
            _ring_rebuild(self._t, self._y, ints, fs)
        if _ring_solve(self._t, ints, fs, self._out):
            o = self._out.tolist()
            return o[0:3], [complex(o[3], o[4]), complex(o[5], o[6]), complex(o[7], o[8])], o[9:12]
        dc, amp, resid = harmonic_fit(*self.arrays(), lam, alpha)  # singular: the minimum-norm answer
        return dc.tolist(), amp.tolist(), resid.tolist()
