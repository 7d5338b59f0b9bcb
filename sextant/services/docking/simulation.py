"""Simulated dockings: the docking core in the lock-step runner against the simulated robot and camera.

The robot (a differential drive), its MEMS IMU (100 Hz), wheel odometry (20 Hz) and the docking
camera (25 FPS JPEG) produce exactly what the drivers publish; the core's ``cmd_vel`` drives the robot.
Only this evaluator reads the truth. The world frame is the camera model's default scene (marker at
the origin facing -x), so the marker's planar frame D is the world turned by pi.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field

import cv2
import numpy as np

from sextant.drivers.sim.camera import (
    CameraIntrinsics,
    DockingCamera,
    DockingSceneConfig,
    ImagingConfig,
    MarkerConfig,
    lighting_for_lux,
)
from sextant.drivers.sim.inertial import ImuConfig, MemsImu
from sextant.drivers.sim.kinematics import DiffDrive, DiffDriveConfig
from sextant.schemas import CameraFrame, Header, VelocityCommand
from sextant.services.bus.lockstep import LockstepRunner
from sextant.services.docking.core import DockingConfig, DockingCore, Phase
from sextant.world.geometry import Pose2, wrap_angle

STEP_NS = 10_000_000  # 100 Hz simulation and IMU
ODOM_EVERY = 5  # 20 Hz
CAMERA_EVERY = 4  # 25 FPS
ROBOT = "r1"

# The seed's robot is a custom differential drive clamped at 0.625 m/s; accelerations are assumed.
DOCKING_ROBOT = DiffDriveConfig(
    track_m=0.45, max_linear_mps=0.7, max_angular_radps=1.5, linear_accel_mps2=0.5, angular_accel_radps2=3.0
)


@dataclass(frozen=True)
class Scenario:
    """One docking: start in the marker frame (lateral offset from the line, yaw off the line) and light."""

    lateral_m: float = 0.0
    yaw_rad: float = 0.0
    start_distance_m: float = 2.2
    """Base origin to marker plane at the start: the camera is then 2 m from the marker (the seed)."""
    lux: float = 30.0
    seed: int = 1000
    material: str = "wrba"
    margin_m: float = 0.03
    occlude_after_s: float | None = None
    """From this time on a passer-by hides the marker."""
    imaging: ImagingConfig = field(default_factory=ImagingConfig)
    extra_s: float = 3.0


@dataclass
class RunResult:
    scenario: Scenario
    outcome: str
    duration_s: float
    along_mm: float
    lateral_mm: float
    yaw_deg: float
    core: DockingCore
    truth: list[tuple[int, Pose2]]

    @property
    def success(self) -> bool:
        ok = self.outcome == "arrived" and self.duration_s <= 20.0
        return ok and abs(self.along_mm) <= 50 and abs(self.lateral_mm) <= 50 and abs(self.yaw_deg) <= 6


def start_pose_world(s: Scenario, config: DockingConfig) -> Pose2:
    """The start pose in the world, from the scenario's offsets in the marker frame D."""
    in_d = Pose2(s.start_distance_m, config.control.line_offset_m + s.lateral_m, math.pi + s.yaw_rad)
    return d_to_world(in_d)


def d_to_world(p: Pose2) -> Pose2:
    return Pose2(-p.x_m, -p.y_m, float(wrap_angle(p.yaw_rad + math.pi)))


def world_to_d(p: Pose2) -> Pose2:
    return d_to_world(p)  # a half turn is its own inverse


class _World:
    """The simulated robot, IMU and camera for one scenario."""

    def __init__(self, s: Scenario, config: DockingConfig, intrinsics: CameraIntrinsics) -> None:
        rng = np.random.default_rng(s.seed)
        streams = rng.spawn(3)
        self.scenario = s
        marker = MarkerConfig(material=s.material, margin_m=s.margin_m)
        self.camera = DockingCamera(
            DockingSceneConfig(marker=marker),
            streams[0],
            intrinsics,
            s.imaging,
            lighting=lighting_for_lux(s.lux),
        )
        self.drive = DiffDrive(DOCKING_ROBOT, streams[1], start_pose_world(s, config), robot=ROBOT)
        self.imu = MemsImu(ImuConfig(), streams[2], ROBOT)
        self.pending_cmd: VelocityCommand | None = None
        self.truth: list[tuple[int, Pose2]] = []

    def messages(self, steps: int) -> Iterator[tuple[str, object]]:
        for k in range(1, steps + 1):
            truth = self.drive.step(STEP_NS * 1e-9, self.pending_cmd)
            self.pending_cmd = None
            stamp = truth.stamp_ns
            self.truth.append((stamp, truth.pose))
            yield f"sx/{ROBOT}/imu", self.imu.measure(STEP_NS * 1e-9, truth)
            if k % ODOM_EVERY == 0:
                yield f"sx/{ROBOT}/odom", self.drive.measure()
            if k % CAMERA_EVERY == 0:
                yield (
                    f"sx/{ROBOT}/camera",
                    self.frame(stamp, truth.pose, truth.linear_mps, truth.angular_radps),
                )

    def frame(self, stamp: int, pose: Pose2, v: float, w: float) -> CameraFrame:
        s = self.scenario
        if s.occlude_after_s is None or stamp < s.occlude_after_s * 1e9:
            return self.camera.measure(stamp, pose, v, w)
        image = self.camera.render(pose, v, w)
        outer = self.camera.scene.marker.outer_size_m * 0.75
        corners = np.array(
            [[-outer, outer, 0, 1], [outer, outer, 0, 1], [outer, -outer, 0, 1], [-outer, -outer, 0, 1]]
        )
        cam = (self.camera.camera_from_marker(pose) @ corners.T).T[:, :3]
        if np.all(cam[:, 2] > 0.05):
            px = self.camera.intrinsics.project(cam).astype(np.int32)
            cv2.fillConvexPoly(image, px, 90)  # a sleeve in front of the marker
        _, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, s.imaging.jpeg_quality])
        return CameraFrame(
            header=Header(stamp_ns=stamp, frame_id="camera"),
            encoding="jpeg",
            data=jpeg.tobytes(),
            width=640,
            height=480,
        )


def run_docking(s: Scenario, config: DockingConfig, intrinsics: CameraIntrinsics | None = None) -> RunResult:
    """Dock once; the arrival error is the truth after the robot has come to rest."""
    intrinsics = intrinsics or CameraIntrinsics()
    world = _World(s, config, intrinsics)
    core = DockingCore(ROBOT, config, intrinsics)
    steps = int((config.max_duration_s + config.backoff_s + s.extra_s) * 1e9 / STEP_NS)
    rest_steps = 0
    for key, msg in LockstepRunner([core]).run(world.messages(steps)):
        if key.endswith("/cmd_vel"):
            world.pending_cmd = msg  # type: ignore[assignment]
        if key.endswith("/camera_exposure"):
            world.camera.set_exposure(msg.exposure_s, msg.gain)  # type: ignore[attr-defined]
        if core.phase in (Phase.DONE, Phase.FAILED):
            rest_steps += 1 if key.endswith("/cmd_vel") or rest_steps else 0
        if (
            rest_steps
            and abs(world.drive.truth.linear_mps) < 1e-4
            and abs(world.drive.truth.angular_radps) < 1e-4
        ):
            break
    return _result(s, config, core, world)


def _result(s: Scenario, config: DockingConfig, core: DockingCore, world: _World) -> RunResult:
    final = world_to_d(world.drive.pose)
    c = config.control
    summary = core.result or {"outcome": "not_started", "duration_s": math.nan}
    return RunResult(
        scenario=s,
        outcome=str(summary["outcome"]),
        duration_s=float(summary["duration_s"]),
        along_mm=(final.x_m - c.goal_distance_m) * 1e3,
        lateral_mm=(final.y_m - c.line_offset_m) * 1e3,
        yaw_deg=math.degrees(float(wrap_angle(final.yaw_rad - math.pi))),
        core=core,
        truth=world.truth,
    )
