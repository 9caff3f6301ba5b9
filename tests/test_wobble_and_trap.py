"""Wobble (Eq. 6, 37, 46, 48) against the steady state of Eqs. 3-5 solved numerically, and the
trap-state product of inertia (Eq. 45) against the composite inertia of a deflected boom."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nutmon.sim.analysis import theory
from nutmon.sim.files.spacecraft_file import load_spacecraft
from nutmon.sim.model.spacecraft import Body2, composite_inertia
from support import IDENTITY_REL, SOLVER_REL, boom_spacecraft

torque = st.floats(-5.0, 5.0)


def steady_state(mp, K: float, Om: float, Tx: float, Ty: float, Tb: float) -> np.ndarray:
    """Eqs. 3-5 with all time derivatives zero: a 3x3 linear system in (w_x, w_y, beta)."""
    M = np.array(
        [
            [0.0, (mp.C - mp.B) * Om, mp.J * Om**2],  # Eq. 3
            [(mp.A - mp.C) * Om, 0.0, 0.0],  # Eq. 4
            [0.0, mp.J * Om, K + mp.J * Om**2],  # Eq. 5
        ]
    )
    return np.linalg.solve(M, [Tx, Ty, Tb])


@settings(max_examples=50, deadline=None)
@given(st.floats(5.0, 120.0), st.floats(1.0, 12.0), st.floats(0.0, 2000.0), torque, torque, torque)
def test_eq6_is_the_steady_state_of_eqs_3_to_5(m2, rpm, K, Tx, Ty, Tb) -> None:
    mp = boom_spacecraft(m2, 10.0)
    Om = rpm * 2 * np.pi / 60
    expected = steady_state(mp, K, Om, Tx, Ty, Tb)
    got = np.array([float(x) for x in theory.wobble_dc(mp, K, Om, Tx, Ty, Tb)])
    np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-15)


def test_bft_wobble_amplification_is_eq37() -> None:
    """w_yw of the flexible craft over that of the rigid one (beta locked) is A_w11 (Eqs. 36-37, 46)."""
    mp, Om, K, Tx = boom_spacecraft(80.0, 10.0), 0.6, 150.0, 1.3
    _, w_yw, _ = theory.bft_wobble(mp, K, Om, Tx, 0.0)
    rigid = Tx / (Om * (mp.C - mp.B))
    assert float(w_yw) / rigid == pytest.approx(
        float(theory.wobble_amplification(mp, K, Om)), rel=IDENTITY_REL
    )


def test_tal_wobble_is_eq6_with_the_eq47_torque() -> None:
    craft = load_spacecraft("galileo-like")
    mp, phase = craft.mass_properties, craft.phase("orbit-insertion")
    K, Om, acc = craft.hinge.k_high, phase.spin_rate, phase.loads.axial_acceleration
    Tb = float(theory.tal_torque(mp, acc))
    assert Tb == pytest.approx(-mp.m2 * mp.R2y * acc)
    expected = steady_state(mp, K, Om, 0.0, 0.0, Tb)
    np.testing.assert_allclose([float(x) for x in theory.tal_wobble(mp, K, Om, acc)], expected, rtol=1e-12)


def _rot_x(beta: float) -> np.ndarray:
    c, s = np.cos(beta), np.sin(beta)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


@pytest.mark.parametrize("beta", [1e-3, -2e-3, 5e-3])
def test_trap_state_product_of_inertia_eq45(beta: float) -> None:
    """Deflect the boom by beta about the hinge (X): the composite I_yz entry changes by -J beta."""
    craft = load_spacecraft("galileo-like")
    b1, b2 = craft.body1, craft.body2
    R = _rot_x(beta)
    deflected = Body2(
        b2.mass,
        tuple(map(tuple, R @ np.asarray(b2.inertia) @ R.T)),  # type: ignore[arg-type]
        tuple(R @ b2.R2),  # type: ignore[arg-type]
    )
    d_iyz = composite_inertia(b1, deflected)[1, 2] - composite_inertia(b1, b2)[1, 2]
    predicted = float(theory.trap_state_product_of_inertia(craft.mass_properties, beta))
    assert d_iyz == pytest.approx(predicted, rel=10 * abs(beta))  # first order in beta


def test_wobble_angle_from_eq19() -> None:
    mp, Om = boom_spacecraft(50.0, 8.0), 1.0
    w_xw, w_yw, beta_w = 1e-4, -2e-4, 3e-3
    H = np.array([mp.A * w_xw, mp.B * w_yw - mp.J * beta_w * Om, mp.C * Om])  # Eq. 19, first order
    angle = np.arccos(H[2] / np.linalg.norm(H))
    # Python floats take the scalar path (math), arrays numpy's: both Eq. 19's angle
    assert theory.wobble_angle(mp, Om, w_xw, w_yw, beta_w) == pytest.approx(angle, rel=SOLVER_REL)
    arrays = theory.wobble_angle(mp, np.array([Om]), np.array([w_xw]), np.array([w_yw]), np.array([beta_w]))
    assert arrays.shape == (1,) and float(arrays[0]) == pytest.approx(angle, rel=SOLVER_REL)
