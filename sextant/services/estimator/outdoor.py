"""The outdoor estimator: gyrodometry, laser doors and wall orientation in a fixed-lag graph whose window
is measured in *distance travelled* (``001_…`` §3).

The graph has one pose per scan and is built in named steps, as in gtsam's examples:

1. ``start``: a prior on the first pose (the door the robot leaves by and its angle to the walls);
2. ``_odometry``: a between-factor from the gyrodometry steps since the previous scan;
3. ``_doors``: each door the Hough transform finds, associated with a map door by geometry and the
   pose uncertainty (chi-square gate, unique), becomes a point factor on the door's centre;
4. ``_walls``: the main wall direction of the scan against the map's near the estimate gives a heading
   factor, at most one per ``wall_every_m`` (successive scans share the same beam-width bias);
5. ``dgps`` (optional): a position fix behind a Cauchy kernel, so that multipath cannot pull the estimate;
6. ``_optimise``: an incremental fixed-lag smoother update whose "timestamps" are the path length, with
   a lag of ``lag_m`` = 10 m: a heading correction moves every pose of the last 10 m with it (the seed's
   queue of the last 10 m, tracked back), and older poses are marginalised.

``OutdoorCore`` wraps it as a service core (odometry, gyro, scans, DGPS fixes and the initial pose in;
poses and an alert when the position uncertainty exceeds ``alert_sigma_m`` out), and ``run`` is the
service (``sextant run outdoor``). ``LocalTangentPlane`` turns a ``GnssFix``'s latitude/longitude into
the map frame (WGS84, east-north plane at a configured origin). Scans are motion-compensated with the
odometry trail and attached to the first odometry pose after their last beam.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from dataclasses import dataclass, field

import gtsam
import numpy as np
from google.protobuf.message import Message
from gtsam.symbol_shorthand import X

from sextant.schemas import (
    Alert,
    GnssFix,
    GyroRate,
    Header,
    InitialPose,
    LaserScan,
    PoseEstimate,
    WheelOdometry,
)
from sextant.services.bus import streams as st
from sextant.services.bus.config import ConfigError
from sextant.services.bus.core import Output
from sextant.services.bus.shell import ServiceContext, run_core
from sextant.services.estimator.outdoor_features import (
    DoorConfig,
    DoorDetector,
    DoorSighting,
    WallHistogramConfig,
    WallOrientation,
    heading_from_walls,
    motion_compensate,
)
from sextant.services.estimator.outdoor_odometry import (
    Gyrodometry,
    Increment,
    IncrementBuilder,
    PoseTrail,
    Step,
    compose,
)
from sextant.world.geometry import wrap_angle
from sextant.world.map import FeatureKind, WorldMap, read_dxf

log = logging.getLogger(__name__)

CHI2_2DOF_999 = 13.82


WGS84_A_M = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)


@dataclass
class GnssConfig:
    """The ``[outdoor.gnss]`` table: where the map frame sits on the WGS84 ellipsoid.

    ``origin_deg`` is (latitude, longitude) of the map point ``origin_map_m`` (and ``origin_alt_m`` its
    ellipsoidal height); ``map_yaw_rad`` the angle from East to the map's x axis, counter-clockwise
    (0 for a map drawn east-north, the grid convergence for a cadastral projection) and
    ``map_scale`` the projection's grid scale there (map metres per true metre). Empty
    ``origin_deg``: DGPS fixes are ignored.
    """

    origin_deg: tuple[float, ...] = ()
    origin_alt_m: float = 0.0
    origin_map_m: tuple[float, float] = (0.0, 0.0)
    map_yaw_rad: float = 0.0
    map_scale: float = 1.0
    """Grid scale of the map's projection at the origin (UTM: 0.9996 on the central meridian)."""

    def validate(self) -> None:
        if self.map_scale <= 0:
            raise ValueError("[outdoor.gnss] map_scale: must be positive")
        if not self.origin_deg:
            return
        if len(self.origin_deg) != 2:
            raise ValueError("[outdoor.gnss] origin_deg: expected [latitude_deg, longitude_deg]")
        lat, lon = self.origin_deg
        if not (-90.0 < lat < 90.0 and -180.0 <= lon <= 180.0):
            raise ValueError(f"[outdoor.gnss] origin_deg: {lat}, {lon} is no latitude/longitude")
        if len(self.origin_map_m) != 2:
            raise ValueError("[outdoor.gnss] origin_map_m: expected [x_m, y_m]")


def _ecef(lat_rad: float, lon_rad: float, alt_m: float) -> np.ndarray:
    n = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * math.sin(lat_rad) ** 2)
    c = math.cos(lat_rad)
    return np.array(
        [
            (n + alt_m) * c * math.cos(lon_rad),
            (n + alt_m) * c * math.sin(lon_rad),
            (n * (1.0 - WGS84_E2) + alt_m) * math.sin(lat_rad),
        ]
    )


class LocalTangentPlane:
    """WGS84 latitude/longitude to the map frame through the east-north-up plane at the origin.

    Exact ellipsoid geometry (geodetic -> ECEF -> ENU) with numpy alone; the plane's flatness costs
    under a millimetre within 1 km of the origin (the drop of the Earth's surface is ~8 cm per km,
    which goes into "up", not into east-north), ample for a campus and for DGPS's metre noise.
    """

    def __init__(self, config: GnssConfig) -> None:
        if not config.origin_deg:
            raise ValueError("LocalTangentPlane: GnssConfig.origin_deg is empty")
        lat, lon = (math.radians(v) for v in config.origin_deg)
        self.origin_ecef = _ecef(lat, lon, config.origin_alt_m)
        sl, cl, sp, cp = math.sin(lon), math.cos(lon), math.sin(lat), math.cos(lat)
        self.ecef_to_enu = np.array([[-sl, cl, 0.0], [-sp * cl, -sp * sl, cp], [cp * cl, cp * sl, sp]])
        c, s = math.cos(config.map_yaw_rad), math.sin(config.map_yaw_rad)
        self.enu_to_map = config.map_scale * np.array([[c, s], [-s, c]])
        self.origin_map_m = np.asarray(config.origin_map_m, float)

    def to_map(self, latitude_deg: float, longitude_deg: float, altitude_m: float = 0.0) -> np.ndarray:
        """(x_m, y_m) in the map frame."""
        p = _ecef(math.radians(latitude_deg), math.radians(longitude_deg), altitude_m)
        enu = self.ecef_to_enu @ (p - self.origin_ecef)
        return self.origin_map_m + self.enu_to_map @ enu[:2]

    def to_geodetic(self, xy_m: np.ndarray, up_m: float = 0.0) -> tuple[float, float, float]:
        """(latitude_deg, longitude_deg, altitude_m) of a map point ``up_m`` above the plane."""
        en = np.linalg.solve(self.enu_to_map, np.asarray(xy_m, float) - self.origin_map_m)
        x, y, z = self.origin_ecef + self.ecef_to_enu.T @ np.array([en[0], en[1], up_m])
        lon = math.atan2(y, x)
        p = math.hypot(x, y)
        lat = math.atan2(z, p * (1.0 - WGS84_E2))
        for _ in range(6):  # fixed-point iteration on the latitude; converges to < 1e-12 rad
            n = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * math.sin(lat) ** 2)
            alt = p / math.cos(lat) - n
            lat = math.atan2(z, p * (1.0 - WGS84_E2 * n / (n + alt)))
        n = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * math.sin(lat) ** 2)
        return math.degrees(lat), math.degrees(lon), p / math.cos(lat) - n


@dataclass
class OutdoorConfig:
    """The ``[outdoor]`` table."""

    map_path: str = ""
    lag_m: float = 10.0
    mount_x_m: float = 1.3
    mount_y_m: float = 0.0
    door_sigma_m: float = 0.04
    door_gate_floor_m: float = 0.5  # map doors are tens of metres apart: a wide gate re-acquires
    wall_sigma_rad: float = math.radians(1.0)
    # Successive scans see the same walls with the same beam-width bias: one heading factor per this.
    wall_every_m: float = 2.0
    wall_radius_m: float = 30.0
    wall_gate_rad: float = math.radians(3.0)
    dgps_sigma_m: float = 1.0
    alert_sigma_m: float = 0.5
    start_sigmas: tuple[float, float, float] = (0.05, 0.05, math.radians(1.0))
    use_doors: bool = True
    use_walls: bool = True
    motion_compensation: bool = True
    gnss: GnssConfig = field(default_factory=GnssConfig)
    doors: DoorConfig = field(default_factory=DoorConfig)
    walls: WallHistogramConfig = field(default_factory=WallHistogramConfig)

    def validate(self) -> None:
        for name in (
            "lag_m",
            "door_sigma_m",
            "door_gate_floor_m",
            "wall_sigma_rad",
            "wall_every_m",
            "wall_radius_m",
            "dgps_sigma_m",
            "alert_sigma_m",
        ):
            if getattr(self, name) <= 0:
                raise ValueError(f"[outdoor] {name}: must be positive")
        if len(self.start_sigmas) != 3 or min(self.start_sigmas) <= 0:
            raise ValueError("[outdoor] start_sigmas: three positive sigmas (x_m, y_m, yaw_rad)")
        self.gnss.validate()


@dataclass(frozen=True)
class MapDoor:
    centre_m: np.ndarray
    direction_rad: float  # of the door line, modulo pi
    width_m: float


class OutdoorMap:
    """What the estimator uses of the given map: door centres and the building outlines."""

    def __init__(self, world: WorldMap) -> None:
        self.doors = [
            MapDoor(
                np.array(d.centre_m),
                math.atan2(d.p2_m[1] - d.p1_m[1], d.p2_m[0] - d.p1_m[0]) % math.pi,
                d.width_m,
            )
            for d in world.doors()
        ]
        segs = world.laser_segments()
        walls = np.isin(segs.owner, world.indices_of(FeatureKind.BUILDING, FeatureKind.WALL))
        self.wall_p1, self.wall_p2 = np.asarray(segs.p1)[walls], np.asarray(segs.p2)[walls]
        self._centres = np.array([d.centre_m for d in self.doors]).reshape(-1, 2)

    def doors_near(self, xy_m: np.ndarray, radius_m: float) -> list[int]:
        if not len(self._centres):
            return []
        return list(np.flatnonzero(np.hypot(*(self._centres - xy_m).T) < radius_m))


# ------------------------------------------------------------------------------------------ factors
def _vec(values: gtsam.Values, key: int) -> np.ndarray:
    p = values.atPose2(key)
    return np.array([p.x(), p.y(), p.theta()])


def door_error(pose: np.ndarray, centre_m: np.ndarray, z_body: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Error of a door centre seen at ``z_body`` (robot frame), and its Jacobian in Pose2's tangent."""
    x, y, yaw = pose
    c, s = math.cos(yaw), math.sin(yaw)
    dx, dy = centre_m[0] - x, centre_m[1] - y
    q = np.array([c * dx + s * dy, -s * dx + c * dy])  # the centre in the robot frame
    return q - z_body, np.array([[-1.0, 0.0, q[1]], [0.0, -1.0, -q[0]]])


def door_factor(
    key: int, centre_m: np.ndarray, z_body: np.ndarray, noise: gtsam.noiseModel.Base
) -> gtsam.Factor:
    """The map door's centre seen at ``z_body`` (robot frame)."""

    def err(this: gtsam.CustomFactor, values: gtsam.Values, H: list | None) -> np.ndarray:
        e, jac = door_error(_vec(values, this.keys()[0]), centre_m, z_body)
        if H is not None:
            H[0] = jac
        return e

    return gtsam.CustomFactor(noise, [key], err)


def heading_factor(key: int, yaw_rad: float, noise: gtsam.noiseModel.Base) -> gtsam.Factor:
    """The heading alone, from the main wall orientation."""

    def err(this: gtsam.CustomFactor, values: gtsam.Values, H: list | None) -> np.ndarray:
        yaw = values.atPose2(this.keys()[0]).theta()
        if H is not None:
            H[0] = np.array([[0.0, 0.0, 1.0]])
        return np.array([float(wrap_angle(yaw - yaw_rad))])

    return gtsam.CustomFactor(noise, [key], err)


def position_factor(key: int, xy_m: np.ndarray, noise: gtsam.noiseModel.Base) -> gtsam.Factor:
    """A world position fix (DGPS) of the robot's origin."""

    def err(this: gtsam.CustomFactor, values: gtsam.Values, H: list | None) -> np.ndarray:
        p = values.atPose2(this.keys()[0])
        if H is not None:
            c, s = math.cos(p.theta()), math.sin(p.theta())
            H[0] = np.array([[c, -s, 0.0], [s, c, 0.0]])
        return np.array([p.x() - xy_m[0], p.y() - xy_m[1]])

    return gtsam.CustomFactor(noise, [key], err)


def _huber(sigmas: list[float]) -> gtsam.noiseModel.Base:
    base = gtsam.noiseModel.Diagonal.Sigmas(np.asarray(sigmas, float))
    return gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(1.5), base)


# ------------------------------------------------------------------------------------------ the graph
@dataclass
class ScanResult:
    """What one scan gave: each door sighting's centre in the robot frame and whether a map door
    was associated with it (an evaluator compares them with the truth), and the wall heading."""

    doors_seen: int = 0
    doors_used: int = 0
    wall_used: bool = False
    sightings_body_m: list[tuple[float, float]] = field(default_factory=list)
    sightings_used: list[bool] = field(default_factory=list)


class OutdoorEstimator:
    """Transport-free estimator: ``start``, then ``odometry`` steps, ``scan`` and optional ``dgps``."""

    def __init__(self, outdoor_map: OutdoorMap, config: OutdoorConfig | None = None) -> None:
        self.map = outdoor_map
        self.config = config or OutdoorConfig()
        self.config.validate()
        self.gyrodometry = Gyrodometry()
        self.doors = DoorDetector(self.config.doors)
        self.walls = WallOrientation(self.config.walls)
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(0.01)
        params.setFactorization("QR")  # odometry steps of 0.1 mm beside metre priors: Cholesky gives up
        params.relinearizeSkip = 1
        self.smoother = gtsam.IncrementalFixedLagSmoother(self.config.lag_m, params)
        self.key = -1
        self.path_m = 0.0
        self.pose = np.zeros(3)  # latest optimised pose composed with the steps since
        self.cov = np.diag(np.square(self.config.start_sigmas))
        self._delta = np.zeros(3)
        self._delta_var = np.zeros(3)
        self._pending = gtsam.NonlinearFactorGraph()
        self._wall_at_m = -math.inf
        self.trail = PoseTrail()
        self._scans: deque[tuple[np.ndarray, np.ndarray, np.ndarray]] = deque(maxlen=2)

    @property
    def started(self) -> bool:
        return self.key >= 0

    @property
    def sigma_m(self) -> float:
        return math.sqrt(max(self.cov[0, 0], self.cov[1, 1]))

    def start(self, pose: np.ndarray, sigmas: tuple[float, float, float] | None = None) -> None:
        sig = sigmas or self.config.start_sigmas
        self.key = 0
        self.pose = np.asarray(pose, float).copy()
        graph = gtsam.NonlinearFactorGraph()
        graph.add(
            gtsam.PriorFactorPose2(
                X(0), gtsam.Pose2(*self.pose), gtsam.noiseModel.Diagonal.Sigmas(np.array(sig))
            )
        )
        self._update(graph, self.pose)

    def odometry(self, inc: Increment, stamp_ns: int | None = None) -> Step:
        """Dead-reckon between scans; the step accumulates into the next between-factor.

        With ``stamp_ns`` the pose joins the trail that queued scans are compensated with."""
        step = self.gyrodometry.step(inc)
        d = step.delta()
        self._delta = compose(self._delta, d)
        self._delta_var += np.asarray(step.variance)
        self.path_m += abs(step.ds_m)
        prev = self.pose
        self.pose = compose(self.pose, d)
        c, s = math.cos(prev[2]), math.sin(prev[2])
        move = self.pose[:2] - prev[:2]
        f = np.array([[1.0, 0.0, -move[1]], [0.0, 1.0, move[0]], [0.0, 0.0, 1.0]])
        g = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        self.cov = f @ self.cov @ f.T + g @ np.diag(step.variance) @ g.T
        if stamp_ns is not None:
            self.trail.append(stamp_ns, self.pose)
        return step

    def queue_scan(self, ranges_m: np.ndarray, angles_rad: np.ndarray, beam_stamps_ns: np.ndarray) -> None:
        """A scan to be used at the first odometry pose at or after its last beam (``flush_scans``):
        that pose becomes its node, and each beam is moved to it by the trail (motion compensation)."""
        self._scans.append((np.asarray(ranges_m, float), np.asarray(angles_rad, float), beam_stamps_ns))

    def flush_scans(self) -> list[ScanResult]:
        """Use the queued scans whose beams all lie inside the odometry trail."""
        latest = self.trail.latest_ns
        out: list[ScanResult] = []
        while self._scans and latest is not None and int(self._scans[0][2].max()) <= latest:
            ranges, angles, stamps = self._scans.popleft()
            if self.config.motion_compensation:
                ranges, angles = motion_compensate(
                    ranges,
                    angles,
                    self.trail.at(stamps),
                    self.trail.at(np.array([latest]))[0],
                    self._mount_xy(),
                )
            out.append(self.scan(ranges, angles))
        return out

    def dgps(self, xy_m: np.ndarray, sigma_m: float | None = None) -> None:
        """A DGPS fix, queued for the next scan's pose; Cauchy-robust against multipath outliers."""
        sigma = max(self.config.dgps_sigma_m, sigma_m or 0.0)
        base = gtsam.noiseModel.Isotropic.Sigma(2, sigma)
        noise = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Cauchy.Create(1.0), base)
        self._pending.add(position_factor(X(self.key + 1), np.asarray(xy_m, float), noise))

    def scan(self, ranges_m: np.ndarray, angles_rad: np.ndarray) -> ScanResult:
        """A new pose at this scan: odometry, doors, wall orientation, then the smoother update."""
        if not self.started:
            return ScanResult()
        graph, self._pending = self._pending, gtsam.NonlinearFactorGraph()
        key = self.key + 1
        graph.add(self._odometry(key))
        result = ScanResult()
        if self.config.use_doors:
            result = self._doors(key, ranges_m, angles_rad, graph)
        if self.config.use_walls:
            result.wall_used = self._walls(key, ranges_m, angles_rad, graph)
        self.key = key
        self._update(graph, self.pose)
        return result

    def _odometry(self, key: int) -> gtsam.Factor:
        var = self._delta_var + np.array([1e-8, 1e-8, 1e-10])
        factor = gtsam.BetweenFactorPose2(
            X(key - 1), X(key), gtsam.Pose2(*self._delta), gtsam.noiseModel.Diagonal.Variances(var)
        )
        self._delta, self._delta_var = np.zeros(3), np.zeros(3)
        return factor

    def _mount(self) -> np.ndarray:
        return np.array([self.config.mount_x_m, self.config.mount_y_m])

    def _mount_xy(self) -> tuple[float, float]:
        return self.config.mount_x_m, self.config.mount_y_m

    def _doors(
        self, key: int, ranges: np.ndarray, angles: np.ndarray, graph: gtsam.NonlinearFactorGraph
    ) -> ScanResult:
        sightings = self.doors.detect(ranges, angles)
        result = ScanResult(doors_seen=len(sightings))
        for s in sightings:
            z = np.array(s.centre_m) + self._mount()
            match = self._associate(z, s.direction_rad)
            result.sightings_body_m.append((float(z[0]), float(z[1])))
            result.sightings_used.append(match is not None)
            if match is None:
                continue
            graph.add(door_factor(X(key), self.map.doors[match].centre_m, z, self._door_noise(s, z)))
            result.doors_used += 1
        return result

    def _door_noise(self, sighting: DoorSighting, z_body: np.ndarray) -> gtsam.noiseModel.Base:
        """Across the wall: the range noise; along it: the beam spacing at the door's edges as well."""
        across = self.config.door_sigma_m * (1.0 + 0.02 * float(np.hypot(*z_body)))
        along = math.hypot(across, sighting.along_sigma_m)
        c, s = math.cos(sighting.direction_rad), math.sin(sighting.direction_rad)
        rot = np.array([[c, -s], [s, c]])
        cov = rot @ np.diag([along**2, across**2]) @ rot.T
        base = gtsam.noiseModel.Gaussian.Covariance(cov)
        return gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(1.5), base)

    def _associate(self, z_body: np.ndarray, direction_rad: float) -> int | None:
        """The one map door within the gate of the sighting, by position and line direction."""
        yaw = self.pose[2]
        c, s = math.cos(yaw), math.sin(yaw)
        world = self.pose[:2] + np.array([c * z_body[0] - s * z_body[1], s * z_body[0] + c * z_body[1]])
        r = float(np.hypot(*z_body))
        spread = self.cov[2, 2] * r * r + self.config.door_sigma_m**2 + self.config.door_gate_floor_m**2
        cov = self.cov[:2, :2] + spread * np.eye(2)
        inv = np.linalg.inv(cov)
        hits = []
        for i in self.map.doors_near(world, 3.0 * math.sqrt(np.trace(cov)) + 2.0):
            door = self.map.doors[i]
            d = world - door.centre_m
            turn = abs(float(wrap_angle(2.0 * (direction_rad + yaw - door.direction_rad)))) / 2.0
            if float(d @ inv @ d) < CHI2_2DOF_999 and turn < math.radians(10.0) + 3.0 * math.sqrt(
                self.cov[2, 2]
            ):
                hits.append(i)
        return hits[0] if len(hits) == 1 else None

    def _walls(
        self, key: int, ranges: np.ndarray, angles: np.ndarray, graph: gtsam.NonlinearFactorGraph
    ) -> bool:
        if self.path_m - self._wall_at_m < self.config.wall_every_m:
            return False
        scan_dir = self.walls.scan_orientation_rad(ranges, angles)
        if scan_dir is None:
            return False
        map_dir = self.walls.map_orientation_rad(
            self.map.wall_p1, self.map.wall_p2, self.pose[:2], self.config.wall_radius_m
        )
        if map_dir is None:
            return False
        yaw = heading_from_walls(scan_dir, map_dir, self.pose[2])
        if abs(float(wrap_angle(yaw - self.pose[2]))) > self.config.wall_gate_rad + 3.0 * math.sqrt(
            self.cov[2, 2]
        ):
            return False
        graph.add(self._heading(key, yaw))
        self._wall_at_m = self.path_m
        return True

    def _heading(self, key: int, yaw_rad: float) -> gtsam.Factor:
        return heading_factor(X(key), yaw_rad, _huber([self.config.wall_sigma_rad]))

    def wall_heading(self, yaw_rad: float) -> None:
        """A heading from the wall orientation found elsewhere, queued for the next scan's pose."""
        self._pending.add(self._heading(self.key + 1, yaw_rad))

    def _update(self, graph: gtsam.NonlinearFactorGraph, guess: np.ndarray) -> None:
        values = gtsam.Values()
        values.insert(X(self.key), gtsam.Pose2(*guess))
        stamps = gtsam.FixedLagSmootherKeyTimestampMap()
        stamps.insert((X(self.key), self.path_m))
        self.smoother.update(graph, values, stamps)
        p = self.smoother.calculateEstimatePose2(X(self.key))
        self.pose = np.array([p.x(), p.y(), p.theta()])
        local = np.asarray(self.smoother.marginalCovariance(X(self.key)))
        c, s = math.cos(self.pose[2]), math.sin(self.pose[2])
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        self.cov = rot @ local @ rot.T  # gtsam's Pose2 covariance is in the body frame

    def estimate_of(self, key: int) -> np.ndarray | None:
        """The smoothed pose of an earlier key, while it is inside the window."""
        estimate = self.smoother.calculateEstimate()
        if not estimate.exists(X(key)):
            return None
        p = estimate.atPose2(X(key))
        return np.array([p.x(), p.y(), p.theta()])


# ------------------------------------------------------------------------------------------ the core
class OutdoorCore:
    """Service core: ``odom``, ``gyro``, ``scan``, ``gnss`` and ``initial_pose`` in; ``pose`` and ``alert``
    out. Scans are used at the first odometry after their last beam, motion-compensated to it."""

    def __init__(self, robot: str, outdoor_map: OutdoorMap, config: OutdoorConfig | None = None) -> None:
        self.robot = robot
        self.estimator = OutdoorEstimator(outdoor_map, config)
        gnss = self.estimator.config.gnss
        self.plane = LocalTangentPlane(gnss) if gnss.origin_deg else None
        self._increments = IncrementBuilder()
        self._alerted = False

    def inputs(self) -> dict[str, type[Message]]:
        r = self.robot
        return {
            st.robot_key(r, "odom"): WheelOdometry,
            st.robot_key(r, "gyro"): GyroRate,
            st.robot_key(r, "scan"): LaserScan,
            st.robot_key(r, "gnss"): GnssFix,
            st.robot_key(r, "initial_pose"): InitialPose,
        }

    def handle(self, key: str, msg: Message) -> list[Output]:
        stream = key.rsplit("/", 1)[-1]
        if stream == "gyro":
            self._increments.gyro(msg.angle_rad, msg.valid)  # type: ignore[attr-defined]
        elif stream == "initial_pose":
            self.estimator.start(np.array([msg.x_m, msg.y_m, msg.yaw_rad]))  # type: ignore[attr-defined]
        elif stream == "odom":
            return self._odometry(msg)  # type: ignore[arg-type]
        elif stream == "scan" and self.estimator.started:
            self.estimator.queue_scan(np.asarray(msg.ranges_m), _angles(msg), beam_stamps_ns(msg))  # type: ignore[arg-type]
        elif stream == "gnss" and self.estimator.started and self.plane is not None:
            self._gnss(msg)  # type: ignore[arg-type]
        return []

    def _gnss(self, fix: GnssFix) -> None:
        if fix.fix_type == 0:
            return
        xy = self.plane.to_map(fix.latitude_deg, fix.longitude_deg, fix.altitude_m)  # type: ignore[union-attr]
        cov = list(fix.position_covariance)
        sigma = math.sqrt(max(cov[0], cov[4], 0.0)) if len(cov) == 9 else None
        self.estimator.dgps(xy, sigma)

    def _odometry(self, msg: WheelOdometry) -> list[Output]:
        inc = self._increments.odometry(
            list(msg.wheel_distance_m), msg.steering_angle_rad, msg.header.stamp_ns
        )
        if inc is None or not self.estimator.started:
            return []
        self.estimator.odometry(inc, msg.header.stamp_ns)
        self.estimator.flush_scans()
        est = self.estimator
        header = Header(stamp_ns=msg.header.stamp_ns, frame_id="map", robot=self.robot)
        out = [
            Output(
                "pose",
                PoseEstimate(
                    header=header,
                    x_m=est.pose[0],
                    y_m=est.pose[1],
                    yaw_rad=est.pose[2],
                    covariance=est.cov.ravel().tolist(),
                ),
            )
        ]
        if est.sigma_m > est.config.alert_sigma_m and not self._alerted:
            self._alerted = True
            text = f"position sigma {est.sigma_m:.2f} m over the bound {est.config.alert_sigma_m:.2f} m: stop"
            out.append(
                Output("alert", Alert(header=header, code="pose.uncertain", text=text, source="outdoor"))
            )
        return out


def beam_stamps_ns(scan: LaserScan) -> np.ndarray:
    """Each beam's time: the header stamp plus its offset (all the header's if the scan has none)."""
    n = len(scan.ranges_m)
    offsets = np.asarray(scan.beam_time_offset_us, np.int64)
    if len(offsets) != n:
        offsets = np.zeros(n, np.int64)
    return scan.header.stamp_ns + offsets * 1000


def run(ctx: ServiceContext) -> None:
    """``sextant run outdoor``: the ``[outdoor]`` table; ``map_path`` names the given map (DXF)."""
    config = ctx.table(OutdoorConfig)
    if not config.map_path:
        raise ConfigError(f"{ctx.config_path} [outdoor]: map_path is required (the given map, a DXF)")
    outdoor_map = OutdoorMap(read_dxf(config.map_path))
    log.info(
        "map %s: %d doors, %d wall lines", config.map_path, len(outdoor_map.doors), len(outdoor_map.wall_p1)
    )
    run_core(ctx, OutdoorCore(ctx.robot, outdoor_map, config))


def _angles(scan: LaserScan) -> np.ndarray:
    n = len(scan.ranges_m)
    if len(scan.angles_rad) == n:
        return np.asarray(scan.angles_rad, float)
    return scan.angle_min_rad + scan.angle_increment_rad * np.arange(n)
