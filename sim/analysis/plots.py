"""PNG plots of the design (matplotlib, Agg backend: no display needed). Thin adapter over `design`."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from nutmon.sim.analysis import theory
from nutmon.sim.analysis.design import DesignResult, PhaseDesign
from nutmon.sim.analysis.exact import exact_modes
from nutmon.sim.model.spacecraft import Spacecraft

__all__ = ["plot_damping", "plot_tradeoff", "write_design_plots"]


def _tradeoff_axes(ax: plt.Axes, pd: PhaseDesign) -> None:
    c = pd.curve
    req = pd.phase.requirements
    stable = np.isfinite(c.wobble_amplification)
    x = c.wobble_amplification[stable]
    ax.semilogy(
        x, c.tau_governing_b0[stable], color="C0", lw=2, label="governing-mode tau at b = b0(K) (exact)"
    )
    ax.semilogy(x, c.tau0_eq34[stable], color="C1", ls="--", label="tau0, Eq. 34")
    ax.semilogy(
        x,
        c.tau_governing_design_b[stable],
        color="C2",
        ls=":",
        label="governing-mode tau at configured b (exact)",
    )
    ok = c.admissible & stable
    ax.semilogy(
        c.wobble_amplification[ok],
        c.tau_governing_b0[ok],
        color="C3",
        lw=5,
        alpha=0.35,
        label="meets both requirements",
    )
    ax.axvline(req.max_wobble_amplification, color="k", lw=1, ls="-.")
    ax.axhline(req.max_time_constant, color="k", lw=1, ls="-.")
    ax.annotate(
        f"A_w11 max {req.max_wobble_amplification:g}",
        (req.max_wobble_amplification, ax.get_ylim()[1]),
        rotation=90,
        va="top",
        ha="right",
        xytext=(-2, -2),
        textcoords="offset points",
        fontsize=8,
    )
    ax.annotate(
        f"tau max {req.max_time_constant:g} s",
        (x.min() if x.size else 1.0, req.max_time_constant),
        va="bottom",
        fontsize=8,
    )
    # K labels along the curve, one per decade.
    last: tuple[float, float] | None = None
    for k_dec in 10.0 ** np.arange(np.floor(np.log10(c.K[0])), np.ceil(np.log10(c.K[-1])) + 1):
        i = int(np.argmin(np.abs(np.log(c.K / k_dec))))
        if stable[i] and np.isfinite(c.tau_governing_b0[i]):
            here = (float(c.wobble_amplification[i]), float(np.log10(c.tau_governing_b0[i])))
            if last is not None and abs(here[0] - last[0]) < 0.03 and abs(here[1] - last[1]) < 0.3:
                continue  # too close to the previous label to read
            last = here
            ax.plot(c.wobble_amplification[i], c.tau_governing_b0[i], "o", color="C0", ms=3)
            ax.annotate(
                f"K={k_dec:g}",
                (c.wobble_amplification[i], c.tau_governing_b0[i]),
                fontsize=7,
                xytext=(3, 3),
                textcoords="offset points",
            )
    p = pd.prediction
    ax.plot(
        p.wobble_amplification_eq38,
        p.tau_exact,
        "*",
        color="C3",
        ms=12,
        label=f"configured: K={pd.K_selected:g}, b={p.b:g}",
    )
    ax.set_xlabel("wobble amplification A_w11 (Eq. 38)")
    ax.set_ylabel("nutation time constant tau, s")
    ax.set_title(f"{pd.phase.name}: {pd.phase.spin_rate_rpm:.3g} rpm, {pd.phase.spring} spring")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="best")


def plot_tradeoff(pd: PhaseDesign, path: Path) -> Path:
    """Fig. 2 for one phase: tau against A_w11 with K as the parameter, requirement lines."""
    fig, ax = plt.subplots(figsize=(7, 5), dpi=110)
    _tradeoff_axes(ax, pd)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_damping(craft: Spacecraft, result: DesignResult, path: Path, points: int = 400) -> Path:
    """tau against b for the damping phase: exact, Eq. 30 (lambda0, improved) and Eq. 35."""
    mp = craft.mass_properties
    d = result.damping
    phase = craft.phase(d.phase)
    b = np.geomspace(d.b0 / 30, d.b0 * 30, points)
    lam0 = theory.lambda_rigid(mp, phase.spin_rate)
    lam1 = theory.lambda_improved(mp, d.K, phase.spin_rate)
    fig, ax = plt.subplots(figsize=(7, 5), dpi=110)
    gov = exact_modes(mp, d.K, b, phase.spin_rate).governing_tau
    ax.loglog(b, gov, color="C0", lw=2, label="exact, governing mode (eig Eqs. 7-9)")
    ax.loglog(
        b,
        theory.tau_closed_form(mp, d.K, b, phase.spin_rate, lam0),
        color="C1",
        ls="--",
        label="Eq. 30, lambda0",
    )
    ax.loglog(
        b,
        theory.tau_closed_form(mp, d.K, b, phase.spin_rate, lam1),
        color="C2",
        ls="--",
        label="Eq. 30, improved lambda",
    )
    tau0 = float(theory.tau0(mp, d.K, phase.spin_rate, lam1))
    ax.loglog(b, tau0 * theory.tau_ratio(b, d.b0), color="C4", ls=":", label="Eq. 35 x tau0")
    for value, label, color, style in (
        (d.b0, "b0 (Eq. 32)", "C1", "--"),
        (d.b_opt_exact, "exact optimum", "C0", "-"),
        (d.b_configured, "configured b", "C3", ":"),
    ):
        ax.axvline(value, color=color, lw=1, ls=style, alpha=0.8, label=f"{label} = {value:.4g}")
    ax.set_xlabel("dashpot b, N m s/rad")
    ax.set_ylabel("nutation time constant tau, s")
    ax.set_title(f"Damping for phase {d.phase} (K = {d.K:g} N m/rad)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def write_design_plots(
    craft: Spacecraft, result: DesignResult, out_dir: Path, done: Callable[[int], None] | None = None
) -> list[Path]:
    """All design plots into out_dir (created): one trade-off per phase, an overview, the damping;
    `done(n)` is told after each of them."""
    out_dir.mkdir(parents=True, exist_ok=True)
    tell = done or (lambda n: None)
    paths = []
    for pd in result.phases:
        paths.append(plot_tradeoff(pd, out_dir / f"tradeoff_{pd.phase.name}.png"))
        tell(len(paths))
    n = len(result.phases)
    fig, axes = plt.subplots(1, n, figsize=(6 * n, 4.8), dpi=100, squeeze=False)
    for ax, pd in zip(axes[0], result.phases, strict=True):
        _tradeoff_axes(ax, pd)
    fig.suptitle(f"{craft.name}: time constant vs wobble amplification (Fig. 2)", fontsize=10)
    fig.tight_layout()
    overview = out_dir / "tradeoff_all_phases.png"
    fig.savefig(overview)
    plt.close(fig)
    paths.append(overview)
    tell(len(paths))
    paths.append(plot_damping(craft, result, out_dir / "damping.png"))
    tell(len(paths))
    return paths
