"""numba kernels compiled in a child process: the monitor and the simulator then load them from numba's
cache and do not carry the compiler's memory (service/kernel_cache.py)."""

from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys

import pytest

from nutmon.service.nodes.kernel_cache import KERNEL_MODULES

pytestmark = pytest.mark.bus  # Zenoh sessions or child processes

_CHILD = """
import json, sys
from nutmon.service.nodes import kernel_cache
kind, mode = sys.argv[1:]
before, after = kernel_cache.compile_apart(kind) if mode == "apart" else ([], [])
kernel_cache.exercise_kernels(kind)
# this process's own peak (VmHWM: of its memory map, which starts at the exec; ru_maxrss would carry
# the parent's, the test process's, over the fork)
peak_kb = next(int(l.split()[1]) for l in open("/proc/self/status") if l.startswith("VmHWM"))
print(json.dumps({"before": before, "after": after, "left": kernel_cache.missing_kernels(kind),
                  "peak_mb": peak_kb / 1024}))
"""


def _run(kind: str, mode: str, cache_dir) -> dict:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache_dir))
    out = subprocess.run(
        [sys.executable, "-c", _CHILD, kind, mode], env=env, capture_output=True, text=True, timeout=600
    )
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def _kernels(kind: str) -> list[str]:
    from numba.core.dispatcher import Dispatcher

    module = importlib.import_module(KERNEL_MODULES[kind])
    return sorted(
        name
        for name, v in vars(module).items()
        if isinstance(v, Dispatcher) and v.targetoptions.get("inline") != "always"
    )


def test_the_fit_kernels_compile_apart_into_an_empty_cache_and_then_need_no_child(tmp_path) -> None:
    """An empty cache lacks every kernel; the child compiles them all into it; a warm cache starts no
    child. (What compiling in place costs in memory is `tests/benchmarks/bench_kernel_cache.py`'s.)"""
    apart = _run("monitor", "apart", tmp_path)
    assert sorted(apart["before"]) == _kernels("monitor")  # an empty cache lacks every kernel
    assert apart["after"] == [] and apart["left"] == []  # the child compiled them all, cached
    assert _run("monitor", "apart", tmp_path)["before"] == []  # a warm cache: no child


@pytest.mark.parametrize("kind", list(KERNEL_MODULES))
def test_a_nodes_warm_up_exercises_every_kernel_of_its_set(kind: str) -> None:
    """`exercise_kernels` (a node's warm-up before it serves, and the child's compile) calls every kernel
    of its set: none is left to compile lazily in a node's loop. In the suite's own cache (earlier tests
    compiled them; a cold one compiles here)."""
    from nutmon.service.nodes.kernel_cache import exercise_kernels, missing_kernels

    exercise_kernels(kind)
    assert missing_kernels(kind) == []
