"""Simulator outputs as messages of the contract in `schemas/` (pure: arrays in, message structs out)."""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import msgspec

from nutmon.schemas.messages import Ack, Config, Telemetry, Truth
from nutmon.schemas.types import HingeMode, Spring
from nutmon.sim.dynamics.nonlinear import MODE_NAMES
from nutmon.sim.dynamics.runner import Block, Simulation
from nutmon.sim.files.spacecraft_file import spacecraft_to_document

__all__ = ["ack_message", "config_message", "scenario_traffic", "telemetry_messages", "truth_messages"]


def _finite_or_none(values) -> tuple[float, ...] | None:
    out = tuple(float(v) for v in values)
    return out if all(math.isfinite(v) for v in out) else None


def _vector(values) -> tuple[float, float, float]:
    return (float(values[0]), float(values[1]), float(values[2]))


def _spring(high: bool) -> Spring:
    return Spring.HIGH if high else Spring.LOW


def telemetry_messages(craft: str, block: Block, run: str | None = None) -> Iterator[Telemetry]:
    """One telemetry message per sample (measured values); run: the run id (None: left out)."""
    for i in range(len(block)):
        yield Telemetry(
            craft=craft,
            t=float(block.t[i]),
            seq=int(block.seq[i]),
            rates=_vector(block.rates_meas[i]),
            beta=float(block.beta_meas[i]),
            spring=_spring(block.spring_high[i]),
            locked=bool(block.locked[i]),
            run=run,
        )


def truth_messages(craft: str, block: Block, model: str, first_seq: int) -> Iterator[Truth]:
    """A truth message for each sample flagged in block.truth; seq counts from first_seq."""
    seq = first_seq
    for i in range(len(block)):
        if not block.truth[i]:
            continue
        h = _vector(block.h_body[i])
        yield Truth(
            craft=craft,
            t=float(block.t[i]),
            seq=seq,
            model=model,  # type: ignore[arg-type]
            quaternion=_finite_or_none(block.quaternion[i]),  # type: ignore[arg-type]
            rates=_vector(block.rates[i]),
            beta=float(block.beta[i]),
            beta_rate=float(block.beta_rate[i]),
            h_body=h,
            h_inertial=_finite_or_none(block.h_inertial[i]),  # type: ignore[arg-type]
            h_norm=math.sqrt(sum(v * v for v in h)),
            energy=float(block.energy[i]),
            nutation_angle=float(block.nutation_angle[i]),
            hinge=HingeMode(MODE_NAMES[int(block.hinge_mode[i])]),
            spring=_spring(block.spring_high[i]),
            locked=bool(block.locked[i]),
        )
        seq += 1


def config_message(sim: Simulation, seq: int, reason: str, run: str | None = None) -> Config:
    """The configuration now in effect (spacecraft description, scenario, spring and lockout state)."""
    sc = sim.scenario
    craft = sc.spacecraft
    return Config(
        craft=craft.id,
        t=sim.time,
        seq=seq,
        reason=reason,  # type: ignore[arg-type]
        spacecraft=spacecraft_to_document(craft),
        scenario=sc.document,
        spring=Spring(sim.spring),
        locked=sim.locked,
        K=sim.K,
        b=craft.hinge.damping,
        stiction_torque=craft.hinge.stiction_torque,
        sample_rate=sc.sensors.rate_hz,
        model=sc.model,  # type: ignore[arg-type]
        run=run,
    )


def ack_message(
    craft: str, t: float, seq: int, command: str, command_id: str | None, accepted: bool, reason: str
) -> Ack:
    return Ack(craft, t, seq, command, command_id, accepted, reason)


def scenario_traffic(sim: Simulation, block_samples: int = 1000) -> Iterator[tuple[str, Any]]:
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
        truths: dict[float, Truth] = {}
        for m in truth_messages(craft, block, sim.scenario.model, truth_seq):
            truths[m.t] = m
        truth_seq += len(truths)
        for i, m in enumerate(telemetry_messages(craft, block)):
            now = (_spring(block.spring_high[i]).value, bool(block.locked[i]))
            if now != state:
                reason = "spring" if now[0] != state[0] else "lockout"
                doc = msgspec.structs.replace(
                    config_message(sim, config_seq, reason),
                    t=m.t,
                    spring=Spring(now[0]),
                    locked=now[1],
                    K=sim.scenario.spacecraft.hinge.spring(now[0]),  # type: ignore[arg-type]
                )
                yield config_key(craft), doc
                config_seq += 1
                state = now
            yield telemetry_key(craft), m
            if m.t in truths:
                yield truth_key(craft), truths[m.t]
