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
from enum import IntEnum

import numpy as np
from numpy.typing import ArrayLike

from nutmon.sim import theory
from nutmon.sim.numerics import golden_minimize_log
from nutmon.sim.spacecraft import MassProperties


class Regime(IntEnum):
    """What the linear system does, from its eigenvalues."""

    NOMINAL = 0  # stable; the nutation mode is the slowest mode: Eq. 30 describes the decay
    SLOW_REAL_MODE = 1  # stable, but a non-oscillating mode decays slower than the nutation
    UNDAMPED = 2  # no dissipation: marginally stable, nutation does not decay
    STATIC_DIVERGENCE = 3  # a real eigenvalue > 0: wobble (beta, w_y) drifts away, no oscillation
    OSCILLATORY_INSTABILITY = 4  # a complex pair with Re > 0: growing oscillation
    NO_NUTATION_MODE = 5  # stable, but no oscillatory mode with rigid-body character remains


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


def state_matrix(mp: MassProperties, K: ArrayLike, b: ArrayLike, Omega: ArrayLike) -> np.ndarray:
    """The system matrix F = M^-1 S of x' = F x (Eqs. 7-9), shape (..., 4, 4), 1/s."""
    M, S = linear_matrices(mp, K, b, Omega)
    return np.linalg.solve(M, S)


@dataclass(frozen=True)
class ExactModes:
    """Eigen-analysis of Eqs. 7-9 at each point of a (broadcast) grid of K, b, Omega.

    eigenvalues: (..., 4) complex, 1/s.
    nutation_eigenvalue: (...) complex, the oscillatory mode with the most rigid-body energy
        (Im > 0); nan where there is none.
    tau: (...) s, nutation decay time constant -1/Re(s); inf when undamped; negative when the
        nutation grows (then -tau is its e-folding time); nan without a nutation mode.
    frequency: (...) rad/s, body-frame nutation frequency Im(s).
    slow_real_tau: (...) s, time constant of the slowest decaying non-oscillating mode (nan if none).
    max_real: (...) 1/s, the largest real part over all modes (> 0: unstable).
    divergence_time: (...) s, e-folding time of a statically diverging mode (nan if none).
    regime: (...) int, a `Regime` code.
    """

    eigenvalues: np.ndarray
    nutation_eigenvalue: np.ndarray
    tau: np.ndarray
    frequency: np.ndarray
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


def exact_modes(mp: MassProperties, K: ArrayLike, b: ArrayLike, Omega: ArrayLike) -> ExactModes:
    """Eigenvalues of Eqs. 7-9, the nutation mode among them, and the regime, at each grid point."""
    K, b, Omega = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (K, b, Omega)))
    w, V = np.linalg.eig(state_matrix(mp, K, b, Omega))
    scale = np.max(np.abs(w), axis=-1, keepdims=True)
    tol = _REL_TOL * scale
    is_complex = np.abs(w.imag) > tol
    is_real = ~is_complex

    # Rigid-body share of each mode's energy: (A|w_x|^2 + B|w_y|^2) / total, with the appendage's
    # kinetic (J*|beta_dot|^2) and potential ((K + J Omega^2)|beta|^2) parts. The nutation mode is the
    # oscillatory mode that is mostly rigid-body motion; the appendage mode is mostly hinge motion.
    weights = np.stack(
        [np.full(K.shape, mp.A), np.full(K.shape, mp.B), K + mp.J * Omega**2, np.full(K.shape, mp.Js)],
        axis=-1,
    )
    energy = weights[..., :, None] * np.abs(V) ** 2  # (..., component, mode)
    rigid_share = (energy[..., 0, :] + energy[..., 1, :]) / np.sum(energy, axis=-2)
    candidate = is_complex & (w.imag > 0)
    score = np.where(candidate, rigid_share, -np.inf)
    idx = np.argmax(score, axis=-1)
    has_nutation = np.any(candidate, axis=-1)
    s_nut = np.take_along_axis(w, idx[..., None], axis=-1)[..., 0]
    s_nut = np.where(has_nutation, s_nut, np.nan + 0j)

    re_nut = s_nut.real
    tol0 = tol[..., 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        tau = np.where(np.abs(re_nut) <= tol0, np.inf, -1.0 / re_nut)
    tau = np.where(has_nutation, tau, np.nan)
    frequency = np.where(has_nutation, s_nut.imag, np.nan)

    max_real = np.max(w.real, axis=-1)
    real_parts = np.where(is_real, w.real, np.nan)
    with np.errstate(invalid="ignore", divide="ignore"):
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
        nutation_eigenvalue=s_nut,
        tau=tau,
        frequency=frequency,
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
    """The dashpot b that minimises the exact nutation time constant, N m s/rad (nan if none).

    Golden-section search in log b over [b0/span, b0*span], b0 from Eq. 32 with the one-step
    improved lambda. Where the nutation grows or vanishes tau is treated as infinite.
    """
    K, Omega = np.broadcast_arrays(np.asarray(K, dtype=float), np.asarray(Omega, dtype=float))
    lam = theory.lambda_improved(mp, K, Omega)
    b0 = theory.damping_b0(mp, K, Omega, lam)

    def objective(b: np.ndarray) -> np.ndarray:
        tau = exact_modes(mp, K, b, Omega).tau
        return np.where(np.isfinite(tau) & (tau > 0), tau, np.inf)

    ok = np.isfinite(b0) & (b0 > 0)
    b0_safe = np.where(ok, b0, 1.0)
    b_opt = golden_minimize_log(objective, b0_safe / span, b0_safe * span)
    return np.where(ok, b_opt, np.nan)
