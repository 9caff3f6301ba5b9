"""The fit kernels compiled in a throwaway process when numba's cache lacks them.

numba keeps the compiler's memory once it has compiled: a monitor that compiles its own kernels (its
first start after an install, or after a change to `estimators.py`) stays about 110 MB larger for its
whole life than one that loads them from the cache (`nutmon monitor --input` over a recording: 285
against 175 MB at the peak; a 1,000-craft monitor 463 against 345 MB three minutes in). So the live
monitor checks the cache first and, when a kernel is missing from it, has a child process compile them
all (the same 20 s a compile takes in place) and then loads them from the cache.

    python -m nutmon.service.kernel_cache    # compile the monitor's kernels into numba's cache
"""

from __future__ import annotations

import contextlib
import subprocess
import sys
from collections.abc import Callable

COMPILE_TIMEOUT_S = 300.0  # wall s the child may take (20 s here; a loaded machine is slower)


def missing_kernels() -> list[str]:
    """The names of the monitor's numba kernels that numba's cache holds no fresh compilation of.

    Reads numba's cache index the way numba does (an index of another numba version or of older source
    is stale). A numba whose internals differ counts every kernel as cached: the monitor then compiles
    in place, as it would without this module."""
    from numba.core.dispatcher import Dispatcher

    from nutmon.service import estimators

    missing = []
    for name, value in vars(estimators).items():
        if not isinstance(value, Dispatcher):
            continue
        try:
            fresh = bool(value._cache._cache_file._load_index())
        except Exception:  # numba's private cache API, of an unknown shape: assume cached
            fresh = True
        if not fresh:
            missing.append(name)
    return missing


def compile_apart(
    announce: Callable[[list[str]], None] | None = None, timeout_s: float = COMPILE_TIMEOUT_S
) -> tuple[list[str], list[str]]:
    """Compile the missing kernels in a child process; (missing before, still missing after).
    `announce(missing)` is called before the child starts, when there is one to start.

    Still missing after means the child could not write the cache (a read-only install, say): the
    monitor then compiles in place and carries the compiler's memory. The child inherits the
    environment, NUMBA_CACHE_DIR included."""
    before = missing_kernels()
    if not before:
        return [], []
    if announce is not None:
        announce(before)
    with contextlib.suppress(subprocess.TimeoutExpired):  # then compiled in place, as before
        subprocess.run(
            [sys.executable, "-m", "nutmon.service.kernel_cache"],
            timeout=timeout_s,
            check=False,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
        )
    return before, missing_kernels()


def exercise_kernels() -> None:
    """Run the monitor core over 300 s of a simulated noisy-sensors pass (the linear model: it needs no
    compiled dynamics), which calls every fit kernel with the argument types the monitor uses."""
    import dataclasses

    from nutmon.service.monitor import Monitor
    from nutmon.sim.messages import config_message, telemetry_messages
    from nutmon.sim.runner import Simulation
    from nutmon.sim.scenario import load_scenario

    scenario = load_scenario("noisy_sensors")
    scenario = dataclasses.replace(
        scenario,
        duration=300.0,
        model="linear",
        sensors=dataclasses.replace(scenario.sensors, truth_rate_hz=0.1),
    )
    sim = Simulation(scenario)
    monitor = Monitor()
    monitor.configure(config_message(sim, 0, "start"))
    while not sim.done:
        for message in telemetry_messages(scenario.craft_id, sim.advance(1000)):
            monitor.telemetry(message)


def main() -> int:
    exercise_kernels()
    missing = missing_kernels()
    if missing:
        print(f"kernel_cache: not cached after a run: {', '.join(missing)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
