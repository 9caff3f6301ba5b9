"""The paper's linear model (Eqs. 3-5) propagated exactly, and its wobble/nutation split (Eq. 6).

State x = [w_x, w_y, beta, beta_dot] at constant spin Omega; inputs T = [T_x, T_y, T_beta] (N m).
M x' = S x + B T with M and S of Eqs. 7-9 (`nutmon.sim.analysis.exact.linear_matrices`). Over a sample step h
with constant inputs the solution is exact: x(t + h) = Phi x(t) + Gamma T with
[[Phi, Gamma], [0, I]] = expm([[F, G], [0, 0]] h), F = M^-1 S, G = M^-1 B. A run of n samples with
constant inputs is evaluated in closed form from the eigen-decomposition of Phi (no Python loop).

Lockout holds beta: beta_dot = 0 and Eq. 5 drops out (the hinge carries the torque).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from nutmon.sim.analysis import theory
from nutmon.sim.analysis.exact import linear_matrices
from nutmon.sim.model.spacecraft import MassProperties

__all__ = ["LinearStepper", "angular_momentum_eq19", "continuous_system", "discretize", "wobble_split"]

_INPUT_MAP = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 0], [0, 0, 1.0]])  # rows of Eqs. 3, 4, -, 5
_MAX_CONDITION = 1e8  # above this the eigenvectors of Phi are too close to parallel: step instead


def continuous_system(
    mp: MassProperties, K: float, b: float, Omega: float, locked: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """(F, G) of x' = F x + G T for Eqs. 3-5 (4x4, 4x3), or for the locked hinge."""
    if locked:
        F = np.zeros((4, 4))
        F[0, 1] = -(mp.C - mp.B) * Omega / mp.A  # Eq. 3 with beta_dot = beta_ddot = 0
        F[0, 2] = -mp.J * Omega**2 / mp.A
        F[1, 0] = -(mp.A - mp.C) * Omega / mp.B  # Eq. 4
        G = np.zeros((4, 3))
        G[0, 0] = 1.0 / mp.A
        G[1, 1] = 1.0 / mp.B
        return F, G
    M, S = linear_matrices(mp, K, b, Omega)
    return np.linalg.solve(M, S), np.linalg.solve(M, _INPUT_MAP)


def discretize(F: np.ndarray, G: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation over h seconds: (Phi, Gamma)."""
    n, m = G.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n] = F
    block[:n, n:] = G
    E = expm(block * h)
    return E[:n, :n], E[:n, n:]


@dataclass(frozen=True)
class LinearStepper:
    """Exact sample-to-sample propagator of the linear model for one set of constant parameters."""

    Phi: np.ndarray
    Gamma: np.ndarray
    h: float

    @classmethod
    def build(
        cls, mp: MassProperties, K: float, b: float, Omega: float, h: float, locked: bool = False
    ) -> LinearStepper:
        return cls(*discretize(*continuous_system(mp, K, b, Omega, locked), h), h)

    def run(self, x0: np.ndarray, T: np.ndarray, n: int) -> np.ndarray:
        """States after 1..n steps with constant input T, shape (n, 4)."""
        return self.run_strided(x0, T, 1, 1, n)

    def run_strided(self, x0: np.ndarray, T: np.ndarray, first: int, stride: int, count: int) -> np.ndarray:
        """States after first, first + stride, ... (count of them) steps with constant input T, (count, 4).

        From the eigen-decomposition of Phi: x_k = V diag(w^k) V^-1 (x0 - x_ss) + x_ss, the powers
        built by a running product (no Python loop); plain stepping where Phi is defective or has
        an eigenvalue 1 (lockout, undamped hinge)."""
        x0 = np.asarray(x0, dtype=float)
        forced = self.Gamma @ np.asarray(T, dtype=float)
        if count <= 0:
            return np.empty((0, 4))
        w, V = np.linalg.eig(self.Phi)
        if np.linalg.cond(V) < _MAX_CONDITION and np.all(np.abs(w - 1.0) > 1e-12):
            x_ss = np.linalg.solve(np.eye(4) - self.Phi, forced)
            c = np.linalg.solve(V, (x0 - x_ss).astype(complex))
            factors = np.empty((count, 4), dtype=complex)
            factors[0] = w**first
            factors[1:] = w**stride
            powers = np.cumprod(factors, axis=0)
            return ((powers * c) @ V.T).real + x_ss
        out = np.empty((count, 4))
        x = x0
        steps = first + stride * (count - 1)
        k = 0
        for i in range(1, steps + 1):
            x = self.Phi @ x + forced
            if i >= first and (i - first) % stride == 0:
                out[k] = x
                k += 1
        return out


def wobble_split(
    mp: MassProperties, K: float, Omega: float, x: np.ndarray, T: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Split states (..., 4) into the wobble part (DC of Eq. 6 for constant torques T) and the nutation
    part (the rest, which obeys Eqs. 7-9)."""
    w_xw, w_yw, beta_w = theory.wobble_dc(mp, K, Omega, *np.asarray(T, dtype=float))
    wobble = np.array([float(w_xw), float(w_yw), float(beta_w), 0.0])
    return np.broadcast_to(wobble, np.shape(x)), np.asarray(x) - wobble


def angular_momentum_eq19(mp: MassProperties, x: np.ndarray, Omega: float) -> np.ndarray:
    """H in body 1 axes from Eq. 19 to first order: [A w_x + J' beta_dot, B w_y - J beta Omega, C Omega]."""
    x = np.asarray(x)
    return np.stack(
        [
            mp.A * x[..., 0] + mp.Jp * x[..., 3],
            mp.B * x[..., 1] - mp.J * x[..., 2] * Omega,
            np.full(x.shape[:-1], mp.C * Omega),
        ],
        axis=-1,
    )
