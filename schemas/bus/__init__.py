"""The bus plumbing every nutmon node shares, simulator and service alike (thin adapter; no message logic).

It lives beside the contract (`nutmon.schemas`) because both sides of the bus import it and neither owns
it: the session configuration and its command-line options, the signal-aware node runner, the node
liveliness tokens that order start-up, and free loopback ports.

Default, with no endpoints given: loopback only, multicast scouting off, and the first node to start
listens on the hub port (tcp/127.0.0.1:7447) while later nodes connect to it; peers then find each
other through the hub (gossip). --listen/--connect endpoints or a zenoh config file replace that.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import queue
import re
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, Protocol

import msgspec
import zenoh
import zenoh.ext as zext

from nutmon.schemas.codec import ROOT
from nutmon.schemas.errors import UsageError
from nutmon.schemas.messages import Stamp

__all__ = [
    "HUB",
    "HUB_PORT",
    "CacheHistory",
    "add_bus_arguments",
    "config_from_args",
    "free_port",
    "message_seq",
    "node_alive_key",
    "on_stop_signals",
    "open_session",
    "port_free",
    "read_credentials",
    "reliable_publisher",
    "reliable_subscriber",
    "run_node_until_signal",
    "session_config",
    "wait_for_node",
    "wait_for_peers",
]

HUB_PORT = 7447
# where a node's Zenoh credentials come from when --credentials is not given (never the command line:
# it shows in `ps` to every local user)
CREDENTIALS_ENV = "NUTMON_ZENOH_CREDENTIALS"  # a file: one line USER:PASSWORD
USER_ENV, PASSWORD_ENV = "NUTMON_ZENOH_USER", "NUTMON_ZENOH_PASSWORD"
HUB = f"tcp/127.0.0.1:{HUB_PORT}"
# wall s of history a late joiner (a restarted monitor or recorder) takes from the publishers' caches
HISTORY_AGE = 60.0
# batches in a link's data queue: 16 (zenoh's most) absorbs a simulator's burst of 2,000 samples, where
# the default 2 dropped 6 % of a 20,000-sample burst on loopback here
_DATA_QUEUE = 16


def add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("Zenoh bus")
    group.add_argument("--zenoh-config", type=Path, metavar="FILE", help="a zenoh JSON5 configuration file")
    group.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)",
    )
    group.add_argument(
        "--listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="endpoint to listen on, e.g. tcp/127.0.0.1:7448 (repeatable)",
    )
    group.add_argument(
        "--credentials",
        type=Path,
        metavar="FILE",
        help=f"Zenoh user and password, one line USER:PASSWORD (default: ${CREDENTIALS_ENV}, or "
        f"${USER_ENV} and ${PASSWORD_ENV}); never give the password itself on the command line",
    )


def port_free(port: int) -> bool:
    """Whether a listener could take TCP `port` on 127.0.0.1 now. With SO_REUSEADDR, as Zenoh's listener
    binds: without it, the closed connections of a session that has just stopped (TIME_WAIT, a minute)
    made the port look taken, so a second `nutmon up` joined a bus no one held."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
        return True


_EPHEMERAL = Path("/proc/sys/net/ipv4/ip_local_port_range")
_LISTEN_PORTS = (20000, 32767)  # below Linux's default ephemeral range (32768-60999), above the services'


def _listen_range() -> tuple[int, int]:
    """Ports to listen on that no outgoing connection takes: below the kernel's ephemeral range."""
    lo, hi = _LISTEN_PORTS
    try:
        first = int(_EPHEMERAL.read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return lo, hi
    return (lo, min(hi, first - 1)) if first - 1 > lo + 1000 else (1024 + 1000, max(first - 1, 3024))


_next_pick = {"pid": -1, "at": 0}  # this process's walk through the listening range (see `free_port`)


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago, outside the kernel's ephemeral range: a port
    the kernel hands out (bind to 0) is also what it hands the next outgoing connection as its source
    port, and under load one of the many Zenoh sessions' connections took it before the node that was
    to listen on it had bound it (CI: nutmon up's simulator, 'Address already in use'). Each process
    walks the range from its own place (its pid, hashed), so processes picking at once pick apart."""
    lo, hi = _listen_range()
    span = hi - lo + 1
    if _next_pick["pid"] != os.getpid():  # a new process (a fork too) starts its own walk
        _next_pick.update(pid=os.getpid(), at=(os.getpid() * 2654435761) % span)
    for _ in range(span):
        port = lo + _next_pick["at"] % span
        _next_pick["at"] += 1
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
            return port
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:  # every one taken: the kernel's choice
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def node_alive_key(role: str, instance: str | int | None = None) -> str:
    """The liveliness token of a running node: nutmon/.nodes/<role>/<pid>; '.' keeps it apart from the
    spacecraft ids (letters, digits, '-', '_'). `instance` None gives the key expression of any."""
    return f"{ROOT}/.nodes/{role}/{os.getpid() if instance is None else instance}"


def wait_for_node(
    session: zenoh.Session, role: str, timeout: float, alive: Callable[[], bool] = lambda: True
) -> bool:
    """Wait until some node of `role` has declared its liveliness token (True), the time runs out or
    `alive()` says the process that should declare it has gone (False)."""
    key = f"{ROOT}/.nodes/{role}/*"
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and alive():
        for reply in session.liveliness().get(key, timeout=0.25):
            if reply.ok is not None:
                return True
        time.sleep(0.05)
    return False


_STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


@contextlib.contextmanager
def on_stop_signals(callback: Callable[[], None]) -> Iterator[None]:
    """Call `callback` on SIGINT or SIGTERM inside the block (main thread only); restore the handlers
    after it, so that a second signal during a shutdown does not interrupt it.

    The callback runs on a helper thread, never in the handler: a handler runs in the main thread
    between any two bytecodes, also inside `threading.Event.wait` while it holds the event's lock, and
    a callback that sets that event (every node's `stop`) then waits for its own thread's lock for
    ever. Seen: `nutmon up`'s recorder, SIGTERMed by its parent's death while waiting on its stop
    event, hung 1 run in 13. The handler only puts the signal on a `queue.SimpleQueue`, whose put is
    reentrant (safe in a signal handler). A handler it replaces that has `pending` true (nutmon's main's,
    when a stop came during the set-up and its exception was lost) has the callback called at once."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    signals: queue.SimpleQueue[int | None] = queue.SimpleQueue()

    def deliver() -> None:
        while signals.get() is not None:
            callback()

    helper = threading.Thread(target=deliver, name="nutmon-stop-signals", daemon=True)
    helper.start()
    previous = {sig: signal.signal(sig, lambda signum, _frame: signals.put(signum)) for sig in _STOP_SIGNALS}
    # a stop that came before (the handler it replaces says so with `pending`: nutmon's main sets it,
    # since the exception that handler raises can be lost) is delivered now
    if any(getattr(handler, "pending", False) for handler in previous.values()):
        signals.put(int(signal.SIGTERM))
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        signals.put(None)
        helper.join()


_ENDPOINT = re.compile(r"^(tcp|udp|tls|quic|ws|unixsock-stream)/.+$")
_LOOPBACK = re.compile(r"^[a-z-]+/(127\.\d+\.\d+\.\d+|\[::1\]|localhost)(:\d+)?$")


def _endpoints(value: str | None) -> list[str]:
    """The endpoints of a listen/connect JSON value (a list, or a per-mode dict of lists)."""
    doc = json.loads(value) if value else []
    if isinstance(doc, dict):
        return [e for v in doc.values() for e in (v if isinstance(v, list) else [])]
    return [e for e in doc if isinstance(e, str)] if isinstance(doc, list) else []


def _zenoh_reason(exc: Exception) -> str:
    """A zenoh error on one line, without the Rust source location."""
    text = re.sub(r"\s+at /\S+\.rs:\d+\.?", "", " ".join(str(exc).split()))
    return text or type(exc).__name__


def _check_endpoints(endpoints: list[str], option: str) -> None:
    bad = [e for e in endpoints if not _ENDPOINT.match(e)]
    if bad:
        raise UsageError(
            [
                f"{option}: not a Zenoh endpoint (PROTOCOL/ADDRESS:PORT, e.g. tcp/127.0.0.1:7447): {e!r}"
                for e in bad
            ]
        )


def read_credentials(
    path: Path | None = None, environ: dict[str, str] | None = None
) -> tuple[str, str] | None:
    """(user, password) from `path`, else the file named by $NUTMON_ZENOH_CREDENTIALS, else
    $NUTMON_ZENOH_USER and $NUTMON_ZENOH_PASSWORD; None when none is given. The file holds one line
    USER:PASSWORD (the password may contain ':'). Raises UsageError for an unreadable or malformed file
    or a user without a password; the password itself is never in a message."""
    env = os.environ if environ is None else environ
    source = path if path is not None else (Path(env[CREDENTIALS_ENV]) if env.get(CREDENTIALS_ENV) else None)
    if source is None:
        user, password = env.get(USER_ENV, ""), env.get(PASSWORD_ENV, "")
        if not user and not password:
            return None
        if not (user and password):
            raise UsageError(
                [f"${USER_ENV} and ${PASSWORD_ENV} go together: one of them is empty"], "bus options"
            )
        return user, password
    try:
        lines = [ln.strip() for ln in source.read_text(encoding="utf-8").splitlines() if ln.strip()]
    except (OSError, UnicodeDecodeError) as exc:
        raise UsageError(
            [f"credentials: cannot read {source}: {exc.__class__.__name__}"], "bus options"
        ) from None
    user, sep, password = lines[0].partition(":") if len(lines) == 1 else ("", "", "")
    if not (sep and user and password):
        raise UsageError([f"credentials: {source} must hold one line USER:PASSWORD"], "bus options")
    return user, password


def session_config(
    zenoh_config: Path | None = None,
    connect: list[str] | None = None,
    listen: list[str] | None = None,
    warn: Callable[[str], None] | None = None,
    credentials: tuple[str, str] | None = None,
) -> zenoh.Config:
    """A zenoh.Config from a file, explicit endpoints, or the loopback hub default.

    Safe defaults whatever the file says or leaves out: a file that does not set listen endpoints
    listens on loopback only, and one that does not enable multicast scouting has it off (zenoh's own
    defaults would open TCP on every interface and UDP multicast on 224.0.0.224:7446). Anything wider
    must be asked for explicitly; `warn` is told when the node listens beyond loopback.
    `credentials` (user, password) authenticate the session to the routers it connects to (usrpwd).
    Raises UsageError on a missing or malformed file or endpoint."""
    connect, listen = list(connect or []), list(listen or [])
    _check_endpoints(connect, "--connect")
    _check_endpoints(listen, "--listen")
    defaults = zenoh.Config()
    if zenoh_config is not None:
        try:
            cfg = zenoh.Config.from_file(str(zenoh_config))
        except Exception as exc:  # zenoh raises ZError for a missing, unreadable or malformed file
            raise UsageError(
                [f"--zenoh-config: cannot use {zenoh_config}: {_zenoh_reason(exc)}"], "bus options"
            ) from None
        if cfg.get_json("scouting/multicast/enabled") in ("null", ""):  # not set: off, not zenoh's on
            cfg.insert_json5("scouting/multicast/enabled", "false")
        if cfg.get_json("listen/endpoints") == defaults.get_json("listen/endpoints") and not listen:
            listen = ["tcp/127.0.0.1:0"]  # not set: loopback, not zenoh's every interface
    else:
        cfg = zenoh.Config()
        cfg.insert_json5("mode", '"peer"')
        cfg.insert_json5("scouting/multicast/enabled", "false")
    if zenoh_config is None and not connect and not listen:
        if port_free(HUB_PORT):
            listen = [HUB]
        else:
            connect = [HUB]
    if connect or zenoh_config is None:
        cfg.insert_json5("connect/endpoints", json.dumps(connect))
    if listen or zenoh_config is None:
        cfg.insert_json5("listen/endpoints", json.dumps(listen or ["tcp/127.0.0.1:0"]))
    # advanced pub/sub (caches, miss detection) needs timestamps; a deeper data queue takes bursts
    if cfg.get_json("timestamping/enabled") in ("null", "", defaults.get_json("timestamping/enabled")):
        cfg.insert_json5("timestamping/enabled", "true")
    queue = "transport/link/tx/queue/size/data"
    if cfg.get_json(queue) == defaults.get_json(queue):
        cfg.insert_json5(queue, str(_DATA_QUEUE))
    if credentials is not None:
        cfg.insert_json5("transport/auth/usrpwd/user", json.dumps(credentials[0]))
        cfg.insert_json5("transport/auth/usrpwd/password", json.dumps(credentials[1]))
    wide = [e for e in _endpoints(cfg.get_json("listen/endpoints")) if not _LOOPBACK.match(e)]
    if wide and warn is not None:
        warn(f"warning: listening beyond loopback: {', '.join(wide)}")
    return cfg


def open_session(cfg: zenoh.Config) -> zenoh.Session:
    """zenoh.open, with a failure (nothing listening for a client, bad credentials, a port in use) as a
    UsageError (exit 2, one line) instead of a traceback."""
    try:
        return zenoh.open(cfg)
    except Exception as exc:  # zenoh raises ZError
        raise UsageError([f"cannot open the Zenoh session: {_zenoh_reason(exc)}"], "bus options") from None


def config_from_args(args: argparse.Namespace) -> zenoh.Config:
    """The session configuration of a node's bus options (warnings to stderr)."""
    return session_config(
        args.zenoh_config,
        args.connect,
        args.listen,
        warn=lambda m: print(f"nutmon: {m}", file=sys.stderr),
        credentials=read_credentials(getattr(args, "credentials", None)),
    )


class DeclaredKeys:
    """Key expressions declared to a session so that Zenoh routes the samples it receives on them in
    constant time.

    Zenoh 1.10 works out the route of a received sample whose key it holds no resource for by matching the
    key against every resource it knows, on its receive thread, for every sample. With a fleet's per-craft
    declarations on the bus (a monitor's output publishers and tokens, the caches' queryables) that cost
    grows with the fleet (`bench_bus_scale.py` measures it): the receive thread saturated, the publishers
    fell behind and their links were closed. A declared key's route is cached, in constant time.
    Declaring the key on the publishing side does not help. The declared keys are a bounded table like
    `service.monitor.BoundedDict`, which this layer cannot import.

    `declare(key)` declares at once (a key known to recur: a configured craft's telemetry); `seen(key)`
    declares a key once it has been seen `after` times, so that a flood of invented ids, each seen once,
    costs no declarations. At most `limit` keys are declared: past it the least recently declared is
    undeclared."""

    def __init__(self, session: zenoh.Session, limit: int = 1 << 14, after: int = 16) -> None:
        self.session = session
        self.limit = max(int(limit), 1)
        self.after = after
        self._declared: dict[str, Any] = {}  # key -> its KeyExpr, oldest first
        self._counts: dict[str, int] = {}  # key -> times seen, not declared: least recently seen first

    def __contains__(self, key: str) -> bool:
        return key in self._declared

    def __len__(self) -> int:
        return len(self._declared)

    def seen(self, key: str) -> None:
        """One sample received on `key` (cheap for a declared key: one lookup)."""
        if key in self._declared:
            return
        n = self._counts.pop(key, 0) + 1
        if n < self.after:
            if len(self._counts) >= self.limit:  # the least recently seen count goes: a key that
                del self._counts[next(iter(self._counts))]  # recurs stays counted through a flood
            self._counts[key] = n
            return
        self.declare(key)

    def declare(self, key: str) -> None:
        if key in self._declared:
            return
        while len(self._declared) >= self.limit:
            self.forget(next(iter(self._declared)))
        self._declared[key] = self.session.declare_keyexpr(key)

    def forget(self, key: str) -> None:
        """Undeclare `key` (nothing if it was not declared)."""
        ke = self._declared.pop(key, None)
        if ke is not None:
            self.session.undeclare(ke)

    def close(self) -> None:
        for key in list(self._declared):
            self.forget(key)


def reliable_publisher(
    session: zenoh.Session, key: str, cache_samples: int, heartbeat: float | None = 0.5
) -> Any:
    """A publisher that never waits for a slow or stopped subscriber (congestion control DROP) and loses
    nothing for the subscribers that can recover: it keeps its last `cache_samples` samples, numbers them
    (miss detection; `heartbeat` s between announcements of the last one, None for none: a gap is then
    seen at the next sample) and announces itself to late joiners. See `reliable_subscriber`."""
    detection = zext.MissDetectionConfig(heartbeat=heartbeat) if heartbeat else zext.MissDetectionConfig()
    return zext.declare_advanced_publisher(
        session,
        key,
        # replies (history, recovery) wait for room rather than drop: a burst of a few thousand cached
        # samples overflows the link's queue, and a dropped reply is not asked for again
        cache=zext.CacheConfig(
            max_samples=max(int(cache_samples), 1),
            replies_config=zext.RepliesConfig(congestion_control=zenoh.CongestionControl.BLOCK),
        ),
        sample_miss_detection=detection,
        publisher_detection=True,
        congestion_control=zenoh.CongestionControl.DROP,
    )


def reliable_subscriber(
    session: zenoh.Session, key: str, depth: int, history_age: float | None = HISTORY_AGE
) -> Any:
    """A subscriber (FIFO channel of `depth` samples) that recovers what it missed from the publishers'
    caches, in order per publisher: samples dropped while it was paused or its channel was full, and,
    with `history_age` s, the recent past when it joins late (a restarted monitor resumes its window).
    A node that must not miss that past fetches it itself instead (`CacheHistory`, history_age None
    here): zenoh-ext's own history query went unanswered in about half the late joins of a client of a
    router, measured here, and in 1 of 3-5 in a peer mesh."""
    history = zext.HistoryConfig(detect_late_publishers=True, max_age=history_age) if history_age else None
    return zext.declare_advanced_subscriber(
        session,
        key,
        zenoh.handlers.FifoChannel(depth),
        history=history,
        recovery=zext.RecoveryConfig(heartbeat=True),
        subscriber_detection=True,
    )


_STAMP = msgspec.json.Decoder(Stamp)


def message_seq(payload: bytes) -> int | None:
    """The `seq` of a contract message (None for anything else)."""
    try:
        return _STAMP.decode(payload).seq
    except (msgspec.DecodeError, msgspec.ValidationError):
        return None


class CacheHistory:
    """The recent past of `key` (up to `max_age` wall s) from the advanced publishers' caches, asked by the
    node itself right after it subscribed, and the gate that keeps the live samples the caches already
    gave from coming twice.

    The node reads its live channel only once `poll()` has returned the history (`done`); the live
    samples wait in the channel meanwhile. A live sample of a key is a repeat while its seq is at most
    the newest the history gave for that key, until the first one beyond it (or `open_after` wall s: a
    publisher that restarted its numbering is not held back)."""

    def __init__(
        self,
        session: zenoh.Session,
        key: str,
        max_age: float,
        timeout: float = 5.0,
        open_after: float = 5.0,
    ) -> None:
        self.max_age = max_age
        self.done = False
        self._newest: dict[str, int] = {}  # key -> newest seq the history gave (the keys still gated)
        self._open_at = 0.0
        self._open_after = open_after
        self._result: list[zenoh.Sample] = []
        # the replies are drained by poll(), on the node's own thread, never blocking: a thread of ours
        # blocked in the channel's recv woke when the session closed, while the interpreter was shutting
        # down, and took the process down with it ("FATAL: exception not rethrown", exit -6: a recorder
        # stopped 2.9 s after its start, while the query still waited for an unreachable peer)
        self._replies = session.get(
            f"{key}/@adv/pub/**",
            zenoh.handlers.FifoChannel(1024),
            consolidation=zenoh.ConsolidationMode.NONE,
            accept_replies=zenoh.ReplyKeyExpr.ANY,  # the caches answer on the data's own keys
            timeout=timeout,
        )

    def _drain(self) -> bool:
        """Take the replies that have come; whether the query has completed (its channel closed)."""
        while True:
            try:
                reply = self._replies.try_recv()
            except zenoh.ZError:  # "channel is empty and closed": every reply has come
                return True
            if reply is None:
                return False
            if reply.ok is not None:
                self._result.append(reply.ok)

    def poll(self) -> list[zenoh.Sample] | None:
        """The history once, when the query has completed (None while it is pending, [] after): the
        contract's messages in seq order per key, each seq once; anything else as it came."""
        if self.done:
            return []
        if not self._drain():
            return None
        self.done = True
        self._open_at = time.monotonic() + self._open_after
        oldest_ns = time.time_ns() - self.max_age * 1e9
        numbered: dict[tuple[str, int], zenoh.Sample] = {}
        others: list[zenoh.Sample] = []
        for sample in self._result:
            ts = sample.timestamp
            if ts is not None and ts.get_time_as_ntp64().as_nanos() < oldest_ns:
                continue
            seq = message_seq(sample.payload.to_bytes())
            if seq is None:
                others.append(sample)
            else:
                numbered[(str(sample.key_expr), seq)] = sample
        self._result = []
        for key, seq in numbered:
            self._newest[key] = max(seq, self._newest.get(key, seq))
        return others + [numbered[k] for k in sorted(numbered)]

    @property
    def gating(self) -> bool:
        """Whether some key's live samples are still checked against the history."""
        return bool(self._newest)

    def repeat(self, key: str, payload: bytes) -> bool:
        """Whether a live sample is one the history already gave (see the class docstring)."""
        newest = self._newest.get(key)
        if newest is None:
            return False
        seq = message_seq(payload)
        if seq is None or seq > newest or time.monotonic() > self._open_at:
            del self._newest[key]  # beyond the history: the gate of this key is open from now on
            return False
        return True


def wait_for_peers(
    session: zenoh.Session, timeout: float, stopping: Callable[[], bool] = lambda: False
) -> bool:
    """Wait until the session has a peer or router (True) or `timeout` s passed or `stopping()` (False).
    Subscribers declared before then would ask their history of nobody."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not stopping():
        if session.info.peers_zid() or session.info.routers_zid():
            # connected; the peers' declarations (publishers, caches, tokens) follow the link by a few
            # ms: a history query sent before them finds no cache to ask (seen here 1 run in 4)
            time.sleep(_DECLARATIONS_SETTLE)
            return True
        time.sleep(0.02)
    return False


_DECLARATIONS_SETTLE = 0.3  # wall s
_CONNECT_WARN_AFTER = 3.0  # wall s without any peer before a node with --connect endpoints says so


class _Node(Protocol):
    def run(self) -> Any: ...

    def stop(self) -> None: ...


def run_node_until_signal(session_config: zenoh.Config, make_node: Callable[[zenoh.Session], _Node]) -> Any:
    """Open a session, build a node on it, run it until it returns or SIGINT/SIGTERM stops it, close the
    session. The handlers stay installed until the session is closed, so a second signal during the
    shutdown is ignored instead of interrupting it. Each node declares its own `node_alive_key` token
    once its subscribers exist, so that others can wait for it to be ready."""
    stop = threading.Event()
    nodes: list[_Node] = []

    def on_signal() -> None:
        stop.set()
        if nodes:
            nodes[0].stop()

    # the handlers before the session: opening it waits on an unreachable --connect, and a SIGTERM
    # then killed the node outright (a recorder's file left unfinished)
    with on_stop_signals(on_signal), open_session(session_config) as session:
        connect = _endpoints(session_config.get_json("connect/endpoints"))
        # a stop while waiting (a node of `nutmon up` whose parent died) ends the wait: the node then
        # stops at once, its file finished (the recorder's outlived a killed `nutmon up` by the wait)
        if connect and not wait_for_peers(session, _CONNECT_WARN_AFTER, stop.is_set) and not stop.is_set():
            print(
                f"nutmon: warning: nothing reachable at {', '.join(connect)} after "
                f"{_CONNECT_WARN_AFTER:.0f} s; still trying (the node runs and connects when it can)",
                file=sys.stderr,
            )
        node = make_node(session)
        nodes.append(node)
        if stop.is_set():
            node.stop()
        return node.run()
