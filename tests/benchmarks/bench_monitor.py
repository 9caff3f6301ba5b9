"""Benchmarks of the monitor: (1) tau estimator vs the Cramer-Rao bound (Monte Carlo), (2) throughput of
one monitor process over Zenoh on loopback, (3) latency from a telemetry message to the first estimate
that includes it.

Run: .venv/bin/python tests/benchmarks/bench_monitor.py [crb|throughput|shards|latency] (default: all but
shards; `shards` runs the throughput with one process and then with two shards by key expression)
"""

from __future__ import annotations

import dataclasses
import math
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import zenoh

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nutmon.schemas import codec
from nutmon.schemas.bus import session_config
from nutmon.service.estimators import _basis, fit_damped_mode
from nutmon.service.monitor import Monitor
from nutmon.sim.messages import config_message, telemetry_messages
from nutmon.sim.runner import Simulation
from nutmon.sim.scenario import load_scenario
from support import free_port, without_stiction

SIGMA = 1e-4  # rad/s per sample, gyro white noise (the noisy_sensors scenario's level)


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
        estimates.append(last)
        settle = monitor.crafts[sc.craft_id]._start + monitor.crafts[sc.craft_id].settle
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
    _, ec, es = _basis(tt, alpha, lam)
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
        f"ratio {np.std(taus, ddof=1) / crb_tau:.3f} (goal <= 1.3)"
    )
    print(
        f"    95 % interval coverage {covered * 100:.1f} %; median reported sigma "
        f"{statistics.median(e['tau_sigma'] for e in estimates):.4f} s"
    )
    print(f"    monitor time per run: median {statistics.median(wall) * 1e3:.0f} ms")


# --- (2) and (3): one monitor process on loopback ------------------------------------------------------


def _monitor_process(port: int, spacecraft: str = "all", listen: bool = True) -> subprocess.Popen:
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "nutmon.service.cli",
            "monitor",
            "--quiet",
            "--spacecraft",
            spacecraft,
            "--listen" if listen else "--connect",
            f"tcp/127.0.0.1:{port}",
        ],
        stderr=subprocess.PIPE,
        text=True,
    )


def _telemetry_100hz(duration: float) -> tuple[dict, list[dict]]:
    sc = load_scenario("noisy_sensors")
    sc = dataclasses.replace(sc, duration=duration, sensors=dataclasses.replace(sc.sensors, rate_hz=100.0))
    sim = Simulation(sc)
    # plain documents (the structs as JSON types): the benchmarks rename the craft and read t and seq
    cfg = codec.to_builtins(config_message(sim, 0, "start"))
    return cfg, [codec.to_builtins(m) for m in telemetry_messages(sc.craft_id, sim.advance(10**9))]


def throughput(n_craft: int = 50, duration: float = 61.0, shards: int = 1) -> None:
    """n_craft at 100 Hz into `shards` monitor processes (each --spacecraft 'shard-<k>-*')."""
    cfg, msgs = _telemetry_100hz(duration)
    crafts = [f"shard-{i % shards}-{i:03d}" for i in range(n_craft)]
    payloads = []
    for m in msgs:  # interleaved: every craft's sample k, then k + 1, ...
        for c in crafts:
            payloads.append((c, codec.encode({**m, "craft": c})))
    port = free_port()
    procs = [_monitor_process(port, "shard-0-*")]
    procs += [_monitor_process(port, f"shard-{k}-*", listen=False) for k in range(1, shards)]
    try:
        time.sleep(3.0)
        with zenoh.open(session_config(connect=[f"tcp/127.0.0.1:{port}"])) as s:
            received: list[tuple[float, str, bytes]] = []
            sub = s.declare_subscriber(
                "nutmon/*/monitor/**",
                lambda smp: received.append((time.monotonic(), str(smp.key_expr), smp.payload.to_bytes())),
            )
            pubs = {
                c: s.declare_publisher(
                    codec.telemetry_key(c), congestion_control=zenoh.CongestionControl.BLOCK
                )
                for c in crafts
            }
            for c in crafts:
                s.put(codec.config_key(c), codec.encode({**cfg, "craft": c}))
            time.sleep(1.0)
            t0 = time.monotonic()
            for c, p in payloads:
                pubs[c].put(p)
            t_pub = time.monotonic() - t0
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline:
                hk = [r for r in received if r[1].endswith("/housekeeping")]
                done = {codec.decode(r[2])["craft"] for r in hk if codec.decode(r[2])["t"] >= 60.0}
                if len(done) == n_craft:
                    break
                time.sleep(0.2)
            sub.undeclare()
        last = {}
        for when, key, data in received:
            if key.endswith("/housekeeping"):
                doc = codec.decode(data)
                if doc["t"] >= 60.0:
                    last[doc["craft"]] = (when, doc)
        t_end = max(w for w, _ in last.values())
        counted = sum(d["counters"]["received"] for _, d in last.values())
        missing = sum(d["counters"]["missing_samples"] for _, d in last.values())
        sent = n_craft * sum(1 for m in msgs if m["t"] <= min(d["t"] for _, d in last.values()))
        print(
            f"(2) throughput: {n_craft} spacecraft at 100 Hz, {len(payloads)} messages, "
            f"{shards} monitor process(es) (shards by key expression):"
        )
        print(
            f"    published in {t_pub:.2f} s; processed (last housekeeping) after {t_end - t0:.2f} s -> "
            f"{len(payloads) / (t_end - t0):,.0f} msg/s sustained"
        )
        print(
            f"    received by the monitor (to its last housekeeping) {counted:,} of {sent:,} sent: "
            f"{sent - counted} lost, {missing} missing by sequence"
        )
    finally:
        for proc in procs:
            proc.terminate()
            proc.wait(timeout=20)


def throughput_two_shards() -> None:
    throughput(shards=1)
    throughput(shards=2)


def latency(duration: float = 90.0, load_craft: int = 0) -> None:
    cfg, msgs = _telemetry_100hz(duration)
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
            sent: dict[int, float] = {}
            t0 = time.monotonic()
            for m in msgs:  # paced at 100 Hz, wall time
                due = t0 + m["t"]
                while (now := time.monotonic()) < due:
                    time.sleep(min(due - now, 0.002))
                sent[m["seq"]] = time.monotonic()
                pub.put(codec.encode(m))
            time.sleep(1.0)
            sub.undeclare()
        lat = []
        for when, data in received:
            doc = codec.decode(data)
            seq = round(doc["t"] * 100)
            if seq in sent:
                lat.append((when - sent[seq]) * 1e3)
        lat.sort()
        print(
            f"(3) latency, telemetry put -> estimate that includes it, 1 craft at 100 Hz, "
            f"{len(lat)} estimates:"
        )
        print(
            f"    p50 {np.percentile(lat, 50):.2f} ms, p90 {np.percentile(lat, 90):.2f} ms, "
            f"p99 {np.percentile(lat, 99):.2f} ms, max {lat[-1]:.2f} ms"
        )
    finally:
        proc.terminate()
        proc.wait(timeout=20)


if __name__ == "__main__":
    which = sys.argv[1:] or ["crb", "throughput", "latency"]
    for name in which:
        {"crb": crb, "throughput": throughput, "shards": throughput_two_shards, "latency": latency}[name]()
        print()
