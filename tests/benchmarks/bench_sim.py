"""Benchmark: simulated seconds per wall second, nonlinear and linear models, against Basilisk.

Run: .venv/bin/python tests/benchmarks/bench_sim.py   (Basilisk comparison if `pip install bsk` is done)

1. A 3-hour Galileo-like low-spin run at 10 Hz output through `Simulation` (dynamics + sensors +
   outputs), nonlinear and linear; medians of repeated runs.
2. The three Basilisk reference cases, in the same process: wall time per simulated second and the
   fitted nutation tau's error against the exact linear value, for Basilisk (RK4, dt = 0.05 s) and for
   nutmon at dt = 0.05 s and at the largest dt whose fitted-tau error is no worse than Basilisk's.
"""

from __future__ import annotations

import dataclasses
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nutmon.sim.analysis.exact import exact_modes
from nutmon.sim.dynamics import nonlinear as dyn
from nutmon.sim.dynamics.runner import Simulation
from nutmon.sim.files.scenario import load_scenario
from records import Record
from support import REFERENCE_CASES, bodies_from_case, case_mass_properties, fit_damped_sinusoid, median_time

THREE_HOURS = 3 * 3600.0


def scenario_run(model: str) -> float:
    sc = dataclasses.replace(load_scenario("galileo_low_spin"), duration=THREE_HOURS, model=model)
    Simulation(sc).advance(1)  # compile / warm up
    return median_time(lambda: Simulation(sc).advance(10**9), 3)


def nutmon_case(case: dict, dt: float) -> tuple[float, float]:
    p = dyn.body_parameters(*bodies_from_case(case))
    Om, T = case["Omega"], case["basilisk"]["simulated_s"]
    x0 = dyn.initial_state((0.02 * Om, 0.0, Om))
    inp = dyn.make_inputs(case["K"], case["b"])
    every = max(1, round(0.1 / dt))
    dyn.simulate(p, x0, inp, 10 * dt, dt, 1)
    wall = median_time(lambda: dyn.simulate(p, x0, inp, T, dt, every), 5)
    tr = dyn.simulate(p, x0, inp, T, dt, every)
    return wall / T, _tau_error(case, tr.t, tr.rates[:, 1])


def _tau_error(case: dict, t: np.ndarray, w_y: np.ndarray) -> float:
    T = case["basilisk"]["simulated_s"]
    keep = t > 0.1 * T
    tau, _ = fit_damped_sinusoid(t[keep], w_y[keep], case["basilisk"]["tau"], case["basilisk"]["lambda"])
    exact = float(exact_modes(case_mass_properties(case), case["K"], case["b"], case["Omega"]).tau)
    return abs(tau / exact - 1)


def basilisk_case(case: dict, dt: float = 0.05) -> tuple[float, float] | None:
    try:
        from Basilisk.simulation import hingedRigidBodyStateEffector, spacecraft
        from Basilisk.utilities import SimulationBaseClass, macros
    except ImportError:
        return None
    T = case["basilisk"]["simulated_s"]

    def build():
        sim = SimulationBaseClass.SimBaseClass()
        proc = sim.CreateNewProcess("p")
        proc.addTask(sim.CreateNewTask("t", macros.sec2nano(dt)))
        sc = spacecraft.Spacecraft()
        b1, b2, Om = case["body1"], case["body2"], case["Omega"]
        sc.hub.mHub = b1["mass"]
        sc.hub.r_BcB_B = [[0.0], [0.0], [0.0]]
        sc.hub.IHubPntBc_B = np.diag(b1["inertia_about_own_cm"]).tolist()
        sc.hub.omega_BN_BInit = [[0.02 * Om], [0.0], [Om]]
        panel = hingedRigidBodyStateEffector.HingedRigidBodyStateEffector()
        panel.mass = b2["mass"]
        ixx, iyy, izz = b2["inertia_about_own_cm"]
        panel.IPntS_S = [[iyy, 0, 0], [0, ixx, 0], [0, 0, izz]]  # s1 along the boom, s2 the hinge
        panel.d = b2["cm_from_hinge"][1]
        panel.k, panel.c = case["K"], case["b"]
        panel.r_HB_B = [[v] for v in b1["hinge_from_own_cm"]]
        panel.dcm_HB = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]  # h1 = -Y, h2 = X (hinge)
        sc.addStateEffector(panel)
        sim.AddModelToTask("t", sc)
        sim.AddModelToTask("t", panel)
        rec = sc.scStateOutMsg.recorder(macros.sec2nano(0.1))
        sim.AddModelToTask("t", rec)
        sim.InitializeSimulation()
        sim.ConfigureStopTime(macros.sec2nano(T))
        return sim, rec

    walls = []
    for _ in range(3):
        sim, rec = build()
        t0 = time.perf_counter()
        sim.ExecuteSimulation()
        walls.append(time.perf_counter() - t0)
    return statistics.median(walls) / T, _tau_error(case, rec.times() * 1e-9, np.array(rec.omega_BN_B)[:, 1])


def main() -> None:
    record = Record("sim")
    for model in ("nonlinear", "linear"):
        wall = scenario_run(model)
        record.add(f"3-hour run at 10 Hz, {model}", wall, "s wall", "dynamics, sensors and outputs")
        print(
            f"3-hour Galileo-like run at 10 Hz, {model:9s}: median {wall:.3f} s wall = "
            f"{THREE_HOURS / wall:,.0f} simulated s per wall s"
        )
    print()
    head = ("case", "Basilisk ms/s", "tau err", "| nutmon dt", "ms/s", "tau err", "speed-up")
    print("{:22s} {:>13s} {:>8s} {:>11s} {:>7s} {:>8s} {:>8s}".format(*head))
    for case in REFERENCE_CASES:
        bsk = basilisk_case(case)
        rows = [(dt, *nutmon_case(case, dt)) for dt in (0.05, 0.1, 0.2, 0.4)]
        if bsk is not None:
            record.anchor(
                f"Basilisk, {case['name']}, dt 0.05",
                bsk[0] * 1e3,
                "ms per simulated s",
                f"tau err {bsk[1]:.1e}",
            )
        for dt, ms, err in rows:
            note = f"tau err {err:.1e}" + (
                f"; {bsk[0] / ms:.0f}x Basilisk at dt 0.05" if bsk is not None else ""
            )
            record.add(f"{case['name']}, dt {dt:g}", ms * 1e3, "ms per simulated s", note)
            if bsk is None:
                print(f"{case['name']:22s} {'(no bsk)':>13s} {'':>8s} | {dt:9.2f} {ms * 1e3:7.4f} {err:8.1e}")
            else:
                mark = "" if err <= max(bsk[1], 1e-12) * 1.05 else "  (less accurate)"
                print(
                    f"{case['name']:22s} {bsk[0] * 1e3:13.3f} {bsk[1]:8.1e} | {dt:9.2f} {ms * 1e3:7.4f} "
                    f"{err:8.1e} {bsk[0] / ms:7.0f}x{mark}"
                )
    record.write()


if __name__ == "__main__":
    main()
