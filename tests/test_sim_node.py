"""The simulator node on a loopback Zenoh bus: messages valid against schemas/, late joiners, commands
and acks, duplicate ids refused, clean shutdown on SIGTERM."""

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
from collections import defaultdict
from collections.abc import Iterator

import jsonschema
import pytest
import zenoh

from nutmon.schemas import codec
from nutmon.schemas.bus import session_config
from nutmon.sim.files.scenario import load_scenario
from nutmon.sim.files.spacecraft_file import spacecraft_from_dict
from nutmon.sim.node import NodeError, SimNode
from support import contract_validator, free_port

pytestmark = pytest.mark.bus  # Zenoh sessions or child processes

CRAFT = "galileo-like"
CLI = [sys.executable, "-m", "nutmon.service.cli"]


@pytest.fixture
def port() -> int:
    return free_port()


def _listen(port: int) -> zenoh.Config:
    return session_config(listen=[f"tcp/127.0.0.1:{port}"])


def _connect(port: int) -> zenoh.Config:
    return session_config(connect=[f"tcp/127.0.0.1:{port}"])


def _scenario(duration: float, name: str = "galileo_low_spin"):
    return dataclasses.replace(load_scenario(name), duration=duration)


def _drain(sub) -> list[tuple[str, dict]]:
    """Everything received, decoded; the test's own commands (seen by its own subscriber) left out."""
    out = []
    while (s := sub.try_recv()) is not None:
        key = str(s.key_expr)
        if codec.schema_for_key(key) != "command":
            out.append((key, codec.decode(s.payload.to_bytes())))
    return out


def _validate(key: str, doc: dict) -> None:
    name = codec.schema_for_key(key)
    assert name is not None, key
    contract_validator(name).validate(doc)


def _start(node: SimNode) -> threading.Thread:
    thread = threading.Thread(target=node.run, daemon=True)
    thread.start()
    return thread


def test_node_publishes_schema_valid_messages(port: int) -> None:
    with zenoh.open(_listen(port)) as a, zenoh.open(_connect(port)) as b:
        sub = b.declare_subscriber(f"nutmon/{CRAFT}/**", zenoh.handlers.FifoChannel(100_000))
        time.sleep(0.5)
        node = SimNode(a, _scenario(20.0), speed=None)
        _start(node).join(timeout=60)
        time.sleep(0.5)
        messages = _drain(sub)
    by_key = defaultdict(list)
    for key, doc in messages:
        _validate(key, doc)
        by_key[key].append(doc)
    telemetry = by_key[codec.telemetry_key(CRAFT)]
    assert [m["seq"] for m in telemetry] == list(range(1, 201))
    assert telemetry[-1]["t"] == pytest.approx(20.0)
    assert len(by_key[codec.truth_key(CRAFT)]) == 20
    (config,) = by_key[codec.config_key(CRAFT)]
    assert config["reason"] == "start" and config["spring"] == "low"
    assert spacecraft_from_dict(config["spacecraft"]) == _scenario(20.0).spacecraft
    assert node.stats.telemetry == 200


def test_late_joiner_gets_the_configuration_from_the_queryable(port: int) -> None:
    with zenoh.open(_listen(port)) as a:
        node = SimNode(a, _scenario(60.0), speed=2.0)
        thread = _start(node)
        time.sleep(1.0)
        with zenoh.open(_connect(port)) as late:
            time.sleep(0.5)
            replies = [r.ok for r in late.get(codec.config_key(CRAFT), timeout=3.0) if r.ok is not None]
        node.stop()
        thread.join(timeout=10)
    assert len(replies) == 1
    doc = codec.decode(replies[0].payload.to_bytes())
    _validate(codec.config_key(CRAFT), doc)
    assert doc["reason"] == "query" and doc["t"] > 0


@contextlib.contextmanager
def _commanded(port: int) -> Iterator[tuple[zenoh.Session, SimNode, list[tuple[str, dict]]]]:
    """A simulator node at x20 on a loopback bus: yields (the commanding session, the node, the list that
    receives everything the node published once the block ends and the node has stopped)."""
    messages: list[tuple[str, dict]] = []
    with zenoh.open(_listen(port)) as a, zenoh.open(_connect(port)) as b:
        sub = b.declare_subscriber(f"nutmon/{CRAFT}/**", zenoh.handlers.FifoChannel(100_000))
        time.sleep(0.5)
        node = SimNode(a, _scenario(600.0), speed=20.0)
        thread = _start(node)
        time.sleep(0.5)
        yield b, node, messages
        time.sleep(1.5)
        node.stop()
        thread.join(timeout=10)
        time.sleep(0.3)
        messages += _drain(sub)


def test_commands_are_applied_and_acknowledged(port: int) -> None:
    with _commanded(port) as (b, _, messages):
        b.put(codec.command_key(CRAFT, "spring"), codec.encode({"id": "c1", "setting": "high"}))
        b.put(codec.command_key(CRAFT, "spring"), codec.encode({"id": "c2", "setting": "medium"}))
        b.put(codec.command_key(CRAFT, "lockout"), b"{not json")
        b.put(codec.command_key(CRAFT, "lockout"), codec.encode({"id": "c3", "locked": True}))
    for key, doc in messages:
        _validate(key, doc)
    acks = [d for k, d in messages if k.endswith("/ack")]
    assert [(a["id"], a["command"], a["accepted"]) for a in acks] == [
        ("c1", "spring", True),
        ("c2", "spring", False),
        (None, "lockout", False),
        ("c3", "lockout", True),
    ]
    assert "medium" in acks[1]["reason"] and "unreadable" in acks[2]["reason"]
    configs = [d["reason"] for k, d in messages if k == codec.config_key(CRAFT)]
    assert configs == ["start", "spring", "lockout"]
    telemetry = [d for k, d in messages if k == codec.telemetry_key(CRAFT)]
    assert telemetry[0]["spring"] == "low" and not telemetry[0]["locked"]
    assert telemetry[-1]["spring"] == "high" and telemetry[-1]["locked"]
    switch = next(d for d in telemetry if d["spring"] == "high")
    assert switch["t"] > acks[0]["t"]  # applied from the next sample: message time, not wall time


def test_a_second_simulator_for_the_same_craft_is_refused(port: int) -> None:
    with zenoh.open(_listen(port)) as a, zenoh.open(_connect(port)) as b:
        first = SimNode(a, _scenario(60.0), speed=1.0)
        thread = _start(first)
        time.sleep(1.0)
        with pytest.raises(NodeError, match="already on the bus"):
            SimNode(b, _scenario(60.0), speed=1.0).run()
        first.stop()
        thread.join(timeout=10)
        assert not thread.is_alive()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_stops_the_node_cleanly(port: int, sig: signal.Signals) -> None:
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "nutmon.service.cli",
            "sim",
            "galileo_low_spin",
            "--speed",
            "1",
            "--listen",
            f"tcp/127.0.0.1:{port}",
        ],
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    try:
        assert proc.stderr is not None
        first = proc.stderr.readline()
        assert "nutmon sim: galileo-low-spin" in first
        time.sleep(2.0)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=15)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "done at t = " in err and "Traceback" not in err


def _nutmon_cmd(port: int, *argv: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [*CLI, "cmd", *argv, "--connect", f"tcp/127.0.0.1:{port}"],
        capture_output=True,
        text=True,
        timeout=60,
    )


def test_nutmon_cmd_sends_waits_for_the_ack_and_exits_with_its_outcome(port: int) -> None:
    """`nutmon cmd CRAFT spring high` / `lockout on`: accepted -> 0 with the ack printed; the simulator's
    acks count per ack key (spring 0, 1; lockout 0); a craft nobody serves -> 3 after --timeout."""
    with zenoh.open(_listen(port)) as a:
        node = SimNode(a, _scenario(3600.0), speed=5.0)
        thread = _start(node)
        try:
            spring = _nutmon_cmd(port, CRAFT, "spring", "high", "--json")
            again = _nutmon_cmd(port, CRAFT, "spring", "high")
            lockout = _nutmon_cmd(port, CRAFT, "lockout", "on", "--json")
            nobody = _nutmon_cmd(port, "no-such-craft", "lockout", "off", "--timeout", "2")
        finally:
            node.stop()
            thread.join(timeout=10)
    assert spring.returncode == 0, spring.stderr
    ack = json.loads(spring.stdout)
    jsonschema.validate(ack, codec.schema("ack"))
    assert ack["accepted"] and ack["command"] == "spring" and ack["seq"] == 0 and "high" in ack["reason"]
    assert again.returncode == 0 and "accepted" in again.stdout and "already high" in again.stdout
    assert "(ack 1)" in again.stdout
    ack = json.loads(lockout.stdout)
    assert lockout.returncode == 0 and ack["command"] == "lockout" and ack["seq"] == 0
    assert node.sim.spring == "high" and node.sim.locked
    assert nobody.returncode == 3 and "no ack from no-such-craft" in nobody.stderr


def test_nutmon_cmd_exits_1_on_a_rejection_and_2_on_a_bad_value(port: int) -> None:
    """A flight computer that refuses: the ack's reason is printed and the status is 1. Another
    client's ack on the same key (a different id) is not taken for ours."""
    with zenoh.open(_listen(port)) as fc:
        commands = fc.declare_subscriber(codec.command_key(CRAFT, "lockout"), zenoh.handlers.FifoChannel(16))
        proc = subprocess.Popen(
            [*CLI, "cmd", CRAFT, "lockout", "on", "--id", "op-7", "--connect", f"tcp/127.0.0.1:{port}"],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        deadline = time.monotonic() + 30
        while (sample := commands.try_recv()) is None and time.monotonic() < deadline:
            time.sleep(0.01)
        assert sample is not None, "the command never arrived"
        assert codec.decode(sample.payload.to_bytes()) == {"id": "op-7", "locked": True}
        key = codec.ack_key(CRAFT, "lockout")
        for seq, (cid, accepted) in enumerate([("someone-else", True), ("op-7", False)]):
            reason = "lockout inhibited during the burn" if not accepted else "damper locked"
            doc = {"craft": CRAFT, "t": 10.0, "seq": seq, "command": "lockout", "id": cid}
            fc.put(key, codec.encode(doc | {"accepted": accepted, "reason": reason}))
        out, err = proc.communicate(timeout=30)
    assert proc.returncode == 1, err
    assert "op-7: REJECTED" in out and "inhibited during the burn" in out
    bad = subprocess.run(
        [*CLI, "cmd", CRAFT, "spring", "medium"],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert bad.returncode == 2 and "low or high" in bad.stderr


def test_the_node_acts_only_on_its_own_literal_command_keys(port: int) -> None:
    """Puts on key expressions with wildcards reach the node's subscriber (and get past a policy that
    denies nutmon/*/cmd/**): the node ignores them. A command id longer than the contract allows is not
    echoed back in the ack."""
    with _commanded(port) as (b, node, messages):
        for wild in (f"nutmon/{CRAFT}/*/lockout", "nutmon/*/cmd/lockout", "nutmon/**/lockout", "nutmon/**"):
            b.put(wild, codec.encode({"id": f"wild {wild}", "locked": True}))
        time.sleep(1.0)
        b.put(codec.command_key(CRAFT, "spring"), b'{"id": "' + b"x" * 1_000_000 + b'", "setting": "high"}')
        b.put(codec.command_key(CRAFT, "lockout"), codec.encode({"id": "literal", "locked": True}))
    acks = [d for k, d in messages if k.endswith("/ack")]
    assert [(x["command"], x["id"], x["accepted"]) for x in acks] == [
        ("spring", None, False),
        ("lockout", "literal", True),
    ]
    assert node.stats.commands_ignored == 3  # nutmon/** names no command: not even looked at
    telemetry = [d for k, d in messages if k == codec.telemetry_key(CRAFT)]
    switched = [d["t"] for d in telemetry if d["locked"]]
    assert switched and switched[0] > acks[0]["t"]  # locked only by the literal command, the last one
