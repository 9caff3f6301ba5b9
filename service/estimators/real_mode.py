"""The real-mode fit: a constant plus one real exponential common to every channel (a static divergence
of the wobble past the stability boundary, or its decay), with the nutation as a nuisance term.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nutmon.service.estimators.damped import damped_basis
from nutmon.service.estimators.kernels import real_mode_kernel

__all__ = [
    "RealModeFit",
    "fit_real_mode",
    "real_basis",
]


# the real-mode fit is warm-started from the last block's rate, so a few steps a block suffice; a cold or
# mis-specified start that has not converged in this many goes on from there at the next block
_REAL_ITERATIONS = 12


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


def real_basis(tt: np.ndarray, rate: float, oscillation: tuple[float, float] | None) -> np.ndarray:
    """[1, e^(rate t)(, the oscillation's e cos, e sin)] (n, 2 or 4)."""
    fixed = _fixed_columns(tt, oscillation)
    return np.column_stack([fixed[0], np.exp(rate * tt), *fixed[1:]])


def _fixed_columns(tt: np.ndarray, oscillation: tuple[float, float] | None) -> list[np.ndarray]:
    """The columns of `real_basis` that do not depend on the rate: 1(, e cos, e sin)."""
    return [np.ones(len(tt)), *(damped_basis(tt, *oscillation) if oscillation is not None else ())]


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
    ok, rate, var, a, d, sigma = real_mode_kernel(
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
