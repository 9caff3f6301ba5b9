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

from nutmon.service.estimators import BlockAverager, FitResult
from nutmon.service.monitor_settings import MonitorSettings
from nutmon.sim import theory
from nutmon.sim.exact import exact_modes
from nutmon.sim.predict import Prediction, predict
from nutmon.sim.spacecraft import Spacecraft

__all__ = ["Baseline", "FitWindow", "RecentCycles", "make_baseline"]


@dataclass(frozen=True)
class Baseline:
    """The predictions the estimates are compared with, for one spin rate (rad/s) and hinge state."""

    spin: float
    prediction: Prediction
    lam_pred: float  # rad/s: the exact nutation frequency (the rigid body's if there is none)
    settle: float  # s to wait after a restart for the other modes to die out

    @property
    def period(self) -> float:
        return 2 * math.pi / self.lam_pred

    @property
    def alpha_exact(self) -> float:
        """1/tau of the exact prediction (0 if it does not decay): the fit's first guess, 1/s."""
        tau = self.prediction.tau_exact
        return 1.0 / tau if math.isfinite(tau) and tau > 0 else 0.0


def make_baseline(
    craft: Spacecraft, K: float, locked: bool, spin: float, settings: MonitorSettings
) -> Baseline:
    h = craft.hinge
    mp = craft.mass_properties
    prediction = predict(mp, K, 0.0 if locked else h.damping, spin, craft.j0, h.stiction_torque)
    modes = exact_modes(mp, K, h.damping, spin)
    others = [
        -1.0 / z.real
        for z in modes.eigenvalues
        if z.real < 0
        and abs(z - modes.nutation_eigenvalue) > 1e-12
        and abs(z - np.conj(modes.nutation_eigenvalue)) > 1e-12
    ]
    # let the fast appendage mode die out before the fit starts
    settle = min(settings.settle_time_constants * max(others, default=0.0), settings.settle_cap)
    lam = (
        prediction.lambda_exact
        if math.isfinite(prediction.lambda_exact)
        else float(theory.lambda_rigid(mp, spin))
    )
    return Baseline(spin, prediction, max(lam, settings.min_lambda), settle)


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


class FitWindow:
    """Everything a restart clears: the fit's block means, the recent cycles, the warm start."""

    def __init__(self, t: float, baseline: Baseline, sample_rate: float, settings: MonitorSettings) -> None:
        period = baseline.period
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
