"""The monitor node: subscribes to telemetry and configuration on Zenoh, publishes estimates, events and
housekeeping. A shell over `nutmon.service.monitor.Monitor` (decode -> core -> encode), with the fleet
admission of `admission` between the bus and the core.

Keys: in  nutmon/<pattern>/telemetry, nutmon/<pattern>/config (advanced subscribers: what is missed is
          recovered from the publishers' caches, and the recent past taken at start), and an
          asynchronous query of nutmon/<craft>/config for a craft seen without one;
      out nutmon/<craft>/monitor/estimate, .../event, .../housekeeping (advanced publishers, DROP:
          a stopped subscriber never stalls the monitor);
          liveliness nutmon/<craft>/alive/monitor for every craft served.
What the node keeps for a craft the core serves is one `CraftLink` (its token, its three output
publishers, when it last heard from it, its staleness condition), released when the core forgets the
craft. The only wall-clock logic is TELEMETRY_STALE (no telemetry for `stale_after` wall seconds), the
meeting budget and the deadlines of config queries. Every table keyed by craft id is bounded.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import msgspec
import zenoh

from nutmon.schemas import codec
from nutmon.schemas.bus import (
    HISTORY_AGE,
    CacheHistory,
    DeclaredKeys,
    node_alive_key,
    reliable_publisher,
    reliable_subscriber,
    run_node_until_signal,
)
from nutmon.schemas.codec import CraftPattern
from nutmon.schemas.events import TELEMETRY_STALE, StaleValues
from nutmon.schemas.messages import EventMessage, Housekeeping, ProcessStats
from nutmon.service.monitor import BoundedDict, Monitor, MonitorSettings, Outputs
from nutmon.service.monitor.events import Condition, EventLog
from nutmon.service.nodes.admission import Admission
from nutmon.service.recording.offline import StaticDescription

__all__ = ["OUTPUT_CACHE_S", "ConfigQuestions", "CraftLink", "MonitorNode", "NodeCounters", "run_monitor"]

_BATCH = 4096  # messages taken from the channel per loop turn
_BATCH_MEETING = 512  # the same while craft wait to be met: meeting gets a fair share of the loop
_CHANNEL = 1 << 12  # FIFO depth: a full channel holds the sender back (bounded memory: a queued sample keeps
# its receive buffer alive, a batch's worth when samples come one per batch, so the depth bounds the memory);
# the simulator's samples held back are recovered from its cache (advanced pub/sub), never lost
_CONFIG_QUERY_EVERY = 5.0  # wall s between config queries for a craft with no configuration
_QUERY_TIMEOUT = 1.0  # wall s a config query may take; its replies are collected by the loop, never waited
_HOLD_SAMPLES = 8192  # telemetry samples held per craft while its config is asked for (a few MB)
# Meeting a craft (its config, its outputs' declarations: three advanced publishers and a token, each
# costing O(declared) in Zenoh, and its first sample's predictions) is done a slice per loop turn, so a
# fleet met at once never leaves the telemetry channel unread: a channel not read holds its publishers back
# (BLOCK), and Zenoh closes a link blocked for `wait_before_close` (5 s), losing what was in it. The
# samples of a craft being met wait in order in the node (held), not in the channel.
_MEET_BUDGET = 0.005  # wall s of meeting work per loop turn (at least one craft a turn)
_HOLD_TOTAL = 1 << 17  # samples held over every craft being met (tens of MB); beyond, the oldest is met now
_MAX_PENDING_QUERIES = 16  # config queries in flight at once; more unknown craft wait for a free slot
_STALE_CHECK_EVERY = 0.25  # wall s between staleness checks (a pass over every craft)
# wall s an idle loop waits before it looks at the channel again: short while telemetry flows (a sample
# waits at most that long: the latency to its estimate), long once the bus has been quiet for a while
_POLL_ACTIVE, _POLL_IDLE, _ACTIVE_FOR = 0.0002, 0.005, 1.0
# message s of outputs each output publisher keeps for recovery (a paused recorder or viewer gets them
# back): per estimate and event key span/estimate_period samples, per housekeeping key span/its period.
# The caches are a large share of a fleet's memory (an estimate is the largest message on the bus); a
# recorder paused longer loses outputs the monitor recomputes from the recording anyway
OUTPUT_CACHE_S = 32.0
_MIN_CACHE = 4  # samples per key, whatever the span
_CONFIG_HISTORY_AGE = 1e9  # wall s: any cached configuration
_MAX_ROUTES = 4 * 4096  # keys whose route is remembered


TOPICS = ("estimate", "event", "housekeeping")


@dataclass
class NodeCounters:
    received: int = 0
    decode_errors: int = 0
    published: int = 0
    longest_meeting: float = 0.0  # wall s: the longest a loop turn spent meeting new craft
    most_met_in_a_turn: int = 0  # the most craft met in one loop turn
    wildcard_keys: int = 0  # samples put on a key expression with wildcards, not a craft's literal key


@dataclass
class CraftLink:
    """What the node holds on the bus for one craft the core serves."""

    token: Any  # zenoh.LivelinessToken: nutmon/<craft>/alive/monitor
    publishers: dict[str, Any] = field(default_factory=dict)  # topic -> advanced publisher
    last_wall: float | None = None  # wall s of its last telemetry
    stale: Condition = field(default_factory=lambda: Condition(TELEMETRY_STALE))

    def close(self) -> None:
        self.token.undeclare()
        for pub in self.publishers.values():
            pub.undeclare()
        self.publishers.clear()


class ConfigQuestions:
    """The configuration queries of craft seen without one: asynchronous (the loop collects the replies,
    so a queryable that never answers costs nothing), at most _MAX_PENDING_QUERIES in flight, a craft
    asked at most every _CONFIG_QUERY_EVERY wall s."""

    def __init__(self, session: zenoh.Session, max_crafts: int) -> None:
        self.session = session
        self.asked = BoundedDict(max_crafts)  # craft -> wall s of its last question
        self.pending: list[tuple[str, float, Any]] = []  # (craft, deadline, replies)

    def ask(self, craft: str) -> bool:
        """Ask for the configuration of `craft` unless asked lately or too many are in flight (then it is
        asked again on a later sample); True while a question about it is in flight."""
        now = time.monotonic()
        if (
            now - self.asked.get(craft, -1e9) >= _CONFIG_QUERY_EVERY
            and len(self.pending) < _MAX_PENDING_QUERIES
        ):
            self.asked[craft] = now
            replies = self.session.get(
                codec.config_key(craft), zenoh.handlers.FifoChannel(8), timeout=_QUERY_TIMEOUT
            )
            self.pending.append((craft, now + _QUERY_TIMEOUT + 0.5, replies))
        return any(c == craft for c, _, _ in self.pending)

    def collect(self, offer: Callable[[bytes, str], None], answered: Callable[[str], bool]) -> list[str]:
        """Hand every reply that came to `offer(payload, craft)`; drop the questions that are over (done,
        past their deadline, or `answered(craft)`); the crafts given up without an answer."""
        if not self.pending:
            return []
        now = time.monotonic()
        still, over = [], []
        for craft, deadline, replies in self.pending:
            done = False
            try:
                while (reply := replies.try_recv()) is not None:
                    if reply.ok is not None:
                        offer(reply.ok.payload.to_bytes(), craft)
            except zenoh.ZError:  # "empty and closed": the query is over
                done = True
            if not done and now < deadline and not answered(craft):
                still.append((craft, deadline, replies))
            elif not answered(craft):
                over.append(craft)
        self.pending = still
        return over


class MonitorNode:
    def __init__(
        self,
        session: zenoh.Session,
        settings: MonitorSettings | None = None,
        only: str | CraftPattern | None = None,
        static_descriptions: list[StaticDescription] | None = None,
        log: Callable[[str], None] | None = None,
        output_cache: float = OUTPUT_CACHE_S,
        history_age: float | None = HISTORY_AGE,
        before_loop: Callable[[Callable[[], bool]], None] | None = None,
    ) -> None:
        """`before_loop(stopping)` runs once the node is ready (subscribed, its token declared) and before
        its loop; what arrives meanwhile waits in the channels; `stopping()` says a stop was asked."""
        self.session = session
        self._before_loop = before_loop
        self._evicted: list[str] = []  # craft the core forgot, to release after its call
        self.monitor = Monitor(settings, only, on_evict=self._evicted.append)
        self.only = self.monitor.only
        self.counters = NodeCounters()
        settings = self.monitor.settings
        # samples each output publisher keeps: `output_cache` message s of its topic
        periods = (settings.estimate_period, settings.estimate_period, settings.housekeeping_period)
        # events: at most about one an estimate, beyond a restart
        self._cache_samples = {
            topic: max(_MIN_CACHE, math.ceil(output_cache / period))
            for topic, period in zip(TOPICS, periods, strict=True)
        }
        self.history_age = history_age  # wall s of the past taken from the simulators' caches at start
        self._stop = threading.Event()
        self._log = log or (lambda m: None)
        self._event_log = EventLog(self._log)  # a flood of one report is counted, not printed line by line
        # one record per craft served (bounded like the core's crafts; released with them)
        self._links: BoundedDict = BoundedDict(settings.max_crafts, on_evict=lambda _c, link: link.close())
        # the telemetry keys of the craft served or waiting, declared: Zenoh then routes their samples in
        # constant time, not by matching each against every per-craft declaration (see DeclaredKeys)
        self.keys = DeclaredKeys(session, settings.max_crafts)
        # key -> (craft, "config" | "telemetry", or None for a key outside this shard): a key's route is
        # worked out once, not on every message (cleared when it reaches _MAX_ROUTES: ids are unbounded)
        self._routes: dict[str, tuple[str, str | None]] = {}
        self.questions = ConfigQuestions(session, settings.max_unknown_crafts)
        self.admission = Admission(
            settings.max_crafts,
            _HOLD_SAMPLES,
            _HOLD_TOTAL,
            _MEET_BUDGET,
            meet=self._meet,
            deliver=self._telemetry,
            started=lambda craft: self.monitor.crafts[craft].baseline is not None,
            forget=lambda craft: self.keys.forget(codec.telemetry_key(craft)),
        )
        self._next_stale_check = 0.0
        self._configs: Any = None  # the config channel, once `run` declared it
        self._static = static_descriptions or []
        self._start = time.monotonic()
        self._rejected_seen = 0  # the monitor's count of rejected messages already counted here

    def stop(self) -> None:
        self._stop.set()

    def _link(self, craft: str) -> CraftLink | None:
        """The craft's link, made when the core first serves it (None for a craft it does not serve)."""
        link = self._links.get(craft)
        if link is None and craft in self.monitor.crafts:
            token = self.session.liveliness().declare_token(codec.alive_key(craft, "monitor"))
            link = self._links[craft] = CraftLink(token)
        return link

    def _publisher(self, link: CraftLink, craft: str, topic: str) -> Any:
        pub = link.publishers.get(topic)
        if pub is None:
            # never wait for a stopped subscriber; a recorder or viewer that was paused recovers from the
            # cache (no heartbeat: a gap is seen at the next output, which comes every estimate period)
            key = codec.monitor_key(craft, topic)
            pub = link.publishers[topic] = reliable_publisher(
                self.session, key, self._cache_samples[topic], heartbeat=None
            )
        return pub

    def _publish(self, out: Outputs) -> None:
        if not (out.estimates or out.events or out.housekeeping):
            return  # most samples produce nothing
        for topic, items in out.by_topic():
            for craft, msg in items:
                if isinstance(msg, Housekeeping):
                    process = ProcessStats(
                        time.monotonic() - self._start,
                        self.counters.decode_errors,
                        len(self.monitor.crafts),
                        self.monitor.evicted,
                    )
                    msg = msgspec.structs.replace(msg, process=process)
                data = codec.encode_fast(msg)
                link = self._link(craft)
                if link is not None:
                    self._publisher(link, craft, topic).put(data)
                else:  # an id without a configuration (a report, once): no publisher, no cache for it
                    key = codec.monitor_key(craft, topic)
                    self.session.put(key, data, congestion_control=zenoh.CongestionControl.DROP)
                self.counters.published += 1
                if isinstance(msg, EventMessage):
                    self._event_log(msg)

    def _release_evicted(self) -> None:
        """Release what the node holds for craft the core has just forgotten (after its call)."""
        while self._evicted:
            craft = self._evicted.pop()
            link = self._links.pop(craft, None)
            if link is not None:
                link.close()
            self.keys.forget(codec.telemetry_key(craft))
            self.admission.drop(craft)  # reported as unknown by the core, as any sample of an evicted craft

    def _collect_replies(self) -> None:
        """The configurations the questions got (offered as any other), and for each question given up
        its craft's held telemetry to the core (an unknown spacecraft)."""
        over = self.questions.collect(self._offer_config, lambda craft: craft in self.monitor.crafts)
        for craft in over:
            if craft not in self.admission.waiting:
                self.admission.release(craft)

    def _count_rejected(self) -> None:
        """Add the messages the core rejected since the last look to the node's decode errors."""
        self.counters.decode_errors += self.monitor.rejected - self._rejected_seen
        self._rejected_seen = self.monitor.rejected

    def _handle_config(self, payload: bytes, craft: str) -> None:
        out = self.monitor.configure_bytes(payload, craft)
        self._release_evicted()
        self._count_rejected()
        self._publish(out)
        if self._link(craft) is not None:  # configured: its held telemetry, in order
            self.admission.release(craft)

    def _meet(self, craft: str, configs: list[bytes]) -> bool:
        """Meet a craft (Admission's turn): its configurations, then its outputs declared, not on the
        sample path. True if the core now serves it."""
        for payload in configs:
            self._handle_config(payload, craft)
        link = self._link(craft)
        if link is None:
            return False
        self.keys.declare(codec.telemetry_key(craft))
        for topic in TOPICS:
            self._publisher(link, craft, topic)
        return True

    def _route(self, key: str) -> tuple[str, str | None]:
        """(craft, "config" | "telemetry") for a key of this node's subscriptions, kind None if the craft
        is not this shard's."""
        parts = key.split("/")
        craft = parts[1] if len(parts) > 2 else "unknown"
        kind = "config" if parts[-1] == "config" else "telemetry"
        if "*" in key or "$" in key:
            # a put on nutmon/*/telemetry reaches every subscriber that intersects it: no craft's message
            self.counters.wildcard_keys += 1
            return craft, None
        if len(self._routes) >= _MAX_ROUTES:
            self._routes.clear()
        route = self._routes[key] = (craft, kind if not self.only or self.only.matches(craft) else None)
        return route

    def process(self, key: str, payload: bytes) -> None:
        """One message from the bus (or a test)."""
        self.counters.received += 1
        craft, kind = self._routes.get(key) or self._route(key)
        if kind is None:
            return
        if kind == "config":
            self._offer_config(payload, craft)
            return
        if self.admission.hold(craft, payload):  # being met: it waits its turn, in order
            return
        if craft not in self.monitor.crafts:
            # configs and telemetry come on two channels: a config that arrived before this sample (and
            # is still waiting on its channel) must be taken first, or the sample is dropped as unknown
            self._drain_configs()
            if craft not in self.monitor.crafts and self.questions.ask(craft):
                # held while its configuration is asked for: a restarted monitor's history from the
                # simulator's cache arrives on the telemetry channel before the configuration
                self.admission.hold_asked(craft, payload)
                return
        self._telemetry(craft, payload)

    def _telemetry(self, craft: str, payload: bytes) -> None:
        # the path of every sample: no call that most samples do not need
        known = self.monitor.crafts.get(craft)
        out = self.monitor.telemetry_bytes(payload, craft, (known.last_t or 0.0) if known else 0.0)
        if self.monitor.rejected != self._rejected_seen:
            self._count_rejected()
        if out.estimates or out.events or out.housekeeping:
            self._publish(out)
        if known is not None:  # telemetry never configures a craft: known before is known after
            link = self._links.get(craft) or self._link(craft)
            link.last_wall = time.monotonic()  # type: ignore[union-attr]

    def _drain_configs(self) -> None:
        """Take every configuration waiting on its channel (a new craft's waits its turn to be met)."""
        if self._configs is None:
            return
        while (c := self._configs.try_recv()) is not None:
            self._offer_config(c.payload.to_bytes(), str(c.key_expr).split("/")[1])

    def _offer_config(self, payload: bytes, craft: str) -> None:
        """A configuration: handled now for a craft already served (cheap, and in order with its
        telemetry), queued to be met for a new one."""
        if craft in self.monitor.crafts and craft not in self.admission.waiting:
            self._handle_config(payload, craft)
        elif self.admission.offer_config(craft, payload):
            # its telemetry routed in constant time from now, not once met: a fleet's samples waiting to
            # be met would otherwise cost Zenoh's receive thread O(declarations) each (see DeclaredKeys)
            self.keys.declare(codec.telemetry_key(craft))

    def _check_stale(self) -> None:
        now = time.monotonic()
        if now < self._next_stale_check:
            return  # a pass over every craft: a few times a second, not every loop turn
        self._next_stale_check = now + _STALE_CHECK_EVERY
        limit = self.monitor.settings.stale_after
        for craft, link in self._links.items():
            if link.last_wall is None:
                continue
            silent = now - link.last_wall
            known = self.monitor.crafts.get(craft)
            e = link.stale.update(
                (known.last_t or 0.0) if known is not None else 0.0,
                silent > limit,
                lambda silent=silent: StaleValues(silent, limit),
            )
            if e:
                out = Outputs()
                self.monitor.emit(out, craft, [e])
                self._publish(out)

    def run(self) -> NodeCounters:
        s = self.session
        # what a pause or a full channel made us miss comes back from the publishers' caches, and at a
        # (re)start the recent past too: the window resumes instead of a fresh convergence
        # only the shard's keys come: Zenoh routes by the pattern (nutmon/fleet-a-$*/telemetry)
        chunk = self.only.chunk if self.only else "*"
        telemetry = codec.key(chunk, "telemetry")
        sub = reliable_subscriber(s, telemetry, _CHANNEL, None)
        # the recent past, fetched by the node itself (zenoh-ext's history query is not reliable: see
        # CacheHistory); the live samples wait in the channel until it is in
        history = CacheHistory(s, telemetry, self.history_age) if self.history_age else None
        # the configuration in effect, however old (its cache holds only the last few)
        cfg = reliable_subscriber(s, codec.key(chunk, "config"), 1024, _CONFIG_HISTORY_AGE)
        self._configs = cfg
        node_token = s.liveliness().declare_token(node_alive_key("monitor"))
        if self._before_loop is not None:
            self._before_loop(self._stop.is_set)
        for craft_id, craft in self._static:
            self._publish(self.monitor.pin(craft_id, craft))
            self._link(craft_id)
        last_busy = -math.inf  # wall s: when the loop last took a message
        c = self.counters
        try:
            while not self._stop.is_set():
                busy = False
                turn = time.monotonic()
                self.admission.start_turn()
                self._drain_configs()
                self.admission.meet_some(at_least_one=True)
                c.longest_meeting = max(c.longest_meeting, time.monotonic() - turn)
                c.most_met_in_a_turn = self.admission.most_met_in_a_turn
                if history is not None and not history.done:
                    past = history.poll()
                    if past is None:  # still coming: the live samples wait
                        self._collect_replies()
                        self._stop.wait(0.005)
                        continue
                    for sample in past:
                        self.process(str(sample.key_expr), sample.payload.to_bytes())
                for _ in range(_BATCH_MEETING if self.admission.busy else _BATCH):
                    sample = sub.try_recv()
                    if sample is None or self._stop.is_set():  # a stop is honoured within one message
                        break
                    busy = True
                    key, payload = str(sample.key_expr), sample.payload.to_bytes()
                    if history is not None and history.gating and history.repeat(key, payload):
                        continue  # the history gave it already
                    self.process(key, payload)
                self._collect_replies()
                self._check_stale()
                if busy or self.admission.busy:  # craft still to meet: no pause
                    last_busy = time.monotonic()
                else:
                    quiet = time.monotonic() - last_busy > _ACTIVE_FOR
                    self._stop.wait(_POLL_IDLE if quiet else _POLL_ACTIVE)
        finally:
            self._event_log.close()  # how many of each throttled report there were
            node_token.undeclare()
            for link in self._links.values():
                link.close()
            self._links.clear()
            self.keys.close()
            sub.undeclare()
            cfg.undeclare()
        return self.counters


def run_monitor(
    session_config: zenoh.Config, node_kwargs: dict, log: Callable[[str], None] = print
) -> NodeCounters:
    """Open a session and run the monitor until SIGINT/SIGTERM."""
    return run_node_until_signal(session_config, lambda session: MonitorNode(session, log=log, **node_kwargs))
