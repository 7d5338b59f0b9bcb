"""Gas surveys: in a big room a detector's first strong reading is not next to the source, so the
detector asks its robot's explore service to sweep the room (stop and read across it) and keeps the
room's strongest reading. The detector asks once per big room and never for a small one; the planner's
sweep covers the map room from the robot's place and back; the eval's ``Follower`` drives a route as
``rf.drive`` does and takes the detour; with the sweep the source is placed closer than without it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sextant.drivers.sim.co2 import Co2Sensor, Co2SensorConfig, GasPlume, GasSource, PlumeConfig
from sextant.drivers.sim.venues.common import feature
from sextant.eval.explore import ExploreConfig, Explorer, FloorPlan
from sextant.eval.gas import Follower, answer_surveys
from sextant.eval.rf import DriveConfig, PoseNoiseConfig, Scene, drive, pose_message
from sextant.schemas import DetectionKind
from sextant.schemas.estimation_pb2 import SurveyRequest as SurveyRequestMessage
from sextant.services.bus import streams as st
from sextant.services.detector.core import DetectorConfig, DetectorCore, survey_message
from sextant.services.detector.gas import GasConfig, GasDetector
from sextant.world.geometry import Segments
from sextant.world.map import FeatureKind, Line, WorldMap
from tests.detector.test_gas import BIG_SMALL_DOORS, BIG_SMALL_WALLS, STRONG_BIG, WEAK_SMALL, room_map
from tests.sim.test_co2 import walls

START = (0, -1.0, 16.3)  # the hallway's west end
BIG_ROOM = (0.0, 0.0, 11.0, 15.0)
EXACT_POSES = PoseNoiseConfig(white_sigma_m=0.0, drift_m_per_sqrt_m=0.0)


@pytest.fixture(scope="module")
def explorer() -> Explorer:
    """The planner on the map of the big and the small room off the hallway (the map is the world)."""
    world = WorldMap(
        tuple(
            [feature(FeatureKind.WALL, [Line((x0, y0), (x1, y1))]) for x0, y0, x1, y1 in BIG_SMALL_WALLS]
            + [feature(FeatureKind.DOOR, [Line((x0, y0), (x1, y1))]) for x0, y0, x1, y1 in BIG_SMALL_DOORS]
        )
    )
    return Explorer([FloorPlan(0, world)], ExploreConfig(groups=(((0,), 1),)))


def in_big_room(x_m: float, y_m: float) -> bool:
    x0, y0, x1, y1 = BIG_ROOM
    return x0 < x_m < x1 and y0 < y_m < y1


def search(explorer: Explorer, sources: list[GasSource], survey: bool, config: GasConfig) -> GasDetector:
    """One robot on its planned route through the rooms, an SCD30 read every 2 s, its surveys answered
    (or not)."""
    plume = GasPlume(sources, {0: walls(BIG_SMALL_WALLS)}, PlumeConfig())
    plume.spin_up(3600.0)
    sensor = Co2Sensor(plume, Co2SensorConfig(), np.random.default_rng(4))
    detector = GasDetector(config, room_map())
    scene = Scene("rooms", {0: Segments.empty()}, {0: 0.0}, [])
    route = explorer.routes(START)["r1"]
    follower = Follower(route, scene, DriveConfig(start_s=3600.0), EXACT_POSES, np.random.default_rng(1))
    answered = 0
    tick = 0
    while (pose := follower.step()) is not None:
        stamp, (x, y, _) = int(pose.stamp_ns[0]), pose.truth_m[0]
        detector.add_pose(stamp, pose.pose_m[0], 0)
        if tick % 10 == 0:  # poses at 5 Hz, a reading every 2 s
            reading = sensor.measure(stamp, float(x), float(y), 0, 0.4)
            detector.add_reading(stamp, reading.co2_ppm, reading.valid)
        tick += 1
        if survey:  # the requests as the detector service sends them
            asked = [survey_message("r1", req) for req in detector.surveys[answered:]]
            answered = len(detector.surveys)
            answer_surveys(asked, {"r1": follower}, explorer)
    return detector


def error_m(detector: GasDetector, source: GasSource) -> float:
    """The distance from the source to the detection nearest it (inf: none)."""
    d = [math.dist(det.position_m[:2], (source.x_m, source.y_m)) for det in detector.detections]
    return min(d, default=math.inf)


def test_emission_rule_asks_once_for_a_survey_of_the_big_room_and_never_of_the_small_one(explorer) -> None:
    rule = GasConfig(rule="emission", deconvolve=False)
    asked = search(explorer, [STRONG_BIG, WEAK_SMALL], False, rule).surveys
    assert len(asked) == 1
    assert in_big_room(asked[0].x_m, asked[0].y_m)
    assert search(explorer, [WEAK_SMALL], False, rule).surveys == []  # a small room is placed by one look
    assert search(explorer, [], False, rule).surveys == []
    off = GasConfig(rule="emission", survey_fraction=0.0)
    assert search(explorer, [STRONG_BIG], False, off).surveys == []
    with pytest.raises(ValueError, match="survey_fraction"):
        GasConfig(survey_fraction=1.5)


def test_a_survey_stops_across_the_map_room_and_comes_back(explorer) -> None:
    here = (0, 5.5, 16.3)  # in the hallway at the big room's door
    sweep = explorer.survey((0, 4.0, 6.0), here)
    stops = [(x, y) for _, x, y, dwell in sweep if dwell > 0.0]
    cfg = explorer.config
    assert all(dwell in (0.0, cfg.survey_dwell_s) for *_, dwell in sweep)
    assert len(stops) >= (11 * 15) / cfg.survey_spacing_m**2 * 0.8
    assert all(in_big_room(x, y) for x, y in stops)
    # Every place of the room is within about a spacing of a stop: its strongest settled reading is
    # next to any source in it.
    grid = [(x, y) for x in np.arange(0.5, 11.0, 0.5) for y in np.arange(0.5, 15.0, 0.5)]
    assert max(min(math.dist(p, s) for s in stops) for p in grid) < cfg.survey_spacing_m
    assert math.dist(sweep[0][1:3], here[1:]) < 0.3 and math.dist(sweep[-1][1:3], here[1:]) < 0.3
    assert explorer.survey((0, 30.0, 40.0), here) == []  # off the map: nothing to sweep


def test_the_follower_drives_the_route_as_rf_drive_does_and_returns_from_a_detour() -> None:
    scene = Scene("line", {0: Segments.empty()}, {0: 0.0}, [])
    route = [(0, 0.0, 0.0, 0.0), (0, 10.0, 0.0, 4.0), (0, 10.0, 6.0, 0.0)]
    cfg = DriveConfig(start_s=100.0)
    planned = drive(route, scene, cfg, EXACT_POSES, np.random.default_rng(0))
    follower = Follower(route, scene, cfg, EXACT_POSES, np.random.default_rng(0))
    driven = list(iter(follower.step, None))
    assert np.allclose(np.vstack([p.truth_m for p in driven]), planned.truth_m)
    assert [int(p.stamp_ns[0]) for p in driven] == planned.stamp_ns.tolist()
    detoured = Follower(route, scene, cfg, EXACT_POSES, np.random.default_rng(0))
    for _ in range(31):  # the start, then 3 m along the first leg
        detoured.step()
    length = detoured.detour([(0, 3.0, 4.0, 2.0)])
    assert length == pytest.approx(8.0)
    rest = list(iter(detoured.step, None))
    xy = np.vstack([p.truth_m[:, :2] for p in rest])
    assert np.isclose(xy, [3.0, 4.0]).all(axis=1).sum() == 1 + 10  # arriving, then 2 s at 5 Hz
    assert len(rest) == len(driven) - 31 + 2 * 40 + 10  # 4 m out and back at 0.1 m a tick, the stop
    assert np.allclose(rest[-1].truth_m[0, :2], [10.0, 6.0])


@pytest.mark.parametrize("where", [(3.0, 5.0), (2.0, 12.5), (5.5, 2.0)])
def test_a_survey_places_a_big_rooms_source_closer_than_the_route_alone(explorer, where) -> None:
    """Read on the move with the sensor's lag placed 20 s back, the route's strongest reading lands
    metres from the source; the sweep's strongest settled reading is next to it."""
    source = GasSource("30GG", *where, 0, 25.0)
    rule = GasConfig(rule="emission", deconvolve=False)
    swept = error_m(search(explorer, [source], True, rule), source)
    assert swept < 2.0
    assert error_m(search(explorer, [source], False, rule), source) > swept + 1.0


def test_a_corridor_detection_asks_to_look_around_and_moves_into_the_room_it_came_from() -> None:
    """The seed's Alpha runs placed gas 5-6 m from the room it came from, in the space outside: a
    detection in the hallway asks for a look into the rooms around it, and the stronger reading in
    the room 5.5 m away takes the hallway's detection in (the threshold rule keeps both)."""
    stays = [((35.0, 16.3), 420.0, 300), ((26.5, 16.3), 720.0, 60), ((21.5, 14.0), 2000.0, 60)]

    def run(config: GasConfig) -> GasDetector:
        detector = GasDetector(config, room_map())
        t = 0
        for (x, y), ppm, seconds in stays:
            for _ in range(seconds):
                t += 10**9
                detector.add_pose(t, np.array([x, y, 0.0]), 0)
                detector.add_reading(t, ppm)
        return detector

    emission = run(GasConfig(rule="emission", deconvolve=False, lag_s=0.0))
    assert [tuple(np.round(d.position_m[:2], 1)) for d in emission.detections] == [(21.5, 14.0)]
    asked = [(r.x_m, r.y_m, r.radius_m) for r in emission.surveys]
    assert asked == [(26.5, 16.3, GasConfig().room_radius_m)]  # once, not at every reading
    assert len(run(GasConfig(threshold_ppm=700.0, deconvolve=False, lag_s=0.0)).detections) == 2


def test_a_look_around_stops_once_in_each_room_near_the_reading(explorer) -> None:
    here = (0, 30.0, 16.3)
    by_small = [(x, y) for _, x, y, dwell in explorer.survey((0, 21.5, 16.3), here, 6.0) if dwell > 0.0]
    assert len(by_small) == 1 and 20.0 < by_small[0][0] < 23.0 and 13.0 < by_small[0][1] < 15.0
    by_big = [(x, y) for _, x, y, dwell in explorer.survey((0, 8.0, 16.3), here, 6.0) if dwell > 0.0]
    assert len(by_big) == 1 and in_big_room(*by_big[0])
    assert explorer.survey((0, 30.0, 16.3), here, 6.0) == []  # no room within 6 m of there


def test_the_detector_core_sends_each_request_once_on_the_survey_stream(explorer) -> None:
    """What the service publishes: one ``SurveyRequest`` per big room, for the robot's driver."""
    plume = GasPlume([STRONG_BIG], {0: walls(BIG_SMALL_WALLS)}, PlumeConfig())
    plume.spin_up(3600.0)
    sensor = Co2Sensor(plume, Co2SensorConfig(), np.random.default_rng(4))
    core = DetectorCore("r1", DetectorConfig(gas_rule="emission", gas_deconvolve=False), rooms=room_map())
    scene = Scene("rooms", {0: Segments.empty()}, {0: 0.0}, [])
    route = explorer.routes(START)["r1"]
    follower = Follower(route, scene, DriveConfig(start_s=3600.0), EXACT_POSES, np.random.default_rng(1))
    sent = []
    for tick, pose in enumerate(iter(follower.step, None)):
        out = core.handle("sx/r1/pose", pose_message("r1", pose, 0, 0.0))
        if tick % 10 == 0:
            x, y, _ = pose.truth_m[0]
            reading = sensor.measure(int(pose.stamp_ns[0]), float(x), float(y), 0, 0.4)
            reading.header.robot = "r1"
            out += core.handle("sx/r1/co2", reading)
        sent += [o.msg for o in out if o.stream == "survey"]
    [request] = sent
    assert isinstance(request, SurveyRequestMessage) and st.stream("survey").record
    assert (request.header.robot, request.kind, request.floor) == ("r1", DetectionKind.DETECTION_KIND_GAS, 0)
    assert in_big_room(request.x_m, request.y_m) and request.radius_m == 0.0
    assert request.evidence > 0 and "sweep the room at" in request.reason


def test_the_default_rule_is_emission_where_the_maps_rooms_are_known() -> None:
    assert DetectorConfig().gas_rule == "auto"
    assert DetectorCore("r1").gas.config.rule == "threshold"  # no map: the reading alone
    assert DetectorCore("r1", rooms=room_map()).gas.config.rule == "emission"
    with pytest.raises(ValueError, match="gas_rule: 'peak' is not one of auto, threshold"):
        DetectorConfig(gas_rule="peak").validate()
