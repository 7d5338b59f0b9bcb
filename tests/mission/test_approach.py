"""Each point's first direction: from what the map says the laser will see, and the gate's answers."""

from __future__ import annotations

import math

from sextant.services.mission.approach import ApproachChooser, ApproachConfig
from sextant.services.mission.marking import MarkingConfig, run_up
from sextant.services.mission.visibility import MapView
from sextant.world.geometry import Pose2
from sextant.world.map import WorldMap
from tests.estimator.scenes import pillar, wall

MOUNT = Pose2(0.15, 0.0, 0.0)


def _run_for(xy):
    return lambda yaw: run_up(xy, yaw, "A1", MarkingConfig())


def _hall() -> WorldMap:
    """A hall's east end: its south wall, its east wall and two pillars near that; open to the west."""
    return WorldMap(
        (wall(0.0, 0.0, 100.0, 0.0), wall(100.0, 0.0, 100.0, 40.0), pillar(92.0, 8.0), pillar(92.0, 20.0))
    )


def test_facing_the_end_wall_sees_both_directions_facing_the_open_hall_does_not():
    view = MapView(_hall())
    east = view.view([Pose2(80.0, 2.0, 0.0).compose(MOUNT)])
    west = view.view([Pose2(80.0, 2.0, math.pi).compose(MOUNT)])
    assert east.walls == 2 and east.pillars_near + east.pillars_far == 2
    assert east.sigma_m < 0.012
    assert west.pillars_near + west.pillars_far == 0 and west.walls <= 1
    assert west.sigma_m > 0.05  # nothing ahead fixes x


def test_the_chooser_starts_with_the_direction_the_map_says_will_see_enough():
    chooser = ApproachChooser(ApproachConfig(enabled=True), MapView(_hall()), MOUNT)
    xy = (80.0, 2.0)
    yaw, why = chooser.choose(xy, math.pi, _run_for(xy))
    assert yaw == 0.0 and "near pillar" in why
    yaw, why = chooser.choose(xy, 0.0, _run_for(xy))  # already the better one
    assert yaw == 0.0 and why == ""
    off = ApproachChooser(ApproachConfig(enabled=False), MapView(_hall()), MOUNT)
    assert off.choose(xy, math.pi, _run_for(xy)) == (math.pi, "")


def test_without_a_map_the_gate_answers_nearby_decide():
    chooser = ApproachChooser(ApproachConfig(enabled=True, memory_m=10.0), None, MOUNT)
    xy = (50.0, 10.0)
    assert chooser.choose(xy, 0.0, _run_for(xy)) == (0.0, "")
    chooser.record((45.0, 10.0), 0.0, False)  # refused eastwards 5 m back
    assert chooser.choose(xy, 0.0, _run_for(xy))[0] == 0.0  # the opposite one unknown: keep the text's
    chooser.record((45.0, 10.0), math.pi, True)  # and marked westwards
    yaw, why = chooser.choose(xy, 0.0, _run_for(xy))
    assert abs(yaw) == math.pi and "refused" in why
    assert chooser.choose((70.0, 10.0), 0.0, _run_for((70.0, 10.0)))[0] == 0.0  # too far away
    # Started the other way at 50 m (and marked there): the line's next points follow, step by step.
    chooser.record(xy, math.pi, True)
    assert abs(chooser.choose((58.0, 10.0), 0.0, _run_for((58.0, 10.0)))[0]) == math.pi
    chooser.record((48.0, 10.0), 0.0, True)  # eastwards passed since
    assert chooser.choose((50.0, 10.0), 0.0, _run_for(xy))[0] == 0.0
