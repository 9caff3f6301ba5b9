"""The monitor says only what is true near and past the stability boundary, from any initial state:
the pieces that make it so, each against an independent truth (a synthetic signal whose answer is
known, the exact eigenvalues, the paper's equations). The whole runs are in tests/test_scorecard.py."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nutmon.schemas.events import RESIDUAL_NUTATION_HIGH
from nutmon.schemas.types import EventState
from nutmon.service.estimators import fit_damped_mode
from nutmon.service.monitor.checks import Conditions, stall_checks
from nutmon.service.monitor.settings import MonitorSettings
from nutmon.service.monitor.spin import SpinMean
from nutmon.service.monitor.wobble import StepSearch, constant_wobble, place_step, slow_mean, window_step
from nutmon.sim.analysis import theory
from nutmon.sim.analysis.exact import exact_modes
from nutmon.sim.analysis.predict import predict, predict_phase, requirement_checks
from nutmon.sim.files.scenario import load_scenario
from nutmon.sim.files.spacecraft_file import load_spacecraft

SETTINGS = MonitorSettings()
SEARCH = StepSearch(SETTINGS, 8, 20.0)  # 8 blocks either side, 20 s of settling after a step
ALPHA, LAM = 1 / 180.0, 0.15  # 1/s, rad/s: a Galileo-like nutation


def _gyros(t: np.ndarray, step_at: float | None, rng: np.random.Generator, noise: float) -> np.ndarray:
    """Block means of w_x, w_y (rad/s): a damped nutation about a wobble, and from `step_at` on a new
    wobble and a nutation of its own (a torque switched on), plus white noise."""
    e = np.exp(-ALPHA * t)
    Y = np.column_stack([2e-4 + 5e-3 * e * np.cos(LAM * t), 5e-3 * e * np.sin(LAM * t)])
    if step_at is not None:
        after = t >= step_at
        tt = t[after] - step_at
        Y[after, 1] += 6e-4 * (1 - np.exp(-ALPHA * tt) * np.cos(LAM * tt))
        Y[after, 0] += 6e-4 * np.exp(-ALPHA * tt) * np.sin(LAM * tt)
    return Y + noise * rng.standard_normal(Y.shape)


def _fit(t: np.ndarray, Y: np.ndarray):
    fit = fit_damped_mode(t, Y, np.ones(2), ALPHA, LAM)
    assert fit is not None
    return fit


@pytest.mark.parametrize("seed", range(4))
def test_a_step_inside_the_window_is_found_where_it_is_and_noise_alone_finds_none(seed: int) -> None:
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 300.0, 2.6)
    step_at = 60.0 + 10 * seed
    Y = _gyros(t, step_at, rng, 2e-6)
    found = place_step(t, Y, _fit(t, Y), SEARCH)
    assert found is not None and abs(found - step_at) <= 2 * 2.6
    placed = window_step(t, Y, _fit(t, Y), SEARCH, explains=0.0)
    assert placed is not None and placed[1][1] == pytest.approx(6e-4, rel=0.1)  # the new wobble's w_y
    quiet = _gyros(t, None, rng, 2e-6)
    assert place_step(t, quiet, _fit(t, quiet), SEARCH) is None


def test_a_step_too_near_the_end_to_place_waits() -> None:
    """With less than the settling time and a few blocks after it, a step is not placed (its fast modes
    blur where it is); the best place at the edge of what may be placed is no answer either."""
    rng = np.random.default_rng(7)
    t = np.arange(0.0, 120.0, 2.6)
    Y = _gyros(t, 100.0, rng, 2e-6)
    assert place_step(t, Y, _fit(t, Y), SEARCH) is None


def test_a_smooth_misfit_is_not_a_step() -> None:
    """A decay that slows halfway (stick-slip's kind of misfit): the one-mode fit is poor, but a step
    explains little of it."""
    t = np.arange(0.0, 400.0, 2.6)
    alpha = np.where(t < 200.0, 2 * ALPHA, ALPHA)
    env = np.exp(-np.cumsum(alpha) * 2.6)
    Y = np.column_stack([5e-3 * env * np.cos(LAM * t), 5e-3 * env * np.sin(LAM * t)])
    assert place_step(t, Y, _fit(t, Y), SEARCH) is None


def test_the_slow_mode_share_of_the_recent_mean_is_the_exponential_averaged_over_the_span() -> None:
    """slow_mean against the integral of r e^{rate (tau - t_ref)} over the span, done numerically."""

    class Fit:  # the fields slow_mean reads
        real_rate, t_ref = -1 / 70.0, 100.0
        real_amp = np.array([1e-4, -2e-4, 3e-3])

    span, t = 90.0, 130.0
    tau = np.linspace(t - span, t, 200001)
    expected = [a * float(np.mean(np.exp(Fit.real_rate * (tau - Fit.t_ref)))) for a in Fit.real_amp]
    got = slow_mean(True, False, Fit(), span, t)  # type: ignore[arg-type]
    assert got == pytest.approx(expected, rel=1e-6)
    assert slow_mean(False, False, None, span, t) == (0.0, 0.0, 0.0)  # no slow mode predicted
    assert slow_mean(True, False, None, span, t) is None  # predicted, not yet fitted: no split
    assert slow_mean(True, True, Fit(), span, t) is None  # a growing root: the wobble drifts
    dc, sigma = constant_wobble((1.0, 2.0, 3.0), (0.1, 0.1, 0.1), (0.5, 0.5, 0.5), 0.25)  # type: ignore[misc]
    assert dc == (0.5, 1.5, 2.5) and sigma[0] == pytest.approx(math.hypot(0.1, 0.125))


def test_zeta_from_a_constant_wobble_is_eq_40s() -> None:
    """Eq. 46's wobble of a body-fixed torque, put through the monitor's formula, gives Eq. 40's zeta."""
    craft = load_spacecraft("galileo-like")
    mp, K, spin = craft.mass_properties, craft.hinge.k_low, 0.33
    _, w_yw, beta_w = (float(v) for v in theory.bft_wobble(mp, K, spin, 0.5, 0.0))
    assert theory.zeta_from_wobble(mp, spin, beta_w, w_yw) == pytest.approx(
        float(theory.stability_zeta(mp, K, spin)), rel=1e-12
    )


def test_the_spin_is_judged_over_a_nutation_period() -> None:
    """w_z swinging 1 % at the nutation's frequency averages out over a period; a real 2 % spin-up
    does not; nothing is judged before a whole period is held."""
    period, spin = 40.0, 0.6
    means = SpinMean()
    for t in np.arange(1.0, 200.0, 1.0):
        means.add(float(t), spin * (1 + 0.01 * math.sin(2 * math.pi * t / period)), 10)
        got = means.mean_over(float(t), period)
        if t - 1.0 < period:  # the first mean ends at 1 s: a period is held from 41 s on
            assert got is None
        else:
            assert got == pytest.approx(spin, rel=1e-3)
    for t in np.arange(200.0, 300.0, 1.0):
        means.add(float(t), spin * 1.02, 10)
    assert means.mean_over(299.0, period) == pytest.approx(spin * 1.02, rel=1e-9)


def _residual_events(conditions, t, stalled, nutation, requirement, noise_y=1e-6, a_y=1e-3):
    return stall_checks(
        conditions,
        t,
        False,
        True,  # a hinge with stiction
        stalled,
        0.0 if stalled else 1.0,
        0.01,
        nutation,
        a_y,
        noise_y,
        requirement,
        MonitorSettings(),
    )


def test_the_residual_alarm_is_raised_once_a_stall_and_cleared_when_the_damper_moves() -> None:
    """Raised when the residual stands 3 sigma above the requirement, latched while the damper stays
    stalled (whatever the nutation does then), cleared when it moves; never flapping about the line."""
    conditions = Conditions()
    req = math.radians(0.05)
    events = []
    for i in range(40):
        # the stall from estimate 3 on; the residual wobbling either side of the requirement
        nutation = req * (1.2 if i < 20 else (0.98 if i % 2 else 1.03))
        out, _ = _residual_events(conditions, float(i), i >= 3, nutation, req)
        events += [e for e in out if e.type is RESIDUAL_NUTATION_HIGH]
    assert [e.state for e in events] == [EventState.RAISED]
    for i in range(40, 50):
        out, _ = _residual_events(conditions, float(i), False, req * 1.03, req)
        events += [e for e in out if e.type is RESIDUAL_NUTATION_HIGH]
    assert [e.state for e in events] == [EventState.RAISED, EventState.CLEARED]
    assert events[1].values.reason == "damper_moving" and "damper moving again" in events[1].message
    # a residual within its noise of the requirement: not raised
    quiet = Conditions()
    for i in range(20):
        out, _ = _residual_events(quiet, float(i), i >= 3, req * 1.001, req, noise_y=1e-4)
        assert not [e for e in out if e.type is RESIDUAL_NUTATION_HIGH]


def test_predict_judges_the_residual_on_the_cone_the_monitor_measures() -> None:
    """One requirement, one definition: predict's residual is Eq. 44 as the cone's half-angle (the
    paper's axis beside it), its spec inverts that, and the stiction scenario fails it as the monitor's
    alarm says."""
    sc = load_scenario("stiction")
    craft = sc.spacecraft
    mp, spin, t_st = craft.mass_properties, sc.initial.spin_rate, craft.hinge.stiction_torque
    p = predict(mp, craft.hinge.k_low, craft.hinge.damping, spin, craft.j0, t_st, max_residual_nutation=1e-3)
    axis = float(theory.residual_nutation_stiction(mp, spin, t_st))
    assert p.residual_nutation_eq44 == pytest.approx(axis, rel=1e-12)
    assert p.residual_nutation == pytest.approx(axis * float(theory.nutation_axis_ratio(mp)), rel=1e-12)
    assert float(theory.residual_nutation_cone(mp, spin, p.stiction_spec)) == pytest.approx(1e-3, rel=1e-12)
    phase = craft.phases[0]
    (check,) = [c for c in requirement_checks(predict_phase(craft, phase), phase) if "residual" in c.name]
    assert check.value == pytest.approx(float(theory.residual_nutation_cone(mp, phase.spin_rate, t_st)))
    assert not check.passed and "cone" in check.basis


def test_predict_names_the_mode_each_tau_belongs_to() -> None:
    """tau0 (Eq. 34) beside the nutation root's exact tau at b0; the governing mode's at b0 and at its
    optimum; near the boundary the governing mode is the slow real one, and the two differ."""
    craft = load_spacecraft("galileo-like")
    mp, K, spin = craft.mass_properties, craft.hinge.k_low, 0.33
    p = predict(mp, K, craft.hinge.damping, spin)
    modes = exact_modes(mp, K, p.b0, spin)
    assert p.tau_nutation_at_b0 == pytest.approx(float(modes.tau), rel=1e-12)
    assert p.tau_governing_at_b0 == pytest.approx(float(modes.governing_tau), rel=1e-12)
    assert p.tau0 == pytest.approx(p.tau_nutation_at_b0, rel=0.1)  # Eq. 34 is the nutation's
    lean = predict(mp, K, craft.hinge.damping, spin, optima=False)
    reasons = dict(lean.reasons)
    assert math.isnan(lean.tau_nutation_at_b0) and "not computed" in reasons["tau_nutation_at_b0"]
    assert math.isfinite(lean.b0)  # b0 exists: the reason must not say it does not
