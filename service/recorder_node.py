"""The recorder node: every nutmon message on the bus (or the given key expressions) into an MCAP file.

Subscribers are FIFO channels deep enough that, with publishers using congestion control BLOCK, nothing
is dropped while the recorder runs; the loop drains them and writes; SIGINT/SIGTERM finish the file.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from pathlib import Path

import zenoh

from nutmon.schemas.bus import node_alive_key, run_node_until_signal
from nutmon.service.recording import RecordingWriter

_CHANNEL = 1 << 18
_BATCH = 8192


class RecorderNode:
    def __init__(self, session: zenoh.Session, path: Path, keys: list[str] | None = None) -> None:
        self.session = session
        self.writer = RecordingWriter(path)
        self.keys = keys or ["nutmon/**"]
        self._stop = threading.Event()
        self.ready = threading.Event()

    def stop(self) -> None:
        self._stop.set()

    def run(self) -> RecordingWriter:
        subs = [self.session.declare_subscriber(k, zenoh.handlers.FifoChannel(_CHANNEL)) for k in self.keys]
        token = self.session.liveliness().declare_token(node_alive_key("record"))
        self.ready.set()
        try:
            while True:
                busy = False
                for sub in subs:
                    for _ in range(_BATCH):
                        sample = sub.try_recv()
                        if sample is None:
                            break
                        busy = True
                        self.writer.add(str(sample.key_expr), sample.payload.to_bytes())
                if self._stop.is_set() and not busy:
                    break
                if not busy:
                    self.writer.flush_if_due()
                    self._stop.wait(0.005)
        finally:
            token.undeclare()
            for sub in subs:
                sub.undeclare()
            self.writer.finish()
        return self.writer


def run_recorder(
    session_config: zenoh.Config, path: Path, keys: list[str], log: Callable[[str], None]
) -> RecordingWriter:
    """Record until SIGINT/SIGTERM; the file is finished on the way out."""
    log(f"nutmon record: writing {path}")
    return run_node_until_signal(session_config, lambda session: RecorderNode(session, path, keys))
