"""The door-to-door transport mission (seed 001 §1, §4): leave through a door, follow a virtual track,
enter through the target door; stop and raise an alert when the pose uncertainty exceeds a bound.

The track is a polyline on the given map's TRACKS layer (cadastral maps define virtual tracks this
way); its first point lies in the start door and its last in the target door. :class:`TrackFollower`
is a pure-pursuit controller on the *estimated* pose. :class:`TransportCore` (which ``sextant eval
outdoor`` drives its runs with) is the transport-free core: ``pose`` (from the outdoor estimator) and
``mission_cmd`` in; ``cmd_vel``, ``MissionStatus`` records at every phase change and ``Alert`` records
out. ``sextant run transport --config FILE`` runs it with the ``[transport]`` table::

    [transport]
    map_path = "campus/map.dxf"   # the given map: DOORS and TRACKS layers
    track = "track-50m"           # "" for the map's only track
    max_sigma_m = 0.3             # stop and alert above this position sigma
    autostart = false             # else start on a MissionCommand RUNNING on sx/<robot>/mission_cmd

It drives on ``pose`` from ``sextant run outdoor`` (the outdoor estimator) and needs the robot's
initial pose at the start door on ``initial_pose`` (the indoor system's or the operator's).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np
from google.protobuf.message import Message

from sextant.schemas import (
    MissionCommand,
    MissionState,
    MissionStatus,
    PoseEstimate,
    Severity,
    VelocityCommand,
)
from sextant.services.bus import streams as st
from sextant.services.bus.config import ConfigError
from sextant.services.bus.core import Output
from sextant.services.bus.shell import ServiceContext, run_core
from sextant.services.mission.alerts import AlertLatch
from sextant.world.geometry import wrap_angle
from sextant.world.map import Door, Track, WorldMap, read_dxf

log = logging.getLogger(__name__)

POSE_UNCERTAIN = "pose.uncertain"
TRANSPORT_DONE = "transport.done"
DOOR_MATCH_M = 1.0  # a track end this close to a map door's centre is in that door


@dataclass
class TransportConfig:
    """The ``[transport]`` table."""

    map_path: str = ""
    """The given map (DXF): doors and the virtual tracks."""
    track: str = ""
    """Name of the track to follow ("" = the map's only track)."""
    autostart: bool = False
    cruise_mps: float = 1.0
    door_mps: float = 0.3
    """Speed for the last ``door_zone_m`` before the target door."""
    door_zone_m: float = 3.0
    lookahead_m: float = 2.0
    max_sigma_m: float = 0.3
    """The bound: a position standard deviation (larger axis) above it stops the robot."""

    def validate(self) -> None:
        for name in ("cruise_mps", "door_mps", "door_zone_m", "lookahead_m", "max_sigma_m"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name}: must be positive")
        if not self.map_path:
            raise ValueError("map_path: required (the given map with doors and tracks, a DXF)")


class Phase(StrEnum):
    WAITING = "waiting"
    LEAVING = "leaving the start door"
    FOLLOWING = "following the track"
    ENTERING = "entering the target door"
    ARRIVED = "arrived in the target door"
    STOPPED = "stopped"


# ------------------------------------------------------------------------------------------ follower
class TrackFollower:
    """Pure pursuit along a polyline: progress along it, and the command towards a look-ahead point."""

    def __init__(
        self,
        points_m: np.ndarray,
        lookahead_m: float = 2.0,
        cruise_mps: float = 1.0,
        door_mps: float = 0.3,
        door_zone_m: float = 3.0,
    ) -> None:
        self.points = np.asarray(points_m, float)
        if self.points.ndim != 2 or len(self.points) < 2:
            raise ValueError("a track needs at least two points")
        seg = np.diff(self.points, axis=0)
        self._seg_len = np.hypot(*seg.T)
        if np.any(self._seg_len < 1e-9):
            raise ValueError("a track has two equal consecutive points")
        self.cum = np.concatenate([[0.0], np.cumsum(self._seg_len)])
        self.length_m = float(self.cum[-1])
        self.lookahead_m, self.cruise_mps = lookahead_m, cruise_mps
        self.door_mps, self.door_zone_m = door_mps, door_zone_m

    def progress_m(self, xy: np.ndarray) -> float:
        """Arc length of the nearest point of the track; past the end it keeps growing along the last leg."""
        a, d = self.points[:-1], np.diff(self.points, axis=0)
        t = np.einsum("ij,ij->i", np.asarray(xy, float) - a, d) / self._seg_len**2
        upper = np.ones(len(t))
        upper[-1] = 2.0
        t = np.clip(t, 0.0, upper)
        dist = np.hypot(*(a + t[:, None] * d - xy).T)
        i = int(dist.argmin())
        return float(self.cum[i] + t[i] * self._seg_len[i])

    def point_at(self, s_m: float) -> np.ndarray:
        if s_m >= self.length_m:
            d = self.points[-1] - self.points[-2]
            return self.points[-1] + d / np.hypot(*d) * (s_m - self.length_m)
        i = int(np.searchsorted(self.cum, max(s_m, 0.0), side="right") - 1)
        t = (max(s_m, 0.0) - self.cum[i]) / self._seg_len[i]
        return self.points[i] + t * (self.points[i + 1] - self.points[i])

    def command(self, pose: np.ndarray) -> VelocityCommand:
        s = self.progress_m(pose[:2])
        goal = self.point_at(s + self.lookahead_m)
        alpha = float(wrap_angle(math.atan2(goal[1] - pose[1], goal[0] - pose[0]) - pose[2]))
        speed = self.door_mps if self.length_m - s < self.door_zone_m else self.cruise_mps
        return VelocityCommand(
            linear_mps=speed, angular_radps=speed * 2.0 * math.sin(alpha) / self.lookahead_m
        )


# ------------------------------------------------------------------------------------------ the map
def select_track(world: WorldMap, name: str, where: str) -> Track:
    """The named track (or the only one), with a clear error naming what the map has."""
    names = [t.name for t in world.tracks]
    if not names:
        raise ConfigError(f"{where}: the map has no tracks (a polyline on the TRACKS layer)")
    if not name:
        if len(names) > 1:
            raise ConfigError(
                f"{where}: track: the map has {len(names)} tracks, name one of {', '.join(names)}"
            )
        return world.tracks[0]
    for track in world.tracks:
        if track.name == name:
            return track
    raise ConfigError(f"{where}: track: no track {name!r} in the map (it has {', '.join(names)})")


def door_at(world: WorldMap, xy_m: tuple[float, float], what: str, where: str) -> Door:
    """The map door whose centre is within ``DOOR_MATCH_M`` of a track end."""
    doors = world.doors()
    if doors:
        door = min(doors, key=lambda d: math.dist(d.centre_m, xy_m))
        if math.dist(door.centre_m, xy_m) <= DOOR_MATCH_M:
            return door
    raise ConfigError(
        f"{where}: the track's {what} ({xy_m[0]:.2f}, {xy_m[1]:.2f}) m is in no door of the map "
        f"(no DOORS line within {DOOR_MATCH_M} m)"
    )


# ------------------------------------------------------------------------------------------ the core
class TransportCore:
    """Leave, follow, enter; stop with an alert when the estimate is too uncertain."""

    def __init__(
        self, robot: str, track: Track, start_door: Door, target_door: Door, config: TransportConfig
    ):
        self.robot = robot
        self.track = track
        self.start_door, self.target_door = start_door, target_door
        self.config = config
        self.follower = TrackFollower(
            np.asarray(track.points_m),
            config.lookahead_m,
            config.cruise_mps,
            config.door_mps,
            config.door_zone_m,
        )
        self._leave_m = math.dist(track.points_m[0], track.points_m[1])
        self._enter_m = self.follower.length_m - math.dist(track.points_m[-2], track.points_m[-1])
        self.alerts = AlertLatch(robot, source="transport")
        self.running = False
        self.phase = Phase.WAITING

    @classmethod
    def from_map(cls, robot: str, world: WorldMap, config: TransportConfig, where: str) -> TransportCore:
        track = select_track(world, config.track, where)
        start = door_at(world, track.points_m[0], "start", where)
        target = door_at(world, track.points_m[-1], "end", where)
        try:
            return cls(robot, track, start, target, config)
        except ValueError as exc:  # the polyline itself (too short, repeated points)
            raise ConfigError(f"{where}: track {track.name!r}: {exc}") from None

    def inputs(self) -> dict[str, type[Message]]:
        return {
            st.robot_key(self.robot, "pose"): PoseEstimate,
            st.robot_key(self.robot, "mission_cmd"): MissionCommand,
        }

    def handle(self, key: str, msg: Message) -> list[Output]:
        if isinstance(msg, MissionCommand):
            return self._command(msg)
        if isinstance(msg, PoseEstimate) and self.running:
            return self._pose(msg)
        return []

    def start(self, stamp_ns: int) -> list[Output]:
        if self.running or self.phase in (Phase.ARRIVED,):
            return []
        self.running = True
        self.alerts.clear(POSE_UNCERTAIN)
        return self._enter_phase(Phase.LEAVING, stamp_ns)

    def stop(self, stamp_ns: int, reason: str = "stopped by the operator") -> list[Output]:
        if not self.running:
            return []
        self.running = False
        return [self._halt(stamp_ns), *self._status(MissionState.MISSION_STATE_IDLE, stamp_ns, reason)]

    def _command(self, msg: MissionCommand) -> list[Output]:
        stamp = msg.header.stamp_ns
        if msg.state == MissionState.MISSION_STATE_RUNNING:
            return self.start(stamp)
        if msg.state in (MissionState.MISSION_STATE_IDLE, MissionState.MISSION_STATE_PAUSED):
            return self.stop(stamp)
        return []

    def _pose(self, pose: PoseEstimate) -> list[Output]:
        stamp = pose.header.stamp_ns
        sigma_m = pose_sigma_m(pose)
        if sigma_m > self.config.max_sigma_m:
            return self._uncertain(stamp, sigma_m)
        xy_yaw = np.array([pose.x_m, pose.y_m, pose.yaw_rad])
        s = self.follower.progress_m(xy_yaw[:2])
        if s >= self.follower.length_m:
            self.running = False
            out = [self._halt(stamp), *self._enter_phase(Phase.ARRIVED, stamp)]
            text = f"{self.track.name}: arrived in the target door {self._door_name(self.target_door)}"
            out += [
                Output("alert", a)
                for a in self.alerts.raise_(TRANSPORT_DONE, text, stamp, Severity.SEVERITY_INFO)
            ]
            return out
        out = []
        phase = (
            Phase.LEAVING if s < self._leave_m else Phase.ENTERING if s >= self._enter_m else Phase.FOLLOWING
        )
        if phase != self.phase:
            out += self._enter_phase(phase, stamp)
        cmd = self.follower.command(xy_yaw)
        cmd.header.stamp_ns, cmd.header.robot = stamp, self.robot
        return [*out, Output("cmd_vel", cmd)]

    def _uncertain(self, stamp_ns: int, sigma_m: float) -> list[Output]:
        """Stop at once (the seed: 'stopping immediately') and tell the operator why."""
        self.running = False
        text = (
            f"{self.track.name}: position sigma {sigma_m:.2f} m over the bound "
            f"{self.config.max_sigma_m:.2f} m while {self.phase.value}: stopped"
        )
        log.warning("%s", text)
        alerts = self.alerts.raise_(POSE_UNCERTAIN, text, stamp_ns, Severity.SEVERITY_ERROR)
        self.phase = Phase.STOPPED
        return [
            self._halt(stamp_ns),
            *[Output("alert", a) for a in alerts],
            *self._status(MissionState.MISSION_STATE_FAILED, stamp_ns, text),
        ]

    def _enter_phase(self, phase: Phase, stamp_ns: int) -> list[Output]:
        self.phase = phase
        log.info("%s: %s", self.track.name, phase.value)
        state = (
            MissionState.MISSION_STATE_DONE if phase == Phase.ARRIVED else MissionState.MISSION_STATE_RUNNING
        )
        return self._status(state, stamp_ns, phase.value)

    def _status(self, state: int, stamp_ns: int, message: str) -> list[Output]:
        status = MissionStatus(
            mission_id=self.track.name,
            state=state,  # type: ignore[arg-type]
            points_total=1,
            points_done=int(self.phase == Phase.ARRIVED),
            points_failed=int(state == MissionState.MISSION_STATE_FAILED),
            current_point_id=self._door_name(self.target_door),
            message=message,
        )
        status.header.stamp_ns, status.header.robot = stamp_ns, self.robot
        return [Output("mission", status)]

    def _halt(self, stamp_ns: int) -> Output:
        cmd = VelocityCommand(linear_mps=0.0, angular_radps=0.0)
        cmd.header.stamp_ns, cmd.header.robot = stamp_ns, self.robot
        return Output("cmd_vel", cmd)

    @staticmethod
    def _door_name(door: Door) -> str:
        return door.label or f"door at ({door.centre_m[0]:.1f}, {door.centre_m[1]:.1f})"


def pose_sigma_m(pose: PoseEstimate) -> float:
    """Standard deviation of the position along its worse axis (largest eigenvalue of the xy block)."""
    if len(pose.covariance) != 9:
        return math.inf  # an estimate without its uncertainty cannot be trusted to drive through a door
    cov = np.asarray(pose.covariance, float).reshape(3, 3)[:2, :2]
    return math.sqrt(max(float(np.linalg.eigvalsh(0.5 * (cov + cov.T)).max()), 0.0))


# ------------------------------------------------------------------------------------------ service
def run(ctx: ServiceContext) -> None:
    config = ctx.table(TransportConfig)
    where = f"{ctx.config_path} [transport]"
    core = TransportCore.from_map(ctx.robot, read_dxf(config.map_path), config, where)
    log.info(
        "track %s: %.1f m from %s to %s",
        core.track.name,
        core.follower.length_m,
        core._door_name(core.start_door),
        core._door_name(core.target_door),
    )
    if config.autostart:
        ctx.emit(core.start(ctx.now_ns()))
    run_core(ctx, core)
    ctx.emit(core.stop(ctx.now_ns(), "service stopped"))
