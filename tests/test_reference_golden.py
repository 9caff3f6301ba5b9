"""Golden values against Basilisk (tests/reference/basilisk_hinged_boom.json), explicit tolerances."""

from __future__ import annotations

import numpy as np
import pytest

from nutmon.sim.analysis import theory
from nutmon.sim.analysis.exact import Regime, exact_modes
from support import REFERENCE_CASES, SOLVER_REL, case_mass_properties

MASS_PROPERTIES_REL = 1e-4  # composite A, B, C, J, J', J* vs the reference file (its printed digits)
BASILISK_REL = 2e-3  # exact tau, lambda of Eqs. 7-9 vs Basilisk's nonlinear runs (fitted over a finite run)
REFERENCE_EIGEN_REL = 2e-4  # vs the reference file's own eigenvalues of Eqs. 7-9 (its printed digits)
REFERENCE_PRINTED_ABS = 1e-4  # zeta, A_w11 (dimensionless) as printed in the reference file
REFERENCE_PRINTED_REL = 5e-5  # lambda0, improved lambda (rad/s) as printed
REFERENCE_B0_REL = 1e-4  # b0 (N m s/rad) as printed
REFERENCE_EQ30_REL = 5e-4  # Eq. 30 tau (s) with the OCR'd Eq. 26, as the reference evaluated it


def test_composite_inertia_and_appendage_parameters(ref_case: dict) -> None:
    mp = case_mass_properties(ref_case)
    ref = ref_case["composite"]
    for name, value in (("A", mp.A), ("B", mp.B), ("C", mp.C), ("J", mp.J), ("Jp", mp.Jp), ("Js", mp.Js)):
        assert value == pytest.approx(ref[name], rel=MASS_PROPERTIES_REL), name


def test_exact_linear_tau_and_lambda_match_basilisk(ref_case: dict) -> None:
    mp = case_mass_properties(ref_case)
    modes = exact_modes(mp, ref_case["K"], ref_case["b"], ref_case["Omega"])
    assert int(modes.regime) == Regime.NOMINAL
    assert float(modes.tau) == pytest.approx(ref_case["basilisk"]["tau"], rel=BASILISK_REL)
    assert float(modes.frequency) == pytest.approx(ref_case["basilisk"]["lambda"], rel=BASILISK_REL)
    # and the reference's own eigen-solution, to its printed digits
    assert float(modes.tau) == pytest.approx(ref_case["linear_eqs_7_9_eigen"]["tau"], rel=REFERENCE_EIGEN_REL)
    assert float(modes.frequency) == pytest.approx(
        ref_case["linear_eqs_7_9_eigen"]["lambda"], rel=REFERENCE_EIGEN_REL
    )


def test_stability_parameter_and_wobble_amplification(ref_case: dict) -> None:
    mp = case_mass_properties(ref_case)
    K, Om = ref_case["K"], ref_case["Omega"]
    assert float(theory.stability_zeta(mp, K, Om)) == pytest.approx(
        ref_case["zeta_eq40"], abs=REFERENCE_PRINTED_ABS
    )
    assert float(theory.wobble_amplification(mp, K, Om)) == pytest.approx(
        ref_case["Aw11_eq37"], abs=REFERENCE_PRINTED_ABS
    )


def test_nutation_frequencies_and_b0(ref_case: dict) -> None:
    mp = case_mass_properties(ref_case)
    K, Om, paper = ref_case["K"], ref_case["Omega"], ref_case["paper"]
    assert float(theory.lambda_rigid(mp, Om)) == pytest.approx(paper["lambda0"], rel=REFERENCE_PRINTED_REL)
    lam1 = theory.lambda_improved(mp, K, Om)
    assert float(lam1) == pytest.approx(paper["lambda_improved_one_step"], rel=REFERENCE_PRINTED_REL)
    assert float(theory.damping_b0(mp, K, Om, lam1)) == pytest.approx(
        paper["b0_eq32_with_lambda_improved"], rel=REFERENCE_B0_REL
    )


def test_eq30_reproduces_reference_paper_values_with_eq26_as_printed(ref_case: dict) -> None:
    """The reference evaluated Eq. 26 as printed (last term without 1/C): reproduce it to its digits."""
    mp = case_mass_properties(ref_case)
    K, b, Om, paper = ref_case["K"], ref_case["b"], ref_case["Omega"], ref_case["paper"]
    lam0 = theory.lambda_rigid(mp, Om)
    lam1 = theory.lambda_improved(mp, K, Om)
    tau_l0 = float(theory.tau_closed_form(mp, K, b, Om, lam0, eq26_as_printed=True))
    tau_l1 = float(theory.tau_closed_form(mp, K, b, Om, lam1, eq26_as_printed=True))
    assert tau_l0 == pytest.approx(paper["eq30_tau_with_lambda0"], rel=REFERENCE_EQ30_REL)
    assert tau_l1 == pytest.approx(paper["eq30_tau_with_lambda_improved_one_step"], rel=REFERENCE_EQ30_REL)


def test_corrected_eq26_differs_only_by_the_last_term_and_brackets_exact(ref_case: dict) -> None:
    """With the dimensionally consistent 1/C, Eq. 30 with lambda0 runs short and with the improved lambda
    long, bracketing the exact value (sim/PAPER_NOTES.md); the difference from the printed form is the
    last term."""
    mp = case_mass_properties(ref_case)
    K, b, Om = ref_case["K"], ref_case["b"], ref_case["Omega"]
    lam1 = theory.lambda_improved(mp, K, Om)
    g = theory.coupling_g(mp, Om)
    u = theory.stiffness_u(mp, K, Om, lam1)
    v = b * lam1
    last = (
        ((mp.Jp - mp.J) ** 2 * mp.A / (mp.C - mp.A) + 2 * mp.Jp * (mp.Jp - mp.J))
        * v**2
        * lam1**2
        * g**2
        / (u**2 + v**2) ** 2
    )
    gamma_printed = theory.gamma(mp, K, b, Om, lam1, eq26_as_printed=True)
    gamma_fixed = theory.gamma(mp, K, b, Om, lam1)
    assert float(gamma_printed - gamma_fixed) == pytest.approx(float(last * (1 - 1 / mp.C)), rel=SOLVER_REL)
    tau_exact = float(exact_modes(mp, K, b, Om).tau)
    tau_l0 = float(theory.tau_closed_form(mp, K, b, Om, theory.lambda_rigid(mp, Om)))
    tau_l1 = float(theory.tau_closed_form(mp, K, b, Om, lam1))
    assert tau_l0 < tau_exact < tau_l1


def test_reference_errors_of_eq30_as_stated_in_paper_notes() -> None:
    """sim/PAPER_NOTES.md: Eq. 30 (as the reference evaluated it) ran long by about 0.5 %, 3 % and 17 %."""
    errors = []
    for case in REFERENCE_CASES:
        mp = case_mass_properties(case)
        lam1 = theory.lambda_improved(mp, case["K"], case["Omega"])
        tau30 = theory.tau_closed_form(mp, case["K"], case["b"], case["Omega"], lam1, eq26_as_printed=True)
        errors.append(float(tau30) / float(exact_modes(mp, case["K"], case["b"], case["Omega"]).tau) - 1)
    np.testing.assert_allclose(errors, [0.005, 0.03, 0.17], atol=0.004)
