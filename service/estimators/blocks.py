"""Block averaging: samples into block means in a fixed ring (the fits' data, bounded memory).

A block average scales every sample of a damped mode by the same complex factor, so tau is unbiased;
blocks of at most 1/16 of a nutation period lose about 1 % of the information (sinc^2(pi/16)).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "MAX_BLOCKS",
    "BlockAverager",
]


MAX_BLOCKS = 4096  # default window cap (MonitorSettings.max_blocks): the oldest blocks drop out beyond it


class BlockAverager:
    """Averages consecutive samples into blocks of `length` samples (the last partial block waits).

    Keeps at most `max_blocks` blocks (the oldest drop out; 0 keeps none: the averaging only) in fixed
    numpy ring buffers: the memory is (channels + 1) x max_blocks floats from the start, whatever the run
    length (`tests/test_faults.py` holds a craft's state to a fixed size). Per-sample work is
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

    def drop_oldest(self, k: int = 1) -> None:
        """Forget the k oldest blocks."""
        k = min(k, self._n)
        if k > 0:
            self._first = (self._first + k) % len(self._t)
            self._n -= k

    def __len__(self) -> int:
        return self._n
