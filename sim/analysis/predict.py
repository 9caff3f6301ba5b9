"""Predictions for one operating point: every closed form of the paper beside the exact linear analysis.

`predict(mp, K, b, Omega, ...)` evaluates the paper (Eqs. 6-48) and the eigen-analysis of Eqs. 7-9 at
one point and returns a `Prediction` of plain floats (SI). `predict_phase` does it for a phase of a
`Spacecraft`, and `requirement_checks` judges it against the phase's requirements. The monitor
service uses the same function for its predicted tau and margin.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from nutmon.sim.analysis import theory
from nutmon.sim.analysis.exact import REGIME_TEXT, Regime, exact_modes, exact_optimal_damping
from nutmon.sim.model.spacecraft import MassProperties, Phase, Spacecraft

__all__ = [
    "PAST_BOUNDARY",
    "VALIDITY_LIMIT",
    "Prediction",
    "RequirementCheck",
    "predict",
    "predict_phase",
    "requirement_checks",
]

VALIDITY_LIMIT = 0.1  # the paper's check 1 - exp(-2 pi/(lambda tau)) "<< 1": flagged above this
PAST_BOUNDARY = "past the stability boundary (zeta >= 1, Eq. 40) the spacecraft diverges at every b"
_UNDEFINED = {  # why a quantity has no value when `predict` gives no specific reason
    "b0": "Eq. 32 needs u > 0",
    "tau0": "Eq. 34 needs b0",
    "tau_governing_at_b0": "Eq. 32 gives no b0",
    "tau_nutation_at_b0": "Eq. 32 gives no b0",
    "slow_real_tau": "no decaying non-oscillating mode",
    "divergence_time": "no diverging mode",
    "growth_time": "the nutation does not grow",
    "tau_governing": "a mode grows: nothing settles",
    "lambda_improved": "the improved lambda (after Eq. 14) has no real value (lambda^2 < 0)",
    "lambda_converged": "the iterated lambda (after Eq. 14) has no real value (lambda^2 < 0)",
    "u_improved": "needs the improved lambda",
    "v_improved": "needs the improved lambda",
    "gamma_improved": "needs the improved lambda",
    "validity_check": "needs the Eq. 30 tau",
    "tau_ratio_eq35": "needs b0",
    "tau_eq30_at_b_opt": "needs the Eq. 31 optimum",
    "tau_eq30_lambda0": "Gamma <= 0 (Eq. 26): the energy-sink argument of Eq. 30 has no meaning here",
    "tau_eq30_improved": "Gamma <= 0 (Eq. 26): the energy-sink argument of Eq. 30 has no meaning here",
    "wobble_amplification_eq37": "past the stability boundary (Eq. 37's denominator <= 0)",
    "wobble_amplification_eq38": "past the stability boundary (Eq. 38's denominator <= 0)",
}


@dataclass(frozen=True)
class Prediction:
    """Everything predicted for one operating point. SI units: rad/s, s, N m/rad, N m s/rad, rad, N m."""

    Omega: float
    K: float
    b: float
    j0: float
    # Sec. II.B
    g: float
    lambda0: float
    lambda_improved: float
    lambda_converged: float
    u_lambda0: float
    u_improved: float
    v_improved: float
    gamma_improved: float
    # Eq. 30
    tau_eq30_lambda0: float
    tau_eq30_improved: float
    validity_check: float
    # Sec. III
    b0: float
    tau0: float
    tau_ratio_eq35: float
    b_opt_eq30: float
    tau_eq30_at_b_opt: float
    # Exact (Eqs. 7-9 eigenvalues)
    tau_exact: float
    lambda_exact: float
    lambda_exact_undamped: float
    b_opt_exact: float
    tau_governing_at_b_opt: (
        float  # the governing mode's tau (the slowest moving the spin axis) at b_opt_exact
    )
    tau_governing_at_b0: float  # the governing mode's tau at b0
    tau_nutation_at_b0: float  # the nutation root's own tau at b0: Eq. 34's tau0 exactly
    slow_real_tau: float
    divergence_time: float
    tau_governing: float  # s: the slowest mode that moves the spin axis (exact.ExactModes.governing_tau)
    growth_time: float  # s: e-folding time of the nutation root when it grows (past the boundary: real)
    nutation_share: float  # the nutation root's share of rigid-body energy
    regime: int
    regime_text: str
    eigenvalues: tuple[complex, ...]
    # Sec. IV
    zeta: float
    stability_margin: float
    stable_eq39: bool
    stable_exact: bool
    wobble_amplification_eq37: float
    wobble_amplification_eq38: float
    # Sec. V
    # the nutation cone's half-angle left by stiction (Eq. 44's axis times the cone's axis ratio): what
    # the residual-nutation requirement is judged on, here, in the monitor and in the report
    residual_nutation: float
    residual_nutation_eq44: float  # Eq. 44's theta_xnR, one axis of that cone (the paper's number)
    stiction_spec: float | None  # the largest stiction torque meeting the requirement on the cone
    trap_dIyz_per_rad: float
    bft_w_xw: float
    bft_w_yw: float
    bft_beta_w: float
    bft_wobble_angle: float
    bft_dIyz: float
    tal_torque: float
    tal_w_yw: float
    tal_beta_w: float
    tal_wobble_angle: float
    tal_dIyz: float
    # why a quantity has no value (keyed by field name): "does not exist" is not "infinite"
    reasons: tuple[tuple[str, str], ...] = ()

    @property
    def tau_eq30_error_lambda0(self) -> float:
        """Relative error of Eq. 30 (lambda0) against the exact tau."""
        return _rel(self.tau_eq30_lambda0, self.tau_exact)

    @property
    def tau_eq30_error_improved(self) -> float:
        return _rel(self.tau_eq30_improved, self.tau_exact)

    def as_dict(self) -> dict[str, object]:
        """The prediction as JSON types. A quantity without a finite value is null and has an entry in
        `status`: "+infinite" / "-infinite" (e.g. the tau of an undamped system), or "not defined: <why>"
        (e.g. an optimum past the stability boundary)."""
        d = asdict(self)
        d["eigenvalues"] = [[z.real, z.imag] for z in self.eigenvalues]
        d["regime"] = Regime(self.regime).name
        reasons = dict(self.reasons)
        del d["reasons"]
        status = {}
        for key, value in d.items():
            if isinstance(value, float) and not math.isfinite(value):
                if key in reasons:
                    d[key] = None
                    status[key] = f"not defined: {reasons[key]}"
                elif math.isinf(value):
                    status[key] = "+infinite" if value > 0 else "-infinite"
                else:
                    status[key] = f"not defined: {reasons.get(key, _UNDEFINED.get(key, 'no value here'))}"
        d["status"] = status
        return d


def _rel(value: float, truth: float) -> float:
    if not (math.isfinite(value) and math.isfinite(truth)) or truth == 0:
        return math.nan
    return value / truth - 1.0


def _x(a: np.ndarray | float) -> float:
    return float(np.asarray(a))


def _exact_taus_or_nan(mp: MassProperties, K: float, b: float, Omega: float) -> tuple[float, float]:
    """Exact tau of the governing mode and of the nutation root (s) at a dashpot that may not exist (b0
    needs u > 0): nan then."""
    if not math.isfinite(b):
        return math.nan, math.nan
    modes = exact_modes(mp, K, b, Omega)
    return _x(modes.governing_tau), _x(modes.tau)


def predict(
    mp: MassProperties,
    K: float,
    b: float,
    Omega: float,
    j0: float = 0.0,
    stiction_torque: float = 0.0,
    transverse_torque: tuple[float, float] = (0.0, 0.0),
    axial_acceleration: float = 0.0,
    max_residual_nutation: float | None = None,
    optima: bool = True,
) -> Prediction:
    """All predictions at spring K (N m/rad), dashpot b (N m s/rad), spin Omega (rad/s). optima=False
    skips the searches for the optimal damping (exact and Eq. 31's) and tau at b0 (the monitor needs
    none of them): nan then."""
    lam0 = theory.lambda_rigid(mp, Omega)
    lam1 = theory.lambda_improved(mp, K, Omega)
    lamc = theory.lambda_converged(mp, K, Omega)
    tau_l0 = theory.tau_closed_form(mp, K, b, Omega, lam0)
    tau_l1 = theory.tau_closed_form(mp, K, b, Omega, lam1)
    b0 = theory.damping_b0(mp, K, Omega, lam1)
    zeta = theory.stability_zeta(mp, K, Omega)
    past_boundary = bool(zeta >= 1.0)  # Eq. 40: a static divergence that no dashpot removes
    b_opt, b_opt_exact, reasons = _optimal_damping(mp, K, Omega, lam1, past_boundary, optima)
    modes = exact_modes(mp, K, b, Omega)
    undamped = exact_modes(mp, K, 0.0, Omega)
    tau_nut = _x(modes.tau)
    at_b0 = _exact_taus_or_nan(mp, K, _x(b0) if optima else math.nan, Omega)
    if not optima:
        reasons += [(k, "not computed (optima=False)") for k in ("tau_governing_at_b0", "tau_nutation_at_b0")]
    split = "the nutation pair has split in two real roots: it does not oscillate"
    lambda_exact, lambda_undamped = _x(modes.frequency), _x(undamped.frequency)
    if lambda_exact == 0.0:
        lambda_exact = math.nan
        reasons.append(("lambda_exact", split))
    if lambda_undamped == 0.0:
        lambda_undamped = math.nan
        reasons.append(("lambda_exact_undamped", split + " at b = 0"))
    return Prediction(
        Omega=float(Omega),
        K=float(K),
        b=float(b),
        j0=float(j0),
        g=_x(theory.coupling_g(mp, Omega)),
        lambda0=_x(lam0),
        lambda_improved=_x(lam1),
        lambda_converged=_x(lamc),
        u_lambda0=_x(theory.stiffness_u(mp, K, Omega, lam0)),
        u_improved=_x(theory.stiffness_u(mp, K, Omega, lam1)),
        v_improved=_x(theory.damping_v(b, lam1)),
        gamma_improved=_x(theory.gamma(mp, K, b, Omega, lam1)),
        tau_eq30_lambda0=_x(tau_l0),
        tau_eq30_improved=_x(tau_l1),
        validity_check=_x(theory.closed_form_validity(lam1, tau_l1)),
        b0=_x(b0),
        tau0=_x(theory.tau0(mp, K, Omega, lam1)),
        tau_ratio_eq35=_x(theory.tau_ratio(b, b0)),
        b_opt_eq30=_x(b_opt),
        tau_eq30_at_b_opt=_x(theory.tau_closed_form(mp, K, b_opt, Omega, lam1)),
        tau_exact=_x(modes.tau),
        lambda_exact=lambda_exact,
        lambda_exact_undamped=lambda_undamped,
        b_opt_exact=_x(b_opt_exact),
        tau_governing_at_b_opt=_exact_taus_or_nan(mp, K, _x(b_opt_exact), Omega)[0],
        tau_governing_at_b0=at_b0[0],
        tau_nutation_at_b0=at_b0[1],
        slow_real_tau=_x(modes.slow_real_tau),
        divergence_time=_x(modes.divergence_time),
        tau_governing=_x(modes.governing_tau),
        growth_time=-tau_nut if tau_nut < 0 else math.nan,
        nutation_share=_x(modes.nutation_share),
        regime=int(modes.regime),
        regime_text=REGIME_TEXT[Regime(int(modes.regime))],
        eigenvalues=tuple(complex(z) for z in np.sort_complex(modes.eigenvalues)),
        zeta=_x(zeta),
        stability_margin=_x(theory.stability_margin(mp, K, Omega, j0)),
        stable_eq39=bool(theory.stability_margin(mp, K, Omega, j0) > 0),
        stable_exact=bool(modes.stable),
        wobble_amplification_eq37=_x(theory.wobble_amplification(mp, K, Omega, 0.0)),
        wobble_amplification_eq38=_x(theory.wobble_amplification(mp, K, Omega, j0)),
        residual_nutation=_x(theory.residual_nutation_cone(mp, Omega, stiction_torque)),
        residual_nutation_eq44=_x(theory.residual_nutation_stiction(mp, Omega, stiction_torque)),
        stiction_spec=None
        if max_residual_nutation is None
        else _x(theory.stiction_torque_spec_cone(mp, Omega, max_residual_nutation)),
        trap_dIyz_per_rad=_x(theory.trap_state_product_of_inertia(mp, 1.0)),
        **_load_responses(mp, K, Omega, transverse_torque, axial_acceleration),
        reasons=tuple(reasons),
    )


def _optimal_damping(
    mp: MassProperties, K: float, Omega: float, lam1: np.ndarray, past_boundary: bool, optima: bool
) -> tuple[np.ndarray | float, float, list[tuple[str, str]]]:
    """(Eq. 31's optimum b, the exact optimum b, the reasons for those that have no value), N m s/rad:
    none past the boundary (no b makes the spacecraft settle); not searched when `optima` is False."""
    reasons: list[tuple[str, str]] = []
    if past_boundary:
        # Eq. 31's "optimum" there is only where Gamma crosses zero; no b makes the spacecraft settle
        b_opt: np.ndarray | float = math.nan
        reasons += [
            (k, PAST_BOUNDARY)
            for k in ("b_opt_eq30", "tau_eq30_at_b_opt", "b_opt_exact", "tau_governing_at_b_opt")
        ]
    elif not optima:  # Eq. 31's search too: the monitor makes a prediction per spacecraft it meets
        b_opt = math.nan
        reasons += [("b_opt_eq30", "not searched (optima=False)"), ("tau_eq30_at_b_opt", "not searched")]
    else:
        b_opt = theory.damping_optimal_closed_form(mp, K, Omega, lam1)
    if optima:
        b_opt_exact = exact_optimal_damping(mp, K, Omega)
    else:
        b_opt_exact = math.nan
        reasons += [
            ("b_opt_exact", "not searched (optima=False)"),
            ("tau_governing_at_b_opt", "not searched"),
        ]
    return b_opt, b_opt_exact, reasons


def _load_responses(
    mp: MassProperties,
    K: float,
    Omega: float,
    transverse_torque: tuple[float, float],
    axial_acceleration: float,
) -> dict[str, float]:
    """The BFT wobble (Eq. 46) of the body-fixed torque and the TAL wobble (Eqs. 47-48) of the axial
    acceleration, with their wobble angles and trap-state products of inertia (Eq. 45)."""
    Tx, Ty = transverse_torque
    bft = theory.bft_wobble(mp, K, Omega, Tx, Ty)
    tal = theory.tal_wobble(mp, K, Omega, axial_acceleration)
    return {
        "bft_w_xw": _x(bft[0]),
        "bft_w_yw": _x(bft[1]),
        "bft_beta_w": _x(bft[2]),
        "bft_wobble_angle": _x(theory.wobble_angle(mp, Omega, *bft)),
        "bft_dIyz": _x(theory.trap_state_product_of_inertia(mp, bft[2])),
        "tal_torque": _x(theory.tal_torque(mp, axial_acceleration)),
        "tal_w_yw": _x(tal[1]),
        "tal_beta_w": _x(tal[2]),
        "tal_wobble_angle": _x(theory.wobble_angle(mp, Omega, *tal)),
        "tal_dIyz": _x(theory.trap_state_product_of_inertia(mp, tal[2])),
    }


def predict_phase(
    craft: Spacecraft, phase: Phase, K: float | None = None, b: float | None = None
) -> Prediction:
    """Predictions for a phase with its selected spring and the hinge's dashpot (or given K, b)."""
    return predict(
        craft.mass_properties,
        craft.hinge.spring(phase.spring) if K is None else K,
        craft.hinge.damping if b is None else b,
        phase.spin_rate,
        craft.j0,
        craft.hinge.stiction_torque,
        phase.loads.transverse_torque,
        phase.loads.axial_acceleration,
        phase.requirements.max_residual_nutation,
    )


@dataclass(frozen=True)
class RequirementCheck:
    """One requirement judged: name, limit and value (SI), and whether it is met."""

    name: str
    limit: float
    value: float
    unit: str
    passed: bool
    basis: str


def requirement_checks(pred: Prediction, phase: Phase) -> list[RequirementCheck]:
    """Judge a prediction against the phase's requirements, on the exact linear analysis where it exists.

    The time constant counts as failed if the system is unstable or undamped; the residual nutation
    is Eq. 44's as the cone's half-angle (the nutation angle the monitor measures and alarms on)."""
    req = phase.requirements
    decays = pred.stable_exact and math.isfinite(pred.tau_exact) and pred.tau_exact > 0
    governing = pred.tau_governing
    return [
        RequirementCheck(
            "wobble amplification A_w11",
            req.max_wobble_amplification,
            pred.wobble_amplification_eq38,
            "-",
            pred.stable_eq39 and pred.wobble_amplification_eq38 <= req.max_wobble_amplification,
            "Eq. 38 (with J0)",
        ),
        RequirementCheck(
            "nutation time constant",
            req.max_time_constant,
            pred.tau_exact if decays else math.inf,
            "s",
            decays and pred.tau_exact <= req.max_time_constant,
            "exact eigenvalues of Eqs. 7-9",
        ),
        RequirementCheck(
            "governing mode time constant",
            req.max_time_constant,
            governing if decays and math.isfinite(governing) else math.inf,
            "s",
            decays and governing <= req.max_time_constant,
            "exact: the slowest mode moving the spin axis",
        ),
        RequirementCheck(
            "residual nutation (stiction)",
            req.max_residual_nutation,
            pred.residual_nutation,
            "rad",
            pred.residual_nutation <= req.max_residual_nutation,
            "Eq. 44 as the cone's half-angle",
        ),
    ]
