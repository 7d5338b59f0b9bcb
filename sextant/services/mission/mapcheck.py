"""Does the laser agree with the map where the estimate puts the robot? A mission-side check.

The estimator's covariance says how sure it is, not whether it is right: converged beside the truth
(a moved sliding wall, a pillar taken for another, a bad initial click) it may say *localised* with a
small covariance and be centimetres to decimetres off, and the gate would let the robot print there.
So before a mark the mission lays the latest scan onto the map where the estimate says the laser
was (the pose topic's correction of odometry, at the scan's own time) and asks which small rigid
motion of the scan best puts its points on the map's walls and pillars: a robust point-to-line
least squares over the beams that end near a mapped surface (:func:`fit_scan`). Only directions the
scan constrains count (along a lone long wall nothing is measured); when the fitted correction of
the robot's position is over ``max_offset_m``, the laser and the map disagree and nothing is printed.

It uses only what a real robot has: the map, the scan, odometry and the pose topic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from sextant.schemas import LaserScan
from sextant.world.map import LASER_INVISIBLE, WorldMap


@dataclass(frozen=True)
class MapCheckConfig:
    """The ``[mission.map_check]`` table."""

    max_offset_m: float = 0.08
    """The laser disagrees when the fitted correction of the robot's position is over this. With the
    true pose one scan's fit says 15 mm typically, 40 mm at the 95th percentile and up to 70 mm (the
    laser's systematic error, CAD error, moved walls: 60 run-up starts each of tuning seeds 3 and 5):
    this catches an estimate wrong by a decimetre or more in a direction the scan sees, not one a
    few centimetres off (that stays the gate's job)."""
    max_range_m: float = 30.0
    """Beams up to here (further, the floor and wall tops show up when the floor tilts)."""
    capture_m: tuple[float, ...] = (0.3, 0.15, 0.08)
    """Per iteration, how near a mapped surface a beam must end to count (shrinking)."""
    max_incidence_rad: float = math.radians(30.0)
    """Beams meeting a surface further than this from its normal are not used (the beam's width
    makes an oblique beam read long, seed 000 §5.2)."""
    huber_m: float = 0.02
    """Residuals beyond this weigh less (material leaned on a pillar, a person beside a wall)."""
    min_beams: int = 30
    """Fewer beams near the map: nothing to check with (the check passes, saying so)."""
    residual_sigma_m: float = 0.02
    """What a beam's distance to the mapped surface scatters by (range noise, CAD error, beam width)."""
    range_offset_sigma_m: float = 0.015
    """The laser's constant range error (the LMS 2xx's systematic error), a prior on its fit."""
    min_information: float = 1.0 / 0.03**2
    """A direction is constrained when the fit's information along it reaches this (its sigma is
    3 cm or better); a correction along a weaker one is not counted."""
    sample_m: float = 0.01
    """Spacing of the points the map's surfaces are sampled at."""

    def validate(self) -> None:
        if self.max_offset_m <= 0 or self.max_range_m <= 0 or self.huber_m <= 0 or self.sample_m <= 0:
            raise ValueError("map_check: max_offset_m, max_range_m, huber_m, sample_m must be positive")
        if not self.capture_m or min(self.capture_m) <= 0:
            raise ValueError("map_check.capture_m: one or more positive distances")
        if self.min_beams < 3 or self.min_information <= 0:
            raise ValueError("map_check: min_beams at least 3, min_information positive")


@dataclass(frozen=True)
class MapFit:
    """The correction the scan asks for, at the robot, and whether it is small enough."""

    offset_m: float
    """Constrained part of the fitted correction of the robot's position."""
    yaw_rad: float
    beams: int
    """Beams that ended near the map in the last iteration."""
    ok: bool
    reason: str


class MapSurfaces:
    """The map's laser-visible surfaces as densely sampled points with their normals."""

    def __init__(self, world: WorldMap, sample_m: float = 0.01) -> None:
        points, normals = [], []
        for feature in world.features:
            if feature.kind in LASER_INVISIBLE:
                continue
            p1, p2 = feature.chord_segments(sample_m)
            for a, b in zip(p1, p2, strict=True):
                length = math.dist(a, b)
                if length < 1e-9:
                    continue
                n = max(2, math.ceil(length / sample_m) + 1)
                t = np.linspace(0.0, 1.0, n)[:, None]
                points.append(a + t * (b - a))
                d = (b - a) / length
                normals.append(np.tile([-d[1], d[0]], (n, 1)))
        if not points:
            raise ValueError("map_check: the map has no laser-visible walls or pillars")
        self.points_m = np.vstack(points)
        self.normals = np.vstack(normals)
        self.tree = cKDTree(self.points_m)


def scan_points(scan: LaserScan, laser_pose: np.ndarray, max_range_m: float) -> np.ndarray:
    """Scan end points (N x 2) in the map frame; ``laser_pose``: the laser's (x, y, yaw), or one
    such row per beam (the robot moves while the mirror turns)."""
    ranges = np.asarray(scan.ranges_m, float)
    if scan.angles_rad:
        angles = np.asarray(scan.angles_rad, float)
    else:
        angles = scan.angle_min_rad + scan.angle_increment_rad * np.arange(len(ranges))
    keep = np.isfinite(ranges) & (ranges > max(scan.range_min_m, 0.05)) & (ranges <= max_range_m)
    xyw = np.broadcast_to(np.asarray(laser_pose, float), (len(ranges), 3))[keep]
    bearing = xyw[:, 2] + angles[keep]
    r = ranges[keep]
    return np.column_stack([xyw[:, 0] + r * np.cos(bearing), xyw[:, 1] + r * np.sin(bearing)])


def fit_scan(
    surfaces: MapSurfaces,
    points_m: np.ndarray,
    laser_xy_m: tuple[float, float],
    robot_xy_m: tuple[float, float],
    cfg: MapCheckConfig,
) -> MapFit:
    """The small rigid motion (about the robot) that lays ``points_m`` best onto the map.

    A constant range offset of the laser is fitted beside it: an LMS 2xx reads centimetres long or
    short (its systematic error), which on a 180 degree scan of the walls ahead would otherwise
    look like the robot standing that much nearer to them."""
    centre, laser = np.asarray(robot_xy_m, float), np.asarray(laser_xy_m, float)
    beam = points_m - laser
    beam /= np.maximum(np.hypot(beam[:, 0], beam[:, 1]), 1e-9)[:, None]
    motion = np.zeros(4)  # tx, ty, yaw about the robot, range offset
    info = np.zeros((4, 4))
    used = 0
    for capture in cfg.capture_m:
        moved = _moved(points_m, beam, centre, motion)
        dist, idx = surfaces.tree.query(moved, distance_upper_bound=capture)
        near = np.isfinite(dist)
        # Oblique beams read long (the beam's width on the surface): only those near the normal.
        normal = surfaces.normals[np.minimum(idx, len(surfaces.normals) - 1)]
        facing = np.abs(np.einsum("ij,ij->i", normal, beam))
        near &= facing >= math.cos(cfg.max_incidence_rad)
        used = int(near.sum())
        if used < cfg.min_beams:
            return MapFit(0.0, 0.0, used, True, f"map check: only {used} beams near the map")
        n, p = surfaces.normals[idx[near]], moved[near]
        r = np.einsum("ij,ij->i", n, p - surfaces.points_m[idx[near]])
        w = np.minimum(1.0, cfg.huber_m / np.maximum(np.abs(r), 1e-9))
        arm = p - centre
        # d r / d (tx, ty, yaw, range offset): the normal, the normal on the lever arm's
        # perpendicular, the normal on the beam.
        jac = np.column_stack(
            [n, n[:, 1] * arm[:, 0] - n[:, 0] * arm[:, 1], np.einsum("ij,ij->i", n, beam[near])]
        )
        w = w / cfg.residual_sigma_m**2
        prior = np.diag(1.0 / np.array([0.1, 0.1, 0.02, cfg.range_offset_sigma_m]) ** 2)
        info = (jac * w[:, None]).T @ jac + prior
        grad = (jac * w[:, None]).T @ r + prior @ motion
        motion = motion + np.linalg.solve(info + 1e-6 * np.eye(4), -grad)
    # The translation's information with the yaw and the range offset marginalised out (the weak
    # prior on the motion itself only keeps a direction the scan does not see from wandering).
    schur = info[:2, :2] - info[:2, 2:] @ np.linalg.solve(info[2:, 2:], info[2:, :2])
    offset = _constrained_norm(motion[:2], schur, cfg.min_information)
    ok = offset <= cfg.max_offset_m
    reason = (
        "laser agrees with the map"
        if ok
        else f"laser disagrees with the map: the scan fits {offset * 1e3:.0f} mm away"
    )
    return MapFit(offset, float(motion[2]), used, ok, reason)


def _moved(points_m: np.ndarray, beam: np.ndarray, centre: np.ndarray, motion: np.ndarray) -> np.ndarray:
    c, s = math.cos(motion[2]), math.sin(motion[2])
    rotated = centre + (points_m - centre) @ np.array([[c, s], [-s, c]])
    return rotated + motion[:2] + beam * motion[3]


def _constrained_norm(t: np.ndarray, info: np.ndarray, min_information: float) -> float:
    """Length of ``t`` along the directions whose information reaches ``min_information``."""
    values, vectors = np.linalg.eigh(info)
    along = vectors.T @ t
    return float(np.linalg.norm(along[values >= min_information]))
