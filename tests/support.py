"""Test helpers: the Basilisk reference cases and small spacecraft builders."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from nutmon.sim.spacecraft import Body1, Body2, MassProperties, mass_properties

REFERENCE = Path(__file__).parent / "reference" / "basilisk_hinged_boom.json"


def diag(values: list[float] | tuple[float, ...]) -> tuple[tuple[float, float, float], ...]:
    return tuple(tuple(float(x) for x in row) for row in np.diag(values))  # type: ignore[return-value]


def bodies_from_case(case: dict) -> tuple[Body1, Body2]:
    b1, b2 = case["body1"], case["body2"]
    return (
        Body1(b1["mass"], diag(b1["inertia_about_own_cm"]), tuple(b1["hinge_from_own_cm"])),
        Body2(b2["mass"], diag(b2["inertia_about_own_cm"]), tuple(b2["cm_from_hinge"])),
    )


def case_mass_properties(case: dict) -> MassProperties:
    return mass_properties(*bodies_from_case(case))


REFERENCE_CASES = json.loads(REFERENCE.read_text())["cases"]


def boom_spacecraft(
    m2: float = 100.0, length: float = 10.0, hinge_y: float = 1.5, body1_inertia=(3000.0, 2600.0, 4600.0)
) -> MassProperties:
    """Body 1 of the reference cases with a uniform thin boom of mass m2 (kg) and length (m)."""
    rod = m2 * length**2 / 12.0
    return mass_properties(
        Body1(2000.0, diag(body1_inertia), (0.0, hinge_y, 0.0)),
        Body2(m2, diag((rod, m2 * 1e-4, rod)), (0.0, length / 2.0, 0.0)),
    )
