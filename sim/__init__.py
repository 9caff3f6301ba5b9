"""nutmon.sim: the spacecraft model, the paper's analysis, the dynamics and the simulator node.

Layers, each a folder; imports point down only, and never into nutmon.service:

    node.py       the simulator node on Zenoh                         everything below, schemas.bus
    dynamics/     nonlinear and linear dynamics, sensors, the runner   files, analysis, model, schemas
    files/        the spacecraft and scenario files (TOML)             analysis, model, schemas
    analysis/     the paper's closed forms, the exact linear analysis, predictions, the design tool
                                                                       model, schemas
    model/        the spacecraft: bodies, hinge, phases, mass properties   schemas
    presets/, scenarios/   data: built-in spacecraft and shipped scenarios
"""

__all__ = []
