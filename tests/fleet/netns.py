"""Network namespaces joined by a veth pair, made by the fleet tests on this machine only.

``Fabric`` makes a namespace for the base and one per robot, each robot joined to the base by its own
veth pair (base side ``10.77.<i>.1``, robot side ``10.77.<i>.2``); a robot's link can be cut, restored,
rate-limited (tbf) or degraded (netem). Everything is removed on exit, even after a failure.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

IMPAIR = Path(__file__).with_name("impair.py")


def available() -> str | None:
    """Why namespaces cannot be used here, or None if they can."""
    if os.geteuid() != 0:
        return "network namespaces need root"
    missing = [tool for tool in ("ip", "tc") if shutil.which(tool) is None]
    return f"missing {', '.join(missing)} (apt-get install iproute2)" if missing else None


def _ip(*args: str) -> None:
    done = subprocess.run(["ip", *args], capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {done.stderr.strip()}")


def _tc(ns: str, *args: str) -> None:
    done = subprocess.run(["ip", "netns", "exec", ns, "tc", *args], capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"tc {' '.join(args)} in {ns}: {done.stderr.strip()}")


@dataclass
class RobotLink:
    """One robot's namespace and its veth pair to the base."""

    index: int
    ns: str
    base_ns: str
    dev: str
    """Interface name on both sides (each in its own namespace)."""
    net: int = 77
    """Second octet of the link's addresses (77: the broad link, 78: the fallback radio)."""
    control: Path | None = None
    """The control file of this link's user-space impairment bridge (``impair.py``), if it has one."""

    @property
    def base_ip(self) -> str:
        return f"10.{self.net}.{self.index}.1"

    @property
    def robot_ip(self) -> str:
        return f"10.{self.net}.{self.index}.2"

    def _both(self, *args: str) -> None:
        for ns in (self.base_ns, self.ns):
            _ip("-n", ns, *args)

    def cut(self) -> None:
        """Take the link down on both sides: nothing passes, as when a robot drives out of range."""
        self._both("link", "set", "dev", self.dev, "down")

    def restore(self) -> None:
        self._both("link", "set", "dev", self.dev, "up")

    def shape(self, rate_bit_s: int, limit_bytes: int = 1500) -> None:
        """Limit both directions to ``rate_bit_s`` (token bucket, one MTU of burst)."""
        for ns in (self.base_ns, self.ns):
            _tc(ns, "qdisc", "replace", "dev", self.dev, "root", "tbf", "rate", f"{rate_bit_s}bit",
                "burst", "1600", "limit", str(limit_bytes))  # fmt: skip

    def degrade(self, loss_pct: float, delay_ms: int) -> None:
        """Lose ``loss_pct`` % of the frames and delay the rest ``delay_ms``, each way."""
        if self.control is not None:
            self.control.write_text(json.dumps({"loss": loss_pct / 100, "delay_ms": delay_ms}))
            return
        for ns in (self.base_ns, self.ns):
            _tc(ns, "qdisc", "replace", "dev", self.dev, "root", "netem", "loss", f"{loss_pct}%",
                "delay", f"{delay_ms}ms")  # fmt: skip

    def clear(self) -> None:
        if self.control is not None:
            self.control.write_text("{}")
        for ns in (self.base_ns, self.ns):
            subprocess.run(["ip", "netns", "exec", ns, "tc", "qdisc", "del", "dev", self.dev, "root"],
                           capture_output=True)  # fmt: skip


@dataclass
class Fabric:
    """The base's namespace and ``robots`` robot namespaces; use in a ``with`` block."""

    robots: int = 1
    narrow: bool = False
    """Also join each robot to the base by a second veth (``narrow_links``): the fallback radio."""
    impaired: bool = False
    """Pass each robot's broad link through ``impair.py`` (for loss and delay without sch_netem): the
    robot's address moves to one end of a veth pair inside its namespace, bridged to the link."""
    workdir: Path = Path("/tmp")
    bridges: list[subprocess.Popen[str]] = field(default_factory=list)
    tag: str = field(default_factory=lambda: f"sx{os.getpid() % 100000}")
    links: list[RobotLink] = field(default_factory=list)
    narrow_links: list[RobotLink] = field(default_factory=list)

    @property
    def base_ns(self) -> str:
        return f"{self.tag}-base"

    def exec(self, ns: str, argv: list[str]) -> list[str]:
        """``argv`` run inside namespace ``ns``."""
        return ["ip", "netns", "exec", ns, *argv]

    def __enter__(self) -> Fabric:
        try:
            _ip("netns", "add", self.base_ns)
            _ip("-n", self.base_ns, "link", "set", "lo", "up")
            for i in range(1, self.robots + 1):
                link = RobotLink(i, f"{self.tag}-r{i}", self.base_ns, f"{self.tag}v{i}")
                _ip("netns", "add", link.ns)
                self.links.append(link)
                _ip("-n", link.ns, "link", "set", "lo", "up")
                self._veth(link)
                if self.impaired:
                    self._impair(link)
                if self.narrow:
                    self.narrow_links.append(RobotLink(i, link.ns, self.base_ns, f"{self.tag}n{i}", 78))
                    self._veth(self.narrow_links[-1])
        except BaseException:
            self.__exit__()
            raise
        return self

    def _veth(self, link: RobotLink) -> None:
        _ip("link", "add", link.dev, "netns", self.base_ns, "type", "veth",
            "peer", "name", link.dev, "netns", link.ns)  # fmt: skip
        _ip("-n", self.base_ns, "addr", "add", f"{link.base_ip}/24", "dev", link.dev)
        _ip("-n", link.ns, "addr", "add", f"{link.robot_ip}/24", "dev", link.dev)
        link.restore()

    def _impair(self, link: RobotLink) -> None:
        inner, outer = f"{self.tag}a{link.index}", f"{self.tag}b{link.index}"
        _ip("-n", link.ns, "link", "add", inner, "type", "veth", "peer", "name", outer)
        _ip("-n", link.ns, "addr", "del", f"{link.robot_ip}/24", "dev", link.dev)
        _ip("-n", link.ns, "addr", "add", f"{link.robot_ip}/24", "dev", inner)
        for dev in (inner, outer, link.dev):
            _ip("-n", link.ns, "link", "set", "dev", dev, "up")
        for dev in (outer, link.dev):
            _ip("-n", link.ns, "link", "set", "dev", dev, "promisc", "on")
        # No segmentation offload: every frame the bridge handles must fit the link's MTU.
        for ns, dev in ((link.ns, inner), (link.ns, outer), (link.ns, link.dev), (self.base_ns, link.dev)):
            _ip("-n", ns, "link", "set", "dev", dev, "gso_max_size", "1500", "gro_max_size", "1500")
        link.control = self.workdir / f"{self.tag}-impair{link.index}.json"
        link.control.write_text("{}")
        argv = [sys.executable, str(IMPAIR), link.dev, outer, str(link.control)]
        bridge = subprocess.Popen(self.exec(link.ns, argv), stdout=subprocess.PIPE, text=True)
        self.bridges.append(bridge)
        assert bridge.stdout is not None and bridge.stdout.readline().strip() == "bridging"

    def __exit__(self, *_exc: object) -> None:
        for bridge in self.bridges:
            bridge.kill()
            bridge.wait()
        self.bridges.clear()
        for ns in [link.ns for link in self.links] + [self.base_ns]:
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)  # removes its veth ends too
        self.links.clear()
        self.narrow_links.clear()
