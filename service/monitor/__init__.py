"""The monitor core: per-spacecraft estimation, predictions, checks and events, on message time.

Pure (no I/O, no wall clock, deterministic): messages in, message structs out. The design of the
estimators is in README.md beside this file.

May import: nutmon.service.estimators, nutmon.sim (model, analysis, files), nutmon.schemas (not its bus).
"""

from nutmon.service.monitor.core import (
    BoundedDict,
    CraftMonitor,
    FileDescription,
    HingeState,
    Monitor,
    Outputs,
    UnknownCraft,
    check_telemetry,
    decode_telemetry,
    parse_telemetry,
)
from nutmon.service.monitor.settings import MonitorSettings

__all__ = [
    "BoundedDict",
    "CraftMonitor",
    "FileDescription",
    "HingeState",
    "Monitor",
    "MonitorSettings",
    "Outputs",
    "UnknownCraft",
    "check_telemetry",
    "decode_telemetry",
    "parse_telemetry",
]
