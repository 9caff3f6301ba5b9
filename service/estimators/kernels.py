"""The estimators' compiled kernels (numba, cached in `__pycache__`): the loops over a window or a ring
of blocks that numpy would run as many small calls. Each belongs to one fit (`damped`, `real_mode`,
`harmonic`), whose docstring says the model; here is only the arithmetic, in plain loops (numba
compiles those in a second; matrix products of every layout took half a minute).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = [
    "COLLINEAR",
    "MIN_RELATIVE_DET",
    "NON_FINITE",
    "OK",
    "R_ACC",
    "R_ALPHA",
    "R_B",
    "R_COUNT",
    "R_FIRST",
    "R_FLOATS",
    "R_G",
    "R_LAM",
    "R_N",
    "R_TO",
    "R_UPDATES",
    "R_VALID",
    "R_YO",
    "eigen_range",
    "inflation",
    "orthonormalise",
    "projection_kernel",
    "real_mode_kernel",
    "real_mode_result",
    "real_rate_steps",
    "ring_push",
    "ring_rebuild",
    "ring_solve",
    "ring_update",
    "scaled_condition_ok",
    "spd_inverse",
]


@njit(cache=True)
def inflation(lag: float, squares: float) -> float:
    """`correlation_inflation` from the residuals' sums: of lag-1 products and of squares (compiled:
    the divergence kernel calls it too)."""
    rho = min(max(lag / squares, 0.0), 0.999) if squares > 0 else 0.0
    return (1.0 + rho) / (1.0 - rho)


OK, COLLINEAR, NON_FINITE = 0, 1, 2


@njit(cache=True)
def scaled_condition_ok(X: np.ndarray, scale_from: np.ndarray, max_cond: float) -> tuple[bool, np.ndarray]:
    """(whether X, symmetric, scaled by d = 1/sqrt(diag scale_from) on both sides is positive definite
    with a condition number below max_cond; d)."""
    q = X.shape[0]
    d = np.empty(q)
    for i in range(q):
        if not scale_from[i, i] > 0.0:
            return False, d
        d[i] = 1.0 / math.sqrt(scale_from[i, i])
    Xs = np.empty((q, q))
    for i in range(q):
        for j in range(q):
            Xs[i, j] = X[i, j] * d[i] * d[j]
    lo, hi = eigen_range(Xs)
    return bool(lo > 0.0 and hi < max_cond * lo), d


@njit(cache=True)
def eigen_range(X: np.ndarray) -> tuple[float, float]:
    """(smallest, largest) eigenvalue of a small symmetric matrix, by cyclic Jacobi rotations (accurate
    to rounding of its norm; a few sweeps at 2 x 2 to 4 x 4). X is overwritten."""
    q = X.shape[0]
    for _ in range(50):
        off = 0.0
        norm = 0.0
        for i in range(q):
            norm += X[i, i] * X[i, i]
            for j in range(i + 1, q):
                off += X[i, j] * X[i, j]
        if not off > 1e-32 * (norm + 2.0 * off):  # also ends on a nan
            break
        for i in range(q - 1):
            for j in range(i + 1, q):
                if X[i, j] == 0.0:
                    continue
                theta = (X[j, j] - X[i, i]) / (2.0 * X[i, j])
                t = math.copysign(1.0, theta) / (abs(theta) + math.sqrt(theta * theta + 1.0))
                c = 1.0 / math.sqrt(t * t + 1.0)
                sn = t * c
                for r in range(q):  # columns i, j
                    xi, xj = X[r, i], X[r, j]
                    X[r, i], X[r, j] = c * xi - sn * xj, sn * xi + c * xj
                for r in range(q):  # rows i, j
                    xi, xj = X[i, r], X[j, r]
                    X[i, r], X[j, r] = c * xi - sn * xj, sn * xi + c * xj
    lo, hi = X[0, 0], X[0, 0]
    for i in range(1, q):
        lo, hi = min(lo, X[i, i]), max(hi, X[i, i])
    return lo, hi


@njit(cache=True)
def spd_inverse(X: np.ndarray) -> np.ndarray:
    """The inverse of a small symmetric positive definite (and well conditioned) matrix, by Cholesky:
    X = L L^T, X^-1 = L^-T L^-1."""
    q = X.shape[0]
    L = np.zeros((q, q))
    for j in range(q):
        v = X[j, j]
        for r in range(j):
            v -= L[j, r] * L[j, r]
        L[j, j] = math.sqrt(v)
        for i in range(j + 1, q):
            v = X[i, j]
            for r in range(j):
                v -= L[i, r] * L[j, r]
            L[i, j] = v / L[j, j]
    Li = np.zeros((q, q))  # L^-1, lower triangular
    for j in range(q):
        Li[j, j] = 1.0 / L[j, j]
        for i in range(j + 1, q):
            v = 0.0
            for r in range(j, i):
                v -= L[i, r] * Li[r, j]
            Li[i, j] = v / L[i, i]
    inv = np.zeros((q, q))
    for i in range(q):
        for j in range(i, q):
            v = 0.0
            for r in range(j, q):
                v += Li[r, i] * Li[r, j]
            inv[i, j] = v
            inv[j, i] = v
    return inv


@njit(cache=True)
def _design(tt, alpha, lam, rate, has_rate, p, k):
    """The window's basis V = [B, E]: B = [1, e cos, -e sin(, e^(rate t))], E = (tt e cos, tt e sin(,
    tt e^(rate t))), e = e^(-alpha t): every derivative of the model is a combination of E's columns."""
    n = len(tt)
    V = np.empty((n, p + k))
    for i in range(n):
        t = tt[i]
        e = math.exp(-alpha * t)
        c = e * math.cos(lam * t)
        s = e * math.sin(lam * t)
        V[i, 0] = 1.0
        V[i, 1] = c
        V[i, 2] = -s
        V[i, p] = t * c
        V[i, p + 1] = t * s
        if has_rate:
            er = math.exp(rate * t)
            V[i, 3] = er
            V[i, p + 2] = t * er
    return V


@njit(cache=True)
def _linear_solution(G, VY, dg, p, m):
    """G^-1 (from its unit-diagonal scaling by dg) and the linear parameters lin = G^-1 B^T Y (p, m):
    G is well conditioned, so the normal equations lose at most ~1e-12 relative (no QR of B)."""
    Gs = np.empty((p, p))
    for a in range(p):
        for b in range(p):
            Gs[a, b] = G[a, b] * dg[a] * dg[b]
    Ginv = spd_inverse(Gs)
    for a in range(p):
        for b in range(p):
            Ginv[a, b] *= dg[a] * dg[b]
    lin = np.zeros((p, m))
    for a in range(p):
        for ch in range(m):
            v = 0.0
            for b in range(p):
                v += Ginv[a, b] * VY[b, ch]
            lin[a, ch] = v
    return Ginv, lin


@njit(cache=True)
def _residuals(Y, V, lin, w, p):
    """The residuals R (n, m), their squares per channel, the weighted RSS and the weighted lag-1 sum."""
    n, m = Y.shape
    R = np.zeros((n, m))
    ss = np.zeros(m)
    lag = 0.0
    for i in range(n):
        for ch in range(m):
            r = Y[i, ch]
            for a in range(p):
                r -= V[i, a] * lin[a, ch]
            R[i, ch] = r
            ss[ch] += r * r
            if i > 0:
                lag += w[ch] * r * R[i - 1, ch]
    rss = 0.0
    for ch in range(m):
        rss += w[ch] * ss[ch]
    return R, ss, rss, lag


@njit(cache=True)
def _schur(lin, VV, VR, Ginv, w, p, k, has_rate):
    """A = sum_c w_c D_c^T D_c, the Schur complement S (before A is added), g = J^T r on the nonlinear
    parameters, and D_c^T B (m, k, p). Per channel C_c (k, k) holds the derivatives' coefficients on E:
    d/d alpha = -ar (tt e cos) + ai (tt e sin), d/d lam = -ai (tt e cos) - ar (tt e sin)(, d/d rate);
    D_c^T B = C_c^T E^T B, D_c^T D_c = C_c^T E^T E C_c, D_c^T R_c = C_c^T E^T R_c."""
    m = lin.shape[1]
    DB = np.zeros((m, k, p))
    A = np.zeros((k, k))
    S = np.zeros((k, k))
    g = np.zeros(k)
    C = np.zeros((k, k))
    EEC = np.zeros((k, k))
    GBR = np.zeros(p)
    for ch in range(m):
        ar, ai = lin[1, ch], lin[2, ch]
        C[0, 0], C[1, 0], C[0, 1], C[1, 1] = -ar, ai, -ai, -ar
        if has_rate:
            C[2, 2] = lin[3, ch]
        for j in range(k):
            for b in range(p):
                v = 0.0
                for i in range(k):
                    v += C[i, j] * VV[p + i, b]
                DB[ch, j, b] = v
            for jj in range(k):
                v = 0.0
                for i in range(k):
                    v += VV[p + j, p + i] * C[i, jj]
                EEC[j, jj] = v
        for j in range(k):
            for jj in range(k):
                v = 0.0
                for i in range(k):
                    v += C[i, j] * EEC[i, jj]
                A[j, jj] += w[ch] * v
                # D_c^T B G^-1 B^T D_c
                v = 0.0
                for a in range(p):
                    for b in range(p):
                        v += DB[ch, j, a] * Ginv[a, b] * DB[ch, jj, b]
                S[j, jj] -= w[ch] * v
        for a in range(p):
            v = 0.0
            for b in range(p):
                v += Ginv[a, b] * VR[b, ch]
            GBR[a] = v
        for j in range(k):
            v = 0.0
            for i in range(k):
                v += C[i, j] * VR[p + i, ch]
            for a in range(p):
                v -= DB[ch, j, a] * GBR[a]
            g[j] += w[ch] * v  # D_c^T R_c, less its part along B
    return A, S, g, DB


@njit(cache=True)
def _step_terms(Sinv, g, DB, Ginv, k, p):
    """What a Gauss-Newton step and the covariance take from S^-1: the step S^-1 g, diag S^-1, and per
    channel GD S^-1 GD^T with GD = row 0 of G^-1 (D_c^T B)^T (the dc variance's second term)."""
    m = DB.shape[0]
    step = np.zeros(k)
    sdiag = np.zeros(k)
    dcq = np.zeros(m)
    for j in range(k):
        sdiag[j] = Sinv[j, j]
        for jj in range(k):
            step[j] += Sinv[j, jj] * g[jj]
    gd = np.zeros(k)
    for ch in range(m):
        for j in range(k):
            v = 0.0
            for b in range(p):
                v += DB[ch, j, b] * Ginv[0, b]
            gd[j] = v
        v = 0.0
        for j in range(k):
            for jj in range(k):
                v += gd[j] * Sinv[j, jj] * gd[jj]
        dcq[ch] = v
    return step, sdiag, dcq


@njit(cache=True)
def projection_kernel(tt, Y, w, alpha, lam, rate, has_rate, max_cond):
    """`damped.project`'s algebra, compiled: every derivative of the model is a combination of the same
    k columns E (`_design`), with the amplitudes as coefficients, so the window's work is the basis
    V = [B, E], the products V^T V, V^T Y and V^T R (BLAS) and the residuals R with their squares and
    lag-1 products, and everything else is algebra on (p + k)-square matrices, in plain loops. Returns
    (status, lin (p, m), R (n, m), S (k, k), g (k,), G (p, p), A (k, k), G^-1, DB (m, k, p), rss,
    S well conditioned, S^-1, sum R_c^2 (m,), sum_c w_c sum R R_lag1, the step S^-1 g, diag S^-1, and
    the dc variances' second terms (m,))."""
    n, m = Y.shape
    p = 4 if has_rate else 3
    k = 3 if has_rate else 2
    V = _design(tt, alpha, lam, rate, has_rate, p, k)
    Vt = V.T  # the products over the window are BLAS's (faster than loops at long windows)
    VV = Vt @ V
    VY = Vt @ Y
    G = VV[:p, :p].copy()
    empty_k = np.zeros((k, k))
    ok, dg = scaled_condition_ok(G, G, max_cond)
    if not ok:
        zk = np.zeros(k)
        lin, R, DB, ss = np.zeros((p, m)), np.zeros((n, m)), np.zeros((m, k, p)), np.zeros(m)
        return COLLINEAR, lin, R, empty_k, zk, G, empty_k, G, DB, 0.0, False, empty_k, ss, 0.0, zk, zk, ss
    Ginv, lin = _linear_solution(G, VY, dg, p, m)
    R, ss, rss, lag = _residuals(Y, V, lin, w, p)
    VR = Vt @ R  # B^T R (zero in exact arithmetic, not quite when nearly collinear), E^T R
    A, S, g, DB = _schur(lin, VV, VR, Ginv, w, p, k, has_rate)
    total = rss
    for j in range(k):
        total += g[j]
        for jj in range(k):
            S[j, jj] += A[j, jj]
            total += S[j, jj]
    for a in range(p):
        for ch in range(m):
            total += lin[a, ch]
    if not math.isfinite(total):
        return NON_FINITE, lin, R, S, g, G, A, Ginv, DB, rss, False, empty_k, ss, lag, g, g, ss
    # the projected nonlinear directions far from collinear: S scaled by A's diagonal (how much of each
    # direction survives the projection off the linear basis)
    well, _ = scaled_condition_ok(S, A, max_cond)
    if not well:
        zk = np.zeros(k)
        return OK, lin, R, S, g, G, A, Ginv, DB, rss, False, empty_k, ss, lag, zk, zk, np.zeros(m)
    Sinv = spd_inverse(S)
    step, sdiag, dcq = _step_terms(Sinv, g, DB, Ginv, k, p)
    return OK, lin, R, S, g, G, A, Ginv, DB, rss, True, Sinv, ss, lag, step, sdiag, dcq


@njit(cache=True)
def real_rate_steps(
    tt: np.ndarray, Y: np.ndarray, fixed: np.ndarray, rate: float, span: float, iterations: int
) -> tuple[float, bool]:
    """`_real_mode`'s Gauss-Newton steps on the rate (1/s) from `rate`: (rate, False if the data
    cannot support it). fixed (n, f): the columns that do not depend on the rate, orthonormalised here
    (`orthonormalise`) so that each step is projections on the few block means."""
    n, m = Y.shape
    f = fixed.shape[1]
    ok, Q, _ = orthonormalise(fixed)
    if not ok:
        return rate, False

    def off_fixed(v: np.ndarray) -> np.ndarray:
        out = v.copy()
        for j in range(f):
            d = 0.0
            for r in range(n):
                d += Q[r, j] * v[r]
            for r in range(n):
                out[r] -= d * Q[r, j]
        return out

    Y_off = np.empty((n, m))
    for ch in range(m):
        Y_off[:, ch] = off_fixed(Y[:, ch].copy())
    e = np.empty(n)
    te = np.empty(n)
    a = np.empty(m)
    for _ in range(iterations):
        for r in range(n):
            e[r] = math.exp(rate * tt[r])
            te[r] = tt[r] * e[r]
        e_off = off_fixed(e)
        ee = 0.0
        for r in range(n):
            ee += e_off[r] * e_off[r]
        if not ee > 1e-300:
            return rate, False
        for ch in range(m):  # the amplitudes
            v = 0.0
            for r in range(n):
                v += e_off[r] * Y_off[r, ch]
            a[ch] = v / ee
        h = off_fixed(te)  # d(exponential)/d(rate) off the whole basis (Kaufman)
        eh = 0.0
        for r in range(n):
            eh += e_off[r] * h[r]
        hh = 0.0
        for r in range(n):
            h[r] -= e_off[r] * (eh / ee)
            hh += h[r] * h[r]
        aa = 0.0
        for ch in range(m):
            aa += a[ch] * a[ch]
        den = hh * aa  # sum of g*g for g = outer(h, a)
        if den <= 0.0:
            return rate, False
        hra = 0.0  # h^T R a, R = Y_off - e_off a^T
        rr = 0.0
        for r in range(n):
            for ch in range(m):
                res = Y_off[r, ch] - e_off[r] * a[ch]
                hra += h[r] * res * a[ch]
                rr += res * res
        step = max(min(hra / den, 1.0 / span), -1.0 / span)  # <= one e-fold per step
        rate += step
        # converged when the step is far inside the rate's own uncertainty
        s2 = rr / max(n * m - 1, 1)
        if step * step < 1e-6 * s2 / den or abs(step) < 1e-12 / span:
            break
    return rate, True


@njit(cache=True)
def real_mode_kernel(
    tt: np.ndarray,
    Y: np.ndarray,
    has_osc: bool,
    osc_alpha: float,
    osc_lam: float,
    rate: float,
    span: float,
    iterations: int,
) -> tuple[bool, float, float, np.ndarray, np.ndarray, np.ndarray]:
    """`_real_mode`'s work: (ok, rate 1/s, its variance, amplitudes a (m,), constants d (m,), residual
    rms (m,)); the basis [1, e^(rate t)(, e cos, e sin)], e = e^(-osc_alpha t), lambda osc_lam."""
    n, m = Y.shape
    f = 3 if has_osc else 1
    fixed = np.empty((n, f))  # the columns that do not depend on the rate: 1(, e cos, e sin)
    for r in range(n):
        fixed[r, 0] = 1.0
        if has_osc:
            env = math.exp(-osc_alpha * tt[r])
            fixed[r, 1] = env * math.cos(osc_lam * tt[r])
            fixed[r, 2] = env * math.sin(osc_lam * tt[r])
    empty = np.zeros(m)
    rate, ok = real_rate_steps(tt, Y, fixed, rate, span, iterations)
    if not ok or not math.isfinite(rate) or abs(rate) > 30.0 / span:
        return False, rate, math.inf, empty, empty, empty
    B = np.empty((n, f + 1))
    for r in range(n):
        B[r, 0] = 1.0
        B[r, 1] = math.exp(rate * tt[r])
        for j in range(1, f):
            B[r, j + 1] = fixed[r, j]
    ok, lin, R, den = real_mode_result(tt, Y, B)
    if not ok:
        return False, rate, math.inf, empty, empty, empty
    squares, lag = 0.0, 0.0
    sigma = np.zeros(m)
    for r in range(n):
        for ch in range(m):
            squares += R[r, ch] * R[r, ch]
            sigma[ch] += R[r, ch] * R[r, ch]
            if r > 0:
                lag += R[r, ch] * R[r - 1, ch]
    for ch in range(m):
        sigma[ch] = math.sqrt(sigma[ch] / n)
    s2 = squares / max(n * m - (1 + (f + 1) * m), 1)
    # the residuals' lag-1 correlation widens the variance
    var = s2 / den * inflation(lag, squares) if den > 0 else math.inf
    return True, rate, var, lin[1].copy(), lin[0].copy(), sigma


@njit(cache=True)
def orthonormalise(B: np.ndarray) -> tuple[bool, np.ndarray, np.ndarray]:
    """B = Q T with Q's columns orthonormal, T upper triangular: modified Gram-Schmidt, repeated once
    (twice is orthogonal to rounding). (False, ...) if a column is in the span of those before it."""
    n, p = B.shape
    Q = B.copy()
    T = np.eye(p)
    for _ in range(2):
        step = np.zeros((p, p))
        for j in range(p):
            for i in range(j):
                d = 0.0
                for r in range(n):
                    d += Q[r, i] * Q[r, j]
                step[i, j] = d
                for r in range(n):
                    Q[r, j] -= d * Q[r, i]
            norm = 0.0
            for r in range(n):
                norm += Q[r, j] * Q[r, j]
            norm = math.sqrt(norm)
            if not norm > 0.0:
                return False, Q, T
            step[j, j] = norm
            for r in range(n):
                Q[r, j] /= norm
        T = step @ T
    return True, Q, T


@njit(cache=True)
def real_mode_result(
    tt: np.ndarray, Y: np.ndarray, B: np.ndarray
) -> tuple[bool, np.ndarray, np.ndarray, float]:
    """The least squares of Y (n, m) on the basis B = [1, e^(rate t)(, e cos, e sin)] (n, p):
    (ok, coefficients (p, m), residuals (n, m), sum g^2 for the rate's variance, g the derivative by
    the rate off the basis)."""
    n, m = Y.shape
    p = B.shape[1]
    ok, Q, T = orthonormalise(B)
    lin = np.zeros((p, m))
    R = Y.copy()
    if not ok:
        return False, lin, R, 0.0
    QtY = Q.T @ Y
    for ch in range(m):  # T lin = Q^T Y, back substitution
        for i in range(p - 1, -1, -1):
            v = QtY[i, ch]
            for j in range(i + 1, p):
                v -= T[i, j] * lin[j, ch]
            lin[i, ch] = v / T[i, i]
    R -= B @ lin
    g = np.empty((n, m))
    for r in range(n):
        for ch in range(m):
            g[r, ch] = tt[r] * B[r, 1] * lin[1, ch]
    g -= Q @ (Q.T @ g)
    return True, lin, R, float(np.sum(g * g))


# a 3 x 3 normal matrix whose determinant, relative to its diagonal's product, is below this is treated
# as singular (a condition number of order 1e12 or worse): its adjugate would be rounding
MIN_RELATIVE_DET = 1e-12


# RecentCycles' state: integers and floats in two small arrays (one compiled call a sample or an estimate;
# a Python object per field would be a numpy scalar read each)
R_FIRST, R_N, R_COUNT, R_VALID, R_UPDATES = range(5)  # ring start, blocks held, samples averaged, ...


R_ACC = 0  # floats 0-3: the block being averaged (sums of t and the 3 channels)


R_G = 4  # 4-9: n, sum c, sum q, sum c^2, sum q^2, sum c q (c - i q = e^(s (t - t_o)))


R_B = 10  # 10-21: per channel sum y, y c, y q, y^2 (y offset by y_o)


R_TO, R_LAM, R_ALPHA, R_YO = 22, 23, 24, 25  # 22 t_o, 23 lam, 24 alpha, 25-27 y_o


R_FLOATS = 28


@njit(cache=True)
def ring_update(fs: np.ndarray, t: float, y: np.ndarray, sign: float) -> None:
    """Add (sign 1) or remove (-1) one block (t s, y (3,)) from the harmonic sums."""
    dt = t - fs[R_TO]
    e = math.exp(-fs[R_ALPHA] * dt)
    c = e * math.cos(fs[R_LAM] * dt)
    q = -e * math.sin(fs[R_LAM] * dt)
    fs[R_G] += sign
    fs[R_G + 1] += sign * c
    fs[R_G + 2] += sign * q
    fs[R_G + 3] += sign * c * c
    fs[R_G + 4] += sign * q * q
    fs[R_G + 5] += sign * c * q
    for ch in range(3):
        d = y[ch] - fs[R_YO + ch]
        b = R_B + 4 * ch
        fs[b] += sign * d
        fs[b + 1] += sign * d * c
        fs[b + 2] += sign * d * q
        fs[b + 3] += sign * d * d


@njit(cache=True)
def ring_push(
    ring_t: np.ndarray,
    ring_y: np.ndarray,
    ints: np.ndarray,
    fs: np.ndarray,
    t: float,
    y0: float,
    y1: float,
    y2: float,
    length: int,
    span: float,
) -> float:
    """One sample into `RecentCycles`: averaged into blocks of `length` samples; a completed block goes
    into the ring (the oldest out when it is full: the sums lose track) and the sums, and blocks older
    than `span` s before it leave both (two stay). Returns the blocks' time span (s) when the sample
    completed a block, else -1."""
    fs[R_ACC] += t
    fs[R_ACC + 1] += y0
    fs[R_ACC + 2] += y1
    fs[R_ACC + 3] += y2
    ints[R_COUNT] += 1
    if ints[R_COUNT] < length:
        return -1.0
    cnt = ints[R_COUNT]
    cap = len(ring_t)
    first, n = ints[R_FIRST], ints[R_N]
    i = (first + n) % cap
    if n < cap:
        n += 1
    else:
        first = (first + 1) % cap
        ints[R_VALID] = 0  # the ring overwrote a block the sums still hold
    bt = fs[R_ACC] / cnt
    ring_t[i] = bt
    for ch in range(3):
        ring_y[i, ch] = fs[R_ACC + 1 + ch] / cnt
        fs[R_ACC + 1 + ch] = 0.0
    fs[R_ACC] = 0.0
    ints[R_COUNT] = 0
    if ints[R_VALID]:
        ring_update(fs, bt, ring_y[i], 1.0)
        ints[R_UPDATES] += 1
    cutoff = bt - span
    while n > 2 and ring_t[first] < cutoff:
        if ints[R_VALID]:
            ring_update(fs, ring_t[first], ring_y[first], -1.0)
        first = (first + 1) % cap
        n -= 1
    ints[R_FIRST], ints[R_N] = first, n
    return ring_t[(first + n - 1) % cap] - ring_t[first]


@njit(cache=True)
def ring_rebuild(ring_t: np.ndarray, ring_y: np.ndarray, ints: np.ndarray, fs: np.ndarray) -> None:
    """The sums over the blocks held, from the newest block, at fs's (lam, alpha)."""
    cap = len(ring_t)
    first, n = ints[R_FIRST], ints[R_N]
    newest = (first + n - 1) % cap
    fs[R_TO] = ring_t[newest]
    for ch in range(3):
        fs[R_YO + ch] = ring_y[newest, ch]
    fs[R_G : R_B + 12] = 0.0
    for j in range(n):
        i = (first + j) % cap
        ring_update(fs, ring_t[i], ring_y[i], 1.0)
    ints[R_VALID] = 1
    ints[R_UPDATES] = 0


@njit(cache=True)
def ring_solve(ring_t: np.ndarray, ints: np.ndarray, fs: np.ndarray, out: np.ndarray) -> bool:
    """`harmonic_fit` from the sums into out (12,): dc (3), amplitude at the newest block (re, im) x 3,
    residual rms (3); False when the normal equations are numerically singular."""
    n, sc, sq, scc, sqq, scq = fs[R_G : R_G + 6]
    # the adjugate of [[n, sc, sq], [sc, scc, scq], [sq, scq, sqq]]
    ca, cb, cc = scc * sqq - scq * scq, sq * scq - sc * sqq, sc * scq - sq * scc
    det = n * ca + sc * cb + sq * cc
    if not (math.isfinite(det) and det > MIN_RELATIVE_DET * abs(n * scc * sqq)):
        return False
    cd, ce, cf = n * sqq - sq * sq, sc * sq - n * scq, n * scc - sc * sc
    newest = (ints[R_FIRST] + ints[R_N] - 1) % len(ring_t)
    dt = ring_t[newest] - fs[R_TO]  # the amplitude from t_o to the newest block
    e = math.exp(-fs[R_ALPHA] * dt)
    shift_re, shift_im = e * math.cos(fs[R_LAM] * dt), e * math.sin(fs[R_LAM] * dt)
    for ch in range(3):
        b = R_B + 4 * ch
        b0, b1, b2, yy = fs[b], fs[b + 1], fs[b + 2], fs[b + 3]
        x0 = (ca * b0 + cb * b1 + cc * b2) / det
        x1 = (cb * b0 + cd * b1 + ce * b2) / det
        x2 = (cc * b0 + ce * b1 + cf * b2) / det
        out[ch] = x0 + fs[R_YO + ch]
        out[3 + 2 * ch] = x1 * shift_re - x2 * shift_im
        out[4 + 2 * ch] = x1 * shift_im + x2 * shift_re
        out[9 + ch] = math.sqrt(max(yy - (x0 * b0 + x1 * b1 + x2 * b2), 0.0) / n)
    return True
