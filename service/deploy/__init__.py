"""The two-site deployment: Zenoh router and node configurations, access control, credentials and
certificates (`config`); the files it writes for the shipped example are in `deployment/`.

May import: nutmon.schemas.
"""

__all__ = []
