"""Readable tables and machine-readable documents of predictions and designs (pure: data in, text out)."""

from __future__ import annotations

import math
from typing import Any

from nutmon.schemas.codec import json_safe
from nutmon.sim.analysis.design import DesignResult, KInterval
from nutmon.sim.analysis.predict import Prediction, RequirementCheck
from nutmon.sim.model.spacecraft import Phase, Spacecraft

__all__ = [
    "DEG",
    "design_document",
    "design_text",
    "fmt",
    "pct",
    "prediction_document",
    "prediction_rows",
    "prediction_text",
    "spacecraft_header",
]

DEG = 180.0 / math.pi


def fmt(x: float | None, digits: int = 5) -> str:
    """A number for a table: 5 significant digits, 'inf', or '-' for nothing."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    if isinstance(x, float) and math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return f"{x + 0.0:.{digits}g}"  # + 0.0 turns -0.0 into 0.0


def pct(value: float | None, truth: float | None) -> str:
    if value is None or truth is None or not (math.isfinite(value) and math.isfinite(truth)) or truth == 0:
        return ""
    return f"{100.0 * (value / truth - 1.0):+.2f} %"


def _table(header: tuple[str, ...], rows: list[tuple[str, ...]]) -> str:
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    line = "  ".join("-" * w for w in widths)
    out = ["  ".join(h.ljust(w) for h, w in zip(header, widths, strict=True)), line]
    for r in rows:
        out.append("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip())
    return "\n".join(out)


def prediction_rows(p: Prediction) -> list[tuple[str, str, str, str, str, str]]:
    """(quantity, closed form, exact, error, unit, source) for every prediction of a phase."""
    rows: list[tuple[str, str, str, str, str, str]] = []

    def row(name: str, closed: float | None, exact: float | None, unit: str, source: str) -> None:
        rows.append((name, fmt(closed), fmt(exact), pct(closed, exact), unit, source))

    row("nutation frequency lambda0 (rigid)", p.lambda0, p.lambda_exact, "rad/s", "Sec. II.B | eig Eqs. 7-9")
    row("nutation frequency, improved (1 step)", p.lambda_improved, p.lambda_exact, "rad/s", "after Eq. 14")
    row(
        "nutation frequency, iterated (b = 0)",
        p.lambda_converged,
        p.lambda_exact_undamped,
        "rad/s",
        "after Eq. 14 | eig, b = 0",
    )
    row("coupling g", p.g, None, "kg m^2/s", "Eq. 12")
    row("stiffness u (improved lambda)", p.u_improved, None, "N m/rad", "Eq. 13")
    row("damping v = b lambda", p.v_improved, None, "N m/rad", "Eq. 14")
    row("energy factor Gamma", p.gamma_improved, None, "kg m^2", "Eq. 26 (corrected)")
    row("time constant tau (lambda0)", p.tau_eq30_lambda0, p.tau_exact, "s", "Eq. 30 | eig Eqs. 7-9")
    row("time constant tau (improved lambda)", p.tau_eq30_improved, p.tau_exact, "s", "Eq. 30 | eig Eqs. 7-9")
    row("validity 1 - exp(-2 pi/(lambda tau))", p.validity_check, None, "-", "Sec. II.B check (<< 1)")
    row("optimal damping b0", p.b0, p.b_opt_exact, "N m s/rad", "Eq. 32 | min of exact tau")
    row(
        "optimal damping, Eq. 31 iterated",
        p.b_opt_eq30,
        p.b_opt_exact,
        "N m s/rad",
        "Eq. 31 | min of exact tau",
    )
    row(
        "minimum time constant tau0 (nutation at b0)", p.tau0, p.tau_nutation_at_b0, "s", "Eq. 34 | eig at b0"
    )
    row(
        "governing-mode tau at b0", None, p.tau_governing_at_b0, "s", "eig: slowest mode moving the spin axis"
    )
    row("governing-mode tau at its optimum", None, p.tau_governing_at_b_opt, "s", "eig at b_opt (exact)")
    row("tau / tau0 at the configured b", p.tau_ratio_eq35, None, "-", "Eq. 35")
    row("slowest non-oscillating mode", None, p.slow_real_tau, "s", "eig Eqs. 7-9")
    row("governing mode time constant", None, p.tau_governing, "s", "eig: slowest mode moving the spin axis")
    row("nutation growth (e-folding) time", None, p.growth_time, "s", "eig: the nutation root, if it grows")
    row("stability parameter zeta", p.zeta, None, "-", "Eq. 40")
    row("stability margin 1 - zeta - J0/(C-B)", p.stability_margin, None, "-", "Eq. 39")
    row("wobble amplification A_w11 (no J0)", p.wobble_amplification_eq37, None, "-", "Eq. 37")
    row("wobble amplification A_w11 (with J0)", p.wobble_amplification_eq38, None, "-", "Eq. 38")
    row(
        "residual nutation from stiction (cone)",
        p.residual_nutation * DEG,
        None,
        "deg",
        "Eq. 44 x axis ratio",
    )
    row("  Eq. 44's axis theta_xnR", p.residual_nutation_eq44 * DEG, None, "deg", "Eq. 44")
    if p.stiction_spec is not None:
        row("stiction torque spec T_ST <", p.stiction_spec, None, "N m", "Sec. VI.A")
    row("trap state dI_yz per rad of beta", p.trap_dIyz_per_rad, None, "kg m^2/rad", "Eq. 45")
    row("BFT wobble w_xw", p.bft_w_xw, None, "rad/s", "Eq. 46")
    row("BFT wobble w_yw", p.bft_w_yw, None, "rad/s", "Eq. 46")
    row("BFT wobble beta_w", p.bft_beta_w * DEG, None, "deg", "Eq. 46")
    row("BFT wobble angle (Z to H)", p.bft_wobble_angle * DEG, None, "deg", "Eq. 19")
    row("BFT trap state dI_yz", p.bft_dIyz, None, "kg m^2", "Eq. 45")
    row("TAL hinge torque T_beta", p.tal_torque, None, "N m", "Eq. 47")
    row("TAL wobble w_yw", p.tal_w_yw, None, "rad/s", "Eq. 48")
    row("TAL wobble beta_w", p.tal_beta_w * DEG, None, "deg", "Eq. 48")
    row("TAL wobble angle (Z to H)", p.tal_wobble_angle * DEG, None, "deg", "Eq. 19")
    row("TAL trap state dI_yz", p.tal_dIyz, None, "kg m^2", "Eq. 45")
    return rows


def _check_value(c: RequirementCheck) -> tuple[str, str]:
    if c.unit == "rad":
        return fmt(c.value * DEG), fmt(c.limit * DEG)
    return fmt(c.value), fmt(c.limit)


def prediction_text(phase: Phase, p: Prediction, checks: list[RequirementCheck]) -> str:
    """The readable table of `nutmon predict` for one phase."""
    head = (
        f'Phase "{phase.name}": spin {phase.spin_rate_rpm:.4g} rpm ({phase.spin_rate:.5g} rad/s), '
        f"{phase.spring} spring K = {fmt(p.K)} N m/rad, b = {fmt(p.b)} N m s/rad, J0 = {fmt(p.j0)} kg m^2"
    )
    regime = f"Exact linear analysis: {p.regime_text}."
    if math.isfinite(p.divergence_time):
        regime += f" Divergence e-folding time {fmt(p.divergence_time)} s."
    notes = []
    if p.validity_check > 0.1:
        notes.append(
            f"note: 1 - exp(-2 pi/(lambda tau)) = {p.validity_check:.3g} is not << 1: Eq. 30's slow-decay "
            "assumption is weak here; trust the exact column."
        )
    if p.regime != 0:
        notes.append("note: outside the nominal regime the closed-form tau does not describe the decay.")
    for key, why in p.reasons:
        if key in ("b_opt_eq30", "b_opt_exact"):
            notes.append(f"note: {key} is not defined: {why}.")
    req_rows = []
    for c in checks:
        value, limit = _check_value(c)
        unit = "deg" if c.unit == "rad" else c.unit
        req_rows.append((c.name, value, f"<= {limit}", unit, "PASS" if c.passed else "FAIL", c.basis))
    parts = [
        head,
        regime,
        "",
        _table(("quantity", "closed form", "exact", "error", "unit", "source"), prediction_rows(p)),
        "",
        "Requirements",
        _table(("requirement", "value", "limit", "unit", "result", "judged on"), req_rows),
    ]
    if notes:
        parts += ["", *notes]
    return "\n".join(parts)


def spacecraft_header(craft: Spacecraft) -> str:
    mp = craft.mass_properties
    lines = [
        f"{craft.name} [{craft.id}]",
        f"  A, B, C = {mp.A:.6g}, {mp.B:.6g}, {mp.C:.6g} kg m^2 (system c.m., beta = 0); "
        f"I_xy = {mp.Ixy:.4g} kg m^2",
        f"  J = {mp.J:.6g}, J' = {mp.Jp:.6g}, J* = {mp.Js:.6g} kg m^2; reduced mass m = {mp.m:.6g} kg; "
        f"J/(C-B) = {mp.J / (mp.C - mp.B):.4g}",
    ]
    lines += [f"  warning: {w}" for w in craft.warnings]
    return "\n".join(lines)


def prediction_document(
    craft: Spacecraft, items: list[tuple[Phase, Prediction, list[RequirementCheck]]]
) -> dict[str, Any]:
    """The JSON document of `nutmon predict --json` (SI units; null where a value does not exist)."""
    mp = craft.mass_properties
    return json_safe(
        {
            "spacecraft": {"id": craft.id, "name": craft.name, "description": craft.description},
            "units": "SI: kg, m, s, rad, rad/s, N m/rad, N m s/rad, kg m^2",
            "mass_properties": mp.__dict__,
            "j0": craft.j0,
            "warnings": list(craft.warnings),
            "phases": [
                {
                    "name": phase.name,
                    "spin_rate": phase.spin_rate,
                    "spin_rate_rpm": phase.spin_rate_rpm,
                    "spring": phase.spring,
                    "prediction": pred.as_dict(),
                    "tau_eq30_error_lambda0": pred.tau_eq30_error_lambda0,
                    "tau_eq30_error_improved": pred.tau_eq30_error_improved,
                    "requirements": [c.__dict__ for c in checks],
                    "requirements_met": all(c.passed for c in checks),
                }
                for phase, pred, checks in items
            ],
        }
    )


def _interval_text(intervals: tuple[KInterval, ...]) -> str:
    if not intervals:
        return "none"
    parts = []
    for iv in intervals:
        low = f"<= {fmt(iv.low)}" if iv.open_low else fmt(iv.low)
        high = f">= {fmt(iv.high)}" if iv.open_high else fmt(iv.high)
        parts.append(f"[{low}, {high}]")
    return " U ".join(parts) + " N m/rad"


def design_text(craft: Spacecraft, result: DesignResult) -> str:
    """The summary printed by `nutmon design` (Sec. VI)."""
    out = [spacecraft_header(craft), "", "Spring constant per phase (Sec. VI.B; tau is exact at b = b0(K))"]
    for pd in result.phases:
        req = pd.phase.requirements
        rpm, a_max, tau_max = pd.phase.spin_rate_rpm, req.max_wobble_amplification, req.max_time_constant
        out.append(
            f"  {pd.phase.name}: {rpm:.4g} rpm, A_w11 <= {fmt(a_max)} needs K >= {fmt(pd.k_min_wobble)} "
            f"(Eq. 38); with tau <= {fmt(tau_max)} s: K in {_interval_text(pd.intervals)}"
        )
        p = pd.prediction
        verdict = "OK" if pd.selected_ok else "OUTSIDE"
        out.append(
            f"    selected {pd.phase.spring} spring K = {fmt(pd.K_selected)}: {verdict}; "
            f"at the configured b: tau = {fmt(p.tau_exact)} s "
            f"(Eq. 30: {fmt(p.tau_eq30_lambda0)} with lambda0, {fmt(p.tau_eq30_improved)} improved), "
            f"A_w11 = {fmt(p.wobble_amplification_eq38)}, "
            f"margin = {fmt(p.stability_margin)}"
        )
    out.append("")
    if result.single_k_possible:
        out.append(f"One spring constant serves every phase: K in {_interval_text(result.single_k)}")
    else:
        out.append(
            "One spring constant cannot meet every phase's requirements: a two-position spring is needed."
        )
    for setting, intervals, k, ok in (
        ("low", result.low_spring, result.k_low, result.k_low_ok),
        ("high", result.high_spring, result.k_high, result.k_high_ok),
    ):
        names = ", ".join(p.phase.name for p in result.phases if p.phase.spring == setting) or "-"
        out.append(
            f"  {setting} spring (phases {names}): K in {_interval_text(intervals)}; "
            f"configured k_{setting} = {fmt(k)}: {'OK' if ok else 'OUTSIDE'}"
        )
    d = result.damping
    out += [
        "",
        f"Damping (Sec. III, VI.C), optimised for phase {d.phase} at K = {fmt(d.K)} N m/rad:",
        f"  b0 (Eq. 32) = {fmt(d.b0)}, Eq. 31 iterated = {fmt(d.b_opt_eq30)}, "
        f"exact optimum = {fmt(d.b_opt_exact)} N m s/rad",
        f"  governing-mode tau (exact): {fmt(d.tau_governing_opt)} s at the optimum, "
        f"{fmt(d.tau_governing_b0)} s at b0, "
        f"{fmt(d.tau_governing_configured)} s at the configured b = {fmt(d.b_configured)} "
        f"({pct(d.tau_governing_configured, d.tau_governing_opt) or '-'} from the optimum)",
        "",
        "Stiction (Sec. VI.A, Eq. 44):",
    ]
    for name, spec in result.stiction.per_phase:
        out.append(f"  {name}: T_ST < {fmt(spec)} N m")
    s = result.stiction
    out.append(
        f"  specification: T_ST < {fmt(s.spec)} N m; configured {fmt(s.configured)} N m: "
        f"{'OK' if s.configured_ok else 'TOO HIGH'}"
    )
    return "\n".join(out)


def design_document(craft: Spacecraft, result: DesignResult) -> dict[str, Any]:
    """The design summary as a JSON-ready document (the curves are in the plots, not here)."""

    def ivs(intervals: tuple[KInterval, ...]) -> list[dict[str, Any]]:
        return [iv.__dict__ for iv in intervals]

    return json_safe(
        {
            "spacecraft": craft.id,
            "phases": [
                {
                    "name": pd.phase.name,
                    "k_min_wobble": pd.k_min_wobble,
                    "k_admissible": ivs(pd.intervals),
                    "k_selected": pd.K_selected,
                    "k_selected_ok": pd.selected_ok,
                }
                for pd in result.phases
            ],
            "single_k_possible": result.single_k_possible,
            "single_k": ivs(result.single_k),
            "low_spring": {
                "admissible": ivs(result.low_spring),
                "k_low": result.k_low,
                "ok": result.k_low_ok,
            },
            "high_spring": {
                "admissible": ivs(result.high_spring),
                "k_high": result.k_high,
                "ok": result.k_high_ok,
            },
            "damping": result.damping.__dict__,
            "stiction": {
                "per_phase": [{"phase": n, "max_stiction_torque": v} for n, v in result.stiction.per_phase],
                "spec": result.stiction.spec,
                "configured": result.stiction.configured,
                "ok": result.stiction.configured_ok,
            },
        }
    )
