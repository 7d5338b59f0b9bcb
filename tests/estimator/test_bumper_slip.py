"""Odometry while a bumper touches something: the wheels may turn without the robot (``bumper_slip``)."""

from __future__ import annotations

import math

import numpy as np

from sextant.schemas import Bumpers, Header, InitialPose, LaserScan, WheelOdometry
from sextant.services.estimator.core import EstimatorConfig, EstimatorCore
from sextant.services.estimator.mapmodel import MapModel
from sextant.world.map import WorldMap
from tests.estimator.scenes import pillar

NS = 1_000_000_000


def _yaw_sigma_after_turning_in_place(pressed: bool, config: EstimatorConfig | None = None) -> float:
    """The published heading sigma after the odometry turned 90 deg in 10 s with nothing in view."""
    model = MapModel.from_world(WorldMap((pillar(100.0, 100.0),)))  # far out of range
    core = EstimatorCore("r1", model, config or EstimatorConfig())
    init = InitialPose(header=Header(stamp_ns=0), x_m=0.0, y_m=0.0, yaw_rad=0.0)
    init.covariance.extend(np.diag([0.01**2, 0.01**2, 0.01**2]).ravel().tolist())
    core.handle("sx/r1/initial_pose", init)
    rate = math.radians(9.0)
    pose = None
    for i in range(201):  # odometry at 20 Hz, a scan of nothing at 10 Hz, bumpers at 20 Hz
        stamp = i * NS // 20
        h = Header(stamp_ns=stamp, seq=i + 1)
        core.handle("sx/r1/bumpers", Bumpers(header=h, front=[pressed, False], rear=[False]))
        out = core.handle("sx/r1/odom", WheelOdometry(header=h, yaw_rad=rate * stamp / NS))
        pose = out[-1].msg if out else pose
        if i % 2 == 0:
            nothing = LaserScan(header=h, angle_min_rad=-math.pi / 2, angle_increment_rad=math.pi / 360)
            nothing.ranges_m.extend([0.0] * 361)
            core.handle("sx/r1/scan", nothing)
    assert pose is not None
    return math.sqrt(np.array(pose.covariance).reshape(3, 3)[2, 2])


def test_a_turn_made_with_a_bumper_pressed_is_uncertain_by_its_whole_size():
    turned = math.radians(90.0)
    free = _yaw_sigma_after_turning_in_place(False)
    caught = _yaw_sigma_after_turning_in_place(True)
    assert free < 0.05 * turned  # the odometry's own heading noise: a few mrad
    assert 0.8 * turned < caught < 1.5 * turned  # the robot may not have turned at all
    off = _yaw_sigma_after_turning_in_place(True, EstimatorConfig(bumper_slip=False))
    assert off < 0.05 * turned
