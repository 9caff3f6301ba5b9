"""nutmon.service.notebook: nutmon from a notebook, in pandas. `read_recording(path)` gives a
recording's tables; `monitor_frame(data, spacecraft, mapping)` runs the monitor over a DataFrame (or a
table file, or a recording) and gives its estimates, events and housekeeping. README.md beside it has
a worked example (run by tests/test_notebook.py).

Layer: may import ingest, recording, monitor, sim and schemas.
"""

from nutmon.service.notebook.frames import monitor_frame, read_recording

__all__ = ["monitor_frame", "read_recording"]
