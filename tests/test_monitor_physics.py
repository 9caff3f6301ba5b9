"""The physics the monitor measures with, in `nutmon.sim.analysis.theory`, each against an independent
truth: the static solution of the linear equations (Eqs. 3-9 as matrices), the steady state of Eqs. 7
and 9 solved in the frequency domain, and the cone traced by H sampled over a cycle."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nutmon.sim.analysis import theory
from nutmon.sim.analysis.exact import linear_matrices
from nutmon.sim.files.scenario import load_scenario
from nutmon.sim.files.spacecraft_file import load_spacecraft

GALILEO = load_spacecraft("galileo-like").mass_properties
BIG_BOOM = load_scenario("unstable_appendage").spacecraft.mass_properties


@pytest.mark.parametrize("mp", [GALILEO, BIG_BOOM], ids=["galileo-like", "big-boom"])
@pytest.mark.parametrize(("K", "Omega"), [(90.0, 0.33), (15000.0, 1.1), (400.0, 0.6)])
def test_zeta_from_a_torques_wobble_is_eq40s_zeta(mp, K: float, Omega: float) -> None:
    """A constant body-fixed torque T_x: its wobble, the static solution of the linear equations (S x =
    -T, rates and hinge constant), gives Eq. 40's zeta through Eq. 46's ratio, whatever the torque."""
    _, S = linear_matrices(mp, K, 0.0, Omega)
    for Tx in (0.3, -2.0):
        # x = [w_x, w_y, beta, beta_dot]; at rest x' = 0, so S x = -[T_x, 0, 0, 0] (Eq. 3's torque)
        x = np.linalg.solve(S[[0, 1, 3]][:, [0, 1, 2]], -np.array([Tx, 0.0, 0.0]))
        w_yw, beta_w = float(x[1]), float(x[2])
        assert theory.zeta_from_wobble(mp, Omega, beta_w, w_yw) == pytest.approx(
            float(theory.stability_zeta(mp, K, Omega)), rel=1e-9
        )


@pytest.mark.parametrize("mp", [GALILEO, BIG_BOOM], ids=["galileo-like", "big-boom"])
@pytest.mark.parametrize(
    ("K", "b", "Omega"), [(90.0, 1400.0, 0.33), (400.0, 30.0, 0.6), (15000.0, 1400.0, 1.1)]
)
def test_the_hinges_forced_response_is_eq11s(mp, K: float, b: float, Omega: float) -> None:
    """Eqs. 7 and 9 driven by w_yn = cos(lam t): their steady state, solved for the complex amplitudes of
    w_xn and beta_n, has |beta_n| = |g| / |u + i v| (Eq. 11 with Eqs. 12-14)."""
    lam = float(theory.lambda_improved(mp, K, Omega))
    s = 1j * lam
    # Eq. 7: A s X + J' s^2 Bt + (C - B) Omega Y + J Omega^2 Bt = 0, Y = 1
    # Eq. 9: J* s^2 Bt + J' s X + J Omega Y + (K + J Omega^2) Bt + b s Bt = 0
    M = np.array(
        [
            [mp.A * s, mp.Jp * s**2 + mp.J * Omega**2],
            [mp.Jp * s, mp.Js * s**2 + K + mp.J * Omega**2 + b * s],
        ]
    )
    rhs = -np.array([(mp.C - mp.B) * Omega, mp.J * Omega])
    _, beta = np.linalg.solve(M, rhs)
    g = float(theory.coupling_g(mp, Omega))
    u = float(theory.stiffness_u(mp, K, Omega, lam))
    v = float(theory.damping_v(b, lam))
    assert theory.forced_hinge_response(g, u, v) == pytest.approx(abs(beta), rel=1e-9)


def _sampled_cone(mp, Omega: float, lam: float, a_x: complex, a_y: complex, a_b: complex) -> float:
    """The largest angle between Z and H over a cycle, H's transverse part sampled (Eq. 19, first order)."""
    t = np.linspace(0.0, 2 * math.pi / lam, 20_001)
    e = np.exp(1j * lam * t)
    w_x, w_y, beta = (a_x * e).real, (a_y * e).real, (a_b * e).real
    beta_dot = (1j * lam * a_b * e).real
    h = np.hypot(mp.A * w_x + mp.Jp * beta_dot, mp.B * w_y - mp.J * beta * Omega)
    return float(np.max(np.arctan2(h, mp.C * Omega)))


@pytest.mark.parametrize("seed", range(6))
def test_the_nutation_cone_angle_is_the_largest_angle_h_makes_with_z_over_a_cycle(seed: int) -> None:
    rng = np.random.default_rng(seed)
    mp, Omega = (GALILEO, BIG_BOOM)[seed % 2], rng.uniform(0.2, 1.2)
    lam = float(theory.lambda_rigid(mp, Omega))
    a_x, a_y, a_b = (complex(*rng.normal(size=2)) * scale for scale in (1e-3, 1e-3, 1e-3))
    formula = theory.nutation_cone_angle(mp, Omega, lam, a_x, a_y, a_b)
    assert formula == pytest.approx(_sampled_cone(mp, Omega, lam, a_x, a_y, a_b), rel=1e-6)


def test_eq44s_residual_as_a_cone_half_angle_is_the_stuck_spacecrafts_cone() -> None:
    """With the hinge stuck (beta = 0) the nutation is the rigid body's: A w_x' = (B - C) Omega w_y at
    lam0. A nutation whose Eq. 42 axis, B w_yn / (C Omega), is Eq. 44's theta_xnR has the cone
    `residual_nutation_cone` (its semi-major axis, sampled over a cycle)."""
    mp, Omega, T_st = GALILEO, 0.33, 0.5
    theta_xnR = float(theory.residual_nutation_stiction(mp, Omega, T_st))
    lam0 = float(theory.lambda_rigid(mp, Omega))
    a_y = theta_xnR * mp.C * Omega / mp.B  # Eq. 42 solved for w_yn
    a_x = (mp.B - mp.C) * Omega / (1j * lam0 * mp.A) * a_y
    cone = _sampled_cone(mp, Omega, lam0, a_x, a_y, 0j)
    assert float(theory.residual_nutation_cone(mp, Omega, T_st)) == pytest.approx(cone, rel=1e-4)


def test_a_locked_hinge_is_one_rigid_model_for_the_predictions_and_the_exact_modes() -> None:
    """Locked, the boom cannot swing: the monitor's predictions and its exact modes are both the rigid
    spacecraft's (one `hinge_model` call), an undamped nutation at Sec. II.B's rigid frequency."""
    from nutmon.service.monitor.fit_window import make_baseline
    from nutmon.service.monitor.settings import MonitorSettings
    from nutmon.sim.analysis.exact import hinge_model
    from nutmon.sim.files.scenario import load_scenario

    sc = load_scenario("galileo_low_spin")
    craft, spin = sc.spacecraft, sc.initial.spin_rate
    mp = craft.mass_properties
    base = make_baseline(craft, craft.hinge.k_low, True, spin, MonitorSettings())
    assert base.lam_pred == pytest.approx(float(theory.lambda_rigid(mp, spin)), rel=1e-4)
    assert base.alpha_seen == 0.0 and base.prediction.tau_exact == math.inf
    assert base.prediction.lambda_exact == pytest.approx(base.lam_pred, rel=1e-12)
    assert hinge_model(mp, 90.0, 1400.0, spin, False) == (90.0, 1400.0)
    K, b = hinge_model(mp, 90.0, 1400.0, spin, True)
    assert b == 0.0 and 1e2 * (mp.J + mp.Js) * spin**2 < K
