"""The hinge from its motion: K and b identified from a measured nutation mode (beyond the paper).

K and b enter Eqs. 7-9 only in the hinge equation (Eq. 9), and only as the hinge's impedance at the
mode's eigenvalue s = -alpha + i lambda,

    z = K + b s,

so one measured oscillatory mode gives both: b = Im z / Im s, K = Re z - b Re s. Two ways to z:

- from the eigenvalue alone (`impedance_from_eigenvalue`): the characteristic equation
  det(s M - S) = 0 of Eqs. 7-9 is affine in z (expanding the hinge row: det = d0(s) + z D(s), the
  beta' = beta_dot row makes the b cofactor s times the K one), so z = -d0(s)/D(s). It needs only the
  gyros (alpha and lambda are in every channel) and the spin rate.
- from the mode shape (`impedance_from_mode`): Eq. 9 at the mode, with the complex amplitudes of w_x,
  w_y and beta (the fit's, a_c = c v_c for the eigenvector v, beta_dot = s beta):
  z = -(J* s^2 + J Omega^2) - (J' s a_x + J Omega a_y) / a_beta.
  It needs the hinge angle; with Eqs. 7-8 it is the same z when the geometry is right, so the two
  together check the model as well as measure the hinge.

Vectorised: s, the amplitudes and Omega broadcast. SI units (N m/rad, N m s/rad, rad/s).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from nutmon.sim.analysis.exact import linear_matrices
from nutmon.sim.model.spacecraft import MassProperties

__all__ = [
    "hinge_amplitude_from_rates",
    "hinge_from_impedance",
    "impedance_from_eigenvalue",
    "impedance_from_mode",
]


def impedance_from_eigenvalue(mp: MassProperties, Omega: ArrayLike, s: ArrayLike) -> np.ndarray:
    """z = K + b s (N m/rad) of the hinge for which s (1/s, complex) is an eigenvalue of Eqs. 7-9 at
    spin rate Omega (rad/s): -d0(s)/D(s), d0 the characteristic determinant without the hinge's spring
    and damper, D its derivative in z (the K cofactor). nan where D vanishes (the hinge does not move in
    that mode: nothing to identify)."""
    s = np.asarray(s, dtype=complex)
    Om = np.broadcast_to(np.asarray(Omega, dtype=float), np.broadcast_shapes(s.shape, np.shape(Omega)))
    s = np.broadcast_to(s, Om.shape)
    M, S0 = linear_matrices(mp, 0.0, 0.0, Om)
    _, S1 = linear_matrices(mp, 1.0, 0.0, Om)
    sM = s[..., None, None] * M
    d0 = np.linalg.det(sM - S0)
    D = np.linalg.det(sM - S1) - d0  # det is affine in K: its K = 1 value less d0 is the cofactor
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(np.abs(D) > 0, -d0 / np.where(D == 0, 1.0, D), np.nan + 0j)


def impedance_from_mode(
    mp: MassProperties, Omega: ArrayLike, s: ArrayLike, a_x: ArrayLike, a_y: ArrayLike, a_beta: ArrayLike
) -> np.ndarray:
    """z = K + b s (N m/rad) from Eq. 9 at the mode s (1/s): J* s^2 beta + J' s w_x = -J Omega w_y
    - (K + J Omega^2) beta - b s beta with the mode's complex amplitudes a_x, a_y (rad/s) and a_beta
    (rad) (any common factor). nan where a_beta is 0 (the hinge does not move)."""
    s = np.asarray(s, dtype=complex)
    Om = np.asarray(Omega, dtype=float)
    a_x, a_y, a_beta = (np.asarray(a, dtype=complex) for a in (a_x, a_y, a_beta))
    with np.errstate(divide="ignore", invalid="ignore"):
        z = -(mp.Js * s**2 + mp.J * Om**2) - (mp.Jp * s * a_x + mp.J * Om * a_y) / a_beta  # Eq. 9
    return np.where(a_beta != 0, z, np.nan + 0j)


def hinge_amplitude_from_rates(
    mp: MassProperties, Omega: float, s: complex, a_x: complex, a_y: complex, K: float, b: float
) -> complex:
    """The hinge angle's complex amplitude (rad) in the mode s (1/s) whose rate amplitudes are a_x, a_y
    (rad/s), for a hinge K (N m/rad), b (N m s/rad) at spin rate Omega (rad/s), from Eq. 9:
    beta (J* s^2 + b s + K + J Omega^2) = -J' s w_x - J Omega w_y. What the gyros alone say of the
    hinge's motion (telemetry without a hinge channel)."""
    return -(mp.Jp * s * a_x + mp.J * Omega * a_y) / (mp.Js * s**2 + b * s + K + mp.J * Omega**2)  # Eq. 9


def hinge_from_impedance(s: ArrayLike, z: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """(K N m/rad, b N m s/rad) from z = K + b s at s (1/s): b = Im z / Im s, K = Re z - b Re s. nan where
    Im s = 0 (a real root: z's two parts are one equation, K and b are not separable)."""
    s = np.asarray(s, dtype=complex)
    z = np.asarray(z, dtype=complex)
    with np.errstate(divide="ignore", invalid="ignore"):
        b = np.where(s.imag != 0, z.imag / np.where(s.imag == 0, 1.0, s.imag), np.nan)
    return z.real - b * s.real, b
