"""Is the published covariance honest? The map's share of it, and the eval's consistency figure."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from sextant.eval.localization import PointResult, consistency
from sextant.services.estimator import factors as fx
from sextant.services.estimator.core import MapErrorFloor
from sextant.services.estimator.features import FeatureConfig, FeatureExtractor
from sextant.services.estimator.mapmodel import MapModel
from sextant.world.geometry import Pose2
from sextant.world.map import WorldMap
from tests.estimator.scenes import beams, pillar, vec

POSE = Pose2(0.0, 0.0, 0.0)


def _measurements(world):
    ex = FeatureExtractor(MapModel.from_world(WorldMap(tuple(world))), FeatureConfig())
    return ex.extract(beams(world, POSE), vec(POSE), 0.01, 0.001)


def test_one_near_pillar_fixes_the_pose_no_better_than_its_cad_error():
    (m,) = _measurements([pillar(6.0, 1.0, "rounded")])
    floor = MapErrorFloor(memory_s=10.0)
    floor.add(m, vec(POSE), 0.0)
    sigma = np.sqrt(np.diag(floor.cov(0.0, 0.0))[:2])
    # Along the line of sight (x) the pillar's CAD error is the pose's; across it, a pillar seen alone
    # leaves the heading free, which takes a share of it.
    assert abs(sigma[0] - fx.MAP_SIGMA_M) < 0.1 * fx.MAP_SIGMA_M
    assert 0.5 * fx.MAP_SIGMA_M < sigma[1] <= 1.01 * fx.MAP_SIGMA_M


def test_repeated_views_do_not_shrink_the_map_share_but_other_entities_do():
    (m,) = _measurements([pillar(6.0, 1.0, "rounded")])
    floor = MapErrorFloor(memory_s=10.0)
    for k in range(50):
        floor.add(m, vec(POSE), 0.1 * k)
    once = MapErrorFloor(memory_s=10.0)
    once.add(m, vec(POSE), 4.9)
    assert np.allclose(floor.cov(4.9, 0.0), once.cov(4.9, 0.0))
    # A second pillar seen the same way (another map entity, its own CAD error) halves it.
    floor.add(dataclasses.replace(m, feature=m.feature + 1), vec(POSE), 5.0)
    assert np.allclose(floor.cov(5.0, 0.0), 0.5 * once.cov(4.9, 0.0), rtol=0.02, atol=1e-9)
    # Out of memory, the entities no longer fix the pose: no map share left.
    assert np.trace(floor.cov(30.0, 0.0)[:2, :2]) < 1e-9


def _points(errors_m: np.ndarray, cov: np.ndarray) -> list[PointResult]:
    c = tuple(float(v) for v in cov.ravel())
    return [
        PointResult(i, True, "", (e[0], e[1], 0.0), (0.0, 0.0, 0.0), cov_xy=c) for i, e in enumerate(errors_m)
    ]


def test_the_consistency_figure_is_95_percent_for_an_honest_covariance_and_less_for_an_overconfident():
    rng = np.random.default_rng(3)
    cov = np.array([[1.0e-4, 0.3e-4], [0.3e-4, 0.25e-4]])
    errors = rng.multivariate_normal(np.zeros(2), cov, size=4000)
    honest = consistency(_points(errors, cov))
    assert abs(honest["inside_95_fraction"] - 0.95) < 0.015
    assert abs(honest["nees_mean"] - 2.0) < 0.15
    over = consistency(_points(errors, cov / 9.0))  # claims three times better than it is
    assert over["inside_95_fraction"] < 0.5 and over["nees_mean"] > 15.0
    assert math.isnan(consistency([])["inside_95_fraction"])
