"""Simulator outputs as messages of the contract in `schemas/` (pure: arrays in, dicts out)."""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

from nutmon.sim.dynamics import MODE_NAMES
from nutmon.sim.runner import Block, Simulation
from nutmon.sim.spacecraft_file import spacecraft_to_dict


def _finite_or_none(values) -> list[float] | None:
    out = [float(v) for v in values]
    return out if all(math.isfinite(v) for v in out) else None


def telemetry_messages(craft: str, block: Block) -> Iterator[dict[str, Any]]:
    """One telemetry message per sample (measured values)."""
    for i in range(len(block)):
        yield {
            "craft": craft,
            "t": float(block.t[i]),
            "seq": int(block.seq[i]),
            "rates": [float(v) for v in block.rates_meas[i]],
            "beta": float(block.beta_meas[i]),
            "spring": "high" if block.spring_high[i] else "low",
            "locked": bool(block.locked[i]),
        }


def truth_messages(craft: str, block: Block, model: str, first_seq: int) -> Iterator[dict[str, Any]]:
    """A truth message for each sample flagged in block.truth; seq counts from first_seq."""
    seq = first_seq
    for i in range(len(block)):
        if not block.truth[i]:
            continue
        h = [float(v) for v in block.h_body[i]]
        yield {
            "craft": craft,
            "t": float(block.t[i]),
            "seq": seq,
            "model": model,
            "quaternion": _finite_or_none(block.quaternion[i]),
            "rates": [float(v) for v in block.rates[i]],
            "beta": float(block.beta[i]),
            "beta_rate": float(block.beta_rate[i]),
            "h_body": h,
            "h_inertial": _finite_or_none(block.h_inertial[i]),
            "h_norm": math.sqrt(sum(v * v for v in h)),
            "energy": float(block.energy[i]),
            "nutation_angle": float(block.nutation_angle[i]),
            "hinge": MODE_NAMES[int(block.hinge_mode[i])],
            "spring": "high" if block.spring_high[i] else "low",
            "locked": bool(block.locked[i]),
        }
        seq += 1


def config_message(sim: Simulation, seq: int, reason: str) -> dict[str, Any]:
    """The configuration now in effect (spacecraft description, scenario, spring and lockout state)."""
    sc = sim.scenario
    craft = sc.spacecraft
    return {
        "craft": craft.id,
        "t": sim.time,
        "seq": seq,
        "reason": reason,
        "spacecraft": spacecraft_to_dict(craft),
        "scenario": sc.document,
        "spring": sim.spring,
        "locked": sim.locked,
        "K": sim.K,
        "b": craft.hinge.damping,
        "stiction_torque": craft.hinge.stiction_torque,
        "sample_rate": sc.sensors.rate_hz,
        "model": sc.model,
    }


def ack_message(
    craft: str, t: float, seq: int, command: str, command_id: str | None, accepted: bool, reason: str
) -> dict[str, Any]:
    return {
        "craft": craft,
        "t": t,
        "seq": seq,
        "command": command,
        "id": command_id,
        "accepted": accepted,
        "reason": reason,
    }


def scenario_traffic(sim: Simulation, block_samples: int = 1000) -> Iterator[tuple[str, dict[str, Any]]]:
    """The whole bus traffic of a run, in message-time order, without a bus: the configuration (at the
    start and whenever the spring or lockout changes), telemetry per sample, truth at its rate.
    Deterministic: what `nutmon recording make-reference` writes."""
    from nutmon.schemas.codec import config_key, telemetry_key, truth_key

    craft = sim.scenario.craft_id
    config_seq, truth_seq = 0, 0
    yield config_key(craft), config_message(sim, config_seq, "start")
    config_seq += 1
    state = (sim.spring, sim.locked)
    while not sim.done:
        block = sim.advance(block_samples)
        truths: dict[float, dict[str, Any]] = {}
        for m in truth_messages(craft, block, sim.scenario.model, truth_seq):
            truths[m["t"]] = m
        truth_seq += len(truths)
        for i, m in enumerate(telemetry_messages(craft, block)):
            now = ("high" if block.spring_high[i] else "low", bool(block.locked[i]))
            if now != state:
                reason = "spring" if now[0] != state[0] else "lockout"
                doc = config_message(sim, config_seq, reason)
                doc.update(
                    t=m["t"], spring=now[0], locked=now[1], K=sim.scenario.spacecraft.hinge.spring(now[0])
                )
                yield config_key(craft), doc
                config_seq += 1
                state = now
            yield telemetry_key(craft), m
            if m["t"] in truths:
                yield truth_key(craft), truths[m["t"]]
