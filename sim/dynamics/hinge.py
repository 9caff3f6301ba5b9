"""The hinge as it physically is: the design's until a scenario's hinge_fault breaks it.

The spacecraft file, the configuration the simulator publishes and its acks stay the design's, as a
flight computer's would; the dynamics use this. A two-position spring that is stuck acks its commands
(the simulator reports the setting commanded) and stays where it is.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from nutmon.schemas.types import Spring
from nutmon.sim.files.scenario import Event
from nutmon.sim.model.spacecraft import Hinge

__all__ = ["PhysicalHinge", "fault_values"]


@dataclass
class PhysicalHinge:
    """damping N m s/rad; springs N m/rad per setting; setting: where the spring physically is; stuck:
    commands no longer move it."""

    damping: float
    springs: dict[Spring, float]
    setting: Spring
    stuck: bool = False
    _faults: list[Event] = field(default_factory=list, repr=False)

    @classmethod
    def of(cls, hinge: Hinge, setting: Spring) -> PhysicalHinge:
        return cls(hinge.damping, {Spring.LOW: hinge.k_low, Spring.HIGH: hinge.k_high}, Spring(setting))

    @property
    def K(self) -> float:
        """The spring constant in effect, N m/rad."""
        return self.springs[self.setting]

    def commanded(self, setting: Spring) -> None:
        """A spring command the simulator acked: obeyed unless the spring is stuck."""
        if not self.stuck:
            self.setting = Spring(setting)

    def broken(self, e: Event) -> None:
        """A hinge_fault event: the dashpot and springs from now on, and whether the spring sticks."""
        if e.damping is not None:
            self.damping = e.damping
        if e.k_low is not None:
            self.springs[Spring.LOW] = e.k_low
        if e.k_high is not None:
            self.springs[Spring.HIGH] = e.k_high
        if e.spring_stuck is not None:
            self.stuck = e.spring_stuck


def fault_values(hinge: Hinge, events: tuple[Event, ...]) -> tuple[set[float], set[float]]:
    """Every spring constant and dashpot constant the hinge has over a run (N m/rad, N m s/rad): the
    design's and its faults' (the integration step must resolve the fastest of them)."""
    faults = [e for e in events if e.kind == "hinge_fault"]
    springs = {hinge.k_low, hinge.k_high} | {k for e in faults for k in (e.k_low, e.k_high) if k is not None}
    dampings = {hinge.damping} | {e.damping for e in faults if e.damping is not None}
    return springs, dampings
