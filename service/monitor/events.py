"""Raising the declared events: one-shot reports, and conditions with persistence and hysteresis.

The events themselves (id, name, severity, values, text, persistence) are declared once, in
`nutmon.schemas.events`; here they are emitted: `report(BAD_MESSAGE, t, ReasonValues(...))` for a
one-shot, a `Condition(TAU_INCONSISTENT)` for a raise/clear condition. Both take the declaration
itself, never its name, and the values struct it declares; the text is the declaration's.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

from nutmon.schemas.codec import convert_as
from nutmon.schemas.events import EVENT_MESSAGES, EventType
from nutmon.schemas.messages import EventMessage, EventValues
from nutmon.schemas.types import EventState

__all__ = ["Condition", "Event", "EventLog", "event_line", "report"]

V = TypeVar("V", bound=EventValues)


@dataclass(frozen=True)
class Event:
    """One emitted event: raised, cleared, or a one-shot report, at message time t (s); its text is the
    declaration's, from its values and state."""

    t: float
    type: EventType
    state: EventState
    values: EventValues

    def __post_init__(self) -> None:
        if not isinstance(self.values, self.type.values):
            raise TypeError(f"{self.type.name} takes {self.type.values.__name__}, not {self.values!r}")

    @property
    def message(self) -> str:
        return self.type.text(self.values, self.state)

    def as_message(self, craft: str, seq: int) -> EventMessage:
        e = self.type
        return EVENT_MESSAGES[e.name](
            craft, self.t, seq, e.id, e.name, e.severity, self.state, self.message, self.values
        )


def report(event: EventType[V], t: float, values: V) -> Event:
    """A one-shot event at message time t (s)."""
    if event.persistence is not None:
        raise ValueError(f"{event.name} is a condition: raise it through a Condition")
    return Event(t, event, EventState.REPORT, values)


class Condition:
    """Persistence and hysteresis for one declared raise/clear event."""

    def __init__(self, event: EventType, raise_after: int | None = None) -> None:
        persistence = event.persistence
        if persistence is None:
            raise ValueError(f"{event.name} is a one-shot event, not a condition")
        self.type = event
        self.raise_after = raise_after if raise_after is not None else persistence.raise_after
        self.clear_after = persistence.clear_after
        self.active = False
        self._true_run = 0
        self._false_run = 0

    @property
    def name(self) -> str:
        return self.type.name

    def update(self, t: float, condition: bool | None, values: Callable[[], EventValues]) -> Event | None:
        """Feed one evaluation; returns the event when the state changes. None: unknown (the evidence is
        too weak either way): it neither raises nor clears, and leaves both counts as they are, so a
        condition clears only on evidence that it ended, never because the evidence got weaker.
        values: the event's values, called only when there is an event (conditions are evaluated every
        estimate; their values are needed at a change only)."""
        if condition is None:
            return None
        if condition:
            self._true_run += 1
            self._false_run = 0
            if not self.active and self._true_run >= self.raise_after:
                self.active = True
                return Event(t, self.type, EventState.RAISED, values())
        else:
            self._false_run += 1
            self._true_run = 0
            if self.active and self._false_run >= self.clear_after:
                self.active = False
                return Event(t, self.type, EventState.CLEARED, values())
        return None

    def reset(self) -> None:
        self._true_run = self._false_run = 0


def event_line(event: EventMessage | dict[str, Any]) -> str:
    """The one-line form of an event for an operator's log: `craft t=12.3 SEVERITY NAME state: text`."""
    e = event if isinstance(event, EventMessage) else convert_as(event, EventMessage)
    return f"{e.craft} t={e.t:.1f} {e.severity} {e.name} {e.state}: {e.text}"


class EventLog:
    """An operator's log of events, as lines to `write`: every raise and clear, and of each (spacecraft,
    one-shot report) the first `burst`, then one line at each power of ten of its count, and a summary
    at `close` (a recording of a million bad payloads must not print a million lines; the events are all
    in the outputs). Pure: the caller owns the writing."""

    def __init__(self, write: Callable[[str], None], burst: int = 5) -> None:
        self.write = write
        self.burst = burst
        self.counts: dict[tuple[str, str], int] = {}

    def __call__(self, event: EventMessage) -> None:
        if event.state != EventState.REPORT:
            self.write(event_line(event))
            return
        key = (event.craft, event.name)
        n = self.counts[key] = self.counts.get(key, 0) + 1
        if n <= self.burst:
            self.write(event_line(event))
            if n == self.burst:
                self.write(f"{event.craft} {event.name}: further reports are counted, not printed")
        elif n == 10 ** (len(str(n)) - 1):  # 10, 100, 1000, ...
            self.write(f"{event.craft} {event.name}: {n} reports so far (t={event.t:.1f})")

    def close(self) -> None:
        """One line per report that was throttled: how many there were in all."""
        for (craft, name), n in self.counts.items():
            if n > self.burst:
                self.write(f"{craft} {name}: {n} reports in all ({n - self.burst} not printed)")
