"""The fit kernels compiled in a child process: the monitor then loads them from numba's cache and does
not carry the compiler's memory (service/kernel_cache.py)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

COMPILER_MEMORY_MIN_MB = 50.0  # peak RSS a compile in place costs over a load from the cache (110 here)

_CHILD = """
import json, sys
from nutmon.service import kernel_cache
before, after = kernel_cache.compile_apart() if sys.argv[1] == "apart" else ([], [])
kernel_cache.exercise_kernels()
# this process's own peak (VmHWM: of its memory map, which starts at the exec; ru_maxrss would carry
# the parent's, the test process's, over the fork)
peak_kb = next(int(l.split()[1]) for l in open("/proc/self/status") if l.startswith("VmHWM"))
print(json.dumps({"before": before, "after": after, "left": kernel_cache.missing_kernels(),
                  "peak_mb": peak_kb / 1024}))
"""


def _run(mode: str, cache_dir) -> dict:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache_dir))
    out = subprocess.run(
        [sys.executable, "-c", _CHILD, mode], env=env, capture_output=True, text=True, timeout=600, check=True
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_kernels_compiled_apart_are_loaded_from_the_cache_without_the_compilers_memory(tmp_path) -> None:
    from numba.core.dispatcher import Dispatcher

    from nutmon.service import estimators

    kernels = sorted(name for name, v in vars(estimators).items() if isinstance(v, Dispatcher))
    apart = _run("apart", tmp_path / "apart")
    assert sorted(apart["before"]) == kernels  # an empty cache lacks every kernel
    assert apart["after"] == [] and apart["left"] == []  # the child compiled them all, cached
    again = _run("apart", tmp_path / "apart")
    assert again["before"] == []  # a warm cache starts no child
    in_place = _run("in-place", tmp_path / "in_place")
    assert in_place["left"] == []
    saved = in_place["peak_mb"] - apart["peak_mb"]
    assert saved > COMPILER_MEMORY_MIN_MB, (in_place["peak_mb"], apart["peak_mb"])
