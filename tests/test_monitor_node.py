"""The monitor node on a loopback bus with the simulator: estimates flow, a late config is queried,
bad payloads become events and the node keeps running."""

from __future__ import annotations

import contextlib
import dataclasses
import math
import threading
import time
from collections.abc import Iterator

import msgspec
import pytest
import zenoh

from nutmon.schemas import codec
from nutmon.schemas.bus import session_config
from nutmon.service.monitor import MonitorSettings
from nutmon.service.nodes.kernel_cache import prepare_kernels
from nutmon.service.nodes.monitor_node import MonitorNode
from nutmon.sim.dynamics.messages import config_message, telemetry_messages
from nutmon.sim.dynamics.runner import Simulation
from nutmon.sim.files.scenario import load_scenario
from nutmon.sim.node import SimNode
from support import contract_validator, free_port

pytestmark = pytest.mark.bus  # Zenoh sessions or child processes

CRAFT = "galileo-like"


@contextlib.contextmanager
def _bus() -> Iterator[tuple[zenoh.Session, zenoh.Session, zenoh.Session]]:
    """A loopback bus of three sessions: the hub (the simulator's), the monitor's and a client."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with (
        zenoh.open(session_config(listen=[endpoint])) as hub,
        zenoh.open(session_config(connect=[endpoint])) as mon_session,
        zenoh.open(session_config(connect=[endpoint])) as client,
    ):
        yield hub, mon_session, client


def test_monitor_node_serves_a_live_simulator_and_survives_bad_input() -> None:
    scenario = dataclasses.replace(load_scenario("galileo_low_spin"), duration=240.0)
    with _bus() as (hub, mon_session, client):
        out = client.declare_subscriber(f"nutmon/{CRAFT}/monitor/**", zenoh.handlers.FifoChannel(100_000))
        sim = SimNode(hub, scenario, speed=60.0)
        sim_thread = threading.Thread(target=sim.run, daemon=True)
        sim_thread.start()
        time.sleep(1.0)  # the monitor joins late: it must query the configuration
        monitor = MonitorNode(mon_session, MonitorSettings(stale_after=1.0))
        mon_thread = threading.Thread(target=monitor.run, daemon=True)
        mon_thread.start()
        time.sleep(0.5)
        client.put(codec.telemetry_key(CRAFT), b"{broken")
        client.put(codec.telemetry_key(CRAFT), codec.encode({"craft": CRAFT, "t": 1.0}))
        sim_thread.join(timeout=30)
        time.sleep(2.0)  # silence: the one wall-clock check, TELEMETRY_STALE
        monitor.stop()
        mon_thread.join(timeout=10)
        docs = []
        while (s := out.try_recv()) is not None:
            docs.append((str(s.key_expr), codec.decode(s.payload.to_bytes())))
    estimates = [d for k, d in docs if k.endswith("/estimate")]
    events = [d for k, d in docs if k.endswith("/event")]
    for key, doc in docs:
        contract_validator(codec.schema_for_key(key)).validate(doc)
    assert len(estimates) > 150  # about one per second of message time after the monitor joined
    assert estimates[-1]["state"] == "converged"
    assert abs(estimates[-1]["tau"] / estimates[-1]["predicted"]["tau_exact"] - 1) < 0.02
    bad = [e for e in events if e["name"] == "BAD_MESSAGE"]
    assert len(bad) == 2 and "malformed" in bad[0]["text"] and "missing required field" in bad[1]["text"]
    assert monitor.counters.decode_errors == 2
    stale = [e for e in events if e["name"] == "TELEMETRY_STALE"]
    assert stale and stale[0]["state"] == "raised" and stale[0]["severity"] == "WARNING_HI"
    assert not mon_thread.is_alive()


def test_a_restarted_simulator_is_followed_from_its_first_sample() -> None:
    """Finding 1 of the robustness review: the new run's seq starts at 0 again. Its run id tells."""
    scenario = dataclasses.replace(load_scenario("galileo_low_spin"), duration=60.0)
    with _bus() as (hub, mon_session, client):
        out = client.declare_subscriber(f"nutmon/{CRAFT}/monitor/event", zenoh.handlers.FifoChannel(100_000))
        monitor = MonitorNode(mon_session, MonitorSettings())
        mon_thread = threading.Thread(target=monitor.run, daemon=True)
        mon_thread.start()
        time.sleep(0.5)
        for _ in range(2):  # the same spacecraft twice: a restart
            SimNode(hub, scenario, speed=None).run()
            time.sleep(1.0)
        monitor.stop()
        mon_thread.join(timeout=10)
        events = []
        while (s := out.try_recv()) is not None:
            events.append(codec.decode(s.payload.to_bytes()))
    names = [e["name"] for e in events]
    assert names.count("SEQUENCE_RESYNCED") == 1 and "new run" in next(
        e["text"] for e in events if e["name"] == "SEQUENCE_RESYNCED"
    )
    assert "SEQUENCE_REPEATED" not in names and "TIME_BACKWARDS" not in names
    assert monitor.monitor.crafts[CRAFT].counters.rejected == 0
    assert monitor.monitor.crafts[CRAFT].counters.received == 2 * 600


def test_shards_by_pattern_each_monitor_gets_only_its_craft_from_zenoh() -> None:
    """Issue 13: spacecraft sharded across monitor processes by key expression; Zenoh does the routing,
    so a shard's node never even receives the others' telemetry; an empty payload is a malformed message,
    and an idle node stops at once."""
    sim = Simulation(dataclasses.replace(load_scenario("galileo_low_spin"), duration=3.0))
    config_doc = codec.decode(codec.encode(config_message(sim, 0, "start")))
    block = sim.advance(10**9)
    crafts = ["fleet-a-1", "fleet-a-22", "fleet-b-1", "other"]
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with (
        zenoh.open(session_config(listen=[endpoint])) as client,
        zenoh.open(session_config(connect=[endpoint])) as session_a,
        zenoh.open(session_config(connect=[endpoint])) as session_b,
    ):
        nodes = {
            "fleet-a-*": MonitorNode(session_a, only="fleet-a-*"),
            "fleet-b-*": MonitorNode(session_b, only="fleet-b-*"),
        }
        threads = [threading.Thread(target=n.run, daemon=True) for n in nodes.values()]
        for t in threads:
            t.start()
        time.sleep(1.0)
        for craft in crafts:
            client.put(codec.config_key(craft), codec.encode({**config_doc, "craft": craft}))
        time.sleep(0.3)
        for craft in crafts:
            for msg in telemetry_messages(craft, block):
                client.put(codec.telemetry_key(craft), codec.encode(msg))
        client.put(codec.telemetry_key("fleet-a-1"), b"")
        time.sleep(2.0)
        stopped = time.monotonic()
        for n in nodes.values():
            n.stop()
        for t in threads:
            t.join(timeout=10)
        stop_s = time.monotonic() - stopped
    assert set(nodes["fleet-a-*"].monitor.crafts) == {"fleet-a-1", "fleet-a-22"}
    assert set(nodes["fleet-b-*"].monitor.crafts) == {"fleet-b-1"}
    # nothing of the others arrived; the empty payload is a message, a malformed one
    assert nodes["fleet-a-*"].counters.received == 2 * len(block) + 1
    assert nodes["fleet-a-*"].counters.decode_errors == 1
    assert nodes["fleet-b-*"].counters.received == len(block)
    assert stop_s < 10.0 and not any(t.is_alive() for t in threads)  # a hang guard


def test_a_fleet_met_at_once_is_met_a_slice_a_turn_and_loses_no_sample() -> None:
    """Issue 13: 1,000 craft configured at once were met in one go (configs, the declarations of their
    outputs, their first predictions: milliseconds each), the telemetry channel was not read for seconds,
    the publishers were held back (BLOCK) and Zenoh closed the link of one blocked for its
    `wait_before_close` (5 s), losing what followed. Craft
    are now met a budget's slice a loop turn, their samples held in order meanwhile: every sample is
    estimated, none is out of order or taken for an unknown craft's, and no turn meets for long."""
    n_craft = 500
    sim = Simulation(dataclasses.replace(load_scenario("galileo_low_spin"), duration=8.0))
    config_doc = codec.decode(codec.encode(config_message(sim, 0, "start")))
    block = sim.advance(10**9)
    crafts = [f"met-{i:03d}" for i in range(n_craft)]
    # the kernels made ready first, as `nutmon monitor` does before its loop: else this process's first fit,
    # numba loading its kernels (0.6 s here, 0.9 s with a cold cache), falls in a meeting turn
    prepare_kernels("monitor", "test")
    with _bus() as (_hub, mon_session, client):
        monitor = MonitorNode(mon_session, MonitorSettings())
        mon_thread = threading.Thread(target=monitor.run, daemon=True)
        mon_thread.start()
        time.sleep(0.5)
        pubs = {
            c: client.declare_publisher(
                codec.telemetry_key(c), congestion_control=zenoh.CongestionControl.BLOCK
            )
            for c in crafts
        }
        for craft in crafts:  # every config, then at once every craft's telemetry: most wait to be met
            client.put(codec.config_key(craft), codec.encode({**config_doc, "craft": craft}))
        for msg in telemetry_messages("x", block):
            for craft in crafts:
                pubs[craft].put(codec.encode(msgspec.structs.replace(msg, craft=craft)))
        deadline = time.monotonic() + 60.0
        while sum(m.counters.received for m in monitor.monitor.crafts.values()) < n_craft * len(block):
            assert time.monotonic() < deadline, "samples missing"
            time.sleep(0.1)
        # every served craft's telemetry key declared: Zenoh routes it in constant time (DeclaredKeys)
        assert all(codec.telemetry_key(c) in monitor.keys for c in crafts)
        monitor.stop()
        mon_thread.join(timeout=10)
    assert set(monitor.monitor.crafts) == set(crafts) and not monitor.monitor.unknown
    for craft in crafts:
        c = monitor.monitor.crafts[craft].counters
        assert (c.received, c.rejected) == (len(block), 0), craft
        assert c.estimates > 0, craft
    assert monitor.counters.decode_errors == 0 and not monitor.admission.held
    assert monitor.admission.held_count == 0
    # met at once, 300 took seconds of one turn (and 1,000: a publisher blocked 5 s, its link closed and 90 %
    # of the samples lost); a slice a turn, a few craft a turn (judged by count: a loaded machine meets
    # fewer a turn, never more; how long a turn takes is the benchmarks' to time)
    assert 1 <= monitor.counters.most_met_in_a_turn < n_craft // 10, monitor.counters


def test_the_meeting_queue_is_bounded_and_its_held_samples_are_never_lost_silently() -> None:
    """New craft wait to be met in a queue as bounded as the core's crafts: a flood of configurations
    pushes the oldest waiting craft out, and its held samples go to the core (reported as an unknown
    spacecraft), not kept; the craft met get every held sample, in order, and their telemetry keys
    declared; nothing stays held."""
    sim = Simulation(dataclasses.replace(load_scenario("galileo_low_spin"), duration=3.0))
    config_doc = codec.decode(codec.encode(config_message(sim, 0, "start")))
    block = sim.advance(10**9)
    crafts = [f"q-{i}" for i in range(6)]
    with _bus() as (_hub, mon_session, _client):
        node = MonitorNode(mon_session, MonitorSettings(max_crafts=4))
        node.admission.deadline = -math.inf  # a turn whose meeting budget is spent: everything waits
        for craft in crafts:
            node.process(codec.config_key(craft), codec.encode({**config_doc, "craft": craft}))
            for msg in telemetry_messages(craft, block):
                node.process(codec.telemetry_key(craft), codec.encode(msg))
        assert list(node.admission.waiting) == crafts[2:] and not node.monitor.crafts
        assert node.admission.held_count == 4 * len(block)
        node.admission.deadline = math.inf  # the next turns
        node.admission.meet_some()
        assert set(node.monitor.crafts) == set(crafts[2:])
        for craft in crafts[2:]:
            c = node.monitor.crafts[craft].counters
            assert (c.received, c.rejected) == (len(block), 0)
            assert codec.telemetry_key(craft) in node.keys
        assert set(node.monitor.unknown) == set(crafts[:2])  # pushed out: reported, not held
        assert all(codec.telemetry_key(c) not in node.keys for c in crafts[:2])
        assert not node.admission.held and node.admission.held_count == 0 and not node.admission.waiting
        node.keys.close()


def _cached(session: zenoh.Session, key: str) -> int:
    """How many samples the advanced publishers of `key` hold in their caches (asked directly)."""
    replies = session.get(
        f"{key}/@adv/pub/**",
        consolidation=zenoh.ConsolidationMode.NONE,
        accept_replies=zenoh.ReplyKeyExpr.ANY,
        timeout=5.0,
    )
    return sum(1 for r in replies if r.ok is not None)


def test_the_output_caches_hold_the_given_span_of_message_time() -> None:
    """Issue 13: the recovery caches are most of a fleet's memory, so they are sized in message s of
    each topic (not a fixed sample count): 20 s is 20 estimates at the 1-s period and, at the floor of
    4 samples, 4 housekeeping messages (one per 10 s)."""
    scenario = dataclasses.replace(load_scenario("galileo_low_spin"), duration=120.0)
    with _bus() as (hub, mon_session, client):
        monitor = MonitorNode(mon_session, MonitorSettings(), output_cache=20.0)
        mon_thread = threading.Thread(target=monitor.run, daemon=True)
        mon_thread.start()
        time.sleep(0.5)
        SimNode(hub, scenario, speed=None).run()
        deadline = time.monotonic() + 20.0
        while (
            monitor.monitor.crafts.get(CRAFT) is None
            or monitor.monitor.crafts[CRAFT].counters.received < 1200
        ):
            assert time.monotonic() < deadline
            time.sleep(0.1)
        time.sleep(0.5)
        estimates = _cached(client, f"nutmon/{CRAFT}/monitor/estimate")
        housekeeping = _cached(client, f"nutmon/{CRAFT}/monitor/housekeeping")
        published = monitor.monitor.crafts[CRAFT].counters.estimates
        monitor.stop()
        mon_thread.join(timeout=10)
    assert published >= 100  # far more than the cache holds
    assert (estimates, housekeeping) == (20, 4)


def test_a_put_on_a_wildcard_key_is_no_craft_s_message() -> None:
    """`nutmon/*/telemetry` and `nutmon/*/config` reach the monitor's subscribers: they are counted and
    left alone, not taken as the telemetry of a craft named '*'."""
    scenario = dataclasses.replace(load_scenario("galileo_low_spin"), duration=5.0)
    sim = Simulation(scenario)
    config = codec.encode(config_message(sim, 0, "start"))
    sample = codec.encode(next(telemetry_messages(CRAFT, sim.advance(10))))
    with _bus() as (_, mon_session, _):
        monitor = MonitorNode(mon_session, MonitorSettings())
        monitor.process("nutmon/*/config", config)
        monitor.process("nutmon/*/telemetry", sample)
        monitor.process("nutmon/$*/telemetry", sample)
        assert monitor.counters.wildcard_keys == 3 and monitor.monitor.crafts == {}
        monitor.process(codec.config_key(CRAFT), config)
        monitor.process(codec.telemetry_key(CRAFT), sample)
        assert list(monitor.monitor.crafts) == [CRAFT]
        monitor.stop()
