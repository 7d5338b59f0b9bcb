"""Dead reckoning of the outdoor robot: gyrodometry and the plain Kalman fusion it is compared with.

The robot (``001_…`` §2, §3.1) has incremental encoders on its two *passive* front wheels and a
fibre-optic gyro. Both estimators turn one odometry interval (two wheel-distance increments, the
steering angle, the gyro's heading change) into a body-frame step of the rear axle centre:

- ``Gyrodometry`` compares the encoders' heading change with the gyro's. Where they disagree by more
  than the encoders' noise allows, one wheel slipped (the seed found it is never both); a slipping
  passive wheel reads *short*, so the sign of the disagreement names it, and the step is computed
  from the gyro's heading change and the other wheel's distance. The heading change is always the
  gyro's: the encoders' differential scale error alone turns a heading by degrees per 100 m.
- ``KalmanOdometry`` is the seed's baseline: the encoders' heading change and the gyro's fused by
  their variances, the distance the mean of both wheels, with no notion of slip.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sextant.world.geometry import wrap_angle

LEFT, RIGHT = 0, 1


@dataclass(frozen=True)
class WheelGeometry:
    """Nominal geometry of the Ackermann base (``AckermannConfig``'s values)."""

    wheelbase_m: float = 1.1
    front_track_m: float = 0.65

    def __post_init__(self) -> None:
        if self.wheelbase_m <= 0 or self.front_track_m <= 0:
            raise ValueError("WheelGeometry: wheelbase_m and front_track_m must be positive")


@dataclass(frozen=True)
class OdometryNoise:
    """Noise of one interval's increments; the slip threshold is ``slip_sigmas`` times their spread."""

    wheel_sigma_per_sqrt_m: float = 0.002
    wheel_sigma_floor_m: float = 0.0003  # encoder quantisation (~4240 ticks/m) and timing
    wheel_scale_sigma: float = 0.002  # per-wheel calibration residual
    gyro_sigma_per_sqrt_s: float = 2e-5  # angle random walk of a DSP-3000 class FOG, rad/sqrt(s)
    gyro_sigma_floor_rad: float = 1e-5
    # Low on purpose: a false alarm only drops one wheel for an interval, a missed slip costs distance.
    slip_sigmas: float = 2.5

    def __post_init__(self) -> None:
        for name in ("wheel_sigma_per_sqrt_m", "wheel_sigma_floor_m", "gyro_sigma_floor_rad", "slip_sigmas"):
            if getattr(self, name) <= 0:
                raise ValueError(f"OdometryNoise.{name} must be positive")
        if self.wheel_scale_sigma < 0 or self.gyro_sigma_per_sqrt_s < 0:
            raise ValueError("OdometryNoise: wheel_scale_sigma and gyro_sigma_per_sqrt_s must be >= 0")

    def wheel_sigma_m(self, distance_m: float) -> float:
        d = abs(distance_m)
        return (
            self.wheel_sigma_per_sqrt_m * math.sqrt(d) + self.wheel_sigma_floor_m + self.wheel_scale_sigma * d
        )

    def gyro_sigma_rad(self, dt_s: float) -> float:
        return self.gyro_sigma_per_sqrt_s * math.sqrt(max(dt_s, 0.0)) + self.gyro_sigma_floor_rad


@dataclass(frozen=True)
class Increment:
    """One interval's raw increments: front wheel distances, measured steering, gyro heading change."""

    left_m: float
    right_m: float
    steering_rad: float
    gyro_dyaw_rad: float
    dt_s: float


@dataclass(frozen=True)
class Step:
    """A body-frame step of the rear axle centre with its diagonal variance (along, across, yaw)."""

    ds_m: float
    dyaw_rad: float
    variance: tuple[float, float, float]
    slipping_wheel: int = -1  # LEFT, RIGHT or -1

    def delta(self) -> np.ndarray:
        """(dx, dy, dyaw) in the frame of the pose at the start of the step (mid-heading arc)."""
        half = 0.5 * self.dyaw_rad
        return np.array([self.ds_m * math.cos(half), self.ds_m * math.sin(half), self.dyaw_rad])


def front_wheel_angles(steering_rad: float, geometry: WheelGeometry) -> tuple[float, float]:
    """(left, right) wheel angles of ideal Ackermann geometry for a centre steering angle."""
    t = math.tan(steering_rad)
    half = 0.5 * geometry.front_track_m
    base = geometry.wheelbase_m
    return math.atan(base * t / (base - half * t)), math.atan(base * t / (base + half * t))


def forward_components(inc: Increment, geometry: WheelGeometry) -> tuple[float, float]:
    """Each front wheel's travel projected on the body's forward axis."""
    left_rad, right_rad = front_wheel_angles(inc.steering_rad, geometry)
    return inc.left_m * math.cos(left_rad), inc.right_m * math.cos(right_rad)


def encoder_dyaw_rad(inc: Increment, geometry: WheelGeometry) -> float:
    fwd_l, fwd_r = forward_components(inc, geometry)
    return (fwd_r - fwd_l) / geometry.front_track_m


class Gyrodometry:
    """Slip-aware fusion of the passive front wheels and the gyro (``001_…`` §3.1)."""

    def __init__(self, geometry: WheelGeometry | None = None, noise: OdometryNoise | None = None) -> None:
        self.geometry = geometry or WheelGeometry()
        self.noise = noise or OdometryNoise()
        self.slip_intervals = 0

    def disagreement_rad(self, inc: Increment) -> float:
        """Encoder heading change minus gyro heading change: positive means the left wheel read short."""
        return float(wrap_angle(encoder_dyaw_rad(inc, self.geometry) - inc.gyro_dyaw_rad))

    def threshold_rad(self, inc: Increment) -> float:
        n = self.noise
        wheels = math.hypot(n.wheel_sigma_m(inc.left_m), n.wheel_sigma_m(inc.right_m))
        return n.slip_sigmas * math.hypot(wheels / self.geometry.front_track_m, n.gyro_sigma_rad(inc.dt_s))

    def slipping_wheel(self, inc: Increment) -> int:
        """LEFT or RIGHT if the wheels and the gyro disagree beyond the noise, else -1."""
        diff = self.disagreement_rad(inc)
        if abs(diff) <= self.threshold_rad(inc):
            return -1
        return LEFT if diff > 0 else RIGHT

    def step(self, inc: Increment) -> Step:
        fwd_l, fwd_r = forward_components(inc, self.geometry)
        half = 0.5 * self.geometry.front_track_m
        wheel = self.slipping_wheel(inc)
        dyaw = inc.gyro_dyaw_rad
        if wheel == LEFT:
            ds, var_ds = fwd_r - half * dyaw, self.noise.wheel_sigma_m(inc.right_m) ** 2
        elif wheel == RIGHT:
            ds, var_ds = fwd_l + half * dyaw, self.noise.wheel_sigma_m(inc.left_m) ** 2
        else:
            ds = 0.5 * (fwd_l + fwd_r)
            var_ds = 0.25 * (
                self.noise.wheel_sigma_m(inc.left_m) ** 2 + self.noise.wheel_sigma_m(inc.right_m) ** 2
            )
        self.slip_intervals += wheel >= 0
        var_yaw = self.noise.gyro_sigma_rad(inc.dt_s) ** 2
        return Step(ds, dyaw, (var_ds, var_ds * 0.25 * dyaw**2 + 1e-10, var_yaw), wheel)


class KalmanOdometry:
    """The baseline: encoder and gyro heading changes fused by their variances, mean wheel distance."""

    def __init__(self, geometry: WheelGeometry | None = None, noise: OdometryNoise | None = None) -> None:
        self.geometry = geometry or WheelGeometry()
        self.noise = noise or OdometryNoise()

    def step(self, inc: Increment) -> Step:
        fwd_l, fwd_r = forward_components(inc, self.geometry)
        n = self.noise
        var_l, var_r = n.wheel_sigma_m(inc.left_m) ** 2, n.wheel_sigma_m(inc.right_m) ** 2
        var_enc = (var_l + var_r) / self.geometry.front_track_m**2
        var_gyro = n.gyro_sigma_rad(inc.dt_s) ** 2
        enc = (fwd_r - fwd_l) / self.geometry.front_track_m
        gain = var_enc / (var_enc + var_gyro)  # the Kalman update of the heading increment
        dyaw = enc + gain * float(wrap_angle(inc.gyro_dyaw_rad - enc))
        var_ds = 0.25 * (var_l + var_r)
        return Step(0.5 * (fwd_l + fwd_r), dyaw, (var_ds, 1e-10, (1.0 - gain) * var_enc))


def compose(pose: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """World pose (x, y, yaw) after a body-frame delta."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return np.array(
        [
            pose[0] + c * delta[0] - s * delta[1],
            pose[1] + s * delta[0] + c * delta[1],
            wrap_angle(pose[2] + delta[2]),
        ]
    )


class IncrementBuilder:
    """Pairs each wheel-odometry message with the gyro's integrated angle at (or just before) its stamp."""

    def __init__(self) -> None:
        self._gyro_angle_rad: float | None = None
        self._last: tuple[float, float, float, int] | None = None  # left, right, gyro angle, stamp

    def gyro(self, angle_rad: float, valid: bool = True) -> None:
        if valid:
            self._gyro_angle_rad = angle_rad

    def odometry(self, wheel_distance_m: list[float], steering_rad: float, stamp_ns: int) -> Increment | None:
        """The increment since the previous odometry message (None for the first or without gyro)."""
        if self._gyro_angle_rad is None or len(wheel_distance_m) != 2:
            return None
        left, right = float(wheel_distance_m[0]), float(wheel_distance_m[1])
        last, self._last = self._last, (left, right, self._gyro_angle_rad, stamp_ns)
        if last is None:
            return None
        dt_s = (stamp_ns - last[3]) * 1e-9
        return Increment(left - last[0], right - last[1], steering_rad, self._gyro_angle_rad - last[2], dt_s)


class PoseTrail:
    """Dead-reckoned poses with their stamps over the last ``horizon_ns``: where the robot was (in the
    odometry's own frame, which is all that motion compensation needs) at any recent instant."""

    def __init__(self, horizon_ns: int = 2_000_000_000) -> None:
        self.horizon_ns = horizon_ns
        self._stamps: list[int] = []
        self._poses: list[np.ndarray] = []
        self._yaw_unwrapped = 0.0

    def append(self, stamp_ns: int, pose: np.ndarray) -> None:
        if self._stamps and stamp_ns <= self._stamps[-1]:
            return  # out of order or repeated: the trail only moves forward
        if self._poses:
            self._yaw_unwrapped += float(wrap_angle(pose[2] - self._poses[-1][2]))
        else:
            self._yaw_unwrapped = float(pose[2])
        self._stamps.append(int(stamp_ns))
        self._poses.append(np.array([pose[0], pose[1], self._yaw_unwrapped]))
        while self._stamps[-1] - self._stamps[0] > self.horizon_ns:
            del self._stamps[0], self._poses[0]

    @property
    def latest_ns(self) -> int | None:
        return self._stamps[-1] if self._stamps else None

    def at(self, stamps_ns: np.ndarray) -> np.ndarray:
        """(N, 3) poses at the stamps, interpolated (held at the ends of the trail)."""
        if not self._stamps:
            raise ValueError("PoseTrail.at: no poses yet")
        t = np.asarray(self._stamps, np.int64)
        q = (np.asarray(stamps_ns, np.int64) - t[-1]).astype(float)
        ts = (t - t[-1]).astype(float)
        xyz = np.asarray(self._poses)
        return np.column_stack([np.interp(q, ts, xyz[:, i]) for i in range(3)])


class DeadReckoning:
    """Integrates the steps of one of the estimators above from a start pose."""

    def __init__(self, estimator: Gyrodometry | KalmanOdometry, start: np.ndarray) -> None:
        self.estimator = estimator
        self.pose = np.asarray(start, float).copy()

    def update(self, inc: Increment) -> np.ndarray:
        self.pose = compose(self.pose, self.estimator.step(inc).delta())
        return self.pose
