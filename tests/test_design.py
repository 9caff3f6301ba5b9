"""The Sec. VI design procedure on the Galileo-like preset and on variants of it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from nutmon.sim.analysis import theory
from nutmon.sim.analysis.design import design, k_min_for_wobble, tradeoff_curve
from nutmon.sim.analysis.exact import exact_modes
from nutmon.sim.analysis.predict import predict
from nutmon.sim.files.spacecraft_file import load_spacecraft
from nutmon.sim.model.spacecraft import Requirements, Spacecraft
from support import IDENTITY_REL, SOLVER_LOOSE_REL, SOLVER_REL


@pytest.fixture(scope="module")
def craft() -> Spacecraft:
    return load_spacecraft("galileo-like")


@pytest.fixture(scope="module")
def result(craft: Spacecraft):
    return design(craft, points=800)


def test_galileo_like_needs_a_two_position_spring(result) -> None:
    assert not result.single_k_possible
    science, insertion = result.phases
    assert science.intervals and insertion.intervals
    assert science.intervals[-1].high < insertion.intervals[0].low  # the ranges do not overlap
    assert result.k_low_ok and result.k_high_ok
    assert science.selected_ok and insertion.selected_ok


def test_interval_ends_are_the_requirement_boundaries(craft: Spacecraft, result) -> None:
    mp = craft.mass_properties
    science = result.phases[0]
    req = science.phase.requirements
    Om = science.phase.spin_rate
    (iv,) = science.intervals
    # lower end: the wobble amplification requirement, in closed form
    assert iv.low == pytest.approx(science.k_min_wobble, rel=SOLVER_REL)
    assert float(theory.wobble_amplification(mp, iv.low, Om, craft.j0)) == pytest.approx(
        req.max_wobble_amplification, rel=SOLVER_REL
    )
    # upper end: the exact time constant at b = b0(K) reaches the requirement
    b0 = float(theory.damping_b0(mp, iv.high, Om, theory.lambda_improved(mp, iv.high, Om)))
    assert float(exact_modes(mp, iv.high, b0, Om).dominant_tau) == pytest.approx(
        req.max_time_constant, rel=SOLVER_LOOSE_REL
    )


def test_k_min_for_wobble_inverts_eq38(craft: Spacecraft) -> None:
    mp = craft.mass_properties
    for Om, a_max in ((0.3, 1.5), (1.1, 1.1), (0.5, 1.02)):
        k = k_min_for_wobble(mp, Om, a_max, craft.j0)
        assert float(theory.wobble_amplification(mp, k, Om, craft.j0)) == pytest.approx(
            a_max, rel=IDENTITY_REL
        )
    assert k_min_for_wobble(mp, 0.3, 1.0001, j0=0.5 * (mp.C - mp.B)) == float("inf")  # J0 alone too large
    assert k_min_for_wobble(mp, 0.3, 100.0, 0.0) == 0.0  # J < C - B: no spring needed for A_w = 100


def test_one_spring_serves_all_when_requirements_allow(craft: Spacecraft) -> None:
    loose = Requirements(1.6, 5000.0, craft.requirements.max_residual_nutation)
    phases = tuple(dataclasses.replace(p, requirements=loose) for p in craft.phases)
    relaxed = dataclasses.replace(craft, phases=phases)
    r = design(relaxed, points=800)
    assert r.single_k_possible
    (both,) = r.single_k
    lows = [pd.intervals[0].low for pd in r.phases]
    highs = [pd.intervals[0].high for pd in r.phases]
    assert both.low == pytest.approx(max(lows), rel=SOLVER_REL)
    assert both.high == pytest.approx(min(highs), rel=SOLVER_REL)


def test_vectorised_sweep_equals_scalar_predictions(craft: Spacecraft) -> None:
    mp = craft.mass_properties
    phase = craft.phases[0]
    K = np.geomspace(10.0, 1e5, 2001)
    curve = tradeoff_curve(mp, K, phase.spin_rate, craft.hinge.damping, craft.j0, phase)
    for i in (0, 500, 1234, 2000):
        p = predict(mp, K[i], craft.hinge.damping, phase.spin_rate, craft.j0)
        assert curve.tau_governing_design_b[i] == pytest.approx(p.tau_exact, rel=IDENTITY_REL)
        assert curve.tau_governing_b0[i] == pytest.approx(p.tau_governing_at_b0, rel=IDENTITY_REL)
        assert curve.tau0_eq34[i] == pytest.approx(p.tau0, rel=IDENTITY_REL)
        assert curve.wobble_amplification[i] == pytest.approx(p.wobble_amplification_eq38, rel=IDENTITY_REL)


def test_damping_design(craft: Spacecraft, result) -> None:
    d = result.damping
    assert d.phase == "science" and craft.hinge.k_low == d.K
    assert d.tau_governing_opt <= d.tau_governing_b0 and d.tau_governing_opt <= d.tau_governing_configured
    assert d.b_opt_eq30 == pytest.approx(d.b_opt_exact, rel=0.02)  # Eq. 31 iterated is close to exact here
    assert abs(d.b0 / d.b_opt_exact - 1) > abs(d.b_opt_eq30 / d.b_opt_exact - 1)  # and better than b0


def test_stiction_spec_inverts_eq44(craft: Spacecraft, result) -> None:
    mp = craft.mass_properties
    for name, spec in result.stiction.per_phase:
        phase = craft.phase(name)
        theta = float(theory.residual_nutation_cone(mp, phase.spin_rate, spec))  # the requirement's cone
        assert theta == pytest.approx(phase.requirements.max_residual_nutation, rel=IDENTITY_REL)
    assert result.stiction.spec == min(v for _, v in result.stiction.per_phase)
    assert result.stiction.configured_ok
