"""numba kernels compiled in a child process: the monitor and the simulator then load them from numba's
cache and do not carry the compiler's memory (service/kernel_cache.py)."""

from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys

from nutmon.service.nodes.kernel_cache import KERNEL_MODULES

COMPILER_MEMORY_MIN_MB = 50.0  # peak RSS a compile of the fit kernels in place costs (110 here)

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


def _compiled_apart(kind: str, cache_dir) -> dict:
    apart = _run(kind, "apart", cache_dir)
    assert sorted(apart["before"]) == _kernels(kind)  # an empty cache lacks every kernel
    assert apart["after"] == [] and apart["left"] == []  # the child compiled them all, cached
    assert _run(kind, "apart", cache_dir)["before"] == []  # a warm cache: no child
    return apart


def test_the_fit_kernels_compiled_apart_leave_the_compilers_memory_in_the_child(tmp_path) -> None:
    apart = _compiled_apart("monitor", tmp_path / "apart")
    in_place = _run("monitor", "in-place", tmp_path / "in_place")
    assert in_place["left"] == []
    saved = in_place["peak_mb"] - apart["peak_mb"]
    assert saved > COMPILER_MEMORY_MIN_MB, (in_place["peak_mb"], apart["peak_mb"])


def test_the_dynamics_kernels_are_compiled_apart_and_all_cached(tmp_path) -> None:
    _compiled_apart("sim", tmp_path)
