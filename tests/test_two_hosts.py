"""Two hosts for real: the spacecraft side and the ground side in two Linux network namespaces joined by a
veth pair (IPv6 ULA addresses this test gives them), each with its router of `nutmon deploy init`; a link
outage of 10 s and a router restart on either side. Long (about a minute each): `pytest -m long`.

Where namespaces cannot be made (not root, no `ip`), the router-restart cases run on two loopback routers
instead and say so; the link outage needs the veth and is skipped.

Each case prints what it measured: samples lost, time to resume, what the caches gave back, the gaps
reported, and the estimates before against after."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from nutmon.schemas import codec
from nutmon.service.cli.deploy import init
from nutmon.service.deploy.config import GROUND, SPACECRAFT, Deployment
from nutmon.service.recording.mcap import read_messages

pytestmark = pytest.mark.long

CRAFT = "galileo-like"
DURATION, SPEED, RATE = 600.0, 10.0, 10.0  # message s, x real time, Hz: 60 s of wall time
OUTAGE = 10.0  # wall s
ULA = "fd00:6e75:{}::{}"  # nutmon's test prefix; the last group is 1 (spacecraft) or 2 (ground)


def _run(*cmd: str) -> None:
    subprocess.run(cmd, check=True, capture_output=True, timeout=30)


@dataclass
class Hosts:
    """Two namespaces and a veth pair, or (None names) plain loopback."""

    tag: str
    names: dict[str, str] = field(default_factory=dict)  # site -> namespace
    veth: dict[str, str] = field(default_factory=dict)  # site -> interface
    address: dict[str, str] = field(default_factory=dict)
    ground_name: str = ""  # the ground host's name, in both namespaces' hosts files (ip netns exec)

    def prefix(self, site: str) -> list[str]:
        return ["ip", "netns", "exec", self.names[site]] if self.names else []

    def link(self, up: bool) -> None:
        _run(*self.prefix(SPACECRAFT), "ip", "link", "set", self.veth[SPACECRAFT], "up" if up else "down")


@contextlib.contextmanager
def _hosts() -> Iterator[Hosts]:
    tag = f"{os.getpid() % 10000:04x}"
    hosts = Hosts(tag)
    if os.geteuid() != 0 or shutil.which("ip") is None:
        print("\nno network namespaces here (needs root and ip): two routers on loopback instead")
        yield hosts
        return
    ns = {SPACECRAFT: f"nutmon-sc-{tag}", GROUND: f"nutmon-gd-{tag}"}
    # the site link dials a name, as a deployment would (the ground router's certificate carries it):
    # `ip netns exec` puts /etc/netns/<namespace>/hosts over /etc/hosts; zenoh's TLS did not link to
    # a bracketed IPv6 address here
    name = f"ground-{tag}.nutmon.test"
    etc = [Path("/etc/netns") / n for n in ns.values()]
    veth = {SPACECRAFT: f"nmsc{tag}", GROUND: f"nmgd{tag}"}
    made: list[str] = []
    try:
        for site in (SPACECRAFT, GROUND):
            _run("ip", "netns", "add", ns[site])
            made.append(ns[site])
        _run("ip", "link", "add", veth[SPACECRAFT], "type", "veth", "peer", "name", veth[GROUND])
        for n, site in enumerate((SPACECRAFT, GROUND), start=1):
            address = ULA.format(tag, n)
            _run("ip", "link", "set", veth[site], "netns", ns[site])
            inside = ["ip", "netns", "exec", ns[site]]
            _run(*inside, "ip", "link", "set", "lo", "up")
            # Linux drops a link's IPv6 addresses when it goes down, unless told to keep them: the outage
            # is of the link, not of the host's configuration
            _run(*inside, "sysctl", "-qw", f"net.ipv6.conf.{veth[site]}.keep_addr_on_down=1")
            _run(*inside, "ip", "-6", "addr", "add", f"{address}/64", "dev", veth[site], "nodad")
            _run(*inside, "ip", "link", "set", veth[site], "up")
            hosts.address[site] = address
        for folder in etc:
            folder.mkdir(parents=True, exist_ok=True)
            (folder / "hosts").write_text(
                f"127.0.0.1 localhost\n::1 localhost\n{hosts.address[GROUND]} {name}\n", encoding="utf-8"
            )
        hosts.ground_name = name
    except (subprocess.CalledProcessError, OSError) as exc:
        for made_ns in made:
            subprocess.run(["ip", "netns", "del", made_ns], capture_output=True)
        for folder in etc:
            shutil.rmtree(folder, ignore_errors=True)
        print(f"\nno network namespaces here ({exc}): two routers on loopback instead")
        yield Hosts(tag)
        return
    hosts.names, hosts.veth = ns, veth
    try:
        yield hosts
    finally:
        for made_ns in made:  # deleting a namespace deletes its end of the veth, and so the pair
            subprocess.run(["ip", "netns", "del", made_ns], capture_output=True)
        for folder in etc:
            shutil.rmtree(folder, ignore_errors=True)


@dataclass
class Deployed:
    hosts: Hosts
    dir: Path
    dep: Deployment
    procs: dict[str, subprocess.Popen] = field(default_factory=dict)

    def start(self, name: str, site: str, *args: str, user: str | None = None) -> subprocess.Popen:
        cfg = "router.json5" if args[0] == "router" else "node.json5"
        argv = [*self.hosts.prefix(site), sys.executable, "-m", "nutmon.service.cli", *args]
        argv += ["--zenoh-config", str(self.dir / site / cfg)]
        if user is not None:
            argv += ["--credentials", str(self.dir / site / "credentials" / f"{user}.txt")]
        log = open(self.dir / f"{name}.log", "w")  # noqa: SIM115 (the process outlives this call)
        self.procs[name] = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, text=True)
        return self.procs[name]

    def router(self, site: str) -> subprocess.Popen:
        return self.start(
            f"router-{site}", site, "router", user="site-spacecraft" if site == SPACECRAFT else None
        )

    def stop(self, name: str, timeout: float = 20.0) -> int | None:
        proc = self.procs.pop(name)
        proc.send_signal(signal.SIGINT)
        try:
            return proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            return None

    def log(self, name: str) -> str:
        return (self.dir / f"{name}.log").read_text()


@contextlib.contextmanager
def _deployed(tmp_path: Path, duration: float = DURATION) -> Iterator[Deployed]:
    with _hosts() as hosts:
        if hosts.names:
            endpoint = f"tls/{hosts.ground_name}:7450"
            dep = Deployment((CRAFT,), endpoint, files=str(tmp_path))  # each namespace has its own loopback
        else:
            from support import free_port

            dep = Deployment(
                (CRAFT,),
                f"tls/localhost:{free_port()}",
                ground_local=f"tcp/127.0.0.1:{free_port()}",
                spacecraft_local=f"tcp/127.0.0.1:{free_port()}",
                files=str(tmp_path),
            )
        init(dep, tmp_path)
        d = Deployed(hosts, tmp_path, dep)
        try:
            d.router(GROUND)
            d.router(SPACECRAFT)
            d.start("monitor", GROUND, "monitor", user="monitor")
            d.start("record", GROUND, "record", "-o", str(tmp_path / "run.mcap"), user="recorder")
            time.sleep(2.0)
            run = ["galileo_low_spin", "--speed", str(SPEED), "--duration", str(duration)]
            d.start("sim", SPACECRAFT, "sim", *run, user=f"spacecraft-{CRAFT}")
            yield d
        finally:
            for name in list(d.procs):
                d.stop(name)


def _wait_for(d: Deployed, name: str, text: str, timeout: float) -> float:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if text in d.log(name):
            return time.time()
        time.sleep(0.1)
    raise AssertionError(f"{name} never said {text!r}:\n{d.log(name)[-2000:]}")


@dataclass
class Measured:
    telemetry: int
    missing: int
    resumed_after: float | None  # wall s from the disruption's end to the next telemetry recorded
    recovered: int  # samples sent during the disruption, recorded after it (from the caches)
    gaps: list[dict]  # the monitor's SEQUENCE_GAP events
    tau_before: float | None
    tau_after: float | None
    tau_final: float | None
    tau_exact: float | None


def _measure(path: Path, start: float, end: float, duration: float = DURATION) -> Measured:
    """What the ground side recorded around a disruption of wall time [start, end] (Unix s)."""
    tel, est, gaps = [], [], []
    for m in read_messages(path):
        doc = json.loads(m.data)
        if m.key == codec.telemetry_key(CRAFT):
            tel.append((m.log_time / 1e9, doc["t"], doc["seq"]))
        elif m.key == codec.monitor_key(CRAFT, "estimate"):
            est.append((m.log_time / 1e9, doc))
        elif m.key == codec.monitor_key(CRAFT, "event") and doc["name"] == "SEQUENCE_GAP":
            gaps.append(doc)
    seqs = {s for _, _, s in tel}
    after = [lt for lt, _, _ in tel if lt > end]
    # samples whose message time falls in the disruption (the sim's clock runs SPEED x the wall)
    first_t = min(t for _, t, _ in tel)
    first_wall = min(lt for lt, t, _ in tel if t == first_t)
    t0, t1 = first_t + (start - first_wall) * SPEED, first_t + (end - first_wall) * SPEED
    recovered = sum(1 for lt, t, _ in tel if t0 <= t <= t1 and lt > end)
    before = [e for lt, e in est if lt < start and e["tau"] is not None]
    later = [e for lt, e in est if lt > end and e["tau"] is not None]
    return Measured(
        telemetry=len(tel),
        missing=int(duration * RATE) - len(seqs),
        resumed_after=(min(after) - end) if after else None,
        recovered=recovered,
        gaps=gaps,
        tau_before=before[-1]["tau"] if before else None,
        tau_after=later[0]["tau"] if later else None,
        tau_final=later[-1]["tau"] if later else None,
        tau_exact=est[-1][1]["predicted"]["tau_exact"] if est else None,
    )


def _report(case: str, m: Measured, duration: float = DURATION) -> None:
    print(
        f"\n{case}: {m.telemetry} telemetry recorded, {m.missing} of {int(duration * RATE)} lost; resumed "
        f"{m.resumed_after if m.resumed_after is None else round(m.resumed_after, 2)} s after; {m.recovered} "
        f"sent during it came from the caches; gaps reported {[g['values'] for g in m.gaps]}; tau before "
        f"{m.tau_before}, first after {m.tau_after}, final {m.tau_final} (exact {m.tau_exact})"
    )


def _finish(d: Deployed, duration: float = DURATION) -> None:
    assert d.procs["sim"].wait(timeout=duration / SPEED + 90) == 0, d.log("sim")
    time.sleep(2.0)
    assert d.stop("monitor") == 0
    assert d.stop("record") == 0


def _check(m: Measured) -> None:
    assert m.resumed_after is not None and m.resumed_after < 15.0
    assert m.tau_final is not None and m.tau_exact is not None
    assert abs(m.tau_final / m.tau_exact - 1) < 0.05  # the estimate came back to the truth
    lost = sum(int(g["values"].get("missing", 0)) for g in m.gaps)
    assert m.missing == lost or (m.missing == 0 and not m.gaps), (m.missing, m.gaps)


def _link_outage(tmp_path: Path, seconds: float, duration: float) -> Measured:
    """Take the site link down `seconds` wall s, 10 s into the streaming of a `duration` s run; what
    the ground side recorded around it."""
    with _deployed(tmp_path, duration) as d:
        if not d.hosts.names:
            pytest.skip("the link outage needs the veth pair of two namespaces")
        _wait_for(d, "monitor", "ESTIMATOR_RESTARTED", 120)
        time.sleep(10.0)
        start = time.time()
        d.hosts.link(up=False)
        time.sleep(seconds)
        d.hosts.link(up=True)
        end = time.time()
        _finish(d, duration)
    m = _measure(tmp_path / "run.mcap", start, end, duration)
    _report(f"link outage {seconds:g} s", m, duration)
    return m


def test_a_10_s_link_outage_between_the_sites(tmp_path: Path) -> None:
    _check(_link_outage(tmp_path, OUTAGE, DURATION))


def test_an_outage_longer_than_the_cache_is_reported_as_a_gap(tmp_path: Path) -> None:
    """The site link down 70 s, longer than the simulator's cache (60 wall s): what fell out of the cache
    is lost, and the monitor reports it as SEQUENCE_GAP with its length; the rest comes back."""
    m = _link_outage(tmp_path, 70.0, 2400.0)
    lost = sum(int(g["values"]["missing"]) for g in m.gaps)
    # the monitor's gap and what the recorder lacks agree to a few samples (measured: the recorder also
    # lacked the 3 just after the gap, which the monitor had: two subscribers, two recoveries)
    assert m.missing > 0 and abs(lost - m.missing) <= max(5, 0.001 * m.missing), (m.missing, m.gaps)
    # a link down for long: the TCP connect attempts back off, and the link came back 42 s after it was
    # up again here (at 10 s down, 0.7-1.2 s)
    assert m.resumed_after is not None and m.resumed_after < 120.0


@pytest.mark.parametrize("site", [GROUND, SPACECRAFT])
def test_a_router_restart(tmp_path: Path, site: str) -> None:
    with _deployed(tmp_path) as d:
        _wait_for(d, "monitor", "ESTIMATOR_RESTARTED", 120)
        time.sleep(10.0)
        start = time.time()
        d.stop(f"router-{site}")
        time.sleep(3.0)
        d.router(site)
        end = time.time()
        _finish(d)
    m = _measure(tmp_path / "run.mcap", start, end)
    _report(f"{site} router restart (3 s down)", m)
    _check(m)
