"""The AMEL yaw filter and the pose filter against noisy marker yaw, missed frames and an outlier; the
Pure Pursuit goal point and the PI controller's convergence onto the reference line."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sextant.services.docking.acb import ControlConfig, PurePursuitPi, goal_point, lookahead_intersections
from sextant.services.docking.amel import YawEkf, YawFilterConfig
from sextant.world.geometry import Pose2, wrap_angle

DT_S = 0.01


def yaw_sequence(seed: int, frames_missing: range = range(0), outlier_at: int | None = None):
    """Truth marker yaw in the camera while the robot turns; gyro at 100 Hz; marker yaw at 25 Hz, 2° noise."""
    rng = np.random.default_rng(seed)
    ekf = YawEkf(YawFilterConfig())
    raw_err, fused_err = [], []
    yaw = math.pi - 0.15
    bias = 0.003
    for k in range(400):
        rate = 0.3 * math.sin(k * DT_S * 2.0)
        yaw = float(wrap_angle(yaw - rate * DT_S))
        ekf.predict(DT_S, rate + bias + rng.normal(0, 0.002))
        if k % 4 or (k // 4) in frames_missing:
            continue
        z = yaw + rng.normal(0, math.radians(2.0))
        if outlier_at is not None and k // 4 == outlier_at:
            z = yaw + math.radians(30.0)
        accepted = ekf.update(float(wrap_angle(z)), math.radians(2.0))
        if outlier_at is not None and k // 4 == outlier_at:
            assert not accepted, "a 30° outlier must be gated out"
        if k > 100:
            raw_err.append(float(wrap_angle(z - yaw)))
            fused_err.append(float(wrap_angle(ekf.yaw_rad - yaw)))
    return np.array(raw_err), np.array(fused_err)


def test_amel_reduces_yaw_noise() -> None:
    raw, fused = yaw_sequence(1000)
    assert np.std(fused) < 0.35 * np.std(raw)
    assert math.degrees(np.sqrt(np.mean(fused**2))) < 0.8


def test_amel_survives_missed_frames_and_an_outlier() -> None:
    _, fused = yaw_sequence(1001, frames_missing=range(30, 50), outlier_at=60)
    assert math.degrees(np.abs(fused).max()) < 2.5


def test_lookahead_circle_meets_the_line_twice_or_not_at_all() -> None:
    xs = lookahead_intersections(2.0, 0.1, 0.0, 0.2)
    assert xs == pytest.approx([2.0 - math.sqrt(0.03), 2.0 + math.sqrt(0.03)])
    assert lookahead_intersections(2.0, 0.5, 0.0, 0.2) == []


def test_goal_point_is_the_intersection_nearer_the_goal() -> None:
    c = ControlConfig(line_offset_m=0.0355, goal_distance_m=1.3, lookahead_m=0.3)
    gx, gy = goal_point(Pose2(2.0, 0.1355, math.pi), c)
    assert gy == pytest.approx(0.0355)
    assert gx == pytest.approx(2.0 - math.sqrt(0.3**2 - 0.1**2))
    # Far off the line: the point moves along the foot of the perpendicular towards the goal.
    assert goal_point(Pose2(2.0, 0.6, math.pi), c) == pytest.approx((1.7, 0.0355))


@pytest.mark.parametrize(("lateral_m", "yaw_deg"), [(0.1, 10.0), (0.1, -10.0), (-0.1, 10.0), (-0.1, -10.0)])
def test_pure_pursuit_pi_converges_onto_the_line(lateral_m: float, yaw_deg: float) -> None:
    c = ControlConfig()
    controller = PurePursuitPi(c)
    p = Pose2(2.2, c.line_offset_m + lateral_m, math.pi + math.radians(yaw_deg))
    t = 0.0
    while t < 20.0:
        cmd = controller.step(p, 0.04)
        if cmd.arrived:
            break
        assert 0.0 <= cmd.linear_mps <= c.max_linear_mps
        th = p.yaw_rad + cmd.angular_radps * 0.04
        p = Pose2(
            p.x_m + cmd.linear_mps * 0.04 * math.cos(p.yaw_rad),
            p.y_m + cmd.linear_mps * 0.04 * math.sin(p.yaw_rad),
            th,
        )
        t += 0.04
    assert cmd.arrived and t < 20.0
    assert abs(p.y_m - c.line_offset_m) < 0.005
    assert abs(math.degrees(float(wrap_angle(p.yaw_rad - math.pi)))) < 1.0


def _drive_with_late_shift(c: ControlConfig, shift_m: float) -> Pose2:
    """Drive the controller from the centre of the line; when the robot is 0.2 m from the goal its
    estimate jumps ``shift_m`` sideways (what a marker yaw estimate does as the marker comes closer).
    Returns the true pose at arrival."""
    controller = PurePursuitPi(c)
    p = Pose2(2.2, c.line_offset_m, math.pi)
    offset = 0.0
    for _ in range(1000):
        if p.x_m < c.goal_distance_m + 0.2:
            offset = shift_m
        cmd = controller.step(Pose2(p.x_m, p.y_m + offset, p.yaw_rad), 0.04)
        if cmd.arrived:
            return p
        p = Pose2(
            p.x_m + cmd.linear_mps * 0.04 * math.cos(p.yaw_rad),
            p.y_m + cmd.linear_mps * 0.04 * math.sin(p.yaw_rad),
            p.yaw_rad + cmd.angular_radps * 0.04,
        )
    raise AssertionError("never arrived")


def test_shrinking_lookahead_steers_out_a_late_lateral_error() -> None:
    shrinking = ControlConfig()
    fixed = ControlConfig(min_lookahead_m=ControlConfig().lookahead_m)
    late = _drive_with_late_shift(shrinking, 0.03)
    fixed_late = _drive_with_late_shift(fixed, 0.03)
    # The estimate says the robot is 30 mm left of where it is: on the estimated line it is 30 mm right.
    assert abs((late.y_m - shrinking.line_offset_m) + 0.03) < 0.005
    assert abs((fixed_late.y_m - fixed.line_offset_m) + 0.03) > 0.01  # the fixed circle leaves it


@pytest.mark.parametrize("lateral_m", [0.25, -0.25])
def test_far_off_the_line_the_robot_never_aims_more_than_the_approach_limit(lateral_m: float) -> None:
    c = ControlConfig()
    controller = PurePursuitPi(c)
    robot = Pose2(2.2, c.line_offset_m + lateral_m, math.pi)
    aim = robot.yaw_rad + controller.heading_error_rad(robot)
    off_line = float(wrap_angle(aim - math.pi))
    assert abs(off_line) == pytest.approx(c.max_approach_rad)
    # Heading pi + d moves the robot by -sin(d) in y: towards the line when d has the offset's sign.
    assert math.copysign(1.0, off_line) == math.copysign(1.0, lateral_m)
