"""Map walls are never free to cross: the room scenario (phone behind a shut door, seed Fig. 19).

With the per-wall loss free down to 0 dB, weak readings behind two walls were explained by distance
alone: the estimate went behind the room, into the quadrant the route never saw. These tuning seeds of
``sextant eval rf --scenario room`` (the real simulator, its walls, reflections and noise) missed by
6.6-8.2 m so."""

from __future__ import annotations

import numpy as np
import pytest

from sextant.drivers.sim.wifi import WifiConfig
from sextant.eval.rf import SCORE_M, DriveConfig, PoseNoiseConfig, run_once
from sextant.services.detector.core import DetectorConfig
from sextant.services.detector.lateration import WALL_LOSS_RANGE_DB, project


@pytest.mark.parametrize("seed", [35, 47, 62])
def test_a_phone_behind_a_shut_door_is_placed_in_its_room(seed: int) -> None:
    result = run_once("room", seed, PoseNoiseConfig(), DriveConfig(), DetectorConfig(), WifiConfig())
    (phone,) = result.phones
    final = phone.final_m["sextant"]
    assert final is not None
    assert float(np.linalg.norm(final - phone.truth_m)) < SCORE_M


def test_the_wall_loss_is_kept_at_a_walls_least() -> None:
    theta = np.array([0.0, 0.0, 0.5, 2.5, 0.0, -4.0])
    assert project(theta)[5] == WALL_LOSS_RANGE_DB[0] > 0.0
