"""CO2: a robot that drives past and into a room with a source detects it within 5 m, with the 20 s
lag compensated along its path; a run without a source detects nothing. The emission rule, with the
map's rooms, tells a strong source in a big room from a weak one in a small room, which no threshold
on the reading can."""

from __future__ import annotations

import itertools

import ezdxf
import numpy as np
import pytest

from sextant.drivers.sim.co2 import Co2Sensor, Co2SensorConfig, GasPlume, GasSource, PlumeConfig
from sextant.services.detector.core import DetectorConfig, DetectorCore
from sextant.services.detector.gas import GasConfig, GasDetector, RoomMap
from sextant.world.geometry import SegmentKind, Segments
from tests.sim.test_co2 import room_with_door, walls

NS = 1_000_000_000
SOURCE = (1.5, 0.8)


def visit_path(speed_mps: float = 0.5) -> list[np.ndarray]:
    """Along the hallway (y = 3.5), into the room through its door (x 1..2), a look around for 15 s,
    back out and on down the hallway; one pose per second."""
    legs = [(-15.0, 3.5), (1.5, 3.5), (1.5, 1.0), (1.5, 1.0), (1.5, 3.5), (25.0, 3.5)]
    out = [np.array(legs[0])]
    for a, b in itertools.pairwise(legs):
        a, b = np.array(a), np.array(b)
        steps = max(int(np.linalg.norm(b - a) / speed_mps), 15)
        out += [a + (b - a) * (k / steps) for k in range(1, steps + 1)]
    return out


def drive(sources: list[GasSource], config: GasConfig) -> list:
    plume = GasPlume(sources, {0: room_with_door(True)}, PlumeConfig())
    plume.spin_up(3600.0)
    sensor = Co2Sensor(plume, Co2SensorConfig(), np.random.default_rng(4))
    detector = GasDetector(config)
    t0 = 3600 * NS
    for k, xy in enumerate(visit_path()):
        stamp = t0 + k * NS
        detector.add_pose(stamp, np.array([xy[0], xy[1], 0.0]), 0)
        reading = sensor.measure(stamp, float(xy[0]), float(xy[1]), 0, 0.4)
        detector.add_reading(stamp, reading.co2_ppm, reading.valid)
    return detector.detections


def test_source_found_within_5_m_with_lag_compensation() -> None:
    dets = drive([GasSource("57GG", *SOURCE, 0, 60.0)], GasConfig())
    assert len(dets) == 1
    assert np.linalg.norm(dets[0].position_m[:2] - np.array(SOURCE)) < 5.0
    # Without compensation the strongest (lagged) reading is placed down the hallway, farther away.
    late = drive([GasSource("57GG", *SOURCE, 0, 60.0)], GasConfig(lag_s=0.0))
    assert late and np.linalg.norm(late[0].position_m[:2] - np.array(SOURCE)) > np.linalg.norm(
        dets[0].position_m[:2] - np.array(SOURCE)
    )


def test_clean_run_has_no_detection() -> None:
    assert drive([], GasConfig()) == []


def test_rise_rule_finds_a_weak_source_the_threshold_misses() -> None:
    """A weak release (its room peaks far below 1400 ppm) stands out of the hallway's air: the rise
    rule detects it at the source, the absolute threshold does not, and clean air gives nothing."""
    weak = [GasSource("41-G", *SOURCE, 0, 10.0)]
    assert drive(weak, GasConfig(threshold_ppm=1400.0)) == []
    dets = drive(weak, GasConfig(rule="rise", rise_margin_ppm=200.0))
    assert len(dets) == 1
    assert dets[0].peak_ppm < 1400.0
    assert np.linalg.norm(dets[0].position_m[:2] - np.array(SOURCE)) < 2.0
    assert drive([], GasConfig(rule="rise", rise_margin_ppm=200.0)) == []


def test_bad_rule_is_named() -> None:
    with pytest.raises(ValueError, match="rule 'gradient'"):
        GasConfig(rule="gradient")


# -- the emission rule: a source's strength, not its room's air ---------------------------------------
# A big room (11 x 15 m, door x 5..6) and a small one (3 x 2 m, door x 21..22) off a 2.7 m hallway;
# the simulator's walls hold gas back, the robot's map also draws the doors (shut, for the rooms).
BIG_SMALL_WALLS = [
    (0.0, 0.0, 11.0, 0.0), (11.0, 0.0, 11.0, 15.0), (0.0, 0.0, 0.0, 15.0), (0.0, 15.0, 5.0, 15.0),
    (6.0, 15.0, 11.0, 15.0), (20.0, 13.0, 23.0, 13.0), (23.0, 13.0, 23.0, 15.0), (20.0, 13.0, 20.0, 15.0),
    (11.0, 15.0, 21.0, 15.0), (22.0, 15.0, 40.0, 15.0), (-2.0, 15.0, 0.0, 15.0), (-2.0, 17.7, 40.0, 17.7),
    (-2.0, 15.0, -2.0, 17.7), (40.0, 15.0, 40.0, 17.7),
]  # fmt: skip
BIG_SMALL_DOORS = [(5.0, 15.0, 6.0, 15.0), (21.0, 15.0, 22.0, 15.0)]
STRONG_BIG = GasSource(
    "30GG", 3.0, 5.0, 0, 25.0
)  # a cylinder in the big room, 3.5 m from where the robot stops
WEAK_SMALL = GasSource("31G-", 21.5, 13.5, 0, 8.0)  # a person-sized release in the small room


def room_map() -> RoomMap:
    return RoomMap({0: Segments.concat([walls(BIG_SMALL_WALLS), walls(BIG_SMALL_DOORS, SegmentKind.DOOR)])})


def rooms_path() -> list[np.ndarray]:
    """Down the hallway, into the big room's middle (60 s stop), on into the small room (40 s stop),
    and out to the hallway's far end; 0.5 m a second."""
    legs = [((-1.0, 16.3), 0), ((5.5, 16.3), 0), ((5.5, 7.5), 60), ((5.5, 16.3), 0), ((21.5, 16.3), 0)]
    legs += [((21.5, 14.0), 40), ((21.5, 16.3), 0), ((39.0, 16.3), 0)]
    out = [np.array(legs[0][0])]
    for (a, _), (b, dwell) in itertools.pairwise(legs):
        a, b = np.array(a), np.array(b)
        n = max(int(np.linalg.norm(b - a) / 0.5), 1)
        out += [a + (b - a) * k / n for k in range(1, n + 1)] + [b] * dwell
    return out


def drive_rooms(sources: list[GasSource], config: GasConfig) -> list:
    plume = GasPlume(sources, {0: walls(BIG_SMALL_WALLS)}, PlumeConfig())
    plume.spin_up(3600.0)
    sensor = Co2Sensor(plume, Co2SensorConfig(), np.random.default_rng(4))
    detector = GasDetector(config, room_map())
    for k, xy in enumerate(rooms_path()):
        stamp = (3600 + k) * NS
        detector.add_pose(stamp, np.array([xy[0], xy[1], 0.0]), 0)
        reading = sensor.measure(stamp, float(xy[0]), float(xy[1]), 0, 0.4)
        detector.add_reading(stamp, reading.co2_ppm, reading.valid)
    return detector.detections


def near(dets: list, source: GasSource) -> list:
    return [d for d in dets if np.linalg.norm(d.position_m[:2] - np.array([source.x_m, source.y_m])) < 5.0]


def test_emission_rule_finds_a_strong_source_in_a_big_room_not_a_weak_one_in_a_small_room() -> None:
    rule = GasConfig(rule="emission")
    both = drive_rooms([STRONG_BIG, WEAK_SMALL], rule)
    assert near(both, STRONG_BIG) and len(near(both, STRONG_BIG)) == len(both)
    assert drive_rooms([WEAK_SMALL], rule) == []
    assert drive_rooms([], rule) == []
    # No level of the threshold rule does it: the small room's air reads higher than the big room's,
    # so the highest threshold that still finds the strong source finds the weak one too.
    low = drive_rooms([STRONG_BIG, WEAK_SMALL], GasConfig(threshold_ppm=450.0))
    strong_peak = max(d.peak_ppm for d in near(low, STRONG_BIG))
    assert max(d.peak_ppm for d in near(low, WEAK_SMALL)) > strong_peak
    level = drive_rooms([STRONG_BIG, WEAK_SMALL], GasConfig(threshold_ppm=strong_peak))
    assert near(level, STRONG_BIG) and near(level, WEAK_SMALL)


def test_room_map_counts_the_floor_joined_to_a_point_within_the_radius() -> None:
    rooms = room_map()
    small = rooms.area_m2(21.5, 14.0, 0, 6.0)
    assert 4.0 <= small <= 6.0  # 3 x 2 m less the wall cells
    assert 150.0 <= rooms.area_m2(5.5, 7.5, 0, 20.0) <= 165.0  # the whole big room, not the hallway
    assert 90.0 <= rooms.area_m2(5.5, 7.5, 0, 6.0) <= np.pi * 36.0  # the disc, less what lies beyond x = 11
    corridor = rooms.area_m2(30.0, 16.3, 0, 6.0)
    assert 2.2 * 12.0 <= corridor <= 2.7 * 12.0  # the hallway's stretch, not the rooms behind its wall
    assert rooms.area_m2(5.0, 5.0, 3, 2.0) == pytest.approx(np.pi * 4.0)  # no map of that floor: the disc


def test_emission_rule_needs_the_map_and_reads_it_from_dxf(tmp_path) -> None:
    with pytest.raises(ValueError, match="needs the robot's map"):
        GasDetector(GasConfig(rule="emission"))
    with pytest.raises(ValueError, match="emission_threshold_ppm_m2"):
        GasConfig(rule="emission", emission_threshold_ppm_m2=0.0)
    with pytest.raises(ValueError, match="needs the robot's map"):
        DetectorCore("r1", DetectorConfig(gas_rule="emission"))
    doc = ezdxf.new("R2010")
    msp = doc.modelspace()
    for x0, y0, x1, y1 in BIG_SMALL_WALLS:
        msp.add_line((x0, y0), (x1, y1), dxfattribs={"layer": "WALLS"})
    for x0, y0, x1, y1 in BIG_SMALL_DOORS:
        msp.add_line((x0, y0), (x1, y1), dxfattribs={"layer": "DOORS"})
    path = tmp_path / "floor0.dxf"
    doc.saveas(path)
    core = DetectorCore("r1", DetectorConfig(gas_rule="emission", maps={"0": str(path)}))
    assert core.gas.rooms is not None
    assert core.gas.rooms.area_m2(21.5, 14.0, 0, 6.0) == pytest.approx(room_map().area_m2(21.5, 14.0, 0, 6.0))


def test_emission_rule_makes_one_detection_per_room_at_its_strongest_reading() -> None:
    """A big room's air is over the threshold at places more than 5 m apart: the emission rule keeps one
    detection for the room (with its strongest reading), the threshold rule makes two."""
    stays = [((30.0, 16.3), 420.0, 300), ((2.0, 2.0), 700.0, 60), ((9.0, 13.0), 760.0, 60)]

    def run(config: GasConfig) -> list:
        detector = GasDetector(config, room_map())
        t = 0
        for (x, y), ppm, seconds in stays:
            for _ in range(seconds):
                t += NS
                detector.add_pose(t, np.array([x, y, 0.0]), 0)
                detector.add_reading(t, ppm)
        return [d for d in detector.detections if d.position_m[1] < 15.0]  # in the big room

    one = run(GasConfig(rule="emission", deconvolve=False))
    assert len(one) == 1
    assert one[0].peak_ppm == pytest.approx(760.0)  # the room's strongest (lag-placed) reading
    assert len(run(GasConfig(threshold_ppm=600.0, deconvolve=False))) == 2
