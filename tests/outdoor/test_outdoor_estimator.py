"""The outdoor estimator: the heading correction reaches back over the last 10 m; a lock-step run."""

from __future__ import annotations

import math

import numpy as np

from sextant.drivers.sim.inertial import FibreOpticGyro, FogConfig
from sextant.drivers.sim.kinematics import Ackermann, AckermannConfig
from sextant.drivers.sim.laser import LaserConfig, Lms291
from sextant.drivers.sim.venues.campus import make_campus
from sextant.schemas import Header, InitialPose, VelocityCommand
from sextant.services.bus import streams as st
from sextant.services.bus.lockstep import LockstepRunner
from sextant.services.estimator.outdoor import OutdoorConfig, OutdoorCore, OutdoorEstimator, OutdoorMap
from sextant.services.estimator.outdoor_odometry import Increment
from sextant.world.geometry import Pose2
from sextant.world.map import WorldMap

NO_SCAN = (np.array([]), np.array([]))


def _straight(est: OutdoorEstimator, metres: float) -> None:
    """Drive straight (truth: yaw 0) in 0.05 m odometry steps, a scan every 0.2 m."""
    for i in range(round(metres / 0.05)):
        est.odometry(Increment(0.05, 0.05, 0.0, 0.0, 0.05))
        if i % 4 == 3:
            est.scan(*NO_SCAN)


def test_heading_correction_reaches_back_over_the_last_10_m() -> None:
    est = OutdoorEstimator(OutdoorMap(WorldMap()), OutdoorConfig(lag_m=10.0))
    est.start(np.array([0.0, 0.0, math.radians(2.0)]), (0.01, 0.01, math.radians(2.0)))
    _straight(est, 30.0)
    back5 = est.key - 25  # 5 m back
    back15 = est.key - 75  # 15 m back: outside the window
    before5 = est.estimate_of(back5)
    assert before5 is not None and est.estimate_of(back15) is None
    y_before = est.pose[1]
    est.wall_heading(0.0)
    _straight(est, 0.2)
    after5 = est.estimate_of(back5)
    assert after5 is not None
    assert abs(after5[2]) < 0.5 * abs(before5[2])  # the earlier heading was corrected too
    assert abs(after5[1] - before5[1]) > 0.02  # and so was its position
    assert abs(est.pose[1]) < abs(y_before) - 0.1


def test_without_a_heading_correction_earlier_poses_stay() -> None:
    est = OutdoorEstimator(OutdoorMap(WorldMap()), OutdoorConfig(lag_m=10.0))
    est.start(np.array([0.0, 0.0, math.radians(2.0)]), (0.01, 0.01, math.radians(2.0)))
    _straight(est, 30.0)
    before = est.estimate_of(est.key - 25)
    _straight(est, 0.2)
    after = est.estimate_of(est.key - 26)
    assert before is not None and after is not None
    assert np.allclose(before, after, atol=1e-3)


def _messages(seed: int, seconds: float):
    """A short drive out of the 50 m track's first door, as the simulated robot publishes it."""
    venue = make_campus(seed=seed)
    track = min(venue.world.tracks, key=lambda t: t.length_m)
    (x0, y0), (x1, y1) = track.points_m[0], track.points_m[1]
    start = Pose2(x0, y0, math.atan2(y1 - y0, x1 - x0))
    rng = np.random.default_rng(seed)
    drive = Ackermann(AckermannConfig(), rng, start, 0)
    gyro = FibreOpticGyro(FogConfig(), np.random.default_rng(seed + 1))
    laser = Lms291(LaserConfig(mount_x_m=1.3), venue.world.laser_segments(), np.random.default_rng(seed + 2))
    key = lambda name: st.robot_key("r1", name)  # noqa: E731
    init = InitialPose(
        header=Header(stamp_ns=0, robot="r1"), x_m=x0 + 0.03, y_m=y0 - 0.03, yaw_rad=start.yaw_rad
    )
    out = [(key("initial_pose"), init)]
    cmd = VelocityCommand(linear_mps=1.0, angular_radps=0.0)
    for k in range(1, round(seconds / 0.01) + 1):
        truth = drive.step(0.01, cmd)
        out.append((key("gyro"), gyro.measure(drive.stamp_ns, 0.01, truth.angular_radps)))
        if k % 5 == 0:
            out.append((key("odom"), drive.measure()))
            out.append((key("truth"), drive.ground_truth()))  # for the test only: no core reads it
        if k % 20 == 0:
            out.append(
                (key("scan"), laser.measure(drive.stamp_ns - int(laser.scan_duration_s * 1e9), drive.pose_at))
            )
    return venue, drive.pose, out


def test_lockstep_run_tracks_the_truth_and_alerts_over_the_bound() -> None:
    venue, truth, messages = _messages(seed=11, seconds=6.0)
    core = OutdoorCore("r1", OutdoorMap(venue.given), OutdoorConfig())
    outputs = list(LockstepRunner([core]).run(messages))
    poses = [m for k, m in outputs if k.endswith("/pose")]
    assert len(poses) > 100
    assert math.hypot(poses[-1].x_m - truth.x_m, poses[-1].y_m - truth.y_m) < 0.1
    assert not [m for k, m in outputs if k.endswith("/alert")]
    tight = OutdoorCore("r1", OutdoorMap(venue.given), OutdoorConfig(alert_sigma_m=0.01))
    alerts = [m for k, m in LockstepRunner([tight]).run(messages) if k.endswith("/alert")]
    assert len(alerts) == 1 and alerts[0].code == "pose.uncertain"


def test_dgps_multipath_outliers_do_not_pull_the_estimate() -> None:
    est = OutdoorEstimator(OutdoorMap(WorldMap()), OutdoorConfig(dgps_sigma_m=0.5))
    est.start(np.array([0.0, 0.0, 0.0]), (0.05, 0.05, math.radians(0.1)))
    rng = np.random.default_rng(2)
    for i in range(100):
        est.odometry(Increment(0.2, 0.2, 0.0, 0.0, 0.2))
        truth_x = 0.2 * (i + 1)
        reflected = i % 3 == 0  # a third of the fixes are off by a multipath reflection of 15-30 m
        offset = rng.uniform(15.0, 30.0, 2) if reflected else rng.normal(0.0, 0.5, 2)
        est.dgps(np.array([truth_x, 0.0]) + offset)
        est.scan(*NO_SCAN)
    assert math.hypot(est.pose[0] - 20.0, est.pose[1]) < 0.5


def test_door_error_jacobian_matches_numerical_differentiation() -> None:
    import gtsam

    from sextant.services.estimator.outdoor import door_error

    pose = np.array([2.0, -1.0, 0.7])
    centre, z = np.array([6.0, 3.0]), np.array([5.0, 1.0])
    e0, jac = door_error(pose, centre, z)
    num = np.zeros((2, 3))
    base = gtsam.Pose2(*pose)
    for i in range(3):
        d = np.zeros(3)
        d[i] = 1e-6
        moved = base.retract(d)
        num[:, i] = (door_error(np.array([moved.x(), moved.y(), moved.theta()]), centre, z)[0] - e0) / 1e-6
    assert np.allclose(jac, num, atol=1e-4)
