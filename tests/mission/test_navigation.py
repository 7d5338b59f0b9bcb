"""Open-space steering and the grid path + DWA keep clear of obstacles and reach the goal."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from sextant.services.mission.grid import GridConfig, OccupancyGrid
from sextant.services.mission.navigation import (
    Mode,
    NavConfig,
    Navigator,
    _lookahead,
    grid_path,
    open_space_direction,
)
from sextant.world.geometry import Pose2, wrap_angle

DT_S = 0.05


def _drive(grid: OccupancyGrid, obstacles: list[tuple[float, float, float]], goal=(8.0, 0.0), seconds=60.0):
    """A unicycle at 20 Hz under the navigator; returns (reached, min clearance to any disc, modes)."""
    nav = Navigator(NavConfig())
    pose, v, w = Pose2(0.0, 0.0, 0.0), 0.0, 0.0
    clearance, modes = math.inf, set()
    for k in range(int(seconds / DT_S)):
        cmd = nav.step(k * DT_S, pose, (v, w), goal, grid, DT_S)
        modes.add(cmd.mode)
        v = float(np.clip(cmd.linear_mps, v - 0.3 * DT_S, v + 0.3 * DT_S))
        w = cmd.angular_radps
        yaw = pose.yaw_rad + w * DT_S
        pose = Pose2(
            pose.x_m + v * DT_S * math.cos(yaw), pose.y_m + v * DT_S * math.sin(yaw), float(wrap_angle(yaw))
        )
        for x, y, r in obstacles:
            clearance = min(clearance, math.hypot(pose.x_m - x, pose.y_m - y) - r)
        if math.dist((pose.x_m, pose.y_m), goal) < 0.1:
            return True, clearance, modes
    return False, clearance, modes


def _grid(obstacles: list[tuple[float, float, float]]) -> OccupancyGrid:
    grid = OccupancyGrid(GridConfig(size_m=30.0), (4.0, 0.0))
    for x, y, r in obstacles:
        grid.add_obstacle((x, y), r)
    return grid


def test_open_space_steers_clear_of_a_pillar_beside_the_course():
    pillar = [(4.0, 1.1, 0.35)]  # its face 0.75 m from the line: open space, no clutter
    reached, clearance, modes = _drive(_grid(pillar), pillar)
    assert reached and modes == {Mode.OPEN}
    assert clearance > NavConfig().robot_radius_m + 0.15


def test_open_space_direction_keeps_the_gap_m():
    cfg = NavConfig()
    obstacles = np.array([[2.0, 0.0]])
    heading = open_space_direction(Pose2(0, 0, 0), 0.0, obstacles, cfg)
    blocked_half = math.asin((cfg.robot_radius_m + cfg.clearance_m) / 2.0)
    assert heading is not None and abs(heading) >= blocked_half + cfg.min_gap_rad - math.radians(2)
    assert open_space_direction(Pose2(0, 0, 0), 0.0, np.zeros((0, 2)), cfg) == 0.0


def test_clutter_mode_plans_around_a_wall_across_the_way():
    # A wall of material across the direct line, open only at one end: DWA alone would press into it.
    wall = [(4.0, y, 0.15) for y in np.arange(-3.0, 1.6, 0.2)]
    reached, clearance, modes = _drive(_grid(wall), wall, seconds=90.0)
    assert Mode.CLUTTER in modes
    assert reached
    assert clearance > NavConfig().robot_radius_m


def test_no_way_through_is_reported_blocked():
    ring = [(3 * math.cos(a), 3 * math.sin(a), 0.2) for a in np.linspace(0, 2 * math.pi, 80, endpoint=False)]
    grid = _grid(ring)
    nav = Navigator(NavConfig())
    blocked = [nav.step(k * DT_S, Pose2(0, 0, 0), (0.0, 0.0), (8.0, 0.0), grid).blocked for k in range(5)]
    assert all(blocked) or nav.path is None


def _length_m(path: np.ndarray) -> float:
    return float(np.hypot(*np.diff(path, axis=0).T).sum())


def test_the_windowed_path_is_as_short_as_the_whole_grids_in_clutter():
    rng = np.random.default_rng(3)
    grid = _grid([(float(x), float(y), 0.3) for x, y in rng.uniform([-8, -10], [16, 10], (60, 2))])
    free_of = [(0.0, 0.0), (8.0, 0.5), (3.0, -6.0), (12.0, 6.0)]
    for start, goal in itertools.pairwise(free_of):
        windowed = grid_path(grid, start, goal, 0.38)
        whole = grid_path(grid, start, goal, 0.38, margin_m=100.0)
        assert (windowed is None) == (whole is None)
        if whole is not None:
            assert _length_m(windowed) == pytest.approx(_length_m(whole), abs=0.05)
            assert np.allclose(windowed[0], start, atol=0.1) and np.allclose(windowed[-1], goal, atol=0.1)


def test_a_detour_beyond_the_search_box_is_still_found_on_the_whole_grid():
    # A wall 20 m long across the way, open only 9 m beyond the box round start and goal.
    wall = [(4.0, y, 0.15) for y in np.arange(-12.0, 8.0, 0.1)]
    grid = _grid(wall)
    path = grid_path(grid, (2.0, 0.0), (6.0, 0.0), 0.38, margin_m=2.0)
    assert path is not None and path[:, 1].max() > 8.0
    assert grid.clearance_at(path).min() > 0.38


def test_a_goal_with_no_way_to_it_is_searched_again_once_per_replan_period():
    ring = [
        (1.5 * math.cos(a), 1.5 * math.sin(a), 0.1) for a in np.linspace(0, 2 * math.pi, 60, endpoint=False)
    ]
    nav, period, pose, goal = Navigator(NavConfig()), NavConfig().replan_period_s, Pose2(0, 0, 0), (8.0, 0.0)
    first = nav.step(0.0, pose, (0.0, 0.0), goal, _grid(ring))
    assert first.mode == Mode.CLUTTER and first.blocked and nav.path is None
    cleared = _grid([])  # the way opens: the next search finds it, not the next cycle
    assert nav.step(period / 2, pose, (0.0, 0.0), goal, cleared).blocked
    assert not nav.step(period, pose, (0.0, 0.0), goal, cleared).blocked and nav.path is not None


def test_a_robot_already_too_close_to_material_edges_away_and_goes_on():
    # Material 0.3 m to the left, seen late: closer than the robot's radius and margin, so every arc
    # is "too close"; arcs that get no closer let it leave instead of standing there for good.
    material = [(x, 0.3, 0.0) for x in np.arange(-1.0, 1.2, 0.1)]
    reached, clearance, modes = _drive(_grid(material), material, seconds=60.0)
    assert Mode.CLUTTER in modes and reached
    assert clearance > 0.25


def test_the_lookahead_is_measured_along_the_path_round_a_corner():
    # Up 0.3 m, across 0.8 m, down 1.5 m: round material at (0.45, -0.4). Measured straight from the
    # robot, the first point 1 m off lies down the far side, behind the material.
    legs = [np.column_stack([np.zeros(4), np.linspace(0, 0.3, 4)])]
    legs.append(np.column_stack([np.linspace(0.1, 0.8, 8), np.full(8, 0.3)]))
    legs.append(np.column_stack([np.full(15, 0.8), np.linspace(0.2, -1.2, 15)]))
    path = np.vstack(legs)
    x, y = _lookahead(path, (0.0, 0.0), 1.0)
    assert (x, y) == pytest.approx((0.7, 0.3))


def test_the_lookahead_does_not_cut_a_corner_into_material():
    path = np.vstack(
        [np.column_stack([np.zeros(6), np.linspace(0, 0.5, 6)])]
        + [[[x, 0.5]] for x in (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7)]
    )
    grid = _grid([(0.6, 0.1, 0.1)])  # material inside the corner the path turns round
    assert _lookahead(path, (0.0, 0.0), 0.95) == pytest.approx((0.5, 0.5))  # straight at it: cuts in
    x, y = _lookahead(path, (0.0, 0.0), 0.95, grid, 0.38)
    line = np.linspace(0, 1, 50)[:, None] * [x, y]
    assert grid.clearance_at(line).min() > 0.38 and y == pytest.approx(0.5) and x < 0.5
