"""The estimator's odometry noise against the simulated Pioneer's real slip and calibration errors."""

from __future__ import annotations

import math

import numpy as np

from sextant.drivers.sim.kinematics import DiffDrive, DiffDriveConfig
from sextant.schemas import VelocityCommand
from sextant.services.estimator.core import EstimatorConfig, _compose, _propagate
from sextant.services.estimator.laser import relative_poses
from sextant.world.geometry import Pose2

STEP_S = 0.01  # the simulator's step
SCAN_STEPS = 10  # a between-factor per 0.1 s, as per scan


def _drive(seed: int, seconds: float, v: float, w: float) -> tuple[np.ndarray, np.ndarray]:
    """Odometry and truth increments (x, y, yaw in the start frame) of one robot, every scan."""
    drive = DiffDrive(DiffDriveConfig(), np.random.default_rng(seed), Pose2(0.0, 0.0, 0.0))
    odo, truth = [], []
    for k in range(round(seconds / STEP_S)):
        t = drive.step(STEP_S, VelocityCommand(linear_mps=v, angular_radps=w))
        if (k + 1) % SCAN_STEPS == 0:
            m = drive.measure()
            odo.append((m.x_m, m.y_m, m.yaw_rad))
            truth.append((t.x_m, t.y_m, t.yaw_rad))
    return np.array(odo), np.array(truth)


def _error_and_claim(v: float, w: float, seconds: float, robots: int) -> tuple[np.ndarray, np.ndarray]:
    """The spread of the odometry's error over many robots, and the covariance the estimator claims."""
    config = EstimatorConfig()
    errors, claim = [], None
    for seed in range(robots):
        odo, truth = _drive(seed, seconds, v, w)
        start = 1  # after the acceleration ramp's first scan
        rel_o = relative_poses(odo[start], odo[start:])
        rel_t = relative_poses(truth[start], truth[start:])
        err = rel_o[-1] - rel_t[-1]
        err[2] = math.remainder(err[2], 2 * math.pi)
        errors.append(err)
        if claim is None:
            cov, pose = np.zeros((3, 3)), np.zeros(3)
            for a, b in zip(odo[start:-1], odo[start + 1 :], strict=True):
                delta = relative_poses(a, b[None])[0]
                c, s = math.cos(pose[2]), math.sin(pose[2])
                R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
                # _propagate takes a body-frame covariance: hand it the map-frame one rotated back.
                cov = _propagate(R.T @ cov @ R, pose, delta) + R @ config.odometry_cov(delta) @ R.T
                pose = _compose(pose, delta)
            claim = cov
    return np.array(errors), claim


def test_the_odometry_noise_is_as_large_as_the_pioneers_heading_drift_and_no_larger():
    errors, claim = _error_and_claim(0.6, 0.0, 10.0, 60)  # 6 m straight at cruise speed
    yaw_var = float(np.mean(errors[:, 2] ** 2))
    # Slip of 2 mm per sqrt(m) on each wheel of a 0.33 m track: ~8.6 mrad per sqrt(m) of heading.
    assert 0.015 < math.sqrt(yaw_var) < 0.04
    assert 0.7 * yaw_var < claim[2, 2] < 2.0 * yaw_var
    along_var = float(np.mean(errors[:, 0] ** 2))
    assert 0.5 * along_var < claim[0, 0] < 4.0 * along_var


def test_turning_in_place_is_no_more_certain_than_the_track_error_allows():
    errors, claim = _error_and_claim(0.0, 0.8, 2.2, 60)  # a quarter turn in place: a row end
    yaw_var = float(np.mean(errors[:, 2] ** 2))
    assert claim[2, 2] > 0.7 * yaw_var
    assert claim[2, 2] < 3.0 * yaw_var
