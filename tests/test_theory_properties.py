"""Properties of the closed forms, each checked against the exact eigenvalues of Eqs. 7-9."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nutmon.sim.analysis import theory
from nutmon.sim.analysis.exact import Regime, exact_modes, exact_optimal_damping
from nutmon.sim.model.spacecraft import MassProperties
from support import IDENTITY_REL, SOLVER_REL, boom_spacecraft

RPM = 2 * np.pi / 60

# Spacecraft with Z the max axis: body 1 inertia (A1 < C1, B1 < C1), a uniform boom.
boom_mass = st.floats(1.0, 150.0)
boom_length = st.floats(2.0, 12.0)
spin = st.floats(1.0, 12.0).map(lambda rpm: rpm * RPM)


@st.composite
def stable_point(draw: st.DrawFn) -> tuple[MassProperties, float, float, float]:
    """A spacecraft, spin and K with zeta between 0.01 and 0.6, and b in [0.3, 3] b0."""
    mp = boom_spacecraft(draw(boom_mass), draw(boom_length), draw(st.floats(0.5, 2.0)))
    Om = draw(spin)
    zeta_target = draw(st.floats(0.01, 0.6))
    # zeta = J^2 Om^2 / ((K + J Om^2)(C - B)); K for the target zeta (must be >= 0)
    K = mp.J**2 * Om**2 / (zeta_target * (mp.C - mp.B)) - mp.J * Om**2
    K = max(K, 0.05 * mp.J * Om**2)
    b0 = float(theory.damping_b0(mp, K, Om, theory.lambda_improved(mp, K, Om)))
    b = b0 * draw(st.floats(0.3, 3.0))
    return mp, K, b, Om


@settings(max_examples=40, deadline=None)
@given(stable_point())
def test_iterated_lambda_is_the_undamped_exact_frequency(point) -> None:
    mp, K, _, Om = point
    lam_c = float(theory.lambda_converged(mp, K, Om))
    assert lam_c == pytest.approx(float(exact_modes(mp, K, 0.0, Om).frequency), rel=SOLVER_REL)


@settings(max_examples=40, deadline=None)
@given(stable_point())
def test_iterated_lambda_solves_the_frequency_equation_as_a_quadratic(point) -> None:
    """Independent solution: the improved-frequency equation is a quadratic in x = lambda^2,
    d x^2 - (u_c + e + lam0^2 (d + h)) x + lam0^2 (u_c + f) = 0; the nutation root is the one near lam0^2."""
    mp, K, _, Om = point
    g = float(theory.coupling_g(mp, Om))
    lam0 = float(theory.lambda_rigid(mp, Om))
    u_c = K + mp.J * Om**2 - mp.J * mp.Jp * Om**2 / mp.A
    d = (mp.Js * mp.A - mp.Jp**2) / mp.A
    e = (mp.Jp - mp.J) * g * Om / mp.B
    f = g * mp.J * Om / (mp.C - mp.B)
    h = g * mp.Jp / ((mp.C - mp.B) * Om)
    roots = np.roots([d, -(u_c + e + lam0**2 * (d + h)), lam0**2 * (u_c + f)])
    x = roots[np.argmin(np.abs(roots - lam0**2))].real
    assert float(theory.lambda_converged(mp, K, Om)) == pytest.approx(np.sqrt(x), rel=SOLVER_REL)


def test_closed_form_tends_to_exact_as_the_appendage_shrinks() -> None:
    errors = {"lambda0": [], "improved": []}
    Om, K = 5 * RPM, 20.0
    for m2 in (120.0, 40.0, 12.0, 4.0, 1.2, 0.4):
        mp = boom_spacecraft(m2, 10.0)
        lam1 = theory.lambda_improved(mp, K, Om)
        b = float(theory.damping_b0(mp, K, Om, lam1))
        exact = float(exact_modes(mp, K, b, Om).tau)
        errors["lambda0"].append(
            abs(float(theory.tau_closed_form(mp, K, b, Om, theory.lambda_rigid(mp, Om))) / exact - 1)
        )
        errors["improved"].append(abs(float(theory.tau_closed_form(mp, K, b, Om, lam1)) / exact - 1))
    for name, err in errors.items():
        # large booms: the two forms cross the exact value (they bracket it); below ~12 kg it is monotone
        assert np.all(np.diff(err[2:]) < 0), (name, err)
        assert err[-1] < 2e-3, (name, err)
        assert err[0] > 10 * err[-1], (name, err)


@settings(max_examples=40, deadline=None)
@given(stable_point())
def test_b0_minimises_eq30_when_gamma_is_held_fixed(point) -> None:
    mp, K, _, Om = point
    lam = theory.lambda_improved(mp, K, Om)
    b0 = float(theory.damping_b0(mp, K, Om, lam))
    gamma0 = theory.gamma(mp, K, b0, Om, lam)

    def tau_fixed_gamma(b: np.ndarray) -> np.ndarray:
        return theory.tau_closed_form(mp, K, b, Om, lam) * gamma0 / theory.gamma(mp, K, b, Om, lam)

    b = b0 * np.array([0.5, 0.9, 0.99, 1.0, 1.01, 1.1, 2.0])
    tau = tau_fixed_gamma(b)
    assert np.argmin(tau) == 3
    # the derivative vanishes at b0 (central difference, relative to tau0 / b0)
    slope = (tau_fixed_gamma(b0 * 1.0001) - tau_fixed_gamma(b0 * 0.9999)) / (0.0002 * b0)
    assert abs(float(slope)) * b0 / float(tau[3]) < 1e-6
    # and tau0 (Eq. 34) is that minimum
    assert float(theory.tau0(mp, K, Om, lam)) == pytest.approx(float(tau[3]), rel=IDENTITY_REL)


@given(st.floats(1e-3, 1e3), st.floats(1e-3, 1e3))
def test_tau_ratio_eq35_is_at_least_one(b: float, b0: float) -> None:
    ratio = float(theory.tau_ratio(b, b0))
    assert ratio >= 1.0 - 1e-15
    assert float(theory.tau_ratio(b0, b0)) == 1.0


@settings(max_examples=25, deadline=None)
@given(stable_point())
def test_optimal_dampings_are_minima(point) -> None:
    """The exact optimum minimises the exact tau and Eq. 31 iterated minimises Eq. 30."""
    mp, K, _, Om = point
    lam = theory.lambda_improved(mp, K, Om)
    b_ex = float(exact_optimal_damping(mp, K, Om))
    b_cf = float(theory.damping_optimal_closed_form(mp, K, Om, lam))
    factors = np.array([0.5, 0.9, 0.99, 1.01, 1.1, 2.0])
    tau_ex = exact_modes(mp, K, b_ex * factors, Om).tau
    assert np.all(tau_ex >= float(exact_modes(mp, K, b_ex, Om).tau) * (1 - 1e-12))
    tau_cf = theory.tau_closed_form(mp, K, b_cf * factors, Om, lam)
    assert np.all(tau_cf >= float(theory.tau_closed_form(mp, K, b_cf, Om, lam)) * (1 - 1e-12))


@settings(max_examples=40, deadline=None)
@given(boom_mass, boom_length, spin)
def test_zeta_decreases_with_K(m2: float, length: float, Om: float) -> None:
    mp = boom_spacecraft(m2, length)
    K = np.geomspace(1e-3, 1e6, 500)
    zeta = theory.stability_zeta(mp, K, Om)
    assert np.all(np.diff(zeta) < 0)
    assert float(theory.stability_zeta(mp, 0.0, Om)) == pytest.approx(mp.J / (mp.C - mp.B), rel=IDENTITY_REL)


def big_boom() -> MassProperties:
    """An appendage larger than C - B: a spring is needed for stability (Sec. IV).

    J - (C - B) = m r R1y - (C1 - B1) with r = R2y - R1y: with the boom outboard of the hinge (R1y < 0)
    that needs a body 1 whose own maximum axis is not Z (B1 > C1); the boom makes Z the composite max."""
    mp = boom_spacecraft(100.0, 20.0, body1_inertia=(2200.0, 4500.0, 2400.0))
    assert mp.J > mp.C - mp.B
    return mp


def k_critical(mp: MassProperties, Om: float) -> float:
    """zeta = 1 (Eq. 40 solved for K)."""
    return mp.J * Om**2 * (mp.J / (mp.C - mp.B) - 1.0)


def test_wobble_amplification_grows_without_bound_toward_zeta_one() -> None:
    mp, Om = big_boom(), 3 * RPM
    kc = k_critical(mp, Om)
    deltas = np.array([1e-1, 1e-2, 1e-3, 1e-4, 1e-5, 1e-6])
    aw = theory.wobble_amplification(mp, kc * (1 + deltas), Om)
    zeta = theory.stability_zeta(mp, kc * (1 + deltas), Om)
    assert np.all(np.diff(aw) > 0)
    np.testing.assert_allclose(aw, 1 / (1 - zeta), rtol=1e-9)
    assert aw[-1] > 1e5
    assert np.isinf(theory.wobble_amplification(mp, kc * 0.999, Om))


@pytest.mark.parametrize("rpm", [2.0, 3.15, 10.5])
def test_eigenvalues_cross_into_right_half_plane_exactly_when_eq39_fails(rpm: float) -> None:
    mp, Om = big_boom(), rpm * RPM
    kc = k_critical(mp, Om)
    b = 0.5 * float(theory.damping_b0(mp, 2 * kc, Om, theory.lambda_improved(mp, 2 * kc, Om)))
    K = kc * np.array([0.5, 0.99, 0.999, 1.001, 1.01, 2.0])
    modes = exact_modes(mp, K, b, Om)
    criterion = theory.stability_margin(mp, K, Om) > 0
    np.testing.assert_array_equal(criterion, [False, False, False, True, True, True])
    np.testing.assert_array_equal(modes.max_real > 0, ~criterion)
    assert np.all(modes.regime[~criterion] == Regime.STATIC_DIVERGENCE)
    assert np.all(np.isfinite(modes.divergence_time[~criterion]))
    assert np.all(np.isnan(modes.divergence_time[criterion]))
