"""Getting from here to a point between obstacles: the two modes of seed 000 §4.3.1.

*Open space* (the usual case in a hall): small course corrections in the manner of the Nearness
Diagram's high-safety situations and the Vector Field Histogram: take the nearest obstacle distance
d_min, block every direction that an obstacle closer than d_min + margin (robot size and clearance)
occupies, and steer along the free direction nearest the goal that stays ``min_gap_rad`` away from
any blocked sector.

*Clutter* (global dynamic window, Brock & Khatib 1999): a shortest path to the goal on the grid
(obstacles grown by the robot's radius), then the dynamic window approach following it. The switch
to clutter mode is made when an obstacle is closer than 2 m ahead and less than 0.5 m to the side.

:class:`Navigator` is pure: a pose, a goal and the grid in, a velocity command out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from sextant.services.mission.grid import OccupancyGrid
from sextant.world.geometry import Pose2, wrap_angle


class Mode(StrEnum):
    OPEN = "open"
    CLUTTER = "clutter"


@dataclass(frozen=True)
class NavConfig:
    max_linear_mps: float = 0.6
    """The seed's limit: the platform could not keep a straight course faster."""
    max_angular_radps: float = 1.2
    linear_accel_mps2: float = 0.3
    angular_accel_radps2: float = 1.5
    robot_radius_m: float = 0.33
    clearance_m: float = 0.25
    look_m: float = 3.0
    """Obstacles further than this do not shape the open-space histogram."""
    sectors: int = 180
    min_gap_rad: float = math.radians(12.0)
    """The seed's m: the chosen direction keeps this far from any blocked sector."""
    clutter_ahead_m: float = 2.0
    clutter_side_m: float = 0.5
    body_half_width_m: float = 0.2
    """The clutter corridor reaches ``clutter_side_m`` beyond the body's side."""
    clutter_hold_s: float = 3.0
    heading_gain: float = 1.8
    replan_period_s: float = 1.0
    dwa_horizon_s: float = 1.5
    dwa_linear_samples: int = 7
    dwa_angular_samples: int = 15
    lookahead_m: float = 1.0
    approach_decel_mps2: float = 0.25
    """Braking into a goal (the base brakes at 0.3 m/s^2), down to"""
    approach_gain_per_s: float = 1.5
    """a speed proportional to the distance left on the last stretch."""

    @property
    def keep_clear_m(self) -> float:
        """How far the grid path and DWA's arcs keep the robot's centre from material."""
        return self.robot_radius_m + 0.05

    def validate(self) -> None:
        for name in (
            "max_linear_mps",
            "max_angular_radps",
            "robot_radius_m",
            "look_m",
            "approach_decel_mps2",
            "approach_gain_per_s",
        ):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name}: must be positive")


@dataclass(frozen=True)
class Command:
    linear_mps: float
    angular_radps: float
    mode: Mode
    blocked: bool = False
    """No way forward was found this cycle (the caller's progress timeout decides what that means)."""


# ---------------------------------------------------------------------------------------------
# Open space


def open_space_direction(
    pose: Pose2, goal_rad: float, obstacles_xy_m: np.ndarray, cfg: NavConfig
) -> float | None:
    """Direction of motion (map frame, rad) in open space, or None when every direction is blocked."""
    if not len(obstacles_xy_m):
        return goal_rad
    rel = obstacles_xy_m - np.array([pose.x_m, pose.y_m])
    dist = np.hypot(rel[:, 0], rel[:, 1])
    d_min = float(dist.min())
    margin = cfg.robot_radius_m + cfg.clearance_m
    near = dist < min(d_min + margin, cfg.look_m)
    if not near.any():
        return goal_rad
    bearing = np.arctan2(rel[near, 1], rel[near, 0])
    half = np.arcsin(np.clip(margin / np.maximum(dist[near], 1e-3), 0.0, 1.0))
    centres = np.linspace(-math.pi, math.pi, cfg.sectors, endpoint=False)
    # Angular distance of each sector to the nearest blocked interval (0 inside one).
    off = np.abs(wrap_angle(centres[:, None] - bearing[None, :])) - half[None, :]
    gap = np.clip(off, 0.0, None).min(axis=1)
    usable = gap >= cfg.min_gap_rad
    if not usable.any():
        return None
    cost = np.abs(wrap_angle(centres - goal_rad))
    cost[~usable] = np.inf
    best = float(centres[int(np.argmin(cost))])
    # Straight at the goal when that direction itself is usable (no quantisation wiggle).
    goal_gap = np.clip(np.abs(wrap_angle(goal_rad - bearing)) - half, 0.0, None).min()
    return goal_rad if goal_gap >= cfg.min_gap_rad else best


def clutter_ahead(pose: Pose2, obstacles_xy_m: np.ndarray, cfg: NavConfig) -> bool:
    """An obstacle closer than ``clutter_ahead_m`` in front and ``clutter_side_m`` to the side of the body."""
    if not len(obstacles_xy_m):
        return False
    rel = obstacles_xy_m - np.array([pose.x_m, pose.y_m])
    c, s = math.cos(pose.yaw_rad), math.sin(pose.yaw_rad)
    ahead = rel[:, 0] * c + rel[:, 1] * s
    side = -rel[:, 0] * s + rel[:, 1] * c
    corridor = cfg.body_half_width_m + cfg.clutter_side_m
    return bool(np.any((ahead > 0) & (ahead < cfg.clutter_ahead_m) & (np.abs(side) < corridor)))


# ---------------------------------------------------------------------------------------------
# Clutter: grid path + dynamic window


GRID_PATH_MARGIN_M = 5.0
"""The shortest path is first searched in the box round start and goal grown by this much: a fifth
of the 40 m window's cells or fewer, so a replan costs a few ms instead of ~0.2 s."""


def grid_path(
    grid: OccupancyGrid,
    start_m: tuple[float, float],
    goal_m: tuple[float, float],
    radius_m: float,
    margin_m: float = GRID_PATH_MARGIN_M,
):
    """Shortest 8-connected path (N x 2, map frame) through cells clear by ``radius_m``; None if none.

    It is searched within ``margin_m`` of the start and goal's box first, and on the whole grid only
    when that box holds no path (a detour further out). A start closer than ``radius_m`` to material
    may leave through the cells round it that are no closer."""
    row, col, inside = grid.cells(np.array([start_m, goal_m]))
    if not inside.all():
        return None
    clearance = grid.clearance_m()
    free = clearance > radius_m
    n, k = grid.n, math.ceil(margin_m / grid.config.cell_m)
    here = clearance[row[0], col[0]]
    if here <= radius_m:  # in a tight spot already: cells round it that are no closer lead out of it
        r = math.ceil(radius_m / grid.config.cell_m)
        r0, c0 = max(0, row[0] - r), max(0, col[0] - r)
        near = clearance[r0 : row[0] + r + 1, c0 : col[0] + r + 1] >= here
        free[r0 : row[0] + r + 1, c0 : col[0] + r + 1] |= near
    box = (max(0, min(row) - k), min(n, max(row) + k + 1), max(0, min(col) - k), min(n, max(col) + k + 1))
    for r0, r1, c0, c1 in dict.fromkeys([box, (0, n, 0, n)]):  # the whole grid once, if not the box
        cells = _window_path(free[r0:r1, c0:c1], row - r0, col - c0, grid.config.cell_m)
        if cells is not None:
            return grid.centre_of(cells[0] + r0, cells[1] + c0)
    return None


def _window_path(free: np.ndarray, row: np.ndarray, col: np.ndarray, cell_m: float):
    """(rows, cols) of the shortest path from cell (row[0], col[0]) to (row[1], col[1]) in ``free``."""
    w = free.shape[1]
    s_idx, g_idx = row[0] * w + col[0], row[1] * w + col[1]
    free = free.copy()
    free.flat[s_idx] = free.flat[g_idx] = True
    dist, pred = dijkstra(_grid_graph(free, cell_m), indices=g_idx, return_predecessors=True)
    if not math.isfinite(dist[s_idx]):
        return None
    chain = [s_idx]
    while chain[-1] != g_idx:
        chain.append(int(pred[chain[-1]]))
    idx = np.array(chain)
    return idx // w, idx % w


def _grid_graph(free: np.ndarray, cell_m: float) -> csr_matrix:
    h, w = free.shape
    ids = np.arange(h * w).reshape(h, w)
    rows, cols, weights = [], [], []
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
        a = ids[max(0, -dr) : h - max(0, dr), max(0, -dc) : w - max(0, dc)]
        b = ids[max(0, dr) : h + min(0, dr) or None, max(0, dc) : w + min(0, dc) or None]
        ok = free.flat[a.ravel()] & free.flat[b.ravel()]
        wt = cell_m * math.hypot(dr, dc)
        rows += [a.ravel()[ok], b.ravel()[ok]]
        cols += [b.ravel()[ok], a.ravel()[ok]]
        weights.append(np.full(2 * ok.sum(), wt))
    return csr_matrix(
        (np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))), shape=(h * w,) * 2
    )


def keeps_clear(clearance_m, grid: OccupancyGrid, at_m: tuple[float, float], need_m: float):
    """Whether a way from ``at_m`` whose closest approach to material is ``clearance_m`` may be
    driven: clear by more than ``need_m``, or, where ``at_m`` is closer than that already (material
    seen late, or the grid moved), no closer than it is, so the robot can leave the tight spot instead
    of standing there for good."""
    here = float(grid.clearance_at(np.array([at_m]))[0])
    return np.asarray(clearance_m) > need_m if here > need_m else np.asarray(clearance_m) >= here


def dwa(
    pose: Pose2,
    velocity: tuple[float, float],
    target_m: tuple[float, float],
    grid: OccupancyGrid,
    cfg: NavConfig,
    dt_s: float,
) -> tuple[float, float] | None:
    """The dynamic window approach: the reachable (v, w) whose arc heads for ``target_m``, keeps clear
    and moves fast; None when every arc collides (or, closer than clear already, every arc closes in)."""
    v0, w0 = velocity
    vs = np.linspace(
        max(0.0, v0 - cfg.linear_accel_mps2 * 4 * dt_s),
        min(cfg.max_linear_mps, v0 + cfg.linear_accel_mps2 * 4 * dt_s),
        cfg.dwa_linear_samples,
    )
    ws = np.linspace(
        max(-cfg.max_angular_radps, w0 - cfg.angular_accel_radps2 * 4 * dt_s),
        min(cfg.max_angular_radps, w0 + cfg.angular_accel_radps2 * 4 * dt_s),
        cfg.dwa_angular_samples,
    )
    v, w = (a.ravel() for a in np.meshgrid(vs, ws))
    steps = np.linspace(0.1, cfg.dwa_horizon_s, 12)
    yaw = pose.yaw_rad + w[:, None] * steps[None, :]
    straight = np.abs(w) < 1e-6
    safe_w = np.where(straight, 1.0, w)
    x = np.where(
        straight[:, None],
        pose.x_m + v[:, None] * steps * math.cos(pose.yaw_rad),
        pose.x_m + (v / safe_w)[:, None] * (np.sin(yaw) - math.sin(pose.yaw_rad)),
    )
    y = np.where(
        straight[:, None],
        pose.y_m + v[:, None] * steps * math.sin(pose.yaw_rad),
        pose.y_m - (v / safe_w)[:, None] * (np.cos(yaw) - math.cos(pose.yaw_rad)),
    )
    clear = grid.clearance_at(np.column_stack([x.ravel(), y.ravel()])).reshape(x.shape).min(axis=1)
    ok = keeps_clear(clear, grid, (pose.x_m, pose.y_m), cfg.keep_clear_m)
    if not ok.any():
        return None
    end_heading = np.arctan2(target_m[1] - y[:, -1], target_m[0] - x[:, -1])
    heading = 1.0 - np.abs(wrap_angle(end_heading - yaw[:, -1])) / math.pi
    progress = -np.hypot(target_m[0] - x[:, -1], target_m[1] - y[:, -1])
    score = 1.0 * heading + 0.8 * progress + 0.6 * np.minimum(clear, 1.0) + 0.3 * v / cfg.max_linear_mps
    score[~ok] = -np.inf
    best = int(np.argmax(score))
    return float(v[best]), float(w[best])


# ---------------------------------------------------------------------------------------------


class Navigator:
    """Chooses the mode and produces the velocity for one 20 Hz control cycle."""

    def __init__(self, config: NavConfig) -> None:
        config.validate()
        self.config = config
        self.mode = Mode.OPEN
        self._clutter_seen_s = -math.inf
        self._path: np.ndarray | None = None
        self._planned_s = -math.inf
        self._goal: tuple[float, float] | None = None

    def reset(self) -> None:
        self.mode, self._path, self._goal, self._planned_s = Mode.OPEN, None, None, -math.inf

    @property
    def path(self) -> np.ndarray | None:
        return self._path

    def step(
        self,
        now_s: float,
        pose: Pose2,
        velocity: tuple[float, float],
        goal_m: tuple[float, float],
        grid: OccupancyGrid,
        dt_s: float = 0.05,
        max_linear_mps: float | None = None,
    ) -> Command:
        cfg = self.config
        if goal_m != self._goal:
            self._goal, self._path, self._planned_s = goal_m, None, -math.inf
        near = grid.obstacles_near(pose.x_m, pose.y_m, cfg.look_m)
        if clutter_ahead(pose, near, cfg):
            self._clutter_seen_s = now_s
        self.mode = Mode.CLUTTER if now_s - self._clutter_seen_s < cfg.clutter_hold_s else Mode.OPEN
        vmax = min(cfg.max_linear_mps, max_linear_mps or cfg.max_linear_mps)
        distance = math.dist((pose.x_m, pose.y_m), goal_m)
        # Slow into the goal: braking at approach_decel, the last stretch proportional.
        brake = min(math.sqrt(2 * cfg.approach_decel_mps2 * distance), cfg.approach_gain_per_s * distance)
        vmax = min(vmax, max(0.05, brake))
        if self.mode == Mode.OPEN:
            return self._open(pose, goal_m, near, vmax)
        return self._clutter(now_s, pose, velocity, goal_m, grid, dt_s, vmax)

    def _open(self, pose: Pose2, goal_m: tuple[float, float], near: np.ndarray, vmax: float) -> Command:
        cfg = self.config
        goal_rad = math.atan2(goal_m[1] - pose.y_m, goal_m[0] - pose.x_m)
        heading = open_space_direction(pose, goal_rad, near, cfg)
        if heading is None:
            return Command(0.0, cfg.max_angular_radps * 0.5, Mode.OPEN, blocked=True)
        err = float(wrap_angle(heading - pose.yaw_rad))
        w = float(np.clip(cfg.heading_gain * err, -cfg.max_angular_radps, cfg.max_angular_radps))
        v = vmax * max(0.0, math.cos(err)) ** 3 if abs(err) < math.pi / 2 else 0.0
        if len(near):
            d_min = float(np.hypot(*(near - [pose.x_m, pose.y_m]).T).min())
            v = min(v, max(0.1, d_min - cfg.robot_radius_m))
        return Command(v, w, Mode.OPEN)

    def _clutter(self, now_s, pose, velocity, goal_m, grid, dt_s, vmax) -> Command:
        cfg = self.config
        # A failed plan waits for the next period too: searching every 20 Hz cycle for a goal that has
        # no way to it cost ~4 s of CPU per second.
        if now_s - self._planned_s >= cfg.replan_period_s:
            self._path = grid_path(grid, (pose.x_m, pose.y_m), goal_m, cfg.keep_clear_m)
            self._planned_s = now_s
        if self._path is None:
            return Command(0.0, 0.0, Mode.CLUTTER, blocked=True)
        target = _lookahead(self._path, (pose.x_m, pose.y_m), cfg.lookahead_m, grid, cfg.keep_clear_m)
        capped = NavConfig(**{**cfg.__dict__, "max_linear_mps": vmax})
        vw = dwa(pose, velocity, target, grid, capped, dt_s)
        if vw is None:
            return Command(0.0, 0.0, Mode.CLUTTER, blocked=True)
        return Command(vw[0], vw[1], Mode.CLUTTER)


def _lookahead(
    path: np.ndarray,
    at_m: tuple[float, float],
    distance_m: float,
    grid: OccupancyGrid | None = None,
    clear_m: float = 0.0,
) -> tuple[float, float]:
    """The point DWA heads for: the furthest of the path's points up to ``distance_m`` along it from
    its point nearest ``at_m`` (measured along the path, not straight) to which the straight line from
    ``at_m`` keeps ``clear_m`` from material on ``grid`` (or no closer than ``at_m`` is); the next
    point if none. Heading for a point round a corner would cut the corner into what it goes round."""
    nearest = int(np.argmin(np.hypot(path[:, 0] - at_m[0], path[:, 1] - at_m[1])))
    along = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path[nearest:], axis=0).T))])
    ahead = np.nonzero(along >= distance_m)[0]
    last = nearest + int(ahead[0]) if len(ahead) else len(path) - 1
    if grid is None:
        return float(path[last, 0]), float(path[last, 1])
    here = np.asarray(at_m, float)
    for i in range(last, nearest, -1):
        steps = max(2, math.ceil(math.dist(at_m, path[i]) / (grid.config.cell_m / 2)))
        line = here + np.linspace(0.0, 1.0, steps)[:, None] * (path[i] - here)
        if keeps_clear(grid.clearance_at(line).min(), grid, at_m, clear_m):
            return float(path[i, 0]), float(path[i, 1])
    i = min(nearest + 1, len(path) - 1)
    return float(path[i, 0]), float(path[i, 1])
