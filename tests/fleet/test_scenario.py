"""The field scenario of issue 10 (``002_…`` §3.4, §5.3): a base and three robots in network namespaces,
each robot running the real services (``sextant run sim``, estimator, mission on a small hall job; the
detector searching for a phone on each; a recorder on r2) behind its own router with its own TLS
certificate, r1 also with its fallback-radio bridge on a 480 bit/s link. Faults, in turn:

1. r1's broad link cut for 60 s (summaries cross its fallback radio meanwhile); at the same time every
   service of r2 SIGKILLed in turn and restarted (as systemd would: sim, estimator, detector, recorder,
   and the mission once it has marked a point), and r3's link at 30 % loss and 300 ms delay each way
   for 40 s (``impair.py``);
2. r1's broad link throttled to 480 bit/s for 30 s; at the same time all of r3's processes killed at
   once and restarted;
3. the base (both its routers, the base station, the operator's page) killed and restarted.

After each: poses arrive at the base again; the robot's records (mark results, detections, alerts,
mission states) arrive; a restarted mission resumes from its report; the fault reached the operator as
an alert at the base (``presence.lost``, ``link.degraded``, ``base.restarted``). At the end: every
record each outbox numbered is stored by the base once, in order (or still held by the outbox, in
flight); no point was marked twice; nothing but the fleet's robots and the base raised a fault.

The operator's part is played as at the page: the first click of each robot's pose, and a new click
where the robot stands (about 14 cm and 1 degree off, like the first) after its estimator or simulator
was restarted. A simulator restarted after a SIGKILL resumes where the robot stood and when
(``worldside.py`` notes the truth), since a real robot does not jump when its drivers restart. The
simulation runs at ``SPEED`` times real time. With ``-s`` it prints the timeline and the figures
(records per robot, recovery times); about 2.5-4 minutes on a loaded machine.
"""

from __future__ import annotations

import json
import math
import signal
import sqlite3
import subprocess
import sys
import threading
import time
import tomllib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from sextant.deploy import toml
from sextant.drivers.sim.venues.common import write_venue
from sextant.drivers.sim.venues.hall import make_hall
from sextant.schemas import MarkResult
from sextant.services.basestation.inbox import Inbox
from sextant.world.mission import first_coords, read_mission, write_mission
from tests.conftest import Processes, wait_for
from tests.fleet.deployed import SEXTANT, Deployed, Drain
from tests.fleet.netns import Fabric, available

HERE = Path(__file__).parent
ROBOTS = ("r1", "r2", "r3")
SPEED = 1.0
"""Real time: on this shared machine three estimators at twice real time fell behind their scans."""
POINTS = {"r1": 5, "r2": 4, "r3": 2}
"""COORD points of each robot's job (the demo hall's first line, 5-7 m apart)."""
START = [121.2, 17.5, 0.0]
"""Where each robot stands (each has its own simulated copy of the hall)."""
CLICK = [121.3, 17.4, 0.02]
"""The operator's first click: about 14 cm and 1 degree off."""
PHONE = "127.0,19.5"
CUT_S = 60.0
LOSSY_S = 40.0
SLOW_S = 30.0
MOTE_RATE_BIT_S = 480
SERVICES = {
    "r1": ["sim", "estimator", "mission", "detector"],
    "r2": ["sim", "estimator", "mission", "detector", "recorder"],
    "r3": ["sim", "estimator", "mission", "detector"],
}


@pytest.fixture
def three_robots(tmp_path: Path) -> Iterator[Fabric]:
    reason = available()
    if reason:
        pytest.skip(reason)
    with Fabric(robots=3, impaired=True, narrow=True, workdir=tmp_path) as fabric:
        yield fabric


@dataclass
class Timeline:
    t0: float = field(default_factory=time.monotonic)
    events: list[tuple[float, str]] = field(default_factory=list)
    recoveries: list[tuple[str, str, float]] = field(default_factory=list)

    def note(self, text: str) -> None:
        self.events.append((time.monotonic() - self.t0, text))
        print(f"[{self.events[-1][0]:6.1f} s] {text}", flush=True)

    def recovered(self, fault: str, what: str, since: float) -> None:
        seconds = time.monotonic() - since
        self.recoveries.append((fault, what, seconds))
        self.note(f"{fault}: {what} after {seconds:.2f} s")


class Later:
    """``action`` on a timer thread ``delay_s`` from now (a fault's end while the test does other things)."""

    def __init__(self, delay_s: float, action: Callable[[], None], what: str, timeline: Timeline) -> None:
        self.at: float | None = None
        self.started = time.monotonic()
        self._what, self._timeline, self._action = what, timeline, action
        self._timer = threading.Timer(delay_s, self._run)
        self._timer.start()

    def _run(self) -> None:
        self._action()
        self.at = time.monotonic()
        self._timeline.note(f"{self._what} after {self.at - self.started:.0f} s")

    def done(self) -> float:
        """Wait for the action; when it ran (monotonic)."""
        self._timer.join()
        assert self.at is not None, f"{self._what}: the action failed"
        return self.at


class Scenario:
    """The fleet, its processes by robot and service, and what the base has of it."""

    def __init__(self, fabric: Fabric, procs: Processes, tmp: Path) -> None:
        self.tmp = tmp
        venue = tmp / "hall"
        write_venue(venue, make_hall(seed=1000))  # the demo's hall: START is where its robot stands
        fair = read_mission(venue / "mission.xml")
        per_robot = {}
        for robot in ROBOTS:
            jobs = tmp / f"jobs-{robot}"
            jobs.mkdir()
            write_mission(jobs / "job.xml", first_coords(fair, POINTS[robot]))
            per_robot[robot] = {"mission": {"jobs_dir": str(jobs)}}
        extra = {
            "sim": {"venue": str(venue), "start": START, "speed": SPEED},
            "estimator": {"map_path": str(venue / "map.dxf")},
            "mission": {"job": "job", "autostart": True},
            "detector": {"emit_period_s": 3.0, "emit_move_m": 0.0},
            "recorder": {"keyexprs": ["sx/r2/pose", "sx/r2/odom", "sx/r2/scan"]},
        }
        self.fleet = Deployed(fabric, procs, tmp, robot_extra=extra, per_robot=per_robot)
        self.fabric = fabric
        self.procs = procs
        self.running: dict[tuple[str, str], Drain] = {}
        self.status_path = tmp / "operator.json"
        self.timeline = Timeline()

    # -- processes ---------------------------------------------------------------------------------

    def _drain(self, proc: subprocess.Popen[str], label: str) -> Drain:
        """Its output kept in ``logs/`` (for a failure's post-mortem) as well as in memory."""
        logs = self.tmp / "logs"
        logs.mkdir(exist_ok=True)
        return Drain(proc, logs / f"{len(list(logs.iterdir())):02d}-{label}.log")

    def start_base(self) -> None:
        self.running["base", "router"] = self._drain(self.fleet.start_base_router(), "base-router")
        fallback = self.fleet.start_base_router("fallback_router")
        self.running["base", "fallback-router"] = self._drain(fallback, "base-fallback-router")
        self.running["base", "basestation"] = self._drain(self.fleet.start_basestation(), "base-basestation")

    def start_router(self, robot: str) -> None:
        self.running[robot, "router"] = self._drain(self.fleet.start_robot_router(robot), f"{robot}-router")

    def start_mote(self, robot: str) -> None:
        config = str(self.fleet.robot_tomls[robot])
        argv = [*SEXTANT, "deploy", "mote", "--config", config, "--robot", robot]
        self.running[robot, "mote"] = self._drain(self.fleet.in_robot(robot, argv), f"{robot}-mote")

    def start_world(self, robot: str) -> None:
        argv = [sys.executable, str(HERE / "worldside.py"), "--robot", robot,
                "--truth-file", str(self.truth_file(robot))]  # fmt: skip
        if "detector" in SERVICES[robot]:
            argv += ["--phone", PHONE, "--seed", str(ROBOTS.index(robot) + 1)]
        drain = self._drain(self.fleet.in_robot(robot, argv), f"{robot}-world")
        drain.wait("world up", 60)
        self.running[robot, "world"] = drain

    def truth_file(self, robot: str) -> Path:
        return self.tmp / f"{robot}-truth.json"

    def start_service(self, robot: str, service: str, resume: bool = False) -> Drain:
        config = self.fleet.robot_tomls[robot]
        if service == "sim" and resume:
            config = self._resumed_sim_config(robot)
        argv = [*SEXTANT, "run", service, "--robot", robot, "--config", str(config)]
        drain = self._drain(self.fleet.in_robot(robot, argv), f"{robot}-{service}")
        drain.wait(f"{service} running", 90)
        self.running[robot, service] = drain
        return drain

    def _resumed_sim_config(self, robot: str) -> Path:
        """The robot's file with the simulator starting where and when the robot was at the kill."""
        note = json.loads(self.truth_file(robot).read_text())
        doc = tomllib.loads(self.fleet.robot_tomls[robot].read_text())
        doc["sim"]["start"] = note["pose"]
        doc["bus"]["clock_offset_ns"] = int(note["stamp_ns"]) - time.time_ns()
        path = self.tmp / f"{robot}-sim-resumed.toml"
        path.write_text(toml.dumps(doc))
        return path

    def kill(self, robot: str, service: str) -> None:
        drain = self.running.pop((robot, service))
        drain.proc.send_signal(signal.SIGKILL)
        drain.proc.wait()

    def start_operator(self) -> None:
        argv = [sys.executable, str(HERE / "operator.py"), str(self.status_path)]
        drain = self._drain(self.procs.start(self.fabric.exec(self.fabric.base_ns, argv),
                                             stdin=subprocess.PIPE), "base-operator")  # fmt: skip
        drain.wait("watching", 60)
        self.running["base", "operator"] = drain

    def click(self, robot: str, pose: list[float]) -> None:
        drain = self.running["base", "operator"]
        assert drain.proc.stdin is not None
        since = len(drain.lines)
        drain.proc.stdin.write(f"pose {robot} {pose[0]} {pose[1]} {pose[2]}\n")
        drain.proc.stdin.flush()
        drain.wait(f"clicked {robot}", 10, since)
        self.timeline.note(f"operator: pose of {robot} set at {pose[0]:.2f}, {pose[1]:.2f}")

    def localise(self, robot: str, pose: list[float] | None = None, tries: int = 3) -> None:
        """Click (at ``pose``, or where the robot stands), and click again, where it stands then, unless
        within 30 s the page shows it localised within 1 m of where it truly is."""

        def shown_right(after: int) -> bool:
            seen = self.poses(robot)
            if seen["n"] < after + 10 or seen.get("status") != 1:  # POSE_STATUS_LOCALISED
                return False
            truth = json.loads(self.truth_file(robot).read_text())["pose"]
            return math.hypot(seen["pose"][0] - truth[0], seen["pose"][1] - truth[1]) < 1.0

        for _ in range(tries):
            after = self.poses(robot)["n"]
            self.click(robot, pose or self.where_it_stands(robot))
            pose = None
            try:
                wait_for(lambda a=after: shown_right(a), 30, f"{robot} localised", 0.2)
                return
            except AssertionError:
                continue
        raise AssertionError(f"{robot} not localised after {tries} clicks: {self.poses(robot)}")

    def where_it_stands(self, robot: str) -> list[float]:
        """Where the operator, who sees the robot, clicks: as at the first click, about 14 cm and
        1 degree off (the simulated truth stands for the operator's eyes)."""
        x_m, y_m, yaw_rad = json.loads(self.truth_file(robot).read_text())["pose"]
        return [x_m + 0.1, y_m - 0.1, yaw_rad + 0.02]

    def relocalise(self, robot: str) -> None:
        """The operator, alerted, sets the robot's pose where it stands.

        Not at once: the estimator takes a restarted simulator's odometry, which starts again from
        zero (as a real base's does), for motion, and a click while scans from before the restart are
        still pending is spoilt the same way; one once the new odometry flows starts it afresh."""
        time.sleep(3.0)
        self.localise(robot)

    # -- what the base has -------------------------------------------------------------------------

    def poses(self, robot: str) -> dict:
        try:
            return json.loads(self.status_path.read_text()).get(robot, {"n": 0})
        except (OSError, ValueError):
            return {"n": 0}

    def wait_poses(self, robot: str, fault: str, since: float, count: int = 20, timeout_s: float = 90):
        start = self.poses(robot)["n"]
        wait_for(lambda: self.poses(robot)["n"] >= start + count, timeout_s,
                 f"{robot}'s poses at the base after {fault}", 0.2)  # fmt: skip
        self.timeline.recovered(fault, f"{robot}'s poses at the base again", since)

    def localised(self, robot: str) -> bool:
        return self.poses(robot).get("status") == 1  # POSE_STATUS_LOCALISED

    def numbered(self, robot: str) -> dict[str, tuple[str, int, int]]:
        """Per service of ``robot``: its outbox's epoch, the last sequence number it ever gave, and the
        oldest it still holds unacknowledged (``last + 1`` when it holds none)."""
        out = {}
        for path in sorted(self.tmp.glob(f"{robot}/{robot}-*.outbox.db")):
            with sqlite3.connect(f"file:{path}?mode=ro", uri=True, timeout=10) as db:
                epoch = db.execute("SELECT value FROM meta WHERE key = 'epoch'").fetchone()
                last = db.execute("SELECT seq FROM sqlite_sequence WHERE name = 'outbox'").fetchone()
                oldest = db.execute("SELECT MIN(seq) FROM outbox").fetchone()[0]
            if epoch and last:
                name = path.name.removeprefix(f"{robot}-").removesuffix(".outbox.db")
                out[name] = (epoch[0], last[0], oldest or last[0] + 1)
        return out

    def stored_upto(self, robot: str) -> dict[str, int]:
        """Per service of ``robot``: the highest sequence number the base stored."""
        path = self.fleet.inbox_path
        if not path.exists():
            return {}
        with sqlite3.connect(f"file:{path}?mode=ro", uri=True, timeout=10) as db:
            query = "SELECT source, MAX(seq) FROM records WHERE robot = ? GROUP BY source"
            rows = db.execute(query, (robot,))
            return dict(rows.fetchall())

    def wait_delivered(self, robot: str, fault: str, since: float, timeout_s: float = 120) -> None:
        """Until the base holds every record ``robot`` had numbered by now."""
        target = {source: last for source, (_epoch, last, _oldest) in self.numbered(robot).items()}

        def done() -> bool:
            have = self.stored_upto(robot)
            return all(have.get(source, 0) >= last for source, last in target.items())

        wait_for(done, timeout_s, f"{robot}'s records at the base after {fault} (had {target})", 0.2)
        self.timeline.recovered(fault, f"{robot}'s {sum(target.values())} records all stored", since)

    def faults(self) -> list[tuple[str, str, str, float]]:
        """``(robot, code, text, wall time stored)`` of the alerts for the operator."""
        path = self.fleet.inbox_path
        with sqlite3.connect(f"file:{path}?mode=ro", uri=True, timeout=10) as db:
            rows = db.execute("SELECT robot, code, text, received_ns FROM faults ORDER BY rowid").fetchall()
        return [(robot, code, text, received_ns / 1e9) for robot, code, text, received_ns in rows]

    def wait_alert(self, robot: str, codes: tuple[str, ...], text: str = "", since_s: float = 0.0) -> None:
        """Until the base holds an alert for the operator, stored after wall time ``since_s``."""
        found = wait_for(
            lambda: [f for f in self.faults() if f[0] == robot and f[1] in codes and text in f[2]
                     and f[3] > since_s],
            90, f"alert {codes} {text!r} of {robot} at the base", 0.3,
        )  # fmt: skip
        late = f" {found[0][3] - since_s:.2f} s after the fault" if since_s else ""
        self.timeline.note(f"operator alerted{late}: {found[0][1]}: {found[0][2]}")

    def previews(self, robot: str) -> int:
        """How many compact summaries of ``robot`` the base holds (they came over the fallback radio)."""
        with sqlite3.connect(f"file:{self.fleet.inbox_path}?mode=ro", uri=True, timeout=10) as db:
            return int(db.execute("SELECT COUNT(*) FROM summaries WHERE robot = ?", (robot,)).fetchone()[0])

    def marks(self, robot: str) -> list[MarkResult]:
        db = Inbox(self.fleet.inbox_path)
        try:
            out = []
            for rec in db.records(robot=robot, source="mission"):
                if rec.stream == "mark":
                    out.append(MarkResult())
                    out[-1].ParseFromString(rec.payload)
            return out
        finally:
            db.close()

    def marked(self, robot: str) -> list[str]:
        return [m.point_id for m in self.marks(robot) if m.marked]

    def report(self, robot: str) -> list[str]:
        path = self.tmp / f"jobs-{robot}" / "job.report.xml"
        return [str(p.id) for p in read_mission(path) if p.marked] if path.exists() else []


def _kill_and_restart(scenario: Scenario, robot: str, service: str) -> float:
    """SIGKILL one service, wait for the operator's alert, restart it; the restart's time."""
    killed = time.time()
    scenario.kill(robot, service)
    scenario.timeline.note(f"SIGKILL {robot}/{service}")
    scenario.wait_alert(robot, ("presence.lost",), f"{robot}/{service} left", killed)
    restarted = time.monotonic()
    scenario.start_service(robot, service, resume=True)
    scenario.timeline.note(f"{robot}/{service} restarted")
    return restarted


@pytest.mark.fleet
@pytest.mark.slow
@pytest.mark.timeout(900)
def test_a_base_and_three_robots_survive_cuts_kills_and_slow_links(
    three_robots: Fabric, procs: Processes, tmp_path: Path
) -> None:
    sc = Scenario(three_robots, procs, tmp_path)
    tl = sc.timeline
    three_robots.narrow_links[0].shape(MOTE_RATE_BIT_S)  # r1's fallback radio
    sc.start_base()
    sc.start_operator()
    for robot in ROBOTS:
        sc.start_router(robot)
    sc.start_mote("r1")
    for robot in ROBOTS:
        sc.start_world(robot)
        for service in SERVICES[robot]:
            sc.start_service(robot, service)
    tl.note("fleet up")
    for robot in ROBOTS:
        sc.localise(robot, CLICK)
    tl.note("all three localised")
    sc.running["r1", "mote"].wait("up: to", 150)  # its TLS handshake at 480 bit/s takes a while
    tl.note("r1's fallback-radio bridge up")

    # 1. r1 cut for 60 s; r2's services killed in turn; r3 at 30 % loss + 300 ms.
    r1_link, r3_link = three_robots.links[0], three_robots.links[2]
    r1_link.cut()
    cut_wall, cut_previews = time.time(), sc.previews("r1")
    tl.note(f"r1: broad link cut for {CUT_S:.0f} s")
    r1_back = Later(CUT_S, r1_link.restore, "r1: broad link back", tl)
    r3_link.degrade(30, 300)
    lossy_wall = time.time()
    tl.note(f"r3: 30 % loss, 300 ms delay each way for {LOSSY_S:.0f} s")
    r3_back = Later(LOSSY_S, r3_link.clear, "r3: loss and delay cleared", tl)
    sc.wait_alert("r1", ("presence.lost",), "r1/mission left", cut_wall)
    sc.wait_alert("r3", ("presence.lost", "link.degraded"), "", lossy_wall)
    for service in ("sim", "estimator"):
        since = _kill_and_restart(sc, "r2", service)
        sc.relocalise("r2")
        sc.wait_poses("r2", f"r2/{service} SIGKILL", since)
    for service in ("detector", "recorder"):
        since = _kill_and_restart(sc, "r2", service)
        sc.wait_delivered("r2", f"r2/{service} SIGKILL", since)
    sc.wait_delivered("r3", "r3's loss + delay", r3_back.done())
    since = r1_back.done()
    cut_previews = sc.previews("r1") - cut_previews
    tl.note(f"r1's cut: {cut_previews} summaries over its fallback radio")
    sc.wait_poses("r1", "r1's 60 s cut", since)
    sc.wait_delivered("r1", "r1's 60 s cut", since)
    first = wait_for(lambda: sc.marked("r2"), 300, "r2's first point marked, at the base", 0.5)
    tl.note(f"r2 marked point {', '.join(first)}")
    since = _kill_and_restart(sc, "r2", "mission")
    sc.running["r2", "mission"].wait("job.report.xml", 30)  # it loaded its report, not the job
    sc.wait_delivered("r2", "r2/mission SIGKILL", since)

    # 2. r1's broad link at 480 bit/s; the whole of r3 killed and restarted.
    r1_link.shape(MOTE_RATE_BIT_S)
    slow_at, slow_wall, previews = time.monotonic(), time.time(), sc.previews("r1")
    tl.note("r1: broad link at 480 bit/s")
    killed_wall = time.time()
    for service in [*SERVICES["r3"], "world", "router"]:
        sc.kill("r3", service)
    tl.note("SIGKILL all of r3's processes")
    sc.wait_alert("r3", ("presence.lost",), "r3/estimator left", killed_wall)
    restarted = time.monotonic()
    sc.start_router("r3")
    sc.start_world("r3")
    for service in SERVICES["r3"]:
        sc.start_service("r3", service, resume=True)
    tl.note("r3 restarted")
    sc.relocalise("r3")
    sc.wait_poses("r3", "r3 killed whole", restarted)
    sc.wait_delivered("r3", "r3 killed whole", restarted)
    wait_for(lambda: time.monotonic() - slow_at >= SLOW_S, SLOW_S + 5, "r1's time at 480 bit/s", 0.2)
    r1_faults = [f for f in sc.faults() if f[0] == "r1" and f[1] in ("link.degraded", "presence.lost")
                 and f[3] > slow_wall]  # fmt: skip
    tl.note(
        f"r1 at 480 bit/s: alerts {sorted({f[1] for f in r1_faults})}; "
        f"{sc.previews('r1') - previews} summaries over its fallback radio"
    )
    r1_link.clear()
    restored = time.monotonic()
    tl.note("r1: broad link at full rate again")
    sc.wait_delivered("r1", "r1 at 480 bit/s", restored)

    # 3. The base killed and restarted: its router, base station and the operator's page.
    base_wall = time.time()
    for service in ("basestation", "router", "fallback-router", "operator"):
        sc.kill("base", service)
    sc.status_path.unlink()
    tl.note("SIGKILL all of the base's processes")
    time.sleep(4.0)  # past the robots' lease
    restarted = time.monotonic()
    sc.start_base()
    sc.start_operator()
    tl.note("base restarted")
    sc.wait_alert("base", ("base.restarted",), "", base_wall)
    for robot in ROBOTS:
        sc.wait_poses(robot, "base killed", restarted, count=10)
    for robot in ROBOTS:
        sc.wait_delivered(robot, "base killed", restarted)

    # What the base holds: every record once, in order; no point marked twice; each fault reported.
    time.sleep(3.0)  # a late duplicate would show now
    figures = {}
    db = Inbox(sc.fleet.inbox_path)
    try:
        for robot in ROBOTS:
            # The robot's outboxes first: a record acknowledged after this look is stored already.
            numbered = sc.numbered(robot)
            stored = db.records(robot=robot)
            pending = 0
            for source, (epoch, last, oldest) in numbered.items():
                seqs = [r.seq for r in stored if r.source == source]
                assert {r.epoch for r in stored if r.source == source} == {epoch}, f"{robot}/{source}"
                assert seqs == list(range(1, len(seqs) + 1)), f"{robot}/{source}: duplicated or reordered"
                assert len(seqs) >= oldest - 1, f"{robot}/{source}: lost ({len(seqs)} stored, {oldest}- held)"
                pending += last - len(seqs)
            figures[robot] = {
                "numbered": sum(last for _epoch, last, _oldest in numbered.values()), "stored": len(stored),
                "pending": pending, "summaries": len(db.summaries(robot)),
                "streams": sorted({r.stream for r in stored}),
            }  # fmt: skip
    finally:
        db.close()
    for robot in ("r1", "r2", "r3"):
        marked = sc.marked(robot)
        assert len(marked) == len(set(marked)), f"{robot} marked a point twice: {marked}"
        assert set(sc.report(robot)) >= set(marked), f"{robot}'s report lacks a stored mark"
    assert set(first) <= set(sc.marked("r2"))
    assert all("detection" in figures[robot]["streams"] for robot in ROBOTS), "a detector found nothing"
    assert cut_previews > 0, "nothing came over r1's fallback radio while its broad link was cut"
    assert r1_faults, "r1's slow link was not reported"
    assert not [f for f in sc.faults() if f[0] not in (*ROBOTS, "base")], "a fault of a stranger"

    print("\nrecords per robot: numbered by its outboxes / stored once, in order, by the base / still in")
    print("its outbox, in flight (none lost: each is stored or still held; none duplicated):")
    for robot, fig in figures.items():
        print(f"  {robot}: {fig['numbered']} / {fig['stored']} / {fig['pending']}  "
              f"({', '.join(fig['streams'])}); {fig['summaries']} compact summaries")  # fmt: skip
    print("recovery after each fault:")
    for fault, what, seconds in tl.recoveries:
        print(f"  {fault:24s} {what:40s} {seconds:6.2f} s")
    print(f"alerts at the base: {len(sc.faults())}; timeline {tl.events[-1][0]:.0f} s")
