"""An entity's CAD error is the same in all its views (``ViewWeights``, ``map_share``).

A side wall in view along a whole row, measured from every scan, must not outweigh the pillars that
pass by just because it stays in view: its CAD error counts once, like each pillar's.
"""

from __future__ import annotations

import math

import numpy as np

from sextant.drivers.sim.kinematics import constant_twist
from sextant.drivers.sim.laser import LaserConfig, Lms291
from sextant.schemas import Header, InitialPose, WheelOdometry
from sextant.services.estimator.core import EstimatorConfig, EstimatorCore, ViewWeights
from sextant.services.estimator.features import PointMeasurement, WallMeasurement
from sextant.services.estimator.mapmodel import MapModel
from sextant.world.geometry import Pose2
from sextant.world.map import WorldMap
from tests.estimator.scenes import pillar, wall

MS = 1_000_000
SPEED_MPS = 0.5
WALL_Y_M = 4.0
WALL_DRAWN_OFF_M = 0.02  # the side wall's CAD error; the pillars are drawn where they stand


def _world(wall_y_m: float) -> list:
    pillars = [pillar(x, -4.0, "rounded") for x in np.arange(-12.0, 56.0, 8.0)]
    return [wall(-40.0, wall_y_m, 80.0, wall_y_m), *pillars]


def _across_errors_mm(config: EstimatorConfig, seconds: float = 40.0) -> np.ndarray:
    """Drive along +x between the wall and the pillars; the estimate's y error (mm) at each second."""
    world = _world(WALL_Y_M)
    drawn = MapModel.from_world(WorldMap(tuple(_world(WALL_Y_M + WALL_DRAWN_OFF_M))))
    core = EstimatorCore("r1", drawn, config)
    start = Pose2(0.0, 0.0, 0.0)
    init = InitialPose(header=Header(stamp_ns=0), x_m=0.0, y_m=0.0, yaw_rad=0.0)
    init.covariance.extend(np.diag([0.02**2, 0.02**2, math.radians(0.5) ** 2]).ravel().tolist())
    core.handle("i", init)
    # A laser without systematic range error, and no range-bias variable: the bias's angle term would
    # take part of a side wall's shift (wall on one side, pillars on the other); here only the weights.
    laser = LaserConfig(systematic_max_m=0.0, systematic_offset_std_m=0.0, systematic_angular_std_m=0.0)
    lms = Lms291(laser, WorldMap(tuple(world)).laser_segments(), np.random.default_rng(5))
    motion = constant_twist(start, 0, SPEED_MPS, 0.0)
    errors = []
    for k in range(int(seconds * 20)):  # odometry at 20 Hz (exact: the map error is the test), scans at 10 Hz
        stamp = k * 50 * MS
        x = SPEED_MPS * stamp * 1e-9
        if k % 2 == 0:
            core.handle("s", lms.measure(stamp, motion))
        out = core.handle("o", WheelOdometry(header=Header(stamp_ns=stamp, seq=k + 1), x_m=x))
        if out and k % 20 == 19:
            errors.append(out[-1].msg.y_m * 1e3)
    return np.array(errors)


def test_a_shifted_side_wall_does_not_outweigh_the_pillars_consensus():
    per_scan = _across_errors_mm(EstimatorConfig(map_share="scan", range_bias=False))
    once = _across_errors_mm(EstimatorConfig(map_share="once", range_bias=False))
    settled, late = slice(10, None), slice(30, None)  # after the first 5 m; the last 5 m
    # counted on every scan, the wall pulls the robot most of its 20 mm towards where it is drawn
    assert np.mean(per_scan[settled]) > 0.5 * WALL_DRAWN_OFF_M * 1e3, per_scan
    # counted once, it is one entity among the pillars drawn right, which pass by one after another
    assert np.mean(once[settled]) < 0.65 * np.mean(per_scan[settled]), (once, per_scan)
    assert np.abs(once[late]).max() < 0.4 * WALL_DRAWN_OFF_M * 1e3, once


def _view(n_points: int, sigma_m: float, feature: int) -> WallMeasurement:
    cov = np.diag([sigma_m**2 + 0.012**2, 1e-6])
    return WallMeasurement(0, 0.0, 10.0, np.array([10.0, 0.0]), cov, n_points, feature=feature)


def test_once_the_views_of_an_entity_add_up_to_one_cad_error():
    views = ViewWeights(per_m=0.5, per_rad=0.01, floor=0.02, map_share="once", memory_s=10.0)
    m = _view(300, 0.001, feature=2)
    pose = np.zeros(3)
    R = m.map_cov(pose)
    info = np.zeros((2, 2))
    for k in range(40):  # 20 m along the wall, a decorrelated view every 0.5 m
        laser = np.array([0.0, 0.5 * k, 0.0])
        info += np.linalg.inv(views.weigh(m, laser, pose, 0.1 * k).cov)
    C = m.cov - R
    assert np.allclose(info, np.linalg.inv(C / 40 + R), rtol=1e-6)
    # the range's information is that of one CAD error, however often it was seen
    assert 1.0 / info[0, 0] > 0.95 * R[0, 0]
    # the same views counted per scan: forty CAD errors' worth
    per_scan = ViewWeights(per_m=0.5, per_rad=0.01, floor=0.02)
    info_scan = sum(1.0 / per_scan.weigh(m, np.array([0.0, 0.5 * k, 0.0])).cov[0, 0] for k in range(40))
    assert info_scan > 30 * info[0, 0]
    # another entity, or the same one after it was out of view for the memory, counts afresh
    fresh = views.weigh(m, np.array([0.0, 30.0, 0.0]), pose, 25.0)
    assert np.allclose(fresh.cov, m.cov)


def test_a_pillars_bearing_and_point_views_keep_their_noise_apart_from_the_map_share():
    views = ViewWeights(per_m=0.5, per_rad=0.01, floor=0.02, map_share="once")
    cov = np.diag([0.012**2 + 0.002**2, 0.012**2 + 0.05**2])
    m = PointMeasurement("pillar", 0, np.array([10.0, 0.0]), np.array([10.0, 0.0]), cov, 30, feature=4)
    first = views.weigh(m, np.zeros(3), np.zeros(3), 0.0)
    assert np.allclose(first.cov, cov)  # a first view is as it was measured
    second = views.weigh(m, np.array([0.5, 0.0, 0.0]), np.zeros(3), 0.1)
    assert (np.linalg.eigvalsh(np.linalg.inv(second.cov)) > 0).all()
    assert second.cov[0, 0] > 10 * cov[0, 0]  # across the CAD error's direction it adds little
