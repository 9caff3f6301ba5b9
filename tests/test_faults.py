"""Fault injection: the bus never stalls, the monitor never goes blind (issue 14).

Each test injects one fault a hostile or broken process could cause on a loopback bus and checks what
must happen instead: the loop keeps serving the real spacecraft, the state stays bounded, a stop is
prompt. The long campaigns (fuzzing) are in test_fuzz_decoders.py and test_hostile_recordings.py.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import zenoh

from nutmon.schemas import codec
from nutmon.schemas.bus import CacheHistory, session_config, wait_for_node
from nutmon.service.monitor import BoundedDict, Monitor, MonitorSettings
from nutmon.service.nodes.monitor_node import MonitorNode
from nutmon.service.nodes.recorder_node import RecorderNode
from nutmon.service.recording.mcap import RecordingWriter, read_messages, recording_info, repair
from nutmon.sim.dynamics.messages import config_message, telemetry_messages
from nutmon.sim.dynamics.runner import Simulation
from nutmon.sim.files.scenario import load_scenario
from nutmon.sim.node import SimNode
from support import child_pids, free_port, process_alive

pytestmark = pytest.mark.bus  # Zenoh sessions or child processes

RECORDINGS = Path(__file__).resolve().parents[1] / "recordings"

CRAFT = "galileo-like"


@contextlib.contextmanager
def _bus(n: int = 3) -> Iterator[list[zenoh.Session]]:
    """A loopback bus: the first session listens, the others connect to it."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with contextlib.ExitStack() as stack:
        sessions = [stack.enter_context(zenoh.open(session_config(listen=[endpoint])))]
        for _ in range(n - 1):
            sessions.append(stack.enter_context(zenoh.open(session_config(connect=[endpoint]))))
        yield sessions


@contextlib.contextmanager
def _running(node: MonitorNode) -> Iterator[threading.Thread]:
    thread = threading.Thread(target=node.run, daemon=True)
    thread.start()
    try:
        yield thread
    finally:
        node.stop()
        thread.join(timeout=10)


def _ghost_telemetry(craft: str) -> bytes:
    """A valid telemetry message of a spacecraft id the monitor has no configuration for."""
    sim = Simulation(dataclasses.replace(load_scenario("galileo_low_spin"), duration=1.0))
    (msg,) = telemetry_messages(craft, sim.advance(1))
    return codec.encode(msg)


def _real_craft_messages(duration: float = 30.0) -> tuple[bytes, list[bytes]]:
    sim = Simulation(dataclasses.replace(load_scenario("galileo_low_spin"), duration=duration))
    config = codec.encode(config_message(sim, 0, "start"))
    block = sim.advance(10**9)
    return config, [codec.encode(m) for m in telemetry_messages(CRAFT, block)]


def measure_silent_queryable(ghosts: int = 2000) -> dict[str, float | int | None]:
    """A queryable on nutmon/**/config that never answers, `ghosts` unknown spacecraft ids, then a real
    craft: wall s from its config to its first estimate, and the node's bounded tables."""
    config, telemetry = _real_craft_messages()
    with _bus() as (_hub, mon_session, client):
        # a queryable that keeps every query and never answers (holding them keeps them open)
        silent = client.declare_queryable("nutmon/**/config", zenoh.handlers.FifoChannel(1 << 16))
        out = client.declare_subscriber(
            f"nutmon/{CRAFT}/monitor/estimate", zenoh.handlers.FifoChannel(10_000)
        )
        node = MonitorNode(mon_session, MonitorSettings(max_unknown_crafts=256))
        with _running(node):
            time.sleep(0.5)
            ghost = _ghost_telemetry("ghost-0")
            for i in range(ghosts):  # unknown spacecraft: telemetry without a configuration
                craft = f"ghost-{i}"
                client.put(codec.telemetry_key(craft), ghost.replace(b'"ghost-0"', f'"{craft}"'.encode()))
            t0 = time.monotonic()
            client.put(codec.config_key(CRAFT), config)
            time.sleep(0.3)  # a configuration first: telemetry before it is rightly not estimated
            for payload in telemetry:
                client.put(codec.telemetry_key(CRAFT), payload)
            first = None
            while time.monotonic() < t0 + 20.0 and first is None:
                if out.try_recv() is not None:
                    first = time.monotonic() - t0
                time.sleep(0.01)
            queried = (
                silent.try_recv() is not None
            )  # the silent queryable did get queries: the fault was live
    return {
        "first_estimate_s": first,
        "queried": int(queried),
        "unknown": len(node.monitor.unknown),
        "evicted": node.monitor.unknown.evicted,
        "queried_table": len(node.questions.asked),
        "pending": len(node.questions.pending),
    }


def test_unanswered_config_queries_and_thousands_of_unknown_ids_do_not_stall_the_loop() -> None:
    """Finding 5: a queryable on nutmon/**/config that never replies cost 1 s of the single loop per
    unknown craft, and 10,000 distinct ids took 391 s with unbounded state. Queries are asynchronous now
    and the state per id is bounded: the real craft is served within a second or two."""
    m = measure_silent_queryable()
    assert m["queried"]
    # a hang guard: each unknown id blocked the loop for its 1-s query before (thousands of s here)
    assert m["first_estimate_s"] is not None and m["first_estimate_s"] < 60.0, m
    # 16 are held while their config is asked for (the queries in flight), the rest reach the core
    assert m["unknown"] <= 256 and m["evicted"] >= 2000 - 256 - 16, m
    assert m["queried_table"] <= 256 and m["pending"] <= 16, m


def test_state_per_spacecraft_id_is_bounded_and_the_least_recently_heard_goes_first() -> None:
    """10,000 invented ids cost a bounded table; configured craft beyond max_crafts evict the one heard
    from least recently, and the eviction is counted."""
    monitor = Monitor(MonitorSettings(max_crafts=3, max_unknown_crafts=50))
    ghost = _ghost_telemetry("x0")
    t0 = time.perf_counter()
    for i in range(10_000):
        monitor.telemetry_bytes(ghost.replace(b'"x0"', f'"x{i}"'.encode()), f"x{i}")
    assert time.perf_counter() - t0 < 60.0  # a hang guard: the tables do not grow with the ids
    assert len(monitor.unknown) == 50 and monitor.unknown.evicted == 10_000 - 50
    assert len(monitor.crafts) + len(monitor.unknown) <= 3 + 50  # one record per id, every one bounded
    sc = dataclasses.replace(load_scenario("galileo_low_spin"), duration=5.0)
    configs = {}
    for name in ("a", "b", "c", "d"):
        doc = codec.decode(codec.encode(config_message(Simulation(sc), 0, "start")))
        doc["craft"] = name
        configs[name] = codec.encode(doc)
    for name in ("a", "b", "c"):
        monitor.configure_bytes(configs[name], name)
    # "a" is heard from again: "b" is now the least recently heard
    block = Simulation(sc).advance(3)
    for msg in telemetry_messages("a", block):
        monitor.telemetry(msg)
    monitor.configure_bytes(configs["d"], "d")
    assert set(monitor.crafts) == {"a", "c", "d"} and monitor.crafts.evicted == 1
    assert monitor.evicted == monitor.crafts.evicted + monitor.unknown.evicted
    # the mechanism itself: least recently used out, handed to on_evict (the node undeclares publishers)
    gone: list[str] = []
    table = BoundedDict(2, on_evict=lambda key, _value: gone.append(key))
    table["p"], table["q"] = 1, 2
    table["p"] = 3  # set again: now the newest
    table["r"] = 4
    assert list(table) == ["p", "r"] and gone == ["q"] and table.evicted == 1


def _rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return 0.0


def _flood(session: zenoh.Session, stop: threading.Event, payloads: list[bytes], counter: list[int]) -> None:
    """Offer telemetry as fast as one Python publisher can (never blocking: a flood does not wait)."""
    pub = session.declare_publisher(
        codec.telemetry_key(CRAFT), congestion_control=zenoh.CongestionControl.DROP
    )
    i = 0
    while not stop.is_set():
        pub.put(payloads[i % len(payloads)])
        i += 1
    counter.append(i)


def measure_flooded(role: str, args: list[str], seconds: float = 4.0) -> dict[str, float | int | str]:
    """A node (`nutmon <args> --connect ...`) flooded with telemetry for `seconds`, then SIGTERM while
    still flooded: its peak RSS (MB), the time it took to stop (s), what was offered, its exit."""
    config, telemetry = _real_craft_messages(600.0)
    port = free_port()
    with zenoh.open(session_config(listen=[f"tcp/127.0.0.1:{port}"])) as hub:
        argv = [sys.executable, "-m", "nutmon.service.cli", *args, "--connect", f"tcp/127.0.0.1:{port}"]
        proc = subprocess.Popen(argv, stderr=subprocess.PIPE, text=True)
        stop, sent = threading.Event(), []
        flooder = threading.Thread(target=_flood, args=(hub, stop, telemetry, sent), daemon=True)
        try:
            assert wait_for_node(hub, role, 30.0, lambda: proc.poll() is None)
            hub.put(codec.config_key(CRAFT), config)
            flooder.start()
            peak = 0.0
            for _ in range(int(seconds * 10)):
                time.sleep(0.1)
                peak = max(peak, _rss_mb(proc.pid))
            t0 = time.monotonic()
            proc.send_signal(signal.SIGTERM)
            _, err = proc.communicate(timeout=30)  # still flooded while it stops
            took = time.monotonic() - t0
        finally:
            stop.set()
            if proc.poll() is None:
                proc.kill()
        flooder.join(timeout=10)
    return {
        "peak_mb": peak,
        "stop_s": took,
        "offered_per_s": sent[0] / seconds,
        "rc": proc.returncode,
        "err": err,
    }


def test_sigterm_while_flooded_stops_the_monitor_promptly_with_bounded_memory() -> None:
    """Finding 5b and 7: SIGTERM under a flood took about 21 s, and the monitor's RSS reached 1.21 GB.
    The loop honours a stop within one message, and the memory stays bounded."""
    m = measure_flooded("monitor", ["monitor", "--quiet"])
    assert m["rc"] == 0 and "Traceback" not in str(m["err"]), m["err"]
    assert m["stop_s"] < 20.0, m  # a hang guard: the stop is honoured within one message
    assert m["peak_mb"] < 300.0, m
    assert m["offered_per_s"] > 2_500, m  # it was a flood


def _start_monitor(port: int, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "nutmon.service.cli", "monitor", "--connect", f"tcp/127.0.0.1:{port}", *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _stop(proc: subprocess.Popen) -> str:
    """SIGTERM, then its stderr."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    try:
        _, err = proc.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
    return err


def measure_paused_monitor(pause: float, speed: float = 10.0, duration: float = 250.0) -> dict[str, float]:
    """A monitor SIGSTOPped for `pause` wall s while a simulator publishes 10 x `speed` samples/s:
    what the simulator published, its wall time, and what the monitor received."""
    scenario = dataclasses.replace(load_scenario("galileo_low_spin"), duration=duration)
    port = free_port()
    with zenoh.open(session_config(listen=[f"tcp/127.0.0.1:{port}"])) as hub:
        monitor = _start_monitor(port, "--quiet")
        try:
            assert wait_for_node(hub, "monitor", 30.0, lambda: monitor.poll() is None)
            sim = SimNode(hub, scenario, speed=speed)
            thread = threading.Thread(target=sim.run, daemon=True)
            thread.start()
            time.sleep(4.0)
            monitor.send_signal(signal.SIGSTOP)
            time.sleep(pause)
            monitor.send_signal(signal.SIGCONT)
            thread.join(timeout=duration / speed + 60)
            time.sleep(3.0)  # recovery
        finally:
            if monitor.poll() is None:
                monitor.send_signal(signal.SIGCONT)
            err = _stop(monitor)
    received = int(err.split("stopped: ")[1].split(" messages in")[0])
    return {
        "published": sim.stats.telemetry,
        "received": received,
        "sim_wall_s": sim.stats.wall_time,
        "expected_wall_s": duration / speed,
    }


def test_a_paused_monitor_loses_nothing_and_does_not_slow_the_simulator() -> None:
    """Finding 6: with publishers on BLOCK, SIGSTOP of the monitor stopped the whole bus, and a 10-s pause
    at 100 msg/s lost 1,002 samples (the paused peer outlived zenoh's 10-s lease). Publishers drop now
    and keep a cache; the monitor recovers from it. 12 s here; tests/benchmarks/bench_faults.py: 30 s."""
    pause = 12.0
    m = measure_paused_monitor(pause, duration=180.0)
    assert m["published"] == 1800
    # the simulator kept its pace: it did not wait out the pause (it would have lost the pause itself)
    assert m["sim_wall_s"] < m["expected_wall_s"] + 0.5 * pause, m
    assert m["received"] == m["published"], m


def measure_restarted_monitor(tmp_path: Path, run_before: float = 20.0) -> dict[str, float | None]:
    """A monitor node (re)started `run_before` wall s into a simulator run at x20: the wall s from the
    node being up to its first converged estimate (None: none within the guard), the message time the
    simulator had reached then, and where that estimate's window starts (message s).

    The monitor joins as any node does by default (it connects and listens: two peers that can dial each
    other, where zenoh-ext's own history query went unanswered in 2 runs of 5)."""
    scenario = load_scenario("galileo_low_spin")
    port = free_port()
    found: dict[str, float | None] = {"first_converged_s": None, "t_up": None, "window_start": None}
    with zenoh.open(session_config(listen=[f"tcp/127.0.0.1:{port}"])) as hub:
        out = hub.declare_subscriber(f"nutmon/{CRAFT}/monitor/estimate", zenoh.handlers.FifoChannel(100_000))
        sim = SimNode(hub, scenario, speed=20.0)
        thread = threading.Thread(target=sim.run, daemon=True)
        thread.start()
        # run_before wall s of publication (a cold numba cache delays the simulator's start)
        deadline = time.monotonic() + run_before + 120.0
        while sim.sim.time < 20.0 * run_before and time.monotonic() < deadline:
            time.sleep(0.1)
        monitor = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "nutmon.service.cli",
                "monitor",
                "--quiet",
                "--connect",
                f"tcp/127.0.0.1:{port}",
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            # from when the restarted node is up (its subscribers declared): the process start itself
            # (its imports) is not the monitor's to shorten
            assert wait_for_node(hub, "monitor", 60.0, lambda: monitor.poll() is None)
            t0 = time.monotonic()
            found["t_up"] = sim.sim.time
            while time.monotonic() < t0 + 60.0 and found["first_converged_s"] is None:  # a hang guard
                sample = out.try_recv()
                if sample is None:
                    time.sleep(0.005)
                    continue
                estimate = codec.decode(sample.payload.to_bytes())
                if estimate["state"] == "converged":
                    found["first_converged_s"] = time.monotonic() - t0
                    found["window_start"] = estimate["window"]["start"]
        finally:
            sim.stop()
            thread.join(timeout=10)
            _stop(monitor)
    return found


def test_a_restarted_monitor_resumes_from_the_simulators_cache_instead_of_converging_afresh(
    tmp_path: Path,
) -> None:
    """Finding 6, last part: a restarted monitor takes the recent past from the simulator's cache, so its
    first converged estimate is of a window that starts long before the restart (the simulator's first
    samples), not after a fresh convergence of several nutation periods (400 s of message time here).
    Judged on message time, not the wall clock: under load a process is slower, not wrong. One attempt:
    the node fetches the history itself (CacheHistory); zenoh-ext's own history query went unanswered in
    1 of 3-5 joins, and this test needed three tries."""
    m = measure_restarted_monitor(tmp_path)
    assert m["first_converged_s"] is not None, m
    assert m["t_up"] is not None and m["window_start"] is not None
    assert m["window_start"] < m["t_up"] - 200.0, m  # the window holds the past from the cache


def test_a_late_recorder_records_the_caches_past_once_then_the_live_samples(tmp_path: Path) -> None:
    """A recorder (re)started mid-run: the history it fetches from the simulator's cache, then the live
    samples, every telemetry seq once and in order (the overlap between the two dropped once)."""
    scenario = dataclasses.replace(load_scenario("galileo_low_spin"), duration=120.0)
    port = free_port()
    with (
        zenoh.open(session_config(listen=[f"tcp/127.0.0.1:{port}"])) as hub,
        zenoh.open(session_config(connect=[f"tcp/127.0.0.1:{port}"])) as rec_session,
    ):
        sim = SimNode(hub, scenario, speed=40.0)
        thread = threading.Thread(target=sim.run, daemon=True)
        thread.start()
        deadline = time.monotonic() + 120.0
        while sim.sim.time < 40.0 and time.monotonic() < deadline:  # a third of the run before it
            time.sleep(0.05)
        recorder = RecorderNode(rec_session, tmp_path / "late.mcap")
        rec_thread = threading.Thread(target=recorder.run, daemon=True)
        rec_thread.start()
        thread.join(timeout=60)
        time.sleep(1.0)
        recorder.stop()
        rec_thread.join(timeout=20)
    seqs = [
        codec.decode(m.data)["seq"]
        for m in read_messages(tmp_path / "late.mcap")
        if m.key.endswith("/telemetry")
    ]
    assert recorder.history_samples > 300  # 40 s of message time at 10 Hz came from the cache
    assert seqs == list(range(1, 1201))  # all of them (seq counts from 1), once, in order


def test_a_pending_history_query_holds_no_thread_and_ends_with_the_session() -> None:
    """The caches' history is drained by the node's own loop: no thread of ours waits in a zenoh
    channel. One that did woke when the session closed, during the interpreter's shutdown, and aborted
    the process (CI: a recorder SIGTERMed 2.9 s after its start exited -6, "FATAL: exception not
    rethrown"). A query the caches never answer is pending (None) until the session closes; then done."""
    with _bus(2) as (hub, node_session):
        # a cache that never replies
        held = hub.declare_queryable("nutmon/fleet/**/@adv/pub/**", zenoh.handlers.FifoChannel(16))
        # a received query is kept: dropping a zenoh Query finalises it, and its get ends (what made this
        # test fail in CI: the query it had taken off the hub's channel was its own, and was let go)
        kept = []
        deadline = time.monotonic() + 30.0
        threads = set(threading.enumerate())
        while True:  # until the queryable's declaration has reached the node and its query the hub
            history = CacheHistory(node_session, "nutmon/fleet/**", max_age=60.0, timeout=60.0)
            time.sleep(0.2)
            query = held.try_recv()
            if query is not None:
                kept.append(query)
            if query is not None or time.monotonic() > deadline:
                break
        assert history.poll() is None  # pending: the live samples would wait
        # no thread more (one of an earlier test of this worker may have ended meanwhile: that is fine)
        assert set(threading.enumerate()) - threads == set()
        node_session.close()
        assert history.poll() == [] and history.done
        kept.clear()
        held.undeclare()


def test_the_recorder_keeps_invalid_payloads_apart_on_every_key_and_info_counts_them(tmp_path: Path) -> None:
    """Finding 12: the recorder dropped non-JSON but recorded a schema-invalid command ("medium") on a
    channel whose schema forbids it, while `info` said "invalid": {}. One rule now, on every key."""
    path = tmp_path / "mixed.mcap"
    writer = RecordingWriter(path)
    config, telemetry = _real_craft_messages(2.0)
    assert writer.add(codec.config_key(CRAFT), config)
    for payload in telemetry:
        assert writer.add(codec.telemetry_key(CRAFT), payload)
    spring = codec.command_key(CRAFT, "spring")
    assert writer.add(spring, codec.encode({"id": "c1", "setting": "high"}))
    assert not writer.add(spring, codec.encode({"id": "c2", "setting": "medium"}))  # schema-invalid
    assert not writer.add(codec.telemetry_key(CRAFT), b"{broken")  # not JSON
    assert not writer.add("nutmon/x/other", b"[1, 2]")  # outside the contract, not a JSON object
    writer.finish()
    assert writer.invalid == {spring: 1, codec.telemetry_key(CRAFT): 1, "nutmon/x/other": 1}
    info = recording_info(path)
    assert info.invalid == {spring: 1, codec.telemetry_key(CRAFT): 1, "nutmon/x/other": 1}
    assert info.channels[spring] == 1  # the valid command only
    plain = list(read_messages(path))
    assert not any(m.invalid for m in plain) and len(plain) == 1 + len(telemetry) + 1
    kept = [m for m in read_messages(path, include_invalid=True) if m.invalid]
    assert [(m.key, m.data) for m in kept] == [
        (spring, codec.encode({"id": "c2", "setting": "medium"})),
        (codec.telemetry_key(CRAFT), b"{broken"),
        ("nutmon/x/other", b"[1, 2]"),
    ]
    # a repaired copy keeps them apart too
    fixed = tmp_path / "fixed.mcap"
    repair(path, fixed)
    assert recording_info(fixed).invalid == info.invalid


def test_a_flooded_recorder_stays_within_its_memory_and_stops_promptly(tmp_path: Path) -> None:
    """Finding 7: at 50k msg/s offered the recorder reached 1.32 GB RSS (its 262,144-message FIFOs). The
    channels are bounded now (what a full one holds back stays with the sender), and a stop under a
    flood finishes the file with what the channels hold instead of draining the flood for ever."""
    out = tmp_path / "flood.mcap"
    m = measure_flooded("record", ["record", "-o", str(out)], seconds=5.0)
    assert m["rc"] == 0, m["err"]
    assert m["peak_mb"] < 300.0, m
    assert m["stop_s"] < 20.0, m  # a hang guard
    assert m["offered_per_s"] > 10_000, m
    assert sum(recording_info(out).channels.values()) > 10_000


def _cmdline(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().replace(b"\0", b" ").decode(errors="replace")
    except FileNotFoundError:
        return "?"


def test_nutmon_up_killed_with_sigkill_takes_its_children_with_it(tmp_path: Path) -> None:
    """Finding 9: `nutmon up` killed with SIGKILL left its three children running."""
    out = tmp_path / "run.mcap"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "nutmon.service.cli",
            "up",
            "--speed",
            "5",
            "-o",
            str(out),
            "--port",
            str(free_port()),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 60
        while len(child_pids(proc.pid)) < 3 and time.monotonic() < deadline:
            time.sleep(0.2)
        children = child_pids(proc.pid)
        assert len(children) >= 3, children
        proc.kill()
        proc.wait(timeout=10)
        deadline = time.monotonic() + 5
        while any(process_alive(c) for c in children) and time.monotonic() < deadline:
            time.sleep(0.05)
        survivors = [c for c in children if process_alive(c)]
        assert not survivors, [(c, _cmdline(c)) for c in survivors]  # which node outlived its parent
    finally:
        if proc.poll() is None:
            proc.kill()


def test_per_craft_state_has_a_fixed_size_whatever_the_run_length() -> None:
    """Issue 13: memory bounded by design. The block window is a fixed ring: 10 x its capacity of blocks
    leaves it the same size, oldest first. A craft whose window is full holds what the ring and the
    recent cycles take, nothing that grows: here a 512-block window (galileo_high_spin's first 1500 s),
    its state walked object by object, under 200 KB and the same after twice the run (a deque of tuples
    once held four times the ring's size)."""
    from nutmon.service.estimators import BlockAverager

    blocks = BlockAverager(length=2, channels=3, max_blocks=64)
    for i in range(2 * 640):
        blocks.add(float(i), (float(i), 2.0 * i, 3.0 * i))
    t, y = blocks.arrays()
    assert len(blocks) == 64 and blocks.added == 640 and t.shape == (64,) and y.shape == (64, 3)
    assert t[0] == 2 * (640 - 64) + 0.5 and np.all(np.diff(t) == 2.0) and np.all(y[:, 1] == 2.0 * t)
    msgs = [
        (m.key, m.data)
        for m in read_messages(RECORDINGS / "galileo_high_spin.mcap")
        if m.schema in ("config", "telemetry")
    ]
    settings = MonitorSettings(max_blocks=512)

    def run(monitor: Monitor, seconds: float) -> None:
        for key, data in msgs[: int(len(msgs) * seconds / 7200)]:
            craft = key.split("/")[1]
            if key.endswith("config"):
                monitor.configure_bytes(data, craft)
            else:
                monitor.telemetry_bytes(data, craft)

    # the craft's state itself, walked object by object (not the process's allocations, which other
    # threads and numba's first loads share): after 1500 s (the window full) and twice as long
    sizes = []
    for seconds in (1500.0, 3000.0):
        monitor = Monitor(settings)
        run(monitor, seconds)
        (craft,) = monitor.crafts.values()
        assert len(craft.window.blocks) == settings.max_blocks  # the window is full
        sizes.append(_state_size(craft))
    assert sizes[0] < 200_000, sizes
    assert abs(sizes[1] - sizes[0]) < 0.05 * sizes[0], sizes  # nothing that grows with the run


def _state_size(root: object) -> int:
    """Bytes held by `root` and what it alone refers to (numpy arrays by their buffers); shared things
    (classes, functions, modules, the settings and the spacecraft description) are not counted."""
    import gc
    import types

    from nutmon.sim.model.spacecraft import MassProperties, Spacecraft

    shared = (
        type,
        types.ModuleType,
        types.FunctionType,
        types.BuiltinFunctionType,
        MonitorSettings,
        Spacecraft,
        MassProperties,
    )
    seen, stack, total = set(), [root], 0
    while stack:
        obj = stack.pop()
        if id(obj) in seen or isinstance(obj, shared):
            continue
        seen.add(id(obj))
        if isinstance(obj, np.ndarray):
            total += obj.nbytes if obj.base is None else 0
            if obj.base is not None:
                stack.append(obj.base)
            continue
        total += sys.getsizeof(obj)
        stack.extend(gc.get_referents(obj))
    return total


def test_in_nutmon_up_s_mesh_no_node_s_death_cuts_the_monitor_off(tmp_path: Path) -> None:
    """Finding 11: the recorder held `up`'s hub and the others only dialled it. With it stopped, a
    restarted simulator linked to no one, and once it was killed the monitor got nothing more (the old
    layout, same steps: 0 estimates in the 10 s after the kill). In `up`'s mesh each node dials every
    earlier one on its own port, so the new simulator reaches the monitor directly."""
    from nutmon.service.cli.up import _mesh

    hub = f"tcp/127.0.0.1:{free_port()}"
    mesh = _mesh(hub, ["record", "monitor", "sim"])
    sim = ["sim", "galileo_low_spin", "--speed", "10", "--duration", "400", *mesh["sim"]]
    procs: dict[str, subprocess.Popen] = {}
    seen: list[tuple[float, float]] = []  # (wall s, estimate t)

    def spawn(args: list[str]) -> subprocess.Popen:
        cmd = [sys.executable, "-m", "nutmon.service.cli", *args]
        return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    try:
        with zenoh.open(session_config(listen=[hub])) as up:  # `up`'s own session holds the hub
            for role, args in (
                ("record", ["record", "-o", str(tmp_path / "run.mcap"), *mesh["record"]]),
                ("monitor", ["monitor", "--quiet", *mesh["monitor"]]),
                ("sim", sim),
            ):
                procs[role] = spawn(args)
                assert wait_for_node(up, role, 60.0, lambda p=procs[role]: p.poll() is None), role
            os.kill(procs["record"].pid, signal.SIGSTOP)  # everyone's first link now leads nowhere
            procs["sim"].kill()
            procs["sim"].wait()
            procs["sim"] = spawn(sim)
            assert wait_for_node(up, "sim", 60.0, lambda: procs["sim"].poll() is None)
        procs["record"].kill()  # the hub's holder and the first node dialled are both gone
        killed = time.monotonic()
        # an observer linked to the monitor alone
        with zenoh.open(session_config(connect=[mesh["monitor"][1]])) as observer:
            observer.declare_subscriber(
                codec.monitor_key(CRAFT, "estimate"),
                lambda s: seen.append((time.monotonic(), json.loads(s.payload.to_bytes())["t"])),
            )
            time.sleep(6.0)
    finally:
        for proc in procs.values():
            proc.kill()
            proc.wait()
    after = [t for wall, t in seen if wall > killed + 1.0]
    assert len(after) >= 20, seen  # the new simulator's telemetry at x10 gives 10 estimates per wall s
    assert after == sorted(after)
