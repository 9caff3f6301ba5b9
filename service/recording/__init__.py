"""Recordings: the MCAP writer and readers (crash-tolerant, self-describing), and the monitor run
over a recording offline.

May import: nutmon.service.monitor, nutmon.sim, nutmon.schemas.
"""

__all__ = []
