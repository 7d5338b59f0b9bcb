"""The Zenoh topology of a fleet: what the base's and each robot's configuration files say.

The base runs a Zenoh router listening with TLS (mutual: every peer shows a certificate signed by the
fleet CA) for the robots, and on plain TCP on loopback for the base's own services. Each robot runs a
router of its own on loopback for its services, so that robot-local traffic (scans, ``cmd_vel``) never
crosses the radio; that router connects to the base over TLS, to a primary endpoint and a fallback one.

The base's router enforces access control, with subjects named by certificate common name: robot
``r1`` may publish only under ``sx/r1/**`` (and hold liveliness under ``sx/@alive/r1/**``), may not
publish commands (``mission_cmd``, ``initial_pose``) even under its own prefix, and receives only its
own keys and the base's; the base (its loopback services, or a holder of the ``base`` certificate) may
do everything; anyone else can do nothing (``default_permission = "deny"``).

With a fallback radio (``FleetPlan.fallback_interfaces``) the base runs a second router for it
(``[fallback_router]``: same TLS and access control, the radio's long lease and size filter), which the
robots' mote bridges reach; the main router keeps the short lease that brings a broad link back fast.

Each file holds a ``[bus]`` table for the services (:class:`~sextant.services.bus.session.BusConfig`)
and a ``[router]`` table of the same shape for ``sextant deploy router``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sextant.deploy import compact
from sextant.services.bus import streams as st

ROUTER_PORT = 7447
"""The base router's TLS port, and each robot router's loopback port."""
BASE_LOCAL_PORT = 7448
"""The base router's loopback TCP port for the base's own services."""
COMMAND_STREAMS = ("mission_cmd", "initial_pose")
"""Streams under a robot's prefix that only the base may publish."""
ALL_MESSAGES = [
    "put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
    "liveliness_token", "liveliness_query", "declare_liveliness_subscriber",
]  # fmt: skip
DECLARATIONS = [
    "declare_subscriber", "declare_queryable", "liveliness_token", "declare_liveliness_subscriber",
    "liveliness_query",
]  # fmt: skip
SUBSCRIPTIONS = ["declare_subscriber", "declare_queryable", "declare_liveliness_subscriber"]
BASE_CN = "base"
FALLBACK_PORT = 7449
"""The base's fallback router's TLS port (the robots' mote bridges come in there)."""
FALLBACK_KEYS = ("low_pass_filter", "transport/link/tx/lease", "transport/unicast/accept_timeout")
"""What the base's fallback router takes of :func:`~sextant.deploy.compact.constrained_link_settings`.

A router of its own, not the base's main one: each side of a Zenoh link expires the other after the
lease the *other* advertises, and one router advertises one lease on all its links. With the long lease
the radio needs on the main router, a robot's router kept its dead session to the base through a broad
link's cut and recovered ~50 s after the link came back (0.7 s with the 3 s lease; measured with a 60 s
cut, ``tests/fleet``)."""


@dataclass
class Pki:
    """Where a host finds the fleet CA and its own certificate and key (PEM files)."""

    directory: Path
    name: str

    @property
    def ca(self) -> Path:
        return self.directory / "ca.pem"

    @property
    def cert(self) -> Path:
        return self.directory / f"{self.name}.pem"

    @property
    def key(self) -> Path:
        return self.directory / f"{self.name}.key"


@dataclass
class FleetPlan:
    """Addresses and names of one fleet; the same plan gives every host its configuration."""

    base_endpoints: list[str] = field(default_factory=lambda: ["tls/base:7447"])
    """The base router as robots reach it, primary first, then fallbacks (e.g. another radio)."""
    robots: list[str] = field(default_factory=list)
    """Robot identities (certificate common names) the base grants their own key space."""
    listen_host: str = "0.0.0.0"
    """The address the base's TLS listener binds."""
    listen_port: int = ROUTER_PORT
    base_local_port: int = BASE_LOCAL_PORT
    robot_local_port: int = ROUTER_PORT
    lease_ms: int = 3000
    """Zenoh lease: a silent radio link is declared lost after this long."""
    reconnect_ms: int = 1000
    """A robot's router retries a lost base at most this far apart (Zenoh's default backs off to 4 s),
    so records flow again within about this long of the link coming back."""
    fallback_interfaces: list[str] = field(default_factory=list)
    """The base's interfaces on a fallback radio of a few hundred bit/s: the base then also runs a
    fallback router (``[fallback_router]``, on ``fallback_port``) where the robots' mote bridges come in:
    nothing over 96 B leaves by those interfaces, handshakes may take minutes, and it advertises a long
    lease so that its keep-alives do not fill them."""
    fallback_port: int = FALLBACK_PORT

    def validate(self) -> None:
        if not self.base_endpoints:
            raise ValueError("base_endpoints: the robots need at least one endpoint of the base")
        for endpoint in self.base_endpoints:
            if not endpoint.startswith("tls/"):
                raise ValueError(f"base_endpoints: {endpoint!r} is not a tls/ endpoint")
        for robot in self.robots:
            problem = "the base's own name" if robot == st.BASE else st.robot_name_problem(robot)
            if problem:
                raise ValueError(f"robots: {robot!r} is not a usable robot name: {problem}")


def tls_settings(pki: Pki, listen: bool) -> dict[str, Any]:
    """``transport/link/tls/*`` settings: mutual TLS with the fleet CA; certificate on each side."""
    side = "listen" if listen else "connect"
    return {
        "transport/link/tls/root_ca_certificate": str(pki.ca),
        f"transport/link/tls/{side}_certificate": str(pki.cert),
        f"transport/link/tls/{side}_private_key": str(pki.key),
        "transport/link/tls/enable_mtls": True,
    }


def _rule(rule_id: str, messages: list[str], keys: list[str], flow: str, allow: bool = True) -> dict:
    return {
        "id": rule_id, "messages": messages, "flows": [flow],
        "permission": "allow" if allow else "deny", "key_exprs": keys,
    }  # fmt: skip


def access_control(plan: FleetPlan) -> dict[str, Any]:
    """The base router's ``access_control`` table for ``plan``'s robots."""
    # ``**`` does not match a verbatim chunk (``@alive``): presence needs its own key expression.
    everything = ["**", f"{st.ALIVE}/**"]
    rules = [_rule("base-all-in", ALL_MESSAGES, everything, "ingress"),
             _rule("base-all-out", ALL_MESSAGES, everything, "egress")]  # fmt: skip
    subjects: list[dict[str, Any]] = [
        {"id": "base-local", "interfaces": ["lo"], "link_protocols": ["tcp"]},
        {"id": "base-cert", "cert_common_names": [BASE_CN]},
    ]
    policies = [
        {"id": "base", "rules": ["base-all-in", "base-all-out"], "subjects": ["base-local", "base-cert"]}
    ]
    base = f"{st.PREFIX}/{st.BASE}"
    for robot in plan.robots:
        own = f"{st.PREFIX}/{robot}"
        alive = f"{st.ALIVE}/{robot}"
        visible = [f"{own}/**", f"{base}/**", f"{alive}/**", f"{st.ALIVE}/{st.BASE}/**"]
        ids = [
            f"{robot}-send",
            f"{robot}-declare",
            f"{robot}-no-commands",
            f"{robot}-receive",
            f"{robot}-interests",
        ]
        rules += [
            # What the robot may send: data under its own prefix, replies to the base's clock probes.
            _rule(ids[0], ["put", "delete", "reply"], [f"{own}/**"], "ingress"),
            _rule(ids[1], DECLARATIONS, visible, "ingress"),
            # Deny wins over allow: commands come from the base only, even under the robot's prefix.
            _rule(ids[2], ["put", "delete"], [f"{own}/{name}" for name in COMMAND_STREAMS], "ingress",
                  allow=False),
            # What the robot may receive: its own keys, the base's (acks, records), the base's presence.
            _rule(ids[3], ALL_MESSAGES, visible, "egress"),
            # The robot's router must learn what the base subscribes to (``sx/*/rec/**``...) to route its
            # own data there; declarations carry key expressions, not data.
            _rule(ids[4], SUBSCRIPTIONS, ["**"], "egress"),
        ]  # fmt: skip
        subjects.append({"id": robot, "cert_common_names": [robot]})
        policies.append({"id": f"robot-{robot}", "rules": ids, "subjects": [robot]})
    return {
        "enabled": True, "default_permission": "deny",
        "rules": rules, "subjects": subjects, "policies": policies,
    }  # fmt: skip


def _common(plan: FleetPlan) -> dict[str, Any]:
    return {"scouting/multicast/enabled": False, "transport/link/tx/lease": plan.lease_ms}


def base_config(plan: FleetPlan, pki: Pki, data_dir: Path) -> dict[str, Any]:
    """The base station's configuration document (``[bus]``, ``[router]``, ``[service]``)."""
    plan.validate()
    local = f"tcp/127.0.0.1:{plan.base_local_port}"
    router_zenoh = {**_common(plan), **tls_settings(pki, listen=True), "access_control": access_control(plan)}
    document: dict[str, Any] = {
        "bus": {"mode": "client", "connect": [local], "zenoh": _common(plan)},
        "router": {
            "mode": "router",
            "listen": [f"tls/{plan.listen_host}:{plan.listen_port}", local],
            "zenoh": router_zenoh,
        },
        "service": {"data_dir": str(data_dir)},
    }
    if plan.fallback_interfaces:
        document["fallback_router"] = fallback_router(plan, router_zenoh, local)
    return document


def fallback_router(plan: FleetPlan, router_zenoh: dict[str, Any], local: str) -> dict[str, Any]:
    """The base's second router, for the fallback radio: the same TLS and access control, the radio's
    long lease, size filter and accept timeout; it reaches the main router over loopback (trusted)."""
    narrow = compact.constrained_link_settings(plan.fallback_interfaces)
    return {
        "mode": "router",
        "listen": [f"tls/{plan.listen_host}:{plan.fallback_port}"],
        "connect": [local],
        "zenoh": {**router_zenoh, **{key: narrow[key] for key in FALLBACK_KEYS}},
    }


def robot_config(plan: FleetPlan, pki: Pki, data_dir: Path) -> dict[str, Any]:
    """A robot's configuration document: services on its own router, which reaches the base over TLS."""
    plan.validate()
    local = f"tcp/127.0.0.1:{plan.robot_local_port}"
    return {
        "bus": {"mode": "client", "connect": [local], "zenoh": _common(plan)},
        "router": {
            "mode": "router",
            "listen": [local],
            # A router connects to every endpoint it is given and retries each: the fallback link is up
            # whenever the primary is down.
            "connect": list(plan.base_endpoints),
            "zenoh": {
                **_common(plan),
                **tls_settings(pki, listen=False),
                "connect/retry": {
                    "period_init_ms": min(500, plan.reconnect_ms),
                    "period_max_ms": plan.reconnect_ms,
                    "period_increase_factor": 2,
                },
            },
        },
        "service": {"data_dir": str(data_dir)},
    }
