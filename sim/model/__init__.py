"""The spacecraft model: bodies, hinge, phases, requirements and the paper's mass properties.

Pure frozen data in SI units. May import: nutmon.schemas.
"""

__all__ = []
