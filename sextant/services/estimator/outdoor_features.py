"""Laser features of the outdoor robot: doors by a modified Hough transform, main wall orientation by
angle histograms (``001_…`` §3.2).

- ``DoorDetector``: the Hough transform votes the scan's points into lines, but what it reports is
  not a segment: it is a *line break* of door width, a gap between two collinear wall pieces through
  which the beams see beyond the wall line (or nothing). Occluders in front of a wall (a tree, a car)
  also break the line, but their beams end before it, so they are rejected. Each accumulator peak
  is refitted to its points by total least squares before its inliers are taken: a long facade seen
  a fraction of a theta step off would otherwise split into two lines and lose its door.
- ``WallOrientation``: the directions of short chords between neighbouring points, folded modulo
  90 degrees (buildings are rectangular) and weighted by length, in a circular histogram. Only a peak
  ``peak_ratio`` times above the histogram's average counts: a wall long enough to be worth it.
  ``map_orientation_rad`` gives the same value from the map's walls near the estimated pose.

``motion_compensate`` moves each beam's point to one robot pose (the scan's beams span ~20 ms).

All functions are pure and vectorised over the 361 points of an LMS 291 scan.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

QUARTER = 0.5 * math.pi


@dataclass(frozen=True)
class DoorConfig:
    door_width_m: float = 1.5
    width_tolerance_m: float = 0.3
    max_range_m: float = 30.0
    theta_step_rad: float = math.radians(1.0)
    rho_step_m: float = 0.1
    min_votes: int = 12
    max_lines: int = 6
    inlier_m: float = 0.12
    min_side_points: int = 4
    side_length_m: float = 0.6
    beyond_m: float = 0.3  # a beam in the gap must end this far beyond the wall line (or not return)
    min_gap_beams: int = 2
    refine_lines: bool = True  # least-squares fit of each Hough line (False: the bare accumulator cell)

    def __post_init__(self) -> None:
        for name in ("door_width_m", "width_tolerance_m", "max_range_m", "theta_step_rad", "rho_step_m"):
            if getattr(self, name) <= 0:
                raise ValueError(f"DoorConfig.{name} must be positive")
        if self.width_tolerance_m >= self.door_width_m:
            raise ValueError("DoorConfig.width_tolerance_m must be smaller than door_width_m")
        if self.min_votes < 3 or self.max_lines < 1 or self.min_side_points < 2:
            raise ValueError("DoorConfig: min_votes >= 3, max_lines >= 1, min_side_points >= 2")


@dataclass(frozen=True)
class DoorSighting:
    """A door in the laser frame: its centre, the wall line's direction (mod pi) and its width.

    ``along_sigma_m`` is the uncertainty of the centre along the wall from the beam spacing at its edges.
    """

    centre_m: tuple[float, float]
    direction_rad: float
    width_m: float
    along_sigma_m: float = 0.0


def scan_points(
    ranges_m: np.ndarray, angles_rad: np.ndarray, max_range_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """(points (N, 2) of valid returns in the laser frame, mask of valid beams)."""
    r = np.asarray(ranges_m, float)
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(r) & (r > 0.05) & (r < max_range_m)
    a = np.asarray(angles_rad, float)
    return np.column_stack([r[ok] * np.cos(a[ok]), r[ok] * np.sin(a[ok])]), ok


class DoorDetector:
    def __init__(self, config: DoorConfig | None = None) -> None:
        self.config = config or DoorConfig()
        self._thetas = np.arange(0.0, math.pi, self.config.theta_step_rad)
        self._cos = np.cos(self._thetas).astype(np.float32)
        self._sin = np.sin(self._thetas).astype(np.float32)
        self._n_rho = int(2 * self.config.max_range_m / self.config.rho_step_m) + 2
        self._offsets = (self._n_rho * np.arange(len(self._thetas), dtype=np.int32))[None, :]

    def detect(self, ranges_m: np.ndarray, angles_rad: np.ndarray) -> list[DoorSighting]:
        cfg = self.config
        ranges, angles = np.asarray(ranges_m, float), np.asarray(angles_rad, float)
        pts, _ = scan_points(ranges, angles, cfg.max_range_m)
        if len(pts) < cfg.min_votes:
            return []
        cells = self._cells(pts)
        size = self._n_rho * len(self._thetas)
        votes = np.bincount(cells.ravel(), minlength=size)
        doors: list[DoorSighting] = []
        free = np.ones(len(pts), bool)
        for _ in range(cfg.max_lines):
            line = self._strongest_line(votes)
            if line is None:
                break
            theta, rho = self._refine(pts, free, *line) if cfg.refine_lines else line
            residual = np.abs(pts @ np.array([math.cos(theta), math.sin(theta)]) - rho)
            inliers = free & (residual < cfg.inlier_m)
            if not inliers.any():
                break
            free &= ~inliers
            # Withdraw the inliers' votes instead of re-voting the rest: the next line is the next peak.
            np.subtract.at(votes, cells[inliers].ravel(), 1)
            doors += self._breaks(pts[inliers], theta, rho, ranges, angles)
        return doors

    def _cells(self, pts: np.ndarray) -> np.ndarray:
        """Flat accumulator cell of every point for every theta: (N, T)."""
        cfg = self.config
        p = pts.astype(np.float32)
        rho = p[:, :1] * self._cos + p[:, 1:2] * self._sin
        cells = ((rho + np.float32(cfg.max_range_m)) * np.float32(1.0 / cfg.rho_step_m) + 0.5).astype(
            np.int32
        )
        return cells + self._offsets

    def _strongest_line(self, votes: np.ndarray) -> tuple[float, float] | None:
        """The (theta, rho) cell of the Hough accumulator with the most votes, if it has enough."""
        cfg = self.config
        best = int(votes.argmax())
        if votes[best] < cfg.min_votes:
            return None
        t_idx, r_idx = divmod(best, self._n_rho)
        return float(self._thetas[t_idx]), r_idx * cfg.rho_step_m - cfg.max_range_m

    def _refine(self, pts: np.ndarray, free: np.ndarray, theta: float, rho: float) -> tuple[float, float]:
        """The Hough cell's line fitted to its points by total least squares, twice: a wall 20 m long
        seen a fraction of a theta step off would otherwise split into two lines at its far end."""
        cfg = self.config
        band = cfg.rho_step_m + 0.5 * cfg.theta_step_rad * cfg.max_range_m * 0.5
        for width in (max(band, cfg.inlier_m), cfg.inlier_m):
            normal = np.array([math.cos(theta), math.sin(theta)])
            near = pts[free & (np.abs(pts @ normal - rho) < width)]
            if len(near) < cfg.min_votes:
                break
            mean = near.mean(axis=0)
            dx, dy = (near - mean).T
            # Direction of the largest spread (closed form of the 2x2 eigenproblem); the normal is across.
            along = 0.5 * math.atan2(2.0 * float(dx @ dy), float(dx @ dx - dy @ dy))
            n = np.array([-math.sin(along), math.cos(along)])
            if n @ normal < 0:
                n = -n
            theta, rho = math.atan2(n[1], n[0]), float(mean @ n)
        return theta, rho

    def _breaks(
        self, inl: np.ndarray, theta: float, rho: float, ranges_m: np.ndarray, angles_rad: np.ndarray
    ) -> list[DoorSighting]:
        """Gaps of door width along one Hough line, with wall on both sides and a view through."""
        cfg = self.config
        if len(inl) < 2 * cfg.min_side_points:
            return []
        normal = np.array([math.cos(theta), math.sin(theta)])
        along_dir = np.array([-normal[1], normal[0]])
        t = np.sort(inl @ along_dir)
        gaps = np.diff(t)
        lo, hi = cfg.door_width_m - cfg.width_tolerance_m, cfg.door_width_m + cfg.width_tolerance_m
        out = []
        for i in np.flatnonzero((gaps > lo) & (gaps < hi)):
            a, b = t[i], t[i + 1]
            left = np.count_nonzero((t <= a) & (t > a - cfg.side_length_m))
            right = np.count_nonzero((t >= b) & (t < b + cfg.side_length_m))
            if left < cfg.min_side_points or right < cfg.min_side_points:
                continue
            through = self._sees_through(a, b, normal, along_dir, rho, ranges_m, angles_rad)
            if through is None:
                continue
            # Each edge lies between the last wall point and the first beam that passes the wall line.
            lo_edge, hi_edge = 0.5 * (a + through[0]), 0.5 * (b + through[1])
            along_sigma = 0.25 * max(through[0] - a, b - through[1])
            centre = normal * rho + along_dir * 0.5 * (lo_edge + hi_edge)
            direction = float(theta + QUARTER) % math.pi
            out.append(
                DoorSighting(
                    (float(centre[0]), float(centre[1])), direction, float(hi_edge - lo_edge), along_sigma
                )
            )
        return out

    def _sees_through(
        self,
        a: float,
        b: float,
        normal: np.ndarray,
        along: np.ndarray,
        rho: float,
        ranges_m: np.ndarray,
        angles_rad: np.ndarray,
    ) -> tuple[float, float] | None:
        """Where the first and last beams aimed into the gap cross the wall line, if every one of them
        ends beyond it or returns nothing; None otherwise."""
        cfg = self.config
        u = np.column_stack([np.cos(angles_rad), np.sin(angles_rad)])
        un = u @ normal
        with np.errstate(divide="ignore", invalid="ignore"):
            hit = rho / un  # range at which each beam crosses the wall line
            cross_t = hit * (u @ along)
        margin = 0.1 * (b - a)
        aimed = (un * rho > 0) & (cross_t > a + margin) & (cross_t < b - margin) & (hit > 0)
        if np.count_nonzero(aimed) < cfg.min_gap_beams:
            return None
        r = ranges_m[aimed]
        with np.errstate(invalid="ignore"):
            beyond = ~np.isfinite(r) | (r <= 0.05) | (r > hit[aimed] + cfg.beyond_m)
        if not beyond.all():
            return None
        t = cross_t[aimed]
        return float(t.min()), float(t.max())


def motion_compensate(
    ranges_m: np.ndarray,
    angles_rad: np.ndarray,
    beam_poses: np.ndarray,
    ref_pose: np.ndarray,
    mount_m: tuple[float, float],
) -> tuple[np.ndarray, np.ndarray]:
    """The scan as the laser would have seen it from the robot's pose ``ref_pose``.

    The LMS 291 takes its 361 beams over two mirror turns (~20 ms, the interlaced 1-degree sweeps 13 ms
    apart); at 1 m/s the robot moves centimetres meanwhile. Each beam's point is placed in the world by
    the robot's pose at its own time (``beam_poses``, (N, 3), any consistent frame, e.g. dead
    reckoning) and brought back into the laser frame at ``ref_pose``. Beams without a return keep
    their range and turn with the robot's heading change.
    """
    r = np.asarray(ranges_m, float)
    a = np.asarray(angles_rad, float)
    poses = np.asarray(beam_poses, float)
    mx, my = mount_m
    # Laser frame -> robot frame at the beam's time -> world.
    px, py = mx + r * np.cos(a), my + r * np.sin(a)
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    wx, wy = poses[:, 0] + c * px - s * py, poses[:, 1] + s * px + c * py
    # World -> robot frame at the reference pose -> laser frame.
    cr, sr = math.cos(ref_pose[2]), math.sin(ref_pose[2])
    dx, dy = wx - ref_pose[0], wy - ref_pose[1]
    qx, qy = cr * dx + sr * dy - mx, -sr * dx + cr * dy - my
    turn = poses[:, 2] - ref_pose[2]
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(r) & (r > 0.0)
    out_r = np.where(valid, np.hypot(qx, qy), r)
    out_a = np.where(valid, np.arctan2(qy, qx), a + turn)
    return out_r, out_a


# ----------------------------------------------------------------------------------------- walls
@dataclass(frozen=True)
class WallHistogramConfig:
    bin_rad: float = math.radians(0.5)
    chord_step: int = 3  # points apart for each chord
    max_chord_m: float = 1.0  # longer chords jump between objects
    max_range_m: float = 40.0
    smooth_bins: int = 2
    peak_ratio: float = 4.0
    min_support_m: float = 4.0  # chord length under the peak: a wall "worth being considered"

    def __post_init__(self) -> None:
        if self.bin_rad <= 0 or self.max_chord_m <= 0 or self.max_range_m <= 0:
            raise ValueError("WallHistogramConfig: bin_rad, max_chord_m and max_range_m must be positive")
        if self.chord_step < 1 or self.smooth_bins < 0 or self.peak_ratio <= 1.0:
            raise ValueError("WallHistogramConfig: chord_step >= 1, smooth_bins >= 0, peak_ratio > 1")


def angle_histogram(
    p1: np.ndarray, p2: np.ndarray, config: WallHistogramConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Length-weighted histogram of chord directions modulo 90 degrees, circularly smoothed.

    Returns (bin centres in [0, pi/2), weights in metres)."""
    d = p2 - p1
    length = np.hypot(d[:, 0], d[:, 1])
    angle = np.arctan2(d[:, 1], d[:, 0]) % QUARTER
    n_bins = round(QUARTER / config.bin_rad)
    idx = np.minimum((angle / QUARTER * n_bins).astype(np.int64), n_bins - 1)
    hist = np.bincount(idx, weights=length, minlength=n_bins)
    k = config.smooth_bins
    if k:
        hist = sum(np.roll(hist, s) for s in range(-k, k + 1))
    return (np.arange(n_bins) + 0.5) * (QUARTER / n_bins), hist


def _refine(p1: np.ndarray, p2: np.ndarray, peak_rad: float, width_rad: float) -> float:
    """Length-weighted circular mean (period 90 degrees) of the chords near the peak."""
    d = p2 - p1
    angle = np.arctan2(d[:, 1], d[:, 0]) % QUARTER
    near = np.abs((angle - peak_rad + 0.5 * QUARTER) % QUARTER - 0.5 * QUARTER) < width_rad
    if not near.any():
        return peak_rad
    w = np.hypot(d[near, 0], d[near, 1])
    z = np.sum(w * np.exp(4j * angle[near]))
    return float(np.angle(z) / 4.0) % QUARTER


def dominant_orientation(p1: np.ndarray, p2: np.ndarray, config: WallHistogramConfig) -> float | None:
    """The main wall direction modulo 90 degrees, or None if no peak stands well above the average."""
    if len(p1) == 0:
        return None
    centres, hist = angle_histogram(p1, p2, config)
    best = int(hist.argmax())
    if hist[best] < config.peak_ratio * hist.mean() or hist[best] < config.min_support_m:
        return None
    return _refine(p1, p2, float(centres[best]), (config.smooth_bins + 1) * config.bin_rad)


class WallOrientation:
    def __init__(self, config: WallHistogramConfig | None = None) -> None:
        self.config = config or WallHistogramConfig()

    def scan_orientation_rad(self, ranges_m: np.ndarray, angles_rad: np.ndarray) -> float | None:
        """Main wall direction in the laser frame, modulo 90 degrees."""
        cfg = self.config
        pts, _ = scan_points(ranges_m, angles_rad, cfg.max_range_m)
        k = cfg.chord_step
        if len(pts) <= k:
            return None
        p1, p2 = pts[:-k], pts[k:]
        short = np.hypot(*(p2 - p1).T) < cfg.max_chord_m
        return dominant_orientation(p1[short], p2[short], cfg)

    def map_orientation_rad(
        self, wall_p1: np.ndarray, wall_p2: np.ndarray, xy_m: np.ndarray, radius_m: float
    ) -> float | None:
        """Main direction (mod 90 degrees, world frame) of the map walls within ``radius_m``."""
        mid = 0.5 * (wall_p1 + wall_p2)
        near = np.hypot(*(mid - xy_m).T) < radius_m
        return dominant_orientation(wall_p1[near], wall_p2[near], self.config)


def heading_from_walls(scan_dir_rad: float, map_dir_rad: float, yaw_guess_rad: float) -> float:
    """The robot heading that aligns the scan's wall direction with the map's, nearest the guess."""
    base = map_dir_rad - scan_dir_rad
    k = round((yaw_guess_rad - base) / QUARTER)
    return base + k * QUARTER
