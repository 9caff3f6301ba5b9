"""tau and its 95 % interval from a fit's decay rate alpha = 1/tau: a decay too slow to resolve reads as
an interval open to infinity, growth as alpha < 0 (its e-folding time), never as a negative tau.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from nutmon.service.estimators.damped import FitResult

__all__ = [
    "Z95",
    "TauInterval",
    "tau_interval",
]


Z95 = 1.959963984540054  # two-sided 95 % quantile of the normal distribution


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
