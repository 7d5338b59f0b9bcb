"""The seed's AMEL block (``003_…`` §IV-B2): marker yaw fused with the IMU yaw rate, transforms rebuilt.

The raw marker pose is reduced to the plane (:func:`~.markers.planar_from_rt`); its yaw, the noisiest
part, goes into a two-state EKF (marker yaw in the camera frame, gyro bias) predicted with the IMU's
yaw rate; the fused yaw and the raw translation rebuild the marker-from-camera and marker-from-robot
transforms. Unlike the seed (ROS robot_localization, no gating), each measurement is gated on its
Mahalanobis distance (outliers and IPPE's mirror solution are rejected), the other IPPE solution is
taken when it agrees with the prediction, and a run of rejections re-initialises the filter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sextant.world.geometry import Pose2, wrap_angle


@dataclass
class YawFilterConfig:
    """Noise of the IMU and of the marker yaw, and the gate."""

    gyro_noise_radps_per_sqrt_hz: float = 0.0002  # ~0.7 deg/sqrt(h), a MEMS gyro with margin
    gyro_bias_walk_radps_per_sqrt_s: float = 2e-5
    initial_bias_std_radps: float = 0.005
    min_yaw_std_rad: float = math.radians(0.2)
    """Floor of the marker yaw's standard deviation (model errors the pixel noise does not cover)."""
    gate_sigma: float = 3.5
    reinit_after_rejections: int = 8

    def validate(self) -> None:
        for name in (
            "gyro_noise_radps_per_sqrt_hz",
            "initial_bias_std_radps",
            "min_yaw_std_rad",
            "gate_sigma",
        ):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"{name}: must be positive")
        if self.gyro_bias_walk_radps_per_sqrt_s < 0.0:
            raise ValueError("gyro_bias_walk_radps_per_sqrt_s: must be >= 0")
        if self.reinit_after_rejections < 1:
            raise ValueError("reinit_after_rejections: must be >= 1")


class YawEkf:
    """State ``[yaw_rad, bias_radps]``: the marker's heading in the planar camera frame and the gyro bias.

    The marker is fixed, so when the robot turns by ``dθ`` the marker's heading seen from the camera
    turns by ``-dθ``: ``yaw' = yaw - (ω_imu - bias) dt``.
    """

    def __init__(self, config: YawFilterConfig) -> None:
        self.config = config
        self.x = np.zeros(2)
        self.p = np.eye(2)
        self.initialised = False
        self.rejected_in_a_row = 0
        self.accepted = 0
        self.rejected = 0

    @property
    def yaw_rad(self) -> float:
        return float(self.x[0])

    @property
    def yaw_std_rad(self) -> float:
        return math.sqrt(float(self.p[0, 0]))

    def reset(self, yaw_rad: float, yaw_std_rad: float) -> None:
        self.x = np.array([yaw_rad, 0.0])
        self.p = np.diag([yaw_std_rad**2, self.config.initial_bias_std_radps**2])
        self.initialised = True
        self.rejected_in_a_row = 0

    def predict(self, dt_s: float, rate_radps: float) -> None:
        if not self.initialised or dt_s <= 0.0:
            return
        c = self.config
        f = np.array([[1.0, dt_s], [0.0, 1.0]])
        self.x = np.array([float(wrap_angle(self.x[0] - (rate_radps - self.x[1]) * dt_s)), self.x[1]])
        q = np.diag([c.gyro_noise_radps_per_sqrt_hz**2 * dt_s, c.gyro_bias_walk_radps_per_sqrt_s**2 * dt_s])
        self.p = f @ self.p @ f.T + q

    def mahalanobis(self, yaw_rad: float, yaw_std_rad: float) -> float:
        s = float(self.p[0, 0]) + self._r(yaw_std_rad)
        return abs(float(wrap_angle(yaw_rad - self.x[0]))) / math.sqrt(s)

    def update(self, yaw_rad: float, yaw_std_rad: float) -> bool:
        """Fuse one marker yaw; False if it was gated out."""
        if not self.initialised:
            self.reset(yaw_rad, max(yaw_std_rad, self.config.min_yaw_std_rad))
            self.accepted += 1
            return True
        if self.mahalanobis(yaw_rad, yaw_std_rad) > self.config.gate_sigma:
            self.rejected += 1
            self.rejected_in_a_row += 1
            if self.rejected_in_a_row >= self.config.reinit_after_rejections:
                self.reset(yaw_rad, max(yaw_std_rad, self.config.min_yaw_std_rad))  # we were locked wrong
            return False
        r = self._r(yaw_std_rad)
        h = np.array([1.0, 0.0])
        s = float(h @ self.p @ h) + r
        k = self.p @ h / s
        self.x = self.x + k * float(wrap_angle(yaw_rad - self.x[0]))
        self.x[0] = float(wrap_angle(self.x[0]))
        self.p = (np.eye(2) - np.outer(k, h)) @ self.p
        self.rejected_in_a_row = 0
        self.accepted += 1
        return True

    def _r(self, yaw_std_rad: float) -> float:
        return max(yaw_std_rad, self.config.min_yaw_std_rad) ** 2


def robot_in_marker(camera_from_marker: Pose2, base_from_camera: Pose2) -> Pose2:
    """The robot base in the marker's planar frame D: the seed's A'^cam, inverted through the mount."""
    return base_from_camera.compose(camera_from_marker).inverse()


def rebuilt(camera_from_marker: Pose2, fused_yaw_rad: float) -> Pose2:
    """The raw translation with the fused yaw (the seed's reconstruction of the homogeneous matrix)."""
    return Pose2(camera_from_marker.x_m, camera_from_marker.y_m, fused_yaw_rad)


def homogeneous(pose: Pose2) -> np.ndarray:
    """3×3 homogeneous matrix of a planar pose."""
    c, s = math.cos(pose.yaw_rad), math.sin(pose.yaw_rad)
    return np.array([[c, -s, pose.x_m], [s, c, pose.y_m], [0.0, 0.0, 1.0]])


# -- beyond the seed: the robot's planar pose in the marker frame, with odometry --------------------------


@dataclass
class PoseFilterConfig:
    """Noise of the motion model (odometry speed, IMU yaw rate) and of the marker measurement.

    The marker's yaw error is mostly not noise but a bias that depends on where the marker falls on the
    pixel grid and how it is lit (a few hundredths of a pixel at the corners are degrees of yaw at 2 m):
    frames from nearly the same pose share it. So a yaw counts as one independent measurement of
    ``yaw_bias_std_rad`` per ``yaw_decorrelation_m`` that the marker's image has moved (camera travel,
    plus range × turn), and as a fraction of one in between.
    """

    speed_noise_mps_per_sqrt_hz: float = 0.01
    slip_fraction: float = 0.02
    gyro_noise_radps_per_sqrt_hz: float = 0.0005
    gyro_bias_walk_radps_per_sqrt_s: float = 2e-5
    initial_bias_std_radps: float = 0.005
    heading_walk_rad_per_sqrt_s: float = 0.003
    """Forgetting of the heading relative to the marker, beyond the gyro's own noise, so that the near
    views outweigh the far ones of the start. With IPPE's yaw it did not help (the near views carried
    the two-fold ambiguity's bias); with the edge directions' yaw 0.003 rad/√s brought the arrival 1-2 mm
    closer on each of three tuning seeds (101, 103, 104)."""
    range_bias_fraction: float = 0.005
    """Systematic range error of the marker after the edge fit (clipped whites, a few tenths of a %)."""
    lateral_bias_fraction: float = 0.001
    """The marker centre's bearing: a few hundredths of a pixel at 540 px focal length, with margin."""
    yaw_bias_std_rad: float = math.radians(2.0)
    """At ``yaw_bias_range_m``; it grows with the square of the range (the foreshortening that carries
    the yaw shrinks with the range, the corner errors in metres grow with it), floored at
    ``min_yaw_bias_std_rad``."""
    yaw_bias_range_m: float = 2.0
    min_yaw_bias_std_rad: float = math.radians(0.2)
    yaw_decorrelation_m: float = 0.05
    max_yaw_repeats: float = 25.0
    """Cap on how many frames may share one yaw error (a robot standing still)."""
    gate_chi2: float = 16.3  # 3 degrees of freedom, p = 0.001
    reinit_after_rejections: int = 8

    def validate(self) -> None:
        for name in ("speed_noise_mps_per_sqrt_hz", "gyro_noise_radps_per_sqrt_hz", "initial_bias_std_radps"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"{name}: must be positive")
        for name in (
            "range_bias_fraction",
            "lateral_bias_fraction",
            "yaw_bias_std_rad",
            "yaw_decorrelation_m",
            "yaw_bias_range_m",
            "min_yaw_bias_std_rad",
            "gate_chi2",
        ):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"{name}: must be positive")
        if self.max_yaw_repeats < 1.0:
            raise ValueError("max_yaw_repeats: must be >= 1")
        for name in ("slip_fraction", "gyro_bias_walk_radps_per_sqrt_s", "heading_walk_rad_per_sqrt_s"):
            if getattr(self, name) < 0.0:
                raise ValueError(f"{name}: must be >= 0")
        if self.reinit_after_rejections < 1:
            raise ValueError("reinit_after_rejections: must be >= 1")


def marker_seen_from_camera(robot: np.ndarray, mount: Pose2) -> np.ndarray:
    """Measurement function: the marker's planar pose (forward, left, yaw) in the camera, from the robot
    pose ``[x, y, yaw]`` in the marker frame."""
    c = Pose2(float(robot[0]), float(robot[1]), float(robot[2])).compose(mount).inverse()
    return np.array([c.x_m, c.y_m, c.yaw_rad])


class PoseEkf:
    """State ``[x_m, y_m, yaw_rad, bias_radps]``: the robot base in the marker frame D and the gyro bias.

    Predicted with the wheel speed and the IMU yaw rate; updated with the marker's full planar pose in
    the camera. The marker's translation is precise and its yaw is not: the heading relative to the
    marker's normal (and with it the lateral offset at range) comes only from the marker's yaw, so the
    filter averages yaws over the approach, each weighted by how far the view has changed since the
    last (:class:`PoseFilterConfig`), with the gyro carrying the heading between them.
    """

    def __init__(self, config: PoseFilterConfig, mount: Pose2) -> None:
        self.config = config
        self.mount = mount
        self.x = np.zeros(4)
        self.p = np.eye(4)
        self.initialised = False
        self.rejected_in_a_row = 0
        self.accepted = 0
        self.rejected = 0
        self._last_fused: Pose2 | None = None

    @property
    def pose(self) -> Pose2:
        return Pose2(float(self.x[0]), float(self.x[1]), float(self.x[2]))

    def reset(self, camera_from_marker: Pose2, cov: np.ndarray) -> None:
        robot = robot_in_marker(camera_from_marker, self.mount)
        self.x = np.array([robot.x_m, robot.y_m, robot.yaw_rad, 0.0])
        j = _numeric_jacobian(lambda s: marker_seen_from_camera(s, self.mount), self.x[:3])
        j_inv = np.linalg.inv(j)
        self.p = np.zeros((4, 4))
        self.p[:3, :3] = j_inv @ cov @ j_inv.T
        self.p[3, 3] = self.config.initial_bias_std_radps**2
        self.initialised = True
        self.rejected_in_a_row = 0
        self._last_fused = self.pose

    def set_gyro_bias(self, bias_radps: float, std_radps: float) -> None:
        """The gyro's bias as measured standing still (the mean rate while the wheels did not move)."""
        self.x[3] = bias_radps
        self.p[3, :] = 0.0
        self.p[:, 3] = 0.0
        self.p[3, 3] = std_radps**2

    def predict(self, dt_s: float, speed_mps: float, rate_radps: float) -> None:
        if not self.initialised or dt_s <= 0.0:
            return
        c = self.config
        x, y, th, b = self.x
        mid = th + 0.5 * (rate_radps - b) * dt_s
        self.x = np.array(
            [
                x + speed_mps * dt_s * math.cos(mid),
                y + speed_mps * dt_s * math.sin(mid),
                float(wrap_angle(th + (rate_radps - b) * dt_s)),
                b,
            ]
        )
        f = np.eye(4)
        f[0, 2] = -speed_mps * dt_s * math.sin(mid)
        f[1, 2] = speed_mps * dt_s * math.cos(mid)
        f[2, 3] = -dt_s
        g = np.array([[math.cos(mid) * dt_s, 0.0], [math.sin(mid) * dt_s, 0.0], [0.0, dt_s], [0.0, 0.0]])
        speed_var = c.speed_noise_mps_per_sqrt_hz**2 / dt_s + (c.slip_fraction * speed_mps) ** 2
        rate_var = c.gyro_noise_radps_per_sqrt_hz**2 / dt_s
        q = g @ np.diag([speed_var, rate_var]) @ g.T
        q[2, 2] += c.heading_walk_rad_per_sqrt_s**2 * dt_s
        q[3, 3] = c.gyro_bias_walk_radps_per_sqrt_s**2 * dt_s
        self.p = f @ self.p @ f.T + q

    def innovation(self, z: Pose2, cov: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        h = _numeric_jacobian(lambda s: marker_seen_from_camera(s, self.mount), self.x[:3])
        h = np.hstack([h, np.zeros((3, 1))])
        predicted = marker_seen_from_camera(self.x[:3], self.mount)
        nu = np.array([z.x_m, z.y_m, z.yaw_rad]) - predicted
        nu[2] = float(wrap_angle(nu[2]))
        s = h @ self.p @ h.T + self.measurement_cov(cov, z.x_m)
        return nu, h, s

    def mahalanobis2(self, z: Pose2, cov: np.ndarray) -> float:
        nu, _, s = self.innovation(z, cov)
        return float(nu @ np.linalg.solve(s, nu))

    def update(self, z: Pose2, cov: np.ndarray) -> bool:
        """Fuse one marker pose in the camera (with its 3×3 covariance); False if gated out."""
        if not self.initialised:
            self.reset(z, self.measurement_cov(cov, z.x_m, repeats=1.0))
            self.accepted += 1
            return True
        nu, h, s = self.innovation(z, cov)
        if float(nu @ np.linalg.solve(s, nu)) > self.config.gate_chi2:
            self.rejected += 1
            self.rejected_in_a_row += 1
            if self.rejected_in_a_row >= self.config.reinit_after_rejections:
                self.reset(z, self.measurement_cov(cov, z.x_m, repeats=1.0))
            return False
        r = self.measurement_cov(cov, z.x_m)
        k = self.p @ h.T @ np.linalg.inv(s)
        self.x = self.x + k @ nu
        self.x[2] = float(wrap_angle(self.x[2]))
        i_kh = np.eye(4) - k @ h
        self.p = i_kh @ self.p @ i_kh.T + k @ r @ k.T  # Joseph form
        self.rejected_in_a_row = 0
        self.accepted += 1
        self._last_fused = self.pose
        return True

    def measurement_cov(self, cov: np.ndarray, range_m: float, repeats: float | None = None) -> np.ndarray:
        """The marker's covariance with the floors of its biases; the yaw's inflated by how many frames
        share its error since the last fused one (``repeats``, from the motion, unless given)."""
        c = self.config
        range_m = max(range_m, 0.1)
        if repeats is None:
            repeats = self._yaw_repeats(range_m)
        floor = [
            (c.range_bias_fraction * range_m) ** 2,
            (c.lateral_bias_fraction * range_m) ** 2,
            self.yaw_bias_std_rad(range_m) ** 2 * repeats,
        ]
        return cov + np.diag(floor)

    def yaw_bias_std_rad(self, range_m: float) -> float:
        c = self.config
        return max(c.yaw_bias_std_rad * (range_m / c.yaw_bias_range_m) ** 2, c.min_yaw_bias_std_rad)

    def _yaw_repeats(self, range_m: float) -> float:
        c = self.config
        if self._last_fused is None:
            return 1.0
        now, last = self.pose.compose(self.mount), self._last_fused.compose(self.mount)
        moved_m = math.hypot(now.x_m - last.x_m, now.y_m - last.y_m)
        moved_m += range_m * abs(float(wrap_angle(now.yaw_rad - last.yaw_rad)))
        return float(np.clip(c.yaw_decorrelation_m / max(moved_m, 1e-6), 1.0, c.max_yaw_repeats))


def _numeric_jacobian(fn, x: np.ndarray, step: float = 1e-6) -> np.ndarray:
    y0 = fn(x)
    j = np.zeros((y0.size, x.size))
    for i in range(x.size):
        dx = np.zeros_like(x)
        dx[i] = step
        dy = fn(x + dx) - y0
        dy[2] = float(wrap_angle(dy[2]))
        j[:, i] = dy / step
    return j
