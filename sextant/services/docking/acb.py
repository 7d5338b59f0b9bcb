"""The seed's ACB block (``003_…`` §IV-B4): reference line, Pure Pursuit goal point, PI control.

All geometry is in the marker's planar frame D (x out of the marker towards the robot, y along the
marker's x axis). The reference line is perpendicular to the marker, ``line_offset_m`` from its centre
(35.5 mm in the seed), and the robot drives along it towards the marker (heading pi in D). The docking
goal is the point of the line ``goal_distance_m`` from the marker plane, where the robot's reference
point (its base origin) must arrive for the guide roller to enter the rail. There, being a differential
drive, it turns on the spot onto the line's heading (beyond the seed: the pursuit's last heading error
would otherwise stay in the arrival yaw).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sextant.world.geometry import Pose2, wrap_angle


@dataclass
class ControlConfig:
    line_offset_m: float = 0.0355
    goal_distance_m: float = 1.30
    lookahead_m: float = 0.30
    min_lookahead_m: float = 0.08
    """Inside the last look-ahead the circle shrinks with the remaining distance down to this, so that the
    last of the lateral error (the estimate still moves as the marker comes closer) is steered out before
    the goal instead of being left for the arrival."""
    max_linear_mps: float = 0.625
    """The seed's safety cap."""
    cruise_mps: float = 0.25
    """Speed along the line: the approach takes ~5 s of the 20 s, and every frame is sharp enough."""
    min_linear_mps: float = 0.03
    max_approach_rad: float = math.radians(15.0)
    """The heading aimed at stays within this of the line's: however far off the line the estimate puts
    the robot (a wild marker yaw in a shadow reads 10°, 200 mm at 2 m), it never turns the camera so far
    that the marker leaves the view or blurs away."""
    max_angular_radps: float = 0.15
    """Turn rate cap: at 33 ms exposure (the camera's maximum, reached below ~100 lux) 0.15 rad/s smears
    the image by 2.7 px, which the detector still reads; 1 rad/s smears 18 px and loses the marker."""
    decel_mps2: float = 0.2
    """Planned deceleration into the goal, below the base's own limit so that it can follow."""
    kp_linear_per_s: float = 1.2
    ki_linear_per_s2: float = 0.1
    kp_angular_per_s: float = 2.5
    ki_angular_per_s2: float = 0.1
    integral_limit: float = 0.2
    arrive_tolerance_m: float = 0.002
    align_tolerance_rad: float = 0.002
    """At the goal the robot turns on the spot until its heading is within this of the line's."""
    kp_align_per_s: float = 1.5
    max_align_radps: float = 0.05
    min_align_radps: float = 0.01

    def validate(self) -> None:
        for name in (
            "goal_distance_m",
            "lookahead_m",
            "min_lookahead_m",
            "max_linear_mps",
            "cruise_mps",
            "max_angular_radps",
            "decel_mps2",
            "max_align_radps",
            "max_approach_rad",
        ):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"{name}: must be positive")
        if not 0.0 <= self.min_linear_mps < self.max_linear_mps:
            raise ValueError("min_linear_mps: must be in [0, max_linear_mps)")
        if self.min_lookahead_m > self.lookahead_m:
            raise ValueError("min_lookahead_m: must not exceed lookahead_m")
        if self.cruise_mps > self.max_linear_mps:
            raise ValueError("cruise_mps: must not exceed max_linear_mps")
        for name in (
            "kp_linear_per_s",
            "ki_linear_per_s2",
            "kp_angular_per_s",
            "ki_angular_per_s2",
            "kp_align_per_s",
            "min_align_radps",
        ):
            if getattr(self, name) < 0.0:
                raise ValueError(f"{name}: must be >= 0")
        if self.arrive_tolerance_m < 0.0 or self.integral_limit < 0.0 or self.align_tolerance_rad < 0.0:
            raise ValueError("arrive_tolerance_m, align_tolerance_rad and integral_limit: must be >= 0")


def lookahead_intersections(
    robot_x_m: float, robot_y_m: float, line_y_m: float, radius_m: float
) -> list[float]:
    """x of the points where the circle of ``radius_m`` around the robot meets the line y = line_y."""
    dy = line_y_m - robot_y_m
    if abs(dy) > radius_m:
        return []
    half = math.sqrt(radius_m * radius_m - dy * dy)
    return [robot_x_m - half, robot_x_m + half]


def lookahead_m(robot: Pose2, config: ControlConfig) -> float:
    """The look-ahead radius: ``lookahead_m`` until the goal is that near, then the remaining distance,
    floored at ``min_lookahead_m``."""
    remaining = robot.x_m - config.goal_distance_m
    return min(config.lookahead_m, max(config.min_lookahead_m, remaining))


def goal_point(robot: Pose2, config: ControlConfig) -> tuple[float, float]:
    """The Pure Pursuit goal point on the reference line (look-ahead radius from :func:`lookahead_m`).

    Of the two intersections the one nearer the docking goal is taken, among those not behind the robot
    (the rail continues past the goal, so inside the last look-ahead the point runs on along it). When
    the circle does not reach the line, the point is the foot of the perpendicular moved one look-ahead
    towards the goal.
    """
    line_y, goal_x = config.line_offset_m, config.goal_distance_m
    radius_m = lookahead_m(robot, config)
    points = [x for x in lookahead_intersections(robot.x_m, robot.y_m, line_y, radius_m) if x <= robot.x_m]
    if not points:
        return robot.x_m - radius_m, line_y
    return min(points, key=lambda x: abs(x - goal_x)), line_y


@dataclass(frozen=True)
class Command:
    linear_mps: float
    angular_radps: float
    arrived: bool


class PurePursuitPi:
    """Goal point → heading error and remaining distance → PI → (linear, angular) velocity."""

    def __init__(self, config: ControlConfig) -> None:
        self.config = config
        self._int_heading = 0.0
        self._int_distance = 0.0
        self._aligning = False

    def remaining_m(self, robot: Pose2) -> float:
        return robot.x_m - self.config.goal_distance_m

    def heading_error_rad(self, robot: Pose2) -> float:
        """The turn onto the goal point, its direction kept within ``max_approach_rad`` of the line's."""
        gx, gy = goal_point(robot, self.config)
        off_line = float(wrap_angle(math.atan2(gy - robot.y_m, gx - robot.x_m) - math.pi))
        limit = self.config.max_approach_rad
        aim = math.pi + max(-limit, min(limit, off_line))
        return float(wrap_angle(aim - robot.yaw_rad))

    def step(self, robot: Pose2, dt_s: float) -> Command:
        c = self.config
        remaining = self.remaining_m(robot)
        if remaining <= c.arrive_tolerance_m or self._aligning:
            self._aligning = True
            return self._align(robot)
        alpha = self.heading_error_rad(robot)
        self._int_heading = _clamp(self._int_heading + alpha * dt_s, c.integral_limit)
        self._int_distance = _clamp(self._int_distance + remaining * dt_s, c.integral_limit)
        v = c.kp_linear_per_s * remaining + c.ki_linear_per_s2 * self._int_distance
        v = min(v, c.cruise_mps, c.max_linear_mps, math.sqrt(2.0 * c.decel_mps2 * remaining))
        w = _clamp(c.kp_angular_per_s * alpha + c.ki_angular_per_s2 * self._int_heading, c.max_angular_radps)
        # Regulated pure pursuit: slow down where the path bends more than the turn-rate cap allows.
        curvature = 2.0 * abs(math.sin(alpha)) / lookahead_m(robot, c)
        if curvature > 1e-9:
            v = min(v, c.max_angular_radps / curvature)
        # Slow down enough that the turn-rate cap can still steer the lateral error out before the goal
        # (an S-curve of two arcs that moves ``e`` sideways within ``d`` has curvature ~4 e / d²).
        lateral = abs(robot.y_m - c.line_offset_m)
        if lateral > 1e-4:
            v = min(v, c.max_angular_radps * remaining**2 / (4.0 * lateral))
        v = max(v, c.min_linear_mps) * max(math.cos(alpha), 0.0)
        return Command(v, w, False)

    def _align(self, robot: Pose2) -> Command:
        """Turn on the spot onto the line's heading (pi in D): the base origin is the turning centre."""
        c = self.config
        err = float(wrap_angle(math.pi - robot.yaw_rad))
        if abs(err) <= c.align_tolerance_rad:
            return Command(0.0, 0.0, True)
        w = _clamp(c.kp_align_per_s * err, c.max_align_radps)
        w = math.copysign(max(abs(w), c.min_align_radps), err)
        return Command(0.0, w, False)


def _clamp(value: float, limit: float) -> float:
    return max(-limit, min(limit, value))
