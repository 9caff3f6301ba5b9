"""The simulator's core: the nonlinear two-body dynamics (numba kernels), the exact linear model,
the sensors, the runner (a deterministic state machine over a scenario) and its messages.

May import: nutmon.sim.files, nutmon.sim.analysis, nutmon.sim.model, nutmon.schemas.
"""

__all__ = []
