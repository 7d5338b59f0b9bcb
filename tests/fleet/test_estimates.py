"""Estimates continue through a link cut: a simulated robot and its estimator in the robot's namespace
(the robot's router carries odometry, scans and poses locally), the base in its own; the operator's
initial pose comes from the base through its access control. While the link is cut the robot goes on
estimating; when it returns the base sees the poses again."""

from __future__ import annotations

import json
import sys
import threading
import time
from pathlib import Path

import pytest

from sextant.drivers.sim.venues.common import write_venue
from sextant.drivers.sim.venues.hall import make_hall
from sextant.schemas import InitialPose
from tests.conftest import ROOT, Processes, read_line_with, wait_for
from tests.fleet.deployed import SEXTANT, Deployed
from tests.fleet.netns import Fabric

ZPEER = ROOT / "tests" / "deploy" / "zpeer.py"
START = [121.2, 17.5, 0.0]


class Counter:
    def __init__(self, proc) -> None:
        self.n = 0
        threading.Thread(target=self._read, args=(proc,), daemon=True).start()

    def _read(self, proc) -> None:
        for line in proc.stdout:
            if line.startswith("got "):
                self.n += 1


@pytest.mark.fleet
@pytest.mark.timeout(240)
def test_the_robot_keeps_estimating_through_a_link_cut(
    fabric: Fabric, procs: Processes, tmp_path: Path
) -> None:
    venue = tmp_path / "hall"
    write_venue(venue, make_hall(seed=1000))  # the demo's hall: START is where the demo's robot stands
    extra = {"sim": {"venue": str(venue), "start": START}, "estimator": {"map_path": str(venue / "map.dxf")}}
    fleet = Deployed(fabric, procs, tmp_path, robot_extra=extra)
    fleet.start_base()
    fleet.start_robot("r1")
    config = str(fleet.robot_tomls["r1"])
    for service in ("sim", "estimator"):
        proc = fleet.in_robot("r1", [*SEXTANT, "run", service, "--robot", "r1", "--config", config])
        read_line_with(proc, f"{service} running", 60)
    local = json.dumps({"mode": "client", "connect/endpoints": ["tcp/127.0.0.1:7447"]})
    base = json.dumps({"mode": "client", "connect/endpoints": ["tcp/127.0.0.1:7448"]})
    on_robot = Counter(fleet.in_robot("r1", [sys.executable, str(ZPEER), local, "sub", "sx/r1/pose"]))
    at_base = Counter(fleet.in_base([sys.executable, str(ZPEER), base, "sub", "sx/r1/pose"]))

    # The operator's click, from the base (only the base may give it).
    init = InitialPose(x_m=START[0] + 0.1, y_m=START[1] - 0.1, yaw_rad=0.01)
    code = (
        "import sys,time\nfrom sextant.schemas import InitialPose\n"
        "from sextant.services.bus.session import Bus, BusConfig\n"
        "msg = InitialPose(); msg.ParseFromString(bytes.fromhex(sys.argv[1]))\n"
        "config = BusConfig(mode='client', connect=['tcp/127.0.0.1:7448'])\n"
        "with Bus.open(config, 'base', 'operator') as bus:\n"
        "    time.sleep(2)\n"
        "    for _ in range(5):\n"
        "        msg.header.stamp_ns = 0; bus.publish('initial_pose', msg, robot='r1'); time.sleep(1)\n"
    )
    fleet.in_base([sys.executable, "-c", code, init.SerializeToString().hex()])
    wait_for(lambda: at_base.n >= 20, 90, "poses of r1 at the base", 0.2)

    link = fabric.links[0]
    link.cut()
    time.sleep(4.0)  # past the lease: nothing in flight
    robot_before, base_before = on_robot.n, at_base.n
    time.sleep(15.0)
    robot_during, base_during = on_robot.n - robot_before, at_base.n - base_before
    link.restore()
    assert robot_during >= 20, f"the estimator stopped with the link: {robot_during} poses in 15 s"
    assert base_during == 0, "poses crossed a cut link"
    restored = at_base.n
    wait_for(lambda: at_base.n >= restored + 10, 30, "poses at the base after the link returned", 0.2)
    print(f"{robot_during} poses on the robot during a 15 s cut; the base saw them again after it")
