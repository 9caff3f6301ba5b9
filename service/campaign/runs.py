"""One run of a campaign: the nominal scenario with a draw's values applied, its exact linear analysis
(Eqs. 7-9, 38-39), its nonlinear simulation and, if asked, the monitor over its telemetry; a flat row of
numbers (SI units, angles in deg where the column says so). Pure: the simulation in memory, no I/O.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import msgspec
import numpy as np

from nutmon.schemas.errors import InputFileError
from nutmon.schemas.types import EventState, Severity
from nutmon.service.campaign.dispersions import Campaign, draw
from nutmon.service.estimators import fit_damped_mode
from nutmon.service.monitor import Monitor, MonitorSettings
from nutmon.sim.analysis import theory
from nutmon.sim.analysis.exact import exact_modes, exact_tau
from nutmon.sim.dynamics.messages import config_message, telemetry_messages
from nutmon.sim.dynamics.runner import Simulation
from nutmon.sim.files.scenario import Scenario, transverse_rates_for_nutation
from nutmon.sim.files.spacecraft_file import spacecraft_from_dict, spacecraft_to_document

__all__ = ["apply", "nominal_values", "run_one", "tau_from_rates"]

_DIAG = {"xx": 0, "yy": 1, "zz": 2}
_AXIS = {"x": 0, "y": 1, "z": 2}
DEG = math.pi / 180.0
# told the spacecraft it flies, the monitor has no cause for these: raised, they are false alarms
FALSE_WHEN_TOLD_THE_TRUTH = frozenset({"TAU_INCONSISTENT", "DAMPER_DEGRADED", "SPRING_MISMATCH"})
_WARNINGS = frozenset({Severity.WARNING_LO, Severity.WARNING_HI, Severity.FATAL})


def _initial_nutation(sc: Scenario) -> tuple[float, float]:
    """The scenario's initial rigid-body nutation (angle, phase), deg, from its transverse rates."""
    mp, init = sc.spacecraft.mass_properties, sc.initial
    hx, hy = mp.A * init.transverse_rates[0], mp.B * init.transverse_rates[1]
    angle = math.atan2(math.hypot(hx, hy), mp.C * init.spin_rate)
    return math.degrees(angle), math.degrees(math.atan2(hy, hx))


def nominal_values(sc: Scenario) -> dict[str, float]:
    """Every dispersable quantity's nominal value in the scenario (dispersions.QUANTITIES' units)."""
    craft, init = sc.spacecraft, sc.initial
    b1, b2, h = craft.body1, craft.body2, craft.hinge
    angle, phase = _initial_nutation(sc)
    out = {
        "body1.mass": b1.mass,
        "body2.mass": b2.mass,
        "body2.length": 0.0,  # a factor: 0 is no change (relative: 1 + x; absolute: 1 + x)
        "hinge.k_low": h.k_low,
        "hinge.k_high": h.k_high,
        "hinge.damping": h.damping,
        "hinge.stiction_torque": h.stiction_torque,
        "initial.spin_rate": init.spin_rate,
        "initial.nutation_angle": angle,
        "initial.nutation_phase": phase,
        "initial.beta": math.degrees(init.beta),
        "initial.beta_rate": math.degrees(init.beta_rate),
        "sensors.gyro_noise_density": sc.sensors.gyro_noise_density,
        "sensors.hinge_noise": sc.sensors.hinge_noise,
    }
    for k, i in _DIAG.items():
        out[f"body1.inertia.{k}"] = float(np.asarray(b1.inertia)[i, i])
        out[f"body2.inertia.{k}"] = float(np.asarray(b2.inertia)[i, i])
    for k, i in _AXIS.items():
        out[f"hinge.position.{k}"] = float(b1.hinge_position[i])
    return out


def apply(sc: Scenario, values: dict[str, float], seed: int) -> Scenario:
    """The scenario with `values` (quantity -> value) in place of its own and sensor noise `seed`;
    InputFileError where the spacecraft they make is not physical (the spacecraft file's own checks)."""
    doc = msgspec.to_builtins(spacecraft_to_document(sc.spacecraft))
    b1, b2 = doc["body1"], doc["body2"]
    b1["inertia"] = [list(r) for r in b1["inertia"]]
    b2["inertia"] = [list(r) for r in b2["inertia"]]
    b1["hinge_position"], b2["cm_from_hinge"] = list(b1["hinge_position"]), list(b2["cm_from_hinge"])
    for q, v in values.items():
        body, _, what = q.partition(".")
        if q in ("body1.mass", "body2.mass"):
            doc[body]["mass"] = v
        elif what.startswith("inertia."):
            i = _DIAG[what.split(".")[1]]
            doc[body]["inertia"][i][i] = v
        elif q == "body2.length":
            f = 1.0 + v  # the boom's length factor: a slender boom's transverse inertia goes with L^2
            b2["cm_from_hinge"] = [f * c for c in b2["cm_from_hinge"]]
            for i in (0, 2):
                b2["inertia"][i][i] *= f * f
        elif q.startswith("hinge.position."):
            b1["hinge_position"][_AXIS[q[-1]]] = v
        elif body == "hinge":
            doc["hinge"][what] = v
    craft = spacecraft_from_dict(doc, "the dispersed spacecraft")
    init = sc.initial
    spin = values.get("initial.spin_rate", init.spin_rate)
    angle, phase = _initial_nutation(sc)
    rates = transverse_rates_for_nutation(
        craft,
        spin,
        values.get("initial.nutation_angle", angle) * DEG,
        values.get("initial.nutation_phase", phase) * DEG,
    )
    initial = dataclasses.replace(
        init,
        spin_rate=spin,
        transverse_rates=rates,
        beta=values.get("initial.beta", math.degrees(init.beta)) * DEG,
        beta_rate=values.get("initial.beta_rate", math.degrees(init.beta_rate)) * DEG,
    )
    sensors = msgspec.structs.replace(
        sc.sensors,
        gyro_noise_density=max(values.get("sensors.gyro_noise_density", sc.sensors.gyro_noise_density), 0.0),
        hinge_noise=max(values.get("sensors.hinge_noise", sc.sensors.hinge_noise), 0.0),
    )
    return dataclasses.replace(
        sc, spacecraft=craft, initial=initial, sensors=sensors, seed=seed, document=None
    )


def tau_from_rates(t: np.ndarray, rates: np.ndarray, s: complex, t_end: float) -> float:
    """The nutation's decay time constant (s) in a run's true transverse rates (n, 2) at times t (s): the
    monitor's damped-mode fit (`estimators.fit_damped_mode`) of their block means (1/16 of a period)
    from two periods (the other modes gone) to t_end, started at the exact mode s (1/s); nan where it
    does not fit, inf where it does not decay. On a hinge without stiction it gives the exact linear
    model's tau to 0.03 % (the galileo-like science phase); stiction's friction shows as itself."""
    period = 2 * math.pi / s.imag
    use = (t >= 2 * period) & (t <= t_end)
    step = max(1, round(period / 16 / (t[1] - t[0]))) if len(t) > 1 else 1
    m = np.count_nonzero(use) // step * step
    if m < 8 * step:
        return math.nan
    tb = t[use][:m].reshape(-1, step).mean(axis=1)
    Yb = rates[use][:m].reshape(-1, step, 2).mean(axis=1)
    fit = fit_damped_mode(tb, Yb, np.ones(2), max(-s.real, 1e-9), s.imag)
    if fit is None:
        return math.nan
    return 1.0 / fit.alpha if fit.alpha > 0 else math.inf


def run_one(nominal: Scenario, campaign: Campaign, index: int, monitor: bool = False) -> dict[str, Any]:
    """Run `index` of the campaign: its inputs and outputs as one row."""
    values, seed = draw(campaign, index, nominal_values(nominal))
    values = {**campaign.fixed, **values}  # the file's [set] values, then the draws
    row: dict[str, Any] = {
        "run": index,
        "seed": seed,
        **{f"in.{k}": v for k, v in values.items() if k not in campaign.fixed},
    }
    try:
        sc = apply(nominal, values, seed)
    except InputFileError as exc:
        return {**row, "error": "; ".join(exc.problems)}
    craft, init = sc.spacecraft, sc.initial
    mp, spin = craft.mass_properties, init.spin_rate
    K, b = craft.hinge.spring(init.spring), craft.hinge.damping
    row["exact.tau"] = float(exact_tau(mp, K, b, spin))  # Eqs. 7-9
    row["exact.margin"] = float(theory.stability_margin(mp, K, spin, craft.j0))  # Eq. 39
    row["exact.wobble_amplification"] = float(theory.wobble_amplification(mp, K, spin, craft.j0))  # Eq. 38
    sim = Simulation(sc)
    config = config_message(sim, 0, "start")
    block = sim.advance(sim.total_samples)
    seen = complex(exact_modes(mp, K, b, spin).oscillatory_eigenvalue)  # what the gyros see oscillate
    period = 2 * math.pi / seen.imag if seen.imag > 0 else 2 * math.pi / float(theory.lambda_rigid(mp, spin))
    theta = block.nutation_angle
    # the decay over the first three exact time constants: past them a stiction floor is near
    t_end = min(float(block.t[-1]), 3.0 / -seen.real) if seen.real < 0 else float(block.t[-1])
    row["sim.tau"] = tau_from_rates(block.t, block.rates[:, :2], seen, t_end) if seen.imag > 0 else math.nan
    last = block.t >= block.t[-1] - period
    row["sim.residual_nutation_deg"] = math.degrees(float(np.mean(theta[last])))
    row["sim.max_nutation_deg"] = math.degrees(float(np.max(theta)))
    if monitor:
        row.update(_monitored(sc, config, block, row["exact.tau"]))
    return {**row, "error": ""}


def _monitored(sc: Scenario, config: Any, block: Any, tau_exact: float) -> dict[str, Any]:
    """The monitor over the run's telemetry, told the run's own spacecraft (as the ground would be if it
    knew it: a TAU_INCONSISTENT or a damper alarm is then false): its last tau with its interval, whether
    that holds the exact tau, and the warnings it raised."""
    m = Monitor(MonitorSettings())
    m.configure(config)
    last, raised = None, set()
    for msg in telemetry_messages(sc.craft_id, block):
        out = m.telemetry(msg)
        if out.estimates:
            last = out.estimates[-1][1]
        raised |= {e.name for _, e in out.events if e.state == EventState.RAISED and e.severity in _WARNINGS}
    tau = last.tau if last is not None else None
    lo, hi = last.tau_95 if last is not None and last.tau_95 is not None else (None, None)
    nan = math.nan
    return {
        "monitor.tau": nan if tau is None else tau,
        "monitor.tau_lo": nan if lo is None else lo,
        "monitor.tau_hi": nan if hi is None else hi,
        "monitor.covers_exact": bool(lo is not None and hi is not None and lo <= tau_exact <= hi),
        "monitor.false_alarm": bool(raised & FALSE_WHEN_TOLD_THE_TRUTH),
        "monitor.raised": ",".join(sorted(raised)),
    }
