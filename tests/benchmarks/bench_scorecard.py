"""The full scorecard: every built-in class x gyro noise (0, 1e-5, 1e-4 rad/s at 10 Hz) x seeds.

Run: .venv/bin/python tests/benchmarks/bench_scorecard.py [--seeds 50] [--jobs 2] [--json FILE]
(the same as `nutmon evaluate --seeds 50`; about 7 s of one core per run). The README's table comes from
this run; the default test suite runs a small fixed subset (tests/test_scorecard.py).
"""

from __future__ import annotations

import sys

from nutmon.service.cli import main

if __name__ == "__main__":
    args = sys.argv[1:]
    if "--seeds" not in args:
        args += ["--seeds", "50"]
    sys.exit(main(["evaluate", *args]))
