"""The nonlinear two-body dynamics against physics: conservation, the energy budget (Eq. 16), Basilisk,
the exact linear analysis, a rigid-body integrator at large angles, wobble equilibria and stiction."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from nutmon.sim.analysis import theory
from nutmon.sim.analysis.exact import exact_modes
from nutmon.sim.dynamics import nonlinear as dyn
from nutmon.sim.dynamics.linear import LinearStepper
from nutmon.sim.files.spacecraft_file import load_spacecraft
from nutmon.sim.model.spacecraft import Body2, composite_inertia
from support import REFERENCE_CASES, bodies_from_case, fit_damped_sinusoid

NONLINEAR_VS_REFERENCE_REL = 5e-3  # tau, lambda fitted to our nonlinear run vs Basilisk's and the exact ones
STICTION_RESIDUAL_REL = 0.1  # simulated residual nutation after the stall vs Eq. 44


GALILEO = load_spacecraft("galileo-like")
P_GALILEO = dyn.body_parameters(GALILEO.body1, GALILEO.body2)
SCIENCE = GALILEO.phase("science").spin_rate


def _h_and_energy(p, tr: dyn.Trajectory, K: float) -> tuple[np.ndarray, np.ndarray]:
    h, e = dyn.batch_outputs(p, tr.x, np.full(len(tr.x), K))
    return h, e


def test_undamped_run_conserves_momentum_and_energy() -> None:
    """b = 0, no torque: |H| and E conserved to 1e-9 over 1000 s; H fixed in inertial space."""
    x0 = dyn.initial_state((0.004, -0.002, SCIENCE), beta=0.01, beta_rate=0.002)
    K = GALILEO.hinge.k_low
    tr = dyn.simulate(P_GALILEO, x0, dyn.make_inputs(K, 0.0), 1000.0, 0.05, 20)
    h, e = _h_and_energy(P_GALILEO, tr, K)
    h_norm = np.linalg.norm(h, axis=1)
    assert np.max(np.abs(h_norm / h_norm[0] - 1)) < 1e-9
    assert np.max(np.abs(e / e[0] - 1)) < 1e-9
    h_inertial = np.einsum("nij,nj->ni", dyn.quaternion_to_matrix(tr.x[:, 0:4]), h)
    assert np.max(np.linalg.norm(h_inertial - h_inertial[0], axis=1)) / h_norm[0] < 1e-8
    assert np.ptp(tr.beta) > 0.01  # the hinge did move


@pytest.mark.parametrize("case", REFERENCE_CASES, ids=[c["name"] for c in REFERENCE_CASES])
def test_energy_lost_equals_dashpot_work_eq16(case: dict) -> None:
    p = dyn.body_parameters(*bodies_from_case(case))
    x0 = dyn.initial_state((0.02 * case["Omega"], 0.0, case["Omega"]))
    tr = dyn.simulate(p, x0, dyn.make_inputs(case["K"], case["b"]), 400.0, 0.05, 10)
    _, e = _h_and_energy(p, tr, case["K"])
    dissipated = tr.x[:, 9]  # integral of b beta_dot^2 dt
    assert dissipated[-1] > 0.5 * (e[0] - e[-1]) > 0
    np.testing.assert_allclose(e[0] - e, dissipated, rtol=1e-6, atol=1e-9 * e[0])


@pytest.mark.parametrize("case", REFERENCE_CASES, ids=[c["name"] for c in REFERENCE_CASES])
def test_fitted_tau_and_frequency_match_basilisk(case: dict) -> None:
    p = dyn.body_parameters(*bodies_from_case(case))
    Om = case["Omega"]
    T = case["basilisk"]["simulated_s"]
    tr = dyn.simulate(
        p, dyn.initial_state((0.02 * Om, 0.0, Om)), dyn.make_inputs(case["K"], case["b"]), T, 0.05, 4
    )
    keep = tr.t > 0.1 * T  # after the fast appendage mode has died out, as the reference did
    tau, lam = fit_damped_sinusoid(
        tr.t[keep], tr.rates[keep, 1], case["basilisk"]["tau"], case["basilisk"]["lambda"]
    )
    assert tau == pytest.approx(case["basilisk"]["tau"], rel=NONLINEAR_VS_REFERENCE_REL)
    assert lam == pytest.approx(case["basilisk"]["lambda"], rel=NONLINEAR_VS_REFERENCE_REL)


@pytest.mark.parametrize("phase", ["science", "orbit-insertion"])
def test_small_amplitude_nonlinear_run_matches_exact_linear_analysis(phase: str) -> None:
    mp, ph = GALILEO.mass_properties, GALILEO.phase(phase)
    K, b, Om = GALILEO.hinge.spring(ph.spring), GALILEO.hinge.damping, ph.spin_rate
    modes = exact_modes(mp, K, b, Om)
    tau, lam = float(modes.tau), float(modes.frequency)
    duration = min(3 * tau, 3000.0)
    x0 = dyn.initial_state((1e-4 * Om, 0.0, Om))
    tr = dyn.simulate(P_GALILEO, x0, dyn.make_inputs(K, b), duration, 0.05, 4)
    keep = tr.t > 60.0
    fit_tau, fit_lam = fit_damped_sinusoid(tr.t[keep], tr.rates[keep, 1], tau, lam)
    assert fit_tau == pytest.approx(tau, rel=NONLINEAR_VS_REFERENCE_REL)
    assert fit_lam == pytest.approx(lam, rel=NONLINEAR_VS_REFERENCE_REL)


def test_linear_model_reproduces_the_nonlinear_one_at_small_amplitude() -> None:
    mp = GALILEO.mass_properties
    K, b, Om = GALILEO.hinge.k_low, GALILEO.hinge.damping, SCIENCE
    x0 = dyn.initial_state((2e-5, -1e-5, Om), beta=1e-5)
    tr = dyn.simulate(P_GALILEO, x0, dyn.make_inputs(K, b), 600.0, 0.05, 2)
    lin = LinearStepper.build(mp, K, b, Om, 0.1).run(
        np.array([2e-5, -1e-5, 1e-5, 0.0]), np.zeros(3), len(tr.t) - 1
    )
    nonlinear = np.column_stack([tr.rates[1:, 0], tr.rates[1:, 1], tr.beta[1:], tr.beta_rate[1:]])
    scale = np.max(np.abs(nonlinear), axis=0)
    assert np.max(np.abs(lin - nonlinear) / scale) < 2e-3
    assert np.max(np.abs(tr.rates[:, 2] / Om - 1)) < 1e-6  # w_z = Omega: Eq. 2


def test_locked_hinge_at_large_angle_is_the_rigid_body_of_the_deflected_inertia() -> None:
    """Lock the boom at 35 deg and tumble with 20 deg of nutation: the run must equal Euler's equations
    for the composite inertia of the deflected spacecraft (an independent rigid-body integration)."""
    beta = math.radians(35.0)
    c, s = math.cos(beta), math.sin(beta)
    R = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    b1, b2 = GALILEO.body1, GALILEO.body2
    deflected = Body2(b2.mass, tuple(map(tuple, R @ np.asarray(b2.inertia) @ R.T)), tuple(R @ b2.R2))  # type: ignore[arg-type]
    inertia = composite_inertia(b1, deflected)
    w0 = np.array([0.06, -0.04, 0.3])
    x0 = dyn.initial_state(w0, beta=beta)
    tr = dyn.simulate(P_GALILEO, x0, dyn.make_inputs(100.0, 50.0), 200.0, 0.01, 10, mode=dyn.LOCKED)

    def euler(_t, w):
        return np.linalg.solve(inertia, -np.cross(w, inertia @ w))

    ref = solve_ivp(euler, (0, 200.0), w0, t_eval=tr.t, rtol=1e-11, atol=1e-13, method="DOP853")
    np.testing.assert_allclose(tr.rates, ref.y.T, atol=1e-7)
    assert np.all(tr.beta == beta) and np.all(tr.beta_rate == 0.0)


def test_free_hinge_at_large_angles_conserves_momentum_and_energy() -> None:
    """Large beta and rates exercise every dM/dbeta term: an error there breaks conservation."""
    x0 = dyn.initial_state((0.2, -0.15, 0.5), beta=0.6, beta_rate=-0.3)
    K = 50.0
    tr = dyn.simulate(P_GALILEO, x0, dyn.make_inputs(K, 0.0), 300.0, 0.005, 100)
    h, e = _h_and_energy(P_GALILEO, tr, K)
    assert np.ptp(tr.beta) > 0.5
    assert np.max(np.abs(np.linalg.norm(h, axis=1) / np.linalg.norm(h[0]) - 1)) < 1e-9
    assert np.max(np.abs(e / e[0] - 1)) < 1e-9


def _stays_at(x0: np.ndarray, inputs: np.ndarray, duration: float = 300.0) -> dyn.Trajectory:
    return dyn.simulate(P_GALILEO, x0, inputs, duration, 0.05, 20)


def test_body_fixed_torque_wobble_is_an_equilibrium_eq46() -> None:
    mp, K, Om = GALILEO.mass_properties, GALILEO.hinge.k_low, SCIENCE
    Tx, Ty = 0.5, -0.3
    w_xw, w_yw, beta_w = (float(v) for v in theory.bft_wobble(mp, K, Om, Tx, Ty))
    tr = _stays_at(
        dyn.initial_state((w_xw, w_yw, Om), beta=beta_w), dyn.make_inputs(K, 1400.0, torque=(Tx, Ty, 0))
    )
    assert np.max(np.abs(tr.beta - beta_w)) < 2e-3 * abs(beta_w)
    assert np.max(np.abs(tr.rates[:, 1] - w_yw)) < 2e-3 * abs(w_yw)
    assert np.max(np.abs(tr.rates[:, 0] - w_xw)) < 2e-3 * abs(w_xw)


def test_axial_acceleration_makes_the_tal_wobble_of_eqs_47_48() -> None:
    """The burn is a force on body 1's c.m.; the hinge torque and the wobble come from the physics."""
    ph = GALILEO.phase("orbit-insertion")
    mp, K, Om, acc = GALILEO.mass_properties, GALILEO.hinge.k_high, ph.spin_rate, 0.2
    _, w_yw, beta_w = (float(v) for v in theory.tal_wobble(mp, K, Om, acc))
    force = (0.0, 0.0, (mp.m1 + mp.m2) * acc)
    aligned = dyn.system_cm_point(GALILEO.body1, GALILEO.body2)  # thrust line through the system c.m.
    inputs = dyn.make_inputs(K, 1400.0, force=force, force_point=aligned)
    tr = _stays_at(dyn.initial_state((0.0, w_yw, Om), beta=beta_w), inputs)
    assert np.max(np.abs(tr.beta - beta_w)) < 2e-3 * abs(beta_w)
    assert np.max(np.abs(tr.rates[:, 1] - w_yw)) < 2e-3 * abs(w_yw)
    # without the force the same state is not an equilibrium
    free = _stays_at(dyn.initial_state((0.0, w_yw, Om), beta=beta_w), dyn.make_inputs(K, 1400.0))
    assert np.max(np.abs(free.beta - beta_w)) > 0.5 * abs(beta_w)
    # a thrust line through body 1's c.m. misses the system c.m. by mu2 d: its torque T_x adds BFT wobble
    offset = dyn.make_inputs(K, 1400.0, force=force)
    tx = -(mp.m2 / (mp.m1 + mp.m2)) * (GALILEO.body1.hinge_position[1] + mp.R2y) * force[2]
    w_xw, w_yw2, beta_w2 = (
        float(v) for v in theory.wobble_dc(mp, K, Om, tx, 0.0, float(theory.tal_torque(mp, acc)))
    )
    tr2 = _stays_at(dyn.initial_state((w_xw, w_yw2, Om), beta=beta_w2), offset)
    assert np.max(np.abs(tr2.beta - beta_w2)) < 2e-3 * abs(beta_w2)


def test_stiction_leaves_the_eq44_residual_and_the_hinge_sticks() -> None:
    mp, K, b, Om, t_st = GALILEO.mass_properties, GALILEO.hinge.k_low, 1466.0, SCIENCE, 0.5
    x0 = dyn.initial_state((0.0, 0.0069, Om))  # about 1 deg of nutation
    tr = dyn.simulate(P_GALILEO, x0, dyn.make_inputs(K, b, t_st), 1500.0, 0.05, 2)
    last = tr.t > 1300.0
    w_y = tr.rates[last, 1]
    residual = mp.B * 0.5 * np.ptp(w_y) / (mp.C * Om)  # Eq. 42: nutation angle from the w_yn amplitude
    eq44 = float(theory.residual_nutation_stiction(mp, Om, t_st))
    assert residual == pytest.approx(eq44, rel=STICTION_RESIDUAL_REL)
    assert np.mean(tr.mode[last] == dyn.STUCK) > 0.5
    stuck = tr.mode == dyn.STUCK
    assert np.all(tr.beta_rate[stuck] == 0.0)
    assert tr.x[-1, 10] > 0  # friction dissipated energy while slipping


def test_stuck_hinge_breaks_free_under_a_large_torque() -> None:
    K, Om = GALILEO.hinge.k_low, SCIENCE
    x0 = dyn.initial_state((0.0, 0.0, Om))
    small = dyn.simulate(
        P_GALILEO, x0, dyn.make_inputs(K, 1400.0, 50.0, torque=(0.1, 0, 0)), 20.0, 0.05, 1, dyn.STUCK
    )
    assert np.all(small.mode == dyn.STUCK) and np.all(small.beta == 0.0)
    big = dyn.simulate(
        P_GALILEO, x0, dyn.make_inputs(K, 1400.0, 0.01, torque=(5.0, 0, 0)), 20.0, 0.05, 1, dyn.STUCK
    )
    assert np.any(big.mode == dyn.SLIP) and np.ptp(big.beta) > 1e-4
