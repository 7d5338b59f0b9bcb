"""A fleet as deployed, in network namespaces: the base's router (mutual TLS, access control) and base
station; per robot its router (TLS to the base), optionally its fallback-radio bridge, and record senders.

Used by the fault-injection tests and ``benchmarks/fleet_soak.py``. Every process is started through a
:class:`tests.conftest.Processes`, so it is killed when the test ends.
"""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sextant.deploy import certs, fleet, toml
from sextant.schemas import Alert
from sextant.services.basestation.inbox import Inbox
from tests.conftest import Processes, read_line_with
from tests.fleet.netns import Fabric

SEXTANT = [sys.executable, "-m", "sextant"]
PRODUCER = Path(__file__).with_name("producer.py")
INJECTOR = Path(__file__).with_name("injector.py")


@dataclass
class Deployed:
    fabric: Fabric
    procs: Processes
    tmp: Path
    robot_extra: dict[str, Any] = field(default_factory=dict)
    """Tables merged into every robot's configuration (e.g. a ``[bus]`` clock offset)."""
    per_robot: dict[str, dict[str, Any]] = field(default_factory=dict)
    """Tables merged into one robot's configuration after ``robot_extra`` (robot name → tables)."""

    def __post_init__(self) -> None:
        self.pki = self.tmp / "pki"
        certs.init(self.pki)
        hosts = [link.base_ip for link in self.fabric.links + self.fabric.narrow_links]
        certs.issue(self.pki, certs.CertPlan(fleet.BASE_CN, hosts))
        self.names = [f"r{link.index}" for link in self.fabric.links]
        for name in self.names:
            certs.issue(self.pki, certs.CertPlan(name))
        self.base_toml = self._write_base()
        self.robot_tomls = {name: self._write_robot(name) for name in self.names}
        self.base_procs: list[subprocess.Popen[str]] = []
        self.robot_procs: dict[str, list[subprocess.Popen[str]]] = {name: [] for name in self.names}

    @property
    def inbox_path(self) -> Path:
        return self.tmp / "base" / "base-inbox.db"

    def _plan(self, name: str | None = None) -> fleet.FleetPlan:
        link = self.fabric.links[int(name[1:]) - 1] if name else None
        endpoints = [f"tls/{link.base_ip}:7447"] if link else ["tls/base:7447"]
        narrow = [link.dev for link in self.fabric.narrow_links]
        return fleet.FleetPlan(endpoints, self.names, listen_host="0.0.0.0", fallback_interfaces=narrow)

    def _write_base(self) -> Path:
        doc = fleet.base_config(self._plan(), fleet.Pki(self.pki, fleet.BASE_CN), self.tmp / "base")
        doc["service"]["health_period_s"] = 0.5
        doc["basestation"] = {"probe_period_s": 0.5}
        path = self.tmp / "base.toml"
        path.write_text(toml.dumps(doc))
        return path

    def _write_robot(self, name: str) -> Path:
        doc = fleet.robot_config(self._plan(name), fleet.Pki(self.pki, name), self.tmp / name)
        doc["service"]["health_period_s"] = 0.5
        index = int(name[1:])
        if self.fabric.narrow_links:
            narrow = self.fabric.narrow_links[index - 1]
            radio = f"tls/{narrow.base_ip}:{fleet.FALLBACK_PORT}"
            doc["mote"] = {"connect": [radio], "interfaces": [narrow.dev]}
        for tables in (self.robot_extra, self.per_robot.get(name, {})):
            for table, values in tables.items():
                doc.setdefault(table, {}).update(values)
        path = self.tmp / f"{name}.toml"
        path.write_text(toml.dumps(doc))
        return path

    def ns(self, name: str) -> str:
        return self.fabric.links[int(name[1:]) - 1].ns

    def start_base(self) -> None:
        self.base_procs = [self.start_base_router()]
        if self.fabric.narrow_links:
            self.base_procs.append(self.start_base_router("fallback_router"))
        self.base_procs.append(self.start_basestation())

    def start_base_router(self, table: str = "router") -> subprocess.Popen[str]:
        """The base's main router, or (``fallback_router``) its router for the fallback radio."""
        argv = [*SEXTANT, "deploy", "router", "--config", str(self.base_toml), "--table", table]
        router = self.procs.start(self.fabric.exec(self.fabric.base_ns, argv))
        read_line_with(router, " up: listen", 30)
        return router

    def start_basestation(self) -> subprocess.Popen[str]:
        argv = [*SEXTANT, "run", "basestation", "--robot", "base", "--config", str(self.base_toml)]
        base = self.procs.start(self.fabric.exec(self.fabric.base_ns, argv))
        read_line_with(base, "basestation running", 30)
        return base

    def start_robot(self, name: str) -> None:
        """The robot's router, and its fallback bridge when the fabric has a fallback radio."""
        self.robot_procs[name].append(self.start_robot_router(name))
        if self.fabric.narrow_links:
            argv = [*SEXTANT, "deploy", "mote", "--config", str(self.robot_tomls[name]), "--robot", name]
            mote = self.procs.start(self.fabric.exec(self.ns(name), argv))
            read_line_with(mote, "mote bridge", 30)  # connecting; up once its TLS handshake is done
            self.robot_procs[name].append(mote)

    def start_robot_router(self, name: str) -> subprocess.Popen[str]:
        argv = [*SEXTANT, "deploy", "router", "--config", str(self.robot_tomls[name])]
        router = self.procs.start(self.fabric.exec(self.ns(name), argv))
        read_line_with(router, " up: listen", 30)
        return router

    def in_base(self, argv: list[str]) -> subprocess.Popen[str]:
        return self.procs.start(self.fabric.exec(self.fabric.base_ns, argv))

    def in_robot(self, name: str, argv: list[str]) -> subprocess.Popen[str]:
        return self.procs.start(self.fabric.exec(self.ns(name), argv))

    def wait_mote_up(self, name: str, timeout_s: float = 150.0) -> None:
        """Until the fallback bridge's session is open (a TLS handshake at 60 B/s takes a while)."""
        mote = next(p for p in self.robot_procs[name] if "mote" in p.args)
        read_line_with(mote, "up: to", timeout_s)

    def sender(
        self,
        name: str,
        count: int,
        rate_hz: float,
        source: str = "detector",
        clock_offset_ns: int = 0,
        max_pages: int = 0,
    ) -> subprocess.Popen[str]:
        """A record producer on robot ``name`` (``producer.py``); it resumes from its outbox."""
        argv = [
            sys.executable, str(PRODUCER), "--db", str(self.tmp / f"{name}-{source}.db"),
            "--robot", name, "--source", source, "--count", str(count), "--rate", str(rate_hz),
            "--clock-offset-ns", str(clock_offset_ns), "--max-pages", str(max_pages),
        ]  # fmt: skip
        proc = self.procs.start(self.fabric.exec(self.ns(name), argv))
        self.robot_procs[name].append(proc)
        return proc


class Drain:
    """Reads a process's output on a thread of its own (a full pipe would stop a long-running service),
    keeping the lines for :meth:`wait` and for the test's failure message."""

    def __init__(self, proc: subprocess.Popen[str], log: Path | None = None) -> None:
        self.proc = proc
        self.log = log
        self.lines: list[str] = []
        self._cond = threading.Condition()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        out = self.log.open("a") if self.log else None
        for line in self.proc.stdout:
            if out is not None:
                out.write(line)
                out.flush()
            with self._cond:
                self.lines.append(line)
                self._cond.notify_all()

    def wait(self, needle: str, timeout_s: float, since: int = 0) -> str:
        """The first line from line ``since`` on that contains ``needle``."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                for line in self.lines[since:]:
                    if needle in line:
                        return line
                left = deadline - time.monotonic()
                if left <= 0 or (self.proc.poll() is not None and not self._cond.wait(0.5)):
                    tail = "".join(self.lines[-30:])
                    raise AssertionError(f"{self.proc.args} never printed {needle!r}:\n{tail}")
                self._cond.wait(min(left, 0.5))

    def text(self) -> str:
        with self._cond:
            return "".join(self.lines)


def stored(inbox_path: Path, robot: str, source: str = "detector") -> list[int]:
    """Sequence texts of the records the base stored for ``robot``/``source``, in arrival order."""
    if not inbox_path.exists():
        return []
    inbox = Inbox(inbox_path)
    try:
        out = []
        for rec in inbox.records(robot=robot, source=source):
            alert = Alert()
            alert.ParseFromString(rec.payload)
            if alert.code == "test":  # (not the outbox's own alerts)
                out.append(int(alert.text))
        return out
    finally:
        inbox.close()


def alert_codes(inbox_path: Path, robot: str) -> list[str]:
    """Codes of the alert records the base stored for ``robot``."""
    inbox = Inbox(inbox_path)
    try:
        codes = []
        for rec in inbox.records(robot=robot):
            alert = Alert()
            alert.ParseFromString(rec.payload)
            codes.append(alert.code)
        return codes
    finally:
        inbox.close()


def faults(inbox_path: Path) -> list[tuple[str, str, str]]:
    if not inbox_path.exists():
        return []
    inbox = Inbox(inbox_path)
    try:
        return inbox.faults()
    finally:
        inbox.close()


def summaries(inbox_path: Path, robot: str) -> list[tuple[str, str, int, str]]:
    if not inbox_path.exists():
        return []
    inbox = Inbox(inbox_path)
    try:
        return inbox.summaries(robot)
    finally:
        inbox.close()
