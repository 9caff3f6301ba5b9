"""Zenoh at a fleet's scale, without nutmon's code: what a monitor serving N craft asks of the bus.

A monitor declares, per craft it serves, three advanced publishers (estimate, event, housekeeping: each
a publisher, a cache queryable and a liveliness token) and a liveliness token. This measures, on two
sessions over loopback (A: the monitor's, B: the fleet's publishers):

(1) the cost of one more advanced publisher against how many A has (wall ms each, per 1,000);
(2) whether B's telemetry puts (congestion control BLOCK, one key per craft, paced at RATE Hz) all
    reach A's subscriber (advanced, as the monitor's) before, while and after A declares 3 x N
    advanced publishers: received / sent per second of puts.

Run: .venv/bin/python tests/benchmarks/bench_bus_scale.py [N_CRAFT [RATE_HZ]]   (default 1000 10)
"""

from __future__ import annotations

import sys
import threading
import time
from pathlib import Path

import zenoh

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nutmon.schemas.bus import reliable_publisher, reliable_subscriber, session_config
from support import free_port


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
        sub = reliable_subscriber(a, "fleet/*/telemetry", 4096, None)
        got = [0]
        stop = threading.Event()

        def drain() -> None:  # the monitor's loop: take what the channel holds
            while not stop.is_set():
                if sub.try_recv() is None:
                    time.sleep(0.0005)
                else:
                    got[0] += 1

        reader = threading.Thread(target=drain)
        reader.start()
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
        stop.set()
        reader.join()
        for o in outs:
            o.undeclare()
        sub.undeclare()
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


if __name__ == "__main__":
    main()
