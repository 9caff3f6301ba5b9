"""The recorder node: every nutmon message on the bus (or the given key expressions) into an MCAP file.

Subscribers recover what they miss (a pause, a full channel) from the publishers' caches (advanced
pub/sub), and a recorder started late takes the recent past from them; the channels are bounded, so the
memory is too. The loop drains them and writes; SIGINT/SIGTERM finish the file.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from pathlib import Path

import zenoh

from nutmon.schemas.bus import (
    HISTORY_AGE,
    CacheHistory,
    DeclaredKeys,
    node_alive_key,
    reliable_subscriber,
    run_node_until_signal,
)
from nutmon.service.recording.mcap import RecordingWriter

__all__ = ["RecorderNode", "publish_ns", "run_recorder"]

_CHANNEL = 1 << 13  # samples per channel (bounded memory): a full one holds the sender back, who caches
_BATCH = 8192


class RecorderNode:
    def __init__(self, session: zenoh.Session, path: Path, keys: list[str] | None = None) -> None:
        self.session = session
        self.writer = RecordingWriter(path)
        self.keys = keys or ["nutmon/**"]
        self._stop = threading.Event()
        self.ready = threading.Event()
        self.history_samples = 0  # what the caches gave at start

    def stop(self) -> None:
        self._stop.set()

    def run(self) -> RecordingWriter:
        subs = [reliable_subscriber(self.session, k, _CHANNEL, None) for k in self.keys]
        # a recorder started late records the recent past from the caches first (fetched by the node:
        # see CacheHistory), then the live samples, without the ones the history gave
        histories = [CacheHistory(self.session, k, HISTORY_AGE) for k in self.keys]
        token = self.session.liveliness().declare_token(node_alive_key("record"))
        keys = DeclaredKeys(self.session)  # the keys that recur, routed in constant time (a fleet's)
        self.ready.set()
        try:
            while not all(h.done for h in histories) and not self._stop.is_set():
                for h in histories:
                    for sample in h.poll() or []:
                        self.writer.add(
                            str(sample.key_expr),
                            sample.payload.to_bytes(),
                            publish_time_ns=publish_ns(sample),
                        )
                        self.history_samples += 1
                self._stop.wait(0.005)
            while True:
                stopping = self._stop.is_set()
                busy = False
                gated = [h for h in histories if h.gating]
                for sub in subs:
                    # once stopping, what the channel holds now (at most its depth), then no more: a
                    # flood must not keep the recorder from finishing its file
                    for _ in range(_CHANNEL if stopping else _BATCH):
                        sample = sub.try_recv()
                        if sample is None:
                            break
                        busy = True
                        key, payload = str(sample.key_expr), sample.payload.to_bytes()
                        keys.seen(key)
                        if gated and any(h.repeat(key, payload) for h in gated):
                            continue  # the history gave it already
                        self.writer.add(key, payload, publish_time_ns=publish_ns(sample))
                if stopping:
                    break
                if not busy:
                    self.writer.flush_if_due()
                    self._stop.wait(0.005)
        finally:
            token.undeclare()
            keys.close()
            for sub in subs:
                sub.undeclare()
            self.writer.finish()
        return self.writer


def publish_ns(sample: zenoh.Sample) -> int | None:
    """When the publisher sent `sample`, Unix-epoch ns: its Zenoh timestamp (the sending session's
    hybrid logical clock); None if it carries none."""
    ts = sample.timestamp
    return None if ts is None else int(ts.get_time_as_ntp64().as_nanos())


def run_recorder(
    session_config: zenoh.Config, path: Path, keys: list[str], log: Callable[[str], None]
) -> RecordingWriter:
    """Record until SIGINT/SIGTERM; the file is finished on the way out."""
    log(f"nutmon record: writing {path}")
    return run_node_until_signal(session_config, lambda session: RecorderNode(session, path, keys))
