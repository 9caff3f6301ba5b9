"""The simulator node: runs a scenario and publishes it on Zenoh like a flight computer's sensor bus.

Keys (craft = the spacecraft id):
  nutmon/<craft>/telemetry          per sample: measured rates, hinge angle, spring and lockout state
  nutmon/<craft>/truth              at the truth rate: attitude, H, energy, true nutation angle
  nutmon/<craft>/config             on start and every change; also a queryable for late joiners
  nutmon/<craft>/cmd/spring         {"id", "setting": "low" | "high"}  -> .../cmd/spring/ack
  nutmon/<craft>/cmd/lockout        {"id", "locked": true | false}     -> .../cmd/lockout/ack
  nutmon/<craft>/alive/sim          liveliness token; a second node with the same craft id is refused

Publishers never wait for a subscriber (congestion control DROP): they are zenoh-ext advanced publishers
whose caches (60 wall s of telemetry and truth) let a paused, slow or restarted subscriber recover.
Time is message time: the scenario clock; --speed only paces publication against the wall clock.
All zenoh calls happen in the main loop (handlers are FIFO channels), never in callbacks.
"""

from __future__ import annotations

import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import msgspec
import zenoh

from nutmon.schemas import codec
from nutmon.schemas.bus import node_alive_key, reliable_publisher, run_node_until_signal
from nutmon.schemas.messages import COMMANDS, SpringCommand
from nutmon.sim.dynamics.messages import ack_message, config_message, telemetry_messages, truth_messages
from nutmon.sim.dynamics.runner import CommandResult, Simulation
from nutmon.sim.files.scenario import Scenario

__all__ = ["NodeError", "NodeStats", "SimNode", "run_node"]

_MAX_BLOCK_SAMPLES = 2000  # samples computed and published per loop turn when running flat out
_POLL_S = 0.02  # longest sleep between looks at commands and queries, wall seconds
# the publishers' caches: a subscriber paused this long (wall s) recovers everything it missed
_CACHE_WALL_S = 60.0
_CACHE_MIN, _CACHE_MAX = 4096, 1 << 17  # samples (a few hundred bytes each: tens of MB per key at most)
_CONFIG_CACHE = 4  # the last configurations: a late joiner's history gets the one in effect
_ACK_CACHE = 64


class NodeError(RuntimeError):
    """The node cannot run (e.g. another simulator already serves this spacecraft id)."""


@dataclass
class NodeStats:
    telemetry: int = 0
    truth: int = 0
    configs: int = 0
    acks: int = 0
    commands_rejected: int = 0
    commands_ignored: int = 0  # arrived on a wildcard key expression, not the craft's literal command key
    sim_time: float = 0.0
    wall_time: float = 0.0


def _put(publisher: Any, msg: msgspec.Struct) -> None:
    publisher.put(codec.encode(msg))


class SimNode:
    """One simulator on one session. `run()` blocks until the scenario ends or `stop()` is called."""

    def __init__(
        self,
        session: zenoh.Session,
        scenario: Scenario,
        speed: float | None = 1.0,
        log: Callable[[str], None] | None = None,
    ) -> None:
        self.session = session
        self.sim = Simulation(scenario)
        self.craft = scenario.craft_id
        self.speed = speed  # None: as fast as possible
        self.stats = NodeStats()
        self._stop = threading.Event()
        self._log = log or (lambda msg: None)
        self._truth_seq = 0
        self._config_seq = 0
        self._published_state = (self.sim.spring, self.sim.locked)
        self._ack_seq: dict[str, int] = {}  # per ack key, as the contract says
        # this run's identity: a monitor recognises a restarted simulator by it on the first sample
        self.run_id = uuid.uuid4().hex[:16]

    def stop(self) -> None:
        self._stop.set()

    def cache_samples(self) -> int:
        """Telemetry samples kept for recovery: `_CACHE_WALL_S` wall seconds at the publication rate
        (flat out: the most), within [_CACHE_MIN, _CACHE_MAX]."""
        if self.speed is None:
            return _CACHE_MAX
        rate = self.speed / self.sim.sample_period
        return int(min(max(rate * _CACHE_WALL_S, _CACHE_MIN), _CACHE_MAX))

    def _refuse_duplicate(self) -> None:
        alive = codec.alive_key(self.craft, "sim")
        for reply in self.session.liveliness().get(alive, timeout=1.0):
            if reply.ok is not None:
                raise NodeError(f"a simulator for spacecraft {self.craft!r} is already on the bus ({alive})")

    def run(self) -> NodeStats:
        self._refuse_duplicate()
        s = self.session
        # never wait for a slow or stopped subscriber (the spacecraft does not wait for its ground
        # segment): publishers drop instead, and keep a cache subscribers recover the dropped from
        cache = self.cache_samples()
        telemetry = reliable_publisher(s, codec.telemetry_key(self.craft), cache)
        truth = reliable_publisher(s, codec.truth_key(self.craft), cache)
        config = reliable_publisher(s, codec.config_key(self.craft), _CONFIG_CACHE)
        acks = {name: reliable_publisher(s, codec.ack_key(self.craft, name), _ACK_CACHE) for name in COMMANDS}
        queries = s.declare_queryable(codec.config_key(self.craft), zenoh.handlers.FifoChannel(64))
        commands = s.declare_subscriber(codec.key(self.craft, "cmd", "*"), zenoh.handlers.FifoChannel(1024))
        token = s.liveliness().declare_token(codec.alive_key(self.craft, "sim"))
        node_token = s.liveliness().declare_token(node_alive_key("sim"))
        try:
            self._publish_config(config, "start")
            wall0 = time.monotonic()
            while not self.sim.done and not self._stop.is_set():
                self._serve_queries(queries)
                self._handle_commands(commands, acks, config)
                if self.speed is None:
                    block = self.sim.advance(_MAX_BLOCK_SAMPLES)
                else:
                    due = (time.monotonic() - wall0) * self.speed
                    block = self.sim.advance_to(min(due, self.sim.scenario.duration))
                    if len(block) == 0:
                        next_t = self.sim.time + self.sim.sample_period
                        wait = wall0 + next_t / self.speed - time.monotonic()
                        self._stop.wait(min(max(wait, 0.0), _POLL_S))
                        continue
                for msg in telemetry_messages(self.craft, block, self.run_id):
                    _put(telemetry, msg)
                    self.stats.telemetry += 1
                if (self.sim.spring, self.sim.locked) != self._published_state:  # a timeline event
                    reason = "spring" if self.sim.spring != self._published_state[0] else "lockout"
                    self._publish_config(config, reason)
                for msg in truth_messages(self.craft, block, self.sim.scenario.model, self._truth_seq):
                    _put(truth, msg)
                    self._truth_seq += 1
                    self.stats.truth += 1
            self.stats.sim_time = self.sim.time
            self.stats.wall_time = time.monotonic() - wall0
            self._serve_queries(queries)
        finally:
            node_token.undeclare()
            token.undeclare()
            commands.undeclare()
            queries.undeclare()
        return self.stats

    def _publish_config(self, publisher: Any, reason: str) -> None:
        self._published_state = (self.sim.spring, self.sim.locked)
        _put(publisher, config_message(self.sim, self._config_seq, reason, self.run_id))
        self._config_seq += 1
        self.stats.configs += 1

    def _serve_queries(self, queries: zenoh.Queryable) -> None:
        while (query := queries.try_recv()) is not None:
            doc = config_message(self.sim, max(self._config_seq - 1, 0), "query", self.run_id)
            query.reply(codec.config_key(self.craft), codec.encode(doc))

    def _handle_commands(self, commands: zenoh.Subscriber, acks: dict, config: Any) -> None:
        while (sample := commands.try_recv()) is not None:
            key = str(sample.key_expr)
            name = key.rsplit("/", 1)[-1]
            if name not in COMMANDS:
                continue  # acks and other traffic under cmd/ are not commands
            if key != codec.command_key(self.craft, name):
                # a put on a key expression with wildcards (nutmon/*/cmd/lockout, nutmon/**/lockout) reaches
                # this subscriber too, and a policy that denies nutmon/*/cmd/** does not contain it: the
                # node acts on its own literal keys only, whatever a router lets through
                self.stats.commands_ignored += 1
                self._log(
                    f"t={self.sim.time:.2f} s ignored a command on {key!r}: not this craft's literal key"
                )
                continue
            payload = sample.payload.to_bytes()
            command_id, result = None, CommandResult(False, "")
            try:
                command = codec.decode_as(payload, COMMANDS[name])
            except codec.MessageError as exc:
                command_id = codec.command_id_of(payload)
                result = CommandResult(False, f"unreadable command: {exc}")
            else:
                command_id = command.id
                if isinstance(command, SpringCommand):
                    result = self.sim.command_spring(command.setting.value)
                else:
                    result = self.sim.command_lockout(command.locked)
            if not result.accepted:
                self.stats.commands_rejected += 1
            seq = self._ack_seq.get(name, 0)
            self._ack_seq[name] = seq + 1
            _put(acks[name], ack_message(self.craft, self.sim.time, seq, name, command_id, *result[:2]))
            self.stats.acks += 1
            verdict = "accepted" if result.accepted else "rejected"
            self._log(f"t={self.sim.time:.2f} s cmd/{name} {command_id}: {verdict}: {result.reason}")
            if result.changed:
                self._publish_config(config, name)


def run_node(
    session_config: zenoh.Config, scenario: Scenario, speed: float | None, log: Callable[[str], None] = print
) -> NodeStats:
    """Open a session, run the node until the end or SIGINT/SIGTERM, close everything."""
    return run_node_until_signal(session_config, lambda session: SimNode(session, scenario, speed, log))
