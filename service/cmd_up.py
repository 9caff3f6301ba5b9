"""`nutmon up [SCENARIO]`: the live system in one command: simulator, monitor and recorder as separate
processes on one loopback Zenoh hub, a live status line, a clean stop, a finished recording, a summary."""

from __future__ import annotations

import argparse
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from nutmon.sim.tomlcheck import InputFileError

DEFAULT_SCENARIO = "galileo_low_spin"
DEFAULT_SPEED = 20.0


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "up",
        help="live demo: simulator + monitor + recorder, status line, recording",
        description="Starts `nutmon record`, `nutmon monitor` and `nutmon sim` as separate processes "
        "on a loopback Zenoh hub, shows the nutation, the tau estimate against the prediction and "
        "the events as they come, and on Ctrl-C or at the scenario's end stops them all cleanly.",
    )
    p.add_argument(
        "scenario",
        nargs="?",
        default=DEFAULT_SCENARIO,
        help=f"scenario file or shipped name (default {DEFAULT_SCENARIO})",
    )
    p.add_argument(
        "--speed",
        type=float,
        default=DEFAULT_SPEED,
        help=f"simulated seconds per wall second (default {DEFAULT_SPEED:g})",
    )
    p.add_argument("--duration", type=float, metavar="S", help="run length, overrides the scenario's")
    p.add_argument("-o", "--output", type=Path, help="recording (default run-<scenario>.mcap)")
    p.add_argument("--port", type=int, default=0, help="hub port on 127.0.0.1 (default: a free one)")
    p.add_argument(
        "--view",
        action="store_true",
        help="also open the Rerun view (native viewer with a display, else the web viewer on "
        "http://127.0.0.1:9090)",
    )
    p.set_defaults(run=run)


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def spawn_nutmon(args: list[str]) -> subprocess.Popen:
    """`nutmon ARGS...` as a child process with this interpreter; its stderr piped (text), stdout dropped."""
    return subprocess.Popen(
        [sys.executable, "-m", "nutmon.service.cli", *args],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )


def _deg(x: float | None) -> str:
    return "-" if x is None else f"{math.degrees(x):.4f} deg"


def _num(x: float | None, unit: str = "s") -> str:
    return "-" if x is None else f"{x:.4g} {unit}"


def run(args: argparse.Namespace) -> int:
    import zenoh

    from nutmon.schemas import codec
    from nutmon.service.recording import recording_info
    from nutmon.sim.bus import session_config
    from nutmon.sim.scenario import load_scenario

    scenario = load_scenario(args.scenario)  # fail early, with the loader's message, on a bad file
    if not args.speed > 0:
        raise InputFileError([f"--speed: must be positive, got {args.speed}"], "nutmon up")
    craft = scenario.craft_id
    name = Path(str(args.scenario)).stem
    output = args.output or Path(f"run-{name}.mcap")
    port = args.port or _free_port()
    hub = f"tcp/127.0.0.1:{port}"
    peer = ["--connect", hub, "--listen", "tcp/127.0.0.1:0"]
    tty = sys.stdout.isatty()
    print(f"nutmon up: {scenario.name} ({craft}) at x{args.speed:g}, hub {hub}, recording {output}")
    print("  (the first run on a machine compiles the dynamics: about 30 s before the simulator starts)")

    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    procs: dict[str, subprocess.Popen] = {}
    estimate: dict | None = None
    events: list[dict] = []
    try:
        procs["record"] = spawn_nutmon(["record", "-o", str(output), "--listen", hub])
        time.sleep(1.0)
        procs["monitor"] = spawn_nutmon(["monitor", "--quiet", *peer])
        if args.view:
            from nutmon.service.cmd_view import _has_display

            procs["view"] = spawn_nutmon(["view", *([] if _has_display() else ["--web"]), *peer])
            if not _has_display():
                print("  Rerun web viewer: http://127.0.0.1:9090")
        time.sleep(1.0)
        sim_args = ["sim", str(args.scenario), "--speed", f"{args.speed:g}", *peer]
        if args.duration is not None:
            sim_args += ["--duration", f"{args.duration:g}"]
        procs["sim"] = spawn_nutmon(sim_args)
        with zenoh.open(session_config(connect=[hub])) as session:
            est_sub = session.declare_subscriber(
                codec.monitor_key(craft, "estimate"), zenoh.handlers.FifoChannel(4096)
            )
            ev_sub = session.declare_subscriber(
                codec.monitor_key(craft, "event"), zenoh.handlers.FifoChannel(4096)
            )
            last_print = 0.0
            while not stop.is_set():
                while (s := est_sub.try_recv()) is not None:
                    estimate = codec.decode(s.payload.to_bytes())
                while (s := ev_sub.try_recv()) is not None:
                    ev = codec.decode(s.payload.to_bytes())
                    events.append(ev)
                    line = (
                        f"t={ev['t']:8.1f} s  {ev['severity']:11s} {ev['name']} {ev['state']}: {ev['text']}"
                    )
                    print(("\r\033[K" if tty else "") + line)
                now = time.monotonic()
                if estimate is not None and (now - last_print > (0.25 if tty else 5.0)):
                    last_print = now
                    e, p = estimate, estimate["predicted"]
                    lo, hi = e["tau_95"]
                    status = (
                        f"t={e['t']:8.1f} s  nutation {_deg(e['nutation_angle'])}  tau {_num(e['tau'])} "
                        f"[{_num(lo)}, {_num(hi)}] vs predicted {_num(p['tau_exact'])} "
                        f"(Eq. 30: {_num(p['tau_eq30_lambda0'])}/{_num(p['tau_eq30_improved'])})  "
                        f"{e['state']}  events {len(events)}"
                    )
                    print(("\r\033[K" + status) if tty else status, end="" if tty else "\n", flush=True)
                if procs["sim"].poll() is not None:
                    time.sleep(1.0)  # let the monitor and recorder take the last messages
                    while (s := est_sub.try_recv()) is not None:
                        estimate = codec.decode(s.payload.to_bytes())
                    break
                stop.wait(0.05)
            est_sub.undeclare()
            ev_sub.undeclare()
        if tty:
            print()
    finally:
        for key in ("sim", "monitor", "view", "record"):
            proc = procs.get(key)
            if proc is not None and proc.poll() is None:
                proc.send_signal(signal.SIGINT)
                try:
                    proc.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    proc.kill()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    failures = {k: p.returncode for k, p in procs.items() if p.returncode not in (0, None)}
    for key, code in failures.items():
        err = procs[key].stderr.read() if procs[key].stderr else ""
        print(f"nutmon up: {key} exited with {code}:\n{err[-2000:]}", file=sys.stderr)
    print("\nSummary")
    if output.exists():
        info = recording_info(output)
        total = sum(info.channels.values())
        print(
            f"  recording {output}: {total} messages on {len(info.channels)} channels, message time "
            f"{_num(info.start_t)} .. {_num(info.end_t)}, {sum(info.gaps.values())} telemetry samples missing"
        )
    if estimate is not None:
        p = estimate["predicted"]
        lo, hi = estimate["tau_95"]
        print(
            f"  last estimate (t = {estimate['t']:.1f} s): {estimate['state']}, tau {_num(estimate['tau'])} "
            f"(95 % {_num(lo)} .. {_num(hi)}) vs exact {_num(p['tau_exact'])}; "
            f"nutation {_deg(estimate['nutation_angle'])}; margin {p['stability_margin']:.3g}"
        )
    raised = [e for e in events if e["state"] == "raised"]
    names = ", ".join(sorted({e["name"] for e in raised})) or "none"
    print(f"  events: {len(events)} ({len(raised)} raised: {names})")
    print(f"  look into it: nutmon recording info {output}; nutmon monitor --input {output}")
    return 1 if failures else 0
