"""The local occupancy grid of the marking robot: laser scans fused over time (seed 000 §4.3.1).

A square window of the map frame that follows the robot. Each cell holds log-odds of being occupied:
a beam's end raises its cell, the cells the beam crossed are lowered, so a person who walked past
fades away while a pile of material stays. A bumper hit adds an obstacle the laser could not see.
The distance of every cell to the nearest occupied one (a Euclidean distance transform) is what the
planners use for clearance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from sextant.schemas import LaserScan


@dataclass(frozen=True)
class GridConfig:
    size_m: float = 40.0
    cell_m: float = 0.1
    max_range_m: float = 12.0
    """Beams are fused up to here: further, the floor and wall tops show up when the floor tilts."""
    hit_logodds: float = 0.85
    miss_logodds: float = 0.3
    min_logodds: float = -2.0
    max_logodds: float = 4.0
    occupied_logodds: float = 0.8
    recentre_m: float = 8.0

    def validate(self) -> None:
        if self.cell_m <= 0 or self.size_m < 4 * self.cell_m:
            raise ValueError("cell_m must be positive and size_m at least 4 cells")
        if self.max_range_m >= self.size_m / 2:
            raise ValueError("max_range_m must be below half of size_m")


class OccupancyGrid:
    """Log-odds occupancy in a window of ``size_m`` around ``centre_m`` (map frame)."""

    def __init__(self, config: GridConfig, centre_m: tuple[float, float] = (0.0, 0.0)) -> None:
        config.validate()
        self.config = config
        self.n = round(config.size_m / config.cell_m)
        self.logodds = np.zeros((self.n, self.n), np.float32)
        self.origin_m = np.zeros(2)
        self._clearance: np.ndarray | None = None
        self._place(centre_m)

    # -- frame -----------------------------------------------------------------------------------

    def _place(self, centre_m: tuple[float, float]) -> None:
        half = self.config.size_m / 2
        cell = self.config.cell_m
        self.origin_m = np.array(
            [math.floor((centre_m[0] - half) / cell), math.floor((centre_m[1] - half) / cell)]
        )
        self.origin_m = self.origin_m * cell

    def follow(self, x_m: float, y_m: float) -> None:
        """Move the window with the robot, keeping what overlaps."""
        centre = self.origin_m + self.config.size_m / 2
        if max(abs(x_m - centre[0]), abs(y_m - centre[1])) < self.config.recentre_m:
            return
        old_origin = self.origin_m.copy()
        self._place((x_m, y_m))
        shift = np.round((self.origin_m - old_origin) / self.config.cell_m).astype(int)
        moved = np.zeros_like(self.logodds)
        n, (dx, dy) = self.n, shift
        src = self.logodds[max(0, dy) : n + min(0, dy), max(0, dx) : n + min(0, dx)]
        moved[max(0, -dy) : n + min(0, -dy), max(0, -dx) : n + min(0, -dx)] = src
        self.logodds = moved
        self._clearance = None

    def cells(self, xy_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(row, col, inside) of map points (N x 2)."""
        ij = np.floor((np.asarray(xy_m, float) - self.origin_m) / self.config.cell_m).astype(int)
        inside = (ij[:, 0] >= 0) & (ij[:, 0] < self.n) & (ij[:, 1] >= 0) & (ij[:, 1] < self.n)
        return ij[:, 1], ij[:, 0], inside

    def centre_of(self, row: np.ndarray, col: np.ndarray) -> np.ndarray:
        c = self.config.cell_m
        return np.column_stack([self.origin_m[0] + (col + 0.5) * c, self.origin_m[1] + (row + 0.5) * c])

    # -- fusion ----------------------------------------------------------------------------------

    def add_scan(self, scan: LaserScan, laser_xy_m: tuple[float, float], laser_yaw_rad: float) -> None:
        """Fuse one scan taken from ``laser_xy_m`` looking along ``laser_yaw_rad`` (map frame)."""
        cfg = self.config
        ranges = np.asarray(scan.ranges_m, float)
        if scan.angles_rad:
            angles = np.asarray(scan.angles_rad, float)
        else:
            angles = scan.angle_min_rad + scan.angle_increment_rad * np.arange(len(ranges))
        valid = np.isfinite(ranges) & (ranges > max(scan.range_min_m, 0.05))
        hit = valid & (ranges <= cfg.max_range_m)
        reach = np.where(valid, np.minimum(ranges, cfg.max_range_m), 0.0)
        bearing = angles + laser_yaw_rad
        direction = np.column_stack([np.cos(bearing), np.sin(bearing)])
        origin = np.asarray(laser_xy_m, float)
        steps = np.arange(0.0, cfg.max_range_m, cfg.cell_m)
        free = steps[None, :] < (reach[:, None] - cfg.cell_m)
        beams, along = np.nonzero(free)
        free_xy = origin + direction[beams] * steps[along, None]
        self._bump(free_xy, -cfg.miss_logodds)
        self._bump(origin + direction[hit] * ranges[hit, None], cfg.hit_logodds)

    def add_obstacle(self, xy_m: tuple[float, float], radius_m: float = 0.1) -> None:
        """An obstacle the laser cannot see (the bumper found it): occupied for good."""
        r = max(radius_m, self.config.cell_m)
        span = np.arange(-r, r + 1e-9, self.config.cell_m / 2)
        gx, gy = np.meshgrid(span, span)
        disc = np.hypot(gx, gy) <= r
        pts = np.column_stack([gx[disc] + xy_m[0], gy[disc] + xy_m[1]])
        row, col, inside = self.cells(pts)
        self.logodds[row[inside], col[inside]] = self.config.max_logodds
        self._clearance = None

    def _bump(self, xy_m: np.ndarray, delta: float) -> None:
        if not len(xy_m):
            return
        row, col, inside = self.cells(xy_m)
        # Each cell once, however many samples fell into it (a mask: much cheaper than np.unique).
        touched = np.zeros(self.n * self.n, bool)
        touched[row[inside] * self.n + col[inside]] = True
        view = self.logodds.reshape(-1)
        view[touched] = np.clip(view[touched] + delta, self.config.min_logodds, self.config.max_logodds)
        self._clearance = None

    # -- queries ---------------------------------------------------------------------------------

    @property
    def occupied(self) -> np.ndarray:
        return self.logodds > self.config.occupied_logodds

    def clearance_m(self) -> np.ndarray:
        """Per cell, the distance to the nearest occupied cell (the window's size if none)."""
        if self._clearance is None:
            occ = self.occupied
            if occ.any():
                self._clearance = ndimage.distance_transform_edt(~occ) * self.config.cell_m
            else:
                self._clearance = np.full(occ.shape, self.config.size_m)
        return self._clearance

    def clearance_at(self, xy_m: np.ndarray) -> np.ndarray:
        """Clearance at map points (N x 2); 0 outside the window (unknown is not free)."""
        row, col, inside = self.cells(np.atleast_2d(xy_m))
        out = np.zeros(len(row))
        out[inside] = self.clearance_m()[row[inside], col[inside]]
        return out

    def clear_of(self, xy_m: np.ndarray, radius_m: float) -> np.ndarray:
        """Per map point (N x 2), ``clearance_at(xy_m) > radius_m``, without the whole window's distance
        transform: only the occupied cells within ``radius_m`` of each point are looked at."""
        row, col, inside = self.cells(np.atleast_2d(xy_m))
        out = np.zeros(len(row), bool)
        occupied = self.occupied
        if not occupied.any():
            out[inside] = self.config.size_m > radius_m
            return out
        k = math.ceil(radius_m / self.config.cell_m)
        di, dj = np.meshgrid(np.arange(-k, k + 1), np.arange(-k, k + 1), indexing="ij")
        ring = np.hypot(di, dj).ravel() * self.config.cell_m <= radius_m
        di, dj = di.ravel()[ring], dj.ravel()[ring]
        rr = row[inside, None] + di[None, :]
        cc = col[inside, None] + dj[None, :]
        within = (rr >= 0) & (rr < self.n) & (cc >= 0) & (cc < self.n)
        hits = np.zeros(rr.shape, bool)
        hits[within] = occupied[rr[within], cc[within]]
        out[inside] = ~hits.any(axis=1)
        return out

    def obstacles_near(self, x_m: float, y_m: float, radius_m: float) -> np.ndarray:
        """Centres (N x 2) of occupied cells within ``radius_m``."""
        cells = max(1, math.ceil(radius_m / self.config.cell_m))
        row0, col0, _ = self.cells(np.array([[x_m, y_m]]))
        r0, r1 = max(0, row0[0] - cells), min(self.n, row0[0] + cells + 1)
        c0, c1 = max(0, col0[0] - cells), min(self.n, col0[0] + cells + 1)
        rows, cols = np.nonzero(self.occupied[r0:r1, c0:c1])
        pts = self.centre_of(rows + r0, cols + c0)
        keep = np.hypot(pts[:, 0] - x_m, pts[:, 1] - y_m) <= radius_m
        return pts[keep]
