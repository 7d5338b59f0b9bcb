"""CLI commands of the runtime: ``sextant run`` (one service) and ``sextant demo`` (the local launcher)."""

from __future__ import annotations

import argparse
import logging
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from google.protobuf.message import Message

from sextant.errors import CommandError
from sextant.schemas import InitialPose, MarkResult, MissionState, MissionStatus, PoseStatus
from sextant.services.bus import streams as st
from sextant.services.bus.config import from_table, load_toml
from sextant.services.bus.launcher import Launcher, ProcessSpec, sextant_argv
from sextant.services.bus.session import Bus, BusConfig
from sextant.services.bus.shell import SERVICES, run_service, service_module

log = logging.getLogger("sextant.demo")
DEMO_CONFIG = Path(__file__).with_name("demo.toml")


@dataclass
class DemoProcess:
    service: str
    robot: str

    def validate(self) -> None:
        if self.service not in SERVICES:
            raise ValueError(f"service {self.service!r} is unknown (known: {', '.join(sorted(SERVICES))})")


@dataclass
class DemoVenue:
    """A generated venue the demo's simulator runs in; written first if ``directory`` has none."""

    kind: Literal["hall", "campus", "building"] = "hall"
    seed: int = 1000
    directory: Path = Path("out/demo/venue")
    job: str = ""
    """With a hall: also write ``<job>.xml``, the fair's first ``coord_points`` points."""
    coord_points: int = 12


@dataclass
class DemoInitialPose:
    """What the operator does first: tell the estimator roughly where the robot stands."""

    robot: str = "r1"
    pose: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    """x_m, y_m, yaw_rad in the map frame."""
    std_m: float = 0.3
    std_rad: float = 0.1


@dataclass
class DemoConfig:
    duration_s: float = 60.0
    venue: DemoVenue | None = None
    initial_pose: DemoInitialPose | None = None
    stop_when_done: bool = True
    """End the demo when a robot reports its mission done (or failed)."""
    processes: list[DemoProcess] = field(default_factory=list)


def prepare_venue(venue: DemoVenue) -> None:
    """Generate the venue unless it is there, and the demo's job from its fair (each demo marks the
    job afresh: a report of an earlier demo, which the mission would resume, is moved aside)."""
    from sextant.drivers.sim.venues import building, campus, common, hall
    from sextant.world.mission import first_coords, read_mission, write_mission

    if not (venue.directory / "world.json").exists():
        make: dict[str, Callable[..., Any]] = {
            "hall": hall.make_hall,
            "campus": campus.make_campus,
            "building": building.make_building,
        }
        log.info("demo: generating a %s (seed %d) in %s", venue.kind, venue.seed, venue.directory)
        common.write_venue(venue.directory, make[venue.kind](seed=venue.seed))
    if not venue.job:
        return
    job = venue.directory / f"{venue.job}.xml"
    if not job.exists() or sum(p.is_coord for p in read_mission(job)) != venue.coord_points:
        points = first_coords(read_mission(venue.directory / "mission.xml"), venue.coord_points)
        write_mission(job, points)
    log.info("demo: mission %s with %d points to mark", job, venue.coord_points)
    report = venue.directory / f"{venue.job}.report.xml"
    if report.exists():
        report.replace(report.with_suffix(".previous.xml"))
        log.info("demo: the previous report is now %s", report.with_suffix(".previous.xml"))


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="run one service", description="Run one Sextant service until SIGTERM.")
    p.add_argument("service", help=f"one of: {', '.join(sorted(SERVICES))}")
    p.add_argument("--robot", required=True, help="robot id (or 'base')")
    p.add_argument("--config", help="TOML configuration file")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("demo", help="run the embedded demo on loopback")
    p.add_argument("--config", default=str(DEMO_CONFIG), help="demo configuration (default: built in)")
    p.add_argument("--duration", type=float, help="seconds to run (default: from the config)")
    p.set_defaults(func=cmd_demo)


def cmd_run(args: argparse.Namespace) -> int:
    service_module(args.service)
    return run_service(args.service, args.robot, args.config)


def cmd_demo(args: argparse.Namespace) -> int:
    tables = load_toml(args.config)
    demo = from_table(DemoConfig, tables.get("demo"), f"{args.config} [demo]")
    bus_config = from_table(BusConfig, tables.get("bus"), f"{args.config} [bus]")
    busy = ports_in_use(demo, bus_config, tables)
    if busy:
        raise CommandError(
            f"{', '.join(busy)} in use: another demo or Sextant service runs on this machine "
            f"(stop it, or give this demo other ports in {args.config})"
        )
    if demo.venue is not None:
        prepare_venue(demo.venue)
    specs = [
        ProcessSpec(
            f"{p.service}@{p.robot}",
            sextant_argv("run", p.service, "--robot", p.robot, "--config", str(args.config)),
        )
        for p in demo.processes
    ]
    duration = args.duration if args.duration is not None else demo.duration_s
    log.info("demo: %d processes for %.0f s (Ctrl-C stops)", len(specs), duration)
    started = time.time()
    with Bus.open(bus_config, st.BASE, "demo") as bus:
        watcher = DemoWatcher(bus, demo.initial_pose)
        Launcher(specs).run(duration, until=watcher.done if demo.stop_when_done else None)
        watcher.report()
    for line in demo_results(tables, started):
        log.info("%s", line)
    return 0


def ports_in_use(demo: DemoConfig, bus: BusConfig, tables: dict[str, Any]) -> list[str]:
    """The loopback ports the demo's services would take that something already listens on: the
    embedded rendezvous (a second demo would join the first one's bus) and the operator's page."""
    wanted = []
    if bus.mode == "embedded":
        wanted.append((f"[bus] port {bus.port}", bus.port))
    if any(p.service == "ui" for p in demo.processes):
        port = int(tables.get("ui", {}).get("port", 8080))
        wanted.append((f"[ui] port {port}", port))
    busy = []
    for what, port in wanted:
        with socket.socket() as probe:
            probe.settimeout(0.5)
            if port and probe.connect_ex(("127.0.0.1", port)) == 0:
                busy.append(what)
    return busy


def demo_results(tables: dict[str, Any], since_s: float) -> list[str]:
    """Where the demo's mission report and recording are (from the mission and recorder tables)."""
    data_dir = Path(tables.get("service", {}).get("data_dir", "var"))
    lines = []
    mission = tables.get("mission", {})
    if mission.get("job"):
        job = Path(mission["job"]).stem
        report = Path(mission.get("jobs_dir", "out/venue")) / f"{job}.report.xml"
        lines.append(f"report: {report}" if report.exists() else f"report: none written ({report})")
    if "recorder" in tables:
        directory = Path(tables["recorder"].get("directory") or data_dir / "recordings")
        fresh = [p for p in directory.glob("*.mcap") if p.stat().st_mtime >= since_s]
        newest = max(fresh, key=lambda p: p.stat().st_mtime, default=None)
        lines.append(f"recording: {newest}" if newest else f"recording: none written in {directory}")
    return lines


def progress_bar(marked: int, failed: int, total: int, width: int = 20) -> str:
    """``[####xx......]  4/12 marked, 2 failed``: marked as #, failed as x."""
    if total <= 0:
        return f"[{'.' * width}]  {marked} marked, {failed} failed"
    ok = min(width, round(width * marked / total))
    bad = min(width - ok, round(width * failed / total))
    bar = "#" * ok + "x" * bad + "." * (width - ok - bad)
    return f"[{bar}] {marked:>{len(str(total))}}/{total} marked, {failed} failed"


class DemoWatcher:
    """Prints what the fleet does (records as the base stores them, services coming up), plays the
    operator's first step (the initial pose) and notices when a mission is over."""

    def __init__(self, bus: Bus, initial_pose: DemoInitialPose | None) -> None:
        self.bus = bus
        self.records: dict[str, int] = {}
        self.progress: dict[str, tuple[int, int, int]] = {}
        """Per robot: (points marked, failed, total) as its mission last reported them."""
        self.healthy: dict[str, float] = {}
        self.current: set[str] = set()
        """Robots whose mission has loaded its job in this run: until then their mission records
        are an earlier run's tail (its robot outbox delivers what the base had not acknowledged
        when that demo stopped, e.g. its final "stopped" with that run's counts)."""
        self.done = threading.Event()
        self.localised = threading.Event()
        self.posed = threading.Event()
        self._lock = threading.Lock()
        bus.subscribe(f"{st.PREFIX}/{st.BASE}/records/**", self._on_record, qos=st.RECORD)
        bus.subscribe(f"{st.PREFIX}/*/health", self._on_health, qos=st.STATUS)
        if initial_pose is not None:
            bus.subscribe_stream("pose", self._on_pose, robot=initial_pose.robot)
            threading.Thread(target=self._send_initial_pose, args=(initial_pose,), daemon=True).start()

    def _send_initial_pose(self, initial: DemoInitialPose) -> None:
        """Once the estimator is up; again only if it publishes no pose (a new initial pose resets it)."""
        estimator = f"{initial.robot}/estimator"
        while not self.done.is_set():
            with self._lock:
                up = estimator in self.healthy
            if not up:
                self.done.wait(0.5)
                continue
            x, y, yaw = initial.pose
            msg = InitialPose(x_m=x, y_m=y, yaw_rad=yaw)
            var_xy, var_yaw = initial.std_m**2, initial.std_rad**2
            msg.covariance.extend([var_xy, 0, 0, 0, var_xy, 0, 0, 0, var_yaw])
            msg.header.stamp_ns, msg.header.frame_id = self.bus.now_ns(), "map"
            self.bus.publish("initial_pose", msg, robot=initial.robot)
            log.info("operator: initial pose of %s at x %.2f m, y %.2f m", initial.robot, x, y)
            if self.posed.wait(10.0):
                return

    def _on_pose(self, _key: str, msg: Message) -> None:
        self.posed.set()
        if getattr(msg, "status", 0) == PoseStatus.POSE_STATUS_LOCALISED and not self.localised.is_set():
            self.localised.set()
            log.info("robot localised at x %.2f m, y %.2f m", msg.x_m, msg.y_m)  # type: ignore[attr-defined]

    def _on_record(self, key: str, msg: Message) -> None:
        kind = key.rsplit("/", 1)[-1]
        with self._lock:
            self.records[kind] = self.records.get(kind, 0) + 1
        robot = msg.header.robot if hasattr(msg, "header") else "?"  # type: ignore[attr-defined]
        if isinstance(msg, MissionStatus) and msg.message == "loaded":
            self.current.add(robot)
        if isinstance(msg, MarkResult | MissionStatus) and robot not in self.current:
            log.info("earlier run's record %s, delivered now: not this run's progress", key)
            return
        if isinstance(msg, MarkResult):
            done, failed, total = self.progress.get(robot, (0, 0, 0))
            done, failed = done + msg.marked, failed + (not msg.marked)
            self.progress[robot] = (done, failed, total)
            verdict = "marked" if msg.marked else f"failed ({msg.failure_reason})"
            log.info("%s point %s %s", progress_bar(done, failed, total), msg.point_id, verdict)
        elif isinstance(msg, MissionStatus):
            self.progress[robot] = (msg.points_done, msg.points_failed, msg.points_total)
            if msg.message not in ("goto", "align", "settle", "look", "runup", "text2", "recover", ""):
                log.info(
                    "%s mission %s: %s",
                    progress_bar(msg.points_done, msg.points_failed, msg.points_total),
                    msg.mission_id, msg.message,
                )  # fmt: skip
            if msg.state in (MissionState.MISSION_STATE_DONE, MissionState.MISSION_STATE_FAILED):
                self.done.set()
        else:
            log.info("record %s %s", key.removeprefix("sx/base/records/"), getattr(msg, "text", ""))

    def _on_health(self, key: str, msg: Message) -> None:
        who = f"{key.split('/')[1]}/{getattr(msg, 'service', '?')}"
        with self._lock:
            first = who not in self.healthy
            self.healthy[who] = time.monotonic()
        if first:
            log.info("service up: %s", who)

    def report(self) -> None:
        with self._lock:
            services = ", ".join(sorted(self.healthy)) or "none"
            records = ", ".join(f"{k}: {v}" for k, v in sorted(self.records.items())) or "none"
        log.info("demo finished; services seen: %s; records stored at the base: %s", services, records)
