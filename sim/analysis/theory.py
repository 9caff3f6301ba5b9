"""The paper's closed-form analysis, equation by equation (verified forms: sim/PAPER_NOTES.md).

Every function is pure and vectorised: K (N m/rad), b (N m s/rad), Omega (rad/s), lam (rad/s) and
the loads may be numpy arrays of any broadcastable shape; the mass properties are scalars. SI units.
Values that do not exist (a time constant with zero damping, a wobble amplification past the
stability boundary) come back as inf or nan, never as an exception.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from nutmon.sim.analysis.numerics import golden_minimize_log
from nutmon.sim.model.spacecraft import MassProperties

Array = np.ndarray

__all__ = [
    "bft_wobble",
    "closed_form_validity",
    "coupling_g",
    "damping_b0",
    "damping_optimal_closed_form",
    "damping_v",
    "forced_hinge_response",
    "gamma",
    "lambda_converged",
    "lambda_improved",
    "lambda_rigid",
    "nutation_axis_ratio",
    "nutation_cone_angle",
    "residual_nutation_cone",
    "residual_nutation_stiction",
    "stability_margin",
    "stability_zeta",
    "stiction_torque_spec",
    "stiction_torque_spec_cone",
    "stiffness_u",
    "tal_torque",
    "tal_wobble",
    "tau0",
    "tau_closed_form",
    "tau_ratio",
    "trap_state_product_of_inertia",
    "wobble_amplification",
    "wobble_angle",
    "wobble_dc",
    "wobble_hinge_angle",
    "zeta_from_wobble",
]


def _f(x: ArrayLike) -> Array:
    return np.asarray(x, dtype=float)


# --- Sec. II.B: forced solution, coupling and stiffness terms -------------------------------------


def coupling_g(mp: MassProperties, Omega: ArrayLike) -> Array:
    """g = -(1/A) [J A + J' (B - C)] Omega, kg m^2/s (Eq. 12): hinge torque per unit w_yn."""
    return -(mp.J * mp.A + mp.Jp * (mp.B - mp.C)) * _f(Omega) / mp.A


def stiffness_u(mp: MassProperties, K: ArrayLike, Omega: ArrayLike, lam: ArrayLike) -> Array:
    """u = K + J Omega^2 - J J' Omega^2/A - (lam^2/A)(J* A - J'^2), N m/rad (Eq. 13)."""
    Om2 = _f(Omega) ** 2
    return _f(K) + mp.J * Om2 - mp.J * mp.Jp * Om2 / mp.A - _f(lam) ** 2 * (mp.Js * mp.A - mp.Jp**2) / mp.A


def damping_v(b: ArrayLike, lam: ArrayLike) -> Array:
    """v = b lambda, N m/rad (Eq. 14)."""
    return _f(b) * _f(lam)


def lambda_rigid(mp: MassProperties, Omega: ArrayLike) -> Array:
    """Rigid-body nutation frequency seen in the body, lambda0 = sqrt((C-A)(C-B)/(A B)) Omega, rad/s."""
    return np.sqrt((mp.C - mp.A) * (mp.C - mp.B) / (mp.A * mp.B)) * _f(Omega)


def _lambda_update(mp: MassProperties, K: Array, Omega: Array, lam: Array) -> Array:
    """One evaluation of the improved-frequency equation (after Eq. 14), rad/s:
    lam^2 = lam0^2 [1 + g (J Om^2 - J' lam^2)/(u (C-B) Om)] / [1 + (J' - J) g Om/(u B)], u = u(lam)."""
    g = coupling_g(mp, Omega)
    u = stiffness_u(mp, K, Omega, lam)
    lam0 = lambda_rigid(mp, Omega)
    with np.errstate(divide="ignore", invalid="ignore"):
        num = 1.0 + g * (mp.J * Omega**2 - mp.Jp * lam**2) / (u * (mp.C - mp.B) * Omega)
        den = 1.0 + (mp.Jp - mp.J) * g * Omega / (u * mp.B)
        return np.sqrt(lam0**2 * num / den)


def lambda_improved(mp: MassProperties, K: ArrayLike, Omega: ArrayLike) -> Array:
    """Improved nutation frequency, one step from lambda0 with u0 = u(lambda0), as the paper does, rad/s."""
    K, Omega = np.broadcast_arrays(_f(K), _f(Omega))
    return _lambda_update(mp, K, Omega, lambda_rigid(mp, Omega))


def lambda_converged(
    mp: MassProperties, K: ArrayLike, Omega: ArrayLike, rtol: float = 1e-13, max_iter: int = 200
) -> Array:
    """The improved-frequency equation iterated from lambda0 to its fixed point, rad/s.

    Converged, it equals the undamped (b = 0) nutation frequency of Eqs. 7-9. Where plain
    iteration does not settle (close to the stability boundary) the value is nan.
    """
    K, Omega = np.broadcast_arrays(_f(K), _f(Omega))
    lam = lambda_rigid(mp, Omega)
    converged = np.zeros(lam.shape, dtype=bool)
    for _ in range(max_iter):
        new = _lambda_update(mp, K, Omega, lam)
        with np.errstate(invalid="ignore"):
            converged = np.abs(new - lam) <= rtol * np.abs(new)
        lam = new
        if np.all(converged | ~np.isfinite(lam)):
            break
    return np.where(converged, lam, np.nan)


# --- Sec. II.C-E: energy and time constant --------------------------------------------------------


def gamma(
    mp: MassProperties,
    K: ArrayLike,
    b: ArrayLike,
    Omega: ArrayLike,
    lam: ArrayLike,
    eq26_as_printed: bool = False,
) -> Array:
    """Gamma, kg m^2: available energy E_a = Gamma w_T^2 / 2 (Eq. 25), from Eq. 26.

    The last term of Eq. 26 is divided by C (sim/PAPER_NOTES.md, corrections: without it the term has units of
    inertia squared; it vanishes for J' = J). eq26_as_printed=True leaves the 1/C out, as the OCR'd
    paper prints it; the `paper` values of the Basilisk reference file were computed that way.
    """
    K, b, Omega, lam = _f(K), _f(b), _f(Omega), _f(lam)
    A, B, C, J, Jp, Js = mp.A, mp.B, mp.C, mp.J, mp.Jp, mp.Js
    g = coupling_g(mp, Omega)
    u = stiffness_u(mp, K, Omega, lam)
    v = damping_v(b, lam)
    s = u**2 + v**2
    return (
        (B / C) * (C - B)
        + (K + J * Omega**2 - (J**2 / C) * Omega**2) * u**2 * g**2 / s**2
        + (Js * C - Jp**2) * v**2 * lam**2 * g**2 / (C * s**2)
        + 2.0 * J * Omega * (B / C) * u * g / s
        + ((Jp - J) ** 2 * A / (C - A) + 2.0 * Jp * (Jp - J))
        * v**2
        * lam**2
        * g**2
        / ((1.0 if eq26_as_printed else C) * s**2)
    )


def tau_closed_form(
    mp: MassProperties,
    K: ArrayLike,
    b: ArrayLike,
    Omega: ArrayLike,
    lam: ArrayLike,
    eq26_as_printed: bool = False,
) -> Array:
    """Nutation decay time constant tau = (2 b Gamma/g^2) [(u/v)^2 + 1], s (Eq. 30).

    lam is the nutation frequency the terms are evaluated at (lambda0 or an improved lambda);
    inf for b = 0 (no dissipation); nan where Gamma <= 0 (past the stability boundary, where the
    energy-sink argument has no meaning). eq26_as_printed: see `gamma`.
    """
    b = _f(b)
    g = coupling_g(mp, Omega)
    u = stiffness_u(mp, K, Omega, lam)
    v = damping_v(b, lam)
    with np.errstate(divide="ignore", invalid="ignore"):
        gam = gamma(mp, K, b, Omega, lam, eq26_as_printed)
        tau = 2.0 * b * gam / g**2 * ((u / v) ** 2 + 1.0)
    # Gamma <= 0 (no energy available to dissipate: past the stability boundary) makes Eq. 30 meaningless
    return np.where(b > 0, np.where(gam > 0, tau, np.nan), np.inf)


def damping_b0(mp: MassProperties, K: ArrayLike, Omega: ArrayLike, lam: ArrayLike) -> Array:
    """First approximation of the optimal dashpot, b0 = u/lambda, N m s/rad (Eq. 32; v0 = u, Eq. 33).

    Valid for u > 0; nan otherwise."""
    u = stiffness_u(mp, K, Omega, lam)
    return np.where(u > 0, u / _f(lam), np.nan)


def tau0(mp: MassProperties, K: ArrayLike, Omega: ArrayLike, lam: ArrayLike) -> Array:
    """Time constant at b = b0 with Gamma held at its b = b0 value, tau0 = 4 Gamma b0/g^2, s (Eq. 34)."""
    b0 = damping_b0(mp, K, Omega, lam)
    return 4.0 * gamma(mp, K, b0, Omega, lam) * b0 / coupling_g(mp, Omega) ** 2


def tau_ratio(b: ArrayLike, b0: ArrayLike) -> Array:
    """tau/tau0 = (b0/b + b/b0)/2 (Eq. 35), valid when Gamma is a weak function of b."""
    b, b0 = _f(b), _f(b0)
    with np.errstate(divide="ignore"):  # b = 0: inf, no dissipation
        return 0.5 * (b0 / b + b / b0)


def damping_optimal_closed_form(
    mp: MassProperties, K: ArrayLike, Omega: ArrayLike, lam: ArrayLike, span: float = 30.0
) -> Array:
    """The true minimiser of Eq. 30 over b (d tau/d b = 0, Eq. 31), by iteration, N m s/rad.

    Gamma is kept a function of b (the paper's b0 assumes it is not); searched in [b0/span, b0*span].
    """
    K, Omega, lam = np.broadcast_arrays(_f(K), _f(Omega), _f(lam))
    b0 = damping_b0(mp, K, Omega, lam)
    return golden_minimize_log(lambda b: tau_closed_form(mp, K, b, Omega, lam), b0 / span, b0 * span)


def closed_form_validity(lam: ArrayLike, tau: ArrayLike) -> Array:
    """The paper's check of the slow-decay assumption, 1 - exp(-2 pi/(lambda tau)); must be << 1."""
    return 1.0 - np.exp(-2.0 * np.pi / (_f(lam) * _f(tau)))


# --- Sec. IV: stability and wobble amplification ----------------------------------------------------


def stability_zeta(mp: MassProperties, K: ArrayLike, Omega: ArrayLike) -> Array:
    """Stability parameter zeta = J^2 Omega^2 / ((K + J Omega^2)(C - B)) (Eq. 40)."""
    Om2 = _f(Omega) ** 2
    return mp.J**2 * Om2 / ((_f(K) + mp.J * Om2) * (mp.C - mp.B))


def stability_margin(mp: MassProperties, K: ArrayLike, Omega: ArrayLike, J0: float = 0.0) -> Array:
    """Margin of the stability criterion zeta + J0/(C - B) < 1 (Eq. 39): 1 - zeta - J0/(C - B).

    Positive when stable."""
    return 1.0 - stability_zeta(mp, K, Omega) - J0 / (mp.C - mp.B)


def wobble_amplification(mp: MassProperties, K: ArrayLike, Omega: ArrayLike, J0: float = 0.0) -> Array:
    """A_w11 = (C - B)/(C - B - J^2 Omega^2/(K + J Omega^2) - J0) (Eq. 38; Eq. 37 when J0 = 0).

    Equals 1/margin; inf on and past the stability boundary (the formula's negative values there
    have no meaning as an amplification)."""
    margin = stability_margin(mp, K, Omega, J0)
    with np.errstate(divide="ignore"):
        return np.where(margin > 0, 1.0 / np.where(margin > 0, margin, 1.0), np.inf)


# --- Eq. 6, Sec. V.C-D: wobble (the DC response to constant torques) ---------------------------------


def _wobble_denominator(mp: MassProperties, K: Array, Omega: Array) -> Array:
    """(K + J Omega^2)(C - B) - J^2 Omega^2, N m kg m^2 (common to Eqs. 6, 37, 46, 48)."""
    return (K + mp.J * Omega**2) * (mp.C - mp.B) - mp.J**2 * Omega**2


def wobble_dc(
    mp: MassProperties,
    K: ArrayLike,
    Omega: ArrayLike,
    Tx: ArrayLike = 0.0,
    Ty: ArrayLike = 0.0,
    Tbeta: ArrayLike = 0.0,
) -> tuple[Array, Array, Array]:
    """Wobble (DC) parts (w_xw rad/s, w_yw rad/s, beta_w rad) for constant torques T_x, T_y (N m,
    body-fixed) and T_beta (N m, about the hinge) (Eq. 6)."""
    K, Omega, Tx, Ty, Tb = (_f(x) for x in (K, Omega, Tx, Ty, Tbeta))
    D = _wobble_denominator(mp, K, Omega)
    w_xw = -Ty / ((mp.C - mp.A) * Omega)
    w_yw = (Tx * (K + mp.J * Omega**2) / Omega - Tb * mp.J * Omega) / D
    beta_w = (-Tx * mp.J + Tb * (mp.C - mp.B)) / D
    return w_xw, w_yw, beta_w


def bft_wobble(
    mp: MassProperties, K: ArrayLike, Omega: ArrayLike, Tx: ArrayLike, Ty: ArrayLike
) -> tuple[Array, Array, Array]:
    """Body-fixed-torque wobble (w_xw, w_yw, beta_w) (Eq. 46: Eq. 6 with T_beta = 0).

    w_yw = T_x A_w11/(Omega (C - B)) and w_xw = -T_y A_w22/((C - A) Omega), A_w22 = 1."""
    return wobble_dc(mp, K, Omega, Tx, Ty, 0.0)


def tal_torque(mp: MassProperties, axial_acceleration: ArrayLike) -> Array:
    """Hinge torque from an axial acceleration, T_beta = -m2 R2y Vdot_z, N m (Eq. 47)."""
    return -mp.m2 * mp.R2y * _f(axial_acceleration)


def tal_wobble(
    mp: MassProperties, K: ArrayLike, Omega: ArrayLike, axial_acceleration: ArrayLike
) -> tuple[Array, Array, Array]:
    """Translational-acceleration-loading wobble (w_xw = 0, w_yw, beta_w) (Eq. 48)."""
    return wobble_dc(mp, K, Omega, 0.0, 0.0, tal_torque(mp, axial_acceleration))


def wobble_angle(
    mp: MassProperties, Omega: ArrayLike, w_xw: ArrayLike, w_yw: ArrayLike, beta_w: ArrayLike
) -> Array:
    """Angle between body 1's Z axis and the angular momentum for a wobble state, rad.

    From H of Eq. 19 to first order: tan = |(A w_x, B w_y - J beta Omega)| / (C Omega). Python floats
    in, a Python float out (the monitor's case, once per estimate: numpy's per-call cost is most of it)."""
    atan2, hypot = math.atan2, math.hypot
    if not (type(Omega) is float and type(w_xw) is float and type(w_yw) is float and type(beta_w) is float):
        atan2, hypot = np.arctan2, np.hypot
        Omega, w_xw, w_yw, beta_w = _f(Omega), _f(w_xw), _f(w_yw), _f(beta_w)
    hx = mp.A * w_xw
    hy = mp.B * w_yw - mp.J * beta_w * Omega
    return atan2(hypot(hx, hy), mp.C * Omega)


def wobble_hinge_angle(mp: MassProperties, Omega: float, w_yw: float, K: float) -> float:
    """The hinge angle of a body-fixed torque's wobble, rad, from its w_yw (rad/s) and the spring K
    (N m/rad) at spin rate Omega (rad/s): beta_w = -J Omega w_yw / (K + J Omega^2) (Eq. 46)."""
    return -mp.J * Omega * w_yw / (K + mp.J * Omega**2)


def zeta_from_wobble(mp: MassProperties, Omega: float, beta_w: float, w_yw: float) -> float:
    """The stability parameter zeta (Eq. 40) measured from a body-fixed torque's wobble, without knowing
    the torque: Eq. 46 gives beta_w / w_yw = -J Omega / (K + J Omega^2), so
    zeta = J^2 Omega^2 / ((K + J Omega^2)(C - B)) = -J Omega (beta_w / w_yw) / (C - B).
    Omega rad/s, beta_w rad, w_yw rad/s (Python floats: the monitor's per-estimate case)."""
    return -mp.J * Omega * (beta_w / w_yw) / (mp.C - mp.B)


def nutation_cone_angle(
    mp: MassProperties, Omega: float, lam: float, a_x: complex, a_y: complex, a_beta: complex
) -> float:
    """The nutation's half-cone angle of body 1's Z axis about H, rad, from the complex amplitudes of the
    nutation mode at frequency lam (rad/s): w_xn, w_yn (rad/s) and beta_n (rad).

    H's transverse part due to the nutation (Eq. 19, first order): H_t,n = (A w_xn + J' beta_dot_n,
    B w_yn - J beta_n Omega), beta_dot_n = i lam beta_n; it traces an ellipse, whose semi-major axis is
    the largest angle between Z and H: theta = atan(|H_t,n|_max / (C Omega))."""
    hx = mp.A * a_x + mp.Jp * 1j * lam * a_beta
    hy = mp.B * a_y - mp.J * a_beta * Omega
    semi_major = math.sqrt(max((abs(hx) ** 2 + abs(hy) ** 2 + abs(hx * hx + hy * hy)) / 2.0, 0.0))
    return math.atan2(semi_major, mp.C * Omega)


def forced_hinge_response(g: float, u: float, v: float) -> float:
    """The hinge's forced response to the nutation per unit w_yn, |beta_n| / |w_yn| = |g| / |u + i v|,
    rad per rad/s (Eq. 11, with g, u, v of Eqs. 12-14)."""
    return abs(g) / math.hypot(u, v)


# --- Sec. V.A-B: stiction and trap states -------------------------------------------------------------


def residual_nutation_stiction(mp: MassProperties, Omega: ArrayLike, stiction_torque: ArrayLike) -> Array:
    """Residual nutation angle left by stiction, theta_xnR = (B/(C Omega)) (T_ST/|g|), rad (Eq. 44)."""
    Omega = _f(Omega)
    return mp.B / (mp.C * Omega) * _f(stiction_torque) / np.abs(coupling_g(mp, Omega))


def nutation_axis_ratio(mp: MassProperties) -> Array:
    """Semi-major over semi-minor axis of the nutation cone of the spacecraft with the hinge stuck,
    theta_yn/theta_xn = A w_xn/(B w_yn) = sqrt(A (C - B)/(B (C - A))) (the rigid-body solution of
    Eqs. 3-4 with beta fixed: A w_x' = (B - C) Omega w_y, B w_y' = (C - A) Omega w_x). Converts Eq. 44's
    theta_xnR (the axis the paper uses) into the cone's half-angle, the nutation angle the monitor
    reports. 1 for an axisymmetric spacecraft; > 1 when A > B."""
    return np.sqrt(mp.A * (mp.C - mp.B) / (mp.B * (mp.C - mp.A)))


def residual_nutation_cone(mp: MassProperties, Omega: ArrayLike, stiction_torque: ArrayLike) -> Array:
    """The stiction residual as a cone half-angle, rad: Eq. 44's theta_xnR (one axis of the cone) times
    the cone's axis ratio (`nutation_axis_ratio`), the nutation angle the monitor measures."""
    return residual_nutation_stiction(mp, Omega, stiction_torque) * nutation_axis_ratio(mp)


def stiction_torque_spec(mp: MassProperties, Omega: ArrayLike, max_residual_nutation: ArrayLike) -> Array:
    """Largest stiction torque meeting a residual-nutation requirement, T_ST < |g| C Omega theta/B, N m
    (Sec. VI.A)."""
    Omega = _f(Omega)
    return np.abs(coupling_g(mp, Omega)) * mp.C * Omega * _f(max_residual_nutation) / mp.B


def stiction_torque_spec_cone(mp: MassProperties, Omega: ArrayLike, max_cone: ArrayLike) -> Array:
    """Largest stiction torque meeting a residual-nutation requirement stated as the nutation cone's
    half-angle (rad; the nutation angle the monitor measures and reports), N m: Sec. VI.A's spec with
    Eq. 44's axis theta_xnR = max_cone / the cone's axis ratio (`nutation_axis_ratio`); the inverse of
    `residual_nutation_cone`."""
    return stiction_torque_spec(mp, Omega, _f(max_cone) / nutation_axis_ratio(mp))


def trap_state_product_of_inertia(mp: MassProperties, beta: ArrayLike) -> Array:
    """Change of the rotor product of inertia with appendage deflection, Delta I_yz = -J beta, kg m^2
    (Eq. 45)."""
    return -mp.J * _f(beta)
