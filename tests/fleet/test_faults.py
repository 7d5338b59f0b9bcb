"""Fault injection on the fleet as deployed (``002_…`` §3.4, §5.3): two robots and the base in network
namespaces, records flowing, while faults are injected one after another. After each: no record lost
or duplicated, delivery resumes, the operator is told (alerts in the base's inbox, health counters), and
nothing that does not belong got in.

The kernel here has no sch_netem, so 30 % loss and 300 ms delay come from a user-space bridge on the
robot's link (``impair.py``).
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from sextant.services.basestation.inbox import Inbox
from sextant.services.bus.clock import YEAR_NS
from tests.conftest import Processes, read_line_with, wait_for
from tests.fleet.deployed import INJECTOR, Deployed, alert_codes, faults, stored
from tests.fleet.netns import Fabric, available

ZPEER = Path(__file__).parent.parent / "deploy" / "zpeer.py"
RATE_HZ = 10.0


def _fabric(**kwargs: object) -> Iterator[Fabric]:
    reason = available()
    if reason:
        pytest.skip(reason)
    with Fabric(**kwargs) as f:  # type: ignore[arg-type]
        yield f


@pytest.fixture
def two_robots(tmp_path: Path) -> Iterator[Fabric]:
    yield from _fabric(robots=2, impaired=True, workdir=tmp_path)


@pytest.fixture
def one_robot() -> Iterator[Fabric]:
    yield from _fabric(robots=1)


def _kill(proc: subprocess.Popen[str]) -> None:
    proc.send_signal(signal.SIGKILL)
    proc.wait()


def _grows(inbox: Path, robot: str, by: int, timeout_s: float, what: str) -> None:
    start = len(stored(inbox, robot))
    wait_for(lambda: len(stored(inbox, robot)) >= start + by, timeout_s, what, period_s=0.2)


@pytest.mark.fleet
@pytest.mark.timeout(300)
def test_loss_delay_kills_restarts_and_a_clock_two_years_off(
    two_robots: Fabric, procs: Processes, tmp_path: Path
) -> None:
    count = 600
    fleet = Deployed(two_robots, procs, tmp_path)
    base_router, basestation = fleet.start_base_router(), fleet.start_basestation()
    r1_router, r2_router = fleet.start_robot_router("r1"), fleet.start_robot_router("r2")
    r1 = fleet.sender("r1", count, RATE_HZ)
    fleet.sender("r2", count, RATE_HZ, clock_offset_ns=2 * YEAR_NS)  # its own clock source, not the host's
    inbox = fleet.inbox_path
    for robot in ("r1", "r2"):
        _grows(inbox, robot, 10, 60, f"the first records of {robot}")

    link = two_robots.links[0]
    link.degrade(30, 300)
    _grows(inbox, "r1", 20, 40, "records over a link with 30 % loss and 300 ms delay")
    link.clear()

    _kill(r1)  # each service in turn, then restarted
    _grows(inbox, "r2", 5, 20, "r2's records while r1's producer is dead")
    r1 = fleet.sender("r1", count, RATE_HZ)
    _grows(inbox, "r1", 5, 30, "r1's records after its producer restarted")
    _kill(r2_router)
    time.sleep(4.0)  # beyond the 3 s lease
    r2_router = fleet.start_robot_router("r2")
    _grows(inbox, "r2", 5, 30, "r2's records after its router restarted")
    _kill(basestation)
    time.sleep(2.0)
    basestation = fleet.start_basestation()
    _grows(inbox, "r1", 5, 30, "records after the base station restarted")
    _kill(base_router)
    time.sleep(4.0)
    base_router = fleet.start_base_router()
    _grows(inbox, "r1", 5, 60, "records after the base's router restarted")
    _grows(inbox, "r2", 5, 60, "r2's records after the base's router restarted")

    _kill(r1)  # the whole robot: all its processes at once
    _kill(r1_router)
    time.sleep(4.0)
    r1_router = fleet.start_robot_router("r1")
    r1 = fleet.sender("r1", count, RATE_HZ)

    for robot in ("r1", "r2"):
        wait_for(lambda r=robot: len(stored(inbox, r)) >= count, 120, f"all of {robot}'s records", 0.5)
    time.sleep(2.0)  # a late duplicate would show now
    for robot in ("r1", "r2"):
        assert stored(inbox, robot) == list(range(1, count + 1)), f"{robot}: lost, duplicated or reordered"
    reported = faults(inbox)
    for who in ("r1", "r2"):
        assert (who, "basestation", "presence.lost") in reported, f"no alert when {who} left the bus"
    assert ("r2", "basestation", "clock.offset") in reported
    assert ("base", "basestation", "base.restarted") in reported, "the base's restart was not reported"
    db = Inbox(inbox)
    try:
        r2_records = db.records(robot="r2")
    finally:
        db.close()
    now_ns = time.time_ns()
    for rec in r2_records:
        assert rec.stamp_ns - now_ns > YEAR_NS, "r2's own stamps should be two years ahead"
        assert abs(rec.corrected_stamp_ns - now_ns) < 600 * 10**9, "r2's stamps were not corrected"


@pytest.mark.fleet
@pytest.mark.timeout(240)
def test_strangers_bad_messages_and_a_full_outbox(
    one_robot: Fabric, procs: Processes, tmp_path: Path
) -> None:
    count = 600
    fleet = Deployed(one_robot, procs, tmp_path)
    fleet.start_base_router()
    basestation = fleet.start_basestation()
    fleet.start_robot_router("r1")
    link = one_robot.links[0]
    python = sys.executable

    # An unauthenticated peer on the robot's network: no certificate, or no TLS at all.
    ca = str(fleet.pki / "ca.pem")
    for settings in (
        {"mode": "client", "connect/endpoints": [f"tls/{link.base_ip}:7447"],
         "transport/link/tls/root_ca_certificate": ca},
        {"mode": "client", "connect/endpoints": [f"tcp/{link.base_ip}:7447"]},
    ):  # fmt: skip
        argv = [python, str(ZPEER), json.dumps(settings), "pub", "sx/r1/mission_cmd"]
        stranger = fleet.in_robot("r1", argv)
        assert stranger.wait(timeout=60) == 3, "a peer without a fleet certificate got a session"

    # Commands only the base may give: the base must never see r1 publishing them.
    spy_settings = json.dumps({"mode": "client", "connect/endpoints": ["tcp/127.0.0.1:7448"]})
    spy = fleet.in_base([python, str(ZPEER), spy_settings, "sub", "sx/r1/mission_cmd", "sx/r1/initial_pose"])
    read_line_with(spy, "subscribed", 30)
    injector = fleet.in_robot("r1", [python, str(INJECTOR), "inject", "tcp/127.0.0.1:7447", "r1"])
    read_line_with(injector, "injected", 60)
    time.sleep(1.5)  # a health period
    health = fleet.in_base([python, str(INJECTOR), "health", "tcp/127.0.0.1:7448"])
    counters = json.loads(health.communicate(timeout=30)[0].strip().splitlines()[-1])
    assert counters.get("records_refused", 0) >= 5, f"the base did not refuse the forged records: {counters}"
    assert counters.get("summaries_refused", 0) >= 2, counters
    assert counters.get("faults_refused", 0) >= 1, counters

    # The outbox's disk fills while the base station is down; it reports, and loses nothing stored.
    _kill(basestation)
    producer = fleet.sender("r1", count, 200.0, max_pages=12)
    read_line_with(producer, "full", 60)
    basestation = fleet.start_basestation()
    read_line_with(producer, "all acknowledged", 120)
    time.sleep(2.0)

    db = Inbox(fleet.inbox_path)
    try:
        records = db.records()
    finally:
        db.close()
    assert {rec.robot for rec in records} == {"r1"}, "a forged record was stored"
    assert len({rec.epoch for rec in records}) == 1, records[0]
    seqs = [rec.seq for rec in records]
    assert seqs == list(range(1, len(seqs) + 1)) and len(seqs) >= count, "a record was lost or duplicated"
    assert "outbox.full" in alert_codes(fleet.inbox_path, "r1"), "the full outbox was not recorded"
    reported = faults(fleet.inbox_path)
    own = {"r1", "base"}  # (the base's own: base.restarted, if it had stored anything before)
    assert all(robot in own for robot, _source, _code in reported), f"a forged fault got in: {reported}"
    spy.send_signal(signal.SIGKILL)
    assert "got " not in (spy.communicate()[0] or ""), "r1 published a command the base alone may give"
