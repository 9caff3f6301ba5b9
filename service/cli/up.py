"""`nutmon up [SCENARIO]`: the live system in one command: simulator, monitor and recorder as separate
processes on one loopback Zenoh hub, a live status line, a clean stop, a finished recording, a summary."""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from nutmon.schemas.errors import UsageError

__all__ = ["DEFAULT_SCENARIO", "DEFAULT_SPEED", "PARSERS", "add_parser", "run", "spawn_nutmon"]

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
    p.add_argument(
        "--port",
        type=int,
        default=0,
        help="hub port on 127.0.0.1 (default 7447, the nodes' default; taken: join the bus already there)",
    )
    p.add_argument(
        "--view",
        action="store_true",
        help="also open the Rerun view (native viewer with a display, else the web viewer on "
        "http://127.0.0.1:9090, the address printed)",
    )
    p.set_defaults(run=run)


def spawn_nutmon(args: list[str]) -> subprocess.Popen:
    """`nutmon ARGS...` as a child process with this interpreter; its stderr piped (text), stdout dropped."""
    from nutmon.service.nodes.processes import start_child

    # its own process group (a Ctrl-C reaches `up`, which stops the nodes in order) and gone if `up` dies
    return start_child(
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


_READY_TIMEOUT = 60.0  # wall s for a node to declare itself ready (a first run imports rerun, numba)


def _start(
    procs: dict[str, subprocess.Popen], session, role: str, args: list[str], stop: threading.Event
) -> None:
    """Spawn `nutmon ARGS` and wait until it declares its liveliness token; UsageError if it dies first."""
    from nutmon.schemas.bus import wait_for_node

    proc = procs[role] = spawn_nutmon(args)
    ready = wait_for_node(session, role, _READY_TIMEOUT, lambda: proc.poll() is None and not stop.is_set())
    if not ready and not stop.is_set():
        err = proc.stderr.read() if proc.poll() is not None and proc.stderr else ""
        raise UsageError(
            [f"{role}: did not start ({err.strip()[-1500:] or 'no token within the time limit'})"],
            "nutmon up",
        )


def _tau_text(e) -> str:
    """tau with its interval beside the prediction, the governing mode first: a slow real mode when one
    is measured slower than the nutation; "held" with its age when the value is not from current data."""
    p = e.predicted
    lo, hi = e.tau_95
    nutation = f"tau {_num(e.tau)} [{_num(lo)}, {_num(hi)}] vs predicted {_num(p.tau_exact)}"
    if e.tau_held:
        nutation += f" (held, {_num(e.tau_age)} old)"
    if e.growth_time is not None:  # what grows comes first, with the regime; a tau only of what decays
        glo, ghi = e.growth_time_95
        what = "wobble diverging" if e.state == "diverging" else "nutation growing"
        growth = f"{what}: e-folding {_num(e.growth_time)} s [{_num(glo)}, {_num(ghi)}], regime {p.regime}"
        return (
            growth if e.tau is None or e.state != "diverging" else f"{growth}; decaying beside it: {nutation}"
        )
    if e.slow_tau is None:
        return nutation
    slo, shi = e.slow_tau_95
    slow = f"slow mode {_num(e.slow_tau)} [{_num(slo)}, {_num(shi)}] vs predicted {_num(p.slow_real_tau)}"
    return f"{slow}; nutation {nutation}" if e.slow_tau > (e.tau or 0.0) else f"{nutation}; {slow}"


def _status(e, n_events: int, width: int | None = None) -> str:
    """The live status line from the newest estimate; with `width` (a terminal's columns) fitted into it
    (a line that wraps is redrawn on a new row each time): the Eq. 30 predictions go first, then the
    line is cut."""
    p = e.predicted
    head = f"t={e.t:8.1f} s  nutation {_deg(e.nutation_angle)}  {_tau_text(e)}"
    tail = f"  {e.state}  events {n_events}"
    full = f"{head} (Eq. 30: {_num(p.tau_eq30_lambda0)}/{_num(p.tau_eq30_improved)}){tail}"
    if width is None or len(full) < width:
        return full
    short = head + tail
    return short if len(short) < width else short[: max(width - 2, 0)] + "…"


def _status_due(estimate: Any, printed: Any, since: float, tty: bool) -> bool:
    """Whether to print the status line: on a terminal every 0.25 s (it is redrawn in place); in a log
    every 5 s, and only for an estimate newer than the last printed, so a pause of the estimates (the
    simulator starting, or finished) repeats no line. since: wall s since the last line."""
    if estimate is None:
        return False
    return since > 0.25 if tty else (estimate is not printed and since > 5.0)


@dataclass
class _Watch:
    """What `up` has seen of the monitor's outputs for its spacecraft."""

    estimate: Any = None  # the newest Estimate
    events: list[Any] = field(default_factory=list)  # EventMessage
    hinge: Any = None  # the newest Estimate whose damper-health block has a K (identified or converging)


def _compile_kernels(stop: threading.Event) -> None:
    """The dynamics and the monitor's fits compiled into numba's cache before the nodes start, when the
    cache lacks them (a first start after an install): else the simulator, loaded at once, could run a
    short scenario through while the monitor still compiles, and its nodes would each wait on their own
    compile. Said only when it happens; a stop kills the compiling child."""
    from nutmon.service.nodes.kernel_cache import compile_apart

    for kind, what in (("sim", "the dynamics"), ("monitor", "the monitor's fits")):

        def announce(missing: list[str], what: str = what) -> None:
            print(
                f"  compiling {what} ({len(missing)} kernels) into numba's cache: a first start only",
                flush=True,
            )

        compile_apart(kind, announce, stop.is_set)


# wall s `up` waits, once the simulator has ended, for the monitor's estimate of its last seconds (the
# monitor may still be working through what it queued: a loaded machine, a first start)
_CATCH_UP_S = 60.0


def _watch(
    session,
    craft: str,
    procs: dict[str, subprocess.Popen],
    stop: threading.Event,
    seen: _Watch,
    duration: float,
) -> None:
    """Print events and the status line until the simulator ends (and the monitor has estimated its
    end, or `_CATCH_UP_S` passed) or a signal stops `up`. duration: the run's message s."""
    import zenoh

    from nutmon.schemas import codec
    from nutmon.schemas.messages import Estimate, EventMessage
    from nutmon.service.monitor.events import event_line

    tty = sys.stdout.isatty()
    est_sub = session.declare_subscriber(
        codec.monitor_key(craft, "estimate"), zenoh.handlers.FifoChannel(4096)
    )
    ev_sub = session.declare_subscriber(codec.monitor_key(craft, "event"), zenoh.handlers.FifoChannel(4096))

    def drain() -> None:
        while (s := est_sub.try_recv()) is not None:
            seen.estimate = codec.decode_as(s.payload.to_bytes(), Estimate)
            if seen.estimate.identified is not None and seen.estimate.identified.k is not None:
                seen.hinge = seen.estimate
        while (s := ev_sub.try_recv()) is not None:
            ev = codec.decode_as(s.payload.to_bytes(), EventMessage)
            seen.events.append(ev)
            print(("\r\033[K" if tty else "") + event_line(ev))

    last_print, printed = 0.0, None
    try:
        while not stop.is_set():
            drain()
            now = time.monotonic()
            if _status_due(seen.estimate, printed, now - last_print, tty):
                last_print, printed = now, seen.estimate
                width = shutil.get_terminal_size().columns if tty else None
                status = _status(seen.estimate, len(seen.events), width)
                print(("\r\033[K" + status) if tty else status, end="" if tty else "\n", flush=True)
            if procs["sim"].poll() is not None:
                _catch_up(drain, seen, stop, duration, procs["monitor"])
                break
            stop.wait(0.05)
    finally:
        est_sub.undeclare()
        ev_sub.undeclare()
        if tty:
            print()


def _catch_up(
    drain: Any, seen: _Watch, stop: threading.Event, duration: float, monitor: subprocess.Popen
) -> None:
    """Wait for the monitor to estimate the run's last seconds (its estimate at most 2 s of message time
    before the end; not for a monitor that has exited), then a second for the recorder to take the last
    messages."""
    deadline = time.monotonic() + _CATCH_UP_S
    while not stop.is_set() and time.monotonic() < deadline and monitor.poll() is None:
        drain()
        if seen.estimate is not None and seen.estimate.t >= duration - 2.0:
            break
        stop.wait(0.1)
    stop.wait(1.0)
    drain()


def _stop_all(procs: dict[str, subprocess.Popen]) -> None:
    """SIGTERM to each node's process group in order (sim, monitor, view, recorder), SIGKILL after
    20 s. SIGTERM, not SIGINT: a node stopped while its Python still starts (the site module's imports)
    dies of SIGTERM quietly, where SIGINT is a fatal init error (exit 1, a traceback), taken for a
    failure. The group: a node's kernel-compiling child goes with it."""
    from nutmon.service.nodes.processes import stop_child

    for key in ("sim", "monitor", "view", "record"):
        proc = procs.get(key)
        if proc is not None:
            stop_child(proc, timeout=20.0)


def _summary(output: Path, seen: _Watch) -> None:
    from nutmon.schemas.types import EventState
    from nutmon.service.recording.mcap import recording_info

    print("\nSummary")
    if output.exists():
        info = recording_info(output)
        total = sum(info.channels.values())
        print(
            f"  recording {output}: {total} messages on {len(info.channels)} channels, message time "
            f"{_num(info.start_t)} .. {_num(info.end_t)}, {sum(info.gaps.values())} telemetry samples missing"
        )
    estimate = seen.estimate
    if estimate is not None:
        p = estimate.predicted
        margin = "-" if p.stability_margin is None else f"{p.stability_margin:.3g}"
        print(
            f"  last estimate (t = {estimate.t:.1f} s): {estimate.state}, {_tau_text(estimate)}; "
            f"nutation {_deg(estimate.nutation_angle)}; margin {margin}"
        )
    if seen.hinge is not None:  # the damper's health, as last identified (two lines: 80 columns)
        i, p = seen.hinge.identified, seen.hinge.predicted

        def g(x: float | None) -> str:
            return "-" if x is None else f"{x:.4g}"

        print(
            f"  hinge: K {g(i.k)} (design {g(p.K)}) N m/rad, b {g(i.b)} (design {g(p.b)}) N m s/rad, "
            f"{i.state}"
        )
        print(f"  measured margin {g(i.margin)} (designed {g(p.stability_margin)})")
    raised = [e for e in seen.events if e.state == EventState.RAISED]
    names = ", ".join(sorted({e.name for e in raised})) or "none"
    print(f"  events: {len(seen.events)} ({len(raised)} raised: {names})")
    print(f"  look into it: nutmon recording info {output}; nutmon monitor --input {output}")


def _mesh(hub: str, roles: list[str]) -> dict[str, list[str]]:
    """Each node's bus options in `up`: a static mesh on loopback. Every node listens on a port of its
    own and dials the hub and every node started before it (one dial per pair: two peers dialling
    each other settle on one link late). Zenoh re-dials a configured endpoint whenever its link drops,
    so a node that was paused past its lease or restarted on its port is linked to every other node
    again, directly: no node's traffic passes through another's process, and no node's death cuts
    the others apart (a peer does not route for other peers)."""
    from nutmon.schemas.bus import free_port

    own = {role: f"tcp/127.0.0.1:{free_port()}" for role in roles}
    return {
        role: [
            *("--listen", own[role]),
            *("--connect", hub),
            *(opt for earlier in roles[: roles.index(role)] for opt in ("--connect", own[earlier])),
        ]
        for role in roles
    }


def _run_system(
    session: Any,
    args: argparse.Namespace,
    scenario: Any,
    output: Path,
    mesh: dict[str, list[str]],
    procs: dict[str, subprocess.Popen],
    stop: threading.Event,
    seen: _Watch,
) -> None:
    """Start the nodes in order, each ready (its liveliness token declared) before the next, then watch
    the run until the simulator ends or a stop."""
    from nutmon.service.nodes.processes import has_display

    _start(procs, session, "record", ["record", "-o", str(output), *mesh["record"]], stop)
    # the monitor's recovery caches hold 60 wall s at this speed, as the simulator's do
    cache = ["--output-cache", f"{60.0 * args.speed:g}"]
    _start(procs, session, "monitor", ["monitor", "--quiet", *cache, *mesh["monitor"]], stop)
    if args.view:
        # waited for like the other nodes (its token once subscribed): started late, it missed the run's
        # first seconds, the monitor's first events among them (its subscriber keeps no history)
        _start(procs, session, "view", ["view", *([] if has_display() else ["--web"]), *mesh["view"]], stop)
        if not has_display():
            from nutmon.service.cli.view import GRPC_PORT, WEB_PORT, web_viewer_url

            print(f"  Rerun web viewer: {web_viewer_url('127.0.0.1', WEB_PORT, GRPC_PORT)}")
    sim_args = ["sim", str(args.scenario), "--speed", f"{args.speed:g}", *mesh["sim"]]
    if args.duration is not None:
        sim_args += ["--duration", f"{args.duration:g}"]
    procs["sim"] = spawn_nutmon(sim_args)
    duration = args.duration if args.duration is not None else scenario.duration
    _watch(session, scenario.craft_id, procs, stop, seen, duration)


JOIN_TIMEOUT = 5.0  # wall s for the bus on a taken hub port to answer before `up` says it is not one


def _check_bus_there(cfg: Any, hub: str) -> None:
    """The hub port is taken: by a Zenoh bus (a viewer started first), to be joined, or by something
    else, said at once (it was a minute of silence, then the nodes' cryptic failures)."""
    import zenoh

    from nutmon.schemas.bus import wait_for_peers

    # a handshake with a listener that never answers is given up within the wait (Zenoh's default of
    # 10 s held the probe's close that long)
    cfg.insert_json5("transport/unicast/open_timeout", json.dumps(round(JOIN_TIMEOUT * 1000)))
    with zenoh.open(cfg) as probe:
        if wait_for_peers(probe, JOIN_TIMEOUT):
            return
    raise UsageError(
        [
            f"{hub} is taken by something that is not a Zenoh bus (no Zenoh answered there in "
            f"{JOIN_TIMEOUT:g} s): stop it, or give `--port` a free port"
        ],
        "nutmon up",
    )


def run(args: argparse.Namespace) -> int:
    import zenoh

    from nutmon.schemas.bus import HUB_PORT, on_stop_signals, port_free, session_config
    from nutmon.sim.files.scenario import load_scenario

    scenario = load_scenario(args.scenario)  # fail early, with the loader's message, on a bad file
    if not args.speed > 0:
        raise UsageError([f"--speed: must be positive, got {args.speed}"], "nutmon up")
    output = args.output or Path(f"run-{Path(str(args.scenario)).stem}.mcap")
    # the documented default hub (what `nutmon view` and every node without bus options use), so a
    # viewer started before or after finds the system; if something already holds the port (a viewer
    # started first), the system joins that bus instead of failing on it
    port = args.port or HUB_PORT
    hub = f"tcp/127.0.0.1:{port}"
    joined = not port_free(port)
    roles = ["record", "monitor", *(["view"] if args.view else []), "sim"]
    mesh = _mesh(hub, roles)
    print(
        f"nutmon up: {scenario.name} ({scenario.craft_id}) at x{args.speed:g}, "
        f"{'joining the bus already on' if joined else 'hub'} {hub}, recording {output}"
    )
    stop = threading.Event()
    procs: dict[str, subprocess.Popen] = {}
    seen = _Watch()
    # `up` holds the hub (it lives as long as the system: its children die with it); the nodes link
    # to each other directly, so none of them carries another's traffic
    up_bus = session_config(connect=[hub]) if joined else session_config(listen=[hub])
    if joined:
        _check_bus_there(session_config(connect=[hub]), hub)
    try:
        with on_stop_signals(stop.set):
            _compile_kernels(stop)  # a stop meanwhile: no node is started, and `up` ends as stopped
        with on_stop_signals(stop.set), zenoh.open(up_bus) as session:
            if not stop.is_set():  # a stop during the compile: nothing to start
                _run_system(session, args, scenario, output, mesh, procs, stop, seen)
    finally:
        _stop_all(procs)
    # a node we stopped during its set-up ends with 128 + the signal (nutmon's cli), or by the signal
    # itself during Python's own start (its imports of site-packages, before nutmon runs): not failures
    ours = (signal.SIGINT, signal.SIGTERM)
    stopped = (*(128 + s for s in ours), *(-s for s in ours)) if stop.is_set() else ()
    failures = {k: p.returncode for k, p in procs.items() if p.returncode not in (0, None, *stopped)}
    for key, code in failures.items():
        err = procs[key].stderr.read() if procs[key].stderr else ""
        print(f"nutmon up: {key} exited with {code}:\n{err[-2000:]}", file=sys.stderr)
    _summary(output, seen)
    return 1 if failures else 0


PARSERS = {"up": add_parser}  # verb -> its parser's maker
