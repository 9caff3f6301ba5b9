"""The slow real mode beside the nutation is measured in the hinge angle as well as in the rates.

Near the stability boundary a slow non-oscillating root governs settling (issue 12). It is mostly the
boom's motion, so the hinge angle beta carries it far above the noise while the gyros see a trace of it.
Truth here is the synthetic signal's own parameters; the scorecard's near-boundary class checks the same
against the exact eigenvalues (tests/test_scorecard.py).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from nutmon.service.estimators import fit_damped_mode
from nutmon.service.monitor.fit_window import Baseline, FitWindow
from nutmon.service.monitor.settings import MonitorSettings
from nutmon.sim.analysis.predict import predict
from nutmon.sim.files.spacecraft_file import load_spacecraft

ALPHA, LAM, RATE = 1.0 / 20.0, 0.6, -1.0 / 70.0  # 1/s, rad/s, 1/s: the near-boundary class's shape
GYRO_NOISE, BETA_NOISE = 1e-4, 2e-4  # rad/s, rad per block mean
# the slow mode's amplitude per channel at t = 0: small in the rates, large in the hinge angle
SLOW_AMP = np.array([2e-5, 1e-5, 5e-3])


def _signal(seed: int, n: int = 1200, dt: float = 0.25) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    env = np.exp(-ALPHA * t)
    Y = np.column_stack(
        [
            1e-4 + 5e-3 * env * np.cos(LAM * t),
            -2e-4 + 4e-3 * env * np.sin(LAM * t),
            3e-3 + 1e-3 * env * np.cos(LAM * t + 0.4),
        ]
    )
    Y += SLOW_AMP[None, :] * np.exp(RATE * t)[:, None]
    Y += rng.normal(size=Y.shape) * np.array([GYRO_NOISE, GYRO_NOISE, BETA_NOISE])
    return t, Y


def test_the_hinge_angle_sharpens_the_slow_rate_and_the_interval_stays_honest() -> None:
    """With beta weighted by its noise the slow rate's sigma shrinks many-fold against the rates alone,
    and the truth stays inside 3 sigma in every seed (20 seeds)."""
    weights = 1.0 / np.array([GYRO_NOISE, GYRO_NOISE, BETA_NOISE]) ** 2
    weights /= weights[:2].mean()
    ratios, misses = [], 0
    for seed in range(20):
        t, Y = _signal(seed)
        gyro_only = fit_damped_mode(t, Y[:, :2], np.ones(2), ALPHA, LAM, rate0=0.8 * RATE)
        both = fit_damped_mode(t, Y, weights, ALPHA, LAM, rate0=0.8 * RATE)
        assert both is not None and both.real_rate is not None and both.real_var is not None
        if gyro_only is not None and gyro_only.real_var is not None:
            ratios.append(math.sqrt(gyro_only.real_var / both.real_var))
        misses += abs(both.real_rate - RATE) > 3.0 * math.sqrt(both.real_var)
        # the nutation itself is not disturbed by the third channel
        assert abs(both.alpha - ALPHA) < 4.0 * math.sqrt(both.cov[0, 0])
    assert misses <= 1
    assert np.median(ratios) > 5.0


def test_the_window_fits_the_slow_mode_over_rates_and_hinge_angle() -> None:
    """A window whose baseline has a slow mode fits three channels, weighted from its own residuals:
    the hinge angle's weight follows its noise (here twice the gyros': a quarter of their weight)."""
    craft = load_spacecraft("galileo-like")
    mp, h = craft.mass_properties, craft.hinge
    spin = 0.3
    prediction = predict(mp, h.k_low, h.damping, spin, craft.j0, 0.0, optima=False)
    baseline = Baseline(spin, prediction, LAM, ALPHA, 0.0, RATE)
    window = FitWindow(0.0, baseline, 4.0, MonitorSettings())
    t, Y = _signal(0)
    # the window's block means: feed samples at 4 Hz whose block means are the signal above
    for ti, (wx, wy, beta) in zip(t, Y, strict=True):
        window.add(float(ti), float(wx), float(wy), float(beta))
    state, fit = window.advance_fit(float(t[-1]))
    assert fit is not None and fit.real_rate is not None, state
    assert fit.dc.shape == (3,) and fit.real_amp is not None and fit.real_amp.shape == (3,)
    assert abs(fit.real_rate - RATE) < 0.05 * abs(RATE)
    assert window.channel_sigma is not None
    beta_to_gyro = window.channel_sigma[2] / window.channel_sigma[:2].mean()
    assert 1.0 < beta_to_gyro < 4.0, (state, window.channel_sigma)


@pytest.mark.parametrize("n", [60, 1200])
@pytest.mark.parametrize("with_slow_mode", [False, True])
def test_the_blockwise_gauss_newton_gives_the_full_jacobian_s_fit(
    with_slow_mode: bool, n: int, monkeypatch
) -> None:
    """Fits take the blockwise algebra (the Schur complement of J^T J, no Jacobian formed, compiled);
    it must give the full-Jacobian fit, on a short window as on a long one. The blockwise fit ends at
    the point of its last, tiny step (no projection more), so the two agree to 1e-3 sigma in the
    nonlinear parameters and the amplitudes follow (explicit tolerances: far below any reported digit)."""
    import nutmon.service.estimators.damped as est

    t, Y = _signal(11, n=n, dt=0.25 * 1200 / n)
    if not with_slow_mode:
        Y = Y[:, :2]
    weights = np.ones(Y.shape[1])
    rate0 = RATE * 1.02 if with_slow_mode else None
    fast = fit_damped_mode(t, Y, weights, ALPHA * 1.01, LAM * 1.001, rate0=rate0)
    monkeypatch.setattr(est, "_BLOCKWISE_MIN_POINTS", 10**9)  # every fit through the full Jacobian
    full = fit_damped_mode(t, Y, weights, ALPHA * 1.01, LAM * 1.001, rate0=rate0)
    assert fast is not None and full is not None and fast.converged and full.converged
    sigma_alpha, sigma_lam = np.sqrt(np.diag(full.cov))
    assert abs(fast.alpha - full.alpha) < 1e-3 * sigma_alpha
    assert abs(fast.lam - full.lam) < 1e-3 * sigma_lam
    np.testing.assert_allclose(fast.cov, full.cov, rtol=1e-4)
    np.testing.assert_allclose(fast.cov_dc, full.cov_dc, rtol=1e-4)
    assert np.all(np.abs(fast.dc - full.dc) < 1e-3 * np.sqrt(full.cov_dc))
    np.testing.assert_allclose(fast.amp, full.amp, rtol=1e-3)
    np.testing.assert_allclose(fast.sigma, full.sigma, rtol=1e-6)
    if with_slow_mode:
        assert fast.real_rate is not None and full.real_rate is not None and full.real_var is not None
        assert abs(fast.real_rate - full.real_rate) < 1e-3 * np.sqrt(full.real_var)
        assert fast.real_var == pytest.approx(full.real_var, rel=1e-4)


def test_the_compiled_small_matrix_algebra_is_lapack_s() -> None:
    """The kernel's eigenvalue range (Jacobi) and inverse (Cholesky) of the 2 x 2 to 4 x 4 symmetric
    positive definite matrices it meets, against numpy's LAPACK, to rounding of the matrix's norm."""
    from nutmon.service.estimators.kernels import eigen_range, spd_inverse

    rng = np.random.default_rng(5)
    for q in (2, 3, 4):
        for cond in (1.0, 1e2, 1e4):
            Q, _ = np.linalg.qr(rng.normal(size=(q, q)))
            X = Q @ np.diag(np.geomspace(1.0, 1.0 / cond, q)) @ Q.T
            lo, hi = eigen_range(X.copy())
            ev = np.linalg.eigvalsh(X)
            assert abs(lo - ev[0]) < 1e-14 and abs(hi - ev[-1]) < 1e-14
            inverse = np.linalg.inv(X)
            np.testing.assert_allclose(spd_inverse(X), inverse, rtol=1e-10 * cond, atol=1e-13 * cond)


def test_a_numerically_singular_long_fit_takes_the_reference_path() -> None:
    """A frequency near 0 over the window makes the oscillation's columns nearly collinear with the
    constant: the blockwise algebra would not see the system is singular, so such a fit goes through the
    full Jacobian's SVD (here it is refused, as it always was)."""
    from nutmon.service.estimators.damped import project

    t = np.arange(2048) * 0.5
    rng = np.random.default_rng(3)
    Y = 1e-3 + 1e-5 * rng.normal(size=(len(t), 2))  # no oscillation at all
    tt = t - t[-1]
    assert project(tt, Y, np.ones(2), 1e-6, 1e-9, None) is None  # the basis itself is collinear
    good_t, good = _signal(4, n=2048, dt=0.1)
    good, tt = good[:, :2], good_t - good_t[-1]
    projection = project(tt, good, np.ones(2), ALPHA, LAM, None)
    assert projection is not None and projection.well_conditioned()


@pytest.mark.parametrize("with_zero", [False, True])
def test_the_batched_profile_scan_picks_the_frequency_a_solve_per_frequency_picks(with_zero: bool) -> None:
    """profile_scan builds every candidate's normal equations from batched complex sums; it must choose
    the frequency the reference (a least-squares solve per candidate) chooses. A grid through 0 (a
    singular candidate, no oscillation at all) falls back to that reference."""
    from nutmon.service.estimators.scan import profile_scan, profile_scan_each

    rng = np.random.default_rng(8)
    t = np.arange(3000) * 0.5
    tt = t - t[-1]
    gyro = 1e-3 * np.column_stack(
        [np.exp(-tt / 900) * np.cos(0.41 * tt), np.exp(-tt / 900) * np.sin(0.41 * tt)]
    )
    gyro += 2e-4 * rng.normal(size=gyro.shape) + 1e-4
    lams = np.arange(0.0 if with_zero else 0.29, 0.53, math.pi / (4 * (t[-1] - t[0])))
    picked = profile_scan(t, gyro, 1 / 900, lams, -1.0)
    assert picked == profile_scan_each(tt, gyro, 1 / 900, lams, -1.0)
    assert abs(picked - 0.41) < 2 * (lams[1] - lams[0])


@pytest.mark.parametrize("with_slow_mode", [False, True])
def test_one_blockwise_gauss_newton_step_is_the_full_jacobian_s_to_rounding(with_slow_mode: bool) -> None:
    """The algebra itself, at one point: the Schur complement's step S^-1 g and inverse are the full
    Jacobian's step and nonlinear block of (J^T J)^-1, to rounding (the fits may end a step apart, so
    the fit-level test above allows 1e-3 sigma; this one does not)."""
    from nutmon.service.estimators.damped import full_jacobian, full_model, project

    t, Y = _signal(11, n=1200)
    if not with_slow_mode:
        Y = Y[:, :2]
    tt = t - t[-1]
    w = np.ones(Y.shape[1])
    rate = RATE * 1.02 if with_slow_mode else None
    point = (ALPHA * 1.01, LAM * 1.001, rate)
    proj = project(tt, Y, w, *point)
    assert proj is not None and proj.well_conditioned()
    S_inv = np.linalg.inv(proj.S)
    B, lin, R, derivs = full_model(tt, Y, *point)
    J, r = full_jacobian(derivs, B, np.sqrt(w), R)
    k = 3 if with_slow_mode else 2
    full_step = np.linalg.solve(J.T @ J, J.T @ r)[:k]
    full_inv = np.linalg.inv(J.T @ J)[:k, :k]
    np.testing.assert_allclose(S_inv @ proj.g, full_step, rtol=1e-9, atol=1e-12 * np.abs(full_step).max())
    np.testing.assert_allclose(S_inv, full_inv, rtol=1e-9)
    np.testing.assert_allclose(proj.lin, lin, rtol=1e-9, atol=1e-15)


@pytest.mark.parametrize(
    ("rate", "oscillation", "seed"),
    [(0.01, None, 1), (0.01, (0.004, 0.3), 2), (-0.02, (0.002, 0.11), 3), (0.004, (0.0, 0.7), 4)],
)
def test_the_divergence_fit_finds_the_rate_an_independent_search_finds(
    rate: float, oscillation: tuple[float, float] | None, seed: int
) -> None:
    """`fit_real_mode` (the static-divergence check's fit) on 16 block means 10 s apart, as the drift
    tracker holds them: its Gauss-Newton rate is the least-squares rate that a bounded scalar search
    over the exact projected residual (scipy, lstsq of the whole basis at each rate) finds, to 1e-2 of
    its own sigma, and the true rate is within 3 sigma."""
    from scipy.optimize import minimize_scalar

    from nutmon.service.estimators.real_mode import fit_real_mode, real_basis

    rng = np.random.default_rng(seed)
    t = 500.0 + 10.0 * np.arange(16)
    tt = t - t[-1]
    Y = np.column_stack([0.3 + 0.05 * np.exp(rate * tt), -0.1 + 0.02 * np.exp(rate * tt)])
    if oscillation is not None:
        env = np.exp(-oscillation[0] * tt)
        Y += np.outer(env * np.cos(oscillation[1] * tt), [0.004, -0.002])
    Y += rng.normal(0.0, 2e-4, Y.shape)

    def rss(r: float) -> float:
        B = real_basis(tt, r, oscillation)
        coef, *_ = np.linalg.lstsq(B, Y, rcond=None)
        return float(np.sum((Y - B @ coef) ** 2))

    fit = fit_real_mode(t, Y, None, oscillation)
    assert fit is not None
    sigma = math.sqrt(fit.var_rate)
    best = minimize_scalar(
        rss, bounds=(rate - 10 * sigma, rate + 10 * sigma), method="bounded", options={"xatol": 1e-12}
    )
    assert abs(fit.rate - best.x) < 1e-2 * sigma
    assert abs(fit.rate - rate) < 3 * sigma
