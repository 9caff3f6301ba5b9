"""What a campaign's runs say: the probability that each requirement holds with its 95 % Wilson
interval (from the nonlinear runs where they measure it, beside the exact analysis at the same dispersed
points), the quantiles of every output, and the inputs ranked by their rank correlation with each
output (Spearman). Pure: a pandas table in, a dict out.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from nutmon.sim.files.scenario import Scenario

__all__ = ["REQUIREMENT_CHECKS", "requirements_of", "summarise", "wilson"]

Z95 = 1.959963984540054  # the normal quantile of 97.5 %

# requirement -> (column, "le" or "ge", how it is measured)
REQUIREMENT_CHECKS: dict[str, tuple[tuple[str, str, str], ...]] = {
    "max_time_constant": (("sim.tau", "le", "nonlinear"), ("exact.tau", "le", "exact")),
    "max_wobble_amplification": (("exact.wobble_amplification", "le", "exact"),),
    "max_residual_nutation_deg": (("sim.residual_nutation_deg", "le", "nonlinear"),),
    "min_stability_margin": (("exact.margin", "ge", "exact"),),
}
OUTPUTS = (
    "exact.tau", "exact.margin", "exact.wobble_amplification", "sim.tau", "sim.residual_nutation_deg",
    "sim.max_nutation_deg", "monitor.tau",
)  # fmt: skip


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion k/n (95 % by default)."""
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    # exactly 0 and 1 at the ends (the formula's rounding left 0.9999999999999999)
    return (0.0 if k == 0 else max(0.0, centre - half), 1.0 if k == n else min(1.0, centre + half))


def requirements_of(sc: Scenario, overrides: dict[str, float]) -> dict[str, float]:
    """The requirements the runs are judged on: the scenario's phase's (or the spacecraft's), a margin
    above 0, and the dispersion file's overrides."""
    craft = sc.spacecraft
    phase = sc.document.scenario.phase if sc.document is not None else None
    r = craft.phase(phase).requirements if phase else craft.requirements
    out = {
        "max_time_constant": r.max_time_constant,
        "max_wobble_amplification": r.max_wobble_amplification,
        "max_residual_nutation_deg": math.degrees(r.max_residual_nutation),
        "min_stability_margin": 0.0,
    }
    return {**out, **overrides}


def summarise(table: Any, requirements: dict[str, float]) -> dict[str, Any]:
    """The campaign's summary from its table (pandas, one row per run)."""
    built = table[table["error"] == ""] if "error" in table else table
    n_all, n = len(table), len(built)
    probabilities = []
    for name, limit in requirements.items():
        for column, sense, how in REQUIREMENT_CHECKS[name]:
            if column not in built:
                continue
            x = built[column].to_numpy(dtype=float)
            known = np.isfinite(x) | np.isposinf(x)
            ok = (x[known] <= limit) if sense == "le" else (x[known] >= limit)
            k, m = int(np.count_nonzero(ok)), int(np.count_nonzero(known))
            lo, hi = wilson(k, m)
            probabilities.append(
                {"requirement": name, "limit": limit, "measured_by": how, "column": column, "met": k,
                 "runs": m, "probability": k / m if m else math.nan, "ci95": [lo, hi]}
            )  # fmt: skip
    inputs = [c for c in built.columns if c.startswith("in.")]
    quantiles, sensitivity = {}, {}
    for col in (c for c in OUTPUTS if c in built):
        x = built[col].to_numpy(dtype=float)
        finite = np.isfinite(x)
        if not finite.any():
            continue
        q = np.quantile(x[finite], [0.05, 0.5, 0.95])
        quantiles[col] = {
            "p05": float(q[0]),
            "p50": float(q[1]),
            "p95": float(q[2]),
            "runs": int(finite.sum()),
        }
        sensitivity[col] = _ranking(built, inputs, col)
    out: dict[str, Any] = {"runs": n_all, "built": n, "unphysical": n_all - n, "requirements": probabilities,
                           "quantiles": quantiles, "sensitivity": sensitivity}  # fmt: skip
    if "monitor.covers_exact" in built:
        cov = built["monitor.covers_exact"].astype(bool)
        fa = built["monitor.false_alarm"].astype(bool)
        out["monitor"] = {
            "tau_interval_holds_exact": {
                "runs": int(cov.sum()),
                "of": n,
                "ci95": list(wilson(int(cov.sum()), n)),
            },
            "false_alarms": {"runs": int(fa.sum()), "of": n, "ci95": list(wilson(int(fa.sum()), n))},
        }
    return out


def _ranking(table: Any, inputs: list[str], output: str) -> list[dict[str, float | str]]:
    """The inputs by |Spearman rho| with `output`, largest first (rows where both are finite), each with
    the p-value of no correlation (an input that does not matter has |rho| ~ 1/sqrt(runs) all the same)."""
    from scipy.stats import spearmanr

    y = table[output].to_numpy(dtype=float)
    out = []
    for col in inputs:
        x = table[col].to_numpy(dtype=float)
        both = np.isfinite(x) & np.isfinite(y)
        if both.sum() < 3 or np.ptp(x[both]) == 0 or np.ptp(y[both]) == 0:
            continue
        r = spearmanr(x[both], y[both])
        out.append({"input": col[3:], "rho": float(r.statistic), "p": float(r.pvalue)})
    return sorted(out, key=lambda r: -abs(float(r["rho"])))
