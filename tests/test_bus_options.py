"""Bus options: safe defaults whatever a zenoh config file leaves out, clear errors (exit 2) for bad
files and endpoints, a warning when a node listens beyond loopback."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from nutmon.schemas.bus import session_config
from nutmon.schemas.errors import UsageError
from nutmon.service.cli import main
from support import free_port

pytestmark = pytest.mark.bus  # Zenoh sessions or child processes


def _write(path: Path, doc: dict) -> Path:
    path.write_text(json.dumps(doc))
    return path


def test_a_file_that_says_nothing_about_listen_or_scouting_keeps_loopback_and_no_multicast(
    tmp_path: Path,
) -> None:
    cfg = session_config(_write(tmp_path / "c.json5", {"connect": {"endpoints": ["tcp/127.0.0.1:7447"]}}))
    assert json.loads(cfg.get_json("listen/endpoints")) == ["tcp/127.0.0.1:0"]
    assert json.loads(cfg.get_json("scouting/multicast/enabled")) is False
    assert json.loads(cfg.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7447"]


def test_anything_wider_only_when_asked_for_and_then_with_a_warning(tmp_path: Path) -> None:
    doc = {"listen": {"endpoints": ["tcp/0.0.0.0:7450"]}, "scouting": {"multicast": {"enabled": True}}}
    warnings: list[str] = []
    cfg = session_config(_write(tmp_path / "w.json5", doc), warn=warnings.append)
    assert json.loads(cfg.get_json("listen/endpoints")) == ["tcp/0.0.0.0:7450"]
    assert json.loads(cfg.get_json("scouting/multicast/enabled")) is True
    assert warnings == ["warning: listening beyond loopback: tcp/0.0.0.0:7450"]
    quiet: list[str] = []
    session_config(listen=["tcp/127.0.0.1:0"], warn=quiet.append)
    assert quiet == []


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--zenoh-config", "/nonexistent/zenoh.json5"], "No such file or directory"),
        (["--zenoh-config", "BAD"], "expected"),
        (["--connect", "garbage"], "not a Zenoh endpoint"),
        (["--listen", "127.0.0.1:7447"], "not a Zenoh endpoint"),
    ],
)
def test_bad_bus_options_are_a_clear_error_and_exit_2(
    args: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: ")
    args = [str(bad) if a == "BAD" else a for a in args]
    assert main(["monitor", *args]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and ".rs:" not in err
    with pytest.raises(UsageError):
        session_config(
            Path(args[1]) if args[0] == "--zenoh-config" else None,
            connect=[args[1]] if args[0] == "--connect" else None,
            listen=[args[1]] if args[0] == "--listen" else None,
        )


def test_an_unreachable_connect_endpoint_is_reported_within_a_few_seconds() -> None:
    """Finding 10 of the robustness review: an unreachable --connect was silent. The node says so on
    stderr after 3 s, and keeps running (it connects when the other side comes)."""
    port = free_port()  # nothing listens there
    proc = subprocess.Popen(
        [sys.executable, "-m", "nutmon.service.cli", "monitor", "--connect", f"tcp/127.0.0.1:{port}"],
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stderr is not None
        t0 = time.monotonic()
        line = ""
        while "nothing reachable" not in line and time.monotonic() < t0 + 20:
            line = proc.stderr.readline()
        took = time.monotonic() - t0
        assert "nothing reachable" in line and f"127.0.0.1:{port}" in line, line
        assert took < 30.0  # a hang guard: said after 3 s
        assert proc.poll() is None  # still running
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.communicate(timeout=20)


def test_a_stop_while_waiting_for_an_unreachable_peer_ends_the_wait(capsys) -> None:
    """A node of `nutmon up` whose parent was SIGKILLed gets SIGTERM (its parent-death signal), often
    while it still waits for a peer that is gone: the wait (3 s) outlived the parent and the test that
    killed it. A stop now ends the wait, the node stops at once, and no 'nothing reachable' is said."""
    import os
    import threading

    from nutmon.schemas.bus import run_node_until_signal

    class Node:
        def __init__(self) -> None:
            self.stopped = threading.Event()

        def stop(self) -> None:
            self.stopped.set()

        def run(self) -> bool:
            return self.stopped.is_set()

    config = session_config(connect=[f"tcp/127.0.0.1:{free_port()}"])  # nothing listens there
    timer = threading.Timer(1.0, lambda: os.kill(os.getpid(), signal.SIGTERM))
    t0 = time.monotonic()
    timer.start()
    try:
        stopped = run_node_until_signal(config, lambda _session: Node())
    finally:
        timer.cancel()
    took = time.monotonic() - t0
    assert stopped  # the node was built, told to stop, and ran no longer
    assert took < 30.0, took  # a hang guard; that the wait ended is the missing warning below
    assert "nothing reachable" not in capsys.readouterr().err


_SIGNAL_STORM = """
import os, signal, threading
from nutmon.schemas.bus import on_stop_signals
stop, done = threading.Event(), threading.Event()
def storm():
    while not done.is_set():
        os.kill(os.getpid(), signal.SIGTERM)
shooter = threading.Thread(target=storm)
with on_stop_signals(stop.set):
    shooter.start()
    for _ in range(100_000):  # a node's loop: waits on its stop event, which the signals set
        stop.wait(0)
    done.set()
    shooter.join()
print("ok")
"""


def test_stop_signals_never_deadlock_a_thread_waiting_on_its_stop_event() -> None:
    """A handler runs in the main thread between bytecodes, also inside `Event.wait` while that holds
    the event's lock: a handler that set the event itself waited for ever on its own thread (`nutmon
    up`'s recorder hung so, 1 SIGKILL test in 13). A storm of SIGTERMs at a thread that waits on its
    stop event: it hung within a second when the handler called the callback; it now gets through."""
    out = subprocess.run([sys.executable, "-c", _SIGNAL_STORM], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr[-2000:]


def _client(port: int):
    import zenoh

    cfg = zenoh.Config()
    cfg.insert_json5("mode", '"client"')
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    return zenoh.open(cfg)


def test_nutmon_router_routes_between_clients_and_joins_another_router() -> None:
    """Two sites: a router each, the second connected to the first. A client of one site publishes, a
    client of the other receives; SIGTERM stops both routers (exit 0)."""
    import zenoh

    a, b = free_port(), free_port()
    cli = [sys.executable, "-m", "nutmon.service.cli", "router"]
    first = subprocess.Popen([*cli, "--listen", f"tcp/127.0.0.1:{a}"], stderr=subprocess.PIPE, text=True)
    second = subprocess.Popen(
        [*cli, "--listen", f"tcp/127.0.0.1:{b}", "--connect", f"tcp/127.0.0.1:{a}"],
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        for proc in (first, second):
            assert proc.stderr is not None
            assert "listening on" in proc.stderr.readline()
        with _client(a) as ground, _client(b) as spacecraft:
            sub = ground.declare_subscriber("nutmon/x/telemetry", zenoh.handlers.FifoChannel(64))
            pub = spacecraft.declare_publisher("nutmon/x/telemetry")
            got = None
            deadline = time.monotonic() + 20
            while got is None and time.monotonic() < deadline:
                pub.put(b'{"t": 1}')
                time.sleep(0.2)
                got = sub.try_recv()
            assert got is not None and got.payload.to_bytes() == b'{"t": 1}'
    finally:
        for proc in (second, first):
            proc.send_signal(signal.SIGTERM)
    assert second.wait(timeout=30) == 0 and first.wait(timeout=30) == 0


def test_declared_keys_declare_what_recurs_within_a_bound_and_route_it() -> None:
    """DeclaredKeys (issue 13): a key seen `after` times is declared to the session (Zenoh then routes
    its samples in constant time), an id seen once is not (a flood of invented ids costs no
    declarations), at most `limit` are declared (the oldest undeclared first), and samples on declared
    keys still arrive."""
    import zenoh

    from nutmon.schemas.bus import DeclaredKeys

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with (
        zenoh.open(session_config(listen=[endpoint])) as a,
        zenoh.open(session_config(connect=[endpoint])) as b,
    ):
        sub = a.declare_subscriber("fleet/**", zenoh.handlers.FifoChannel(1000))
        keys = DeclaredKeys(a, limit=3, after=4)
        for i in range(6):  # x recurs through ids seen once (the counts are bounded too: theirs go)
            if i % 2 == 0:
                keys.seen("fleet/x/telemetry")
            keys.seen(f"fleet/flood-{i}/telemetry")
        assert len(keys) == 0
        keys.seen("fleet/x/telemetry")  # its 4th sighting
        keys.declare("fleet/y/telemetry")
        keys.declare("fleet/z/telemetry")
        assert len(keys) == 3 and "fleet/x/telemetry" in keys
        keys.declare("fleet/w/telemetry")
        assert len(keys) == 3 and "fleet/x/telemetry" not in keys and "fleet/w/telemetry" in keys
        time.sleep(0.5)
        for craft in "wxyz":
            b.put(f"fleet/{craft}/telemetry", craft.encode())
        deadline = time.monotonic() + 5.0
        got = set()
        while len(got) < 4 and time.monotonic() < deadline:
            if (s := sub.try_recv()) is not None:
                got.add(s.payload.to_bytes())
            else:
                time.sleep(0.01)
        keys.close()
        assert got == {b"w", b"x", b"y", b"z"} and len(keys) == 0


def test_a_port_whose_session_just_closed_is_free_for_the_next_hub() -> None:
    """A hub that has just stopped leaves its connections in TIME_WAIT for a minute: Zenoh can listen on
    the port again, so `port_free` must say so (it said taken, and a second `nutmon up` joined a bus no
    one held); a port with a listener is still taken."""
    import zenoh

    from nutmon.schemas.bus import port_free

    port = free_port()
    hub = zenoh.open(session_config(listen=[f"tcp/127.0.0.1:{port}"]))
    node = zenoh.open(session_config(connect=[f"tcp/127.0.0.1:{port}"]))
    time.sleep(0.5)
    assert not port_free(port)
    hub.close()  # the listening side closes first: its side of the connection waits in TIME_WAIT
    time.sleep(0.3)
    node.close()
    assert port_free(port)
    with zenoh.open(session_config(listen=[f"tcp/127.0.0.1:{port}"])):
        assert not port_free(port)


def test_a_stop_whose_exception_was_lost_during_the_set_up_is_delivered_once_stops_are_taken() -> None:
    """nutmon's SIGTERM handler raises, and a raise inside a callback of the import system is printed as
    ignored and lost (CI: `nutmon view` SIGTERMed while importing waited for ever); its `pending` flag is
    not: `on_stop_signals` delivers the stop as soon as it takes over."""
    import importlib
    import signal
    import threading

    from nutmon.schemas.bus import on_stop_signals

    cli_main = importlib.import_module("nutmon.service.cli.main")

    handler = cli_main._stop_signal
    previous = signal.signal(signal.SIGTERM, handler)
    try:
        stopped = threading.Event()
        handler.pending = True
        with on_stop_signals(stopped.set):
            assert stopped.wait(5.0)
        handler.pending = False
        again = threading.Event()
        with on_stop_signals(again.set):
            assert not again.wait(0.2)  # no stop pending: none delivered
    finally:
        handler.pending = False
        signal.signal(signal.SIGTERM, previous)
