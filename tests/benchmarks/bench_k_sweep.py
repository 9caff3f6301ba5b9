"""Benchmark: a 10,000-point K sweep of the closed forms and the exact eigen-analysis.

Run: .venv/bin/python tests/benchmarks/bench_k_sweep.py
Reports medians of repeated runs, and the ratio against a baseline in the same process: the same
quantities computed by a Python loop of scalar calls (per point, extrapolated to 10,000 points).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nutmon.sim.analysis import theory
from nutmon.sim.analysis.design import design
from nutmon.sim.analysis.exact import exact_modes
from nutmon.sim.files.spacecraft_file import load_spacecraft
from records import Record
from support import median_time

N = 10_000
REPEATS = 7


def sweep(mp, K, b, Om, j0) -> dict[str, np.ndarray]:
    lam = theory.lambda_improved(mp, K, Om)
    b0 = theory.damping_b0(mp, K, Om, lam)
    return {
        "zeta": theory.stability_zeta(mp, K, Om),
        "aw": theory.wobble_amplification(mp, K, Om, j0),
        "tau30": theory.tau_closed_form(mp, K, b, Om, lam),
        "tau0": theory.tau0(mp, K, Om, lam),
        "exact_b": exact_modes(mp, K, b, Om).tau,
        "exact_b0": exact_modes(mp, K, b0, Om).tau,
    }


def main() -> None:
    craft = load_spacecraft("galileo-like")
    mp, phase = craft.mass_properties, craft.phases[0]
    Om, b, j0 = phase.spin_rate, craft.hinge.damping, craft.j0
    K = np.geomspace(1.0, 1e6, N)
    t_vec = median_time(lambda: sweep(mp, K, b, Om, j0))
    n_scalar = 200
    Ks = K[:: N // n_scalar]
    t_loop = median_time(lambda: [sweep(mp, float(k), b, Om, j0) for k in Ks], repeats=3) * N / len(Ks)
    vec = sweep(mp, K, b, Om, j0)
    loop = [sweep(mp, float(k), b, Om, j0) for k in Ks[:5]]
    for i, row in enumerate(loop):  # same numbers either way
        assert np.isclose(row["exact_b0"], vec["exact_b0"][i * (N // n_scalar)], rtol=1e-12)
    t_design = median_time(lambda: design(craft, points=N), repeats=3)
    print(f"K sweep, {N} points, closed forms + 2 exact eigen-solves: median {t_vec * 1e3:.1f} ms")
    print(
        f"scalar-loop baseline (extrapolated to {N} points):       {t_loop * 1e3:.0f} ms  "
        f"(vectorised is {t_loop / t_vec:.0f}x faster)"
    )
    print(f"full design() on the preset, {N}-point grid, 2 phases:     median {t_design * 1e3:.0f} ms")
    record = Record("k_sweep", {"points": N})
    record.add("K sweep, closed forms + 2 exact eigen-solves", t_vec * 1e3, "ms", "median")
    record.anchor("the same as a scalar loop (extrapolated)", t_loop * 1e3, "ms", "")
    record.add("design() on the preset, 2 phases", t_design * 1e3, "ms", "median")
    record.write()


if __name__ == "__main__":
    main()
