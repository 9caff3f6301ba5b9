"""Make the independent telemetry in basilisk_telemetry/: Basilisk runs of a hinged boom whose true
spring and dashpot differ from the design the monitor is told, written as a flight archive would be.

Not part of the test run (Basilisk is a 73 MB wheel): the files it writes are kept in the repository.
To remake them (about a minute):

    python -m venv /tmp/bsk && /tmp/bsk/bin/pip install bsk==2.12.1 numpy
    /tmp/bsk/bin/python tests/reference/make_basilisk_telemetry.py

Basilisk 2.12.1: a Spacecraft hub and one HingedRigidBodyStateEffector (a rigid boom on a 1-DOF hinge
with a linear spring k and damper c), fixed-step RK4 at 0.05 s, sampled at 10 Hz. The geometry is the
large boom of basilisk_hinged_boom.json (hub 2000 kg, boom 100 kg with its c.m. 5 m out, hinge 1.5 m
from the hub's c.m.), at 3.15 rpm, starting with omega_x = 0.02 Omega and the boom undeflected.

The files are what a ground archive gives, not nutmon's axes: a CSV (gzip) with ISO-8601 UTC times,
three gyro channels in deg/s in the sensor frame (gyro_a = -w_y, gyro_b = w_x, gyro_c = w_z of the
hub, i.e. the paper's X, Y, Z are gyro_b, -gyro_a, gyro_c) and the boom angle in deg; white noise of
1e-5 rad/s per gyro sample and 2e-5 rad on the hinge angle (seeded).
"""

from __future__ import annotations

import csv
import datetime as dt
import gzip
import json
import math
from pathlib import Path

import numpy as np

HERE = Path(__file__).parent / "basilisk_telemetry"
EPOCH = dt.datetime(2026, 3, 1, tzinfo=dt.UTC)
OMEGA = 3.15 * 2 * math.pi / 60  # rad/s
DESIGN = {"K": 300.0, "b": 1800.0}  # what the spacecraft file (rig_boom.toml) says
RATE_HZ, DT = 10.0, 0.05
GYRO_NOISE, HINGE_NOISE = 1e-5, 2e-5  # rad/s, rad per sample

# (name, true K N m/rad, true b N m s/rad, duration s): a nominal control and three broken hinges
CASES = [
    ("nominal", 300.0, 1800.0, 2400.0),
    ("leak", 300.0, 720.0, 3600.0),  # the dashpot at 40 % of design
    ("stiff", 480.0, 1800.0, 2400.0),  # the spring 1.6x
    ("soft_heavy", 210.0, 3240.0, 2400.0),  # the spring 0.7x and the dashpot 1.8x
]


def run(K: float, b: float, duration: float) -> dict[str, np.ndarray]:
    from Basilisk.architecture import messaging
    from Basilisk.simulation import hingedRigidBodyStateEffector, spacecraft
    from Basilisk.utilities import SimulationBaseClass, macros

    sim = SimulationBaseClass.SimBaseClass()
    proc = sim.CreateNewProcess("p")
    proc.addTask(sim.CreateNewTask("t", macros.sec2nano(DT)))
    sc = spacecraft.Spacecraft()
    sc.hub.mHub = 2000.0
    sc.hub.r_BcB_B = [[0.0], [0.0], [0.0]]
    sc.hub.IHubPntBc_B = [[3000.0, 0, 0], [0, 2600.0, 0], [0, 0, 4600.0]]
    sc.hub.omega_BN_BInit = [[0.02 * OMEGA], [0.0], [OMEGA]]
    boom = hingedRigidBodyStateEffector.HingedRigidBodyStateEffector()
    boom.mass = 100.0
    # S frame: s1 from the boom's c.m. back to the hinge (the c.m. at -d s1), s2 the hinge axis (hub X)
    boom.IPntS_S = [[2.0, 0, 0], [0, 833.333, 0], [0, 0, 833.333]]
    boom.d = 5.0
    boom.k, boom.c = K, b
    boom.r_HB_B = [[0.0], [1.5], [0.0]]
    boom.dcm_HB = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]  # h1 = -Y, h2 = X, h3 = Z
    boom.thetaInit, boom.thetaDotInit = 0.0, 0.0
    sc.addStateEffector(boom)
    sim.AddModelToTask("t", sc)
    sim.AddModelToTask("t", boom)
    every = macros.sec2nano(1.0 / RATE_HZ)
    rates = sc.scStateOutMsg.recorder(every)
    hinge = boom.hingedRigidBodyOutMsg.recorder(every)
    sim.AddModelToTask("t", rates)
    sim.AddModelToTask("t", hinge)
    sim.InitializeSimulation()
    sim.ConfigureStopTime(macros.sec2nano(duration))
    sim.ExecuteSimulation()
    del messaging
    return {
        "t": rates.times() * macros.NANO2SEC,
        "omega": np.asarray(rates.omega_BN_B),
        "theta": np.asarray(hinge.theta),
    }


def write(name: str, data: dict[str, np.ndarray], seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = len(data["t"])
    w = data["omega"] + rng.normal(0.0, GYRO_NOISE, (n, 3))
    beta = data["theta"] + rng.normal(0.0, HINGE_NOISE, n)
    gyro = np.column_stack([-w[:, 1], w[:, 0], w[:, 2]])  # the sensor frame (see the docstring)
    with gzip.open(HERE / f"{name}.csv.gz", "wt", newline="") as f:
        out = csv.writer(f)
        out.writerow(["utc", "gyro_a", "gyro_b", "gyro_c", "boom_angle"])
        for i in range(n):
            utc = (EPOCH + dt.timedelta(seconds=float(data["t"][i]))).isoformat(timespec="milliseconds")
            cells = [f"{math.degrees(x):.9g}" for x in (*gyro[i], beta[i])]
            out.writerow([utc.replace("+00:00", "Z"), *cells])


def main() -> None:
    HERE.mkdir(exist_ok=True)
    truth = []
    for seed, (name, K, b, duration) in enumerate(CASES):
        write(name, run(K, b, duration), seed)
        truth.append({"name": name, "K": K, "b": b, "duration": duration, "file": f"{name}.csv.gz"})
    doc = {
        "description": __doc__.split("\n\n")[0],
        "simulator": "Basilisk 2.12.1 (PyPI bsk), RK4 at 0.05 s",
        "spin_rate": OMEGA,
        "design": DESIGN,
        "gyro_noise": GYRO_NOISE,
        "hinge_noise": HINGE_NOISE,
        "cases": truth,
    }
    (HERE / "cases.json").write_text(json.dumps(doc, indent=1) + "\n")


if __name__ == "__main__":
    main()
