"""The door-to-door mission end to end: simulated Ackermann robot, outdoor estimator, transport mission
and base station, each its own ``sextant run`` process, over Zenoh on loopback.

The test plays the operator (the initial pose at the start door) and the evaluator (it reads the
simulator's truth, which none of the services does).
"""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path

import numpy as np

from sextant.schemas import (
    Alert,
    GroundTruthPose,
    Header,
    InitialPose,
    MissionCommand,
    MissionState,
    MissionStatus,
)
from sextant.services.bus import streams as st
from sextant.services.bus.session import Bus, BusConfig
from sextant.world.map import read_dxf
from tests.conftest import read_line_with, wait_for
from tests.outdoor.campus_scenes import start_pose, write_short_track_campus

SEED = 11
ROBOT_WIDTH_M = 0.8


class Watch:
    """What the test sees on the bus: the records the base republishes, and the simulator's truth."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.status: list[MissionStatus] = []
        self.alerts: list[Alert] = []
        self.truth: list[GroundTruthPose] = []
        self.poses = 0

    def on_status(self, _key: str, msg: MissionStatus) -> None:
        with self.lock:
            self.status.append(msg)

    def on_alert(self, _key: str, msg: Alert) -> None:
        with self.lock:
            self.alerts.append(msg)

    def on_truth(self, _key: str, msg: GroundTruthPose) -> None:
        with self.lock:
            self.truth.append(msg)

    def on_pose(self, _key: str, _msg: object) -> None:
        with self.lock:
            self.poses += 1

    def state(self, wanted: int) -> MissionStatus | None:
        with self.lock:
            return next((s for s in self.status if s.state == wanted), None)

    def alert(self, code: str) -> Alert | None:
        with self.lock:
            return next((a for a in self.alerts if a.code == code), None)


def _start(procs, write_config, tmp_path: Path, outdoor: str, transport: str):
    track = write_short_track_campus(tmp_path / "campus", SEED)
    map_dxf = tmp_path / "campus" / "map.dxf"
    start = start_pose(track)
    config = write_config(
        f'[sim]\nvenue = "{tmp_path / "campus"}"\ndrive = "ackermann"\nseed = {SEED}\nstart = {start}\n'
        "speed = 1.5\ngyro_rate_hz = 100.0\nscan_rate_hz = 5.0\n\n"
        f'[outdoor]\nmap_path = "{map_dxf}"\nmount_x_m = 0.15\nalert_sigma_m = 5.0\n{outdoor}\n\n'
        f'[transport]\nmap_path = "{map_dxf}"\ntrack = "short"\nautostart = false\n{transport}\n'
    )
    for service in ("basestation", "outdoor", "transport", "sim"):
        proc = procs.sextant(
            "run", service, "--robot", "base" if service == "basestation" else "r1", "--config", str(config)
        )
        read_line_with(proc, f"{service} running", 90)
    return track, start


def _operator_sets_initial_pose(bus: Bus, watch: Watch, start: list[float]) -> None:
    """The start door's pose with a few centimetres of error, repeated until the estimator answers."""
    init = InitialPose(
        header=Header(stamp_ns=0, robot="r1"),
        x_m=start[0] + 0.03,
        y_m=start[1] - 0.02,
        yaw_rad=start[2] + 0.005,
    )
    for _ in range(10):
        bus.publish("initial_pose", init)
        try:
            wait_for(lambda: watch.poses > 0, 3.0, "a pose from the outdoor estimator")
            return
        except AssertionError:
            continue
    raise AssertionError("the outdoor estimator never published a pose")


def _operator_starts(bus: Bus, watch: Watch) -> None:
    go = MissionCommand(header=Header(robot="r1"), state=MissionState.MISSION_STATE_RUNNING)
    for _ in range(10):
        bus.publish("mission_cmd", go)
        try:
            wait_for(lambda: watch.status, 3.0, "the mission's first status record")
            return
        except AssertionError:
            continue
    raise AssertionError("the transport mission never reported a state")


def _subscribe(bus: Bus, watch: Watch) -> None:
    bus.subscribe(st.base_record_key("r1", "mission"), watch.on_status, MissionStatus, st.RECORD)
    bus.subscribe(st.base_record_key("r1", "alert"), watch.on_alert, Alert, st.RECORD)
    bus.subscribe("sx/r1/truth", watch.on_truth, GroundTruthPose, st.Qos(queue=4096, drop=False))
    bus.subscribe("sx/r1/pose", watch.on_pose, None, st.Qos(queue=4096, drop=False))


def test_robot_leaves_follows_the_track_and_enters_the_target_door(procs, write_config, bus_port, tmp_path):
    track, start = _start(procs, write_config, tmp_path, "", "max_sigma_m = 0.3")
    watch = Watch()
    with Bus.open(BusConfig(port=bus_port), "r1", "test-operator") as bus:
        _subscribe(bus, watch)
        wait_for(lambda: watch.truth, 30, "the simulator's truth")
        _operator_sets_initial_pose(bus, watch, start)
        _operator_starts(bus, watch)
        done = wait_for(
            lambda: watch.state(MissionState.MISSION_STATE_DONE), 150, "the mission's DONE record"
        )
        time.sleep(1.0)  # the robot has stopped: the last truth is where it came to rest
        assert watch.state(MissionState.MISSION_STATE_FAILED) is None
        phases = [s.message for s in watch.status]
    assert done.mission_id == "short"
    assert phases[:3] == ["leaving the start door", "following the track", "entering the target door"]
    door = min(
        read_dxf(tmp_path / "campus" / "world.dxf").doors(),
        key=lambda d: math.dist(d.centre_m, track.points_m[-1]),
    )
    with watch.lock:
        truth = watch.truth[-1]
    u = np.subtract(door.p2_m, door.p1_m) / door.width_m
    rel = np.array([truth.x_m, truth.y_m]) - np.asarray(door.centre_m)
    assert abs(float(rel @ u)) < 0.5 * (door.width_m - ROBOT_WIDTH_M), (
        "the robot is not inside the door opening"
    )
    assert abs(float(u[0] * rel[1] - u[1] * rel[0])) < 0.5, (
        "the robot stopped short of (or past) the door line"
    )
    assert abs(truth.linear_mps) < 0.05


def test_robot_stops_and_alerts_when_the_uncertainty_exceeds_the_bound(
    procs, write_config, bus_port, tmp_path
):
    # No doors and no walls (a laser that sees nothing useful): dead reckoning's uncertainty grows.
    track, start = _start(
        procs, write_config, tmp_path, "use_doors = false\nuse_walls = false", "max_sigma_m = 0.1"
    )
    watch = Watch()
    with Bus.open(BusConfig(port=bus_port), "r1", "test-operator") as bus:
        _subscribe(bus, watch)
        wait_for(lambda: watch.truth, 30, "the simulator's truth")
        _operator_sets_initial_pose(bus, watch, start)
        _operator_starts(bus, watch)
        alert = wait_for(lambda: watch.alert("pose.uncertain"), 120, "the pose.uncertain alert record")
        failed = wait_for(lambda: watch.state(MissionState.MISSION_STATE_FAILED), 20, "the FAILED record")
        time.sleep(2.0)  # stopping takes a moment for 200 kg
        with watch.lock:
            truth = watch.truth[-1]
            moved = math.dist(start[:2], (truth.x_m, truth.y_m))
    assert alert.source == "transport" and "over the bound 0.10 m" in alert.text
    assert failed.mission_id == "short"
    assert abs(truth.linear_mps) < 0.02, "the robot did not stop"
    assert moved > 1.0, "the robot never set off"
    assert math.dist(track.points_m[-1], (truth.x_m, truth.y_m)) > 3.0, (
        "it should have stopped well before the door"
    )


def test_a_track_missing_from_the_map_stops_the_service_naming_it(procs, write_config, tmp_path):
    write_short_track_campus(tmp_path / "campus", SEED)
    config = write_config(
        f'[transport]\nmap_path = "{tmp_path / "campus" / "map.dxf"}"\ntrack = "to-the-moon"\n'
    )
    proc = procs.sextant("run", "transport", "--robot", "r1", "--config", str(config))
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 2
    assert f"{config} [transport]: track: no track 'to-the-moon' in the map (it has short)" in out
