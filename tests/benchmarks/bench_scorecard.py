"""The full scorecard: every built-in class x start (pure, generic) x gyro noise (0, 1e-5, 1e-4 rad/s at
10 Hz) x seeds.

Run: .venv/bin/python tests/benchmarks/bench_scorecard.py [--seeds 50] [--jobs 2] [--json FILE]
(the same as `nutmon evaluate --seeds 50`, under a second of one core per run), written as a record
(`records.py`): each row of the card with its cells. The default test suite runs a small fixed subset
(tests/test_scorecard.py).
"""

from __future__ import annotations

import contextlib
import io
import sys

from nutmon.service.cli import main
from records import Record

if __name__ == "__main__":
    args = sys.argv[1:]
    if "--seeds" not in args:
        args += ["--seeds", "50"]
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        rc = main(["evaluate", *args])
    text = out.getvalue()
    print(text, end="")
    record = Record("scorecard", {"argv": args})
    lines = [line for line in text.splitlines() if line.startswith("|")]
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    for line in lines[2:]:
        cells = [c.strip() for c in line.strip("|").split("|")]
        row = dict(zip(header, cells, strict=False))
        name = f"{row.pop('class')} ({row.pop('start', 'pure')} start) at {row.pop('noise rad/s')} rad/s"
        record.add(name, "; ".join(f"{k}: {v}" for k, v in row.items()), "", "")
    for line in text.splitlines():
        if line.startswith("FAIL") or "fails" in line:
            record.add("verdict", line, "", "")
    record.write()
    sys.exit(rc)
