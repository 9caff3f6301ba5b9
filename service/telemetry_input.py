"""Telemetry input for one spacecraft: decoding, sequence tracking, the measured sample rate.

Decoding is the contract's (`nutmon.schemas.messages.Telemetry`: shape, types, finite numbers within
physical bounds). `SequenceTracker` drops what cannot be used in order (a repeated or out-of-order
sample, a time stamp that went backwards), reports gaps, and measures the telemetry rate.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from nutmon.schemas.codec import MessageError, convert_as, decode_as
from nutmon.schemas.messages import Counters, Telemetry
from nutmon.service.events import BackwardsValues, Event, GapValues, RepeatedValues, report

__all__ = ["InputCounters", "SequenceTracker", "decode_telemetry", "parse_telemetry"]


def decode_telemetry(payload: bytes) -> tuple[Telemetry | None, str | None]:
    """Decode and validate a telemetry payload: (message, None) or (None, why it is unusable)."""
    try:
        return decode_as(payload, Telemetry), None
    except MessageError as exc:
        return None, str(exc)


def parse_telemetry(doc: Any) -> tuple[Telemetry | None, str | None]:
    """The same for an already decoded document (a recording, a test)."""
    try:
        return convert_as(doc, Telemetry), None
    except MessageError as exc:
        return None, str(exc)


@dataclass
class InputCounters:
    """What one spacecraft's monitor has counted (housekeeping's `counters`)."""

    received: int = 0
    rejected: int = 0
    gaps: int = 0
    missing_samples: int = 0
    repeated: int = 0
    backwards: int = 0
    events: int = 0
    estimates: int = 0
    restarts: int = 0

    def message(self) -> Counters:
        return Counters(**self.__dict__)


@dataclass
class SequenceTracker:
    """Sequence and time checks of one spacecraft's telemetry, and its measured rate (Hz)."""

    counters: InputCounters = field(default_factory=InputCounters)
    sample_rate: float | None = None  # Hz: configured until measured from consecutive samples
    last_seq: int | None = None
    last_t: float | None = None

    def accept(self, msg: Telemetry) -> tuple[bool, list[Event]]:
        """Count the sample; (False, [why]) if it must be dropped, else (True, [a gap report, if any])."""
        events: list[Event] = []
        t, seq = msg.t, msg.seq
        c = self.counters
        c.received += 1
        if self.last_seq is not None:
            if seq <= self.last_seq:
                c.repeated += 1
                c.rejected += 1
                return False, [
                    report(
                        t,
                        "SEQUENCE_REPEATED",
                        f"sample {seq} after {self.last_seq}: dropped",
                        RepeatedValues(seq, self.last_seq),
                    )
                ]
            if self.last_t is not None and t <= self.last_t:
                c.backwards += 1
                c.rejected += 1
                self.last_seq = seq  # the sequence moved on; only its time stamp is bad
                return False, [
                    report(
                        t,
                        "TIME_BACKWARDS",
                        f"t = {t} after {self.last_t}: dropped",
                        BackwardsValues(t, self.last_t),
                    )
                ]
            if seq > self.last_seq + 1:
                missing = seq - self.last_seq - 1
                c.gaps += 1
                c.missing_samples += missing
                events.append(
                    report(
                        t,
                        "SEQUENCE_GAP",
                        f"{missing} sample(s) missing before {seq}",
                        GapValues(missing, self.last_seq + 1, seq - 1),
                    )
                )
        if self.last_t is not None and seq == (self.last_seq or 0) + 1 and t > self.last_t:
            self.sample_rate = 1.0 / (t - self.last_t)
        self.last_seq, self.last_t = seq, t
        return True, events
