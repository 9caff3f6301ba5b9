"""The monitor node: subscribes to telemetry and configuration on Zenoh, publishes estimates, events and
housekeeping. A thin shell over `nutmon.service.monitor.Monitor` (decode -> core -> encode).

Keys: in  nutmon/<pattern>/telemetry, nutmon/<pattern>/config (advanced subscribers: what is missed is
          recovered from the publishers' caches, and the recent past taken at start), and an
          asynchronous query of nutmon/<craft>/config for a craft seen without one;
      out nutmon/<craft>/monitor/estimate, .../event, .../housekeeping (advanced publishers, DROP:
          a stopped subscriber never stalls the monitor);
          liveliness nutmon/<craft>/alive/monitor for every craft served.
The only wall-clock logic is TELEMETRY_STALE (no telemetry for `stale_after` wall seconds) and the
deadlines of config queries. Every table keyed by craft id is bounded (`BoundedDict`).
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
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
from nutmon.schemas.messages import EventMessage, Housekeeping, ProcessStats
from nutmon.service.monitor import BoundedDict, Monitor, MonitorSettings, Outputs
from nutmon.service.monitor.events import Condition, StaleValues, event_line
from nutmon.service.recording.offline import StaticDescription

_BATCH = 4096  # messages taken from the channel per loop turn
_BATCH_MEETING = 512  # the same while craft wait to be met: meeting gets a fair share of the loop
_CHANNEL = 1 << 12  # FIFO depth: a full channel holds the sender back (bounded memory: a queued sample keeps
# its receive buffer alive, ~8.5 KB when samples come one per batch (measured), so 4,096 are ~35 MB at most);
# the simulator's samples held back are recovered from its cache (advanced pub/sub), never lost
_CONFIG_QUERY_EVERY = 5.0  # wall s between config queries for a craft with no configuration
_QUERY_TIMEOUT = 1.0  # wall s a config query may take; its replies are collected by the loop, never waited
_HOLD_SAMPLES = 8192  # telemetry samples held per craft while its config is asked for (~3 MB)
# Meeting a craft (its config, its outputs' declarations: three advanced publishers and a token, each
# costing O(declared) in Zenoh, and its first sample's predictions) is done a slice per loop turn, so a
# fleet met at once never leaves the telemetry channel unread: a channel not read holds its publishers back
# (BLOCK), and Zenoh closes a link blocked for `wait_before_close` (5 s), losing what was in it. The
# samples of a craft being met wait in order in the node (held), not in the channel.
_MEET_BUDGET = 0.005  # wall s of meeting work per loop turn (at least one craft a turn)
_HOLD_TOTAL = 1 << 17  # samples held over every craft being met (~30 MB); beyond, the oldest is met now
_MAX_PENDING_QUERIES = 16  # config queries in flight at once; more unknown craft wait for a free slot
_STALE_CHECK_EVERY = 0.25  # wall s between staleness checks (a pass over every craft)
# wall s an idle loop waits before it looks at the channel again: short while telemetry flows (a sample
# waits at most that long: the latency to its estimate), long once the bus has been quiet for a while
_POLL_ACTIVE, _POLL_IDLE, _ACTIVE_FOR = 0.0002, 0.005, 1.0
# message s of outputs each output publisher keeps for recovery (a paused recorder or viewer gets them
# back): per estimate and event key span/estimate_period samples, per housekeeping key span/its period.
# The caches are a large share of a fleet's memory (an estimate is ~1.2 KB on the bus): 32 s is ~0.05 MB a
# craft; a recorder paused longer loses outputs the monitor recomputes from the recording anyway
OUTPUT_CACHE_S = 32.0
_MIN_CACHE = 4  # samples per key, whatever the span
_CONFIG_HISTORY_AGE = 1e9  # wall s: any cached configuration
_MAX_PUBLISHERS = 4 * 4096  # declared publishers kept (3 output keys per craft); the oldest undeclared
_MAX_ROUTES = 4 * 4096  # keys whose route is remembered


@dataclass
class NodeCounters:
    received: int = 0
    decode_errors: int = 0
    published: int = 0
    longest_meeting: float = 0.0  # wall s: the longest a loop turn spent meeting new craft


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
        self.monitor = Monitor(settings, only)
        self.only = self.monitor.only
        self.counters = NodeCounters()
        settings = self.monitor.settings
        # samples each output publisher keeps: `output_cache` message s of its topic
        self._cache_samples = {
            topic: max(_MIN_CACHE, math.ceil(output_cache / period))
            for topic, period in (
                ("estimate", settings.estimate_period),
                ("event", settings.estimate_period),  # at most about one an estimate, beyond a restart
                ("housekeeping", settings.housekeeping_period),
            )
        }
        self.history_age = history_age  # wall s of the past taken from the simulators' caches at start
        self._stop = threading.Event()
        self._log = log or (lambda m: None)
        # key -> publisher; the least recently used is undeclared when one more is needed
        self._pubs = BoundedDict(_MAX_PUBLISHERS, on_evict=lambda _key, pub: pub.undeclare())
        self._tokens: dict[str, zenoh.LivelinessToken] = {}  # pruned with the monitor's crafts
        # the telemetry keys of the craft served, declared: Zenoh then routes their samples in constant
        # time, not by matching each against every per-craft declaration (see DeclaredKeys)
        self._keys = DeclaredKeys(session, self.monitor.settings.max_crafts)
        # craft -> wall s of its last telemetry: only craft the core serves, pruned with its evictions
        self._last_wall: dict[str, float] = {}
        self._stale: dict[str, Condition] = {}  # pruned with _last_wall
        # key -> (craft, "config" | "telemetry", or None for a key outside this shard): a key's route is
        # worked out once, not on every message (cleared when it reaches _MAX_ROUTES: ids are unbounded)
        self._routes: dict[str, tuple[str, str | None]] = {}
        self._queried = BoundedDict(self.monitor.settings.max_unknown_crafts)  # craft -> wall s of query
        self._pending: list[tuple[str, float, zenoh.Handler]] = []  # (craft, deadline, replies)
        self._held: dict[str, deque[bytes]] = {}  # telemetry of a craft being met or asked for, in order
        self._held_count = 0  # samples in _held
        # craft -> its configs, in order: new craft waiting to be met (bounded like the core's crafts)
        self._meeting: BoundedDict = BoundedDict(self.monitor.settings.max_crafts, on_evict=self._forget)
        # craft met (configured, outputs declared) whose first sample, the costly one (its predictions),
        # has not been taken: one that arrives when the turn's meeting budget is spent is held
        self._greeting: dict[str, None] = {}
        self._greeted: dict[str, None] = {}  # those of _greeting with held samples, oldest first
        self._meet_deadline = math.inf  # the loop sets one per turn; outside it (a test) meeting is at once
        self._next_stale_check = 0.0
        self._configs: Any = None  # the config channel, once `run` declared it
        self._static = static_descriptions or []
        self._start = time.monotonic()
        self._rejected_seen = 0  # the monitor's count of rejected messages already counted here

    def stop(self) -> None:
        self._stop.set()

    def _publisher(self, key: str, topic: str) -> zenoh.Publisher:
        pub = self._pubs.get(key)
        if pub is None:
            # never wait for a stopped subscriber; a recorder or viewer that was paused recovers from the
            # cache (no heartbeat: a gap is seen at the next output, which comes every estimate period)
            pub = reliable_publisher(self.session, key, self._cache_samples[topic], heartbeat=None)
            self._pubs[key] = pub
        else:
            self._pubs.touch(key)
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
                key, data = codec.monitor_key(craft, topic), codec.encode_fast(msg)
                if craft in self.monitor.crafts:
                    self._publisher(key, topic).put(data)
                else:  # an id without a configuration (a report, once): no publisher, no cache for it
                    self.session.put(key, data, congestion_control=zenoh.CongestionControl.DROP)
                self.counters.published += 1
                if isinstance(msg, EventMessage):
                    self._log(event_line(msg))

    def _serve(self, craft: str) -> None:
        if craft not in self._tokens and craft in self.monitor.crafts:
            self._tokens[craft] = self.session.liveliness().declare_token(codec.alive_key(craft, "monitor"))

    def _query_config(self, craft: str) -> None:
        """Ask the bus for the configuration of a craft seen without one. Asynchronous: the replies are
        collected by `_collect_replies` in the loop, so a queryable that never answers costs nothing."""
        now = time.monotonic()
        if now - self._queried.get(craft, -1e9) < _CONFIG_QUERY_EVERY:
            return
        if len(self._pending) >= _MAX_PENDING_QUERIES:
            return  # asked again on a later sample, once a slot is free
        self._queried[craft] = now
        replies = self.session.get(
            codec.config_key(craft), zenoh.handlers.FifoChannel(8), timeout=_QUERY_TIMEOUT
        )
        self._pending.append((craft, now + _QUERY_TIMEOUT + 0.5, replies))

    def _collect_replies(self) -> None:
        """Configs that arrived for pending queries; queries past their time are dropped."""
        if not self._pending:
            return
        now = time.monotonic()
        still, over = [], []
        for craft, deadline, replies in self._pending:
            done = False
            try:
                while (reply := replies.try_recv()) is not None:
                    if reply.ok is not None:
                        self._offer_config(reply.ok.payload.to_bytes(), craft)
            except zenoh.ZError:  # "empty and closed": the query is over
                done = True
            if not done and now < deadline and craft not in self.monitor.crafts:
                still.append((craft, deadline, replies))
            elif craft not in self.monitor.crafts and craft not in self._meeting:
                over.append(craft)
        self._pending = still
        for craft in over:
            self._release(craft)

    def _count_rejected(self) -> None:
        """Add the messages the core rejected since the last look to the node's decode errors."""
        self.counters.decode_errors += self.monitor.rejected - self._rejected_seen
        self._rejected_seen = self.monitor.rejected

    def _handle_config(self, payload: bytes, craft_hint: str) -> None:
        out = self.monitor.configure_bytes(payload, craft_hint)
        self._count_rejected()
        self._publish(out)
        self._serve(craft_hint)
        if craft_hint in self.monitor.crafts:
            self._release(craft_hint)

    def _hold(self, craft: str, payload: bytes) -> bool:
        """Keep telemetry of a craft whose configuration is being asked for (True), to be estimated
        when it comes: a restarted monitor's history from the simulator's cache arrives on the telemetry
        channel before the configuration on its own. Bounded: `_HOLD_SAMPLES` per craft (the newest),
        and only for the craft with a query in flight."""
        self._query_config(craft)
        if not any(c == craft for c, _, _ in self._pending):
            return False
        held = self._held.get(craft)
        if held is None:
            held = self._held[craft] = deque(maxlen=_HOLD_SAMPLES)
        n = len(held)
        held.append(payload)
        self._held_count += len(held) - n  # a full one drops its oldest
        return True

    def _release(self, craft: str) -> None:
        """The held telemetry of `craft`, in order: estimated now that it has a configuration, or
        handed to the core (an unknown spacecraft, reported once) when the question went unanswered."""
        held = self._held.pop(craft, ())
        self._held_count -= len(held)
        for payload in held:
            self._telemetry(craft, payload)

    def _route(self, key: str) -> tuple[str, str | None]:
        """(craft, "config" | "telemetry") for a key of this node's subscriptions, kind None if the craft
        is not this shard's."""
        parts = key.split("/")
        craft = parts[1] if len(parts) > 2 else "unknown"
        kind = "config" if parts[-1] == "config" else "telemetry"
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
        if craft in self._meeting:  # its configuration waits for its turn: the sample waits with it
            self._hold_for_meeting(craft, payload)
            return
        if craft in self._greeting:  # met: its first sample, within a turn's budget, behind any held
            if craft in self._held or time.monotonic() >= self._meet_deadline:
                self._hold_for_meeting(craft, payload)
                return
            del self._greeting[craft]
        if craft not in self.monitor.crafts:
            # configs and telemetry come on two channels: a config that arrived before this sample (and
            # is still waiting on its channel) must be taken first, or the sample is dropped as unknown
            self._drain_configs()
            if craft not in self.monitor.crafts and self._hold(craft, payload):
                return
        self._telemetry(craft, payload)

    def _telemetry(self, craft: str, payload: bytes) -> None:
        # the path of every sample: no call that most samples do not need
        crafts = self.monitor.crafts
        known = crafts.get(craft)
        out = self.monitor.telemetry_bytes(payload, craft, (known.last_t or 0.0) if known else 0.0)
        if self.monitor.rejected != self._rejected_seen:
            self._count_rejected()
        if out.estimates or out.events or out.housekeeping:
            self._publish(out)
        if known is not None:  # telemetry never configures a craft: known before is known after
            if craft not in self._tokens:
                self._serve(craft)
            self._last_wall[craft] = time.monotonic()

    def _drain_configs(self) -> None:
        """Take every configuration waiting on its channel (a new craft's waits its turn to be met)."""
        if self._configs is None:
            return
        while (c := self._configs.try_recv()) is not None:
            self._offer_config(c.payload.to_bytes(), str(c.key_expr).split("/")[1])

    def _offer_config(self, payload: bytes, craft: str) -> None:
        """A configuration: handled now for a craft already served (cheap, and in order with its
        telemetry), queued to be met for a new one (see `_meet`)."""
        if craft in self.monitor.crafts and craft not in self._meeting:
            self._handle_config(payload, craft)
            return
        configs = self._meeting.get(craft)
        if configs is None:
            configs = self._meeting[craft] = []
            # its telemetry routed in constant time from now, not once met: a fleet's samples waiting to
            # be met would otherwise cost Zenoh's receive thread O(declarations) each (see DeclaredKeys)
            self._keys.declare(codec.telemetry_key(craft))
        configs.append(payload)
        self._meet()

    def _meet(self, at_least_one: bool = False) -> None:
        """Meet craft waiting in `_meeting` (configure, declare outputs) and take the held first samples
        of craft met, oldest first, until the turn's budget is spent (one at least, if asked: progress
        whatever a turn costs)."""
        while self._meeting or self._greeted:
            if not at_least_one and time.monotonic() >= self._meet_deadline:
                return
            at_least_one = False
            if self._greeted:  # held first samples first: they hold memory
                craft = next(iter(self._greeted))
                del self._greeted[craft]
                self._greeting.pop(craft, None)
                self._release(craft)
                continue
            craft, configs = self._meeting.popitem(last=False)
            for payload in configs:
                self._handle_config(payload, craft)  # takes its held samples once configured
            known = self.monitor.crafts.get(craft)
            if known is not None:
                self._declare_outputs(craft)
                if known.baseline is None:  # no sample yet: its first waits for a turn's budget
                    self._greeting[craft] = None
            else:  # not configured (a bad config): its samples go to the core, reported as unknown
                self._keys.forget(codec.telemetry_key(craft))
                self._release(craft)

    def _declare_outputs(self, craft: str) -> None:
        """Declare a craft's output publishers, liveliness token and telemetry key at meeting, not on the
        sample path."""
        self._serve(craft)
        self._keys.declare(codec.telemetry_key(craft))
        for topic in self._cache_samples:
            self._publisher(codec.monitor_key(craft, topic), topic)

    def _hold_for_meeting(self, craft: str, payload: bytes) -> None:
        """Keep a sample of a craft being met, in order; never dropped: past `_HOLD_SAMPLES` for one craft
        or `_HOLD_TOTAL` for all, the oldest craft being met is met now, whatever the budget."""
        held = self._held.get(craft)
        if held is None:
            held = self._held[craft] = deque()
        n = len(held)
        held.append(payload)
        self._held_count += len(held) - n  # one, unless a query's bounded hold dropped its oldest
        if craft in self._greeting:
            self._greeted[craft] = None
        if len(held) >= _HOLD_SAMPLES or self._held_count >= _HOLD_TOTAL:
            deadline, self._meet_deadline = self._meet_deadline, -math.inf
            self._meet(at_least_one=True)
            self._meet_deadline = deadline

    def _forget(self, craft: str, _configs: list[bytes]) -> None:
        """A craft pushed out of a full meeting queue (a flood of new ids): its held samples go to the
        core (reported as an unknown spacecraft), not kept."""
        self._keys.forget(codec.telemetry_key(craft))
        self._release(craft)

    def _prune(self) -> None:
        """Forget the node's state of craft the core has evicted (tokens undeclared)."""
        crafts = self.monitor.crafts
        for craft in [c for c in self._tokens if c not in crafts]:
            self._tokens.pop(craft).undeclare()
            self._keys.forget(codec.telemetry_key(craft))
        for craft in [c for c in self._last_wall if c not in crafts]:
            del self._last_wall[craft]
        for craft in [c for c in self._stale if c not in self._last_wall]:
            del self._stale[craft]
        for craft in [c for c in self._greeting if c not in crafts]:
            del self._greeting[craft]
            self._greeted.pop(craft, None)
            self._release(craft)  # reported as unknown by the core, as any sample of an evicted craft

    def _check_stale(self) -> None:
        now = time.monotonic()
        if now < self._next_stale_check:
            return  # a pass over every craft: a few times a second, not every loop turn
        self._next_stale_check = now + _STALE_CHECK_EVERY
        if len(self._tokens) > len(self.monitor.crafts) or len(self._last_wall) > len(self.monitor.crafts):
            self._prune()
        limit = self.monitor.settings.stale_after
        for craft, last in self._last_wall.items():
            cond = self._stale.setdefault(craft, Condition("TELEMETRY_STALE"))
            silent = now - last
            known = self.monitor.crafts.get(craft)
            e = cond.update(
                (known.last_t or 0.0) if known is not None else 0.0,
                silent > limit,
                lambda silent=silent: (f"no telemetry for {silent:.1f} s (wall)", StaleValues(silent, limit)),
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
            self._serve(craft_id)
        last_busy = -math.inf  # wall s: when the loop last took a message
        c = self.counters
        try:
            while not self._stop.is_set():
                busy = False
                turn = time.monotonic()
                self._meet_deadline = turn + _MEET_BUDGET
                self._drain_configs()
                self._meet(at_least_one=True)
                c.longest_meeting = max(c.longest_meeting, time.monotonic() - turn)
                if history is not None and not history.done:
                    past = history.poll()
                    if past is None:  # still coming: the live samples wait
                        self._collect_replies()
                        self._stop.wait(0.005)
                        continue
                    for sample in past:
                        self.process(str(sample.key_expr), sample.payload.to_bytes())
                for _ in range(_BATCH_MEETING if self._meeting or self._greeted else _BATCH):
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
                if busy or self._meeting or self._greeted:  # craft still to meet: no pause
                    last_busy = time.monotonic()
                else:
                    quiet = time.monotonic() - last_busy > _ACTIVE_FOR
                    self._stop.wait(_POLL_IDLE if quiet else _POLL_ACTIVE)
        finally:
            node_token.undeclare()
            for token in self._tokens.values():
                token.undeclare()
            self._keys.close()
            sub.undeclare()
            cfg.undeclare()
        return self.counters


def run_monitor(
    session_config: zenoh.Config, node_kwargs: dict, log: Callable[[str], None] = print
) -> NodeCounters:
    """Open a session and run the monitor until SIGINT/SIGTERM."""
    return run_node_until_signal(session_config, lambda session: MonitorNode(session, log=log, **node_kwargs))
