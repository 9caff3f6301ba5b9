"""What compiling the numba kernels in place costs a node in memory, against compiling them apart.

Run: .venv/bin/python tests/benchmarks/bench_kernel_cache.py

Each set (the monitor's fit kernels, the simulator's dynamics) is compiled into an empty cache two ways,
in fresh processes: apart (a child compiles, the process then loads from the cache) and in place. The
figures are the processes' peak resident sizes after the same warm-up, and what apart saves.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from test_kernel_cache import _run

from nutmon.service.nodes.kernel_cache import KERNEL_MODULES
from records import Record


def main() -> None:
    record = Record("kernel_cache")
    for kind in KERNEL_MODULES:
        with tempfile.TemporaryDirectory() as tmp:
            apart = _run(kind, "apart", Path(tmp) / "apart")
            in_place = _run(kind, "in-place", Path(tmp) / "in_place")
        saved = in_place["peak_mb"] - apart["peak_mb"]
        print(
            f"{kind}: peak RSS {apart['peak_mb']:.0f} MB compiled apart, "
            f"{in_place['peak_mb']:.0f} MB in place"
        )
        record.add(f"{kind} kernels compiled apart: the node's peak RSS", apart["peak_mb"], "MB", "")
        record.anchor(f"{kind} kernels compiled in place: peak RSS", in_place["peak_mb"], "MB", "")
        record.add(f"{kind}: memory the compile apart keeps out of the node", saved, "MB", "")
    record.write()


if __name__ == "__main__":
    main()
