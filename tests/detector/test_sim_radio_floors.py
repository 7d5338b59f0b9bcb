"""The simulated radio between storeys: a slab costs where the straight path passes through it (a
mezzanine deck only under the deck), and a wall drawn on both floor plans is one wall."""

from __future__ import annotations

import numpy as np

from sextant.drivers.sim.wifi import FloorSlab, WifiConfig, WifiScanner, make_phone
from sextant.eval.rf import wall_segments
from sextant.world.geometry import SegmentKind, Segments

DECK = (((0.0, 10.0), (40.0, 10.0), (40.0, 14.0), (0.0, 14.0)),)  # a platform along one wall
SLABS = {1: FloorSlab(0.0), 2: FloorSlab(5.0, DECK)}


def quiet() -> WifiConfig:
    return WifiConfig(shadowing_sigma_db=0.0, reflections=False)


def mean_dbm(scanner: WifiScanner, x: float, y: float, z: float, floor: int) -> float:
    return float(scanner.mean_rssi_dbm((x, y, z), floor)[0])


def free_space_dbm(phone, x: float, y: float, z: float) -> float:
    d = np.linalg.norm(np.array([x - phone.x_m, y - phone.y_m, z - phone.z_m]))
    return phone.rssi_at_1m_dbm - 20.0 * np.log10(d)


def test_a_mezzanine_deck_attenuates_only_where_the_path_passes_through_it() -> None:
    rng = np.random.default_rng(1)
    high = make_phone(20.0, 2.0, 7.5, 1, rng)  # on the ground floor, high up, beside the deck
    scanner = WifiScanner([high], {}, quiet(), rng, SLABS)
    # From the deck (floor 2, above its slab) to a phone above the deck's level: no slab between.
    assert abs(mean_dbm(scanner, 20.0, 12.0, 5.4, 2) - free_space_dbm(high, 20.0, 12.0, 5.4)) < 1e-9
    # Without slabs the old rule charges a floor per index, whatever the geometry.
    per_index = WifiScanner([high], {}, quiet(), np.random.default_rng(1))
    old_rule = mean_dbm(per_index, 20.0, 12.0, 5.4, 2) - mean_dbm(scanner, 20.0, 12.0, 5.4, 2)
    assert abs(old_rule + 15.0) < 1e-9
    on_deck = make_phone(20.0, 10.3, 6.2, 2, rng)  # on a table by the deck's edge
    deck = WifiScanner([on_deck], {}, quiet(), rng, SLABS)
    # Under the deck the path passes its slab; from the open hall beside it, it does not.
    under = mean_dbm(deck, 20.0, 12.0, 0.4, 1) - free_space_dbm(on_deck, 20.0, 12.0, 0.4)
    beside = mean_dbm(deck, 20.0, -10.0, 0.4, 1) - free_space_dbm(on_deck, 20.0, -10.0, 0.4)
    assert abs(under + 15.0) < 1e-9 and abs(beside) < 1e-9
    # The ground slab is everywhere: the lower floor pays it.
    below = make_phone(20.0, 2.0, -9.5, 0, rng)
    lower = WifiScanner([below], {}, quiet(), rng, SLABS)
    assert abs(mean_dbm(lower, 20.0, 2.0, 0.4, 1) - free_space_dbm(below, 20.0, 2.0, 0.4) + 15.0) < 1e-9


def test_a_wall_on_both_floor_plans_counts_once_between_floors() -> None:
    rng = np.random.default_rng(2)
    wall = wall_segments([(30.0, -20.0, 30.0, 20.0)], [SegmentKind.WALL])
    room = wall_segments([(35.0, -20.0, 35.0, 20.0)], [SegmentKind.WALL])
    phone = make_phone(40.0, 2.0, 7.5, 1, rng)
    both = WifiScanner([phone], {1: Segments.concat([wall, room]), 2: wall}, quiet(), rng, SLABS)
    ground_only = WifiScanner([phone], {1: Segments.concat([wall, room])}, quiet(), rng, SLABS)
    # The hall wall (on both plans) and the room wall (ground plan only): two walls, 16 dB.
    expected = free_space_dbm(phone, 20.0, 12.0, 5.4) - 2 * 8.0
    assert abs(mean_dbm(both, 20.0, 12.0, 5.4, 2) - expected) < 1e-9
    assert abs(mean_dbm(ground_only, 20.0, 12.0, 5.4, 2) - expected) < 1e-9
