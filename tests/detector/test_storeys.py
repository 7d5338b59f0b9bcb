"""Floor slabs in the laterator: a track heard from two storeys charges the slab between them, where
its receivers show the slab to be (the box they drove over on that storey), through the real
simulated radio, which charges a deck's slab only under the deck."""

from __future__ import annotations

import numpy as np
import pytest

from sextant.drivers.sim.wifi import FloorSlab, WifiConfig, WifiScanner, make_phone
from sextant.services.detector.lateration import ChunkStore, LaterationConfig, RobustLaterator, Storeys
from sextant.services.detector.pathloss import PathLossModel

DECK = (((0.0, 10.0), (40.0, 10.0), (40.0, 14.0), (0.0, 14.0)),)  # a platform along one wall
SLABS = {1: FloorSlab(0.0), 2: FloorSlab(5.0, DECK)}
NS = 1_000_000_000


def _route() -> list[tuple[np.ndarray, int]]:
    """The hall's floor (0.4 m up) in passes under and beside the deck, then along the deck (5.4 m)."""
    out = []
    for y in (-6.0, 0.0, 6.0, 11.0, 13.0):
        out += [(np.array([x, y, 0.4]), 1) for x in np.arange(0.0, 40.0, 0.5)]
    out += [(np.array([x, 12.0, 5.4]), 2) for x in np.arange(0.0, 40.0, 0.5)]
    return out


def _laterator(phone_m: tuple[float, float, float], floor: int, seed: int, slab_db: float) -> RobustLaterator:
    rng = np.random.default_rng(seed)
    phone = make_phone(*phone_m, floor, rng)
    scanner = WifiScanner([phone], {}, WifiConfig(), rng, SLABS)
    model = PathLossModel(phone.rssi_at_1m_dbm, 2.0, 6.0)
    lat = RobustLaterator(model, LaterationConfig(slab_loss_db=slab_db))
    for k, (p, f) in enumerate(_route()):
        for o in scanner.measure(k * NS, p, f).observations:
            if o.rssi_dbm > -80.0:
                lat.add(p, f, o.rssi_dbm)
    lat.refine()
    return lat


@pytest.mark.parametrize("seed", [1, 2, 5])
def test_a_phone_on_the_deck_stays_on_the_deck(seed: int) -> None:
    """Heard weakly from right under the deck, a phone on it floated up out of reach of the hall's
    receivers when nothing charged the slab between them."""
    phone = np.array([22.0, 12.5, 5.6])
    est = _laterator(tuple(phone), 2, seed, 15.0).estimate()
    assert est is not None
    assert float(np.linalg.norm(est.position_m - phone)) < 2.5
    assert 2.0 * np.sqrt(est.covariance_m2[2, 2]) >= abs(est.position_m[2] - phone[2])


def test_a_slab_is_charged_only_where_its_storeys_receivers_went() -> None:
    chunks = ChunkStore(0.5)
    for x in np.arange(0.0, 40.0, 1.0):
        chunks.add(np.array([x, 0.0, 0.4]), 1, -60.0, 0.0)
        chunks.add(np.array([x, 12.0, 5.4]), 2, -60.0, 0.0)
    storeys = Storeys.of(chunks, 0.4, 15.0)
    assert storeys is not None
    assert storeys.elevation_m == pytest.approx([0.0, 5.0])
    q = np.array([[20.0, 12.0, 0.4], [20.0, -30.0, 0.4], [20.0, 12.0, 5.4]])
    on_deck = np.array([20.0, 12.5, 5.6, 2.5, 0.0, 6.0])
    # Under the deck: its slab; far off in the hall the path passes 5 m up beside the deck: free;
    # from the deck itself: nothing between.
    assert storeys.loss(on_deck, q) == pytest.approx([15.0, 0.0, 0.0])
    beyond = np.array([60.0, 0.0, 7.5, 2.5, 0.0, 6.0])  # high in a room the deck does not reach
    assert storeys.loss(beyond, q[:1]) == pytest.approx([0.0])
    one = ChunkStore(0.5)
    one.add(np.array([0.0, 0.0, 0.4]), 1, -60.0, 0.0)
    assert Storeys.of(one, 0.4, 15.0) is None  # one storey: no slab known
