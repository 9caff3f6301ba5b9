"""Zenoh at a fleet's scale, without nutmon's code: what a monitor serving N craft asks of the bus.

A monitor declares, per craft it serves, three advanced publishers (estimate, event, housekeeping: each
a publisher, a cache queryable and a liveliness token) and a liveliness token. This measures, on two
sessions over loopback (A: the monitor's, B: the fleet's publishers):

(1) the cost of one more advanced publisher against how many A has (wall ms each, per 1,000);
(2) whether B's telemetry puts (congestion control BLOCK, one key per craft, paced at RATE Hz) all
    reach A's subscriber (advanced, as the monitor's) before, while and after A declares 3 x N
    advanced publishers: received / sent per second of puts;
(3) what a received sample costs A's receive threads (CPU us a sample; B a separate process putting N
    keys at RATE Hz) with A's per-craft declarations (a token and three advanced publishers a craft, as a
    monitor's), without them, and with them and the telemetry keys declared (`DeclaredKeys`): Zenoh
    routes a sample on a key it holds no resource for by matching it against every resource it knows.

Run: .venv/bin/python tests/benchmarks/bench_bus_scale.py [N_CRAFT [RATE_HZ]]   (default 1000 10)
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import zenoh

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nutmon.schemas.bus import DeclaredKeys, reliable_publisher, reliable_subscriber, session_config
from support import free_port


class _Reader:
    """A's subscriber to fleet/*/telemetry (advanced, as the monitor's) and a thread draining it, as the
    monitor's loop does: `got[0]` counts what it took."""

    def __init__(self, session: zenoh.Session) -> None:
        self.sub = reliable_subscriber(session, "fleet/*/telemetry", 4096, None)
        self.got = [0]
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._drain)
        self.thread.start()

    def _drain(self) -> None:
        while not self.stop.is_set():
            if self.sub.try_recv() is None:
                time.sleep(0.0002)
            else:
                self.got[0] += 1

    def close(self) -> None:
        self.stop.set()
        self.thread.join()
        self.sub.undeclare()


def declaration_cost(total: int = 3000, step: int = 1000) -> list[float]:
    """(1): wall ms per advanced publisher declared, for each `step` of `total`."""
    port = free_port()
    out = []
    with (
        zenoh.open(session_config(listen=[f"tcp/127.0.0.1:{port}"])) as a,
        zenoh.open(session_config(connect=[f"tcp/127.0.0.1:{port}"])) as b,
    ):
        sub = b.declare_subscriber("fleet/*/monitor/estimate", lambda _sample: None)
        time.sleep(1.0)
        pubs = []
        t0 = time.perf_counter()
        for i in range(total):
            pubs.append(reliable_publisher(a, f"fleet/c{i:05d}/monitor/estimate", 64, heartbeat=None))
            if (i + 1) % step == 0:
                t1 = time.perf_counter()
                out.append((t1 - t0) / step * 1e3)
                t0 = t1
        for p in pubs:
            p.undeclare()
        sub.undeclare()
    return out


def delivery(
    n_craft: int = 1000, rate_hz: float = 10.0, outputs_per_craft: int = 3
) -> list[tuple[str, int, int, int]]:
    """(2): [(phase, received, sent, publishers matching)] for one second of puts at a time."""
    port = free_port()
    rows: list[tuple[str, int, int, int]] = []
    with (
        zenoh.open(session_config(listen=[f"tcp/127.0.0.1:{port}"])) as a,
        zenoh.open(session_config(connect=[f"tcp/127.0.0.1:{port}"])) as b,
    ):
        reader = _Reader(a)
        got = reader.got
        time.sleep(1.0)
        pubs = [
            b.declare_publisher(f"fleet/c{i:05d}/telemetry", congestion_control=zenoh.CongestionControl.BLOCK)
            for i in range(n_craft)
        ]
        time.sleep(1.0)
        payload = b"x" * 190  # a telemetry message's size

        def second_of_puts(phase: str) -> None:
            before = got[0]
            for _ in range(int(rate_hz)):
                for p in pubs:
                    p.put(payload)
                time.sleep(1.0 / rate_hz)
            time.sleep(1.0)  # what is on its way arrives
            matching = sum(p.matching_status.matching for p in pubs)
            rows.append((phase, got[0] - before, int(rate_hz) * n_craft, matching))

        second_of_puts("before")
        outs = []
        per_step = max(n_craft // 2, 1)
        for i in range(outputs_per_craft * n_craft):
            outs.append(
                reliable_publisher(a, f"fleet/c{i % n_craft:05d}/monitor/out{i // n_craft}", 64, None)
            )
            if (i + 1) % per_step == 0:
                second_of_puts(f"after {i + 1} declared")
        for k in range(5):
            second_of_puts(f"idle +{k + 1}")
        reader.close()
        for o in outs:
            o.undeclare()
    return rows


def _receive_threads_cpu_s() -> float:
    """CPU s (user + system) this process's Zenoh receive threads (rx-*) have used so far."""
    total = 0.0
    for tid in os.listdir("/proc/self/task"):
        try:
            with open(f"/proc/self/task/{tid}/comm") as f:
                if not f.read().startswith("rx-"):
                    continue
            with open(f"/proc/self/task/{tid}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        total += (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    return total


def _put_fleet(port: int, n_craft: int, rate_hz: float, seconds: float) -> None:
    """B of (3), a process of its own: n_craft keys at rate_hz (BLOCK) for `seconds`; prints how late."""
    with zenoh.open(session_config(connect=[f"tcp/127.0.0.1:{port}"])) as b:
        pubs = [
            b.declare_publisher(f"fleet/c{i:05d}/telemetry", congestion_control=zenoh.CongestionControl.BLOCK)
            for i in range(n_craft)
        ]
        time.sleep(2.0)
        payload = b"x" * 190
        t0 = time.monotonic()
        for k in range(int(seconds * rate_hz)):
            while time.monotonic() < t0 + k / rate_hz:
                time.sleep(0.001)
            for p in pubs:
                p.put(payload)
        print(f"{time.monotonic() - t0 - seconds:.2f}", flush=True)
        time.sleep(1.0)


def receive_cost(n_craft: int = 1000, rate_hz: float = 10.0, seconds: float = 10.0) -> list[tuple]:
    """(3): [(case, samples received, receive-thread CPU us a sample, s the publisher ended late)]."""
    rows = []
    for case in ("no per-craft declarations", "a monitor's per-craft declarations", "those + keys declared"):
        port = free_port()
        with zenoh.open(session_config(listen=[f"tcp/127.0.0.1:{port}"])) as a:
            reader = _Reader(a)
            got = reader.got
            held: list = []
            keys = DeclaredKeys(a)
            if case != "no per-craft declarations":
                for i in range(n_craft):
                    held.append(a.liveliness().declare_token(f"fleet/c{i:05d}/alive/monitor"))
                    for topic in ("estimate", "event", "housekeeping"):
                        held.append(reliable_publisher(a, f"fleet/c{i:05d}/monitor/{topic}", 64, None))
                    if case.endswith("keys declared"):
                        keys.declare(f"fleet/c{i:05d}/telemetry")
            child = subprocess.Popen(
                [sys.executable, __file__, "_put", str(port), str(n_craft), str(rate_hz), str(seconds)],
                stdout=subprocess.PIPE,
                text=True,
            )
            time.sleep(2.5)  # the child's session and publishers are up
            cpu0, got0 = _receive_threads_cpu_s(), got[0]
            late = float(child.stdout.readline() or "nan")
            cpu, n = _receive_threads_cpu_s() - cpu0, got[0] - got0
            child.wait()
            reader.close()
            keys.close()
            for h in held:
                h.undeclare()
        rows.append((case, n, 1e6 * cpu / max(n, 1), late))
    return rows


def main() -> None:
    n_craft = int(sys.argv[1]) if len(sys.argv) > 1 else 1000
    rate = float(sys.argv[2]) if len(sys.argv) > 2 else 10.0
    cost = declaration_cost(3 * n_craft, n_craft)
    print(
        f"(1) advanced publisher declaration, wall ms each, per {n_craft} declared: "
        + ", ".join(f"{c:.2f}" for c in cost)
    )
    print(
        f"(2) {n_craft} keys at {rate:g} Hz (BLOCK) into an advanced subscriber while its session declares:"
    )
    for phase, received, sent, matching in delivery(n_craft, rate):
        print(
            f"    {phase:>22}: received {received:>6} of {sent} ({100 * received / sent:5.1f} %); "
            f"publishers that see the subscriber: {matching}"
        )
    print(f"(3) {n_craft} keys at {rate:g} Hz from another process: what a sample costs A's receive threads")
    for case, n, us, late in receive_cost(n_craft, rate):
        print(f"    {case:>36}: {us:7.1f} us a sample ({n} samples; the publisher ended {late:.2f} s late)")


if __name__ == "__main__":
    if sys.argv[1:2] == ["_put"]:  # B of (3)
        _put_fleet(int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4]), float(sys.argv[5]))
        sys.exit(0)
    main()
