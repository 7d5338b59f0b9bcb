"""``sextant eval outdoor --track 50|250|520 --runs N``: door-to-door drives on the simulated campus.

For each seed a campus is generated (``make_campus``); the Ackermann robot starts in the doorway of the
track's first door (the estimator is told that pose with 5 cm / 1 degree error, as a real start from a
door is never exact) and is driven by the transport mission's core (``services/mission/transport.py``,
pure pursuit on the ESTIMATE, stopping when the estimate says it has reached the target door or when
the position sigma exceeds the mission's bound, as ``sextant run transport`` does). Scans reach the
estimator as the service gets them: queued, then used at the next odometry, motion-compensated
with the odometry trail. The estimator gets only the
given map (``make_campus``'s ``given``: CAD error, missing and extra objects), odometry, the gyro and
scans. Slip: sand 30 %, mud 40 %, gravel 8 % on one front wheel at a time; bumps 4 cm high across the
road where the campus has them. These are labelled in the JSON's ``conditions``.

Figures, as the seed's Table 1 and Table 2: the error (truth - estimate) at the target in x and y,
extrema, means and standard deviations of dx, dy, |dx|, |dy| and the Euclidean error; the distance
travelled until the error first exceeds 10, 30, 50 and 100 cm; the door-entry rate (the true position
within ``(door width - robot width) / 2`` of the door centre along the door line; a run stopped by the
uncertainty bound is a failed entry with its reason). Side by side, on the same data: the Kalman-only
fusion and gyrodometry without the laser (the seed's Figure 4), plotted to ``OUT.png``.

Doors (the seed's "detected in 98 % of the scans where a door is visible"): per scan and true door,
the door is *visible* if, on the TRUE world, its centre is 1-30 m from the laser and in its field of
view, at least 4 beams pass through the opening and at least 3 fall on 0.6 m of wall on each side,
and no object blocks the lines of sight to the opening and to that wall (``DoorVisibility``); it is
*detected* if a sighting lies within 0.5 m of its centre. Views that are in view and unoccluded but
not resolved by the beams are reported beside it, by range band. A sighting more than 1 m from every
true door is a false door (reported per scan, and how many of them were associated with a map door).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from sextant.drivers.sim.inertial import FibreOpticGyro, FogConfig
from sextant.drivers.sim.kinematics import Ackermann, AckermannConfig, Bump, SlipZone, Terrain
from sextant.drivers.sim.laser import LaserConfig, Lms291
from sextant.drivers.sim.venues.campus import make_campus
from sextant.paths import git_commit
from sextant.schemas import LaserScan, PoseEstimate, VelocityCommand
from sextant.services.estimator.outdoor import (
    OutdoorConfig,
    OutdoorEstimator,
    OutdoorMap,
    ScanResult,
    beam_stamps_ns,
)
from sextant.services.estimator.outdoor_features import DoorConfig
from sextant.services.estimator.outdoor_odometry import (
    DeadReckoning,
    Gyrodometry,
    IncrementBuilder,
    KalmanOdometry,
)
from sextant.services.mission.transport import Phase, TransportConfig, TransportCore
from sextant.world.geometry import Pose2, wrap_angle
from sextant.world.map import Track, WorldMap

log = logging.getLogger(__name__)

HELP = "outdoor transport: door-to-door drives, error at the target door (issue 8)"
NS = 1_000_000_000
STEP_S = 0.01
ODOM_EVERY = 5  # 20 Hz
SCAN_EVERY = 20  # 5 Hz, the seed's processing rate
CRUISE_MPS = 1.0
APPROACH_MPS = 0.3
LOOKAHEAD_M = 2.0
APPROACH_ZONE_M = 3.0
ROBOT_WIDTH_M = 0.8
SLIP = {"sand": 0.3, "mud": 0.4, "gravel": 0.08}
BUMP_HEIGHT_M = 0.04
START_ERROR = (0.05, math.radians(1.0))
BOUNDS_CM = (10, 30, 50, 100)


@dataclass
class RunResult:
    seed: int
    track_m: float
    error_xy_m: tuple[float, float] = (math.nan, math.nan)
    kalman_error_xy_m: tuple[float, float] = (math.nan, math.nan)
    gyrodometry_error_xy_m: tuple[float, float] = (math.nan, math.nan)
    entered: bool = False
    reason: str = ""
    exceed_m: dict[str, float] = field(default_factory=dict)
    scans: int = 0
    door_views: dict[int, list[int]] = field(default_factory=dict)  # range band: [visible, detected]
    door_views_unresolved: dict[int, list[int]] = field(default_factory=dict)  # all in view, resolved or not
    false_sightings: int = 0
    false_used: int = 0
    profile: list[tuple[float, float, float, float]] = field(default_factory=list)  # path, full, gd, kf


def terrain_of(world: WorldMap) -> Terrain:
    """Slip zones and bumps from the campus's ground patches (the truth's, not the given map's)."""
    zones, bumps = [], []
    for patch in world.ground:
        poly = np.asarray(patch.polygon_m, float)
        if patch.material in SLIP:
            zones.append(SlipZone(poly, SLIP[patch.material]))
        elif patch.material == "bumps":
            a, b = poly[0], poly[3]  # across the road
            for u in np.linspace(0.05, 0.95, 12):
                c = a + u * (b - a) + 0.5 * (poly[1] - poly[0])
                bumps.append(Bump(float(c[0]), float(c[1]), 0.3, BUMP_HEIGHT_M))
    return Terrain(slip_zones=zones, bumps=bumps)


def _mission_config(track: Track) -> TransportConfig:
    """The transport mission as the service runs it (its default bound on the position sigma)."""
    return TransportConfig(
        map_path="<given map>",
        track=track.name,
        cruise_mps=CRUISE_MPS,
        door_mps=APPROACH_MPS,
        door_zone_m=APPROACH_ZONE_M,
        lookahead_m=LOOKAHEAD_M,
    )


def _track(world: WorldMap, length_m: float) -> Track:
    return min(world.tracks, key=lambda t: abs(t.length_m - length_m))


def _door_entered(world: WorldMap, target: np.ndarray, truth: Pose2) -> bool:
    door = min(world.doors(), key=lambda d: math.dist(d.centre_m, target))
    u = np.subtract(door.p2_m, door.p1_m) / door.width_m
    lateral = abs(float(np.dot(np.array([truth.x_m, truth.y_m]) - np.array(door.centre_m), u)))
    return lateral <= 0.5 * (door.width_m - ROBOT_WIDTH_M)


def run_once(seed: int, track_m: float, config: OutdoorConfig | None = None) -> RunResult:
    venue = make_campus(seed=seed)
    world, given = venue.world, venue.given
    track = _track(given, track_m)
    rng = np.random.default_rng(seed)
    p0, p1 = np.asarray(track.points_m[0]), np.asarray(track.points_m[1])
    start = Pose2(float(p0[0]), float(p0[1]), math.atan2(p1[1] - p0[1], p1[0] - p0[0]))
    streams = [np.random.default_rng(s) for s in rng.integers(0, 2**63, 4)]
    drive = Ackermann(AckermannConfig(), streams[0], start, 0, terrain_of(world))
    gyro = FibreOpticGyro(FogConfig(), streams[1])
    laser = Lms291(LaserConfig(mount_x_m=1.3), world.laser_segments(), streams[2])
    guess = np.array([start.x_m, start.y_m, start.yaw_rad]) + streams[3].normal(
        0.0, [START_ERROR[0], START_ERROR[0], START_ERROR[1]]
    )
    est = OutdoorEstimator(OutdoorMap(given), config)
    est.start(guess)
    baselines = {"gd": DeadReckoning(Gyrodometry(), guess), "kf": DeadReckoning(KalmanOdometry(), guess)}
    mission = TransportCore.from_map("r1", given, _mission_config(track), f"campus seed {seed}")
    return _drive(seed, track, drive, gyro, laser, est, baselines, world, mission)


def _drive(
    seed: int,
    track: Track,
    drive: Ackermann,
    gyro: FibreOpticGyro,
    laser: Lms291,
    est: OutdoorEstimator,
    baselines: dict[str, DeadReckoning],
    world: WorldMap,
    mission: TransportCore,
) -> RunResult:
    visibility = DoorVisibility(world, est.config.mount_x_m)
    result = RunResult(seed, track.length_m)
    builder = IncrementBuilder()
    mission.start(drive.stamp_ns)
    cmd = _steer(mission, est, drive.stamp_ns) or VelocityCommand()
    path_m, last_xy, k = 0.0, np.array([drive.pose.x_m, drive.pose.y_m]), 0
    max_steps = int((track.length_m / APPROACH_MPS * 0.5 + 120) / STEP_S)
    while k < max_steps:
        truth = drive.step(STEP_S, cmd)
        k += 1
        builder.gyro(gyro.measure(drive.stamp_ns, STEP_S, truth.angular_radps).angle_rad)
        if k % SCAN_EVERY == 0:
            scan = laser.measure(drive.stamp_ns - int(laser.scan_duration_s * NS), drive.pose_at)
            est.queue_scan(np.asarray(scan.ranges_m), _angles(scan), beam_stamps_ns(scan))
        if k % ODOM_EVERY:
            continue
        odom = drive.measure()
        inc = builder.odometry(list(odom.wheel_distance_m), odom.steering_angle_rad, drive.stamp_ns)
        if inc is None:
            continue
        est.odometry(inc, drive.stamp_ns)
        for scan_result in est.flush_scans():
            _count_doors(result, scan_result, drive.pose, visibility)
        for dr in baselines.values():
            dr.update(inc)
        xy = np.array([drive.pose.x_m, drive.pose.y_m])
        path_m += float(np.hypot(*(xy - last_xy)))
        last_xy = xy
        _profile(result, path_m, xy, est.pose, baselines)
        cmd = _steer(mission, est, drive.stamp_ns) or cmd
        if mission.phase == Phase.STOPPED:
            result.reason = f"stopped: position sigma {est.sigma_m:.2f} m over the bound"
            break
        if not mission.running:
            break
    else:
        result.reason = "timeout"
    _finish(result, drive.pose, est.pose, baselines, world, np.asarray(track.points_m[-1]))
    return result


def _steer(mission: TransportCore, est: OutdoorEstimator, stamp_ns: int) -> VelocityCommand | None:
    """The mission's command for the estimate, as the service gets it on ``pose``."""
    pose = PoseEstimate(x_m=est.pose[0], y_m=est.pose[1], yaw_rad=est.pose[2], covariance=est.cov.ravel())
    pose.header.stamp_ns = stamp_ns
    cmds = [o.msg for o in mission.handle("sx/r1/pose", pose) if o.stream == "cmd_vel"]
    return cmds[-1] if cmds else None  # type: ignore[return-value]


def _angles(scan: LaserScan) -> np.ndarray:
    return scan.angle_min_rad + scan.angle_increment_rad * np.arange(len(scan.ranges_m))


VISIBLE_RANGE_M = 30.0  # LaserConfig.range_at_10pct_m: the LMS 291 still sees a dark facade there
BEAM_SPACING_RAD = math.radians(0.5)
MIN_OPENING_BEAMS = 4  # beams through the opening: a gap, not a missing return
SIDE_WALL_M = 0.6  # wall seen on both sides of the opening (a gap needs an edge on each side) ...
MIN_SIDE_BEAMS = 3  # ... by at least three beams each: fewer points make no line
MATCH_M = 0.5  # a sighting within this of a true door's centre is that door
FALSE_M = 1.0  # a sighting farther than this from every true door is a false door
RANGE_BANDS_M = (0.0, 5.0, 10.0, 15.0, 20.0, 30.0)


class DoorVisibility:
    """Which true doors a scan can show, judged on the TRUE world: the opening's centre in range and in
    the field of view, at least ``MIN_OPENING_BEAMS`` beams through the opening and ``MIN_SIDE_BEAMS``
    on ``SIDE_WALL_M`` of wall on each side of it (sampling, not the detector's thresholds), and the
    lines of sight to the opening and to ``SIDE_WALL_M`` of wall on both sides free of any
    other object (cars, trees, bushes, other buildings)."""

    def __init__(self, world: WorldMap, mount_x_m: float) -> None:
        segs = world.laser_segments()
        self.p1, self.p2 = np.asarray(segs.p1, float), np.asarray(segs.p2, float)
        self.mount_x_m = mount_x_m
        self.doors = []
        for d in world.doors():
            a, b = np.asarray(d.p1_m, float), np.asarray(d.p2_m, float)
            u = (b - a) / np.hypot(*(b - a))
            opening = [a + 0.15 * u, 0.5 * (a + b), b - 0.15 * u]
            walls = [a - 0.3 * u, a - SIDE_WALL_M * u, b + 0.3 * u, b + SIDE_WALL_M * u]
            self.doors.append((0.5 * (a + b), a, b, np.array(opening), np.array(walls)))

    def visible(self, truth: Pose2) -> list[tuple[int, float, bool]]:
        """(door index, range, resolved) of the doors in range, in view and not occluded; ``resolved``:
        enough beams fall on the opening and the wall beside it to show the break."""
        c, s = math.cos(truth.yaw_rad), math.sin(truth.yaw_rad)
        laser = np.array([truth.x_m + self.mount_x_m * c, truth.y_m + self.mount_x_m * s])
        out = []
        for i, (centre, a, b, opening, walls) in enumerate(self.doors):
            dist = float(np.hypot(*(centre - laser)))
            if not 1.0 < dist < VISIBLE_RANGE_M:
                continue
            targets = np.vstack([opening, walls])
            bearing = np.arctan2(targets[:, 1] - laser[1], targets[:, 0] - laser[0]) - truth.yaw_rad
            if np.any(np.abs(wrap_angle(bearing)) >= 0.5 * math.pi):
                continue
            if self._clear(laser, opening, 1e-6) and self._clear(laser, walls, 0.05):
                out.append((i, dist, self._sampled(laser, a, b, walls)))
        return out

    @staticmethod
    def _sampled(laser: np.ndarray, a: np.ndarray, b: np.ndarray, walls: np.ndarray) -> bool:
        """Enough 0.5-degree beams fall on the opening and on the wall on each side of it to show it."""

        def beams(p: np.ndarray, q: np.ndarray) -> float:
            span = math.atan2(p[1] - laser[1], p[0] - laser[0]) - math.atan2(q[1] - laser[1], q[0] - laser[0])
            return abs(float(wrap_angle(span))) / BEAM_SPACING_RAD

        sides = min(beams(a, walls[1]), beams(b, walls[3]))
        return beams(a, b) >= MIN_OPENING_BEAMS and sides >= MIN_SIDE_BEAMS

    def _clear(self, origin: np.ndarray, targets: np.ndarray, end_tol_m: float) -> bool:
        """No segment crosses the rays from ``origin`` to ``targets`` short of ``end_tol_m`` before them."""
        r = targets - origin  # (k, 2)
        d = self.p2 - self.p1  # (n, 2)
        w = self.p1 - origin
        den = r[:, None, 0] * d[None, :, 1] - r[:, None, 1] * d[None, :, 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (w[None, :, 0] * d[None, :, 1] - w[None, :, 1] * d[None, :, 0]) / den
            u = (w[None, :, 0] * r[:, None, 1] - w[None, :, 1] * r[:, None, 0]) / den
        t_max = 1.0 - end_tol_m / np.hypot(*r.T)
        hit = (np.abs(den) > 1e-12) & (t > 1e-6) & (t < t_max[:, None]) & (u >= 0.0) & (u <= 1.0)
        return not bool(hit.any())


def _count_doors(result: RunResult, scan: ScanResult, truth: Pose2, vis: DoorVisibility) -> None:
    """Per visible door, whether a sighting lies on it; per sighting, whether it is on any true door."""
    c, s = math.cos(truth.yaw_rad), math.sin(truth.yaw_rad)
    body = np.asarray(scan.sightings_body_m, float).reshape(-1, 2)
    world = np.column_stack(
        [truth.x_m + c * body[:, 0] - s * body[:, 1], truth.y_m + s * body[:, 0] + c * body[:, 1]]
    )
    result.scans += 1
    for i, dist, resolved in vis.visible(truth):
        band = int(np.searchsorted(RANGE_BANDS_M, dist, side="right") - 1)
        hit = bool(len(world)) and float(np.min(np.hypot(*(world - vis.doors[i][0]).T))) < MATCH_M
        for views in (result.door_views if resolved else {}, result.door_views_unresolved):
            row = views.setdefault(band, [0, 0])
            row[0] += 1
            row[1] += hit
    centres = np.array([d[0] for d in vis.doors]).reshape(-1, 2)
    for k, p in enumerate(world):
        if not len(centres) or float(np.min(np.hypot(*(centres - p).T))) > FALSE_M:
            result.false_sightings += 1
            result.false_used += scan.sightings_used[k]


def _profile(
    result: RunResult,
    path_m: float,
    truth_xy: np.ndarray,
    pose: np.ndarray,
    baselines: dict[str, DeadReckoning],
) -> None:
    err = float(np.hypot(*(truth_xy - pose[:2])))
    for bound in BOUNDS_CM:
        if err > bound / 100.0 and str(bound) not in result.exceed_m:
            result.exceed_m[str(bound)] = path_m
    if not result.profile or path_m - result.profile[-1][0] >= 10.0:
        gd = float(np.hypot(*(truth_xy - baselines["gd"].pose[:2])))
        kf = float(np.hypot(*(truth_xy - baselines["kf"].pose[:2])))
        result.profile.append((path_m, err, gd, kf))


def _finish(
    result: RunResult,
    truth: Pose2,
    pose: np.ndarray,
    baselines: dict[str, DeadReckoning],
    world: WorldMap,
    target: np.ndarray,
) -> None:
    t = np.array([truth.x_m, truth.y_m])
    result.error_xy_m = tuple(t - pose[:2])
    result.gyrodometry_error_xy_m = tuple(t - baselines["gd"].pose[:2])
    result.kalman_error_xy_m = tuple(t - baselines["kf"].pose[:2])
    result.entered = not result.reason and _door_entered(world, target, truth)
    if not result.entered and not result.reason:
        result.reason = "missed the door"


# --------------------------------------------------------------------------------------- statistics
def table1(errors_m: np.ndarray) -> dict[str, Any]:
    """The seed's Table 1 in cm: extrema, means and standard deviations of dx, dy, |dx|, |dy|, |d|."""
    cm = np.asarray(errors_m, float).reshape(-1, 2) * 100.0
    cols = {"dx": cm[:, 0], "dy": cm[:, 1], "abs_dx": np.abs(cm[:, 0]), "abs_dy": np.abs(cm[:, 1])}
    cols["euclid"] = np.hypot(cm[:, 0], cm[:, 1])
    out: dict[str, Any] = {
        "min_dx": float(cm[:, 0].min()),
        "max_dx": float(cm[:, 0].max()),
        "min_dy": float(cm[:, 1].min()),
        "max_dy": float(cm[:, 1].max()),
    }
    out["mean"] = {k: float(v.mean()) for k, v in cols.items()}
    out["std"] = {k: float(v.std(ddof=1)) if len(v) > 1 else 0.0 for k, v in cols.items()}
    return out


def table2(runs: list[RunResult]) -> dict[str, Any]:
    """Distance travelled until the error first exceeds each bound: min and mean over the runs that did."""
    out = {}
    for bound in BOUNDS_CM:
        d = [r.exceed_m[str(bound)] for r in runs if str(bound) in r.exceed_m]
        out[f"{bound}cm"] = {
            "runs_exceeding": len(d),
            "min_m": float(min(d)) if d else None,
            "mean_m": float(np.mean(d)) if d else None,
        }
    return out


def _door_views(runs: list[RunResult], unresolved: bool = False) -> dict[str, dict[str, Any]]:
    """Visible door views and the share detected, in all and per range band of the door's centre."""
    out = {}
    total = [0, 0]
    for band in range(len(RANGE_BANDS_M) - 1):
        tables = [r.door_views_unresolved if unresolved else r.door_views for r in runs]
        seen = sum(t.get(band, [0, 0])[0] for t in tables)
        hit = sum(t.get(band, [0, 0])[1] for t in tables)
        total[0] += seen
        total[1] += hit
        name = f"{RANGE_BANDS_M[band]:.0f}-{RANGE_BANDS_M[band + 1]:.0f}m"
        out[name] = {"visible": seen, "detected": hit, "rate": hit / seen if seen else None}
    out["all"] = {
        "visible": total[0],
        "detected": total[1],
        "rate": total[1] / total[0] if total[0] else None,
    }
    return out


def metrics(runs: list[RunResult], track_m: float) -> dict[str, Any]:
    full = np.array([r.error_xy_m for r in runs])
    euclid_cm = np.hypot(*full.T) * 100.0
    views = _door_views(runs)
    scans = sum(r.scans for r in runs)
    return {
        "track_m": track_m,
        "runs": len(runs),
        "mean_error_cm": float(euclid_cm.mean()),
        "std_error_cm": float(euclid_cm.std(ddof=1)) if len(runs) > 1 else 0.0,
        "max_error_cm": float(euclid_cm.max()),
        "door_success_rate": sum(r.entered for r in runs) / len(runs),
        "door_detection_rate": views["all"]["rate"],
        "door_detection": views,
        "door_detection_in_view_any": _door_views(runs, unresolved=True),
        "false_doors_per_scan": sum(r.false_sightings for r in runs) / scans if scans else None,
        "false_doors_used": sum(r.false_used for r in runs),
        "scans": scans,
        "table1": table1(full),
        "table1_kalman_only": table1(np.array([r.kalman_error_xy_m for r in runs])),
        "table1_gyrodometry_only": table1(np.array([r.gyrodometry_error_xy_m for r in runs])),
        "table2": table2(runs),
        "failures": [{"seed": r.seed, "reason": r.reason} for r in runs if not r.entered],
        "per_run": [
            {
                "seed": r.seed,
                "error_xy_cm": [100.0 * v for v in r.error_xy_m],
                "kalman_error_xy_cm": [100.0 * v for v in r.kalman_error_xy_m],
                "gyrodometry_error_xy_cm": [100.0 * v for v in r.gyrodometry_error_xy_m],
                "entered": r.entered,
                "reason": r.reason,
                "exceed_m": r.exceed_m,
            }
            for r in runs
        ],
    }


# ------------------------------------------------------------------------------------------ command
def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--track", type=float, choices=(50.0, 250.0, 520.0), default=50.0)
    p.add_argument("--runs", type=int, default=5)
    p.add_argument("--first-seed", type=int, default=1000, help="reported figures use seeds >= 1000")
    p.add_argument("--json", type=Path, required=True)
    p.add_argument(
        "--bare-door-lines",
        action="store_true",
        help="doors on the bare Hough cells, without the line refit (the detector before issue 8's fix)",
    )


def run(args: argparse.Namespace) -> int:
    wall0 = time.perf_counter()
    seeds = list(range(args.first_seed, args.first_seed + args.runs))
    config = OutdoorConfig(doors=DoorConfig(refine_lines=not args.bare_door_lines))
    runs = []
    for seed in seeds:
        runs.append(run_once(seed, args.track, config))
        r = runs[-1]
        log.info("seed %d: error %.1f cm, %s", seed, 100 * math.hypot(*r.error_xy_m), r.reason or "entered")
    out = metrics(runs, args.track)
    out["conditions"] = _conditions(seeds, config, time.perf_counter() - wall0)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=2))
    _plot(runs, args.json.with_suffix(".png"))
    _print_table(out)
    return 0


def _conditions(seeds: list[int], config: OutdoorConfig, wall_s: float) -> dict[str, Any]:
    return {
        "seeds": seeds,
        "git_commit": git_commit(),
        "wall_clock_s": wall_s,
        "perfect_map": False,
        "drive": asdict(AckermannConfig()),
        "gyro": asdict(FogConfig()),
        "laser": {"mount_x_m": 1.3, "scan_rate_hz": 1 / (SCAN_EVERY * STEP_S)},
        "slip_fraction": SLIP,
        "bump_height_m": BUMP_HEIGHT_M,
        "start_error": {"sigma_m": START_ERROR[0], "sigma_rad": START_ERROR[1]},
        "estimator": asdict(config),
        "mission": {k: v for k, v in asdict(_mission_config(Track("", ()))).items() if k != "track"},
        "door_visibility": {
            "range_m": [1.0, VISIBLE_RANGE_M],
            "min_opening_beams": MIN_OPENING_BEAMS,
            "side_wall_m": SIDE_WALL_M,
            "min_side_beams": MIN_SIDE_BEAMS,
            "match_m": MATCH_M,
            "false_door_m": FALSE_M,
            "occlusion": "rays to the opening and the side walls against the true world",
        },
        "speed_mps": CRUISE_MPS,
    }


PLOT_W, PLOT_H, PLOT_MARGIN = 640, 360, 50
METHODS = (("doors + walls", (180, 110, 40)), ("gyrodometry", (40, 140, 230)), ("Kalman only", (40, 40, 200)))


def _plot(runs: list[RunResult], path: Path) -> None:
    """Position error over distance travelled per method and run (the seed's Figure 4), with OpenCV."""
    img = np.full((PLOT_H, PLOT_W, 3), 255, np.uint8)
    profiles = [np.array(r.profile) for r in runs if r.profile]
    if not profiles:
        return
    x_max = max(float(p[:, 0].max()) for p in profiles) or 1.0
    y_max = max(float(p[:, 1:].max()) for p in profiles) * 100.0 or 1.0
    sx = (PLOT_W - 2 * PLOT_MARGIN) / x_max
    sy = (PLOT_H - 2 * PLOT_MARGIN) / y_max
    font = cv2.FONT_HERSHEY_SIMPLEX
    for i, (label, color) in enumerate(METHODS):
        for prof in profiles:
            pts = np.column_stack(
                [PLOT_MARGIN + prof[:, 0] * sx, PLOT_H - PLOT_MARGIN - prof[:, 1 + i] * 100.0 * sy]
            ).astype(np.int32)
            cv2.polylines(img, [pts], False, color, 1, cv2.LINE_AA)
        cv2.putText(img, label, (PLOT_W - 170, 25 + 18 * i), font, 0.45, color, 1, cv2.LINE_AA)
    cv2.line(
        img, (PLOT_MARGIN, PLOT_H - PLOT_MARGIN), (PLOT_W - PLOT_MARGIN, PLOT_H - PLOT_MARGIN), (0, 0, 0), 1
    )
    cv2.line(img, (PLOT_MARGIN, PLOT_MARGIN), (PLOT_MARGIN, PLOT_H - PLOT_MARGIN), (0, 0, 0), 1)
    text = f"error [cm] up to {y_max:.0f}; distance [m] up to {x_max:.0f}"
    cv2.putText(img, text, (PLOT_MARGIN, PLOT_H - 15), font, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), img)


def _print_table(out: dict[str, Any]) -> None:
    rows = [
        ("full", out["table1"]),
        ("gyrodometry", out["table1_gyrodometry_only"]),
        ("Kalman", out["table1_kalman_only"]),
    ]
    lines = [
        f"track {out['track_m']:.0f} m, {out['runs']} runs: doors entered {out['door_success_rate']:.0%}"
    ]
    lines.append(f"{'method':12s} {'mean|d|':>8s} {'std|d|':>8s} {'mean|dx|':>9s} {'mean|dy|':>9s}  [cm]")
    for name, t in rows:
        m, s = t["mean"], t["std"]
        lines.append(
            f"{name:12s} {m['euclid']:8.1f} {s['euclid']:8.1f} {m['abs_dx']:9.1f} {m['abs_dy']:9.1f}"
        )
    loose = out["door_detection_in_view_any"]
    lines.append("doors in view and not occluded: resolved by the beams (the rate) | also unresolved")
    for band, row in out["door_detection"].items():
        rate = f"{row['rate']:.1%}" if row["rate"] is not None else "n/a"
        other = loose[band]
        wide = f"{other['rate']:.1%}" if other["rate"] is not None else "n/a"
        lines.append(
            f"  {band:>7s}: {row['visible']:6d} views, detected {rate:>6s}"
            f" | {other['visible']:6d} views, {wide:>6s}"
        )
    lines.append(
        f"false doors: {out['false_doors_per_scan']:.4f} per scan over {out['scans']} scans, "
        f"{out['false_doors_used']} of them associated with a map door"
    )
    for bound, row in out["table2"].items():
        lines.append(
            f"error > {bound}: {row['runs_exceeding']} runs, min {row['min_m']} m, mean {row['mean_m']} m"
        )
    print("\n".join(lines))  # the eval's table is its output
