"""A simulated robot: the drive and its sensors in a generated venue, as one process.

It publishes exactly what the real drivers publish (``odom``, ``scan``, ``gyro``, ``imu``, ``bumpers``,
``battery``) plus the truth on channels no service reads (``truth`` poses, ``truth_mark`` printed marks).
It takes ``cmd_vel`` and ``print`` like the real base and printer.

:class:`SimRobot` is the transport-free part (time advances only in :meth:`SimRobot.advance`), so an
evaluation can run it in lock-step as fast as the machine allows; :func:`run` is the bus shell that
paces it against the wall clock (times ``speed``).
"""

from __future__ import annotations

import json
import logging
import math
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
from google.protobuf.message import Message

from sextant.drivers.sim.inertial import (
    BatteryConfig,
    BatteryModel,
    BumperConfig,
    BumperModel,
    FibreOpticGyro,
    FogConfig,
    ImuConfig,
    MemsImu,
)
from sextant.drivers.sim.kinematics import Ackermann, AckermannConfig, DiffDrive, DiffDriveConfig, Terrain
from sextant.drivers.sim.laser import LaserConfig, Lms291
from sextant.drivers.sim.printer import FloorPrinter, PrinterConfig
from sextant.schemas import Bumpers, MarkResult, PrintTrigger, VelocityCommand
from sextant.world.geometry import Pose2
from sextant.world.map import read_dxf

log = logging.getLogger(__name__)

NS = 1_000_000_000


@dataclass
class SimConfig:
    """The ``[sim]`` table."""

    venue: Path = Path("out/venue")
    """A directory written by ``sextant sim make-hall|make-campus|make-building``."""
    floor: str = ""
    """Sub-directory of a multi-floor venue ("" for a single floor)."""
    seed: int = 0
    drive: Literal["diff", "ackermann"] = "diff"
    start: list[float] = field(default_factory=list)
    """Start pose [x_m, y_m, yaw_rad]; default 3 m inside the venue's origin corner."""
    speed: float = 1.0
    """Simulated seconds per wall-clock second in the bus shell."""
    step_s: float = 0.01
    odom_rate_hz: float = 20.0
    scan_rate_hz: float = 10.0
    gyro_rate_hz: float = 0.0
    """The marking robot has no gyro; the outdoor robot's fibre-optic gyro runs at 100 Hz."""
    imu_rate_hz: float = 0.0
    bumper_rate_hz: float = 20.0
    battery_rate_hz: float = 1.0
    truth_rate_hz: float = 20.0

    def validate(self) -> None:
        if self.start and len(self.start) != 3:
            raise ValueError(f"start: expected [x_m, y_m, yaw_rad], got {self.start}")
        if self.speed <= 0 or self.step_s <= 0:
            raise ValueError("speed and step_s: must be positive")
        world = (self.venue / self.floor if self.floor else self.venue) / "world.dxf"
        if not world.is_file():
            hint = f"make one with `sextant sim make-hall -o {self.venue}` (or make-campus, make-building)"
            raise ValueError(f"venue: {world} does not exist: {hint}")
        for name in ("odom", "scan", "gyro", "imu", "bumper", "battery", "truth"):
            if getattr(self, f"{name}_rate_hz") < 0:
                raise ValueError(f"{name}_rate_hz: must not be negative (0 turns the sensor off)")


class _Schedule:
    """When a periodic sensor is next due (rate 0: never)."""

    def __init__(self, rate_hz: float, start_ns: int) -> None:
        self.period_ns = round(NS / rate_hz) if rate_hz > 0 else 0
        self.next_ns = start_ns + self.period_ns

    def due(self, stamp_ns: int) -> bool:
        if not self.period_ns or stamp_ns < self.next_ns:
            return False
        self.next_ns += self.period_ns
        return True


class _Clearance:
    """Skips the exact footprint collision test while the robot is far from everything: the distance
    to the nearest segment is recomputed only after the robot may have used up the margin it had."""

    def __init__(self, segments, bumper: BumperConfig) -> None:
        self.p1, self.p2 = np.asarray(segments.p1, float), np.asarray(segments.p2, float)
        self.radius_m = math.hypot(max(abs(bumper.front_x_m), abs(bumper.rear_x_m)), bumper.half_width_m)
        self._at = (math.inf, math.inf)
        self._free_m = 0.0

    def near(self, pose: Pose2) -> bool:
        moved = math.hypot(pose.x_m - self._at[0], pose.y_m - self._at[1])
        if moved < self._free_m:
            return False
        d = self.p2 - self.p1
        rel = np.array([pose.x_m, pose.y_m]) - self.p1
        t = np.clip(np.einsum("ij,ij->i", rel, d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-12), 0, 1)
        nearest = float(np.min(np.hypot(*(rel - t[:, None] * d).T))) if len(d) else math.inf
        self._at, self._free_m = (pose.x_m, pose.y_m), nearest - self.radius_m - 0.05
        return self._free_m <= 0.0


def default_start(venue: Path) -> Pose2:
    info = json.loads((venue / "world.json").read_text()) if (venue / "world.json").exists() else {}
    origin = info.get("hall", {}).get("origin_m")
    if origin:
        return Pose2(origin[0] + 3.0, origin[1] + 3.0, 0.0)
    return Pose2(0.0, 0.0, 0.0)


class SimRobot:
    def __init__(self, config: SimConfig, robot: str, start_stamp_ns: int) -> None:
        self.config = config
        self.robot = robot
        directory = config.venue / config.floor if config.floor else config.venue
        world = read_dxf(directory / "world.dxf")  # the truth: only the simulator reads it
        segments = world.laser_segments()
        rng = np.random.default_rng(config.seed)
        streams = [np.random.default_rng(s) for s in rng.integers(0, 2**63, 6)]
        start = Pose2(*config.start) if config.start else default_start(config.venue)
        terrain = Terrain()
        if config.drive == "diff":
            self.drive: DiffDrive | Ackermann = DiffDrive(
                DiffDriveConfig(), streams[0], start, start_stamp_ns, terrain, robot
            )
        else:
            self.drive = Ackermann(AckermannConfig(), streams[0], start, start_stamp_ns, terrain, robot)
        self.laser = Lms291(LaserConfig(), segments, streams[1], robot)
        self.gyro = FibreOpticGyro(FogConfig(), streams[2], robot)
        self.imu = MemsImu(ImuConfig(), streams[3], robot)
        self.battery = BatteryModel(BatteryConfig(), streams[4], robot)
        self.bumpers = BumperModel(BumperConfig(), segments, robot)
        self.printer = FloorPrinter(PrinterConfig(), streams[5])
        self._clearance = _Clearance(segments, BumperConfig())
        self._cmd: VelocityCommand | None = None
        self._marks_sent = 0
        self._schedules = {
            name: _Schedule(getattr(config, f"{name}_rate_hz"), start_stamp_ns)
            for name in ("odom", "scan", "gyro", "imu", "bumper", "battery", "truth")
        }

    @property
    def stamp_ns(self) -> int:
        return self.drive.stamp_ns

    def command(self, cmd: VelocityCommand) -> None:
        self._cmd = cmd

    def print_trigger(self, trigger: PrintTrigger) -> None:
        self.printer.trigger(trigger)

    def advance(self, until_ns: int) -> list[tuple[str, Message]]:
        """Step the world up to ``until_ns``; return what the sensors produced, in stamp order."""
        out: list[tuple[str, Message]] = []
        step_ns = int(self.config.step_s * NS)
        while self.drive.stamp_ns + step_ns <= until_ns:
            cmd, self._cmd = self._cmd, None
            truth = self.drive.step(self.config.step_s, cmd, self._blocked)
            self.battery.step(self.config.step_s, truth.linear_mps, truth.angular_radps)
            out.extend(self._measure(truth))
        return out

    def _blocked(self, pose: Pose2) -> bool:
        return self._clearance.near(pose) and self.bumpers.collides(pose)

    def _bumpers(self, now_ns: int) -> Bumpers:
        if self._clearance.near(self.drive.pose):
            return self.bumpers.measure(now_ns, self.drive.pose)
        n = self.bumpers.config.elements  # nothing within reach: no contact, without the exact test
        msg = Bumpers(front=[False] * n, rear=[False] * n)
        msg.header.stamp_ns, msg.header.robot = now_ns, self.robot
        msg.header.frame_id = self.bumpers.config.frame_id
        return msg

    def _measure(self, truth) -> list[tuple[str, Message]]:
        now, due = self.drive.stamp_ns, self._schedules
        out: list[tuple[str, Message]] = []
        gyro_dt = 1.0 / self.config.gyro_rate_hz if self.config.gyro_rate_hz else 0.0
        if due["gyro"].due(now):
            out.append(("gyro", self.gyro.measure(now, gyro_dt, truth.angular_radps)))
        if due["imu"].due(now):
            out.append(("imu", self.imu.measure(1.0 / self.config.imu_rate_hz, truth)))
        if due["odom"].due(now):
            out.append(("odom", self.drive.measure()))
        if due["scan"].due(now):
            # Stamped one scan duration ago, so every beam's pose lies in the past (interpolated).
            first_beam_ns = now - int(self.laser.scan_duration_s * NS)
            out.append(
                ("scan", self.laser.measure(first_beam_ns, self.drive.pose_at, tilt_rad=self.drive.tilt()))
            )
        if due["bumper"].due(now):
            out.append(("bumpers", self._bumpers(now)))
        if due["battery"].due(now):
            out.append(("battery", self.battery.measure(now)))
        if due["truth"].due(now):
            out.append(("truth", self.drive.ground_truth()))
        for mark in self.printer.update(now, self.drive.pose_at):
            result = MarkResult(marked=True, mark_x_m=mark.x_m, mark_y_m=mark.y_m, point_id=mark.text)
            result.header.stamp_ns = mark.print_stamp_ns
            result.header.robot = self.robot
            result.header.frame_id = "world"
            out.append(("truth_mark", result))
        return out


def run(ctx) -> None:
    """Bus shell: pace the simulation against the wall clock; take ``cmd_vel`` and ``print``."""
    config = ctx.table(SimConfig)
    robot = SimRobot(config, ctx.robot, ctx.now_ns())
    lock = threading.Lock()

    def on_cmd(_key: str, msg: Message) -> None:
        with lock:
            robot.command(msg)  # type: ignore[arg-type]

    def on_print(_key: str, msg: Message) -> None:
        with lock:
            robot.print_trigger(msg)  # type: ignore[arg-type]

    ctx.bus.subscribe_stream("cmd_vel", on_cmd)
    ctx.bus.subscribe_stream("print", on_print)
    wall0, sim0 = time.monotonic(), robot.stamp_ns
    log.info("simulating %s in %s at %.1fx real time", ctx.robot, config.venue, config.speed)
    while not ctx.stop.is_set():
        target = sim0 + int((time.monotonic() - wall0) * config.speed * NS)
        with lock:
            outputs = robot.advance(target)
        for stream, msg in outputs:
            ctx.bus.publish(stream, msg)
        lag_s = (target - robot.stamp_ns) / NS / config.speed
        ctx.counters["lag_ms"] = max(0.0, lag_s * 1e3)
        ctx.stop.wait(max(0.0, config.step_s / config.speed - lag_s) if not math.isinf(lag_s) else 0)
