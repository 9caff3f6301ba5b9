"""What an operator looks at: the Rerun view (live or from a recording), the HTML report of a run and
the Foxglove layout.

May import: nutmon.service.recording, nutmon.service.monitor, nutmon.sim, nutmon.schemas.
"""

__all__ = []
