"""Two-site deployment: the spacecraft side and the ground side, each with its own Zenoh router.

Pure: ids and endpoints in, Zenoh configuration documents (JSON-ready dicts) out; `cmd_deploy` writes
them, with the secrets (users, passwords, certificates).

    spacecraft host                                   ground host
    sim / flight computer --usrpwd--> router ==mTLS==> router <--usrpwd-- monitor, recorder, viewer,
                                                                          operator (nutmon cmd)

- Nodes are Zenoh clients of their site's router on loopback and authenticate with a user and password
  (usrpwd), one user per role; a spacecraft's user is `spacecraft-<id>`.
- The two routers are joined by one mutually authenticated TLS link (each presents a certificate of the
  deployment's CA; the spacecraft router dials the ground router's site endpoint) and, over it, the
  spacecraft router's usrpwd user `site-spacecraft`. Each router knows the other by the common name of
  its certificate, the only identity a dialling router learns of the one it dials.
- Each router enforces the same access policy (Zenoh ACL, default deny) on its own links: every
  authenticated node may read everything under `nutmon/` and declare what reading needs (subscribers,
  queries, queryables, liveliness), and may write (put, delete, reply, liveliness tokens) only its
  role's keys:
    - operator: the commands `nutmon/<id>/cmd/<name>`, nothing else;
    - spacecraft-<id>: its own `nutmon/<id>/telemetry|truth|config` and command acks
      `nutmon/<id>/cmd/<name>/ack`;
    - monitor: `nutmon/*/monitor/**`;
    - recorder and viewer: nothing (they only subscribe);
    - the other site's router: what that site's nodes may write across (the spacecraft side its crafts'
      keys, the ground side the commands to them).
  zenoh-ext's advanced publishers and subscribers keep their caches and liveliness under `<key>/@adv/**`
  (a verbatim chunk that `**` does not match), so every key set carries its `@adv` form too.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from nutmon.schemas.codec import ROOT, CraftPattern

__all__ = [
    "GROUND",
    "ROLES",
    "SPACECRAFT",
    "Deployment",
    "access_policy",
    "node_config",
    "router_config",
    "site_users",
    "spacecraft_user",
]

GROUND, SPACECRAFT = "ground", "spacecraft"
SITE_CN = {GROUND: "ground-router", SPACECRAFT: "spacecraft-router"}  # router certificates' common names
SITE_USER = "site-spacecraft"  # the spacecraft router's usrpwd user on the ground router
ROLES = ("operator", "monitor", "recorder", "viewer")  # the ground side's users (beside the spacecraft's)

# Zenoh ACL message types
_DATA = ["put", "delete", "reply", "liveliness_token"]
_DECLARE = [
    "declare_subscriber",
    "declare_queryable",
    "query",
    "declare_liveliness_subscriber",
    "liveliness_query",
]
_ALL = _DATA + _DECLARE


def spacecraft_user(craft: str) -> str:
    return f"spacecraft-{craft}"


def _adv(keys: list[str]) -> list[str]:
    """The keys and their zenoh-ext `@adv` sub-keys (caches, heartbeats, liveliness)."""
    return keys + [f"{k}/@adv/**" for k in keys]


def _spacecraft_writes(craft: str) -> list[str]:
    k = f"{ROOT}/{craft}"
    return [
        *_adv([f"{k}/telemetry", f"{k}/truth", f"{k}/config", f"{k}/cmd/*/ack"]),
        f"{ROOT}/.nodes/sim/*",
        f"{k}/alive/sim",
    ]


_ROLE_WRITES: dict[str, list[str]] = {
    "operator": [f"{ROOT}/*/cmd/*"],
    "monitor": [*_adv([f"{ROOT}/*/monitor/**"]), f"{ROOT}/.nodes/monitor/*", f"{ROOT}/*/alive/monitor"],
    "recorder": [f"{ROOT}/.nodes/record/*"],
    "viewer": [],
}


@dataclass(frozen=True)
class Deployment:
    """What the configuration is generated from.

    crafts: spacecraft ids (no wildcards). site_endpoint: where the ground router listens for the
    spacecraft router (a `tls/` endpoint the two hosts can reach, e.g. `tls/[fd00::2]:7450`).
    ground_local / spacecraft_local: each site's loopback endpoint for its own nodes. files: the folder
    the configuration refers to for its secrets (users files, certificates), absolute or relative to
    where the routers are started."""

    crafts: tuple[str, ...]
    site_endpoint: str
    ground_local: str = "tcp/127.0.0.1:7447"
    spacecraft_local: str = "tcp/127.0.0.1:7447"
    files: str = "."

    def __post_init__(self) -> None:
        if not self.crafts:
            raise ValueError("a deployment needs at least one spacecraft id")
        for c in self.crafts:
            if "*" in c:
                raise ValueError(f"spacecraft id {c!r}: no wildcards in a deployment")
            CraftPattern(c)  # raises for an id that cannot be a key chunk
        if not self.site_endpoint.startswith("tls/"):
            raise ValueError(f"site endpoint {self.site_endpoint!r}: the link between sites is tls/")

    def path(self, site: str, name: str) -> str:
        return f"{self.files}/{site}/{name}"


def site_users(dep: Deployment, site: str) -> list[str]:
    """The usrpwd users a site's router accepts (its nodes; on the ground, also the spacecraft router)."""
    if site == SPACECRAFT:
        return [spacecraft_user(c) for c in dep.crafts]
    return [*ROLES, SITE_USER]


def access_policy(dep: Deployment, site: str) -> dict[str, Any]:
    """The `access_control` section of one site's router (see the module docstring)."""
    read = f"{ROOT}/**"
    reads = _adv([read])
    rules: list[dict[str, Any]] = [
        # everyone authenticated reads everything (egress: what the router delivers to them) ...
        {"id": "read", "permission": "allow", "flows": ["egress"], "messages": _ALL, "key_exprs": reads},
        # ... and declares what reading needs; the zenoh-ext liveliness of its subscribers included
        {
            "id": "declare",
            "permission": "allow",
            "flows": ["ingress"],
            "messages": _DECLARE,
            "key_exprs": reads,
        },
        {
            "id": "adv-liveliness",
            "permission": "allow",
            "flows": ["ingress"],
            "messages": ["liveliness_token"],
            "key_exprs": [f"{read}/@adv/**"],
        },
    ]
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []

    def grant(subject: dict[str, Any], writes: list[str]) -> None:
        subjects.append(subject)
        names = ["read", "declare", "adv-liveliness"]
        if writes:
            rule = f"write-{subject['id']}"
            rules.append(
                {
                    "id": rule,
                    "permission": "allow",
                    "flows": ["ingress"],
                    "messages": _DATA,
                    "key_exprs": writes,
                }
            )
            names.append(rule)
        policies.append({"id": subject["id"], "rules": names, "subjects": [subject["id"]]})

    router_token = [f"{ROOT}/.nodes/router/*"]
    if site == GROUND:
        for role in ROLES:
            grant({"id": role, "usernames": [role]}, _ROLE_WRITES[role])
        across = [k for c in dep.crafts for k in _spacecraft_writes(c)] + router_token
        grant({"id": "spacecraft-site", "cert_common_names": [SITE_CN[SPACECRAFT]]}, across)
    else:
        for c in dep.crafts:
            grant({"id": spacecraft_user(c), "usernames": [spacecraft_user(c)]}, _spacecraft_writes(c))
        across = [f"{ROOT}/{c}/cmd/*" for c in dep.crafts] + router_token
        grant({"id": "ground-site", "cert_common_names": [SITE_CN[GROUND]]}, across)
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def router_config(dep: Deployment, site: str) -> dict[str, Any]:
    """A site router's Zenoh configuration: loopback for its nodes, the mTLS site link, usrpwd, ACL."""
    local = dep.ground_local if site == GROUND else dep.spacecraft_local
    tls = {
        "root_ca_certificate": dep.path(site, "tls/ca.pem"),
        "enable_mtls": True,
        "listen_private_key": dep.path(site, "tls/router.key"),
        "listen_certificate": dep.path(site, "tls/router.pem"),
        "connect_private_key": dep.path(site, "tls/router.key"),
        "connect_certificate": dep.path(site, "tls/router.pem"),
    }
    # the spacecraft router's own user and password to the ground router come from `nutmon router
    # --credentials spacecraft/credentials/site-spacecraft.txt`, not from this file
    auth = {"dictionary_file": dep.path(site, "users.txt")}
    return {
        "mode": "router",
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": True}},
        "listen": {"endpoints": [local, dep.site_endpoint] if site == GROUND else [local]},
        "connect": {"endpoints": [dep.site_endpoint] if site == SPACECRAFT else []},
        "timestamping": {"enabled": True},
        "transport": {"link": {"tls": tls}, "auth": {"usrpwd": auth}},
        "access_control": access_policy(dep, site),
    }


def node_config(dep: Deployment, site: str) -> dict[str, Any]:
    """A node's Zenoh configuration on one site: a client of that site's router (its credentials come
    from --credentials or the environment, never from this shared file)."""
    local = dep.ground_local if site == GROUND else dep.spacecraft_local
    return {
        "mode": "client",
        "scouting": {"multicast": {"enabled": False}},
        # a client's first connection is retried for 10 s (zenoh's default for a client is one try: a
        # router busy with other handshakes, seen here with nodes started together, refused a node)
        "connect": {"endpoints": [local], "timeout_ms": 10000, "retry": {"period_init_ms": 250}},
        "listen": {"endpoints": []},
    }
