"""Near and past the stability boundary the exact analysis says what happens (sim/PAPER_NOTES.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nutmon.sim.analysis import theory
from nutmon.sim.analysis.exact import Regime, exact_modes
from nutmon.sim.analysis.predict import predict, requirement_checks
from nutmon.sim.analysis.report import prediction_text
from nutmon.sim.model.spacecraft import Loads, Phase, Requirements
from support import IDENTITY_REL, boom_spacecraft

OMEGA = 3 * 2 * np.pi / 60


@pytest.fixture(scope="module")
def big():
    mp = boom_spacecraft(100.0, 20.0, body1_inertia=(2200.0, 4500.0, 2400.0))
    kc = mp.J * OMEGA**2 * (mp.J / (mp.C - mp.B) - 1.0)  # zeta = 1
    return mp, kc


def _b0(mp, K):
    return float(theory.damping_b0(mp, K, OMEGA, theory.lambda_improved(mp, K, OMEGA)))


def test_slow_non_oscillating_mode_near_the_boundary(big) -> None:
    mp, kc = big
    K = 1.5 * kc
    assert float(theory.stability_zeta(mp, K, OMEGA)) > 0.98
    modes = exact_modes(mp, K, _b0(mp, K), OMEGA)
    assert int(modes.regime) == Regime.SLOW_REAL_MODE
    assert float(modes.slow_real_tau) > 5 * float(modes.tau)
    assert float(modes.dominant_tau) == pytest.approx(float(modes.slow_real_tau), rel=IDENTITY_REL)
    slow = modes.eigenvalues[np.argmin(np.abs(modes.eigenvalues))]
    assert slow.imag == 0.0 and slow.real < 0  # non-oscillating, decaying


def test_slow_mode_time_constant_grows_without_bound_toward_the_boundary(big) -> None:
    mp, kc = big
    K = kc * np.array([3.0, 1.5, 1.2, 1.1, 1.05, 1.01])
    b = np.array([_b0(mp, k) for k in K])
    slow = exact_modes(mp, K, b, OMEGA).slow_real_tau
    assert np.all(np.diff(slow) > 0)
    assert slow[-1] > 100 * slow[0]


def test_static_divergence_past_the_boundary_is_not_a_growing_nutation(big) -> None:
    mp, kc = big
    K = 0.9 * kc
    modes = exact_modes(mp, K, _b0(mp, 1.5 * kc), OMEGA)
    assert int(modes.regime) == Regime.STATIC_DIVERGENCE
    growing = modes.eigenvalues[modes.eigenvalues.real > 0]
    assert growing.size == 1 and growing[0].imag == 0.0  # one real eigenvalue > 0: no oscillation
    # with this much damping (b0 of 1.5 kc: the boom mode overdamped) the root crossing zero is the
    # boom's slow real mode; the nutation root, followed from the rigid spacecraft, still decays
    assert float(modes.tau) > 0 and float(modes.nutation_share) > 0.95
    assert float(modes.divergence_time) == pytest.approx(1 / growing[0].real, rel=IDENTITY_REL)
    assert math.isnan(float(modes.dominant_tau))


def test_undamped_system_is_marginal(big) -> None:
    mp, kc = big
    modes = exact_modes(mp, 3 * kc, 0.0, OMEGA)
    assert int(modes.regime) == Regime.UNDAMPED
    assert math.isinf(float(modes.tau))
    assert math.isinf(float(theory.tau_closed_form(mp, 3 * kc, 0.0, OMEGA, theory.lambda_rigid(mp, OMEGA))))


def _phase(max_tau: float) -> Phase:
    return Phase("p", OMEGA, "low", Requirements(3.0, max_tau, math.radians(1.0)), Loads())


def test_prediction_reports_the_slow_mode_and_judges_the_requirement_on_it(big) -> None:
    mp, kc = big
    K = 1.5 * kc
    pred = predict(mp, K, _b0(mp, K), OMEGA)
    assert pred.regime == Regime.SLOW_REAL_MODE
    checks = {c.name: c for c in requirement_checks(pred, _phase(max_tau=2 * pred.tau_exact))}
    assert checks["nutation time constant"].passed
    assert not checks["governing mode time constant"].passed
    assert checks["governing mode time constant"].value == pytest.approx(pred.slow_real_tau)
    text = prediction_text(_phase(1e9), pred, [])
    assert "slow non-oscillating mode" in text and "closed-form tau does not describe" in text


def test_prediction_past_the_boundary_fails_and_says_static_divergence(big) -> None:
    mp, kc = big
    pred = predict(mp, 0.9 * kc, 100.0, OMEGA)
    assert not pred.stable_eq39 and not pred.stable_exact
    assert math.isinf(pred.wobble_amplification_eq38)
    assert pred.regime == Regime.STATIC_DIVERGENCE
    assert "static divergence" in pred.regime_text
    checks = requirement_checks(pred, _phase(1e9))
    assert not any(c.passed for c in checks if "time constant" in c.name or "wobble" in c.name)
    assert "Divergence e-folding time" in prediction_text(_phase(1e9), pred, checks)


def test_with_moderate_damping_past_the_boundary_the_nutation_decays_and_the_boom_creeps_away() -> None:
    """The unstable_appendage spacecraft (b = 3000): followed down in K from the rigid spacecraft, the
    nutation pair splits just above the boundary, and its lower root meets a boom root and oscillates
    again: the nutation is the decaying oscillation the gyros see (89 % rigid-body). What diverges is
    the other real root, the boom's creep against its weak spring (51 %)."""
    from importlib import resources

    from nutmon.sim.files.spacecraft_file import parse_spacecraft_toml

    text = resources.files("nutmon.sim.scenarios").joinpath("big_boom.toml").read_text()
    craft = parse_spacecraft_toml(text)
    mp, h, spin = craft.mass_properties, craft.hinge, craft.phases[0].spin_rate
    modes = exact_modes(mp, h.k_low, h.damping, spin)
    growing = modes.eigenvalues[modes.eigenvalues.real > 0]
    assert int(modes.regime) == Regime.STATIC_DIVERGENCE and growing.size == 1
    assert complex(modes.nutation_eigenvalue) == pytest.approx(
        complex(modes.oscillatory_eigenvalue), rel=IDENTITY_REL
    )
    assert float(modes.tau) > 0 and float(modes.frequency) > 0
    assert float(modes.nutation_share) > np.max(modes.rigid_share[modes.eigenvalues.real > 0])
    assert float(modes.divergence_time) == pytest.approx(1.0 / float(growing[0].real))
    assert math.isnan(float(modes.governing_tau))  # nothing settles
    undamped = exact_modes(mp, h.k_low, 0.0, spin)  # b = 0: the nutation is the real divergent pair
    assert float(undamped.frequency) == 0.0 and float(undamped.tau) < 0
