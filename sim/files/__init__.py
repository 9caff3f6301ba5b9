"""The input files: the spacecraft and scenario TOML formats, read into the model with every problem
said (`field: message [rule]`).

May import: nutmon.sim.analysis, nutmon.sim.model, nutmon.schemas.
"""

__all__ = []
