"""The damper's health: the hinge's K and b identified from the measured nutation mode, the stiction
torque from a stall, and the stability margin they give, each with its 95 % interval.

The fit measures the nutation's eigenvalue s = -alpha + i lambda (every channel) and its complex
amplitudes in w_x, w_y and beta. Two estimates of the hinge follow (sim/analysis/identify.py): one from
s alone (the characteristic equation of Eqs. 7-9), one from the mode's shape (Eq. 9). Their errors
come from the same measurements, so they are combined as one generalised least squares over the
linearised map from the measurements (alpha, lambda, the amplitudes; their covariance from the fit,
with the model-error parts) to (K, b): the two estimates' joint covariance G Sigma G^T weights them, and
the chi^2 of their difference checks the model: where they disagree the shape's amplitude covariance is
widened until they agree (what moves the hinge besides the nutation shows there first), and a shape
that agrees only at ten times its noise says the geometry or spin is not the spacecraft's. Its
thresholds are `MonitorSettings`' damper-health section.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from nutmon.schemas.messages import Identified, WhatIf
from nutmon.schemas.types import IdentificationState, RegimeName, Spring
from nutmon.service.estimators import Z95, FitResult, fit_damped_mode, with_channel
from nutmon.service.monitor.checks import json_float
from nutmon.service.monitor.settings import MonitorSettings
from nutmon.sim.analysis import theory
from nutmon.sim.analysis.exact import Regime, exact_modes
from nutmon.sim.analysis.identify import hinge_from_impedance, impedance_from_eigenvalue, impedance_from_mode
from nutmon.sim.model.spacecraft import Spacecraft

__all__ = [
    "HingeChange",
    "HingeEstimate",
    "changed_hinge",
    "differs",
    "hinge_moved",
    "identified_message",
    "identify_hinge",
    "not_identified",
    "stiction_from_stall",
]


@dataclass(frozen=True)
class HingeEstimate:
    """K (N m/rad) and b (N m s/rad) with their covariance (2, 2), the consistency chi^2 of the two
    estimates (None with one estimate only), how many were combined, and how far the mode shape's
    covariance had to be widened for them to agree."""

    K: float
    b: float
    cov: np.ndarray
    chi2: float | None  # before any widening; None: the eigenvalue's estimate alone (no hinge angle)
    shape_inflation: float = 1.0  # the factor on the mode shape's amplitude covariance that made them agree
    # N m s/rad: the design stiction's equivalent damping at the hinge's amplitude (describing function
    # 4 T_ST / (pi lam |beta|)), part of b as measured; 0 without stiction or a hinge angle
    friction_b: float = 0.0


def _measurements(fit: FitResult, spin: float, spin_sd: float) -> tuple[np.ndarray, np.ndarray]:
    """The measurement vector [alpha, lam, Omega, Re a_c, Im a_c for each channel] and its covariance:
    the fit's for (alpha, lam) with alpha's model error and lam's linearisation error (eps^2 lam), the
    spin rate's (spin_sd rad/s, and eps^2 Omega), each amplitude's conditional covariance with a
    model-error floor (alpha's relative model error: the same window's evidence of what the linear mode
    leaves out)."""
    m = len(fit.amp)
    x = np.concatenate([[fit.alpha, fit.lam, spin], np.column_stack([fit.amp.real, fit.amp.imag]).ravel()])
    cov = np.zeros((3 + 2 * m, 3 + 2 * m))
    cov[:2, :2] = fit.cov
    cov[0, 0] = fit.var_alpha
    eps2 = fit.linearisation or 0.0
    cov[1, 1] += (eps2 * fit.lam) ** 2
    cov[2, 2] = spin_sd**2 + (eps2 * spin) ** 2
    rel = math.sqrt(fit.model_var) / abs(fit.alpha) if fit.model_var and fit.alpha else eps2
    for c in range(m):
        block = slice(3 + 2 * c, 5 + 2 * c)
        if fit.cov_amp is not None:
            cov[block, block] = fit.cov_amp[c]
        cov[block, block] += np.eye(2) * (rel * abs(fit.amp[c])) ** 2 / 2.0
    return x, cov


def _estimates(craft: Spacecraft, x: np.ndarray, with_shape: bool) -> np.ndarray:
    """(K, b) from the eigenvalue, then (with the hinge angle) from the mode shape, (n, 2 or 4), for
    each measurement vector of x (n, p): the Jacobian's points in one batched call."""
    mp = craft.mass_properties
    s, spin = -x[:, 0] + 1j * x[:, 1], x[:, 2]
    out = list(hinge_from_impedance(s, impedance_from_eigenvalue(mp, spin, s)))
    if with_shape:
        a = x[:, 3::2] + 1j * x[:, 4::2]
        out += list(hinge_from_impedance(s, impedance_from_mode(mp, spin, s, a[:, 0], a[:, 1], a[:, 2])))
    return np.column_stack(out)


def identify_hinge(craft: Spacecraft, spin: float, spin_sd: float, fit: FitResult) -> HingeEstimate | None:
    """K and b from a fit of the free nutation (3 channels: w_x, w_y, beta; 2: the gyros only) at spin
    rate `spin` (rad/s, 1-sigma spin_sd): the eigenvalue's estimate and the mode shape's combined by
    generalised least squares (see the module). None where the fit has no oscillating, decaying mode or
    the estimates are not finite."""
    if not (fit.alpha > 0 and fit.lam > 0 and math.isfinite(fit.alpha)):
        return None
    x, cov_x = _measurements(fit, spin, spin_sd)
    with_shape = len(fit.amp) >= 3 and abs(fit.amp[2]) > 0
    # the map's Jacobian by central differences, steps a hundredth of each measurement's 1-sigma (the
    # map is smooth over the interval; the linearisation is that of the interval's scale)
    sd = np.sqrt(np.maximum(np.diag(cov_x), 0.0))
    h = np.maximum(np.maximum(1e-2 * sd, 1e-9 * np.abs(x)), 1e-15)
    steps = np.diag(h)
    values = _estimates(craft, np.vstack([x, x + steps, x - steps]), with_shape)
    f = values[0]
    if not np.all(np.isfinite(f)):
        return None
    p = len(x)
    G = ((values[1 : 1 + p] - values[1 + p :]) / (2 * h[:, None])).T
    cov_f = G @ cov_x @ G.T
    if not np.all(np.isfinite(cov_f)):
        return None
    if not with_shape:
        return HingeEstimate(float(f[0]), float(f[1]), cov_f, None)
    # the amplitudes' covariance is conditional on alpha and lam and knows nothing of what else moves
    # the hinge (its own modes, a model the linear one is not): where the two estimates disagree beyond
    # it, the mode shape's share is widened until they agree within their degrees of freedom, so the
    # shape's bias cannot pull the combination outside what the eigenvalue allows (from generic starts
    # the elliptical class's shape gave b 1.9 % low, chi^2 18-21, with the eigenvalue 0.1 % off)
    # cov_x is block diagonal (alpha, lam, Omega | the amplitudes), so a widening c of the amplitudes'
    # block makes every covariance below X0 + c X1: the search for c is 2 x 2 algebra
    rates, amps = G[:, :3] @ cov_x[:3, :3] @ G[:, :3].T, G[:, 3:] @ cov_x[3:, 3:] @ G[:, 3:].T
    d = f[:2] - f[2:]
    E = np.array([[1.0, 0.0, -1.0, 0.0], [0.0, 1.0, 0.0, -1.0]])  # the difference of the two estimates
    d_rates, d_amps = E @ rates @ E.T, E @ amps @ E.T
    inflation = 1.0
    chi2_raw = chi2 = _chi2(d, d_rates + d_amps)
    for _ in range(8):
        if not chi2 > 2.0:
            break
        inflation *= chi2 / 2.0
        chi2 = _chi2(d, d_rates + inflation * d_amps)
    cov_f = rates + inflation * amps
    H = np.vstack([np.eye(2), np.eye(2)])
    W = _inverse(cov_f)
    P = _inverse(H.T @ W @ H)
    theta = P @ H.T @ W @ f
    if chi2 > 2.0:  # still beyond its degrees of freedom: what is left widens both (Birge ratio)
        P = P * (chi2 / 2.0)
    if not (np.all(np.isfinite(theta)) and np.all(np.isfinite(P))):
        return None
    # Coulomb friction dissipates like a dashpot of 4 T_ST / (pi lam |beta|) at the hinge amplitude |beta|
    # (its torque's fundamental): the measured decay is the dashpot's and the friction's together
    friction = 4.0 * craft.hinge.stiction_torque / (math.pi * fit.lam * abs(fit.amp[2]))
    return HingeEstimate(float(theta[0]), float(theta[1]), P, chi2_raw, inflation, friction)


def _inverse(cov: np.ndarray) -> np.ndarray:
    """The (pseudo-)inverse of a covariance matrix: singular where two estimates share every error."""
    return np.linalg.pinv(cov, rcond=1e-12, hermitian=True)


class HingeChange(NamedTuple):
    """A hinge that changed inside the fit window (`changed_hinge`): the newest part's identification,
    whether its fit converged, and the time that part starts (s)."""

    estimate: HingeEstimate
    settled: bool
    since: float
    confirmed: bool = False  # set by the caller: off the hinge last identified by its shown intervals


def changed_hinge(
    craft: Spacecraft,
    spin: float,
    spin_sd: float,
    fit: FitResult,
    tb: np.ndarray,
    Yb: np.ndarray,
    whole: HingeEstimate,
    settings: MonitorSettings,
    reference: Identified | None = None,
    spring: Spring = Spring.LOW,
) -> HingeChange | None:
    """The hinge from the newest `model_check_share` of the window (blocks tb (n,), Yb (n, 3): w_x, w_y,
    beta) where it differs from the whole window's by more than `hinge_change_sigmas` (Hausman: the
    newest part's variance less the whole's, the whole being the efficient estimate): a hinge that
    changed mid-window (a leak) shows there first, long before the whole window's fit is a mismatch.
    Or from the `reference` (the hinge last identified in the window) by as many of the part's and the
    reference's shown sigmas: the whole window drifts toward a new hinge as its data come in, and a
    change missed at its first look (a noisy part) was never seen again. None where they agree, the part
    cannot say, or the fit has a slow real mode beside the nutation (the part's gyro-only fit would not).
    `confirmed` (a restart) where the part's block (at `spring`) is off the reference by the intervals
    shown: the raw covariances are not those (a raw 4-sigma difference on a hinge shown at K +-4.6 %
    restarted a nominal large boom)."""
    if fit.real_rate is not None:
        return None
    first = int(len(tb) * (1.0 - settings.model_check_share))
    if len(tb) - first < 16:
        return None
    t_new, Y_new = tb[first:], Yb[first:]
    sub = fit_damped_mode(t_new, Y_new[:, :2], np.ones(2), fit.alpha, fit.lam, fit.t_ref)
    if sub is None or not sub.converged or not sub.alpha > 0:
        return None
    rel = math.sqrt(max(sub.cov[0, 0], 0.0)) / sub.alpha
    if rel > 0.1:
        return None
    # the whole window's relative model error and linear-model accuracy hold for its newest part too
    model = (fit.model_var or 0.0) / fit.alpha**2 * sub.alpha**2 if fit.alpha > 0 else None
    sub = dataclasses.replace(sub, model_var=model, linearisation=fit.linearisation)
    est = identify_hinge(craft, spin, spin_sd, with_channel(sub, t_new, Y_new[:, 2]))
    if est is None:
        return None
    k = settings.hinge_change_sigmas
    for i in (0, 1):  # K, then b
        value = (est.K, est.b)[i]
        d = value - (whole.K, whole.b)[i]
        var = est.cov[i, i] - whole.cov[i, i]
        # with the linear model's own accuracy, which need not be the same over the two windows (the
        # newest part's nutation is smaller): without it a 4-sigma "change" showed before the leak
        var = (var if var > 0 else est.cov[i, i]) + (settings.identification_floor * value) ** 2
        if d * d > k * k * var:
            return _confirmed(
                craft,
                spin,
                spring,
                HingeChange(est, rel < settings.converged_rel_sigma, float(t_new[0])),
                reference,
                settings,
            )
    if reference is not None:
        for i, (ref_value, (lo, hi)) in enumerate(
            ((reference.k, reference.k_95), (reference.b, reference.b_95))
        ):
            if ref_value is None or lo is None or hi is None:
                continue
            value = (est.K, est.b)[i]
            sd = math.hypot(math.sqrt(max(est.cov[i, i], 0.0)), (hi - lo) / (2 * Z95))
            if abs(value - ref_value) > k * sd:
                change = HingeChange(est, rel < settings.converged_rel_sigma, float(t_new[0]))
                return _confirmed(craft, spin, spring, change, reference, settings)
    return None


def _confirmed(
    craft: Spacecraft,
    spin: float,
    spring: Spring,
    change: HingeChange,
    reference: Identified | None,
    settings: MonitorSettings,
) -> HingeChange:
    """The change, confirmed where settled and its block is off the reference (`changed_hinge`)."""
    if not change.settled or reference is None:
        return change
    part = identified_message(craft, spin, spring, change.estimate, True, settings)
    return change._replace(confirmed=differs(part, reference, settings.hinge_change_sigmas))


def differs(part: Identified, ref: Identified, sigmas: float) -> bool:
    """Whether K or b of `part` is more than `sigmas` of the two blocks' shown 1-sigmas (from their 95 %
    intervals, widened as the operator sees them) away from `ref`'s."""
    for value, (lo, hi), ref_value, (ref_lo, ref_hi) in (
        (part.k, part.k_95, ref.k, ref.k_95),
        (part.b, part.b_95, ref.b, ref.b_95),
    ):
        if None in (value, lo, hi, ref_value, ref_lo, ref_hi):
            return False
        s = math.hypot((hi - lo) / (2 * Z95), (ref_hi - ref_lo) / (2 * Z95))  # type: ignore[operator]
        if abs(value - ref_value) > sigmas * s:  # type: ignore[operator]
            return True
    return False


def _chi2(d: np.ndarray, cov: np.ndarray) -> float:
    """d^T cov^-1 d for a 2-vector (the pseudo-inverse where cov is singular)."""
    det = cov[0, 0] * cov[1, 1] - cov[0, 1] * cov[1, 0]
    if not abs(det) > 1e-300:
        return float(d @ np.linalg.pinv(cov, rcond=1e-12, hermitian=True) @ d)
    # the 2 x 2 inverse in closed form (an SVD per step was a tenth of the identification's cost)
    return float((cov[1, 1] * d[0] ** 2 - 2.0 * cov[0, 1] * d[0] * d[1] + cov[0, 0] * d[1] ** 2) / det)


def _interval(value: float, sd: float) -> tuple[float | None, float | None]:
    return json_float(value - Z95 * sd), json_float(value + Z95 * sd)


def not_identified(
    reason: str, stiction: tuple[float | None, tuple[float | None, float | None]] | None = None
) -> Identified:
    """The block when there is nothing to identify K and b from (why: `reason`); the stiction torque
    still, when stalled."""
    t_st, t_95 = stiction if stiction is not None else (None, (None, None))
    return Identified(
        state=IdentificationState.NOT_IDENTIFIABLE,
        reason=reason,
        k=None,
        k_95=(None, None),
        b=None,
        b_95=(None, None),
        zeta=None,
        zeta_95=(None, None),
        margin=None,
        margin_95=(None, None),
        stiction_torque=t_st,
        stiction_torque_95=t_95,
        consistency=None,
        what_if=(),
    )


def stiction_from_stall(
    craft: Spacecraft, spin: float, cone: float, rel_sigma: float, settings: MonitorSettings
) -> tuple[float | None, tuple[float | None, float | None]]:
    """The stiction torque (N m) that leaves the stalled nutation cone `cone` (rad, half-angle): Eq. 44
    inverted (`stiction_torque_spec_cone`, linear in the cone), its interval from the cone's relative
    1-sigma `rel_sigma` and the closed form's own relative 1-sigma (`prediction_tolerance`: on the
    shipped stiction run the settled cone gives 0.5046 N m for 0.5). While the stalled nutation still
    creeps down to its residual (it approaches it from above) the value is high: 0.564 at the stall; the
    interval's low end allows for it (`stall_creep`)."""
    t_st = float(theory.stiction_torque_spec_cone(craft.mass_properties, spin, cone))  # Eq. 44
    half = Z95 * math.hypot(rel_sigma, settings.prediction_tolerance)
    low = t_st * max(1.0 - half, 0.0) / (1.0 + settings.stall_creep)  # the stalled cone reads high
    return json_float(t_st), (json_float(low), json_float(t_st * (1.0 + half)))


def _what_if(craft: Spacecraft, spin: float, spring: Spring, K: float, b: float) -> tuple[WhatIf, ...]:
    """The identified hinge's exact modes now, at the other spring and at each phase (one batched
    eigen-analysis). The setting not in use keeps its design K: the data say nothing of it. Empty for a
    hinge no spring is (K <= 0 or b < 0: the exact analysis follows the nutation down from a rigid K)."""
    if not (K > 0 and b >= 0 and math.isfinite(K) and math.isfinite(b)):
        return ()
    other = Spring.HIGH if spring == Spring.LOW else Spring.LOW
    cases = [("now", spin, spring), ("other_spring", spin, other)]
    cases += [(f"phase:{p.name}", p.spin_rate, Spring(p.spring)) for p in craft.phases]
    Ks = np.array([K if sp == spring else craft.hinge.spring(sp) for _, _, sp in cases])
    spins = np.array([c[1] for c in cases])
    modes = exact_modes(craft.mass_properties, Ks, b, spins)
    margins = theory.stability_margin(craft.mass_properties, Ks, spins, craft.j0)  # Eq. 39
    return tuple(
        WhatIf(
            case=name,
            spin_rate=float(spins[i]),
            spring=sp,
            K=float(Ks[i]),
            b=b,
            tau_exact=json_float(float(modes.tau[i])),
            stability_margin=json_float(float(margins[i])),
            regime=RegimeName(Regime(int(modes.regime[i])).name),
        )
        for i, (name, _, sp) in enumerate(cases)
    )


def identified_message(
    craft: Spacecraft,
    spin: float,
    spring: Spring,
    est: HingeEstimate,
    settled: bool,
    settings: MonitorSettings,
    previous: Identified | None = None,
) -> Identified:
    """The block from a hinge estimate at spin rate `spin` (rad/s) with spring `spring` in effect;
    settled: the fit has converged (else the state is converging at best). The previous block's
    what-ifs are kept while its K and b are within `what_if_sigmas` of these and the spin and spring are
    the same (their eigen-analysis was a third of an identification's cost)."""
    mp = craft.mass_properties
    sd_K, sd_b = (math.sqrt(max(v, 0.0)) for v in np.diag(est.cov))
    floor = settings.identification_floor  # the linear model's own accuracy
    sd_K, sd_b = math.hypot(sd_K, floor * est.K), math.hypot(sd_b, floor * est.b)
    # the dashpot: the measured dissipation less the friction's share, known to friction_rel_sigma of it
    b = est.b - est.friction_b
    sd_b = math.hypot(sd_b, settings.friction_rel_sigma * est.friction_b)
    friction_share = est.friction_b / max(abs(est.b), 1e-12)
    k_95, b_95 = _interval(est.K, sd_K), _interval(b, sd_b)
    # zeta falls and the margin rises with K (Eqs. 39-40): their intervals are K's ends mapped
    # (a low end at or below -J Omega^2, where Eq. 40 has a pole, leaves the interval open)
    K_lo, K_hi = est.K - Z95 * sd_K, est.K + Z95 * sd_K
    pole = -mp.J * spin**2
    zeta = float(theory.stability_zeta(mp, est.K, spin))  # Eq. 40
    margin = float(theory.stability_margin(mp, est.K, spin, craft.j0))  # Eq. 39
    open_low = K_lo <= pole
    zeta_95 = (
        json_float(float(theory.stability_zeta(mp, K_hi, spin))),
        None if open_low else json_float(float(theory.stability_zeta(mp, K_lo, spin))),
    )
    margin_95 = (
        None if open_low else json_float(float(theory.stability_margin(mp, K_lo, spin, craft.j0))),
        json_float(float(theory.stability_margin(mp, K_hi, spin, craft.j0))),
    )
    rel_K, rel_b = sd_K / max(abs(est.K), 1e-12), sd_b / max(abs(b), 1e-12)
    if est.shape_inflation > settings.inconsistent_inflation:
        state = IdentificationState.INCONSISTENT
        reason = (
            f"the mode's shape and its eigenvalue give different hinges (chi^2 {est.chi2:.3g} over 2 "
            f"degrees of freedom; agreeing only with the shape's errors {math.sqrt(est.shape_inflation):.3g}x"
            " their noise): the configuration's geometry or spin may not be the spacecraft's"
        )
    elif friction_share > settings.friction_share_max:
        state = IdentificationState.CONVERGING
        reason = (
            f"the hinge's friction (design {craft.hinge.stiction_torque:.3g} N m) is"
            f" {100 * friction_share:.2g} % "
            "of its dissipation at this hinge amplitude (4 T_ST / (pi lambda |beta|)): the dashpot is not "
            "separable from it"
        )
    else:
        precise = rel_K <= settings.identified_rel_sigma and rel_b <= settings.identified_rel_sigma
        state = IdentificationState.IDENTIFIED if settled and precise else IdentificationState.CONVERGING
        reason = f"K +-{100 * rel_K:.2g} %, b +-{100 * rel_b:.2g} % (1-sigma) from {_sources(est)}"
        centrifugal = mp.J * spin**2
        if rel_K > settings.identified_rel_sigma and centrifugal > 5.0 * abs(est.K):
            reason += f": the centrifugal stiffness J Omega^2 ({centrifugal:.3g} N m/rad) swamps K"
    return Identified(
        state=state,
        reason=reason,
        k=json_float(est.K),
        k_95=k_95,
        b=json_float(b),
        b_95=b_95,
        zeta=json_float(zeta),
        zeta_95=zeta_95,
        margin=json_float(margin),
        margin_95=margin_95,
        stiction_torque=None,
        stiction_torque_95=(None, None),
        consistency=json_float(est.chi2),
        what_if=_kept_what_if(previous, spin, spring, est.K, b, sd_K, sd_b, settings)
        or _what_if(craft, spin, spring, est.K, b),
    )


def _kept_what_if(
    previous: Identified | None,
    spin: float,
    spring: Spring,
    K: float,
    b: float,
    sd_K: float,
    sd_b: float,
    settings: MonitorSettings,
) -> tuple[WhatIf, ...]:
    """The previous block's what-ifs where they still hold (see `identified_message`), else ()."""
    if previous is None or not previous.what_if or previous.k is None or previous.b is None:
        return ()
    now = previous.what_if[0]
    if now.spring != spring or abs(now.spin_rate / spin - 1.0) > settings.what_if_spin_change:
        return ()
    k = settings.what_if_sigmas
    if abs(previous.k - K) > k * sd_K or abs(previous.b - b) > k * sd_b:
        return ()
    return previous.what_if


def _sources(est: HingeEstimate) -> str:
    return (
        "the eigenvalue and the mode shape"
        if est.chi2 is not None
        else "the eigenvalue alone (no hinge angle)"
    )


def hinge_moved(
    ident: Identified | None, ref: tuple[float, float], share: float
) -> tuple[float, float] | None:
    """The identified (K N m/rad, b N m s/rad) where the data say the hinge is not `ref` (its K or b
    outside the 95 % interval) and differs from it by more than `share`; None otherwise (not identified,
    or close enough that the fit's modes made for `ref` still hold)."""
    if ident is None or ident.state != IdentificationState.IDENTIFIED:
        return None
    k, b, (k_lo, k_hi), (b_lo, b_hi) = ident.k, ident.b, ident.k_95, ident.b_95
    if k is None or b is None or k_lo is None or k_hi is None or b_lo is None or b_hi is None:
        return None
    k_ref, b_ref = ref
    if not (k > 0 and b > 0 and k_ref > 0 and b_ref > 0):
        return None
    excluded = not (k_lo <= k_ref <= k_hi and b_lo <= b_ref <= b_hi)
    moved = max(abs(k / k_ref - 1), abs(b / b_ref - 1)) > share
    return (k, b) if excluded and moved else None
