"""Telemetry input for one spacecraft: decoding, sequence tracking, the measured sample rate.

Decoding is the contract's (`nutmon.schemas.messages.Telemetry`: shape, types, finite numbers within
physical bounds). `SequenceTracker` drops what cannot be used in order (a repeated or out-of-order
sample, a time stamp that went backwards), reports gaps, and measures the telemetry rate.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, get_type_hints

import msgspec

from nutmon.schemas.codec import MessageError, convert_as, decode_as
from nutmon.schemas.events import (
    SEQUENCE_GAP,
    SEQUENCE_REPEATED,
    SEQUENCE_RESYNCED,
    TIME_BACKWARDS,
    BackwardsValues,
    EventType,
    GapValues,
    RepeatedValues,
    ResyncValues,
)
from nutmon.schemas.messages import Counters, Telemetry
from nutmon.service.monitor.events import Event, report

__all__ = ["InputCounters", "SequenceTracker", "decode_telemetry", "parse_telemetry"]


def _without_id_pattern(cls: Any) -> Any:
    """`cls` (a message struct) with its `craft` field a plain string: the same fields, constraints
    and options otherwise."""
    hints = get_type_hints(cls, include_extras=True)
    names, values = cls.__struct_fields__, cls.__struct_defaults__
    defaults = dict(zip(names[len(names) - len(values) :], values, strict=True))
    fields = [
        (name, str if name == "craft" else hints[name], *((defaults[name],) if name in defaults else ()))
        for name in cls.__struct_fields__
    ]
    config = cls.__struct_config__
    return msgspec.defstruct(
        cls.__name__,
        fields,
        frozen=config.frozen,
        forbid_unknown_fields=config.forbid_unknown_fields,
        omit_defaults=config.omit_defaults,
    )


# for a sample on the key of a spacecraft already configured: the id's pattern is most of the cost of
# a decode, and the message must name that craft, an id validated at its configuration
_KNOWN_CRAFT_TELEMETRY = _without_id_pattern(Telemetry)


def decode_telemetry(payload: bytes, known_craft: bool = False) -> tuple[Telemetry | None, str | None]:
    """Decode and validate a telemetry payload: (message, None) or (None, why it is unusable).
    known_craft: the payload came on the key of a configured craft, whose id the caller checks the
    message's against (the id's own pattern is then not checked again)."""
    try:
        return decode_as(payload, _KNOWN_CRAFT_TELEMETRY if known_craft else Telemetry), None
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


RESYNC_AFTER = 3  # consecutive samples, each +1 in seq and later in t, that start a new sequence
THROTTLE_S = 10.0  # s of message time: at most one SEQUENCE_REPEATED (or TIME_BACKWARDS) report per
# period, carrying the count of those held back (F Prime's event throttle), never one per sample


@dataclass
class SequenceTracker:
    """Sequence and time checks of one spacecraft's telemetry, and its measured rate (Hz).

    A sample that repeats or goes back in seq or t is dropped; it never moves the tracking. A new run id
    starts a new sequence at once; without one, `RESYNC_AFTER` consecutive dropped samples that are
    consistent among themselves do (a restarted source, or one wild seq that moved the tracking): no
    single message can blind a spacecraft."""

    counters: InputCounters = field(default_factory=InputCounters)
    sample_rate: float | None = None  # Hz: configured until measured from consecutive samples
    last_seq: int | None = None
    last_t: float | None = None
    run: str | None = None
    _candidate: tuple[int, float] | None = None  # the last dropped sample (seq, t)
    _streak: int = 0  # dropped samples so far that follow each other
    _dropped_ahead: set[int] = field(default_factory=set)  # dropped seqs beyond last_seq (came, not missing)
    _last_report: dict[str, float] = field(default_factory=dict)  # event name -> message time reported
    _held: dict[str, int] = field(default_factory=dict)  # event name -> reports held back since

    def accept(self, msg: Telemetry) -> tuple[bool, list[Event], bool]:
        """Count the sample: (accepted, events, resynchronised). Dropped samples come with the reason; an
        accepted one with a gap report, if any; a resynchronisation with SEQUENCE_RESYNCED."""
        t, seq = msg.t, msg.seq
        last_seq, last_t = self.last_seq, self.last_t
        if (
            last_seq is not None
            and last_t is not None
            and seq == last_seq + 1
            and t > last_t
            and (msg.run is None or msg.run == self.run)
        ):
            # the next sample of the same run, in order (nearly every sample): nothing to report, and
            # `_accept` would conclude the same at several times the cost
            self.counters.received += 1
            self.sample_rate = 1.0 / (t - last_t)
            self.last_seq, self.last_t = seq, t
            self._candidate, self._streak = None, 0
            if self._dropped_ahead:
                self._dropped_ahead.clear()
            return True, [], False
        return self._accept(msg)

    def _accept(self, msg: Telemetry) -> tuple[bool, list[Event], bool]:
        """`accept` for any sample (the general path; the fast one must agree with it)."""
        events: list[Event] = []
        t, seq = msg.t, msg.seq
        c = self.counters
        c.received += 1
        if (
            msg.run is not None
            and msg.run != self.run
            and (self.run is not None or self.last_seq is not None)
        ):
            return True, [self._resync(msg, f"new run {msg.run!r}")], True
        self.run = msg.run if msg.run is not None else self.run
        if self.last_seq is not None:
            if seq <= self.last_seq or (self.last_t is not None and t <= self.last_t):
                return self._dropped(msg)
            came = sum(1 for d in self._dropped_ahead if self.last_seq < d < seq)
            if seq > self.last_seq + 1 + came:
                missing = seq - self.last_seq - 1 - came
                c.gaps += 1
                c.missing_samples += missing
                events.append(report(SEQUENCE_GAP, t, GapValues(missing, self.last_seq + 1, seq - 1)))
        if self.last_t is not None and seq == (self.last_seq or 0) + 1 and t > self.last_t:
            self.sample_rate = 1.0 / (t - self.last_t)
        self.last_seq, self.last_t = seq, t
        self._candidate, self._streak = None, 0
        self._dropped_ahead.clear()
        return True, events, False

    def _dropped(self, msg: Telemetry) -> tuple[bool, list[Event], bool]:
        t, seq, c = msg.t, msg.seq, self.counters
        cand = self._candidate
        follows = cand is not None and seq == cand[0] + 1 and t > cand[1]
        self._streak = self._streak + 1 if follows else 1
        self._candidate = (seq, t)
        if self._streak >= RESYNC_AFTER:
            return (
                True,
                [self._resync(msg, f"{RESYNC_AFTER} consistent samples after the sequence broke")],
                True,
            )
        c.rejected += 1
        last_seq, last_t = self.last_seq, self.last_t
        assert last_seq is not None and last_t is not None
        if seq <= last_seq:
            c.repeated += 1
            events = self._throttled(t, SEQUENCE_REPEATED, lambda n: RepeatedValues(seq, last_seq, n))
            return False, events, False
        c.backwards += 1
        if len(self._dropped_ahead) < 64:  # bounded; beyond it a gap may count a dropped sample again
            self._dropped_ahead.add(seq)
        events = self._throttled(t, TIME_BACKWARDS, lambda n: BackwardsValues(t, last_t, n))
        return False, events, False

    def _throttled(self, t: float, event: EventType, values: Callable[[int], Any]) -> list[Event]:
        """The report, unless one of its kind went out less than THROTTLE_S ago (then it is counted and
        the next report says how many were held back)."""
        name = event.name
        last = self._last_report.get(name)
        if last is not None and abs(t - last) < THROTTLE_S:
            self._held[name] = self._held.get(name, 0) + 1
            return []
        held = self._held.pop(name, 0)
        self._last_report[name] = t
        return [report(event, t, values(held))]

    def _resync(self, msg: Telemetry, reason: str) -> Event:
        values = ResyncValues(reason, msg.seq, self.last_seq, msg.run)
        self.last_seq, self.last_t, self.run = msg.seq, msg.t, msg.run if msg.run is not None else self.run
        self._candidate, self._streak = None, 0
        self._dropped_ahead.clear()
        return report(SEQUENCE_RESYNCED, msg.t, values)
