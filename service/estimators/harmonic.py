"""The recent cycles' harmonic fit at a fixed frequency and decay: the wobble, the nutation's amplitude and
the hinge's response, from sliding sums over a ring of blocks (O(1) per block).
"""

from __future__ import annotations

import math

import numpy as np

from nutmon.service.estimators.kernels import (
    MIN_RELATIVE_DET,
    R_ALPHA,
    R_FIRST,
    R_FLOATS,
    R_LAM,
    R_N,
    R_UPDATES,
    R_VALID,
    ring_push,
    ring_rebuild,
    ring_solve,
)

__all__ = [
    "RecentCycles",
    "harmonic_fit",
]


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


def _inverse3(G: np.ndarray) -> np.ndarray | None:
    """The inverse of a symmetric positive (semi)definite 3 x 3 matrix by its adjugate, None when it is
    numerically singular. In Python floats: a tenth of np.linalg.solve's overhead at this size."""
    (a, b, c), (_, e, f), (_, _, i) = G.tolist()
    ca, cb, cc = e * i - f * f, c * f - b * i, b * f - c * e  # cofactors of the first row
    det = a * ca + b * cb + c * cc
    if not (math.isfinite(det) and det > MIN_RELATIVE_DET * abs(a * e * i)):
        return None
    return (
        np.array([[ca, cb, cc], [cb, a * i - c * c, b * c - a * f], [cc, b * c - a * f, a * e - b * b]]) / det
    )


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
        self._fs = np.zeros(R_FLOATS)
        self._out = np.zeros(12)
        self._key: tuple[float, float] | None = None  # the (lam, alpha) of the sums
        self._n, self._span = 0, 0.0  # blocks held, s from the oldest to the newest

    def add(self, t: float, y0: float, y1: float, y2: float) -> bool:
        """One sample (t s, 3 channels); True when it completed a block."""
        span = ring_push(self._t, self._y, self._ints, self._fs, t, y0, y1, y2, self.length, self.span)
        if span < 0:
            return False
        self.added += 1
        self._n, self._span = int(self._ints[R_N]), span  # read once a block, not at every estimate
        return True

    def __len__(self) -> int:
        return self._n

    def time_span(self) -> float:
        """s from the oldest block to the newest (0 with fewer than two)."""
        return self._span

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(t (n,), y (n, 3)) of the blocks, oldest first (copies)."""
        first, n = int(self._ints[R_FIRST]), int(self._ints[R_N])
        idx = (first + np.arange(n)) % len(self._t)
        return self._t[idx], self._y[idx]

    def harmonic(self, lam: float, alpha: float) -> tuple[list[float], list[complex], list[float]]:
        """`harmonic_fit` of the blocks at (lam rad/s, alpha 1/s): (dc, amplitude at the newest block,
        residual rms) per channel."""
        ints, fs = self._ints, self._fs
        if self._key != (lam, alpha) or not ints[R_VALID] or ints[R_UPDATES] >= ints[R_N]:
            self._key = (lam, alpha)
            fs[R_LAM], fs[R_ALPHA] = lam, alpha
            ring_rebuild(self._t, self._y, ints, fs)
        if ring_solve(self._t, ints, fs, self._out):
            o = self._out.tolist()
            return o[0:3], [complex(o[3], o[4]), complex(o[5], o[6]), complex(o[7], o[8])], o[9:12]
        dc, amp, resid = harmonic_fit(*self.arrays(), lam, alpha)  # singular: the minimum-norm answer
        return dc.tolist(), amp.tolist(), resid.tolist()
