"""`nutmon replay` onto a live bus: a recording of a commanded run re-sends telemetry, truth and
configuration, never its commands unless --include-commands names the craft, and never the monitor's
outputs or acks unless --include-outputs."""

from __future__ import annotations

import dataclasses
import threading
import time
from pathlib import Path

import pytest
import zenoh

from nutmon.schemas import codec
from nutmon.schemas.bus import session_config
from nutmon.service.cli import main
from nutmon.service.cli.recording import ReplaySelection, left_out
from nutmon.service.recording.mcap import RecordingWriter
from nutmon.sim.dynamics.messages import scenario_traffic
from nutmon.sim.dynamics.runner import Simulation
from nutmon.sim.files.scenario import load_scenario
from nutmon.sim.node import SimNode
from support import free_port

pytestmark = pytest.mark.bus  # Zenoh sessions

CRAFT = "galileo-like"


def _commanded_recording(path: Path) -> None:
    """What a live run that an operator commanded leaves: the simulator's traffic, a spring command with
    its ack, a lockout command, and a monitor event."""
    sim = Simulation(dataclasses.replace(load_scenario("galileo_low_spin"), duration=3.0))
    writer = RecordingWriter(path, writer="test")
    for key, msg in scenario_traffic(sim):
        t_ns = round(msg.t * 1e9)
        writer.add(key, codec.encode(msg), t_ns)
        if key == codec.telemetry_key(CRAFT) and msg.seq == 10:
            writer.add(
                codec.command_key(CRAFT, "spring"), codec.encode({"id": "old-1", "setting": "high"}), t_ns
            )
            ack = {"craft": CRAFT, "t": msg.t, "seq": 0, "command": "spring", "id": "old-1"}
            ack |= {"accepted": True, "reason": "spring set to high"}
            writer.add(codec.ack_key(CRAFT, "spring"), codec.encode(ack), t_ns)
            writer.add(
                codec.command_key(CRAFT, "lockout"), codec.encode({"id": "old-2", "locked": True}), t_ns
            )
    writer.finish()


def _replay(path: Path, port: int, *options: str) -> int:
    return main(
        ["replay", str(path), "--as-fast-as-possible", "--connect", f"tcp/127.0.0.1:{port}", *options]
    )


def test_a_replay_onto_a_live_simulator_sends_no_command_unless_named(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "commanded.mcap"
    _commanded_recording(path)
    port = free_port()
    with (
        zenoh.open(session_config(listen=[f"tcp/127.0.0.1:{port}"])) as hub,
        zenoh.open(session_config(connect=[f"tcp/127.0.0.1:{port}"])) as sim_session,
    ):
        commands = hub.declare_subscriber("nutmon/**/cmd/**", zenoh.handlers.FifoChannel(10_000))
        outputs = hub.declare_subscriber("nutmon/*/monitor/**", zenoh.handlers.FifoChannel(10_000))
        node = SimNode(sim_session, dataclasses.replace(load_scenario("galileo_low_spin"), duration=600.0))
        thread = threading.Thread(target=node.run, daemon=True)
        thread.start()
        time.sleep(0.5)

        assert _replay(path, port) == 0
        assert "leaving out 1 ack message, 2 command messages" in capsys.readouterr().err
        time.sleep(1.0)
        assert commands.try_recv() is None and outputs.try_recv() is None  # nothing reached the vehicle

        # a wrong or absent craft id sends nothing and says why
        assert _replay(path, port, "--include-commands", "other-craft") == 2
        assert "holds no command to 'other-craft'" in capsys.readouterr().err
        time.sleep(0.5)
        assert commands.try_recv() is None

        # named in so many words: the commands go, and the live simulator acts on them
        assert _replay(path, port, "--include-commands", CRAFT) == 0
        deadline = time.monotonic() + 20
        acks: list[dict] = []
        while time.monotonic() < deadline and len(acks) < 2:
            while (s := commands.try_recv()) is not None:
                if str(s.key_expr).endswith("/ack"):
                    acks.append(codec.decode(s.payload.to_bytes()))
            time.sleep(0.05)
        node.stop()
        thread.join(timeout=10)
    assert sorted((a["id"], a["accepted"]) for a in acks) == [("old-1", True), ("old-2", True)]


def test_what_a_replay_selects_by_key() -> None:
    default = ReplaySelection()
    for key in ("telemetry", "truth", "config"):
        assert default.takes(codec.key(CRAFT, key))
    for key in (codec.command_key(CRAFT, "spring"), codec.ack_key(CRAFT, "spring"), "nutmon/x/monitor/event"):
        assert not default.takes(key)
    assert ReplaySelection(outputs=True).takes(codec.monitor_key(CRAFT, "estimate"))
    assert ReplaySelection(outputs=True).takes(codec.ack_key(CRAFT, "lockout"))
    assert not ReplaySelection(outputs=True).takes(codec.command_key(CRAFT, "lockout"))
    named = ReplaySelection(commands_to=CRAFT)
    assert named.takes(codec.command_key(CRAFT, "lockout"))
    assert not named.takes(codec.command_key("another", "lockout"))
    assert not default.takes("elsewhere/galileo-like/telemetry")
    assert not ReplaySelection(only="/truth").takes(codec.telemetry_key(CRAFT))


def test_left_out_counts_by_message_type(tmp_path: Path) -> None:
    path = tmp_path / "commanded.mcap"
    _commanded_recording(path)
    assert left_out(path, ReplaySelection()) == {"command": 2, "ack": 1}
    assert left_out(path, ReplaySelection(outputs=True, commands_to=CRAFT)) == {}
    assert left_out(path, ReplaySelection(only="/telemetry")) == {}
