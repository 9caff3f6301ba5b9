"""The two-site deployment of `nutmon deploy init`, on loopback: a ground router and a spacecraft router
joined by mutual TLS, nodes authenticated by usrpwd, and the shipped access policy. Each rule: a denied
client gets nothing through, and the allowed path still works across both routers."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from nutmon.schemas import codec
from nutmon.schemas.bus import read_credentials, session_config, wait_for_peers
from nutmon.schemas.errors import UsageError
from nutmon.service.cli.cmd import command_message
from nutmon.service.cli.deploy import init
from nutmon.service.deploy.config import GROUND, SPACECRAFT, Deployment, node_config, router_config
from nutmon.service.monitor import MonitorSettings
from nutmon.service.nodes.monitor_node import MonitorNode
from nutmon.sim.files.scenario import load_scenario
from nutmon.sim.node import SimNode
from support import free_port

pytestmark = pytest.mark.bus  # Zenoh sessions or child processes

ROOT = Path(__file__).resolve().parents[1]
CRAFTS = ("galileo-like", "big-boom")
SETTLE = 0.5  # wall s for declarations to cross both routers (0.1-0.2 s measured on loopback)


@dataclasses.dataclass
class Sites:
    dir: Path
    dep: Deployment

    def credentials(self, site: str, user: str) -> Path:
        return self.dir / site / "credentials" / f"{user}.txt"

    @contextlib.contextmanager
    def node(self, site: str, user: str | None) -> Iterator[zenoh.Session]:
        """A client session of `site`'s router as `user` (None: no credentials)."""
        creds = read_credentials(self.credentials(site, user)) if user else None
        with zenoh.open(session_config(self.dir / site / "node.json5", credentials=creds)) as s:
            yield s


@pytest.fixture(scope="module")
def sites(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Sites]:
    out = tmp_path_factory.mktemp("deploy")
    dep = Deployment(
        CRAFTS,
        f"tls/localhost:{free_port()}",
        ground_local=f"tcp/127.0.0.1:{free_port()}",
        spacecraft_local=f"tcp/127.0.0.1:{free_port()}",
        files=str(out),
    )
    init(dep, out)
    site_login = read_credentials(out / SPACECRAFT / "credentials" / "site-spacecraft.txt")
    with (
        zenoh.open(session_config(out / GROUND / "router.json5")) as ground,
        zenoh.open(session_config(out / SPACECRAFT / "router.json5", credentials=site_login)) as spacecraft,
    ):
        deadline = time.monotonic() + 15
        while not ground.info.routers_zid() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert spacecraft.info.routers_zid(), "the site link did not come up"
        yield Sites(out, dep)


def _drain(sub: zenoh.Subscriber) -> list[str]:
    time.sleep(SETTLE)
    keys = []
    while (s := sub.try_recv()) is not None:
        keys.append(str(s.key_expr))
    return keys


def _put_each(session: zenoh.Session, keys: list[str]) -> None:
    for key in keys:
        session.put(key, b'{"t": 1, "seq": 1}')


def test_only_the_operator_commands_a_spacecraft(sites: Sites) -> None:
    cmd = codec.command_key("galileo-like", "spring")
    with sites.node(SPACECRAFT, "spacecraft-galileo-like") as craft:
        got = craft.declare_subscriber(codec.key("galileo-like", "cmd", "*"), zenoh.handlers.FifoChannel(64))
        for role in ("monitor", "recorder", "viewer"):
            with sites.node(GROUND, role) as ground:
                time.sleep(SETTLE)
                _put_each(ground, [cmd])
        with sites.node(SPACECRAFT, "spacecraft-galileo-like") as same_user:  # not even the craft's own
            time.sleep(SETTLE)  # (another session: a session's own puts reach its own subscribers direct)
            _put_each(same_user, [cmd])
        assert _drain(got) == []
        with sites.node(GROUND, "operator") as operator:
            time.sleep(SETTLE)
            _put_each(operator, [cmd])
            assert _drain(got) == [cmd]  # and it crossed the site link


def test_a_spacecraft_publishes_only_its_own_telemetry_truth_config_and_acks(sites: Sites) -> None:
    own = [
        codec.telemetry_key("galileo-like"),
        codec.truth_key("galileo-like"),
        codec.config_key("galileo-like"),
    ]
    own.append(codec.ack_key("galileo-like", "spring"))
    foreign = [
        codec.telemetry_key("big-boom"),  # another spacecraft's
        codec.config_key("big-boom"),
        codec.monitor_key("galileo-like", "estimate"),  # the monitor's
        "nutmon/galileo-like/anything",
    ]
    with sites.node(GROUND, "recorder") as recorder:
        got = recorder.declare_subscriber("nutmon/**", zenoh.handlers.FifoChannel(256))
        with sites.node(SPACECRAFT, "spacecraft-galileo-like") as craft:
            time.sleep(SETTLE)
            _put_each(craft, foreign)
            assert _drain(got) == []
            _put_each(craft, own)
            assert _drain(got) == own
        with sites.node(GROUND, "monitor") as monitor:  # a ground node cannot pose as the spacecraft
            time.sleep(SETTLE)
            _put_each(monitor, own)
            assert _drain(got) == []


def test_the_monitor_publishes_only_under_monitor(sites: Sites) -> None:
    allowed = [codec.monitor_key(c, t) for c in CRAFTS for t in ("estimate", "event", "housekeeping")]
    denied = [codec.telemetry_key("galileo-like"), codec.config_key("big-boom"), "nutmon/x/anything"]
    with sites.node(GROUND, "viewer") as viewer, sites.node(GROUND, "monitor") as monitor:
        got = viewer.declare_subscriber("nutmon/**", zenoh.handlers.FifoChannel(256))
        time.sleep(SETTLE)
        _put_each(monitor, denied)
        assert _drain(got) == []
        _put_each(monitor, allowed)
        assert _drain(got) == allowed


@pytest.mark.parametrize("role", ["recorder", "viewer"])
def test_the_recorder_and_the_viewer_only_subscribe(sites: Sites, role: str) -> None:
    keys = [
        codec.telemetry_key("galileo-like"),
        codec.command_key("galileo-like", "lockout"),
        codec.monitor_key("galileo-like", "event"),
        codec.config_key("galileo-like"),
    ]
    with sites.node(GROUND, "monitor") as witness, sites.node(GROUND, role) as node:
        got = witness.declare_subscriber("nutmon/**", zenoh.handlers.FifoChannel(256))
        theirs = node.declare_subscriber("nutmon/**", zenoh.handlers.FifoChannel(256))
        time.sleep(SETTLE)
        _put_each(node, keys)
        assert _drain(got) == []
        _drain(theirs)  # its own puts, delivered to its own subscriber inside the session
        _put_each(witness, [codec.monitor_key("galileo-like", "event")])
        assert _drain(theirs) == [codec.monitor_key("galileo-like", "event")]


def test_wrong_or_missing_credentials_cannot_connect(sites: Sites, tmp_path: Path) -> None:
    wrong = tmp_path / "wrong.txt"
    wrong.write_text("operator:not-the-password\n")
    other_site = read_credentials(sites.credentials(SPACECRAFT, "spacecraft-galileo-like"))

    def one_try(creds: tuple[str, str] | None) -> zenoh.Config:
        cfg = session_config(sites.dir / GROUND / "node.json5", credentials=creds)
        cfg.insert_json5("connect/timeout_ms", "0")  # one try (a node retries for 10 s): auth, not retry
        return cfg

    for creds in (read_credentials(wrong), None, other_site):  # the last: another site's user
        with pytest.raises(zenoh.ZError):
            zenoh.open(one_try(creds)).close()
    zenoh.open(one_try(read_credentials(sites.credentials(GROUND, "operator")))).close()  # the right ones can


def test_the_site_link_refuses_a_peer_without_the_deployments_ca(sites: Sites, tmp_path: Path) -> None:
    """A client dialling the TLS site endpoint: without the CA it cannot verify the router and does not
    connect; with the CA but no certificate of its own, the router refuses it (mutual TLS)."""
    other = tmp_path / "other"
    other.mkdir()
    subprocess.run(
        ["openssl", "req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
         "-keyout", str(other / "ca.key"), "-out", str(other / "ca.pem"), "-days", "1", "-subj", "/CN=other"],
        check=True, capture_output=True,
    )  # fmt: skip
    login = read_credentials(sites.dir / SPACECRAFT / "credentials" / "site-spacecraft.txt")
    tls_dir = sites.dir / SPACECRAFT / "tls"

    def dial(tls: dict[str, object]) -> zenoh.Config:
        cfg = session_config(connect=[sites.dep.site_endpoint], listen=[], credentials=login)
        cfg.insert_json5("mode", '"client"')
        cfg.insert_json5("connect/timeout_ms", "0")
        cfg.insert_json5("transport/link/tls", json.dumps(tls))
        return cfg

    for tls in (
        {"root_ca_certificate": str(other / "ca.pem")},
        {"root_ca_certificate": str(tls_dir / "ca.pem"), "enable_mtls": True},
    ):
        with pytest.raises(zenoh.ZError):
            zenoh.open(dial(tls)).close()
    # the same dial with the CA and the spacecraft router's certificate gets in: it was the TLS
    full = {"root_ca_certificate": str(tls_dir / "ca.pem"), "enable_mtls": True}
    full |= {
        "connect_private_key": str(tls_dir / "router.key"),
        "connect_certificate": str(tls_dir / "router.pem"),
    }
    zenoh.open(dial(full)).close()


def test_the_whole_demo_runs_across_the_two_sites(sites: Sites) -> None:
    """The simulator on the spacecraft side; the monitor on the ground side, joined late (its
    configuration query and history cross the link); the operator's command acked back."""
    scenario = dataclasses.replace(load_scenario("galileo_low_spin"), duration=150.0)
    with (
        sites.node(SPACECRAFT, "spacecraft-galileo-like") as craft,
        sites.node(GROUND, "viewer") as viewer,
        sites.node(GROUND, "operator") as operator,
        contextlib.ExitStack() as later,
    ):
        out = viewer.declare_subscriber("nutmon/galileo-like/**", zenoh.handlers.FifoChannel(100_000))
        sim = SimNode(craft, scenario, speed=30.0)
        sim_thread = threading.Thread(target=sim.run, daemon=True)
        sim_thread.start()
        time.sleep(1.5)
        # the monitor starts late, as `nutmon monitor` does: a session, its link settled, then the node
        mon = later.enter_context(sites.node(GROUND, "monitor"))
        assert wait_for_peers(mon, 5.0)
        monitor = MonitorNode(mon, MonitorSettings(stale_after=30.0))
        mon_thread = threading.Thread(target=monitor.run, daemon=True)
        mon_thread.start()
        time.sleep(1.0)
        ack = operator.declare_subscriber(
            codec.ack_key("galileo-like", "spring"), zenoh.handlers.FifoChannel(8)
        )
        time.sleep(SETTLE)
        command = command_message("spring", "high", "deploy-test")
        operator.put(codec.command_key("galileo-like", "spring"), codec.encode(command))
        sim_thread.join(timeout=60)
        time.sleep(1.0)
        monitor.stop()
        mon_thread.join(timeout=10)
        acks = [json.loads(s.payload.to_bytes()) for s in iter(ack.try_recv, None)]
        keys = [str(s.key_expr) for s in iter(out.try_recv, None)]
    assert sim.stats.telemetry == 1500
    assert keys.count(codec.telemetry_key("galileo-like")) == 1500
    estimates = keys.count(codec.monitor_key("galileo-like", "estimate"))
    assert estimates >= 140, estimates  # from the start: the monitor took the history from the cache
    assert monitor.counters.received == 1500 and monitor.counters.decode_errors == 0
    assert acks and acks[0]["accepted"] and acks[0]["id"] == "deploy-test"


def test_the_shipped_example_is_the_generators_output() -> None:
    example = ROOT / "service" / "deploy" / "deployment"
    dep = Deployment(("galileo-like",), "tls/ground.example.org:7450", files="/etc/nutmon")
    for site in (GROUND, SPACECRAFT):
        for name, doc in (("router.json5", router_config(dep, site)), ("node.json5", node_config(dep, site))):
            assert json.loads((example / site / name).read_text()) == doc, (
                "regenerate: nutmon deploy init service/deploy/deployment --configs-only --force "
                "--spacecraft galileo-like --site-endpoint tls/ground.example.org:7450 --files /etc/nutmon"
            )


def test_credentials_come_from_a_file_or_the_environment_never_the_command_line(tmp_path: Path) -> None:
    f = tmp_path / "c.txt"
    f.write_text("monitor:pa:ss\n")
    assert read_credentials(f, {}) == ("monitor", "pa:ss")
    assert read_credentials(None, {"NUTMON_ZENOH_CREDENTIALS": str(f)}) == ("monitor", "pa:ss")
    assert read_credentials(None, {"NUTMON_ZENOH_USER": "u", "NUTMON_ZENOH_PASSWORD": "p"}) == ("u", "p")
    assert read_credentials(None, {}) is None
    for bad in ("monitor\n", ":x\n", "a:b\nc:d\n", ""):
        f.write_text(bad)
        with pytest.raises(UsageError, match="USER:PASSWORD"):
            read_credentials(f, {})
    with pytest.raises(UsageError, match="go together"):
        read_credentials(None, {"NUTMON_ZENOH_USER": "u"})
    run = subprocess.run(
        [sys.executable, "-m", "nutmon.service.cli", "monitor", "--help"], capture_output=True, text=True
    )
    assert "--credentials FILE" in run.stdout and "--password" not in run.stdout


def test_only_the_spacecraft_answers_for_its_configuration(sites: Sites) -> None:
    """A ground node's queryable on a spacecraft's config key: its replies do not get through."""
    key = codec.config_key("big-boom")
    with sites.node(GROUND, "monitor") as impostor, sites.node(GROUND, "viewer") as asker:
        queries = impostor.declare_queryable(key, zenoh.handlers.FifoChannel(8))
        time.sleep(SETTLE)
        replies = asker.get(key, zenoh.handlers.FifoChannel(8), timeout=2.0)
        time.sleep(0.3)
        asked = 0
        while (q := queries.try_recv()) is not None:
            asked += 1
            q.reply(key, b'{"t": 0, "seq": 1}')
            q.drop()
        assert asked == 1  # it was asked (reading is allowed) ...
        assert [r for r in replies if r.ok is not None] == []  # ... and its answer was dropped
        with sites.node(SPACECRAFT, "spacecraft-big-boom") as craft:
            honest = craft.declare_queryable(key, zenoh.handlers.FifoChannel(8))
            time.sleep(SETTLE)
            replies = asker.get(key, zenoh.handlers.FifoChannel(8), timeout=2.0)
            time.sleep(0.3)
            while (q := honest.try_recv()) is not None:
                q.reply(key, b'{"t": 0, "seq": 1}')
                q.drop()
            assert len([r for r in replies if r.ok is not None]) == 1
