"""numba kernels compiled in a throwaway process when numba's cache lacks them.

numba keeps the compiler's memory once it has compiled: a process that compiles its own kernels (its
first start after an install, or after a change to their source) stays larger for its whole life than
one that loads them from the cache (`tests/test_kernel_cache.py` measures how much). So the live
monitor and the simulator node check the cache first and, when a kernel is missing from it, have a
child process compile them all (as long as a compile takes in place) and then load them from the
cache.

    python -m nutmon.service.nodes.kernel_cache monitor|sim    # compile one set into numba's cache
"""

from __future__ import annotations

import importlib
import subprocess
import sys
import time
from collections.abc import Callable

__all__ = [
    "COMPILE_TIMEOUT_S",
    "KERNEL_LABELS",
    "KERNEL_MODULES",
    "compile_apart",
    "compile_apart_logged",
    "exercise_kernels",
    "main",
    "missing_kernels",
    "prepare_kernels",
]

COMPILE_TIMEOUT_S = 300.0  # wall s the child may take: many times a compile, for a loaded machine
_POLL_S = 0.05  # wall s between looks at the child and at a stop

# the kernel sets: the module whose numba dispatchers they are, and what they are called in a log
KERNEL_MODULES = {"monitor": "nutmon.service.estimators.kernels", "sim": "nutmon.sim.dynamics.nonlinear"}
KERNEL_LABELS = {"monitor": "fit", "sim": "dynamics"}


def missing_kernels(kind: str) -> list[str]:
    """The names of a set's numba kernels (`kind`: a key of KERNEL_MODULES) that numba's cache holds no
    fresh compilation of.

    Reads numba's cache index the way numba does (an index of another numba version or of older source
    is stale). Kernels inlined into their callers (`inline="always"`) are never cached and do not count.
    A numba whose internals differ counts every kernel as cached: the process then compiles in place,
    as it would without this module."""
    from numba.core.dispatcher import Dispatcher

    module = importlib.import_module(KERNEL_MODULES[kind])
    missing = []
    for name, value in vars(module).items():
        if not isinstance(value, Dispatcher) or value.targetoptions.get("inline") == "always":
            continue
        try:
            fresh = bool(value._cache._cache_file._load_index())
        except Exception:  # numba's private cache API, of an unknown shape: assume cached
            fresh = True
        if not fresh:
            missing.append(name)
    return missing


def compile_apart(
    kind: str,
    announce: Callable[[list[str]], None] | None = None,
    stopping: Callable[[], bool] = lambda: False,
    timeout_s: float = COMPILE_TIMEOUT_S,
) -> tuple[list[str], list[str]]:
    """Compile a set's missing kernels in a child process; (missing before, still missing after).
    `announce(missing)` is called before the child starts, when there is one to start; the child is
    killed as soon as `stopping()` (a node asked to stop does not wait out a compile).

    Still missing after means the child could not write the cache (a read-only install, say): the
    caller then compiles in place and carries the compiler's memory. The child inherits the
    environment, NUMBA_CACHE_DIR included."""
    before = missing_kernels(kind)
    if not before:
        return [], []
    if announce is not None:
        announce(before)
    child = subprocess.Popen(
        [sys.executable, "-m", "nutmon.service.nodes.kernel_cache", kind],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + timeout_s
    while child.poll() is None:
        if stopping() or time.monotonic() > deadline:  # then compiled in place, as before, if at all
            child.kill()
            child.wait()
            break
        time.sleep(_POLL_S)
    return before, missing_kernels(kind)


def prepare_kernels(kind: str, prog: str, stopping: Callable[[], bool] = lambda: False) -> None:
    """A node's kernels made ready before it serves: compiled apart when the cache lacks them (see
    `compile_apart`, said on stderr as `prog: ...`), then loaded into this process.

    numba loads a cached kernel at its first call, and the first calls of a set take most of a second
    even with a warm cache: in a live monitor that was a loop turn that read no telemetry, its first fit
    inside a meeting of new craft. They are paid here, once, instead."""
    compile_apart_logged(kind, prog, stopping)
    exercise_kernels(kind, stopping)


def compile_apart_logged(kind: str, prog: str, stopping: Callable[[], bool] = lambda: False) -> None:
    """`compile_apart`, saying so on stderr (as `prog: ...`) when there is a child to start or it could
    not cache."""
    label = KERNEL_LABELS[kind]

    def log(message: str) -> None:
        print(f"{prog}: {message}", file=sys.stderr, flush=True)

    def announce(missing: list[str]) -> None:
        log(f"compiling {len(missing)} {label} kernels in a separate process (a first start only)")

    _, still = compile_apart(kind, announce, stopping)
    if still and not stopping():
        log(f"could not cache {len(still)} {label} kernels: compiled here (its memory stays)")


def exercise_kernels(kind: str, stopping: Callable[[], bool] = lambda: False) -> None:
    """Call every kernel of a set with the argument types its process uses (given up, part done, as
    soon as `stopping()`: a node asked to stop does not finish its warm-up).

    monitor: the monitor core over 300 s of a simulated noisy-sensors pass (the linear model: it needs
    no compiled dynamics); sim: 30 s of the nonlinear dynamics with stiction (the stuck and slipping
    hinge) and the outputs the node publishes."""
    import dataclasses

    import msgspec

    from nutmon.sim.dynamics.runner import Simulation
    from nutmon.sim.files.scenario import load_scenario

    if kind == "sim":
        sim = Simulation(dataclasses.replace(load_scenario("stiction"), duration=30.0))
        while not sim.done and not stopping():
            sim.advance(100)
        return
    from nutmon.service.monitor import Monitor
    from nutmon.sim.dynamics.messages import config_message, telemetry_messages

    scenario = load_scenario("noisy_sensors")
    scenario = dataclasses.replace(
        scenario,
        duration=300.0,
        model="linear",
        sensors=msgspec.structs.replace(scenario.sensors, truth_rate_hz=0.1),
    )
    sim = Simulation(scenario)
    monitor = Monitor()
    monitor.configure(config_message(sim, 0, "start"))
    while not sim.done and not stopping():
        for message in telemetry_messages(scenario.craft_id, sim.advance(1000)):
            monitor.telemetry(message)


def main(argv: list[str] | None = None) -> int:
    (kind,) = sys.argv[1:] if argv is None else argv
    exercise_kernels(kind)
    missing = missing_kernels(kind)
    if missing:
        print(f"kernel_cache: {kind} kernels not cached after a run: {', '.join(missing)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
