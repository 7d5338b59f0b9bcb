"""The multi-wall model: walls crossed are counted on the map (thick walls once), the map bounds the
search, and a phone in a closed room heard through its walls is found with the map where the distance
model alone prefers a point beyond the map."""

from __future__ import annotations

import ezdxf
import numpy as np
import pytest

from sextant.drivers.sim.wifi import WifiConfig, WifiScanner, make_phone
from sextant.eval.rf import wall_segments
from sextant.services.detector.core import DetectorConfig
from sextant.services.detector.lateration import RobustLaterator
from sextant.services.detector.pathloss import PathLossModel
from sextant.services.detector.walls import WallMap
from sextant.world.geometry import SegmentKind, Segments

NS = 1_000_000_000
ROOM = [(0, 0, 6, 0), (6, 0, 6, 5), (0, 5, 6, 5), (0, 0, 0, 5)]
HALL = [(-20, 7.7, 8.7, 7.7), (8.7, 7.7, 8.7, -15), (-20, 5.3, 6.3, 5.3), (6.3, 5.3, 6.3, -15)]


def test_crossings_count_each_wall_once_and_thick_walls_once() -> None:
    walls = wall_segments(ROOM, [SegmentKind.WALL] * 4)
    wm = WallMap({0: walls})
    receivers = np.array([[3.0, 2.5], [3.0, 8.0], [10.0, 8.0], [-3.0, -3.0]])
    counts = wm.crossings(np.array([3.0, 2.5]), receivers, np.zeros(4, int))
    assert counts.tolist() == [0.0, 1.0, 1.0, 1.0]  # a corner path crosses one wall, not two
    # Two faces of one wall (one owner) are one obstacle; a door is not counted (it may be open).
    thick = Segments.concat([walls, wall_segments([(0, 5.2, 6, 5.2)], [SegmentKind.WALL])])
    thick.owner[-1] = thick.owner[2]
    door = wall_segments([(-1, 9, 7, 9)], [SegmentKind.DOOR])
    wm2 = WallMap({0: Segments.concat([thick, door])})
    assert wm2.crossings(np.array([3.0, 2.5]), receivers[1:2], np.zeros(1, int)).tolist() == [1.0]
    assert wm2.crossings(np.array([3.0, 2.5]), receivers[1:2], np.ones(1, int)).tolist() == [0.0]


def test_clamp_keeps_positions_inside_the_mapped_area() -> None:
    wm = WallMap({0: wall_segments(ROOM, [SegmentKind.WALL] * 4)}, margin_m=1.0)
    assert wm.clamp(np.array([30.0, -9.0])).tolist() == [7.0, -1.0]
    assert wm.clamp(np.array([2.0, 3.0])).tolist() == [2.0, 3.0]
    assert WallMap({}).clamp(np.array([30.0, -9.0])).tolist() == [30.0, -9.0]


def room_run(seed: int, walls: WallMap | None) -> float:
    """Round two sides of a closed room, the phone inside: the final horizontal error."""
    world = wall_segments(ROOM + HALL, [SegmentKind.WALL] * 8)
    rng = np.random.default_rng(seed)
    phone = make_phone(4.5, 1.5, 0.1, 0, rng)
    scanner = WifiScanner([phone], {0: world}, WifiConfig(), rng)
    lat = RobustLaterator(PathLossModel(-32.0, 2.5, 6.0), walls=walls)
    leg1 = [np.array([x, 6.5, 0.4]) for x in np.arange(-15.0, 7.5, 0.5)]
    leg2 = [np.array([7.5, y, 0.4]) for y in np.arange(6.5, -12.0, -0.5)]
    for k, p in enumerate(leg1 + leg2 + leg2[::-1]):
        for obs in scanner.measure(k * NS, p, 0).observations:
            if obs.rssi_dbm > -80.0:
                lat.add(p, 0, obs.rssi_dbm)
    est = lat.estimate()
    assert est is not None
    return float(np.linalg.norm(est.position_m[:2] - np.array([4.5, 1.5])))


def test_room_behind_walls_is_found_with_the_map() -> None:
    drawn = wall_segments(ROOM + HALL, [SegmentKind.WALL] * 8)
    with_map = [room_run(s, WallMap({0: drawn})) for s in range(4)]
    without = [room_run(s, None) for s in range(4)]
    assert max(with_map) < 5.0, with_map
    assert np.mean(with_map) < np.mean(without), (with_map, without)


def test_detector_reads_its_floor_maps_from_dxf_and_names_bad_entries(tmp_path) -> None:
    doc = ezdxf.new("R2010")
    doc.header["$INSUNITS"] = 4  # mm
    msp = doc.modelspace()
    for x0, y0, x1, y1 in ROOM:
        msp.add_line((x0 * 1000, y0 * 1000), (x1 * 1000, y1 * 1000), dxfattribs={"layer": "WALLS"})
    msp.add_line((-2000, 9000), (8000, 9000), dxfattribs={"layer": "DOORS"})
    path = tmp_path / "floor0.dxf"
    doc.saveas(path)
    walls = DetectorConfig(maps={"0": str(path)}).wall_map()
    assert walls is not None
    counts = walls.crossings(np.array([3.0, 2.5]), np.array([[3.0, 8.0], [3.0, 10.0]]), np.zeros(2, int))
    assert counts.tolist() == [1.0, 1.0]  # the room wall; the door line is not an attenuating wall
    assert DetectorConfig().wall_map() is None
    with pytest.raises(ValueError, match="'ground'"):
        DetectorConfig(maps={"ground": str(path)}).validate()
    with pytest.raises(ValueError, match="floor 1: no such file"):
        DetectorConfig(maps={"1": str(tmp_path / "missing.dxf")}).wall_map()
