"""Which root is the nutation, near and past the stability boundary: chosen by physics (continuity from
the rigid spacecraft, rigid-body share), and the optimum damping of the mode that governs settling."""

from __future__ import annotations

from importlib import resources

import numpy as np
import pytest

from nutmon.sim.analysis import theory
from nutmon.sim.analysis.exact import (
    GOVERNING_SHARE,
    Regime,
    exact_modes,
    exact_optimal_damping,
    state_matrix,
)
from nutmon.sim.analysis.predict import predict
from nutmon.sim.files.spacecraft_file import load_spacecraft, parse_spacecraft_toml
from support import boom_spacecraft

OMEGA = 3 * 2 * np.pi / 60
B_OPT_REL = 0.01  # the golden-section optimum vs a 4000-point brute-force scan (its step is 0.17 %)
TAU_AT_OPT_REL = 1e-3  # the governing tau there vs the scan's minimum (tau is flat at its minimum)


def _big_boom():
    text = resources.files("nutmon.sim.scenarios").joinpath("big_boom.toml").read_text()
    craft = parse_spacecraft_toml(text)
    return craft.mass_properties, craft.hinge.damping, craft.phases[0].spin_rate


CRAFT = {
    "big_boom": _big_boom,
    "heavy_boom": lambda: (
        boom_spacecraft(100.0, 20.0, body1_inertia=(2200.0, 4500.0, 2400.0)),
        800.0,
        OMEGA,
    ),
    "thin_boom": lambda: (load_spacecraft("thin-boom").mass_properties, 1400.0, 10.5 * 2 * np.pi / 60),
}


def _upper(w: np.ndarray) -> np.ndarray:
    return w.real + 1j * np.abs(w.imag)


def _assert_continuous(mp, K, b, Omega) -> None:
    """The chosen root at each point is (one of) the nearest roots to the previous point's choice."""
    modes = exact_modes(mp, K, b, Omega)
    s = modes.nutation_eigenvalue
    w = _upper(np.linalg.eigvals(state_matrix(mp, K, b, Omega)))
    for i in range(1, len(s)):
        nearest = np.min(np.abs(w[i] - s[i - 1]))
        step = abs(s[i] - s[i - 1])
        assert step <= 2.0 * nearest + 1e-9 * np.max(np.abs(w[i])), (i, s[i - 1], s[i], w[i])


@pytest.mark.parametrize("name", list(CRAFT))
def test_the_nutation_root_is_continuous_across_a_K_sweep_through_the_boundary(name: str) -> None:
    mp, b, Omega = CRAFT[name]()
    kc = max(mp.J * Omega**2 * (mp.J / (mp.C - mp.B) - 1.0), 1e-3 * mp.J * Omega**2)  # zeta = 1 (if any)
    K = np.geomspace(100 * kc, kc / 20, 600)
    _assert_continuous(mp, K, np.full(K.shape, b), np.full(K.shape, Omega))


def _kc(mp, Omega: float) -> float:
    """K at zeta = 1 (Eq. 40), or a stand-in where no K is that weak (J < C - B)."""
    kc = mp.J * Omega**2 * (mp.J / (mp.C - mp.B) - 1.0)
    return kc if kc > 0 else 0.5 * mp.J * Omega**2


@pytest.mark.parametrize("name", list(CRAFT))
@pytest.mark.parametrize("k_over_kc", [0.05, 0.5, 1.1, 3.0])
def test_the_nutation_root_is_continuous_in_b_inside_and_past_the_boundary(
    name: str, k_over_kc: float
) -> None:
    """b does not move the boundary (Eq. 40 has no b), but past it a b sweep goes from a split nutation
    (light damping) through four real roots to an oscillating one (heavy damping)."""
    mp, b, Omega = CRAFT[name]()
    bs = np.geomspace(b / 300, b * 100, 400)
    _assert_continuous(mp, np.full(bs.shape, k_over_kc * _kc(mp, Omega)), bs, np.full(bs.shape, Omega))


@pytest.mark.parametrize("name", list(CRAFT))
@pytest.mark.parametrize(("k_over_kc", "b_over_b0"), [(0.05, 0.3), (0.05, 1.0), (0.5, 3.0), (1.5, 1.0)])
def test_the_nutation_root_is_continuous_in_spin_through_the_boundary(
    name: str, k_over_kc: float, b_over_b0: float
) -> None:
    """zeta rises with the spin (Eq. 40): these sweeps cross the boundary (where K is below kc)."""
    mp, b, Omega = CRAFT[name]()
    spins = np.linspace(0.3 * Omega, 3.0 * Omega, 400)
    K = np.full(spins.shape, k_over_kc * _kc(mp, Omega))
    _assert_continuous(mp, K, np.full(spins.shape, b_over_b0 * b), spins)


def test_only_the_lower_root_of_the_split_nutation_can_be_followed_continuously() -> None:
    """Past the boundary (K = 5 < kc = 46.6 on big_boom) the diverging real root is continuous in b from
    light to heavy damping, and with heavy damping it is the boom creeping against its weak spring (25 %
    rigid-body) beside a 100 %-rigid oscillating nutation. A label that took it at light damping would
    have to jump somewhere in b; the lower root, taken instead, becomes that oscillation."""
    mp, _, Omega = _big_boom()
    bs = np.geomspace(10.0, 1e5, 400)
    modes = exact_modes(mp, 5.0, bs, Omega)
    growing = np.max(modes.eigenvalues.real, axis=-1)
    assert np.all(growing > 0) and np.max(np.abs(np.diff(growing))) < 0.02 * growing[0]  # one smooth root
    assert modes.frequency[0] == 0.0 and modes.nutation_partner[0] == pytest.approx(growing[0])
    assert modes.tau[0] == pytest.approx(-1.0 / growing[0])  # light damping: the nutation mode grows
    assert modes.frequency[-1] > 0 and modes.nutation_share[-1] > 0.99 and modes.tau[-1] > 0
    creep = np.argmax(modes.eigenvalues[-1].real)
    assert modes.rigid_share[-1, creep] < 0.3
    _assert_continuous(mp, np.full(bs.shape, 5.0), bs, np.full(bs.shape, Omega))


@pytest.mark.parametrize("name", list(CRAFT))
def test_the_nutation_is_the_most_rigid_of_the_modes_that_outlast_it(name: str) -> None:
    """Rigid-body share decides among the modes that decay no faster than the nutation root: none of them
    carries more. (Faster modes may: just inside the boundary a strongly damped boom root carries up to
    75 % against the nearly split pair's 54 %.) Measured on 324,000 points of three spacecraft: no
    exception; the smallest margin is 5e-4, between the two roots of a split nutation at light damping."""
    mp, b0, Omega0 = CRAFT[name]()
    kc = _kc(mp, Omega0)
    K = np.geomspace(kc / 100, kc * 1000, 24)[:, None, None]
    b = np.geomspace(b0 / 300, b0 * 100, 24)[None, :, None]
    Omega = np.linspace(0.3 * Omega0, 3 * Omega0, 12)[None, None, :]
    modes = exact_modes(mp, K, b, Omega)
    w, share = modes.eigenvalues, modes.rigid_share
    tol = 1e-9 * np.max(np.abs(w), axis=-1, keepdims=True)
    one_per_mode = (w.imag > tol) | (np.abs(w.imag) <= tol)
    nutation = np.isclose(_upper(w), modes.nutation_eigenvalue[..., None], rtol=1e-9, atol=1e-14)
    assert np.all(np.sum(nutation & one_per_mode, axis=-1) == 1)
    outlasting = one_per_mode & ~nutation & (w.real >= modes.nutation_eigenvalue.real[..., None] - tol)
    rival = np.max(np.where(outlasting, share, -1.0), axis=-1)
    assert np.all(modes.nutation_share > rival)


@pytest.mark.parametrize("name", list(CRAFT))
def test_in_the_nominal_regime_the_nutation_is_the_most_rigid_oscillatory_mode(name: str) -> None:
    mp, b, Omega = CRAFT[name]()
    K = np.geomspace(1e3 * mp.J * Omega**2, 1e-2 * mp.J * Omega**2, 300)
    modes = exact_modes(mp, K, b, Omega)
    # away from the boundary; near it the nutation pair's share falls below a boom mode's (30 % against
    # 32 % at zeta = 0.999 on the heavy boom) and only continuity tells them apart
    away = theory.stability_zeta(mp, K, Omega) < 0.9
    nominal = (modes.regime == Regime.NOMINAL) & away
    assert np.any(nominal)
    np.testing.assert_allclose(modes.nutation_eigenvalue[nominal], modes.oscillatory_eigenvalue[nominal])
    osc = (np.abs(modes.eigenvalues.imag) > 0) & (modes.eigenvalues.imag > 0)
    best = np.max(np.where(osc, modes.rigid_share, -1.0), axis=-1)
    np.testing.assert_allclose(modes.nutation_share[nominal], best[nominal], rtol=1e-12)
    # wherever it is, the nutation root keeps a substantial rigid-body share
    assert np.all(modes.nutation_share >= GOVERNING_SHARE)


def test_past_the_boundary_at_b_0_the_nutation_is_the_real_divergent_pair() -> None:
    mp, _, Omega = _big_boom()
    modes = exact_modes(mp, 5.0, 0.0, Omega)
    w = modes.eigenvalues
    sigma = float(modes.nutation_partner)
    assert float(modes.frequency) == 0.0 and sigma > 0
    # the pair +-sigma of a conservative system: the mode grows with +sigma
    assert float(modes.nutation_eigenvalue.real) == pytest.approx(-sigma, rel=1e-9)
    assert float(modes.tau) == pytest.approx(-1.0 / sigma)
    assert float(modes.divergence_time) == pytest.approx(1 / sigma)
    others = w[np.abs(w.imag) > 0]  # the boom modes, which a choice by position would have called nutation
    shares = modes.rigid_share[np.abs(w.imag) > 0]
    assert np.all(shares < float(modes.nutation_share)) and others.size == 2


def _zeta_K(mp, Omega: float, zeta: float) -> float:
    """K at which Eq. 40 gives zeta."""
    return mp.J * Omega**2 * (mp.J / (zeta * (mp.C - mp.B)) - 1.0)


@pytest.mark.parametrize("zeta", [0.9, 0.97, 0.99])
def test_optimal_damping_near_the_boundary_minimises_the_governing_mode(zeta: float) -> None:
    mp = boom_spacecraft(100.0, 20.0, body1_inertia=(2200.0, 4500.0, 2400.0))
    K = _zeta_K(mp, OMEGA, zeta)
    assert float(theory.stability_zeta(mp, K, OMEGA)) == pytest.approx(zeta)
    b_opt = float(exact_optimal_damping(mp, K, OMEGA))
    b0 = float(theory.damping_b0(mp, K, OMEGA, theory.lambda_improved(mp, K, OMEGA)))
    scan = np.geomspace(b0 / 30, b0 * 30, 4000)
    governing = exact_modes(mp, np.full(scan.shape, K), scan, OMEGA).governing_tau
    i = int(np.nanargmin(governing))
    assert b_opt == pytest.approx(scan[i], rel=B_OPT_REL)
    tau_opt = float(exact_modes(mp, K, b_opt, OMEGA).governing_tau)
    assert tau_opt <= governing[i] * (
        1 + TAU_AT_OPT_REL
    )  # the minimum sits on a kink: the scan steps over it
    # the nutation pair's own tau keeps falling past that b: its optimum is not the settling optimum
    nutation = exact_modes(mp, np.full(scan.shape, K), scan, OMEGA).tau
    j = int(np.nanargmin(np.where(nutation > 0, nutation, np.inf)))
    if zeta >= 0.97:  # measured: 49.3 s against 29.6 s at zeta 0.97, 238 s against 77 s at 0.99
        assert governing[j] > 1.5 * governing[i]


def test_past_the_boundary_the_optima_are_not_defined_and_say_why() -> None:
    mp, b, Omega = _big_boom()
    pred = predict(mp, 5.0, b, Omega)
    assert np.isnan(pred.b_opt_exact) and np.isnan(pred.b_opt_eq30)
    doc = pred.as_dict()
    assert doc["b_opt_exact"] is None and doc["status"]["b_opt_exact"].startswith(
        "not defined: past the stability"
    )
    assert doc["status"]["b_opt_eq30"].startswith("not defined: past the stability")
    # b = 3000: the nutation oscillates and decays; what diverges is the boom's creep, another root
    assert np.isnan(pred.growth_time) and pred.divergence_time == pytest.approx(96.554, rel=1e-4)
    light = predict(mp, 5.0, 30.0, Omega)  # light damping: the nutation itself has split and grows
    assert light.growth_time == pytest.approx(float(exact_modes(mp, 5.0, 30.0, Omega).divergence_time))
    assert light.as_dict()["status"]["lambda_exact"].startswith("not defined")
    undamped = predict(mp, 1e4, 0.0, Omega).as_dict()  # inside the boundary, b = 0: tau is infinite
    assert undamped["status"]["tau_exact"] == "+infinite"


@pytest.mark.parametrize("name", list(CRAFT))
def test_the_shortcut_well_inside_the_boundary_is_what_continuation_gives(name: str) -> None:
    """`exact_modes` follows the path only near the boundary or where no oscillatory mode is nearly all
    rigid-body motion; elsewhere it takes the most rigid oscillatory mode. Both agree there."""
    from nutmon.sim.analysis.exact import _PLAIN_SHARE, _PLAIN_ZETA, _follow_nutation

    mp, b, Omega = CRAFT[name]()
    K = np.geomspace(1e3 * mp.J * Omega**2, 1e-3 * mp.J * Omega**2, 200)
    for bb in (0.0, 0.1 * b, b, 10 * b):
        modes = exact_modes(mp, K, bb, Omega)
        best = np.max(np.where(modes.eigenvalues.imag > 0, modes.rigid_share, -1.0), axis=-1)
        plain = (best >= _PLAIN_SHARE) & (theory.stability_zeta(mp, K, Omega) < _PLAIN_ZETA)
        assert np.any(plain)
        followed, _ = _follow_nutation(
            mp, K[plain], np.full(K[plain].shape, bb), np.full(K[plain].shape, Omega)
        )
        np.testing.assert_allclose(followed, modes.nutation_eigenvalue[plain], rtol=1e-6, atol=1e-12)
