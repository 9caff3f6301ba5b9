"""The spin rate the monitor judges a spin change on: the mean of w_z over the last nutation period.

Body 1's w_z is not the spin: with a nutation it oscillates (at first order through the hinge's coupling
and at second order for A != B), by a per cent at a 10-deg cone of a large boom. A spin rate averaged
over an estimate period follows that oscillation, and a restart threshold of a per cent on it restarts
the estimators every half cycle on a spin that never changed; over a whole nutation period the
oscillation averages out and a real spin change (a spin-up, a burn's) remains."""

from __future__ import annotations

import math
from collections import deque

__all__ = ["SpinMean"]


class SpinMean:
    """Means of w_z per estimate period (rad/s) at their times (s), kept over the last period (s)."""

    def __init__(self) -> None:
        self._means: deque[tuple[float, float, int]] = deque()  # (t, sum, count)
        self._sum, self._count = 0.0, 0  # over the means held
        self._first = math.nan  # s: the oldest mean's time, or the first one's until a period is held

    def add(self, t: float, mean: float, count: int) -> None:
        """One estimate period's mean of w_z (rad/s) over `count` samples, ending at t (s)."""
        if count <= 0:
            return
        if not self._means:
            self._first = t
        self._means.append((t, mean * count, count))
        self._sum += mean * count
        self._count += count

    def mean_over(self, t: float, period: float) -> float | None:
        """The mean of w_z over the last `period` s before t (rad/s); None until the means held cover a
        whole period (a spin change is judged on a whole nutation period or not at all)."""
        means = self._means
        while len(means) > 1 and means[1][0] <= t - period:
            _, s, n = means.popleft()
            self._sum -= s
            self._count -= n
            self._first = means[0][0]
        if not means or t - self._first < period or self._count == 0:
            return None
        return self._sum / self._count

    def with_sigma(self, t: float, period: float, noise: float) -> tuple[float, float] | None:
        """`mean_over` with its 1-sigma (rad/s) for a per-sample noise `noise` (rad/s); None as it."""
        mean = self.mean_over(t, period)
        return None if mean is None else (mean, noise / math.sqrt(max(self._count, 1)))

    def clear(self) -> None:
        self._means.clear()
        self._sum, self._count, self._first = 0.0, 0, math.nan
