"""From a telemetry table's columns to nutmon's samples: message time, sequence numbers from the time
grid, rates in rad/s in the paper's axes, the hinge angle in rad; and what was found on the way.

The policy, for untidy archives (stated here, counted in `ImportSummary`, never silent):
- a row with a missing cell (empty, NaN) is dropped: it is a gap like any other;
- rows out of time order are sorted (stable), or refused (`rows.disorder = "error"`);
- a time seen twice keeps its first row (or the last, or is refused: `rows.duplicates`); a repeat whose
  values differ is counted apart as conflicting;
- sequence numbers come from the time grid: seq = round((t - t0) / dt), dt the sample period (the
  mapping's rate or the median step); a jump is a gap (the monitor counts them), and a sample whose seq
  is already taken (jitter beyond half a period) is dropped as off the grid;
- message time is t - t0 in s (t0: the first kept row's time), and log time the row's own UTC time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nutmon.schemas.errors import InputFileError
from nutmon.schemas.types import ABSURD_BETA, ABSURD_RATE
from nutmon.service.ingest.mapping import Mapping
from nutmon.service.ingest.tables import MISSING_TIME, Columns

__all__ = ["ImportSummary", "Samples", "normalise"]


@dataclass(frozen=True)
class Samples:
    """t: message time s since t0 (n,); t_ns: Unix ns (n,); seq (n,); rates (n, 3) rad/s, the paper's
    body 1 axes; beta (n,) rad, None without a hinge channel; rate_hz: the sample rate the seq grid is
    made with."""

    t: np.ndarray
    t_ns: np.ndarray
    seq: np.ndarray
    rates: np.ndarray
    beta: np.ndarray | None
    rate_hz: float

    def __len__(self) -> int:
        return len(self.t)

    def rows(self, lo: int, hi: int) -> Samples:
        """Samples lo..hi-1 (views, no copy)."""
        p = slice(lo, hi)
        beta = None if self.beta is None else self.beta[p]
        return Samples(self.t[p], self.t_ns[p], self.seq[p], self.rates[p], beta, self.rate_hz)


@dataclass(frozen=True)
class ImportSummary:
    """What an import found: rows read and kept, and each kind of untidiness (counts)."""

    rows: int
    kept: int
    incomplete: int  # rows with a missing cell, dropped
    out_of_order: int  # rows that came after a later time, sorted
    repeated: int  # rows whose time was seen before, dropped
    conflicting: int  # of those, with other values than the row kept
    off_grid: int  # rows whose seq (time grid) was taken already, dropped
    gaps: int  # jumps in the time grid
    missing: int  # samples those gaps leave out
    rate_hz: float
    span_s: float  # message time of the last sample
    t0_ns: int  # the first sample's UTC time, Unix ns
    hinge_channel: bool = True  # False: the data have no hinge angle (the monitor reads the gyros alone)

    def lines(self) -> list[str]:
        """The summary as a few lines of text."""
        import datetime as dt

        start = dt.datetime.fromtimestamp(self.t0_ns / 1e9, dt.UTC).isoformat(timespec="milliseconds")
        out = [
            f"{self.kept} of {self.rows} rows kept: {self.span_s:.1f} s at {self.rate_hz:g} Hz from {start}",
            f"  gaps: {self.gaps} ({self.missing} samples missing)",
        ]
        if not self.hinge_channel:
            out.append("  no hinge channel: beta is null, the monitor reads the gyros alone")
        for n, what in (
            (self.incomplete, "rows with a missing cell dropped"),
            (self.out_of_order, "rows out of time order, sorted"),
            (self.repeated, f"repeated times dropped ({self.conflicting} with other values)"),
            (self.off_grid, "rows off the time grid dropped (their sample number was taken)"),
        ):
            if n:
                out.append(f"  {n} {what}")
        return out


def normalise(cols: Columns, mapping: Mapping, source: str = "data") -> tuple[Samples, ImportSummary]:
    """The samples of a table (see the module's policy) and what was found; InputFileError naming the
    row where a value cannot be what the mapping says (rates beyond 10 rad/s: a wrong unit)."""
    rows = len(cols)
    ok = (cols.t_ns != MISSING_TIME) & np.all(np.isfinite(cols.rates), axis=1)
    # no hinge channel: the rates alone (the monitor then reads the gyros alone, and says so)
    hinge_in = cols.hinge if cols.hinge is not None else np.zeros(rows)
    ok &= np.isfinite(hinge_in)
    incomplete = int(rows - np.count_nonzero(ok))
    t_ns, raw, hinge, row = cols.t_ns, cols.rates, hinge_in, cols.row
    if incomplete:  # (a copy of a million rows skipped where none is missing)
        t_ns, raw, hinge, row = t_ns[ok], raw[ok], hinge[ok], row[ok]
    if len(t_ns) == 0:
        raise InputFileError([f"no complete row (all {rows} have a missing cell)"], source)
    late = t_ns < np.maximum.accumulate(t_ns)
    out_of_order = int(np.count_nonzero(late))
    if out_of_order:
        if mapping.disorder == "error":
            i = int(np.flatnonzero(late)[0])
            raise InputFileError(
                [f'row {row[i]}: its time is before the row above\'s (rows.disorder = "error")'], source
            )
        order = np.argsort(t_ns, kind="stable")
        t_ns, raw, hinge, row = t_ns[order], raw[order], hinge[order], row[order]
    same = np.flatnonzero(np.diff(t_ns) == 0) + 1  # rows whose time equals the one before
    conflicting = 0
    if len(same):
        if mapping.duplicates == "error":
            i = same[0]
            problem = f'row {row[i]}: its time repeats row {row[i - 1]}\'s (rows.duplicates = "error")'
            raise InputFileError([problem], source)
        values = np.column_stack([raw, hinge])
        conflicting = int(np.count_nonzero(np.any(values[same] != values[same - 1], axis=1)))
        # "last": of each run of equal times drop those that another follows; "first": the followers
        drop = same - 1 if mapping.duplicates == "last" else same
        keep = np.ones(len(t_ns), dtype=bool)
        keep[drop] = False
        t_ns, raw, hinge, row = t_ns[keep], raw[keep], hinge[keep], row[keep]
    repeated = len(same)
    steps = np.diff(t_ns)
    if mapping.rate_hz is not None:
        dt_ns = round(1e9 / mapping.rate_hz)
    elif len(steps):
        dt_ns = int(np.median(steps))
    else:
        dt_ns = 100_000_000  # one sample: 10 Hz, say
    if dt_ns <= 0:
        raise InputFileError(["the sample period is not positive"], source)
    t0 = int(t_ns[0])
    seq = np.rint((t_ns - t0) / dt_ns).astype(np.int64)
    taken = np.concatenate([[False], np.diff(seq) == 0])
    off_grid = int(np.count_nonzero(taken))
    if off_grid:
        t_ns, raw, hinge, row, seq = t_ns[~taken], raw[~taken], hinge[~taken], row[~taken], seq[~taken]
    jumps = np.diff(seq) - 1
    gap_steps = jumps > 0 if mapping.max_gap_s is None else np.diff(t_ns) > mapping.max_gap_s * 1e9
    rates = (raw * mapping.rate_scale) @ np.asarray(mapping.to_body).T  # the paper's X, Y, Z
    beta = hinge * mapping.hinge_scale if cols.hinge is not None else None
    _check_bounds(rates, beta, row, source)
    samples = Samples((t_ns - t0) / 1e9, t_ns, seq, rates, beta, 1e9 / dt_ns)
    summary = ImportSummary(
        rows=rows,
        kept=len(t_ns),
        incomplete=incomplete,
        out_of_order=out_of_order,
        repeated=repeated,
        conflicting=conflicting,
        off_grid=off_grid,
        gaps=int(np.count_nonzero(gap_steps)),
        missing=int(np.sum(np.maximum(jumps, 0))),
        rate_hz=1e9 / dt_ns,
        span_s=float(samples.t[-1]),
        t0_ns=t0,
        hinge_channel=cols.hinge is not None,
    )
    return samples, summary


def _check_bounds(rates: np.ndarray, beta: np.ndarray | None, row: np.ndarray, source: str) -> None:
    fast = np.flatnonzero(np.any(np.abs(rates) > ABSURD_RATE, axis=1))
    if len(fast):
        i = int(fast[0])
        raise InputFileError(
            [f"row {row[i]}: a rate of {np.max(np.abs(rates[i])):.4g} rad/s after rates.unit and "
             f"rates.to_body (beyond {ABSURD_RATE:g} rad/s: is rates.unit right?); {len(fast)} such rows"],
            source,
        )  # fmt: skip
    wide = np.flatnonzero(np.abs(beta) > ABSURD_BETA) if beta is not None else ()
    if len(wide):
        i = int(wide[0])
        raise InputFileError(
            [f"row {row[i]}: a hinge angle of {beta[i]:.4g} rad after hinge.unit (beyond pi: is hinge.unit "
             f"right?); {len(wide)} such rows"], source,
        )  # fmt: skip
