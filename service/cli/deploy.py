"""The deployment's verbs: `nutmon deploy init DIR` (the configuration, users, passwords and certificates of
a two-site deployment) and `nutmon router` (a Zenoh router of a site)."""

from __future__ import annotations

import argparse
import json
import os
import secrets
import shutil
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

from nutmon.schemas.bus import (
    HUB,
    add_bus_arguments,
    node_alive_key,
    on_stop_signals,
    open_session,
    read_credentials,
    session_config,
)
from nutmon.schemas.errors import UsageError
from nutmon.service.deploy.config import (
    GROUND,
    SITE_CN,
    SITE_USER,
    SPACECRAFT,
    Deployment,
    node_config,
    router_config,
    site_users,
)

__all__ = [
    "PARSERS",
    "add_deploy_parser",
    "add_router_parser",
    "init",
    "make_certificates",
    "run_deploy",
    "run_router",
    "write_configs",
]

# --- nutmon deploy -----------------------------------------------------------------------------------------


def add_deploy_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "deploy",
        help="deploy init: configs, users and certificates of a spacecraft site and a ground site",
        description="Two sites, one Zenoh router each, joined by mutually authenticated TLS; nodes "
        "authenticate to their site's router with a user per role; each router enforces nutmon's "
        "access policy (README: Deployment).",
    )
    verbs = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    init = verbs.add_parser(
        "init",
        help="write DIR/ground, DIR/spacecraft (each a site's files) and DIR/ca (keep it off both)",
        epilog="example: nutmon deploy init /etc/nutmon --spacecraft galileo-like "
        "--site-endpoint 'tls/[fd00::2]:7450'",
    )
    init.add_argument("dir", type=Path, help="where to write the sites' files (made if absent)")
    init.add_argument("--spacecraft", action="append", required=True, metavar="ID", help="(repeatable)")
    init.add_argument(
        "--site-endpoint",
        required=True,
        metavar="tls/HOST:PORT",
        help="where the ground router listens for the spacecraft router (in its certificate's names)",
    )
    init.add_argument(
        "--ground-local",
        default="tcp/127.0.0.1:7447",
        metavar="ENDPOINT",
        help="the ground site's local endpoint for its nodes (default tcp/127.0.0.1:7447)",
    )
    init.add_argument(
        "--spacecraft-local",
        default="tcp/127.0.0.1:7447",
        metavar="ENDPOINT",
        help="the spacecraft site's local endpoint for its nodes (default tcp/127.0.0.1:7447)",
    )
    init.add_argument(
        "--files",
        metavar="DIR",
        help="where the sites' files will be when the routers run (default: DIR, absolute)",
    )
    init.add_argument("--force", action="store_true", help="overwrite an existing DIR's files")
    init.add_argument(
        "--configs-only",
        action="store_true",
        help="only the routers' and nodes' configuration files: no users, passwords or certificates "
        "(what service/deploy/deployment ships)",
    )
    p.set_defaults(run=run_deploy)


def _write(path: Path, text: str, secret: bool = False) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    if secret:
        os.chmod(path, 0o600)


def _openssl(*args: str) -> None:
    run = subprocess.run(["openssl", *args], capture_output=True, text=True, timeout=60)
    if run.returncode != 0:
        raise UsageError([f"openssl {args[0]} failed: {run.stderr.strip()[-500:]}"], "nutmon deploy")


def _host(endpoint: str) -> str:
    """The host of `proto/HOST:PORT` (brackets off an IPv6 address)."""
    address = endpoint.split("/", 1)[1].split("#", 1)[0]
    host = address.rsplit(":", 1)[0]
    return host[1:-1] if host.startswith("[") else host


def _subject_alt_names(endpoint: str) -> str:
    import ipaddress

    names = ["DNS:localhost", "IP:127.0.0.1", "IP:::1"]
    host = _host(endpoint)
    try:
        ipaddress.ip_address(host)
        names.append(f"IP:{host}")
    except ValueError:
        names.append(f"DNS:{host}")
    return ",".join(dict.fromkeys(names))


def make_certificates(out: Path, endpoint: str) -> None:
    """A CA (out/ca) and one certificate per site router (out/<site>/tls), EC P-256, 2 years; each
    router's common name is how the other router's access policy knows it."""
    if shutil.which("openssl") is None:
        raise UsageError(
            ["openssl is needed to make the certificates (apt-get install openssl)"], "nutmon deploy"
        )
    ca = out / "ca"
    ca.mkdir(parents=True, exist_ok=True)
    ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]
    _openssl(
        "req",
        "-x509",
        *ec,
        "-keyout",
        str(ca / "ca.key"),
        "-out",
        str(ca / "ca.pem"),
        "-days",
        "730",
        "-subj",
        "/CN=nutmon deployment CA",
    )
    os.chmod(ca / "ca.key", 0o600)
    for site in (GROUND, SPACECRAFT):
        tls = out / site / "tls"
        tls.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory() as tmp:
            csr, ext = Path(tmp) / "router.csr", Path(tmp) / "router.ext"
            _openssl(
                "req",
                *ec,
                "-keyout",
                str(tls / "router.key"),
                "-out",
                str(csr),
                "-subj",
                f"/CN={SITE_CN[site]}",
            )
            ext.write_text(
                f"subjectAltName={_subject_alt_names(endpoint)}\nbasicConstraints=CA:FALSE\n"
                "keyUsage=digitalSignature\nextendedKeyUsage=serverAuth,clientAuth\n",
                encoding="utf-8",
            )
            _openssl(
                "x509",
                "-req",
                "-in",
                str(csr),
                "-CA",
                str(ca / "ca.pem"),
                "-CAkey",
                str(ca / "ca.key"),
                "-CAcreateserial",
                "-out",
                str(tls / "router.pem"),
                "-days",
                "730",
                "-extfile",
                str(ext),
            )
        os.chmod(tls / "router.key", 0o600)
        shutil.copy(ca / "ca.pem", tls / "ca.pem")


def write_configs(dep: Deployment, out: Path) -> None:
    """Each site's router.json5 and node.json5 under `out`."""
    for site in (GROUND, SPACECRAFT):
        _write(out / site / "router.json5", json.dumps(router_config(dep, site), indent=2) + "\n")
        _write(out / site / "node.json5", json.dumps(node_config(dep, site), indent=2) + "\n")


def init(dep: Deployment, out: Path) -> list[Path]:
    """Write a deployment's files under `out`; returns the credentials files written."""
    write_configs(dep, out)
    creds = []
    passwords: dict[str, str] = {}
    for site in (GROUND, SPACECRAFT):
        d = out / site
        users = site_users(dep, site)
        for user in users:
            passwords.setdefault(user, secrets.token_urlsafe(24))
        _write(d / "users.txt", "".join(f"{u}:{passwords[u]}\n" for u in users), secret=True)
        local_users = [u for u in users if u != SITE_USER]
        for user in local_users:
            creds.append(d / "credentials" / f"{user}.txt")
            _write(creds[-1], f"{user}:{passwords[user]}\n", secret=True)
    # the spacecraft router's own login to the ground router
    creds.append(out / SPACECRAFT / "credentials" / f"{SITE_USER}.txt")
    _write(creds[-1], f"{SITE_USER}:{passwords[SITE_USER]}\n", secret=True)
    make_certificates(out, dep.site_endpoint)
    return creds


def run_deploy(args: argparse.Namespace) -> int:
    out: Path = args.dir
    if out.exists() and any(out.iterdir()) and not args.force:
        raise UsageError([f"{out} is not empty (--force to overwrite)"], "nutmon deploy init")
    try:
        dep = Deployment(
            tuple(dict.fromkeys(args.spacecraft)),
            args.site_endpoint,
            args.ground_local,
            args.spacecraft_local,
            args.files or str(out.resolve()),
        )
    except ValueError as exc:
        raise UsageError([str(exc)], "nutmon deploy init") from None
    if args.configs_only:
        write_configs(dep, out)
        print(f"{out}: {GROUND}/ and {SPACECRAFT}/ router.json5 and node.json5", file=sys.stderr)
        return 0
    init(dep, out)
    g, s = out / GROUND, out / SPACECRAFT
    print(
        f"{out}: a ground site ({g}), a spacecraft site ({s}) and their CA ({out / 'ca'}: keep it off both)\n"
        f"  ground:     nutmon router --zenoh-config {g}/router.json5\n"
        f"              nutmon monitor --zenoh-config {g}/node.json5 "
        f"--credentials {g}/credentials/monitor.txt\n"
        f"              (record, view, cmd likewise with recorder.txt, viewer.txt, operator.txt)\n"
        f"  spacecraft: nutmon router --zenoh-config {s}/router.json5 --credentials "
        f"{s}/credentials/{SITE_USER}.txt\n"
        f"              nutmon sim SCENARIO --zenoh-config {s}/node.json5 --credentials "
        f"{s}/credentials/spacecraft-ID.txt",
        file=sys.stderr,
    )
    return 0


# --- nutmon router -----------------------------------------------------------------------------------------


def add_router_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "router",
        help="run a Zenoh router (a site's hub; the same protocol as zenohd)",
        description="A Zenoh router on loopback (default tcp/127.0.0.1:7447, the nodes' default hub) or "
        "on the endpoints given. --connect joins another router (another site). A --zenoh-config file "
        "gives everything else (authentication, access control, TLS); listening beyond loopback is "
        "said on stderr. SIGINT/SIGTERM stop it.",
        epilog="examples: nutmon router | nutmon router --listen tcp/127.0.0.1:7500 --connect "
        "tcp/127.0.0.1:7447 | nutmon router --zenoh-config site.json5",
    )
    add_bus_arguments(p)
    p.set_defaults(run=run_router)


def run_router(args: argparse.Namespace) -> int:
    listen = args.listen or ([] if args.zenoh_config else [HUB])
    cfg = session_config(
        args.zenoh_config,
        args.connect,
        listen,
        warn=lambda m: print(f"nutmon router: {m}", file=sys.stderr),
        credentials=read_credentials(args.credentials),  # its own, to the routers it connects to
    )
    cfg.insert_json5("mode", '"router"')
    stop = threading.Event()
    # the handlers first: opening waits on an unreachable --connect, and a stop then is honoured
    # (a port in use, an address not here: exit 2 with the reason)
    with on_stop_signals(stop.set), open_session(cfg) as session:
        token = session.liveliness().declare_token(node_alive_key("router"))
        endpoints = cfg.get_json("listen/endpoints")
        print(f"nutmon router: {session.info.zid()} listening on {endpoints}", file=sys.stderr, flush=True)
        while not stop.wait(0.5):
            pass
        token.undeclare()
    print("nutmon router: stopped", file=sys.stderr)
    return 0


PARSERS = {"deploy": add_deploy_parser, "router": add_router_parser}  # verb -> its parser's maker
