"""The monitor core: many spacecraft, one record each, on message time.

`Monitor` takes messages (telemetry and configuration, from the bus or a recording) and returns what to
publish as message structs: estimates (every `estimate_period` of message time), events and
housekeeping. It is pure in the sense that matters: no I/O, no wall clock, deterministic; live,
accelerated and replayed runs give the same outputs for the same messages.

A configured spacecraft's record is its `CraftMonitor` (`craft`: its description, estimators, checks
and the numbering of its outputs); an id heard from without a configuration has an `UnknownCraft`;
a description from a file (--spacecraft-file) a `FileDescription`. Both tables are bounded.
The parts, one job each: `telemetry_input` (decoding, sequence tracking), `fit_window` (the baseline
and the data since the last restart), `nutmon.service.estimators` (the fits), `checks` (the event
conditions), `estimate` (the estimate message), `settings` (every threshold).
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import msgspec

from nutmon.schemas.codec import CraftPattern, MessageError, convert_as, decode_as
from nutmon.schemas.errors import InputFileError
from nutmon.schemas.events import (
    BAD_MESSAGE,
    CONFIGURATION_CHANGED,
    UNKNOWN_SPACECRAFT,
    ConfigurationValues,
    CraftValues,
    ReasonValues,
)
from nutmon.schemas.messages import Config, Estimate, EventMessage, Housekeeping, Telemetry
from nutmon.schemas.types import Spring
from nutmon.service.monitor.craft import CraftMonitor, HingeState
from nutmon.service.monitor.events import Event, report
from nutmon.service.monitor.settings import MonitorSettings
from nutmon.service.monitor.telemetry_input import decode_telemetry, parse_telemetry
from nutmon.sim.files.spacecraft_file import spacecraft_from_document
from nutmon.sim.model.spacecraft import Spacecraft

__all__ = [
    "BoundedDict",
    "CraftMonitor",
    "FileDescription",
    "HingeState",
    "Monitor",
    "MonitorSettings",
    "Outputs",
    "UnknownCraft",
    "check_telemetry",
    "decode_telemetry",
    "parse_telemetry",
]


def check_telemetry(doc: Any) -> str | None:
    """Why a decoded telemetry document is unusable (the contract's checks), or None if it is fine."""
    return parse_telemetry(doc)[1]


@dataclass
class UnknownCraft:
    """What the monitor keeps for an id heard from without a configuration: its samples so far (the
    first is reported, UNKNOWN_SPACECRAFT) and the number of its next event."""

    samples: int = 0
    event_seq: int = 0


@dataclass
class FileDescription:
    """A description from --spacecraft-file, kept whatever the bus says; whether a differing one from
    the bus was reported (once)."""

    craft: Spacecraft
    reported: bool = False


@dataclass
class Outputs:
    """What one input produced, per spacecraft: lists of (craft, message) for each output topic."""

    estimates: list[tuple[str, Estimate]] = field(default_factory=list)
    events: list[tuple[str, EventMessage]] = field(default_factory=list)
    housekeeping: list[tuple[str, Housekeeping]] = field(default_factory=list)

    def by_topic(self) -> tuple[tuple[str, list[tuple[str, Any]]], ...]:
        """(topic, items) for the three output keys nutmon/<craft>/monitor/<topic>."""
        return (("estimate", self.estimates), ("event", self.events), ("housekeeping", self.housekeeping))


# what most inputs produce: shared, so immutable (tuples)
_NOTHING = Outputs((), (), ())  # type: ignore[arg-type]


class BoundedDict(OrderedDict):
    """A dict that keeps at most `limit` entries, least recently used first out: setting or `touch`ing a
    key makes it the newest; inserting one more evicts the oldest (handed to `on_evict(key, value)`,
    e.g. to undeclare a publisher) and `evicted` counts them. State per spacecraft id must not grow with
    the ids a hostile or misconfigured publisher can invent."""

    def __init__(self, limit: int, on_evict: Callable[[Any, Any], None] | None = None) -> None:
        super().__init__()
        self.limit = max(int(limit), 1)
        self.evicted = 0
        self._on_evict = on_evict

    def __setitem__(self, key: Any, value: Any) -> None:
        if key in self:
            self.move_to_end(key)
        else:
            while len(self) >= self.limit:
                old_key, old_value = self.popitem(last=False)
                self.evicted += 1
                if self._on_evict is not None:
                    self._on_evict(old_key, old_value)
        super().__setitem__(key, value)

    def touch(self, key: Any) -> None:
        """Mark `key` as just used (the last to be evicted)."""
        if key in self:
            self.move_to_end(key)


class Monitor:
    """Many spacecraft: routes messages to per-craft monitors; reports bad input; never raises on it."""

    def __init__(
        self,
        settings: MonitorSettings | None = None,
        only: str | CraftPattern | None = None,
        on_evict: Callable[[str], None] | None = None,
    ) -> None:
        """on_evict(craft): called when a configured craft is forgotten to keep the state bounded (the
        node then releases what it holds for it)."""
        self.settings = settings or MonitorSettings()
        # the spacecraft served: an id or a pattern (a shard of a fleet), or None for all
        self.only = CraftPattern(only) if isinstance(only, str) else only
        s = self.settings
        # one record per spacecraft id, in one of two bounded tables: the least recently heard craft is
        # evicted first
        evicted = (lambda craft, _record: on_evict(craft)) if on_evict is not None else None
        self.crafts: BoundedDict = BoundedDict(s.max_crafts, on_evict=evicted)  # id -> CraftMonitor
        self.unknown: BoundedDict = BoundedDict(s.max_unknown_crafts)  # id -> UnknownCraft
        self.rejected = 0
        # ids whose description comes from a file (--spacecraft-file): the bus's configs do not replace
        # it (the hinge state comes with the telemetry)
        self.files: dict[str, FileDescription] = {}

    @property
    def evicted(self) -> int:
        """Spacecraft (configured or unknown) forgotten to keep the state bounded."""
        return self.crafts.evicted + self.unknown.evicted

    def _numbering(self, craft: str) -> CraftMonitor | UnknownCraft:
        """The record that numbers `craft`'s outputs: its monitor, or an unknown id's record."""
        record = self.crafts.get(craft)
        if record is None:
            record = self.unknown.get(craft)
            if record is None:
                record = self.unknown[craft] = UnknownCraft()
        return record

    def emit(self, out: Outputs, craft: str, events: list[Event]) -> None:
        """Number and add events of `craft` to `out` (also for events made outside the core)."""
        if not events:
            return
        record = self._numbering(craft)
        for e in events:
            out.events.append((craft, e.as_message(craft, record.event_seq)))
            record.event_seq += 1

    def bad_message(self, craft: str, t: float, reason: str) -> Outputs:
        """A message that could not even be decoded or attributed."""
        self.rejected += 1
        out = Outputs()
        self.emit(out, craft, [report(BAD_MESSAGE, t, ReasonValues(reason))])
        return out

    def configure_bytes(self, payload: bytes, craft: str) -> Outputs:
        """A config payload from the key nutmon/<craft>/config: accepted only for that craft (a config
        naming another craft on this key would replace that craft's description)."""
        try:
            config = decode_as(payload, Config)
        except MessageError as exc:
            return self.bad_message(craft, 0.0, f"config not decodable: {exc}")
        if config.craft != craft:
            return self.bad_message(
                craft, config.t, f"config names craft {config.craft!r} but came on {craft!r}'s key"
            )
        return self.configure(config)

    def configure(self, config: Config | dict[str, Any]) -> Outputs:
        """A config message (the simulator's); a dict is validated against the contract first."""
        if not isinstance(config, Config):
            craft = config.get("craft") if isinstance(config, dict) else None
            try:
                config = convert_as(config, Config)
            except MessageError as exc:
                return self.bad_message(
                    craft if isinstance(craft, str) else "unknown", 0.0, f"unusable config: {exc}"
                )
        if self.only and not self.only.matches(config.craft):
            return Outputs()
        try:
            craft = spacecraft_from_document(config.spacecraft, f"config of {config.craft}")
        except InputFileError as exc:
            return self.bad_message(config.craft, config.t, f"unusable config: {exc}")
        hinge = HingeState(config.spring, config.locked)
        pinned = self.files.get(config.craft)
        if pinned is not None:
            out = self.describe(config.craft, pinned.craft, hinge, config.t, config.sample_rate)
            if craft != pinned.craft and not pinned.reported:
                pinned.reported = True
                values = ConfigurationValues("file_description_kept")
                self.emit(out, config.craft, [report(CONFIGURATION_CHANGED, config.t, values)])
            return out
        return self.describe(config.craft, craft, hinge, config.t, config.sample_rate)

    def pin(self, craft_id: str, craft: Spacecraft) -> Outputs:
        """Take `craft_id`'s description from a file (--spacecraft-file) for good: a config from the bus
        does not replace it; one that differs is reported once."""
        self.files[craft_id] = FileDescription(craft)
        return self.describe(craft_id, craft, HingeState(Spring.LOW, False))

    def describe(
        self,
        craft_id: str,
        craft: Spacecraft,
        hinge: HingeState,
        t: float = 0.0,
        sample_rate: float | None = None,
    ) -> Outputs:
        """The description of a spacecraft (from its config, or a file): start or re-start its monitor."""
        out = Outputs()
        previous = self.crafts.get(craft_id)
        if previous is None:
            new = self.crafts[craft_id] = CraftMonitor(craft, hinge, self.settings, sample_rate)
            unknown = self.unknown.pop(craft_id, None)
            if unknown is not None:  # its events so far were numbered as an unknown id's
                new.event_seq = unknown.event_seq
            values = ConfigurationValues("received", spring=hinge.spring, locked=hinge.locked)
            self.emit(out, craft_id, [report(CONFIGURATION_CHANGED, t, values)])
        elif previous.craft != craft:
            new = self.crafts[craft_id] = CraftMonitor(craft, hinge, self.settings, sample_rate)
            new.event_seq, new.estimate_seq = previous.event_seq, previous.estimate_seq
            new.housekeeping_seq = previous.housekeeping_seq
            values = ConfigurationValues("description_changed")
            self.emit(out, craft_id, [report(CONFIGURATION_CHANGED, t, values)])
        return out

    def telemetry(self, doc: dict[str, Any] | Telemetry) -> Outputs:
        """A telemetry message, typed or a parsed document (e.g. from a test)."""
        if isinstance(doc, Telemetry):
            return self._telemetry(doc, None, doc.craft, doc.t)
        craft_id = (
            doc.get("craft") if isinstance(doc, dict) and isinstance(doc.get("craft"), str) else "unknown"
        )
        t = doc.get("t") if isinstance(doc, dict) else None
        t = float(t) if isinstance(t, int | float) and not isinstance(t, bool) and math.isfinite(t) else 0.0
        msg, problem = parse_telemetry(doc)
        return self._telemetry(msg, problem, craft_id, t)

    def telemetry_bytes(self, payload: bytes, craft: str, t_hint: float = 0.0) -> Outputs:
        """A telemetry payload from the key nutmon/<craft>/telemetry (decoded and validated in one pass)."""
        # a configured craft's id was validated with its configuration, and the message must equal it
        msg, problem = decode_telemetry(payload, craft in self.crafts and craft not in self.files)
        if msg is not None and msg.craft != craft:
            msg, problem = None, f"message names craft {msg.craft!r} but came on {craft!r}'s key"
        return self._telemetry(msg, problem, craft, msg.t if msg else t_hint)

    def _telemetry(self, msg: Telemetry | None, problem: str | None, craft_id: str, t: float) -> Outputs:
        if self.only and not self.only.matches(craft_id):
            return _NOTHING
        if msg is None:
            if craft_id in self.crafts:
                self.crafts[craft_id].counters.rejected += 1
            return self.bad_message(craft_id, t, f"telemetry rejected: {problem}")
        monitor = self.crafts.get(craft_id)
        if monitor is None:
            unknown = self.unknown.get(craft_id)
            if unknown is None:
                unknown = self.unknown[craft_id] = UnknownCraft()
            else:
                self.unknown.touch(craft_id)
            unknown.samples += 1
            if unknown.samples > 1:
                return _NOTHING
            out = Outputs()
            self.emit(out, craft_id, [report(UNKNOWN_SPACECRAFT, t, CraftValues(craft_id))])
            return out
        # the least recently heard is evicted first (move_to_end directly: this runs on every sample)
        self.crafts.move_to_end(craft_id)
        estimates, events = monitor.ingest(msg)
        housekeeping = monitor.housekeeping_due(t)
        if not (estimates or events or housekeeping):
            return _NOTHING  # most samples
        out = Outputs()
        self.emit(out, craft_id, events)
        for est in estimates:
            out.estimates.append((craft_id, _numbered(est, craft_id, monitor.estimate_seq)))
            monitor.estimate_seq += 1
        if housekeeping:
            hk = monitor.housekeeping(t)
            out.housekeeping.append((craft_id, _numbered(hk, craft_id, monitor.housekeeping_seq)))
            monitor.housekeeping_seq += 1
        return out


def _numbered(msg: Any, craft: str, seq: int) -> Any:
    return msgspec.structs.replace(msg, craft=craft, seq=seq)
