"""The estimator in lock-step with the simulated robot in a generated hall, from a wrong initial pose."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sextant.drivers.sim.robot import SimConfig, SimRobot
from sextant.drivers.sim.venues.common import write_venue
from sextant.drivers.sim.venues.hall import make_hall
from sextant.schemas import Header, InitialPose, PoseStatus, VelocityCommand
from sextant.services.bus.lockstep import LockstepRunner
from sextant.services.estimator.core import EstimatorConfig, EstimatorCore
from sextant.services.estimator.mapmodel import MapModel
from sextant.world.map import read_dxf

NS = 1_000_000_000
START = (200.0, 50.0, 0.3)


@pytest.fixture(scope="module")
def hall(tmp_path_factory):
    venue = tmp_path_factory.mktemp("hall")
    write_venue(venue, make_hall(seed=11))
    return venue


def run(
    hall, core: EstimatorCore, seconds: float, scans_until_s: float = math.inf
) -> tuple[np.ndarray, list[int]]:
    """Drive a gentle S-curve; return (time_s, position error m, heading error rad) rows and statuses.
    After ``scans_until_s`` the laser is silent."""
    robot = SimRobot(SimConfig(venue=hall, seed=5, start=list(START)), "r1", 0)
    x, y, yaw = START
    init = InitialPose(header=Header(stamp_ns=0), x_m=x + 0.3, y_m=y - 0.05, yaw_rad=yaw + math.radians(5.0))
    init.covariance.extend(np.diag([0.3**2, 0.3**2, math.radians(6.0) ** 2]).ravel().tolist())
    runner = LockstepRunner([core])

    def messages():
        yield "sx/r1/initial_pose", init
        for i in range(int(seconds * 10)):
            robot.command(VelocityCommand(linear_mps=0.4, angular_radps=0.12 * math.sin(i / 50)))
            for stream, msg in robot.advance(robot.stamp_ns + NS // 10):
                if stream in ("odom", "truth") or (stream == "scan" and i < scans_until_s * 10):
                    yield f"sx/r1/{stream}", msg

    truth, poses = {}, {}
    for key, msg in runner.run(_tap(messages(), truth)):
        if key.endswith("/pose"):
            poses[msg.header.stamp_ns] = msg
    rows, status = [], []
    for stamp, p in sorted(poses.items()):
        if stamp in truth:
            t = truth[stamp]
            err_yaw = (p.yaw_rad - t.yaw_rad + math.pi) % (2 * math.pi) - math.pi
            rows.append((stamp / NS, math.hypot(p.x_m - t.x_m, p.y_m - t.y_m), err_yaw))
            status.append(p.status)
    return np.array(rows), status


def _tap(messages, truth):
    """Only the test reads the truth: it is kept aside, never passed to the core."""
    for key, msg in messages:
        if key.endswith("/truth"):
            truth[msg.header.stamp_ns] = msg
            continue
        yield key, msg


def test_converges_from_a_wrong_initial_pose_and_stays_within_tolerance(hall):
    core = EstimatorCore("r1", MapModel.from_world(read_dxf(hall / "map.dxf")), EstimatorConfig())
    rows, status = run(hall, core, 25.0)
    assert rows[0, 1] > 0.1  # it started wrong (0.3 m, 5 deg off)
    settled = rows[rows[:, 0] > 5.0]
    # Measured 8.4 mm mean, 16.5 mm max, 0.38 deg (honest odometry noise, far-pillar ranges).
    assert np.mean(settled[:, 1]) < 0.015, np.mean(settled[:, 1])
    assert np.max(settled[:, 1]) < 0.035
    assert np.degrees(np.abs(settled[:, 2])).max() < 0.75
    assert status[-1] == PoseStatus.POSE_STATUS_LOCALISED


def test_a_core_without_laser_features_does_not_converge(hall):
    """The same run with pillars and walls out of range: dead reckoning keeps the initial error."""
    core = EstimatorCore(
        "r1",
        MapModel.from_world(read_dxf(hall / "map.dxf")),
        EstimatorConfig(max_wall_range_m=0.5, max_pillar_range_m=0.5),
    )
    rows, _ = run(hall, core, 8.0)
    assert np.mean(rows[rows[:, 0] > 5.0][:, 1]) > 0.2


def test_scans_with_nothing_usable_leave_the_status_to_the_covariance(hall):
    """14 s of scans with nothing in range (a glass façade ahead): uncertain, as the covariance says,
    not lost; lost is for features the map rejects, or no scans at all. (Sigma alone would say lost
    here from 0.5 m, so that bound is moved out of the way.)"""
    config = EstimatorConfig(max_wall_range_m=0.5, max_pillar_range_m=0.5, lost_sigma_m=5.0)
    core = EstimatorCore("r1", MapModel.from_world(read_dxf(hall / "map.dxf")), config)
    _, status = run(hall, core, 14.0)
    assert status[-1] == PoseStatus.POSE_STATUS_UNCERTAIN


def test_a_silent_laser_is_lost_after_lost_after_s(hall):
    core = EstimatorCore("r1", MapModel.from_world(read_dxf(hall / "map.dxf")), EstimatorConfig())
    rows, status = run(hall, core, 16.0, scans_until_s=4.0)
    assert PoseStatus.POSE_STATUS_LOST not in status[: int(np.searchsorted(rows[:, 0], 13.5))]
    assert status[-1] == PoseStatus.POSE_STATUS_LOST


def test_the_seeds_ekf_baseline_runs_on_the_same_data(hall):
    """The side-by-side baseline (seed 000 §5.2) converges too, on the same features, as an EKF."""
    from sextant.services.estimator.ekf import EkfCore

    core = EkfCore("r1", MapModel.from_world(read_dxf(hall / "map.dxf")))
    assert not core.config.range_bias and not core.config.cad_shift_variables
    rows, status = run(hall, core, 12.0)
    settled = rows[rows[:, 0] > 5.0]
    assert np.mean(settled[:, 1]) < 0.03, np.mean(settled[:, 1])  # measured 14.5 mm
    assert status[-1] != PoseStatus.POSE_STATUS_LOST
