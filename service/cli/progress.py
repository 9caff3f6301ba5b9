"""A one-line progress report on stderr for long commands (view -o, design, make-reference, replay).

`label: 42.0 % (420/1000) 3.1 s`, rewritten in place at most every `interval` wall seconds and ended with
a newline, so a long conversion or sweep is never silent. The work itself stays in the pure core; it only
calls `update`.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import TextIO

__all__ = ["Progress"]


class Progress:
    def __init__(
        self,
        label: str,
        total: float,
        stream: TextIO | None = None,
        interval: float = 0.5,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.label = label
        self.total = max(float(total), 1e-12)
        self.stream = stream if stream is not None else sys.stderr
        self.interval = interval
        self.clock = clock
        self.start = clock()
        self.done = 0.0
        self._shown = -float("inf")

    def _line(self) -> str:
        share = min(self.done / self.total, 1.0)
        count = f" ({self.done:.0f}/{self.total:.0f})" if self.total >= 2 else ""
        return f"\r{self.label}: {100 * share:5.1f} %{count} {self.clock() - self.start:.1f} s"

    def update(self, done: float) -> None:
        """Work done so far (in the units of `total`)."""
        self.done = done
        now = self.clock()
        if now - self._shown >= self.interval:
            self._shown = now
            print(self._line(), end="", file=self.stream, flush=True)

    def close(self) -> None:
        """The final line: 100 % when all was done."""
        print(self._line(), file=self.stream, flush=True)

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()
