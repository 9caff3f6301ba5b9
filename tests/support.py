"""Test helpers: the Basilisk reference cases and small spacecraft builders."""

from __future__ import annotations

import functools
import json
from pathlib import Path

import numpy as np

from nutmon.sim.model.spacecraft import Body1, Body2, MassProperties, mass_properties

REFERENCE = Path(__file__).parent / "reference" / "basilisk_hinged_boom.json"

# Tolerances shared by the test files (relative unless named _ABS; the unit is the quantity's own)
IDENTITY_REL = 1e-12  # the same quantity computed two ways: rounding only
SOLVER_REL = 1e-9  # a root or fixed point found by bisection or iteration vs its defining equation
SOLVER_LOOSE_REL = 1e-6  # the same, for an end refined on the exact (eigenvalue) tau


def diag(values: list[float] | tuple[float, ...]) -> tuple[tuple[float, float, float], ...]:
    return tuple(tuple(float(x) for x in row) for row in np.diag(values))  # type: ignore[return-value]


def bodies_from_case(case: dict) -> tuple[Body1, Body2]:
    b1, b2 = case["body1"], case["body2"]
    return (
        Body1(b1["mass"], diag(b1["inertia_about_own_cm"]), tuple(b1["hinge_from_own_cm"])),
        Body2(b2["mass"], diag(b2["inertia_about_own_cm"]), tuple(b2["cm_from_hinge"])),
    )


def case_mass_properties(case: dict) -> MassProperties:
    return mass_properties(*bodies_from_case(case))


REFERENCE_CASES = json.loads(REFERENCE.read_text())["cases"]


def boom_spacecraft(
    m2: float = 100.0, length: float = 10.0, hinge_y: float = 1.5, body1_inertia=(3000.0, 2600.0, 4600.0)
) -> MassProperties:
    """Body 1 of the reference cases with a uniform thin boom of mass m2 (kg) and length (m)."""
    rod = m2 * length**2 / 12.0
    return mass_properties(
        Body1(2000.0, diag(body1_inertia), (0.0, hinge_y, 0.0)),
        Body2(m2, diag((rod, m2 * 1e-4, rod)), (0.0, length / 2.0, 0.0)),
    )


def fit_damped_sinusoid(
    t: np.ndarray, y: np.ndarray, tau_guess: float, lam_guess: float
) -> tuple[float, float]:
    """Least-squares fit of y = a exp(-t/tau) cos(lam t + phi) + c; returns (tau s, lam rad/s).

    Independent of nutmon's estimators: scipy's curve_fit with a few starting phases."""
    from scipy.optimize import curve_fit

    def model(t, a, tau, lam, phi, c):
        return a * np.exp(-(t - t[0]) / tau) * np.cos(lam * (t - t[0]) + phi) + c

    amp = float(np.max(np.abs(y - np.mean(y))))
    best = None
    for phi in np.linspace(0.0, 2 * np.pi, 8, endpoint=False):
        try:
            popt, _ = curve_fit(model, t, y, p0=[amp, tau_guess, lam_guess, phi, 0.0], maxfev=20000)
        except RuntimeError:
            continue
        residual = float(np.sum((model(t, *popt) - y) ** 2))
        if best is None or residual < best[0]:
            best = (residual, popt)
    assert best is not None, "no fit converged"
    return float(best[1][1]), float(abs(best[1][2]))


from nutmon.schemas.bus import free_port  # noqa: E402, F401 (the tests' free loopback ports)


def monitor_offline(scenario, settings=None):
    """Run a scenario's telemetry through the monitor core, as the node would; (estimates, events) as
    the JSON documents a subscriber receives."""
    from nutmon.schemas.codec import to_builtins
    from nutmon.service.monitor import Monitor
    from nutmon.sim.dynamics.messages import config_message, telemetry_messages
    from nutmon.sim.dynamics.runner import Simulation

    sim = Simulation(scenario)
    monitor = Monitor(settings)
    events = [to_builtins(m) for _, m in monitor.configure(config_message(sim, 0, "start")).events]
    estimates = []
    while not sim.done:
        for msg in telemetry_messages(scenario.craft_id, sim.advance(500)):
            out = monitor.telemetry(msg)
            estimates += [to_builtins(m) for _, m in out.estimates]
            events += [to_builtins(m) for _, m in out.events]
    return estimates, events


def without_stiction(scenario):
    import dataclasses

    import msgspec

    craft = scenario.spacecraft
    hinge = msgspec.structs.replace(craft.hinge, stiction_torque=0.0)
    return dataclasses.replace(scenario, spacecraft=dataclasses.replace(craft, hinge=hinge))


def median_time(fn, repeats: int = 7) -> float:
    """Median wall time of repeated calls, s (benchmarks)."""
    import statistics
    import time

    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def child_pids(pid: int) -> list[int]:
    """The direct children of process `pid` (Linux /proc; [] once it is gone)."""
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            return [int(p) for p in f.read().split()]
    except FileNotFoundError:
        return []


def descendant_pids(pid: int) -> list[int]:
    """Every process below `pid`: children, theirs, and so on."""
    out, todo = [], [pid]
    while todo:
        kids = child_pids(todo.pop())
        out += kids
        todo += kids
    return out


def process_alive(pid: int) -> bool:
    """`pid` exists and is not a zombie."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False


@functools.cache
def contract_validator(name: str):  # -> a jsonschema validator
    """A checked validator of a message type's JSON Schema (`schemas/<name>.schema.json`), made once:
    `jsonschema.validate` checks the schema itself anew on every call, 0.14 s a document (the monitor
    node's test validated 300 of them in 40 s)."""
    import jsonschema

    from nutmon.schemas import codec

    schema = codec.schema(name)
    cls = jsonschema.validators.validator_for(schema)
    cls.check_schema(schema)
    return cls(schema)
