"""Exact analysis of the linear equations of motion (Eqs. 7-9), beyond the paper's closed forms.

Eqs. 7-9 in x = [w_xn, w_yn, beta, beta_dot] read M x' = S x with the mass matrix
M = [[A, 0, 0, J'], [0, B, 0, 0], [0, 0, 1, 0], [J', 0, 0, J*]] (sim/PAPER_NOTES.md). The eigenvalues of
M^-1 S give the exact decay time constant and frequency of the nutation mode of the linear model,
and stability without approximation. Near and past the stability boundary they show what the closed
form cannot: a slow non-oscillating mode, then a static divergence (a real eigenvalue crossing zero).

Vectorised: K, b, Omega broadcast; all eigenproblems of a sweep are solved in one batched call.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from nutmon.schemas.types import Regime
from nutmon.sim.analysis import theory
from nutmon.sim.analysis.numerics import golden_minimize_log
from nutmon.sim.model.spacecraft import MassProperties

__all__ = [
    "GOVERNING_SHARE",
    "REGIME_TEXT",
    "ExactModes",
    "Regime",
    "exact_modes",
    "exact_optimal_damping",
    "exact_tau",
    "hinge_model",
    "linear_matrices",
    "state_matrix",
]


REGIME_TEXT = {
    Regime.NOMINAL: "stable; nutation mode dominates",
    Regime.SLOW_REAL_MODE: "stable; a slow non-oscillating mode outlasts the nutation (near the boundary)",
    Regime.UNDAMPED: "undamped (b = 0): nutation does not decay",
    Regime.STATIC_DIVERGENCE: "UNSTABLE: static divergence of the wobble (real eigenvalue > 0)",
    Regime.OSCILLATORY_INSTABILITY: "UNSTABLE: growing oscillation (complex eigenvalues with Re > 0)",
    Regime.NO_NUTATION_MODE: "stable; no oscillatory nutation mode (overdamped)",
}

_REL_TOL = 1e-9  # relative to the largest |eigenvalue|: below it, Re or Im counts as zero


def linear_matrices(
    mp: MassProperties, K: ArrayLike, b: ArrayLike, Omega: ArrayLike
) -> tuple[np.ndarray, np.ndarray]:
    """Mass matrix M and stiffness/gyroscopic matrix S of Eqs. 7-9, shapes (..., 4, 4), M x' = S x."""
    K, b, Omega = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (K, b, Omega)))
    shape = K.shape
    M = np.zeros((*shape, 4, 4))
    M[..., 0, 0] = mp.A
    M[..., 0, 3] = mp.Jp
    M[..., 1, 1] = mp.B
    M[..., 2, 2] = 1.0
    M[..., 3, 0] = mp.Jp
    M[..., 3, 3] = mp.Js
    S = np.zeros((*shape, 4, 4))
    # Eq. 7: A w_x' + J' beta'' = -(C - B) Omega w_y - J Omega^2 beta
    S[..., 0, 1] = -(mp.C - mp.B) * Omega
    S[..., 0, 2] = -mp.J * Omega**2
    # Eq. 8: B w_y' = -(A - C) Omega w_x - (J' - J) Omega beta_dot
    S[..., 1, 0] = -(mp.A - mp.C) * Omega
    S[..., 1, 3] = -(mp.Jp - mp.J) * Omega
    # beta' = beta_dot
    S[..., 2, 3] = 1.0
    # Eq. 9: J* beta'' + J' w_x' = -J Omega w_y - (K + J Omega^2) beta - b beta_dot
    S[..., 3, 1] = -mp.J * Omega
    S[..., 3, 2] = -(K + mp.J * Omega**2)
    S[..., 3, 3] = -b
    return M, S


def hinge_model(mp: MassProperties, K: float, b: float, Omega: float, locked: bool) -> tuple[float, float]:
    """The (K, b) the linear analysis uses for a hinge (N m/rad, N m s/rad): as configured when free;
    locked, a rigid one: the continuation's rigid reference (K 1e3 times the gyroscopic and inertial
    stiffness) without damping, so that a locked boom has the rigid body's undamped nutation and no hinge
    mode of its own (a spring without its dashpot would still swing). One call for every analysis of a
    hinge state (the monitor's predictions and its exact modes alike)."""
    if not locked:
        return K, b
    return max(_RIGID_K * (mp.J + mp.Js) * Omega**2, K), 0.0


def state_matrix(mp: MassProperties, K: ArrayLike, b: ArrayLike, Omega: ArrayLike) -> np.ndarray:
    """The system matrix F = M^-1 S of x' = F x (Eqs. 7-9), shape (..., 4, 4), 1/s."""
    M, S = linear_matrices(mp, K, b, Omega)
    return np.linalg.solve(M, S)


# A mode with at least this share of its energy in the rigid-body rates moves the spin axis visibly: it
# governs settling when it is the slowest. The nutation root always counts, whatever its share. Measured
# on the reference spacecraft: the slow non-oscillating mode near the boundary carries 24-29 %, the boom's
# own modes 25-47 % (but they are fast), a lightly damped boom mode on a weakly coupled boom 2-5 %
# (it barely moves the spin axis and must not govern).
GOVERNING_SHARE = 0.1
_CONTINUATION_STEPS = 48  # log-spaced steps of K from the rigid spacecraft to the K asked for
_RIGID_K = 1e3  # the rigid reference: K this many times the gyroscopic, inertial and damping stiffness
_PLAIN_SHARE = 0.9  # an oscillatory mode this rigid, at zeta below _PLAIN_ZETA, is the nutation root
_PLAIN_ZETA = 0.8


@dataclass(frozen=True)
class ExactModes:
    """Eigen-analysis of Eqs. 7-9 at each point of a (broadcast) grid of K, b, Omega.

    eigenvalues: (..., 4) complex, 1/s; rigid_share: (..., 4) their share of rigid-body energy.
    nutation_eigenvalue: (...) the nutation root, followed by continuity from the rigid spacecraft
        (K large) down to the K asked for; represented with Im >= 0. Where the pair has split in two
        real roots (near and past the stability boundary, light damping) it is the lower of the two.
    nutation_share: (...) its rigid-body share.
    nutation_partner: (...) 1/s, where the nutation pair has split in two real roots, the other one (the
        upper); nan where the nutation oscillates or that root has since met another one.
    oscillatory_eigenvalue: (...) the oscillatory mode (Im > 0) with the most rigid-body energy: what a
        gyro sees oscillate at the nutation frequency; nan where there is none.
    tau: (...) s, the nutation mode's time constant -1/Re(s), of the slower of the two roots where it has
        split (past the boundary: the diverging one); inf when undamped; negative when it grows (then
        -tau is its e-folding time).
    frequency: (...) rad/s, its body-frame frequency Im(s) (0 where it has split).
    governing_tau: (...) s, the time constant of the slowest of the nutation root and the modes with at
        least GOVERNING_SHARE of rigid-body energy: what governs settling (inf if undamped, nan if
        unstable).
    slow_real_tau: (...) s, time constant of the slowest decaying non-oscillating mode (nan if none).
    max_real: (...) 1/s, the largest real part over all modes (> 0: unstable).
    divergence_time: (...) s, e-folding time of a statically diverging mode (nan if none).
    regime: (...) int, a `Regime` code.
    """

    eigenvalues: np.ndarray
    rigid_share: np.ndarray
    nutation_eigenvalue: np.ndarray
    nutation_share: np.ndarray
    nutation_partner: np.ndarray
    oscillatory_eigenvalue: np.ndarray
    tau: np.ndarray
    frequency: np.ndarray
    governing_tau: np.ndarray
    slow_real_tau: np.ndarray
    max_real: np.ndarray
    divergence_time: np.ndarray
    regime: np.ndarray

    @property
    def stable(self) -> np.ndarray:
        """True where no mode grows (marginal, undamped cases count as stable)."""
        return (self.regime != Regime.STATIC_DIVERGENCE) & (self.regime != Regime.OSCILLATORY_INSTABILITY)

    @property
    def dominant_tau(self) -> np.ndarray:
        """Time constant of the slowest-decaying mode, -1/max Re(s), s (inf if undamped, nan if unstable)."""
        with np.errstate(divide="ignore"):
            return np.where(self.stable, -1.0 / np.minimum(self.max_real, -0.0), np.nan)


def _rigid_share(mp: MassProperties, K: np.ndarray, Omega: np.ndarray, V: np.ndarray) -> np.ndarray:
    """Share of each mode's energy in the rigid-body rates: (A|w_x|^2 + B|w_y|^2) / total, the total
    with the appendage's kinetic (J*|beta_dot|^2) and potential ((K + J Omega^2)|beta|^2) parts."""
    weights = np.stack(
        [np.full(K.shape, mp.A), np.full(K.shape, mp.B), K + mp.J * Omega**2, np.full(K.shape, mp.Js)],
        axis=-1,
    )
    energy = weights[..., :, None] * np.abs(V) ** 2  # (..., component, mode)
    return (energy[..., 0, :] + energy[..., 1, :]) / np.sum(energy, axis=-2)


def _upper(w: np.ndarray) -> np.ndarray:
    """Eigenvalues folded onto Im >= 0 (a conjugate pair is one mode)."""
    return w.real + 1j * np.abs(w.imag)


def _spectrum(w: np.ndarray, tol: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The real roots sorted in descending order (padded with nan to 4), how many there are, and the
    complex roots with Im > 0 (padded with nan to 2)."""
    is_real = np.abs(w.imag) <= tol
    n = np.sum(is_real, axis=-1)
    reals = -np.sort(np.where(is_real, -w.real, np.inf), axis=-1)
    reals = np.where(np.isfinite(reals), reals, np.nan)
    upper = np.where(~is_real & (w.imag > 0), w, np.nan + 0j)
    order = np.argsort(np.isnan(upper), axis=-1, kind="stable")
    return reals, n, np.take_along_axis(upper, order, axis=-1)[..., :2]


def _inserted_at(big: np.ndarray, small: np.ndarray, n_small: np.ndarray) -> np.ndarray:
    """Where two adjacent entries were inserted into the sorted list `small` to give `big` (n_small + 2
    roots): the index p in `big` of the first of the two. Real roots cannot pass each other without
    meeting, so the order of the others is kept."""
    costs = np.stack(
        [
            np.abs(big[..., 2] - small[..., 0]) + np.abs(big[..., 3] - small[..., 1]),
            np.abs(big[..., 0] - small[..., 0]) + np.abs(big[..., 3] - small[..., 1]),
            np.abs(big[..., 0] - small[..., 0]) + np.abs(big[..., 1] - small[..., 1]),
        ],
        axis=-1,
    )
    return np.where(n_small == 2, np.argmin(_inf_if_nan(costs), axis=-1), 0)


def _inf_if_nan(x: np.ndarray) -> np.ndarray:
    return np.where(np.isnan(x), np.inf, x)


def _pick(a: np.ndarray, i: np.ndarray) -> np.ndarray:
    """a[..., i] per row (i clipped to the last axis)."""
    return np.take_along_axis(a, np.clip(i, 0, a.shape[-1] - 1)[..., None], axis=-1)[..., 0]


def _nearest(candidates: np.ndarray, z: np.ndarray) -> np.ndarray:
    """The candidate (nan-padded, last axis) nearest z."""
    return _pick(candidates, np.argmin(_inf_if_nan(np.abs(candidates - z[..., None])), axis=-1))


def _away_from(candidates: np.ndarray, formed_at: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Where two real roots just merged into a pair near `formed_at`, the other complex root (the one
    followed); if there is only one, the one nearest z."""
    two = ~np.isnan(candidates[..., 1])
    new_one = np.argmin(_inf_if_nan(np.abs(candidates - formed_at[..., None])), axis=-1)
    kept = _pick(candidates, 1 - new_one)
    return np.where(two, kept, _nearest(candidates, z))


def _moved(
    rank: np.ndarray, grew: np.ndarray, p: np.ndarray, shrank: np.ndarray, q: np.ndarray
) -> np.ndarray:
    """A real root's rank after two roots were inserted at p (a split) or removed at q (a merge)."""
    rank = np.where(grew & (rank >= p), rank + 2, rank)
    return np.where(shrank & (rank > q + 1), rank - 2, rank)


def _follow_nutation(
    mp: MassProperties, K: np.ndarray, b: np.ndarray, Omega: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The nutation root at (K, b, Omega), followed from the rigid spacecraft, and the partner it split
    from when it is real (nan otherwise).

    At K_ref (K large against J Omega^2, J* Omega^2 and b Omega) the nutation is the oscillatory mode
    that is almost all rigid-body motion. K then steps down (log-spaced) to the K asked for. A complex
    root is followed to the nearest complex root. Real roots cannot pass each other without meeting, so
    a real root is followed by its rank among the real roots, updated where a pair splits (two roots
    inserted next to each other) or two real roots merge into a pair.

    Where the nutation pair splits in two real roots the lower one is followed, the partner above it is
    kept: the lower one is the root that meets a boom root and oscillates again where the boom is
    heavily damped, so this choice is the only one continuous in K, b and the spin together (with the
    upper one, b sweeps past the boundary jump where the nutation re-forms)."""
    scale = mp.J * Omega**2 + mp.Js * Omega**2 + np.abs(b * Omega)
    K_ref = np.maximum(_RIGID_K * scale, K)
    floor = 1e-6 * scale + 1e-12  # K = 0 is allowed: step in log(K + floor)
    w, V = np.linalg.eig(state_matrix(mp, K_ref, b, Omega))
    share = _rigid_share(mp, K_ref, Omega, V)
    start = np.argmax(np.where(w.imag > 0, share, -np.inf), axis=-1)
    z = _upper(np.take_along_axis(w, start[..., None], axis=-1)[..., 0])
    rank = np.full(K.shape, -1)  # the nutation's rank among the real roots; -1: it is complex
    partner = np.full(K.shape, -1)  # the rank of the real root it split from; -1: none
    tol = _REL_TOL * np.max(np.abs(w), axis=-1, keepdims=True)
    reals, n, cplx = _spectrum(w, tol)
    log_a, log_b = np.log(K_ref + floor), np.log(K + floor)
    for s in np.linspace(0.0, 1.0, _CONTINUATION_STEPS + 1)[1:]:
        K_s = np.where(s < 1.0, np.exp(log_a + (log_b - log_a) * s) - floor, K)
        w = np.linalg.eigvals(state_matrix(mp, K_s, b, Omega))
        tol = _REL_TOL * np.max(np.abs(w), axis=-1, keepdims=True)
        new_reals, new_n, new_cplx = _spectrum(w, tol)
        if np.all(new_n == n):  # no root met the real axis or left it anywhere: nothing changes rank
            z = np.where(rank >= 0, _pick(new_reals, rank) + 0j, _nearest(new_cplx, z))
            reals, cplx = new_reals, new_cplx
            continue
        grew, shrank = new_n == n + 2, new_n == n - 2
        p = _inserted_at(new_reals, reals, n)  # where a split put its two roots
        q = _inserted_at(reals, new_reals, new_n)  # which two real roots merged
        complex_now = rank < 0
        # a complex nutation splits when it is the pair that disappeared
        other = np.where(np.abs(cplx[..., 0] - z) <= np.abs(cplx[..., 1] - z), cplx[..., 1], cplx[..., 0])
        survivor = new_cplx[..., 0]
        ours_split = (
            complex_now
            & grew
            & (np.isnan(survivor) | (np.abs(survivor - z) > _inf_if_nan(np.abs(survivor - other))))
        )
        both_split = complex_now & (new_n == n + 4)  # two pairs in one step: ours is the one nearer in Re
        p = np.where(both_split, np.where(np.isnan(other.real) | (z.real >= other.real), 0, 2), p)
        ours_split |= both_split
        # a real nutation merges when it is one of the two roots that met
        q = np.where(new_n == n - 4, np.where(rank >= 2, 2, 0), q)
        shrank |= new_n == n - 4
        merged = ~complex_now & shrank & ((rank == q) | (rank == q + 1))
        partner_merged = (partner >= 0) & shrank & ((partner == q) | (partner == q + 1))

        new_rank = np.where(
            ours_split, p + 1, np.where(complex_now | merged, -1, _moved(rank, grew, p, shrank, q))
        )
        new_partner = np.where(
            ours_split,
            p,
            np.where(merged | partner_merged | (partner < 0), -1, _moved(partner, grew, p, shrank, q)),
        )
        merge_point = 0.5 * (_pick(reals, q) + _pick(reals, q + 1))
        meet = _pick(reals, rank)
        z = np.where(
            new_rank >= 0,
            _pick(new_reals, new_rank) + 0j,
            np.where(
                merged | ~(complex_now & shrank),
                _nearest(new_cplx, np.where(merged, meet + 0j, z)),
                _away_from(new_cplx, np.where(np.isnan(merge_point), 0.0, merge_point) + 0j, z),
            ),
        )
        rank, partner, reals, n, cplx = new_rank, new_partner, new_reals, new_n, new_cplx
    return z, np.where(partner >= 0, _pick(reals, partner), np.nan)


def exact_modes(mp: MassProperties, K: ArrayLike, b: ArrayLike, Omega: ArrayLike) -> ExactModes:
    """Eigenvalues of Eqs. 7-9, the nutation root among them, the governing mode and the regime, at each
    grid point."""
    K, b, Omega = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (K, b, Omega)))
    w, V = np.linalg.eig(state_matrix(mp, K, b, Omega))
    scale = np.max(np.abs(w), axis=-1, keepdims=True)
    tol = _REL_TOL * scale
    tol0 = tol[..., 0]
    is_complex = np.abs(w.imag) > tol
    is_real = ~is_complex
    share = _rigid_share(mp, K, Omega, V)

    # the oscillatory mode a gyro sees: the complex mode with the most rigid-body energy
    candidate = is_complex & (w.imag > 0)
    idx = np.argmax(np.where(candidate, share, -np.inf), axis=-1)
    has_oscillation = np.any(candidate, axis=-1)
    s_osc = np.take_along_axis(w, idx[..., None], axis=-1)[..., 0]
    s_osc = np.where(has_oscillation, s_osc, np.nan + 0j)

    # the nutation root, by continuity from the rigid spacecraft; snapped to this point's eigenvalue.
    # Well inside the boundary, where the most rigid oscillatory mode is nearly all rigid-body motion,
    # continuation lands on it (tested): the path is followed only where the answer could differ.
    osc_share = np.take_along_axis(share, idx[..., None], axis=-1)[..., 0]
    plain = (
        has_oscillation & (osc_share >= _PLAIN_SHARE) & (theory.stability_zeta(mp, K, Omega) < _PLAIN_ZETA)
    )
    followed = np.where(plain, _upper(s_osc), 0j)
    partner = np.full(K.shape, np.nan)
    hard = ~plain
    if np.any(hard):
        followed[hard], partner[hard] = _follow_nutation(mp, K[hard], b[hard], Omega[hard])
    at = np.argmin(np.abs(_upper(w) - followed[..., None]), axis=-1)
    s_nut = _upper(np.take_along_axis(w, at[..., None], axis=-1)[..., 0])
    s_nut = np.where(np.abs(s_nut.imag) <= tol0, s_nut.real + 0j, s_nut)
    nut_share = np.take_along_axis(share, at[..., None], axis=-1)[..., 0]
    has_nutation = np.abs(s_nut.imag) > tol0  # an oscillatory nutation

    # a nutation split in two real roots grows or decays with the slower of the two
    re_nut = np.where(has_nutation, s_nut.real, np.fmax(s_nut.real, partner))
    with np.errstate(divide="ignore", invalid="ignore"):
        tau = np.where(np.abs(re_nut) <= tol0, np.inf, -1.0 / re_nut)
    frequency = s_nut.imag

    max_real = np.max(w.real, axis=-1)
    # the governing mode: the slowest of the nutation root and every mode that moves the spin axis
    rigid = share >= GOVERNING_SHARE
    slowest_rigid = np.maximum(np.max(np.where(rigid, w.real, -np.inf), axis=-1), re_nut)
    real_parts = np.where(is_real, w.real, np.nan)
    with np.errstate(invalid="ignore", divide="ignore"):
        governing_tau = np.where(
            max_real > tol0, np.nan, np.where(slowest_rigid >= -tol0, np.inf, -1.0 / slowest_rigid)
        )
        decaying_real = np.where(real_parts < -tol, real_parts, np.nan)
        slow_real_tau = np.where(
            np.any(np.isfinite(decaying_real), axis=-1),
            -1.0 / np.nanmax(np.where(np.isfinite(decaying_real), decaying_real, -np.inf), axis=-1),
            np.nan,
        )
        growing_real = np.where(real_parts > tol, real_parts, np.nan)
        any_growing_real = np.any(np.isfinite(growing_real), axis=-1)
        divergence_time = np.where(
            any_growing_real,
            1.0 / np.nanmax(np.where(any_growing_real[..., None], growing_real, 1.0), axis=-1),
            np.nan,
        )
    growing_complex = np.any(is_complex & (w.real > tol), axis=-1)
    all_marginal = np.all(np.abs(w.real) <= tol, axis=-1)

    regime = np.full(K.shape, int(Regime.NOMINAL))
    regime = np.where(~has_nutation, int(Regime.NO_NUTATION_MODE), regime)
    with np.errstate(invalid="ignore"):
        regime = np.where(has_nutation & (slow_real_tau > tau), int(Regime.SLOW_REAL_MODE), regime)
    regime = np.where(all_marginal, int(Regime.UNDAMPED), regime)
    regime = np.where(growing_complex, int(Regime.OSCILLATORY_INSTABILITY), regime)
    regime = np.where(any_growing_real, int(Regime.STATIC_DIVERGENCE), regime)
    return ExactModes(
        eigenvalues=w,
        rigid_share=share,
        nutation_eigenvalue=s_nut,
        nutation_share=nut_share,
        nutation_partner=np.where(has_nutation, np.nan, partner),
        oscillatory_eigenvalue=s_osc,
        tau=tau,
        frequency=frequency,
        governing_tau=governing_tau,
        slow_real_tau=slow_real_tau,
        max_real=max_real,
        divergence_time=divergence_time,
        regime=regime,
    )


def exact_tau(mp: MassProperties, K: ArrayLike, b: ArrayLike, Omega: ArrayLike) -> np.ndarray:
    """Exact nutation decay time constant of Eqs. 7-9, s (see `ExactModes.tau`)."""
    return exact_modes(mp, K, b, Omega).tau


def exact_optimal_damping(
    mp: MassProperties, K: ArrayLike, Omega: ArrayLike, span: float = 30.0
) -> np.ndarray:
    """The dashpot b that minimises the time constant of the mode that governs settling (the slowest
    mode that moves the spin axis, `ExactModes.governing_tau`), N m s/rad; nan where none
    exists: past the stability boundary (the divergence does not depend on b) or where Eq. 32 has no b0.

    Golden-section search in log b over [b0/span, b0*span], b0 from Eq. 32 with the one-step
    improved lambda. Near zeta -> 1 the nutation pair's own tau keeps falling with b until the pair
    turns real, while a slow mode that moves the spin axis takes over: that mode is minimised.
    """
    K, Omega = np.broadcast_arrays(np.asarray(K, dtype=float), np.asarray(Omega, dtype=float))
    lam = theory.lambda_improved(mp, K, Omega)
    b0 = theory.damping_b0(mp, K, Omega, lam)

    def objective(b: np.ndarray) -> np.ndarray:
        tau = exact_modes(mp, K, b, Omega).governing_tau
        return np.where(np.isfinite(tau) & (tau > 0), tau, np.inf)

    diverges = theory.stability_zeta(mp, K, Omega) >= 1.0  # Eq. 40: no b helps past the boundary
    ok = np.isfinite(b0) & (b0 > 0) & ~diverges
    if not np.any(ok):
        return np.full(K.shape, np.nan)
    b0_safe = np.where(ok, b0, 1.0)
    b_opt = golden_minimize_log(objective, b0_safe / span, b0_safe * span)
    return np.where(ok, b_opt, np.nan)
