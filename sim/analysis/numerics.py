"""Small vectorised numerical kernels shared by the analysis modules."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

__all__ = ["golden_minimize_log"]

_GOLDEN = 0.5 * (np.sqrt(5.0) - 1.0)


def golden_minimize_log(
    f: Callable[[np.ndarray], np.ndarray], lo: np.ndarray, hi: np.ndarray, iterations: int = 50
) -> np.ndarray:
    """Vectorised golden-section search for the minimiser of f over [lo, hi] in log space.

    f maps an array of x (shape of lo) to an array of values; each element is its own problem.
    50 iterations shrink the log-bracket by 0.618^50 ~ 4e-11; tau is flat at its minimum, so
    that is far below what the minimiser's value can be known to.
    """
    a, c = np.log(lo), np.log(hi)
    x1 = c - _GOLDEN * (c - a)
    x2 = a + _GOLDEN * (c - a)
    f1, f2 = f(np.exp(x1)), f(np.exp(x2))
    for _ in range(iterations):
        left = f1 < f2  # the minimum lies in [a, x2]: drop (x2, c]; else drop [a, x1)
        a, c = np.where(left, a, x1), np.where(left, x2, c)
        x1, x2 = (
            np.where(left, c - _GOLDEN * (c - a), x2),
            np.where(left, x1, a + _GOLDEN * (c - a)),
        )
        f_new = f(np.exp(np.where(left, x1, x2)))
        f1, f2 = np.where(left, f_new, f2), np.where(left, f1, f_new)
    return np.exp(0.5 * (a + c))
