"""The local grid's clearance tests and the scan-map agreement check, on hand-made grids and rooms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sextant.schemas import LaserScan
from sextant.services.mission.grid import GridConfig, OccupancyGrid
from sextant.services.mission.mapcheck import MapCheckConfig, MapSurfaces, fit_scan, scan_points
from sextant.world.map import DEFAULT_PROPS, Feature, FeatureKind, Line, WorldMap


def test_clear_of_answers_as_the_distance_transform_does():
    rng = np.random.default_rng(1)
    for density in (0.0, 0.001, 0.02, 0.2):
        grid = OccupancyGrid(GridConfig(), (5.0, 5.0))
        grid.logodds[rng.random(grid.logodds.shape) < density] = 3.0
        points = rng.uniform(-20.0, 30.0, (400, 2))  # some outside the window: never clear
        for radius_m in (0.05, 0.264, 1.0):
            expected = grid.clearance_at(points) > radius_m
            assert np.array_equal(grid.clear_of(points, radius_m), expected), (density, radius_m)


def _room(walls: list[tuple[tuple[float, float], tuple[float, float]]]) -> MapSurfaces:
    props = DEFAULT_PROPS[FeatureKind.WALL]
    return MapSurfaces(WorldMap(tuple(Feature(FeatureKind.WALL, (Line(a, b),), props) for a, b in walls)))


def _scan_of(walls, laser_xy_m: tuple[float, float], yaw_rad: float) -> LaserScan:
    """An exact scan (181 beams over 180 degrees) of the walls from the laser's pose."""
    angles = np.radians(np.arange(-90.0, 90.5, 1.0))
    ranges = []
    for a in angles:
        d = np.array([math.cos(yaw_rad + a), math.sin(yaw_rad + a)])
        best = math.inf
        for p1, p2 in walls:
            e = np.subtract(p2, p1)
            m = np.column_stack([d, -e])
            if abs(np.linalg.det(m)) < 1e-12:
                continue
            t, u = np.linalg.solve(m, np.subtract(p1, laser_xy_m))
            if t > 0 and 0 <= u <= 1:
                best = min(best, t)
        ranges.append(best if math.isfinite(best) else 0.0)
    scan = LaserScan(angle_min_rad=float(angles[0]), angle_increment_rad=float(angles[1] - angles[0]))
    scan.ranges_m.extend(ranges)
    scan.range_min_m, scan.range_max_m = 0.1, 80.0
    return scan


CORNER = [((0.0, 0.0), (0.0, 10.0)), ((0.0, 0.0), (10.0, 0.0)), ((0.0, 10.0), (10.0, 10.0))]


@pytest.mark.parametrize(
    ("error_m", "disagrees"), [((0.0, 0.0), False), ((0.15, 0.0), True), ((0.0, -0.12), True)]
)
def test_a_scan_laid_where_a_wrong_estimate_says_does_not_fit_the_map(error_m, disagrees):
    surfaces, cfg = _room(CORNER), MapCheckConfig()
    truth = (3.0, 4.0)
    scan = _scan_of(CORNER, truth, math.pi)  # facing the corner's wall at x = 0, side walls at y = 0, 10
    believed = (truth[0] + error_m[0], truth[1] + error_m[1])
    points = scan_points(scan, np.array([*believed, math.pi]), cfg.max_range_m)
    fit = fit_scan(surfaces, points, believed, believed, cfg)
    assert fit.ok is not disagrees, fit
    assert fit.offset_m == pytest.approx(math.hypot(*error_m), abs=0.03)


def test_along_a_lone_wall_nothing_is_measured_so_nothing_is_refused():
    wall = [((-50.0, 0.0), (50.0, 0.0))]
    surfaces, cfg = _room(wall), MapCheckConfig()
    scan = _scan_of(wall, (0.0, 3.0), -math.pi / 2)  # facing the wall: only y is seen
    believed = (0.5, 3.0)  # half a metre off along the wall
    fit = fit_scan(
        surfaces, scan_points(scan, np.array([*believed, -math.pi / 2]), 30.0), believed, believed, cfg
    )
    assert fit.ok and fit.offset_m < 0.01, fit
    off_across = (0.0, 3.2)
    pts = scan_points(scan, np.array([*off_across, -math.pi / 2]), 30.0)
    assert not fit_scan(surfaces, pts, off_across, off_across, cfg).ok
