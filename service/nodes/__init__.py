"""The service's Zenoh shells: the monitor node and the recorder node, the kernel cache they prepare
before serving, and child processes that die with their parent.

May import: nutmon.service.monitor, nutmon.service.recording, nutmon.service.estimators, nutmon.sim,
nutmon.schemas (its bus included).
"""

__all__ = []
