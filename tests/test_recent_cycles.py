"""The recent cycles' harmonic fit from sliding sums is the batch least squares over the same blocks.

`RecentCycles.harmonic` keeps the normal equations' sums as blocks come and go; the truth is
`harmonic_fit` (a fresh least squares over the blocks held) at every step.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from nutmon.service.estimators import RecentCycles, harmonic_fit

DC_AMP_REL = 1e-9  # dc and amplitude vs the batch fit, relative to the signal's size
RMS_REL = 1e-6  # residual rms vs the batch fit's (the sums lose the digits the fit explains)


@pytest.mark.parametrize("ring", [80, 12], ids=["ring-holds-span", "ring-overwrites"])
def test_the_sliding_harmonic_fit_is_the_batch_fit_over_the_same_blocks(ring: int) -> None:
    rng = np.random.default_rng(3)
    lam, alpha, dt = 0.8, 1.0 / 40.0, 0.5  # rad/s, 1/s, s per sample (one sample a block)
    recent = RecentCycles(span=2 * 2 * math.pi / lam, length=1, max_blocks=ring)
    t = np.arange(600) * dt
    env = np.exp(-alpha * t)
    Y = np.column_stack(
        [
            3e-3 + 2e-2 * env * np.cos(lam * t),
            -1e-3 + 2e-2 * env * np.sin(lam * t),
            0.2 + 1e-3 * env * np.cos(lam * t),
        ]
    )
    Y += rng.normal(size=Y.shape) * 1e-4
    # the fit's frequency and decay change now and then (a refit), as in the monitor
    keys = [(lam, alpha), (lam * 1.01, alpha * 0.9), (lam, 0.0)]
    worst_dc_amp = worst_rms = 0.0
    for i, (ti, yi) in enumerate(zip(t, Y, strict=True)):
        recent.add(float(ti), *yi.tolist())
        if i < 20:
            continue
        lam_i, alpha_i = keys[(i // 97) % len(keys)]
        dc, amp, rms = recent.harmonic(lam_i, alpha_i)
        dc_ref, amp_ref, rms_ref = harmonic_fit(*recent.arrays(), lam_i, alpha_i)
        scale = np.abs(amp_ref) + 1e-4
        worst_dc_amp = max(
            worst_dc_amp,
            float(np.max(np.abs(np.array(dc) - dc_ref) / scale)),
            float(np.max(np.abs(np.array(amp) - amp_ref) / scale)),
        )
        worst_rms = max(worst_rms, float(np.max(np.abs(np.array(rms) - rms_ref) / rms_ref)))
    assert worst_dc_amp < DC_AMP_REL
    assert worst_rms < RMS_REL
