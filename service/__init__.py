"""nutmon.service: the command line (and, later, the monitor, recorder, replay and viewer)."""
