"""The paper's design procedure (Sec. VI): spring range per phase, one spring or two, damping, stiction.

For each phase: the tau vs A_w11 trade-off with K as the parameter (Fig. 2), the K range that meets
the phase's wobble-amplification and time-constant requirements, then whether one K serves every
phase or a two-position spring is needed, the optimal dashpot for the phase the damping is
optimised for (Sec. VI.C), and the stiction specification (Sec. VI.A). Pure: arrays in, frozen
dataclasses out.

The time constant used for the K range is the exact nutation time constant of Eqs. 7-9 at
b = b0(K) (Eq. 32 with the improved lambda), i.e. the best damping the spring allows; the paper's
Eq. 34 tau0 is computed beside it for the plot.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nutmon.sim.analysis import theory
from nutmon.sim.analysis.exact import exact_modes, exact_optimal_damping
from nutmon.sim.analysis.predict import Prediction, predict_phase
from nutmon.sim.model.spacecraft import MassProperties, Phase, Spacecraft

__all__ = [
    "DEFAULT_POINTS",
    "DampingDesign",
    "DesignResult",
    "KInterval",
    "PhaseDesign",
    "StictionDesign",
    "TradeoffCurve",
    "design",
    "k_grid",
    "k_min_for_wobble",
    "tradeoff_curve",
]

DEFAULT_POINTS = 2000
_REFINE_STEPS = 40  # bisection steps on each end of an admissible K interval (2^-40 of a grid cell)


@dataclass(frozen=True)
class TradeoffCurve:
    """Fig. 2 for one phase: arrays over the spring constant K (N m/rad)."""

    K: np.ndarray
    zeta: np.ndarray  # Eq. 40
    margin: np.ndarray  # Eq. 39: 1 - zeta - J0/(C - B)
    wobble_amplification: np.ndarray  # Eq. 38
    b0: np.ndarray  # Eq. 32 (improved lambda), N m s/rad
    tau0_eq34: np.ndarray  # Eq. 34, s
    tau_governing_b0: np.ndarray  # exact tau of the governing mode at b = b0, s
    tau_governing_design_b: np.ndarray  # exact tau of the governing mode at the hinge's configured b, s
    admissible: np.ndarray  # bool: meets both requirements (and stable)


@dataclass(frozen=True)
class KInterval:
    """An interval of admissible K, N m/rad. open_low/open_high: it reaches the edge of the sweep."""

    low: float
    high: float
    open_low: bool
    open_high: bool

    def contains(self, K: float) -> bool:
        return (self.open_low or self.low <= K) and (self.open_high or self.high >= K)


@dataclass(frozen=True)
class PhaseDesign:
    phase: Phase
    K_selected: float
    curve: TradeoffCurve
    k_min_wobble: float  # closed-form lower bound from A_w11 <= max (Eq. 38); inf if none exists
    intervals: tuple[KInterval, ...]
    prediction: Prediction  # at the configured spring and dashpot

    @property
    def selected_ok(self) -> bool:
        return any(iv.contains(self.K_selected) for iv in self.intervals)


@dataclass(frozen=True)
class DampingDesign:
    """Sec. VI.C: the dashpot for the phase the time constant is optimised for."""

    phase: str
    K: float
    b_configured: float
    b0: float  # Eq. 32
    b_opt_eq30: float  # Eq. 31 by iteration
    b_opt_exact: float  # minimiser of the exact tau
    tau_governing_configured: float
    tau_governing_b0: float
    tau_governing_opt: float


@dataclass(frozen=True)
class StictionDesign:
    """Sec. VI.A: the largest stiction torque meeting every phase's residual-nutation requirement (the
    nutation cone's half-angle: Eq. 44's axis times the cone's axis ratio)."""

    per_phase: tuple[tuple[str, float], ...]  # (phase, max T_ST in N m)
    spec: float  # N m, the minimum over phases
    configured: float

    @property
    def configured_ok(self) -> bool:
        return self.configured < self.spec


@dataclass(frozen=True)
class DesignResult:
    phases: tuple[PhaseDesign, ...]
    K_grid: np.ndarray
    single_k: tuple[KInterval, ...]  # K meeting every phase's requirements
    low_spring: tuple[KInterval, ...]  # K meeting every low-spring phase
    high_spring: tuple[KInterval, ...]  # K meeting every high-spring phase
    k_low: float
    k_high: float
    damping: DampingDesign
    stiction: StictionDesign

    @property
    def single_k_possible(self) -> bool:
        return len(self.single_k) > 0

    @property
    def k_low_ok(self) -> bool:
        return _in(self.low_spring, self.k_low, vacuous=not any(p.phase.spring == "low" for p in self.phases))

    @property
    def k_high_ok(self) -> bool:
        return _in(
            self.high_spring, self.k_high, vacuous=not any(p.phase.spring == "high" for p in self.phases)
        )


def _in(intervals: tuple[KInterval, ...], K: float, vacuous: bool) -> bool:
    return vacuous or any(iv.contains(K) for iv in intervals)


def k_min_for_wobble(mp: MassProperties, Omega: float, max_wobble_amplification: float, j0: float) -> float:
    """Smallest K with A_w11 <= max (Eqs. 38-40 solved for K), N m/rad; 0 if any K will do, inf if none.

    A_w11 = 1/(1 - zeta - J0/(C-B)) <= A_max  <=>  zeta <= zeta_max = 1 - J0/(C-B) - 1/A_max, and
    zeta = J^2 Omega^2/((K + J Omega^2)(C - B)) gives K >= J Omega^2 (J/((C - B) zeta_max) - 1).
    """
    zeta_max = 1.0 - j0 / (mp.C - mp.B) - 1.0 / max_wobble_amplification
    if zeta_max <= 0:
        return float("inf")
    return max(0.0, mp.J * Omega**2 * (mp.J / ((mp.C - mp.B) * zeta_max) - 1.0))


def k_grid(craft: Spacecraft, points: int = DEFAULT_POINTS) -> np.ndarray:
    """Log-spaced K grid spanning 1e-3 J Omega_min^2 to 1e3 J Omega_max^2, N m/rad."""
    mp = craft.mass_properties
    spins = [p.spin_rate for p in craft.phases]
    return np.geomspace(1e-3 * mp.J * min(spins) ** 2, 1e3 * mp.J * max(spins) ** 2, points)


def tradeoff_curve(
    mp: MassProperties, K: np.ndarray, Omega: float, b_design: float, j0: float, phase: Phase
) -> TradeoffCurve:
    """Fig. 2 arrays for one phase over the K grid (vectorised; one batched eigen-solve per b)."""
    lam = theory.lambda_improved(mp, K, Omega)
    b0 = theory.damping_b0(mp, K, Omega, lam)
    tau_b0 = exact_modes(mp, K, np.where(np.isfinite(b0), b0, 0.0), Omega).governing_tau
    tau_b0 = np.where(np.isfinite(b0), tau_b0, np.nan)
    curve = TradeoffCurve(
        K=K,
        zeta=theory.stability_zeta(mp, K, Omega),
        margin=theory.stability_margin(mp, K, Omega, j0),
        wobble_amplification=theory.wobble_amplification(mp, K, Omega, j0),
        b0=b0,
        tau0_eq34=theory.tau0(mp, K, Omega, lam),
        tau_governing_b0=tau_b0,
        tau_governing_design_b=exact_modes(mp, K, b_design, Omega).governing_tau,
        admissible=np.zeros(K.shape, dtype=bool),
    )
    ok = _admissible(mp, K, Omega, j0, phase)
    return TradeoffCurve(**{**curve.__dict__, "admissible": ok})


def _admissible(mp: MassProperties, K: np.ndarray, Omega: float, j0: float, phase: Phase) -> np.ndarray:
    """K meets the phase's A_w11 and time-constant requirements at b = b0(K), and is stable.

    The time constant judged is that of the governing mode of Eqs. 7-9 (the slowest mode that moves the
    spin axis: the nutation unless a slow non-oscillating mode takes over near the stability boundary)."""
    req = phase.requirements
    aw = theory.wobble_amplification(mp, K, Omega, j0)
    lam = theory.lambda_improved(mp, K, Omega)
    b0 = theory.damping_b0(mp, K, Omega, lam)
    good_b0 = np.isfinite(b0) & (b0 > 0)
    modes = exact_modes(mp, K, np.where(good_b0, b0, 0.0), Omega)
    # The slowest mode counts: near the boundary a non-oscillating mode outlasts the nutation.
    with np.errstate(invalid="ignore"):
        tau_ok = good_b0 & modes.stable & (modes.governing_tau <= req.max_time_constant)
        return tau_ok & (aw <= req.max_wobble_amplification)


def _intervals(mask: np.ndarray, K: np.ndarray, predicate) -> tuple[KInterval, ...]:
    """Contiguous runs of an admissibility mask, each end refined by bisection on the predicate."""
    out: list[KInterval] = []
    n = len(K)
    i = 0
    while i < n:
        if not mask[i]:
            i += 1
            continue
        j = i
        while j + 1 < n and mask[j + 1]:
            j += 1
        low = K[i] if i == 0 else _bisect(predicate, K[i - 1], K[i])
        high = K[j] if j == n - 1 else _bisect(predicate, K[j + 1], K[j])
        out.append(KInterval(float(low), float(high), i == 0, j == n - 1))
        i = j + 1
    return tuple(out)


def _bisect(predicate, bad: float, good: float) -> float:
    """The boundary between a K that fails and one that passes (geometric bisection)."""
    for _ in range(_REFINE_STEPS):
        mid = np.sqrt(bad * good)
        if predicate(np.array([mid]))[0]:
            good = mid
        else:
            bad = mid
    return good


def design(craft: Spacecraft, points: int = DEFAULT_POINTS) -> DesignResult:
    """Run the Sec. VI design procedure on a spacecraft description."""
    mp = craft.mass_properties
    K = k_grid(craft, points)
    b_design = craft.hinge.damping
    phase_designs = []
    masks = {}
    predicates = {}
    for phase in craft.phases:
        curve = tradeoff_curve(mp, K, phase.spin_rate, b_design, craft.j0, phase)

        def predicate(k: np.ndarray, phase: Phase = phase) -> np.ndarray:
            return _admissible(mp, k, phase.spin_rate, craft.j0, phase)

        masks[phase.name] = curve.admissible
        predicates[phase.name] = predicate
        phase_designs.append(
            PhaseDesign(
                phase=phase,
                K_selected=craft.hinge.spring(phase.spring),
                curve=curve,
                k_min_wobble=k_min_for_wobble(
                    mp, phase.spin_rate, phase.requirements.max_wobble_amplification, craft.j0
                ),
                intervals=_intervals(curve.admissible, K, predicate),
                prediction=predict_phase(craft, phase),
            )
        )

    def combined(names: list[str]) -> tuple[KInterval, ...]:
        if not names:
            return ()
        mask = np.logical_and.reduce([masks[n] for n in names])

        def pred(k: np.ndarray) -> np.ndarray:
            return np.logical_and.reduce([predicates[n](k) for n in names])

        return _intervals(mask, K, pred)

    all_names = [p.name for p in craft.phases]
    dphase = craft.damping_phase
    K_d = craft.hinge.spring(dphase.spring)
    lam_d = theory.lambda_improved(mp, K_d, dphase.spin_rate)
    b0 = float(theory.damping_b0(mp, K_d, dphase.spin_rate, lam_d))
    b_opt_exact = float(exact_optimal_damping(mp, K_d, dphase.spin_rate))

    def tau_at(b: float) -> float:
        return (
            float(exact_modes(mp, K_d, b, dphase.spin_rate).governing_tau) if np.isfinite(b) else float("nan")
        )

    damping = DampingDesign(
        phase=dphase.name,
        K=K_d,
        b_configured=b_design,
        b0=b0,
        b_opt_eq30=float(theory.damping_optimal_closed_form(mp, K_d, dphase.spin_rate, lam_d)),
        b_opt_exact=b_opt_exact,
        tau_governing_configured=tau_at(b_design),
        tau_governing_b0=tau_at(b0),
        tau_governing_opt=tau_at(b_opt_exact),
    )
    per_phase = tuple(
        (
            p.name,
            float(theory.stiction_torque_spec_cone(mp, p.spin_rate, p.requirements.max_residual_nutation)),
        )
        for p in craft.phases
    )
    stiction = StictionDesign(per_phase, min(v for _, v in per_phase), craft.hinge.stiction_torque)
    return DesignResult(
        phases=tuple(phase_designs),
        K_grid=K,
        single_k=combined(all_names),
        low_spring=combined([p.name for p in craft.phases if p.spring == "low"]),
        high_spring=combined([p.name for p in craft.phases if p.spring == "high"]),
        k_low=craft.hinge.k_low,
        k_high=craft.hinge.k_high,
        damping=damping,
        stiction=stiction,
    )
