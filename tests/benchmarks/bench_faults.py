"""The fault table of the README, measured: each fault of tests/test_faults.py at its full size.

Run: .venv/bin/python tests/benchmarks/bench_faults.py
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from test_faults import measure_paused_monitor, measure_restarted_monitor


def main() -> None:
    for pause in (10.0, 30.0):
        m = measure_paused_monitor(pause, speed=10.0, duration=600.0)
        lost = m["published"] - m["received"]
        print(
            f"monitor paused {pause:.0f} s at 100 msg/s: published {m['published']}, lost {lost}, "
            f"sim wall {m['sim_wall_s']:.1f} s for {m['expected_wall_s']:.1f} s"
        )
    with tempfile.TemporaryDirectory() as tmp:
        runs = [measure_restarted_monitor(Path(tmp)) for _ in range(5)]
    print("monitor restart: first converged estimate after", [f"{r:.2f} s" if r else None for r in runs])


if __name__ == "__main__":
    main()
