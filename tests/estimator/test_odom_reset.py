"""A restarted odometry driver starts again at zero: the odom track must not read that as motion."""

import math

import numpy as np

from sextant.schemas import WheelOdometry
from sextant.services.estimator.laser import OdomTrack


def _odom(t_s: float, x: float, y: float, yaw: float, seq: int) -> WheelOdometry:
    msg = WheelOdometry(x_m=x, y_m=y, yaw_rad=yaw)
    msg.header.stamp_ns = int(t_s * 1e9)
    msg.header.seq = seq
    return msg


def _drive(track: OdomTrack, t0: float, start: tuple[float, float, float], seq0: int, n: int) -> float:
    """Drive straight at 0.5 m/s in the driver's frame for n 20 Hz samples; returns the next time."""
    x, y, yaw = start
    for i in range(n):
        t = t0 + i * 0.05
        d = 0.5 * 0.05 * i
        track.add(_odom(t, x + d * math.cos(yaw), y + d * math.sin(yaw), yaw, seq0 + i))
    return t0 + n * 0.05


def test_a_restarted_driver_is_not_a_jump_and_motion_after_it_keeps_its_direction() -> None:
    track = OdomTrack()
    t = _drive(track, 0.0, (10.0, 5.0, math.pi / 2), 1, 40)  # 1.95 m north, ends at (10, 6.95)
    before = track.at(np.array([int((t - 0.05) * 1e9)]))[0]
    # The driver restarts 7 s later at the origin of its new odom frame, heading 0, seq from 1.
    _drive(track, t + 7.0, (0.0, 0.0, 0.0), 1, 21)  # then 0.5 m along its own x
    after = track.at(np.array([int((t + 7.0 + 20 * 0.05) * 1e9)]))[0]
    assert track.resets == 1
    # Standing still across the gap, then 0.5 m on in the direction the robot faced (north).
    np.testing.assert_allclose(after[:2] - before[:2], [0.0, 0.5], atol=1e-9)
    assert abs(after[2] - before[2]) < 1e-9


def test_an_impossible_step_is_a_reset_but_fast_driving_is_not() -> None:
    track = OdomTrack(max_speed_mps=3.0, max_step_m=0.5)
    t = _drive(track, 0.0, (0.0, 0.0, 0.0), 1, 20)
    track.add(_odom(t, 40.0, 0.0, 0.0, 21))  # 39 m in 50 ms, same sequence: a reset without a seq hint
    assert track.resets == 1
    last = track.at(np.array([int(t * 1e9)]))[0]
    np.testing.assert_allclose(last[:2], [0.5 * 0.05 * 19, 0.0], atol=1e-9)
    fast = OdomTrack()
    _drive(fast, 0.0, (0.0, 0.0, 0.0), 1, 40)  # 0.5 m/s is well inside the limit
    assert fast.resets == 0
