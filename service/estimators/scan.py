"""The frequency scan: the damped sinusoid (plus a constant) that fits best over a grid of frequencies,
a start for the damped-mode fit when it has lost the nutation.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "profile_scan",
    "profile_scan_each",
]


def profile_scan(tb: np.ndarray, gyro: np.ndarray, alpha0: float, lams: np.ndarray, default: float) -> float:
    """The frequency of `lams` (rad/s) whose damped sinusoid plus constant fits `gyro` best (least RSS),
    `default` if none fits: a start for `fit_damped_mode` when its frequency is lost.

    Every candidate's least squares comes from its 3 x 3 normal equations, whose sums are
    sum e^(i lam t) (e, e y_c) and sum e^(2 i lam t) e^2 (e = e^(-alpha0 t)): complex matrix products over
    blocks of 64 frequencies, not a solve per frequency (a solve per frequency over a long window
    stalled the loop)."""
    if len(lams) == 0:
        return default
    tt = tb - tb[-1]
    e = np.exp(-alpha0 * tt)
    V = np.column_stack([e, gyro * e[:, None]])  # (n, 1 + m)
    e2 = e * e
    sum_e2, yy = float(np.sum(e2)), np.sum(gyro * gyro, axis=0)
    s1 = np.empty((len(lams), V.shape[1]), dtype=complex)  # sum e^(i lam t) V
    s2 = np.empty(len(lams), dtype=complex)  # sum e^(2 i lam t) e^2
    step = np.diff(lams)
    uniform = len(lams) > 1 and bool(np.allclose(step, step[0], rtol=1e-9, atol=0.0))
    # on a uniform grid a block's e^(i lam t) are e^(i lam_0 t) times one fixed block of e^(i k dlam t):
    # a product, where an exponential per entry costs many times more
    shifts = np.exp(1j * np.outer(np.arange(_SCAN_BLOCK) * step[0], tt)) if uniform else None
    for start in range(0, len(lams), _SCAN_BLOCK):
        block = lams[start : start + _SCAN_BLOCK]
        if shifts is not None:
            Z = shifts[: len(block)] * np.exp(1j * block[0] * tt)[None, :]
        else:
            Z = np.exp(1j * np.outer(block, tt))
        s1[start : start + len(Z)] = Z @ V
        s2[start : start + len(Z)] = (Z * Z) @ e2
    c, sn = s1[:, 0].real, s1[:, 0].imag  # sum e cos, sum e sin
    G = np.empty((len(lams), 3, 3))
    G[:, 0, 0] = len(tt)
    G[:, 0, 1] = G[:, 1, 0] = c
    G[:, 0, 2] = G[:, 2, 0] = sn
    G[:, 1, 1] = (sum_e2 + s2.real) / 2.0  # sum e^2 cos^2
    G[:, 2, 2] = (sum_e2 - s2.real) / 2.0  # sum e^2 sin^2
    G[:, 1, 2] = G[:, 2, 1] = s2.imag / 2.0  # sum e^2 cos sin
    rhs = np.empty((len(lams), 3, gyro.shape[1]))
    rhs[:, 0, :] = np.sum(gyro, axis=0)[None, :]
    rhs[:, 1, :] = s1[:, 1:].real
    rhs[:, 2, :] = s1[:, 1:].imag
    # a candidate whose basis is (nearly) singular (no oscillation over the span: a frequency near 0) has
    # normal equations that cannot be trusted: its RSS comes from its own least squares instead
    d = np.sqrt(np.abs(np.einsum("ljj->lj", G))) + 1e-300
    eig = np.linalg.eigvalsh(G / d[:, :, None] / d[:, None, :])
    singular = ~(eig[:, 0] > _SCAN_MAX_COND_INV * eig[:, -1])
    G[singular] = np.eye(3)  # solved below, one at a time
    coef = np.linalg.solve(G, rhs)
    rss = np.sum(yy[None, :] - np.sum(coef * rhs, axis=1), axis=1)
    for i in np.flatnonzero(singular):
        rss[i] = _scan_rss(tt, gyro, alpha0, float(lams[i]))
    rss[~np.isfinite(rss)] = np.inf
    best = int(np.argmin(rss))
    return float(lams[best]) if math.isfinite(rss[best]) else default


_SCAN_BLOCK = 64  # frequencies per block of the profile scan (a 64 x n complex matrix)


_SCAN_MAX_COND_INV = 1e-8  # a candidate's scaled normal matrix worse conditioned than 1e8: singular


def _scan_rss(tt: np.ndarray, gyro: np.ndarray, alpha0: float, lam: float) -> float:
    """One profile-scan candidate's residual sum of squares, by SVD (minimum norm if singular)."""
    B = (
        np.column_stack([np.ones(len(tt)), np.cos(lam * tt), np.sin(lam * tt)])
        * np.exp(-alpha0 * tt)[:, None]
    )
    B[:, 0] = 1.0
    coef, *_ = np.linalg.lstsq(B, gyro, rcond=None)
    return float(np.sum((gyro - B @ coef) ** 2))


def profile_scan_each(
    tt: np.ndarray, gyro: np.ndarray, alpha0: float, lams: np.ndarray, default: float
) -> float:
    """`profile_scan` one frequency at a time, by SVD: the reference the batched scan is tested against."""
    best, best_lam = math.inf, default
    for lam in lams:
        rss = _scan_rss(tt, gyro, alpha0, float(lam))
        if rss < best:
            best, best_lam = rss, lam
    return best_lam
