"""The laser's range-bias variable: a random walk, so that its information is bounded and it follows
the device.

A robot driving its laps sees the same walls and pillars, with the same CAD errors, scan after scan;
one bias variable for the whole run took each scan as news and, after an hour, read 14 mm off with a
0.3 mm sigma (session 4). Re-keyed with a process noise, it keeps about the last minute or two.
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import X

from sextant.drivers.sim.robot import SimConfig, SimRobot
from sextant.drivers.sim.venues.common import write_venue
from sextant.drivers.sim.venues.hall import make_hall
from sextant.schemas import Header, InitialPose, VelocityCommand
from sextant.services.estimator import factors as fx
from sextant.services.estimator.core import EstimatorCore, PoseGraph
from sextant.services.estimator.mapmodel import MapModel
from sextant.world.map import WorldMap, read_dxf

NS = 1_000_000_000


def run_graph(seconds: float, step_mm: float = 2.0, rate_hz: float = 20.0) -> tuple[list, PoseGraph]:
    """A pose graph fed a direct 1 mm reading of the bias's offset on every scan (the stand-in for
    the walls and pillars), the device's offset stepping by ``step_mm`` halfway; per scan
    (time s, true offset, estimate, sigma), all in mm."""
    graph, rows = PoseGraph(lag_s=2.0), []
    reading = gtsam.noiseModel.Diagonal.Sigmas(np.array([0.001, 1.0, 1.0]))
    for k in range(int(seconds * rate_hz)):
        t = k / rate_hz
        truth = 0.005 + (step_mm * 1e-3 if t >= seconds / 2 else 0.0)
        factors = gtsam.NonlinearFactorGraph()
        factors.add(gtsam.PriorFactorPose2(X(k), gtsam.Pose2(), gtsam.noiseModel.Isotropic.Sigma(3, 1e-3)))
        factors.add(gtsam.PriorFactorVector(graph.bias_key, np.array([truth, 0.0, 0.0]), reading))
        graph.key = k
        graph.add(int(t * NS), gtsam.Pose2(), factors)
        sigma = math.sqrt(graph.smoother.marginalCovariance(graph.bias_key)[0, 0])
        rows.append((t, truth * 1e3, graph.bias[0] * 1e3, sigma * 1e3))
    return rows, graph


def test_the_bias_is_a_random_walk_whose_information_is_bounded_and_which_follows_the_device():
    rows, graph = run_graph(60.0)
    assert graph.bias_key != PoseGraph.BIAS  # re-keyed along the way, the old keys marginalised
    keys = {
        int(gtsam.Symbol(k).index())
        for k in graph.smoother.getLinearizationPoint().keys()  # noqa: SIM118 (gtsam Values)
        if gtsam.Symbol(k).chr() == ord("C")
    }
    assert len(keys) <= math.ceil(2.0 / fx.RANGE_BIAS_REKEY_S) + 1, keys
    # 1200 readings of 1 mm would make one variable sure to 0.03 mm; the walk keeps the last minute
    # or so: sigma settles at (q^2 / information rate)^(1/4)
    floor_mm = (fx.RANGE_BIAS_WALK_M_PER_SQRT_S**2 * 1e6 / 20.0) ** 0.25
    assert min(r[3] for r in rows[400:]) > 0.7 * floor_mm, (floor_mm, rows[-1])
    # it follows a device that changed (a single variable would sit at the 1 mm mean of both halves)
    _, truth, estimate, sigma = rows[-1]
    assert abs(estimate - truth) < 0.3, rows[-1]
    assert abs(estimate - truth) < 3 * sigma + 0.05, rows[-1]


@pytest.fixture(scope="module")
def driven() -> tuple[EstimatorCore, np.ndarray]:
    return drive(20.0)


def drive(seconds: float, speed_mps: float = 0.5) -> tuple[EstimatorCore, np.ndarray]:
    """A robot driving straight along a clear lane for ``seconds`` of 10 Hz scans, seeing the same
    walls and pillars all the way; the core, and the device's true bias terms."""
    with tempfile.TemporaryDirectory() as tmp:
        venue = Path(tmp)
        write_venue(venue, make_hall(seed=7))
        model = MapModel.from_world(read_dxf(venue / "map.dxf"))
        start = (*clear_lane(read_dxf(venue / "world.dxf"), model.bounds_m, seconds * speed_mps + 2.0), 0.0)
        robot = SimRobot(SimConfig(venue=venue, seed=3, start=list(start), scan_rate_hz=10.0), "r1", 0)
    core = EstimatorCore("r1", model)
    init = InitialPose(header=Header(stamp_ns=0), x_m=start[0], y_m=start[1], yaw_rad=start[2])
    init.covariance.extend(np.diag([0.01**2, 0.01**2, 0.002**2]).ravel().tolist())
    core.handle("sx/r1/initial_pose", init)
    robot.command(VelocityCommand(linear_mps=speed_mps, angular_radps=0.0))
    while robot.stamp_ns < seconds * NS:
        for stream, msg in robot.advance(robot.stamp_ns + NS // 10):
            if stream in ("odom", "scan"):
                core.handle(f"sx/r1/{stream}", msg)
    # the test is the evaluator: it reads the device's truth and looks inside the core
    theta = robot.laser.beam_angles_rad
    basis = np.stack([np.ones_like(theta), np.cos(theta), np.sin(theta)], 1)
    truth = np.linalg.lstsq(basis, robot.laser.systematic_error_m, rcond=None)[0]
    return core, truth


def clear_lane(world: WorldMap, bounds_m, length_m: float, clearance_m: float = 2.0) -> tuple[float, float]:
    """A start (x, y) a third of the way along the hall from which ``length_m`` along +x keeps
    ``clearance_m`` from everything in the world."""
    x0, y0, x1, y1 = bounds_m
    segs = world.laser_segments()
    d = segs.p2 - segs.p1
    xs = x0 + (x1 - x0) / 3 + np.arange(0.0, length_m, 0.25)
    for y in np.arange(y0 + 5.0, y1 - 5.0, 0.5):
        pts = np.column_stack([xs, np.full_like(xs, y)])
        t = np.clip(((pts[:, None] - segs.p1) * d).sum(-1) / np.maximum((d * d).sum(1), 1e-12), 0.0, 1.0)
        if np.hypot(*np.moveaxis(segs.p1 + t[..., None] * d - pts[:, None], -1, 0)).min() > clearance_m:
            return float(xs[0]), float(y)
    raise AssertionError("no clear lane in the hall")


def test_driven_along_a_row_the_bias_is_where_it_says_it_is(driven):
    core, truth = driven
    graph = core._graph
    assert core.scans_processed > 180
    sigma = np.sqrt(np.diag(graph.smoother.marginalCovariance(graph.bias_key)))
    assert (sigma < fx.RANGE_BIAS_PRIOR_SIGMAS_M).all(), sigma  # the scans told it something
    assert (np.abs(graph.bias - truth) < 3.0 * sigma).all(), (graph.bias, truth, sigma)
