"""Benchmarks of the monitor: (1) tau estimator vs the Cramer-Rao bound (Monte Carlo), (2) throughput of
one monitor process over Zenoh on loopback, (3) latency from a telemetry message to the first estimate
that includes it.

Run: .venv/bin/python tests/benchmarks/bench_monitor.py [cost|crb|throughput|shards|latency] (default: all
but shards; `shards` runs the throughput with one process and then with two shards by key expression;
`cost` is the per-estimate cost against the window's length, in process, and the 7200-s recording at
the default estimate period against a 10-s one, as the whole `nutmon monitor --input` command and as the
core alone). `fleet [N [SPEED [MESSAGE_S]]]`: N craft at 10 Hz into
one monitor process, message time at SPEED x wall (the load of N x SPEED craft in real time).
"""

from __future__ import annotations

import dataclasses
import math
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import msgspec
import numpy as np
import zenoh

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nutmon.schemas import codec
from nutmon.schemas.bus import DeclaredKeys, session_config
from nutmon.service.estimators import fit_damped_mode
from nutmon.service.estimators.damped import damped_basis
from nutmon.service.monitor import Monitor, MonitorSettings
from nutmon.sim.dynamics.messages import config_message, telemetry_messages
from nutmon.sim.dynamics.runner import Simulation
from nutmon.sim.files.scenario import load_scenario
from records import Record
from support import free_port, without_stiction

SIGMA = 1e-4  # rad/s per sample, gyro white noise (the noisy_sensors scenario's level)


# --- (0) cost per estimate against the window's length --------------------------------------------------

RECORDINGS = Path(__file__).resolve().parents[2] / "recordings"


def _timed_run(period: float, path: Path) -> tuple[float, list[tuple[int, float]]]:
    """The monitor core over a recording's messages (decoded bytes, as live): (wall s of the whole run,
    [(window blocks, wall s) for every telemetry message that produced an estimate])."""
    from nutmon.service.monitor import MonitorSettings
    from nutmon.service.recording.mcap import read_messages

    msgs = [(m.key, m.data) for m in read_messages(path)]
    monitor = Monitor(MonitorSettings(estimate_period=period))
    per: list[tuple[int, float]] = []
    clock = time.perf_counter
    t_run = clock()
    for key, data in msgs:
        craft, kind = key.split("/")[1], codec.schema_for_key(key)
        if kind == "config":
            monitor.configure_bytes(data, craft)
        elif kind == "telemetry":
            t0 = clock()
            out = monitor.telemetry_bytes(data, craft)
            dt = clock() - t0
            if out.estimates:
                (c,) = monitor.crafts.values()
                per.append((len(c.window.blocks) if c.window is not None else 0, dt))
    return clock() - t_run, per


def _command_wall(period: float, path: Path) -> float:
    """Wall s of `nutmon monitor --quiet --input PATH --estimate-period PERIOD` (the issue's measurement:
    the whole command, start-up, reading and printing included), stdout discarded."""
    t0 = time.perf_counter()
    subprocess.run(
        [
            sys.executable,
            "-m",
            "nutmon.service.cli",
            "monitor",
            "--quiet",
            "--input",
            str(path),
            "--estimate-period",
            str(period),
        ],
        check=True,
        stdout=subprocess.DEVNULL,
    )
    return time.perf_counter() - t0


def cost(recording: str = "galileo_high_spin") -> None:
    path = RECORDINGS / f"{recording}.mcap"
    _timed_run(10.0, path)  # warm-up: imports, caches
    # interleaved, so a change in the machine's load falls on both periods alike
    runs: dict[float, list] = {1.0: [], 10.0: []}
    command: dict[float, list[float]] = {1.0: [], 10.0: []}
    for _ in range(3):
        for p in (1.0, 10.0):
            runs[p].append(_timed_run(p, path))
            command[p].append(_command_wall(p, path))
    wall = {p: statistics.median(r[0] for r in rs) for p, rs in runs.items()}
    cmd = {p: statistics.median(ws) for p, ws in command.items()}
    print(f"(0) cost per estimate, {recording} (7200 s at 2 Hz), median of 3 interleaved runs:")
    print(
        f"    `nutmon monitor --input` (the whole command): {cmd[1.0]:.2f} s at the 1-s period, "
        f"{cmd[10.0]:.2f} s at 10 s: ratio {cmd[1.0] / cmd[10.0]:.2f} (goal <= 1.5)"
    )
    print(
        f"    the core alone, in process: {wall[1.0]:.2f} s at the 1-s period, {wall[10.0]:.2f} s at 10 s: "
        f"ratio {wall[1.0] / wall[10.0]:.2f}"
    )
    record = Record("monitor_cost", {"recording": recording})
    record.add("`nutmon monitor --input`, 1-s estimate period", cmd[1.0], "s", "median of 3, interleaved")
    record.add("`nutmon monitor --input`, 10-s estimate period", cmd[10.0], "s", "median of 3, interleaved")
    record.add("the command's 1-s vs 10-s ratio", cmd[1.0] / cmd[10.0], "", "")
    record.add("the core alone, 1-s period", wall[1.0], "s", "in process")
    record.add("the core alone, 10-s period", wall[10.0], "s", "in process")
    record.add("the core's 1-s vs 10-s ratio", wall[1.0] / wall[10.0], "", "")
    per = runs[1.0][0][1]
    print("    window blocks | estimates | median ms | mean ms (refits included) | p99 ms | max ms")
    for lo, hi in ((0, 256), (256, 1024), (1024, 2048), (2048, 4096), (4096, 4097)):
        dts = np.array([dt for n, dt in per if lo <= n < hi]) * 1e3
        if len(dts):
            print(
                f"    {lo:>5}-{hi - 1:<5}   | {len(dts):>9} | {np.median(dts):9.3f} | {dts.mean():9.3f} "
                f"                | {np.percentile(dts, 99):6.2f} | {dts.max():6.2f}"
            )
            record.add(
                f"per estimate at {lo}-{hi - 1} blocks",
                float(np.median(dts)),
                "ms",
                f"mean {dts.mean():.3f}, p99 {np.percentile(dts, 99):.2f}, {len(dts)} estimates",
            )
    record.write()


# --- (1) Cramer-Rao ----------------------------------------------------------------------------------


def crb(runs: int = 200) -> None:
    sc = without_stiction(load_scenario("galileo_low_spin"))
    sc = dataclasses.replace(sc, model="linear")  # exact truth: the nutation mode is exactly a damped mode
    sim = Simulation(sc)
    block = sim.advance(10**9)
    t, truth = block.t, np.column_stack([block.rates[:, 0], block.rates[:, 1]])
    cfg = config_message(Simulation(sc), 0, "start")
    probe = Monitor()
    probe.configure(cfg)
    settle = None
    estimates = []
    rng = np.random.default_rng(12345)
    wall = []
    for _ in range(runs):
        noise = SIGMA * rng.standard_normal(truth.shape)
        monitor = Monitor()
        monitor.configure(cfg)
        t0 = time.perf_counter()
        last = None
        for i in range(len(t)):
            doc = {
                "craft": sc.craft_id,
                "t": float(t[i]),
                "seq": i + 1,
                "rates": [
                    float(truth[i, 0] + noise[i, 0]),
                    float(truth[i, 1] + noise[i, 1]),
                    float(block.rates[i, 2]),
                ],
                "beta": float(block.beta[i]),
                "spring": "low",
                "locked": False,
            }
            out = monitor.telemetry(doc)
            if out.estimates:
                last = out.estimates[-1][1]
        wall.append(time.perf_counter() - t0)
        estimates.append(codec.to_builtins(last))
        window = monitor.crafts[sc.craft_id].window
        settle = window.start + window.settle
    tau_exact = estimates[0]["predicted"]["tau_exact"]
    taus = np.array([e["tau"] for e in estimates])
    covered = np.mean([e["tau_95"][0] <= tau_exact <= (e["tau_95"][1] or math.inf) for e in estimates])
    # Cramer-Rao bound for the same data (raw samples after the settle time, known sigma), at the truth
    keep = t >= settle
    true_fit = fit_damped_mode(
        t[keep], truth[keep], np.ones(2), 1 / tau_exact, estimates[0]["nutation_frequency"]
    )
    assert true_fit is not None
    tt = t[keep] - t[keep][-1]
    alpha, lam = true_fit.alpha, true_fit.lam
    ec, es = damped_basis(tt, alpha, lam)
    ar, ai = true_fit.amp.real, true_fit.amp.imag
    n = len(tt)
    J = np.zeros((2 * n, 8))
    for c in range(2):
        rows = slice(c * n, (c + 1) * n)
        J[rows, 0] = -tt * (ec * ar[c] - es * ai[c])
        J[rows, 1] = -tt * (es * ar[c] + ec * ai[c])
        J[rows, 2 + 3 * c] = 1.0
        J[rows, 3 + 3 * c] = ec
        J[rows, 4 + 3 * c] = -es
    crb_alpha = SIGMA**2 * np.linalg.inv(J.T @ J)[0, 0]
    crb_tau = math.sqrt(crb_alpha) / alpha**2
    print(
        f"(1) tau estimator vs Cramer-Rao, {runs} runs, galileo-like low spin, "
        f"sigma = {SIGMA:g} rad/s at 10 Hz, {t[-1]:.0f} s of data:"
    )
    print(f"    exact tau {tau_exact:.3f} s (linear truth: fitted {1 / alpha:.3f} s)")
    print(
        f"    mean estimate {np.mean(taus):.3f} s (bias {np.mean(taus) - tau_exact:+.3f} s, "
        f"{(np.mean(taus) / tau_exact - 1) * 100:+.3f} %, "
        f"standard error of the mean {np.std(taus) / math.sqrt(runs):.3f} s)"
    )
    print(
        f"    std {np.std(taus, ddof=1):.4f} s; CRB {crb_tau:.4f} s; "
        f"ratio {np.std(taus, ddof=1) / crb_tau:.3f} (goal <= 1.1, issue 13)"
    )
    print(
        f"    95 % interval coverage {covered * 100:.1f} %; median reported sigma "
        f"{statistics.median(e['tau_sigma'] for e in estimates):.4f} s"
    )
    print(f"    monitor time per run: median {statistics.median(wall) * 1e3:.0f} ms")
    record = Record("monitor_crb", {"runs": runs, "sigma": SIGMA})
    record.add("tau estimator std", float(np.std(taus, ddof=1)), "s", f"{runs} Monte Carlo runs")
    record.anchor("Cramer-Rao bound on tau", crb_tau, "s", "at the truth")
    record.add("std over the bound", float(np.std(taus, ddof=1) / crb_tau), "", "goal <= 1.1")
    record.add("bias", float(np.mean(taus) - tau_exact), "s", f"exact tau {tau_exact:.3f} s")
    record.add("95 % interval coverage", covered * 100, "%", "")
    record.write()


# --- (2) and (3): one monitor process on loopback ------------------------------------------------------


def _monitor_process(port: int, spacecraft: str = "all", listen: bool = True) -> subprocess.Popen:
    # NUTMON_BENCH_PROFILE=FILE: the monitor runs under cProfile, its stats written to FILE at the stop
    profile = os.environ.get("NUTMON_BENCH_PROFILE")
    return subprocess.Popen(
        [
            sys.executable,
            *(["-m", "cProfile", "-o", profile] if profile else []),
            "-m",
            "nutmon.service.cli",
            "monitor",
            "--quiet",
            "--spacecraft",
            spacecraft,
            "--listen" if listen else "--connect",
            f"tcp/127.0.0.1:{port}",
            # NUTMON_BENCH_MONITOR_ARGS="--output-cache 32": more options for the monitor
            *os.environ.get("NUTMON_BENCH_MONITOR_ARGS", "").split(),
        ],
        stderr=subprocess.PIPE,
        text=True,
    )


def _telemetry_100hz(duration: float) -> tuple[dict, list[dict]]:
    sc = load_scenario("noisy_sensors")
    sc = dataclasses.replace(
        sc, duration=duration, sensors=msgspec.structs.replace(sc.sensors, rate_hz=100.0)
    )
    sim = Simulation(sc)
    # plain documents (the structs as JSON types): the benchmarks rename the craft and read t and seq
    cfg = codec.to_builtins(config_message(sim, 0, "start"))
    return cfg, [codec.to_builtins(m) for m in telemetry_messages(sc.craft_id, sim.advance(10**9))]


def _publish_slice(ports: list[int], crafts: list[str], duration: float, start_at: float) -> None:
    """A publisher process of `throughput`: the telemetry of `crafts` at 100 Hz, encoded beforehand and
    put as fast as the bus takes it (BLOCK), from wall time `start_at` (time.time(), shared by the
    processes); prints the seconds its puts took."""
    _, msgs = _telemetry_100hz(duration)
    payloads = [(c, msgspec.json.encode({**m, "craft": c})) for m in msgs for c in crafts]
    with zenoh.open(session_config(connect=[f"tcp/127.0.0.1:{port}" for port in ports])) as s:
        pubs = {
            c: s.declare_publisher(codec.telemetry_key(c), congestion_control=zenoh.CongestionControl.BLOCK)
            for c in crafts
        }
        time.sleep(max(start_at - time.time(), 0.0))
        t0 = time.monotonic()
        for c, p in payloads:
            pubs[c].put(p)
        print(f"{time.monotonic() - t0:.3f}", flush=True)
        # a put returns once its sample is queued: the session stays open (what is queued is still to be
        # sent) until the parent has seen the monitors finish and closes our stdin
        sys.stdin.read()


def throughput(n_craft: int = 50, duration: float = 61.0, shards: int = 1, publishers: int = 1) -> dict:
    """n_craft at 100 Hz into `shards` monitor processes (each --spacecraft 'shard-<k>-*'), put by
    `publishers` processes (each a share of the craft, payloads encoded beforehand, as fast as the bus
    takes them). The monitors' CPU (all their threads) is measured over the run: messages per CPU second
    is the capacity a core would have, whatever else shared the machine."""
    cfg, msgs = _telemetry_100hz(duration)
    crafts = [f"shard-{i % shards}-{i:03d}" for i in range(n_craft)]
    # a peer mesh: every monitor listens on its own port, and the publishers and this process connect to
    # all of them (no hop between a publisher and the shard its craft belong to)
    ports = [free_port() for _ in range(shards)]
    procs = [_monitor_process(port, f"shard-{k}-*") for k, port in enumerate(ports)]
    endpoints = [f"tcp/127.0.0.1:{port}" for port in ports]
    publishing: list[subprocess.Popen] = []
    try:
        time.sleep(3.0)
        with zenoh.open(session_config(connect=endpoints)) as s:
            received: list[tuple[float, str, bytes]] = []
            sub = s.declare_subscriber(
                "nutmon/*/monitor/housekeeping",
                lambda smp: received.append((time.monotonic(), str(smp.key_expr), smp.payload.to_bytes())),
            )
            for c in crafts:
                s.put(codec.config_key(c), codec.encode({**cfg, "craft": c}))
            time.sleep(1.0)
            start_at = time.time() + 12.0  # every publisher has encoded its payloads and declared by then
            for k in range(publishers):
                publishing.append(
                    subprocess.Popen(
                        [
                            *(sys.executable, __file__, "_publish", ",".join(map(str, ports))),
                            *(str(duration), str(start_at), ",".join(crafts[k::publishers])),
                        ],
                        stdin=subprocess.PIPE,
                        stdout=subprocess.PIPE,
                        text=True,
                    )
                )
            time.sleep(max(start_at - time.time(), 0.0))
            t0 = time.monotonic()
            cpu0 = [_proc_cpu_s(p.pid) for p in procs]
            t_pubs = [float(p.stdout.readline()) for p in publishing]  # type: ignore[union-attr]
            deadline = time.monotonic() + 120
            done: dict[str, tuple[float, dict]] = {}
            while time.monotonic() < deadline and len(done) < n_craft:
                for when, _key, data in received[:]:
                    doc = codec.decode(data)
                    if doc["t"] >= duration - 1.0 and doc["craft"] not in done:
                        done[doc["craft"]] = (when, doc)
                time.sleep(0.2)
            cpu = sum(_proc_cpu_s(p.pid) - c0 for p, c0 in zip(procs, cpu0, strict=True))
            for p in publishing:
                p.communicate(timeout=30)  # closes its stdin: it closes its session and exits
            sub.undeclare()
        if len(done) < n_craft:
            last_hk: dict[str, float] = {}
            for _, _, data in received:
                doc = codec.decode(data)
                last_hk[doc["craft"]] = max(last_hk.get(doc["craft"], 0.0), doc["t"])
            print(f"    only {len(done)} of {n_craft} craft reached t = {duration - 1:g} s; last: {last_hk}")
        t_end = max(w for w, _ in done.values())
        counted = sum(d["counters"]["received"] for _, d in done.values())
        missing = sum(d["counters"]["missing_samples"] for _, d in done.values())
        sent = n_craft * sum(1 for m in msgs if m["t"] <= min(d["t"] for _, d in done.values()))
        result = {
            "shards": shards,
            "publishers": publishers,
            "messages": n_craft * len(msgs),
            "publish_s": max(t_pubs),
            "processed_s": t_end - t0,
            "msg_per_s": n_craft * len(msgs) / (t_end - t0),
            "monitor_cpu_s": cpu,
            "msg_per_cpu_s": counted / cpu,
            "lost": sent - counted,
        }
        print(
            f"(2) throughput: {n_craft} spacecraft at 100 Hz, {n_craft * len(msgs):,} messages from "
            f"{publishers} publisher process(es) into {shards} monitor process(es) (shards by key "
            "expression):"
        )
        print(
            f"    puts took {max(t_pubs):.2f} s; processed (last housekeeping) after {t_end - t0:.2f} s -> "
            f"{result['msg_per_s']:,.0f} msg/s sustained; the monitors used {cpu:.1f} CPU s: "
            f"{result['msg_per_cpu_s']:,.0f} msg per CPU s"
        )
        print(
            f"    received by the monitors (to their last housekeeping) {counted:,} of {sent:,} sent: "
            f"{sent - counted} lost, {missing} missing by sequence"
        )
        return result
    finally:
        for proc in publishing:
            if proc.poll() is None:
                proc.kill()
        for proc in procs:
            proc.terminate()
            _, err = proc.communicate(timeout=20)
            print(f"    {err.strip().splitlines()[-1] if err.strip() else ''}")


def throughput_two_shards() -> None:
    """One monitor process, then two shards, each fed by two publisher processes (one publisher was the
    bottleneck of both before)."""
    throughput(shards=1, publishers=2)
    throughput(shards=2, publishers=2)


def latency(warm_s: float = 1800.0, measure_s: float = 120.0) -> None:
    """Put -> estimate latency with long windows: the first `warm_s` of message time go in as fast as the
    bus takes them (a replay: the windows fill), then `measure_s` paced at 100 Hz of wall time, whose
    estimates are timed from the put of the sample that triggered them (payloads encoded beforehand)."""
    cfg, msgs = _telemetry_100hz(warm_s + measure_s)
    payloads = [codec.encode(m) for m in msgs]
    first = next(i for i, m in enumerate(msgs) if m["t"] >= warm_s)
    port = free_port()
    proc = _monitor_process(port)
    try:
        time.sleep(2.0)
        with zenoh.open(session_config(connect=[f"tcp/127.0.0.1:{port}"])) as s:
            received: list[tuple[float, bytes]] = []
            sub = s.declare_subscriber(
                codec.monitor_key(cfg["craft"], "estimate"),
                lambda smp: received.append((time.monotonic(), smp.payload.to_bytes())),
            )
            pub = s.declare_publisher(
                codec.telemetry_key(cfg["craft"]), congestion_control=zenoh.CongestionControl.BLOCK
            )
            s.put(codec.config_key(cfg["craft"]), codec.encode(cfg))
            time.sleep(1.0)
            warm0 = time.monotonic()
            for data in payloads[:first]:
                pub.put(data)
            want = msgs[first - 1]["t"] - 1.0
            deadline = time.monotonic() + 600.0
            while not received or codec.decode(received[-1][1])["t"] < want:
                if time.monotonic() > deadline or proc.poll() is not None:
                    raise RuntimeError("the monitor did not work through the replayed part")
                time.sleep(0.05)  # the monitor works through the replayed part
            warm_wall = time.monotonic() - warm0
            time.sleep(1.0)
            sent: dict[int, float] = {}
            t0 = time.monotonic() - msgs[first]["t"]
            for m, data in zip(msgs[first:], payloads[first:], strict=True):  # paced at 100 Hz, wall time
                due = t0 + m["t"]
                while (now := time.monotonic()) < due:
                    time.sleep(min(due - now, 0.002))
                sent[m["seq"]] = time.monotonic()
                pub.put(data)
            time.sleep(1.0)
            sub.undeclare()
        lat = []
        for when, data in received:
            doc = codec.decode(data)
            seq = round(doc["t"] * 100)
            if doc["t"] >= warm_s and seq in sent:
                lat.append((when - sent[seq]) * 1e3)
        lat.sort()
        print(
            f"(3) latency, telemetry put -> estimate that includes it, 1 craft at 100 Hz: {warm_s:.0f} s of "
            f"message time replayed first (in {warm_wall:.1f} s: the windows long), then {measure_s:.0f} s "
            f"paced, {len(lat)} estimates:"
        )
        print(
            f"    p50 {np.percentile(lat, 50):.2f} ms, p90 {np.percentile(lat, 90):.2f} ms, "
            f"p99 {np.percentile(lat, 99):.2f} ms, max {lat[-1]:.2f} ms"
        )
        record = Record("monitor_latency", {"warm_s": warm_s, "measure_s": measure_s})
        for q in (50, 90, 99):
            record.add(
                f"telemetry put -> estimate, p{q}",
                float(np.percentile(lat, q)),
                "ms",
                f"{len(lat)} estimates",
            )
        record.add("telemetry put -> estimate, max", float(lat[-1]), "ms", "")
        record.write()
    finally:
        proc.terminate()
        proc.wait(timeout=20)


# --- (4) a fleet on one core -------------------------------------------------------------------------


def _proc_cpu_s(pid: int) -> float:
    """CPU s (user + system) a process has used so far."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _proc_rss_mb(pid: int, field: str = "VmHWM") -> float:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1]) / 1024.0
    return math.nan


GIVE_UP_S = 60.0  # wall s a fleet's publisher may fall behind its schedule before the run is abandoned


def fleet(n_craft: int = 100, speed: float = 10.0, message_s: float = 7200.0, rate_hz: float = 10.0) -> dict:
    """n_craft at rate_hz, message time at `speed` x wall: the monitor's load is that of n_craft x speed
    spacecraft in real time (messages and estimates per wall s), over message_s of message time, so the
    windows reach their full length. The telemetry is one simulated run (galileo_low_spin, gyro noise)
    with each craft's clock offset by a fraction of the estimate period, so the estimates spread over the
    period's samples as a fleet's independent clocks spread them, instead of all falling on one sample.
    Returns (and prints) what was sent and received, the monitor's CPU share, peak RSS and latency."""
    sc = load_scenario("noisy_sensors")
    sc = dataclasses.replace(
        sc,
        duration=message_s,
        sensors=msgspec.structs.replace(sc.sensors, rate_hz=rate_hz, truth_rate_hz=rate_hz),
    )
    sim = Simulation(sc)
    cfg = codec.to_builtins(config_message(sim, 0, "start"))
    msgs = [codec.to_builtins(m) for m in telemetry_messages(sc.craft_id, sim.advance(10**9))]
    crafts = [f"fleet-{i:04d}" for i in range(n_craft)]
    # spread over the estimate period: offsets within one sample period put every craft's estimate on the
    # same sample (the period's grid is absolute message time), a burst no fleet of independent clocks makes
    period = MonitorSettings().estimate_period
    offsets = [(i / n_craft) * period for i in range(n_craft)]
    offset_of = dict(zip(crafts, offsets, strict=True))
    port = free_port()
    proc = _monitor_process(port, "fleet-*")
    # wall s of each put (sample index, craft): a tick's 1,000 puts take ~15 ms, so one time per tick
    # would add its spread to the latency
    put_wall = np.full((len(msgs), n_craft), math.nan)
    index_of = {c: j for j, c in enumerate(crafts)}
    lat: list[float] = []
    late: list[bool] = []  # the estimate is from the run's second half (the windows long)
    last_t: dict[str, float] = {}
    try:
        time.sleep(3.0)
        with zenoh.open(session_config(connect=[f"tcp/127.0.0.1:{port}"])) as s:
            got: list[tuple[float, bytes]] = []
            sub = s.declare_subscriber(
                "nutmon/*/monitor/estimate",
                lambda smp: got.append((time.monotonic(), smp.payload.to_bytes())),
            )
            pubs = [
                s.declare_publisher(codec.telemetry_key(c), congestion_control=zenoh.CongestionControl.BLOCK)
                for c in crafts
            ]
            # the estimates' keys declared, as a consumer of a fleet's outputs must (DeclaredKeys: else this
            # session's receive thread matches each against the monitor's 4 declarations a craft)
            estimate_keys = DeclaredKeys(s)
            for c in crafts:
                estimate_keys.declare(codec.monitor_key(c, "estimate"))
            for c in crafts:
                s.put(codec.config_key(c), codec.encode({**cfg, "craft": c}))
            time.sleep(2.0)
            cpu0, t0 = _proc_cpu_s(proc.pid), time.monotonic()
            quarters = {len(msgs) * q // 4 for q in (1, 2, 3)} | {len(msgs) - 1}
            rss_at: list[tuple[float, float]] = []
            spread = 0.9 / (rate_hz * speed * n_craft)  # wall s between two craft's puts of a sample
            behind = 0.0
            gave_up = None  # message s at which the publisher, GIVE_UP_S behind, stopped: not real time
            for k, m in enumerate(msgs):
                due = t0 + m["t"] / speed
                while (now := time.monotonic()) < due:
                    time.sleep(min(due - now, 0.005))
                behind = max(behind, time.monotonic() - due)
                if behind > GIVE_UP_S:
                    gave_up = m["t"]
                    msgs = msgs[:k]
                    break
                if k in quarters:  # the monitor's RSS through the run: flat once the windows are full
                    rss_at.append((m["t"], _proc_rss_mb(proc.pid, "VmRSS")))
                put_at = put_wall[k]
                for j, (c, pub, off) in enumerate(zip(crafts, pubs, offsets, strict=True)):
                    # msgspec: the publisher must outrun the monitor (Python JSON: 40 s behind at 1,000)
                    payload = msgspec.json.encode({**m, "craft": c, "t": m["t"] + off})
                    # spread over the sample period, as independent clocks are: not all craft in one burst
                    if (wait := due + j * spread - time.monotonic()) > 0.001:
                        time.sleep(wait)
                    put_at[j] = time.monotonic()
                    pub.put(payload)
            t_pub = time.monotonic() - t0
            # the monitor's CPU while the load is on (after it, the monitor idles while this process
            # reads what it received)
            cpu = _proc_cpu_s(proc.pid) - cpu0
            deadline = time.monotonic() + 60
            want = msgs[-1]["t"] - 1.0
            done_at: dict[str, float] = {}  # craft -> wall s its last estimate came (received, not read)
            while time.monotonic() < deadline:
                for when, data in got[len(lat) :]:
                    doc = codec.decode(data)
                    last_t[doc["craft"]] = doc["t"]
                    if doc["t"] >= want:
                        done_at.setdefault(doc["craft"], when)
                    i = round((doc["t"] - offset_of[doc["craft"]]) * rate_hz) - 1
                    if 0 <= i < len(msgs):
                        lat.append((when - put_wall[i, index_of[doc["craft"]]]) * 1e3)
                        late.append(doc["t"] >= message_s / 2)
                    else:
                        lat.append(math.nan)
                        late.append(False)
                if len(last_t) == n_craft and min(last_t.values()) >= want:
                    break
                time.sleep(0.2)
            t_done = (max(done_at.values()) if len(done_at) == n_craft else time.monotonic()) - t0
            rss = _proc_rss_mb(proc.pid)
            sub.undeclare()
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=30)
    counts = err.strip().splitlines()[-1] if err.strip() else ""
    sent = n_craft * len(msgs)
    lat_ok = np.array([x for x in lat if math.isfinite(x)])
    lat_late = np.array([x for x, second in zip(lat, late, strict=True) if second and math.isfinite(x)])
    result = {
        "craft": n_craft,
        "speed": speed,
        "equivalent_craft": n_craft * speed,
        "message_s": message_s,
        "sent": sent,
        "monitor": counts,
        "estimates": len(lat),
        "publish_wall_s": t_pub,
        "publisher_behind_max_s": behind,
        "abandoned_at_message_s": gave_up,
        "caught_up_after_s": t_done - t_pub,
        "cpu_share": cpu / t_pub,
        "peak_rss_mb": rss,
        "rss_mb_at_message_s": rss_at,
        "latency_ms": {q: float(np.percentile(lat_ok, q)) for q in (50, 90, 99, 99.9)} if len(lat_ok) else {},
        "latency_second_half_ms": (
            {q: float(np.percentile(lat_late, q)) for q in (50, 90, 99, 99.9)} if len(lat_late) else {}
        ),
    }
    print(
        f"(4) fleet: {n_craft} craft at {rate_hz:g} Hz, message time x{speed:g} (the load of "
        f"{n_craft * speed:,.0f} craft in real time), {message_s:.0f} s of message time, {sent:,} messages:"
    )
    print(
        f"    published over {t_pub:.1f} s (publisher at most {behind:.2f} s behind its schedule); "
        f"monitor caught up {t_done - t_pub:.2f} s after the last put"
    )
    if gave_up is not None:
        print(f"    ABANDONED: the publisher fell {GIVE_UP_S:.0f} s behind at message time {gave_up:.1f} s")
    print(f"    monitor: {counts}")
    print(
        f"    monitor CPU {100 * cpu / t_pub:.0f} % of one core while publishing, peak RSS {rss:.0f} MB; "
        "RSS at message time " + ", ".join(f"{t:.0f} s {mb:.0f} MB" for t, mb in rss_at)
    )
    if len(lat_ok):
        print(
            "    telemetry put -> estimate, over the whole run: "
            + ", ".join(f"p{q:g} {v:.2f} ms" for q, v in result["latency_ms"].items())
            + f", max {lat_ok.max():.1f} ms ({len(lat_ok):,} estimates)"
        )
    if len(lat_late):
        print(
            "    the same over the second half (long windows): "
            + ", ".join(f"p{q:g} {v:.2f} ms" for q, v in result["latency_second_half_ms"].items())
            + f", max {lat_late.max():.1f} ms ({len(lat_late):,} estimates)"
        )
    record = Record(
        "monitor_fleet", {"craft": n_craft, "speed": speed, "message_s": message_s, "rate_hz": rate_hz}
    )
    record.add("samples taken of sent", f"{counts} of {sent}", "", "")
    record.add("monitor CPU while publishing", 100 * cpu / t_pub, "% of a core", "")
    record.add("peak RSS", rss, "MB", "VmHWM")
    record.add("publisher behind its schedule, at most", behind, "s", "")
    for q, v in result["latency_second_half_ms"].items():
        record.add(f"put -> estimate, second half, p{q:g}", v, "ms", "")
    if gave_up is not None:
        record.add("abandoned at message time", gave_up, "s", "the publisher fell behind")
    record.write()
    return result


if __name__ == "__main__":
    if sys.argv[1:2] == ["_publish"]:  # a publisher process of `throughput`
        ports = [int(p) for p in sys.argv[2].split(",")]
        _publish_slice(ports, sys.argv[5].split(","), float(sys.argv[3]), float(sys.argv[4]))
        sys.exit(0)
    if sys.argv[1:2] == ["fleet"]:  # fleet [N_CRAFT [SPEED [MESSAGE_S]]]
        args = [float(a) for a in sys.argv[2:5]]
        fleet(int(args[0]) if args else 100, *args[1:])
        sys.exit(0)
    which = sys.argv[1:] or ["cost", "crb", "throughput", "latency"]
    for name in which:
        {
            "cost": cost,
            "crb": crb,
            "throughput": throughput,
            "shards": throughput_two_shards,
            "latency": latency,
        }[name]()
        print()
