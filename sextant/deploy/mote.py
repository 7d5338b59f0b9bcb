"""``sextant deploy mote``: the fallback-radio bridge of a robot (the SubT 60 B/s Mote network).

The SubT fleet (``002_…`` §3.4) had a second, very narrow radio network that carried detections when the
broad mesh was gone. Here a robot's outbox senders publish compact summaries of their pending records at
``sx/<robot>/compact/<source>`` (and faults at ``sx/<robot>/fault/<source>``) when acknowledgements stop;
this bridge takes those from the robot's own router and puts them, and nothing else, to the base's router
over the fallback link: a Zenoh session of its own (so its own transport, with a long lease and the
low-pass filter of :func:`sextant.deploy.compact.constrained_link_settings`), authenticated with the
robot's certificate like its router. The base stores summaries as previews; the full records follow over
the broad link when it returns.

Configuration: the ``[mote]`` table of the robot's file (its ``[router]`` table gives TLS settings)::

    [mote]
    connect = ["tls/10.20.0.1:7449"]   # the base's fallback router, over the fallback radio
    interfaces = ["mote0"]             # the fallback radio's network interface(s)
"""

from __future__ import annotations

import logging
import queue
import signal
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh

from sextant.deploy import compact
from sextant.services.bus import streams as st
from sextant.services.bus import watchdog
from sextant.services.bus.config import ConfigError, from_table, load_toml
from sextant.services.bus.session import BusConfig

log = logging.getLogger(__name__)


@dataclass
class MoteConfig:
    connect: list[str] = field(default_factory=list)
    """The base's endpoints over the fallback radio."""
    interfaces: list[str] = field(default_factory=list)
    """Network interfaces of the fallback radio (messages over 96 B never leave by them)."""
    lease_ms: int = 60_000

    def validate(self) -> None:
        if not self.connect:
            raise ValueError("connect: the base's endpoint over the fallback radio is missing")
        if not self.interfaces:
            raise ValueError("interfaces: name the fallback radio's interface (for the size filter)")
        if self.lease_ms < 10_000:
            raise ValueError(f"lease_ms: {self.lease_ms} ms; keep-alives would eat a 60 B/s link")


def _tls_only(router_zenoh: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in router_zenoh.items() if k.startswith("transport/link/tls/")}


def load(path: Path) -> tuple[BusConfig, BusConfig]:
    """The sessions of the bridge: to the robot's router, and to the base over the fallback link."""
    tables = load_toml(path)
    if "mote" not in tables:
        raise ConfigError(f"{path}: no [mote] table (the fallback radio's endpoint and interface)")
    mote = from_table(MoteConfig, tables["mote"], f"{path} [mote]")
    local = from_table(BusConfig, tables.get("bus"), f"{path} [bus]")
    router = tables.get("router", {})
    settings = {
        "scouting/multicast/enabled": False,
        **_tls_only(router.get("zenoh", {})),
        **compact.constrained_link_settings(mote.interfaces, lease_ms=mote.lease_ms),
    }
    settings["connect/timeout_ms"] = 2 * mote.lease_ms
    return local, BusConfig(mode="client", connect=mote.connect, zenoh=settings)


class Bridge:
    """Forwards a robot's compact summaries and faults from its router to the base's (one way)."""

    def __init__(self, robot: str, local: BusConfig, remote: BusConfig) -> None:
        self.robot = robot
        self.local = local
        self.remote = remote

    def _open_remote(self, stop: threading.Event) -> zenoh.Session | None:
        """The session over the radio; the TLS handshake alone takes most of a minute at 60 B/s."""
        while not stop.is_set():
            try:
                return zenoh.open(self.remote.to_zenoh())
            except zenoh.ZError as exc:
                log.warning("mote bridge of %s: %s; trying again", self.robot, exc)
                stop.wait(1.0)
        return None

    def run(self, stop: threading.Event) -> None:
        samples: queue.Queue[zenoh.Sample] = queue.Queue(maxsize=4096)
        log.info("mote bridge of %s connecting to %s", self.robot, self.remote.connect)
        remote = self._open_remote(stop)
        if remote is None:
            return
        with remote as out, zenoh.open(self.local.to_zenoh()) as inside:
            subs = [  # Zenoh's callback only queues; our thread puts (BLOCK may wait on the radio)
                inside.declare_subscriber(f"{st.PREFIX}/{self.robot}/{kind}/*", samples.put_nowait)
                for kind in ("compact", "fault")
            ]
            log.info("mote bridge of %s up: to %s", self.robot, self.remote.connect)
            watchdog.notify("READY=1")
            publishers: dict[str, zenoh.Publisher] = {}
            period_s, last = watchdog.limit_period(5.0), time.monotonic()
            while not stop.is_set():
                if time.monotonic() - last > period_s:
                    watchdog.notify("WATCHDOG=1")
                    last = time.monotonic()
                try:
                    sample = samples.get(timeout=0.2)
                except queue.Empty:
                    continue
                key = str(sample.key_expr)
                if key not in publishers:
                    publishers[key] = out.declare_publisher(
                        key, encoding=sample.encoding, priority=compact.COMPACT.zenoh_priority,
                        congestion_control=compact.COMPACT.congestion_control, express=True,
                    )  # fmt: skip
                publishers[key].put(sample.payload)
            for sub in subs:
                sub.undeclare()


def main(config_path: Path, robot: str) -> int:
    local, remote = load(config_path)
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    Bridge(robot, local, remote).run(stop)
    return 0
