"""The damped-mode fit: every channel a constant plus one damped mode,

    y_c(t) = d_c + Re(a_c exp(s (t - t_ref))),   s = -alpha + i lambda,   alpha = 1/tau,

one s for all channels (the nutation of Eqs. 7-9 after the fast appendage mode has died out; the
constants are the wobble of Eq. 6), and where asked a slow non-oscillating mode beside it,
+ r_c exp(rate (t - t_ref)), one rate for all channels (near the stability boundary).

The maximum-likelihood estimate for white Gaussian noise: weighted Gauss-Newton by variable projection
(the linear parameters solved exactly at each step, only alpha, lambda and the rate iterated), each step
one compiled pass over the window (`kernels.projection_kernel`). The covariance is sigma^2 (J^T W J)^-1,
the Cramer-Rao bound at the estimate, widened when the residuals are correlated (model error, not
noise). `with_model_error` adds the model-error variance from the fit's sensitivity to the window's
start. The full Jacobian (`full_model`, `full_jacobian`) is the reference path, for numerically
singular systems and the tests.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from nutmon.service.estimators.kernels import COLLINEAR, NON_FINITE, inflation, projection_kernel

__all__ = [
    "FitResult",
    "Projection",
    "correlation_inflation",
    "damped_basis",
    "fit_damped_mode",
    "full_jacobian",
    "full_model",
    "project",
    "with_channel",
    "with_model_error",
]


_GN_ITERATIONS = 30
_CONJUGATE = np.array([[1.0, -1.0], [-1.0, 1.0]])  # (Re, Im) covariance of conj(a) from that of a


# the scaled condition number (of B^T B and of the Schur complement) beyond which the fast (blockwise)
# Gauss-Newton algebra gives way to the SVD of the full Jacobian: galileo_high_spin's long fits, the
# reference recording's that take this path, stay close to 1
_MAX_SCALED_COND = 1e4


# points from which the blockwise algebra is used: all, since it is compiled (`projection_kernel` is
# faster than the numpy version at every window length); the full Jacobian stays the reference path,
# for numerically singular systems (and for the tests)
_BLOCKWISE_MIN_POINTS = 0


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
    # (m, 2, 2) each channel's covariance of (Re a_c, Im a_c) at the fitted alpha and lam (conditional on
    # them: an error in alpha or lam moves every channel's amplitude by nearly the same complex factor, so
    # the amplitudes' ratios, what the hinge's identification uses, hardly see it); None: not made
    cov_amp: np.ndarray | None = None
    linearisation: float | None = None  # eps^2, the linear model's relative accuracy (`with_model_error`)

    @property
    def var_alpha(self) -> float:
        """alpha's total variance (1/s^2): the noise part (Cramer-Rao) plus the model-error part."""
        return max(self.cov[0, 0], 0.0) + (self.model_var or 0.0)


def with_channel(fit: FitResult, t: np.ndarray, y: np.ndarray) -> FitResult:
    """The fit with one more channel's amplitude of its mode: y (n,) at t (n,) s on the fit's basis at
    its alpha, lam (and real rate) held, by least squares, with the amplitude's (Re, Im) covariance
    conditional on them (sigma^2 from the residuals, widened for their correlation). What a gyro-only fit
    says of the hinge angle: the mode's shape there, at the cost of one linear solve."""
    B, *_ = _mode_basis(t - fit.t_ref, fit.alpha, fit.lam, fit.real_rate)
    # the normal equations (a 3 x 3 or 4 x 4 system: the basis is that of a converged fit, far from
    # collinear): a tenth of an SVD least squares over a 4096-block window
    G = B.T @ B
    Ginv = np.linalg.pinv(G, hermitian=True)
    lin = Ginv @ (B.T @ y)
    r = y - B @ lin
    s2 = float(r @ r) / max(len(y) - B.shape[1], 1) * correlation_inflation(r)
    cov = s2 * Ginv[1:3, 1:3]
    cov_amp = fit.cov_amp if fit.cov_amp is not None else np.full((len(fit.amp), 2, 2), np.nan)
    return dataclasses.replace(
        fit, amp=np.append(fit.amp, complex(lin[1], lin[2])), cov_amp=np.concatenate([cov_amp, cov[None]])
    )


def correlation_inflation(R: np.ndarray) -> float:
    """Variance factor (1 + rho)/(1 - rho) for residuals with lag-1 autocorrelation rho (AR(1)).

    White noise gives ~1 (the covariance stays the Cramer-Rao bound); smooth residuals (model error
    rather than noise, e.g. a noise-free simulation or stiction) widen the interval accordingly."""
    return inflation(float(np.sum(R[1:] * R[:-1])), float(np.sum(R * R)))


def damped_basis(t: np.ndarray, alpha: float, lam: float) -> tuple[np.ndarray, np.ndarray]:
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
    ec, es = damped_basis(tt, alpha, lam)
    cols = [np.ones(len(tt)), ec, -es]
    er = np.exp(rate * tt) if rate is not None else None
    if er is not None:
        cols.append(er)
    return np.column_stack(cols), ec, es, er


def full_jacobian(
    derivs: list[np.ndarray], B: np.ndarray, sw: np.ndarray, R: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The reference path (numerically singular systems: see `project`; and the tests'): the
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


def full_model(tt: np.ndarray, Y: np.ndarray, alpha: float, lam: float, rate: float | None):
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


class Projection(NamedTuple):
    """The damped-mode model at fixed nonlinear parameters, the linear ones solved exactly: what a
    Gauss-Newton step and the covariance need, in O(n) compiled work and k x k / p x p algebra only
    (`projection_kernel`'s outputs, by name; a tuple, so a step builds no dataclass).

    The Jacobian over (nonlinear, then linear per channel) parameters is never formed: J^T J is
    [[A, U], [U^T, blockdiag(w_c G)]] with G = B^T B, A = sum_c w_c D_c^T D_c, U_c = w_c D_c^T B, and the
    residuals are orthogonal to B, so the nonlinear step is that of the Schur complement
    S = A - sum_c w_c (D_c^T B) G^-1 (B^T D_c) (variable projection), and inv(J^T J) is had blockwise."""

    status: int  # OK (the only one `project` returns)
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
        itself was checked by `project`."""
        return self.well


def project(
    tt: np.ndarray, Y: np.ndarray, w: np.ndarray, alpha: float, lam: float, rate: float | None
) -> Projection | None:
    """The projection at (alpha, lam[, rate]): basis [1, e cos, -e sin(, e^(rate t))], e = e^(-alpha t);
    w (m,) the channel weights. None when the basis is nearly collinear (B^T B scaled to a unit
    diagonal worse than _MAX_SCALED_COND conditioned: a frequency near 0 over the window, a slow real
    mode beside the constant): that takes the reference path. Raises LinAlgError for a non-finite model.
    The work is `projection_kernel`'s (compiled); inputs already contiguous float arrays are not copied."""
    out = projection_kernel(
        np.ascontiguousarray(tt, dtype=float),
        np.ascontiguousarray(Y, dtype=float),
        np.ascontiguousarray(w, dtype=float),
        float(alpha),
        float(lam),
        float(rate) if rate is not None else 0.0,
        rate is not None,
        _MAX_SCALED_COND,
    )
    if out[0] == COLLINEAR:
        return None
    if out[0] == NON_FINITE:
        raise np.linalg.LinAlgError("non-finite model")
    return Projection._make(out)


class _Evaluation(NamedTuple):
    """The model at one point of the nonlinear parameters: the blockwise projection (`proj`), or the
    full Jacobian's reference path (its basis B, linear solution, residuals and inv(J^T J))."""

    proj: Projection | None
    B: np.ndarray | None = None
    lin: np.ndarray | None = None
    R: np.ndarray | None = None
    JTJ_inv: np.ndarray | None = None


class _DampedProblem:
    """One damped-mode fit's data and the evaluations Gauss-Newton needs (see `fit_damped_mode`)."""

    def __init__(self, t: np.ndarray, Y: np.ndarray, weights: np.ndarray, t_ref: float, k: int) -> None:
        n, m = Y.shape
        self.t, self.Y, self.k, self.t_ref = t, Y, k, t_ref
        self.tt = t - t_ref  # reference at the newest sample: amplitudes are "now"
        self.sw = np.sqrt(weights)
        self.weights = np.asarray(weights, dtype=float)
        self.span = max(float(t[-1] - t[0]), 1e-9)
        self.limit_rate = 30.0 / self.span  # e^30 over the window: beyond it the basis is meaningless
        p_lin = 3 if k == 2 else 4
        self.dof = max(n * m - (k + p_lin * m), 1)
        self.blockwise = n >= _BLOCKWISE_MIN_POINTS
        # the compiled projection's inputs, contiguous once for every step
        self.tt_c, self.Y_c, self.w_c = (np.ascontiguousarray(x, dtype=float) for x in (self.tt, Y, weights))

    def rates(self, theta: list[float]) -> tuple[float, float, float | None]:
        return theta[0], theta[1], (theta[2] if self.k == 3 else None)

    def sane(self, theta: list[float]) -> bool:
        return (
            all(map(math.isfinite, theta))
            and abs(theta[0]) <= self.limit_rate
            and (self.k == 2 or abs(theta[2]) <= self.limit_rate)
        )

    def _projected(self, theta: list[float]) -> Projection | None:
        """The projection at theta when the blockwise algebra holds there, else None."""
        if not self.blockwise:
            return None
        proj = project(self.tt_c, self.Y_c, self.w_c, *self.rates(theta))
        return proj if proj is not None and proj.well else None

    def step(self, theta: list[float]) -> tuple[list[float], list[float], _Evaluation]:
        """The Gauss-Newton step at theta, each parameter's variance scale, and the evaluation there.
        Raises LinAlgError."""
        k = self.k
        proj = self._projected(theta)
        if proj is not None:
            return proj.step.tolist(), (proj.sinv_diag * proj.rss / self.dof).tolist(), _Evaluation(proj)
        B, lin, R, derivs = full_model(self.tt, self.Y, *self.rates(theta))
        J, r = full_jacobian(derivs, B, self.sw, R)
        JTJ = J.T @ J
        step_v = np.linalg.solve(JTJ, J.T @ r)[:k]
        JTJ_inv = np.linalg.inv(JTJ)
        scale2_v = np.diag(JTJ_inv)[:k] * float(r @ r) / max(len(r) - J.shape[1], 1)
        return step_v.tolist(), scale2_v.tolist(), _Evaluation(None, B, lin, R, JTJ_inv)

    def evaluate(self, theta: list[float]) -> _Evaluation:
        """The evaluation at theta for the result (no step). Raises LinAlgError."""
        proj = self._projected(theta)
        if proj is not None:
            return _Evaluation(proj)
        B, lin, R, derivs = full_model(self.tt, self.Y, *self.rates(theta))
        J, _ = full_jacobian(derivs, B, self.sw, R)
        return _Evaluation(None, B, lin, R, np.linalg.inv(J.T @ J))

    def result(self, theta: list[float], ev: _Evaluation, converged: bool) -> FitResult:
        n, m = self.Y.shape
        k = self.k
        weights = self.weights
        if ev.proj is not None:
            proj = ev.proj
            lin, rss, Sinv, Ginv = proj.lin, proj.rss, proj.Sinv, proj.Ginv
            # common noise scale from the weighted residuals; per-channel rms for reporting; the residuals'
            # correlation in the weighted (noise-normalised) channels: a channel on another scale (the
            # hinge angle beside the rates) must not dominate it
            scale = rss / self.dof * inflation(proj.lag, rss)
            sigma = np.sqrt(proj.ss / n)
            cov_nl = scale * Sinv
            # each channel's dc variance: the (0, 0) element of its block of inv(J^T J),
            # G^-1 / w_c + G^-1 (D_c^T B)^T S^-1 (D_c^T B) G^-1 (the second term from the kernel)
            cov_dc = scale * (Ginv[0, 0] / weights + proj.dc_terms)
            cov_amp = scale * Ginv[None, 1:3, 1:3] / weights[:, None, None]
        else:
            R, lin, B = ev.R, ev.lin, ev.B
            assert R is not None and lin is not None and B is not None and ev.JTJ_inv is not None
            s2 = float(np.sum((R**2) * weights)) / self.dof
            cov_all = s2 * ev.JTJ_inv * correlation_inflation(R * self.sw)
            cov_nl = cov_all[:k, :k]
            p_cols = B.shape[1]
            cov_dc = np.array([cov_all[k + p_cols * c, k + p_cols * c] for c in range(m)])
            cov_amp = np.array(
                [
                    cov_all[k + p_cols * c + 1 : k + p_cols * c + 3, k + p_cols * c + 1 : k + p_cols * c + 3]
                    for c in range(m)
                ]
            )
            sigma = np.sqrt(np.mean(R**2, axis=0))
        alpha, lam, rate = self.rates(theta)
        amp = lin[1] + 1j * lin[2]
        return FitResult(
            alpha=alpha,
            lam=abs(lam),
            dc=lin[0].copy(),
            # the amplitudes of the mode with Im s = |lam| > 0: a fit that ended at lam < 0 found the
            # conjugate mode (Re(a e^{st}) = Re(conj(a) e^{conj(s) t}))
            amp=amp if lam >= 0 else np.conj(amp),
            cov=cov_nl[:2, :2],
            cov_dc=cov_dc,
            sigma=sigma,
            t_ref=self.t_ref,
            t_span=float(self.t[-1] - self.t[0]),
            n=n,
            converged=converged,
            real_rate=rate,
            real_var=float(cov_nl[2, 2]) if k == 3 else None,
            real_amp=lin[3].copy() if k == 3 else None,
            cov_amp=cov_amp if lam >= 0 else cov_amp * _CONJUGATE,
        )


def _iterate(
    problem: _DampedProblem, theta: list[float]
) -> tuple[list[float], bool, _Evaluation | None] | None:
    """Gauss-Newton from theta: (theta, converged, the evaluation at theta when the fit ended at the
    point its last step was taken from, else None); None when the data cannot support a fit."""
    k, span = problem.k, problem.span
    last_size = 0.0  # the last step's size in sigmas (0: none yet, or a limited one)
    for _ in range(_GN_ITERATIONS):
        if not problem.sane(theta):
            return None
        try:
            step, scale2, ev = problem.step(theta)
        except np.linalg.LinAlgError:
            return None
        # keep the frequency step within a fraction of lam (no jumping to another mode), and the real
        # rate's within one e-fold over the window
        limit = 0.2 * max(abs(theta[1]), 1e-6)
        shrink = min(1.0, limit / abs(step[1]) if step[1] else 1.0)
        if k == 3 and step[2]:
            shrink = min(shrink, (1.0 / span) / abs(step[2]))
        step = [x * shrink for x in step]
        # converged when the step is far inside the parameters' own uncertainty (or at machine precision):
        # the fit ends at the point it was taken from, with that point's model and covariance (no
        # evaluation more: a third of a warm-started refit's cost, for a change of at most 1e-3 sigma)
        tiny = abs(step[0]) < 1e-12 * max(abs(theta[0] + step[0]), 1e-9) + 1e-15 and abs(
            step[1]
        ) < 1e-13 * abs(theta[1] + step[1])
        if tiny or all(x * x < 1e-6 * v for x, v in zip(step, scale2, strict=True)):
            return theta, True, ev
        # the step in sigmas; with the last one's, the contraction r of the iteration. Its remaining
        # steps sum to at most this one's r / (1 - r): below the same 1e-3 sigma, the step is taken and
        # the fit ends with the model and covariance of the point it was taken from (0.02 sigma away,
        # typically: one evaluation fewer, a third of a long refit)
        size = math.sqrt(max(x * x / max(v, 1e-300) for x, v in zip(step, scale2, strict=True)))
        rate_seen = size / last_size if shrink == 1.0 and last_size > 0 else 1.0
        theta = [x + d for x, d in zip(theta, step, strict=True)]
        if rate_seen < 0.5 and size * rate_seen / (1.0 - rate_seen) < 1e-3:
            return theta, True, ev
        last_size = size if shrink == 1.0 else 0.0
    return theta, False, None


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
    n, _ = Y.shape
    k = 2 if rate0 is None else 3
    if n < 8 + (k - 2) * 4:
        return None
    problem = _DampedProblem(t, Y, weights, float(t[-1]) if t_ref is None else t_ref, k)
    # the nonlinear parameters as Python floats: the loop's scalar logic costs a tenth of numpy's
    theta0 = [float(alpha0), float(lam0)] + ([float(rate0)] if rate0 is not None else [])
    iterated = _iterate(problem, theta0)
    if iterated is None:
        return None
    theta, converged, ev = iterated
    if not problem.sane(theta):
        return None
    try:
        ev = ev if ev is not None else problem.evaluate(theta)
    except np.linalg.LinAlgError:
        return None
    return problem.result(theta, ev, converged)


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
            fit,
            model_var=excess + (linearisation * fit.alpha) ** 2,
            real_model_var=real_model_var,
            linearisation=linearisation,
        )
    if fallback_rel is None:
        return fit
    real_model_var = None
    if fit.real_rate is not None and fallback_real_rel is not None:
        real_model_var = (fallback_real_rel**2 + linearisation**2) * fit.real_rate**2
    return dataclasses.replace(
        fit,
        model_var=(fallback_rel**2 + linearisation**2) * fit.alpha**2,
        real_model_var=real_model_var,
        linearisation=linearisation,
    )
