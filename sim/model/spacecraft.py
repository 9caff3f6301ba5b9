"""Spacecraft description: body 1 (bus), body 2 (appendage), hinge, mission phases, requirements.

Pure data: frozen dataclasses in SI units, and the derived inertia quantities of the paper
(composite A, B, C about the system centre of mass, reduced mass, J, J', J*). No I/O here; the
TOML reader is `nutmon.sim.files.spacecraft_file`.

Axes and signs follow the paper (D1-D6, R1-R4) as verified in sim/PAPER_NOTES.md: X along the hinge line,
Y2 along the boom (body 2's minimum-inertia axis), Z the spin axis; R1 runs from the hinge point to
body 1's centre of mass, R2 from the hinge point to body 2's centre of mass.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from nutmon.schemas.documents import Hinge, Loads
from nutmon.schemas.types import Spring, Vector3

__all__ = [
    "RPM",
    "Body1",
    "Body2",
    "Hinge",
    "Loads",
    "MassProperties",
    "Matrix3",
    "Phase",
    "Requirements",
    "Spacecraft",
    "composite_inertia",
    "mass_properties",
]

Matrix3 = tuple[Vector3, Vector3, Vector3]

RPM = 2.0 * np.pi / 60.0  # rad/s per rpm


@dataclass(frozen=True)
class Body1:
    """The spacecraft without the appendage.

    mass: kg. inertia: kg m^2 about its own centre of mass, body 1 axes.
    hinge_position: m, the hinge point seen from body 1's centre of mass (= -R1).
    """

    mass: float
    inertia: Matrix3
    hinge_position: Vector3

    @property
    def R1(self) -> np.ndarray:
        """Vector from the hinge point to body 1's centre of mass, m (paper D5)."""
        return -np.asarray(self.hinge_position, dtype=float)


@dataclass(frozen=True)
class Body2:
    """The appendage (boom).

    mass: kg. inertia: kg m^2 about its own centre of mass, body 2 axes (diagonal by R1, R4).
    cm_from_hinge: m, R2 = vector from the hinge point to body 2's centre of mass (paper D6).
    """

    mass: float
    inertia: Matrix3
    cm_from_hinge: Vector3

    @property
    def R2(self) -> np.ndarray:
        return np.asarray(self.cm_from_hinge, dtype=float)


@dataclass(frozen=True)
class Requirements:
    """Design requirements (Sec. VI): wobble amplification A_w11 (-), time constant (s), residual
    nutation (rad, the nutation cone's half-angle: the angle the monitor measures)."""

    max_wobble_amplification: float
    max_time_constant: float
    max_residual_nutation: float


@dataclass(frozen=True)
class Phase:
    """A mission phase: spin rate (rad/s), spring setting, and the phase's own requirements."""

    name: str
    spin_rate: float
    spring: Spring
    requirements: Requirements
    loads: Loads = field(default_factory=Loads)
    optimize_damping: bool = False

    @property
    def spin_rate_rpm(self) -> float:
        return self.spin_rate / RPM


@dataclass(frozen=True)
class MassProperties:
    """Inertia quantities of the paper, SI (kg, m, kg m^2), composite values with beta = 0.

    A, B, C: composite inertia about the system centre of mass, along X, Y, Z.
    Ixy, Ixz, Iyz: off-diagonal entries of the composite inertia matrix as the paper writes it
        (the matrix entry, = -sum m x y), kg m^2.
    m: reduced mass m1 m2/(m1 + m2). J, Jp (J'), Js (J*): appendage parameters (Nomenclature).
    """

    A: float
    B: float
    C: float
    Ixy: float
    Ixz: float
    Iyz: float
    m1: float
    m2: float
    m: float
    R1y: float
    R2y: float
    I2xx: float
    I2yy: float
    I2zz: float
    J: float
    Jp: float
    Js: float


@dataclass(frozen=True)
class Spacecraft:
    """A spacecraft description: the two bodies, hinge, J0, phases and requirements."""

    id: str
    name: str
    description: str
    body1: Body1
    body2: Body2
    hinge: Hinge
    j0: float  # kg m^2, other flexibility on the (1,1) term of A_w (Eq. 38)
    phases: tuple[Phase, ...]
    requirements: Requirements
    warnings: tuple[str, ...] = ()

    @property
    def mass_properties(self) -> MassProperties:
        return mass_properties(self.body1, self.body2)

    def phase(self, name: str) -> Phase:
        for p in self.phases:
            if p.name == name:
                return p
        raise KeyError(f"no phase named {name!r}; phases: {', '.join(p.name for p in self.phases)}")

    @property
    def damping_phase(self) -> Phase:
        """The phase the dashpot is optimised for (Sec. VI.C); the first low-spring phase by default."""
        for p in self.phases:
            if p.optimize_damping:
                return p
        for p in self.phases:
            if p.spring == Spring.LOW:
                return p
        return self.phases[0]


def composite_inertia(body1: Body1, body2: Body2) -> np.ndarray:
    """Inertia of the whole spacecraft about the system centre of mass, beta = 0, kg m^2 (3x3).

    Parallel-axis theorem with the reduced mass: the two bodies' own inertias plus
    m (|r|^2 E - r r^T), r = R2 - R1 the vector from body 1's to body 2's centre of mass.
    """
    m = body1.mass * body2.mass / (body1.mass + body2.mass)
    r = body2.R2 - body1.R1
    return (
        np.asarray(body1.inertia, dtype=float)
        + np.asarray(body2.inertia, dtype=float)
        + m * (r @ r * np.eye(3) - np.outer(r, r))
    )


def mass_properties(body1: Body1, body2: Body2) -> MassProperties:
    """Composite A, B, C and the appendage parameters J, J', J* (Nomenclature; sim/PAPER_NOTES.md)."""
    m = body1.mass * body2.mass / (body1.mass + body2.mass)
    inertia = composite_inertia(body1, body2)
    I2 = np.asarray(body2.inertia, dtype=float)
    R1y = float(body1.R1[1])
    R2y = float(body2.R2[1])
    lever = m * R2y * (R2y - R1y)
    return MassProperties(
        A=float(inertia[0, 0]),
        B=float(inertia[1, 1]),
        C=float(inertia[2, 2]),
        Ixy=float(inertia[0, 1]),
        Ixz=float(inertia[0, 2]),
        Iyz=float(inertia[1, 2]),
        m1=body1.mass,
        m2=body2.mass,
        m=m,
        R1y=R1y,
        R2y=R2y,
        I2xx=float(I2[0, 0]),
        I2yy=float(I2[1, 1]),
        I2zz=float(I2[2, 2]),
        J=float(I2[2, 2] - I2[1, 1] + lever),
        Jp=float(I2[0, 0] + lever),
        Js=float(I2[0, 0] + m * R2y**2),
    )
