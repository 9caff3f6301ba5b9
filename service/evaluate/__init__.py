"""The scorecard: the monitor run over scenario classes x gyro noise x seeds, scored against the
exact analysis and the simulator's truth.

May import: nutmon.service.monitor, nutmon.sim, nutmon.schemas.
"""
