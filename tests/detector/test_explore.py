"""The urban eval's exploration: routes from the given map only (the same whatever the artifacts), every
reachable small room entered, the mezzanine visited, shut doors not driven through, within the hour."""

from __future__ import annotations

import pytest

from sextant.drivers.sim.venues.building import BuildingConfig, make_building
from sextant.eval.explore import ExploreConfig, Explorer, FloorPlan, route_length_m
from sextant.eval.rf import ENTRANCE_LOCAL, DriveConfig, urban_routes
from sextant.world.map import GroundPatch

SEED = 21


def _routes(cfg: BuildingConfig) -> tuple[dict, dict]:
    venue = make_building(cfg, SEED)
    plans = [FloorPlan(f.index, f.given, f.world) for f in venue.floors]
    return urban_routes(plans, cfg.origin_m), venue.truth


@pytest.fixture(scope="module")
def default_routes() -> tuple[dict, dict]:
    return _routes(BuildingConfig())


def test_routes_do_not_depend_on_the_artifacts(default_routes) -> None:
    """The same building with no phones, gas or access points at all: the same routes."""
    routes, truth = default_routes
    bare = BuildingConfig(phones=0, gas_sources=0, decoy_gas_sources=0, access_points=0)
    bare_routes, bare_truth = _routes(bare)
    assert truth["phones"] and truth["gas_sources"]
    assert not bare_truth["phones"] and not bare_truth["gas_sources"]
    assert bare_routes == routes


def _inside(route: list, room: dict) -> bool:
    patch = GroundPatch("room", tuple(map(tuple, room["polygon_m"])))
    return any(f == room["floor"] and patch.contains(x, y) for f, x, y, _ in route)


def _shut(venue_floors, room: dict) -> bool:
    (x0, y0), _, (x1, y1), _ = room["polygon_m"]
    for floor in venue_floors:
        if floor.index != room["floor"]:
            continue
        for f in floor.world.features:
            if f.label == "closed-door":
                cx, cy = f.centre_m()
                if x0 - 0.6 < cx < x1 + 0.6 and y0 - 0.6 < cy < y1 + 0.6:
                    return True
    return False


def test_every_small_room_with_an_open_door_is_entered_and_the_mezzanine_visited(default_routes) -> None:
    routes, truth = default_routes
    floors = make_building(BuildingConfig(), SEED).floors
    rooms = [r for r in truth["rooms"] if r["kind"] in ("side", "east", "control", "core")]
    missed = [
        r["name"] for r in rooms if not _shut(floors, r) and not any(_inside(w, r) for w in routes.values())
    ]
    assert not missed, missed
    assert any(f == 2 for w in routes.values() for f, *_ in w)  # up the stairs to the mezzanine
    assert any(f == 0 for w in routes.values() for f, *_ in w)  # and down to the lower floor
    entered_shut = [
        r["name"] for r in rooms if _shut(floors, r) and any(_inside(w, r) for w in routes.values())
    ]
    assert not entered_shut, entered_shut  # a shut door is looked at, not driven through


def test_routes_fit_the_thesis_hour_and_start_at_the_entrance(default_routes) -> None:
    routes, _ = default_routes
    ox, oy = BuildingConfig().origin_m
    speed = DriveConfig().speed_mps
    for name, w in routes.items():
        assert w[0][:3] == pytest.approx(
            (ENTRANCE_LOCAL[0], ENTRANCE_LOCAL[1] + ox, ENTRANCE_LOCAL[2] + oy), abs=0.2
        )
        seconds = route_length_m(w) / speed + sum(d for *_, d in w)
        assert 300.0 < seconds < DriveConfig().budget_s, (name, seconds)


def test_a_start_off_the_map_is_refused() -> None:
    venue = make_building(BuildingConfig(), SEED)
    explorer = Explorer([FloorPlan(f.index, f.given, None) for f in venue.floors], ExploreConfig())
    with pytest.raises(ValueError, match="start"):
        explorer.routes((1, -500.0, -500.0))
    ox, oy = BuildingConfig().origin_m
    with pytest.raises(ValueError, match="not free"):
        explorer.routes((1, 40.0 + ox, -8.0 + oy))  # outdoors, south of the hallway's rooms
