"""Errors that repeat from scan to scan are counted once per decorrelation length (``ViewWeights``)."""

from __future__ import annotations

import math

import numpy as np

from sextant.services.estimator.core import ViewWeights
from sextant.services.estimator.features import BearingMeasurement, WallMeasurement


def test_a_first_sighting_counts_fully_and_a_repeat_from_the_same_place_hardly():
    views = ViewWeights(per_m=0.5, per_rad=0.01, floor=0.02)
    here = np.array([10.0, 5.0, 0.3])
    assert views.weight(("map", 3), here) == 1.0
    assert views.weight(("map", 3), here) == 0.02  # the same view again: nothing new but noise
    assert views.weight(("map", 4), here) == 1.0  # another entity is news
    moved = here + np.array([0.25, 0.0, 0.0])
    assert math.isclose(views.weight(("map", 3), moved), 0.5)  # half a decorrelation length
    turned = moved + np.array([0.0, 0.0, 0.02])
    assert views.weight(("map", 3), turned) == 1.0  # the beam grid moved over the silhouette


def test_weighing_inflates_the_covariance_of_a_repeated_measurement():
    views = ViewWeights(per_m=0.5, per_rad=0.01, floor=0.05)
    wall = WallMeasurement(0, 0.0, 10.0, np.array([10.0, 0.0]), np.diag([1e-4, 1e-6]), 30, feature=2)
    bearing = BearingMeasurement(1, np.zeros(2), np.zeros(2), 0.1, 0.004, 3, feature=7)
    here = np.array([0.0, 0.0, 0.0])
    assert views.weigh(wall, here) is wall and views.weigh(bearing, here) is bearing
    assert np.allclose(views.weigh(wall, here).cov, wall.cov / 0.05)
    assert math.isclose(views.weigh(bearing, here).sigma_rad, 0.004 / math.sqrt(0.05))
    off = ViewWeights(per_m=0.0, per_rad=0.01, floor=0.05)  # disabled: every scan counts
    off.weigh(wall, here)
    assert off.weigh(wall, here) is wall
