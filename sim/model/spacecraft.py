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
from typing import Literal

import numpy as np

SpringSetting = Literal["low", "high"]
Matrix3 = tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]
Vector3 = tuple[float, float, float]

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
class Hinge:
    """Hinge of the damper: two-position spring, dashpot and stiction.

    k_low, k_high: N m/rad, the two commandable spring constants (spring torque -K beta).
    damping: N m s/rad, dashpot b (torque -b beta_dot). stiction_torque: N m, T_ST.
    """

    k_low: float
    k_high: float
    damping: float
    stiction_torque: float

    def spring(self, setting: SpringSetting) -> float:
        """Spring constant K for a spring setting, N m/rad."""
        return self.k_low if setting == "low" else self.k_high


@dataclass(frozen=True)
class Requirements:
    """Design requirements (Sec. VI): wobble amplification A_w11 (-), time constant (s),
    residual nutation (rad)."""

    max_wobble_amplification: float
    max_time_constant: float
    max_residual_nutation: float


@dataclass(frozen=True)
class Loads:
    """Design loads of a phase for the BFT and TAL wobble (Eqs. 46-48).

    transverse_torque: N m, body-fixed [T_x, T_y] (thruster misalignment, c.m. offset).
    axial_acceleration: m/s^2, Vdot_z during a burn.
    """

    transverse_torque: tuple[float, float] = (0.0, 0.0)
    axial_acceleration: float = 0.0


@dataclass(frozen=True)
class Phase:
    """A mission phase: spin rate (rad/s), spring setting, and the phase's own requirements."""

    name: str
    spin_rate: float
    spring: SpringSetting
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
            if p.spring == "low":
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
