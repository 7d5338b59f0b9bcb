"""The docking core: camera frames, IMU and odometry in; ``cmd_vel``, a result record and alerts out.

Pure (no I/O after construction, no clock reads; time from ``header.stamp_ns``), so it runs the same
under the bus shell and the lock-step runner. A docking starts with the first frame that shows the
marker (the hand-over from laser navigation); it checks the hand-over window, drives the Pure Pursuit +
PI controller onto the guide line, and ends with:

* ``mission`` record (``MissionStatus``, ``mission_id`` ``"docking"``): ``DONE`` on arrival or ``FAILED``
  with the reason; its ``message`` is JSON with the estimated arrival pose and the docking time. We chose
  ``MissionStatus`` over a marker ``Detection``: the result is the state of a task, not a thing found.
* ``alert`` record on every abort (marker lost, time up, outside the hand-over window), after which the
  robot backs off for ``backoff_s`` and stops.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from enum import Enum

import cv2
import numpy as np
from google.protobuf.message import Message

from sextant.drivers.sim.camera import CameraIntrinsics
from sextant.schemas import Alert, CameraFrame, Header, Imu, MissionStatus, VelocityCommand, WheelOdometry
from sextant.schemas.control_pb2 import CameraExposure
from sextant.schemas.records_pb2 import MISSION_STATE_DONE, MISSION_STATE_FAILED, SEVERITY_ERROR
from sextant.services.bus.core import Output
from sextant.services.docking.acb import ControlConfig, PurePursuitPi
from sextant.services.docking.amel import (
    PoseEkf,
    PoseFilterConfig,
    YawEkf,
    YawFilterConfig,
    rebuilt,
    robot_in_marker,
)
from sextant.services.docking.exposure import ExposureConfig, MarkerExposure
from sextant.services.docking.markers import (
    MarkerDetectorConfig,
    MarkerObservation,
    MarkerPoseEstimator,
    PlanarPose,
)
from sextant.world.geometry import Pose2, wrap_angle

NS_PER_S = 1_000_000_000
FUSIONS = ("pose", "amel", "raw")


@dataclass
class MountConfig:
    """The camera's optical centre on the robot base, in the plane (base x forward, y left)."""

    x_m: float = 0.20
    y_m: float = 0.05
    yaw_rad: float = 0.0

    def base_from_camera(self) -> Pose2:
        return Pose2(self.x_m, self.y_m, self.yaw_rad)


@dataclass
class DockingConfig:
    """The ``[docking]`` table."""

    calibration_file: str = ""
    """Intrinsics JSON (``sextant calibrate``); empty: the simulated C930's nominal intrinsics."""
    fusion: str = "pose"
    """``pose``: the robot's planar pose filtered with odometry, IMU and the full marker pose (Sextant);
    ``amel``: marker yaw fused with the IMU yaw rate, transforms rebuilt (the seed's AMEL, gated);
    ``raw``: the raw marker pose (the seed's baseline)."""
    marker: MarkerDetectorConfig = field(default_factory=MarkerDetectorConfig)
    yaw_filter: YawFilterConfig = field(default_factory=YawFilterConfig)
    pose_filter: PoseFilterConfig = field(default_factory=PoseFilterConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    exposure: ExposureConfig = field(default_factory=ExposureConfig)
    mount: MountConfig = field(default_factory=MountConfig)
    max_duration_s: float = 20.0
    marker_lost_timeout_s: float = 0.5
    backoff_mps: float = 0.15
    backoff_s: float = 1.0
    handover_lateral_m: float = 0.30
    handover_yaw_deg: float = 20.0
    """Hand-over window as estimated: the seed's ±100 mm / ±10° plus the marker's yaw bias at 2 m
    (a few degrees, i.e. up to ~200 mm of apparent lateral offset)."""
    handover_frames: int = 25
    """Frames fused, standing still, before the hand-over check and the first move; meanwhile the
    mean IMU rate measures the gyro's bias."""

    def validate(self) -> None:
        if self.fusion not in FUSIONS:
            raise ValueError(f"fusion: one of {', '.join(FUSIONS)}")
        for name in ("max_duration_s", "marker_lost_timeout_s", "handover_lateral_m", "handover_yaw_deg"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"{name}: must be positive")
        if self.backoff_mps < 0.0 or self.backoff_s < 0.0:
            raise ValueError("backoff_mps and backoff_s: must be >= 0")
        if self.handover_frames < 1:
            raise ValueError("handover_frames: must be >= 1")
        self.marker.validate()
        self.yaw_filter.validate()
        self.pose_filter.validate()
        self.control.validate()
        self.exposure.validate()

    def intrinsics(self) -> CameraIntrinsics:
        return (
            CameraIntrinsics.load_json(self.calibration_file) if self.calibration_file else CameraIntrinsics()
        )


class Phase(Enum):
    IDLE = "idle"
    ACQUIRING = "acquiring"
    DOCKING = "docking"
    BACKING_OFF = "backing_off"
    DONE = "done"
    FAILED = "failed"


@dataclass(frozen=True)
class FrameTrace:
    """What the core made of one frame, for plots (raw vs fused) and tests."""

    stamp_ns: int
    seen: bool
    raw_camera_from_marker: Pose2 | None
    fused_camera_from_marker: Pose2 | None
    robot_in_marker: Pose2 | None
    linear_mps: float
    angular_radps: float
    phase: str


class DockingCore:
    """One robot's docking, from camera frames, IMU and odometry."""

    def __init__(self, robot: str, config: DockingConfig, intrinsics: CameraIntrinsics | None = None) -> None:
        config.validate()
        self.robot = robot
        self.config = config
        self.estimator = MarkerPoseEstimator(config.marker, intrinsics or config.intrinsics())
        self._mount = config.mount.base_from_camera()
        self.ekf = YawEkf(config.yaw_filter)
        self.pose_ekf = PoseEkf(config.pose_filter, self._mount)
        self.controller = PurePursuitPi(config.control)
        self.exposure = MarkerExposure(config.exposure)
        self.phase = Phase.IDLE
        self.trace: list[FrameTrace] = []
        self.result: dict | None = None
        self._ekf_stamp_ns: int | None = None
        self._rate_radps = 0.0
        self._linear_mps = 0.0
        self._odom_angular_radps = 0.0
        self._still_rates: list[float] = []
        self._robot: Pose2 | None = None
        self._robot_stamp_ns = 0
        self._start_ns = 0
        self._last_seen_ns = 0
        self._last_frame_ns: int | None = None
        self._backoff_until_ns = 0
        self._frames_seen = 0

    def inputs(self) -> dict[str, type[Message]]:
        base = f"sx/{self.robot}"
        return {f"{base}/camera": CameraFrame, f"{base}/imu": Imu, f"{base}/odom": WheelOdometry}

    def handle(self, key: str, msg: Message) -> list[Output]:
        if isinstance(msg, Imu):
            return self._on_imu(msg)
        if isinstance(msg, WheelOdometry):
            self._linear_mps = float(msg.linear_mps)
            self._odom_angular_radps = float(msg.angular_radps)
            return []
        if isinstance(msg, CameraFrame):
            return self._on_frame(msg)
        return []

    # -- inputs ---------------------------------------------------------------------------------------

    def _on_imu(self, msg: Imu) -> list[Output]:
        stamp = int(msg.header.stamp_ns)
        self._predict_to(stamp)
        self._rate_radps = float(msg.angular_velocity_z_radps)
        wheels_still = self._linear_mps == 0.0 and self._odom_angular_radps == 0.0
        if self.phase in (Phase.IDLE, Phase.ACQUIRING) and wheels_still:
            self._still_rates.append(self._rate_radps)
        if self.phase == Phase.BACKING_OFF and stamp >= self._backoff_until_ns:
            self.phase = Phase.FAILED
            return self._record_trace(stamp, None, None, [self._cmd(stamp, 0.0, 0.0)])
        active = self.phase in (Phase.DOCKING, Phase.ACQUIRING) and self._last_frame_ns is not None
        if active and stamp - (self._last_frame_ns or 0) > self.config.marker_lost_timeout_s * NS_PER_S:
            return self._abort(stamp, "docking.camera_silent", "no camera frame")
        return []

    def _on_frame(self, msg: CameraFrame) -> list[Output]:
        stamp = int(msg.header.stamp_ns)
        self._last_frame_ns = stamp
        self._predict_to(stamp)
        if self.phase in (Phase.DONE, Phase.FAILED):
            return []
        if self.phase == Phase.BACKING_OFF:
            return self._backing_off(stamp)
        image = cv2.imdecode(np.frombuffer(msg.data, np.uint8), cv2.IMREAD_GRAYSCALE)
        obs = self._observe(image)
        exposure = self._meter(image, obs, msg, stamp)
        if obs is None and self.phase == Phase.IDLE:
            return exposure
        if self.phase == Phase.IDLE:
            self.phase, self._start_ns = Phase.ACQUIRING, stamp
        raw, fused = self._fuse(obs, stamp)
        return exposure + self._control(stamp, raw, fused)

    # -- estimation -----------------------------------------------------------------------------------

    def _predict_to(self, stamp_ns: int) -> None:
        if self._ekf_stamp_ns is not None and stamp_ns > self._ekf_stamp_ns:
            dt = (stamp_ns - self._ekf_stamp_ns) / NS_PER_S
            self.ekf.predict(dt, self._rate_radps)
            self.pose_ekf.predict(dt, self._linear_mps, self._rate_radps)
        self._ekf_stamp_ns = max(stamp_ns, self._ekf_stamp_ns or stamp_ns)

    def _observe(self, image: np.ndarray | None) -> MarkerObservation | None:
        if image is None:
            return None
        found = self.estimator.track(image)
        return found[0] if found else None

    def _meter(
        self, image: np.ndarray | None, obs: MarkerObservation | None, msg: CameraFrame, stamp: int
    ) -> list[Output]:
        """The exposure metered on the marker (:mod:`.exposure`), when it should change."""
        if image is None or obs is None:
            return []
        wanted = self.exposure.next_exposure(image, obs.corners_px, msg.exposure_s, msg.gain)
        if wanted is None:
            return []
        return [
            Output(
                "camera_exposure",
                CameraExposure(header=self._header(stamp), exposure_s=wanted[0], gain=wanted[1]),
            )
        ]

    def _fuse(self, obs: MarkerObservation | None, stamp_ns: int) -> tuple[Pose2 | None, Pose2 | None]:
        """Raw and fused marker pose in the camera; updates the robot pose in the marker frame."""
        if obs is None:
            self._dead_reckon(stamp_ns)
            return None, None
        fusion = self.config.fusion
        pose = self._pick_solution(obs) if fusion != "raw" else obs.pose
        raw = fused = pose.camera_from_marker
        if fusion == "amel":
            self.ekf.update(raw.yaw_rad, pose.yaw_std_rad)
            fused = rebuilt(raw, self.ekf.yaw_rad)
        robot = robot_in_marker(fused, self._mount)
        if fusion == "pose":
            self.pose_ekf.update(raw, pose.planar_cov)
            robot = self.pose_ekf.pose
            fused = robot.compose(self._mount).inverse()
        self._last_seen_ns = stamp_ns
        self._frames_seen += 1
        self._robot, self._robot_stamp_ns = robot, stamp_ns
        return raw, fused

    def _pick_solution(self, obs: MarkerObservation) -> PlanarPose:
        """IPPE's two solutions: the one the filter predicts, unless it reprojects clearly worse."""
        alt = obs.alternative
        if alt is None or alt.reprojection_px > 1.5 * obs.pose.reprojection_px + 0.05:
            return obs.pose  # the geometry tells them apart: trust it over the prediction
        if self.config.fusion == "pose" and self.pose_ekf.initialised:
            d_best = self.pose_ekf.mahalanobis2(obs.pose.camera_from_marker, obs.pose.planar_cov)
            d_alt = self.pose_ekf.mahalanobis2(alt.camera_from_marker, alt.planar_cov)
            return alt if d_alt < d_best else obs.pose
        if self.config.fusion == "amel" and self.ekf.initialised:
            d_best = self.ekf.mahalanobis(obs.pose.camera_from_marker.yaw_rad, obs.pose.yaw_std_rad)
            d_alt = self.ekf.mahalanobis(alt.camera_from_marker.yaw_rad, alt.yaw_std_rad)
            return alt if d_alt < d_best else obs.pose
        return obs.pose

    def _dead_reckon(self, stamp_ns: int) -> None:
        """A missed frame: carry the robot pose on with odometry speed and the filtered heading."""
        if self._robot is None:
            return
        if self.config.fusion == "pose":
            self._robot, self._robot_stamp_ns = self.pose_ekf.pose, stamp_ns
            return
        dt = (stamp_ns - self._robot_stamp_ns) / NS_PER_S
        yaw = self._robot.yaw_rad
        if self.config.fusion == "amel" and self.ekf.initialised:
            yaw = float(wrap_angle(-(self._mount.yaw_rad + self.ekf.yaw_rad)))
        self._robot = Pose2(
            self._robot.x_m + self._linear_mps * dt * math.cos(yaw),
            self._robot.y_m + self._linear_mps * dt * math.sin(yaw),
            yaw,
        )
        self._robot_stamp_ns = stamp_ns

    # -- control --------------------------------------------------------------------------------------

    def _control(self, stamp: int, raw: Pose2 | None, fused: Pose2 | None) -> list[Output]:
        c = self.config
        if stamp - self._last_seen_ns > c.marker_lost_timeout_s * NS_PER_S:
            return self._record_trace(
                stamp, raw, fused, self._abort(stamp, "docking.marker_lost", "marker lost")
            )
        if stamp - self._start_ns > c.max_duration_s * NS_PER_S:
            return self._record_trace(stamp, raw, fused, self._abort(stamp, "docking.timeout", "time is up"))
        assert self._robot is not None
        if self.phase == Phase.ACQUIRING:
            out = [self._cmd(stamp, 0.0, 0.0)]
            if self._frames_seen >= c.handover_frames:
                out = self._hand_over(stamp)
            return self._record_trace(stamp, raw, fused, out)
        dt = 1.0 / 25.0 if not self.trace else max((stamp - self.trace[-1].stamp_ns) / NS_PER_S, 1e-3)
        command = self.controller.step(self._robot, dt)
        if command.arrived:
            return self._record_trace(stamp, raw, fused, self._finish(stamp))
        return self._record_trace(
            stamp, raw, fused, [self._cmd(stamp, command.linear_mps, command.angular_radps)]
        )

    def _hand_over(self, stamp: int) -> list[Output]:
        assert self._robot is not None
        c = self.config
        lateral = self._robot.y_m - c.control.line_offset_m
        yaw_err = float(wrap_angle(self._robot.yaw_rad - math.pi))
        if abs(lateral) > c.handover_lateral_m or abs(math.degrees(yaw_err)) > c.handover_yaw_deg:
            text = f"outside the hand-over window: {lateral * 1e3:+.0f} mm, {math.degrees(yaw_err):+.1f} deg"
            return self._abort(stamp, "docking.outside_handover", text, back_off=False)
        self.phase = Phase.DOCKING
        rates = self._still_rates[-500:]
        if len(rates) >= 20:
            std = float(np.std(rates)) / math.sqrt(len(rates))
            self.pose_ekf.set_gyro_bias(float(np.mean(rates)), max(std, 1e-5))
        return [self._cmd(stamp, 0.0, 0.0)]

    def _backing_off(self, stamp: int) -> list[Output]:
        if stamp >= self._backoff_until_ns:
            self.phase = Phase.FAILED
            return self._record_trace(stamp, None, None, [self._cmd(stamp, 0.0, 0.0)])
        return self._record_trace(stamp, None, None, [self._cmd(stamp, -self.config.backoff_mps, 0.0)])

    def _finish(self, stamp: int) -> list[Output]:
        self.phase = Phase.DONE
        self.result = self._summary(stamp, "arrived")
        status = MissionStatus(
            header=self._header(stamp),
            mission_id="docking",
            state=MISSION_STATE_DONE,
            message=json.dumps(self.result),
        )
        return [self._cmd(stamp, 0.0, 0.0), Output("mission", status)]

    def _abort(self, stamp: int, code: str, text: str, back_off: bool = True) -> list[Output]:
        self.result = self._summary(stamp, code)
        back_off = back_off and self.config.backoff_s > 0.0
        self.phase = Phase.BACKING_OFF if back_off else Phase.FAILED
        self._backoff_until_ns = stamp + int(self.config.backoff_s * NS_PER_S)
        alert = Alert(
            header=self._header(stamp), severity=SEVERITY_ERROR, code=code, text=text, source="docking"
        )
        status = MissionStatus(
            header=self._header(stamp),
            mission_id="docking",
            state=MISSION_STATE_FAILED,
            message=json.dumps(self.result),
        )
        v = -self.config.backoff_mps if back_off else 0.0
        return [self._cmd(stamp, v, 0.0), Output("alert", alert), Output("mission", status)]

    def _summary(self, stamp: int, outcome: str) -> dict:
        r = self._robot
        estimate = None
        if r is not None:
            estimate = {
                "along_mm": round((r.x_m - self.config.control.goal_distance_m) * 1e3, 2),
                "lateral_mm": round((r.y_m - self.config.control.line_offset_m) * 1e3, 2),
                "yaw_deg": round(math.degrees(float(wrap_angle(r.yaw_rad - math.pi))), 3),
            }
        return {
            "outcome": outcome,
            "duration_s": round((stamp - self._start_ns) / NS_PER_S, 3),
            "estimate": estimate,
        }

    def _record_trace(
        self, stamp: int, raw: Pose2 | None, fused: Pose2 | None, out: list[Output]
    ) -> list[Output]:
        cmd = next((o.msg for o in out if isinstance(o.msg, VelocityCommand)), None)
        v = cmd.linear_mps if cmd is not None else 0.0
        w = cmd.angular_radps if cmd is not None else 0.0
        self.trace.append(FrameTrace(stamp, raw is not None, raw, fused, self._robot, v, w, self.phase.value))
        return out

    def _header(self, stamp: int) -> Header:
        return Header(stamp_ns=stamp, robot=self.robot, frame_id="docking")

    def _cmd(self, stamp: int, linear_mps: float, angular_radps: float) -> Output:
        return Output(
            "cmd_vel",
            VelocityCommand(header=self._header(stamp), linear_mps=linear_mps, angular_radps=angular_radps),
        )
