"""The fault table of the README, measured: each fault of tests/test_faults.py at its full size.

Run: .venv/bin/python tests/benchmarks/bench_faults.py
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from test_faults import (
    measure_flooded,
    measure_paused_monitor,
    measure_restarted_monitor,
    measure_silent_queryable,
)

from records import Record


def main() -> None:
    record = Record("faults")
    for ghosts in (2000, 10_000):
        m = measure_silent_queryable(ghosts)
        record.add(
            f"silent config queryable, {ghosts} unknown ids: first estimate after the config",
            m["first_estimate_s"],
            "s",
            f"{m['unknown']} unknown kept, {m['evicted']} evicted, {m['pending']} queries in flight",
        )
        print(
            f"silent config queryable, {ghosts} unknown ids: the real craft's first estimate "
            f"{m['first_estimate_s']:.2f} s after its config; tables: {m['unknown']} unknown kept, "
            f"{m['evicted']} evicted, {m['pending']} queries in flight",
            flush=True,
        )
    with tempfile.TemporaryDirectory() as tmp:
        for role, args in (
            ("monitor", ["monitor", "--quiet"]),
            ("record", ["record", "-o", f"{tmp}/f.mcap"]),
        ):
            m = measure_flooded(role, args, seconds=10.0)
            offered = f"{m['offered_per_s']:.0f} msg/s offered, rc {m['rc']}"
            record.add(f"{role} flooded 10 s: peak RSS", m["peak_mb"], "MB", offered)
            record.add(f"{role} flooded 10 s: SIGTERM to exit", m["stop_s"], "s", offered)
            print(
                f"{role} flooded 10 s ({m['offered_per_s']:.0f} msg/s offered): "
                f"peak RSS {m['peak_mb']:.0f} MB, SIGTERM to exit {m['stop_s']:.2f} s, rc {m['rc']}",
                flush=True,
            )
        runs = [measure_restarted_monitor(Path(tmp))["first_converged_s"] for _ in range(5)]
    print("monitor restart: first converged estimate after", [f"{r:.2f} s" if r else None for r in runs])
    record.add("monitor restart: first converged estimate after", runs, "s", "5 restarts")
    for pause in (10.0, 30.0):
        m = measure_paused_monitor(pause, speed=10.0, duration=600.0)
        lost = m["published"] - m["received"]
        record.add(
            f"monitor paused {pause:.0f} s at 100 msg/s: lost",
            lost,
            "samples",
            f"of {m['published']}; sim wall {m['sim_wall_s']:.1f} s for {m['expected_wall_s']:.1f} s",
        )
        print(
            f"monitor paused {pause:.0f} s at 100 msg/s: published {m['published']}, lost {lost}, "
            f"sim wall {m['sim_wall_s']:.1f} s for {m['expected_wall_s']:.1f} s",
            flush=True,
        )

    record.write()


if __name__ == "__main__":
    main()
