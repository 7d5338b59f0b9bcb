"""A multi-storey structure like the SubT urban circuit of the RF-and-gas seed (002, §5.3, Appendix).

Three floors, each a DXF of its own (``floor<i>_<name>/world.dxf`` and ``map.dxf``), ``i`` the floor
index used by the radio and gas models (0 lower, 1 ground, 2 mezzanine):

- ground (0 m): an entrance gate, a 60 m straight hallway with small 3 x 2 m rooms on both sides,
  a stairwell down by the entrance, a large hall (40 x 30 m, 15 m ceiling) around a reactor body
  with 2 m walls, larger rooms off the hall, stairs up to a mezzanine on columns;
- mezzanine (+5 m): a platform along the hall's north wall behind a railing, a control room;
- lower (-10 m): two hallways of about 70 and 30 m with rooms on their sides.

Walls are thick (both faces drawn); some room doors are shut in the world though open in the map.
Phones (``PhoneArtifactXX`` among other access points) and gas sources sit in rooms; they, the rooms
and the stairs are in ``world.json``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sextant.world.map import Feature, FeatureKind, GroundPatch, Point, SurfaceProps, WorldMap

from .common import Floor, Opening, Venue, WallPlan, feature, rectangle, seeded, translated_world
from .given import GivenMapConfig, given_map

CLEAR_M = 2.7  # hallway width (seed 002 §5.2: 2.7 m wide hallways)
HALL_WALL_M = 0.3
ROOM_PITCH_M = 3.3  # 3 m rooms and a 0.3 m partition
ROOM_DEPTH_M = 2.0
BACK_WALL_M = 0.5
DOOR_M = 0.9
FLOORS = (
    (0, "lower", -10.0, 3.0),
    (1, "ground", 0.0, 15.0),
    (2, "mezzanine", 5.0, 10.0),
)  # index, name, z, ceiling


@dataclass(frozen=True)
class BuildingConfig:
    origin_m: Point = (250.0, 120.0)
    phones: int = 4  # the seed's phones per course
    gas_sources: int = 3  # and gas sources
    decoy_gas_sources: int = 1  # a weak release below the 2000 ppm scoring level (seed §6.3.3)
    access_points: int = 8
    closed_door_fraction: float = 0.2
    rubble: int = 6
    given: GivenMapConfig = field(default_factory=GivenMapConfig)


@dataclass
class _Plan:
    """One floor being drawn, in the building's local frame."""

    index: int
    walls: WallPlan = field(default_factory=WallPlan)
    extra: list[Feature] = field(default_factory=list)
    ground: list[GroundPatch] = field(default_factory=list)
    rooms: list[dict[str, Any]] = field(default_factory=list)

    def room(self, name: str, kind: str, x0: float, y0: float, x1: float, y1: float) -> None:
        box = [
            [min(x0, x1), min(y0, y1)],
            [max(x0, x1), min(y0, y1)],
            [max(x0, x1), max(y0, y1)],
            [min(x0, x1), max(y0, y1)],
        ]
        self.rooms.append({"name": name, "kind": kind, "floor": self.index, "polygon_m": box})


@dataclass(frozen=True)
class _Frame:
    """A hallway's frame: u along it from ``origin_m`` towards ``heading_deg``, v to its left."""

    origin_m: Point
    heading_deg: int

    def at(self, u: float, v: float) -> Point:
        c, s = (
            round(math.cos(math.radians(self.heading_deg))),
            round(math.sin(math.radians(self.heading_deg))),
        )
        return (self.origin_m[0] + c * u - s * v, self.origin_m[1] + s * u + c * v)


def _hallway(
    plan: _Plan,
    name: str,
    frame: _Frame,
    length_m: float,
    rooms: dict[int, list[tuple[float, float, str]]],
    passages: dict[int, list[tuple[float, float]]] | None = None,
) -> None:
    """A hallway with rooms on its sides: ``rooms[side]`` (side +1 left, -1 right) lists (u0, u1, kind).

    Each room has a door in the hallway wall, partitions at both ends and a thick back wall;
    ``passages`` are open gaps in a hallway wall where another hallway or a hall joins.
    """
    hall_v = CLEAR_M / 2 + HALL_WALL_M / 2
    back_v = hall_v + HALL_WALL_M / 2 + ROOM_DEPTH_M + BACK_WALL_M / 2
    for side in (1, -1):
        openings = [Opening(u0, w, door=False) for u0, w in (passages or {}).get(side, [])]
        partitions = sorted({u for u0, u1, _ in rooms.get(side, []) for u in (u0, u1)})
        for u in partitions:
            plan.walls.wall(frame.at(u, side * hall_v), frame.at(u, side * back_v), HALL_WALL_M)
        for k, (u0, u1, kind) in enumerate(rooms.get(side, [])):
            width = 1.2 if kind == "stairs" else DOOR_M
            openings.append(Opening((u0 + u1 - width) / 2, width))
            plan.walls.wall(
                frame.at(u0, side * back_v),
                frame.at(u1, side * back_v),
                BACK_WALL_M,
                extend_m=HALL_WALL_M / 2,
            )
            a = frame.at(u0 + HALL_WALL_M / 2, side * (hall_v + HALL_WALL_M / 2))
            b = frame.at(u1 - HALL_WALL_M / 2, side * (back_v - BACK_WALL_M / 2))
            plan.room(f"{name}-{'L' if side > 0 else 'R'}{k + 1:02d}", kind, *a, *b)
        plan.walls.wall(frame.at(0, side * hall_v), frame.at(length_m, side * hall_v), HALL_WALL_M, openings)


def _slots(
    u0: float, u1: float, kind: str = "side", skip: tuple[tuple[float, float], ...] = ()
) -> list[tuple[float, float, str]]:
    """Rooms of one pitch from u0 as far as u1 fits, leaving out those that touch a ``skip`` range."""
    out = []
    for k in range(int((u1 - u0) / ROOM_PITCH_M + 1e-9)):
        a, b = u0 + k * ROOM_PITCH_M, u0 + (k + 1) * ROOM_PITCH_M
        if not any(a < s1 and b > s0 for s0, s1 in skip):
            out.append((a, b, kind))
    return out


def _box_walls(
    plan: _Plan, x0: float, y0: float, x1: float, y1: float, t: float, openings: dict[str, list[Opening]]
) -> None:
    """Four walls on the centre-line box; ``openings`` per side 's', 'e', 'n', 'w' (from the lower
    or left corner)."""
    plan.walls.wall((x0, y0), (x1, y0), t, openings.get("s", []), extend_m=t / 2)
    plan.walls.wall((x1, y0), (x1, y1), t, openings.get("e", []))
    plan.walls.wall((x0, y1), (x1, y1), t, openings.get("n", []), extend_m=t / 2)
    plan.walls.wall((x0, y0), (x0, y1), t, openings.get("w", []))


def _ground_floor(plan: _Plan) -> None:
    """Entrance, the 60 m hallway, the stairwell down, the large hall with the reactor, rooms off it."""
    rooms = {1: [(0.0, 6.6, "stairs"), *_slots(6.6, 59.4)], -1: _slots(0.0, 59.4)}
    _hallway(plan, "G-H1", _Frame((0.0, 1.5), 0), 62.5, rooms)
    gate = [Opening(2.4 + HALL_WALL_M / 2, CLEAR_M)]  # from the wall start to the clear hallway
    plan.walls.wall((0.0, -2.4), (0.0, 5.4), BACK_WALL_M, gate, extend_m=BACK_WALL_M / 2)  # the entrance
    _large_hall_walls(plan, passages=True)
    plan.room("G-hall", "large", 63.0, -14.0, 102.0, 16.0)
    for y0, y1, name in ((-14.5, 0.5, "G-E1"), (0.5, 16.5, "G-E2")):
        plan.walls.wall((102.5, y0), (114.5, y0), BACK_WALL_M, extend_m=BACK_WALL_M / 2)
        plan.walls.wall((114.5, y0), (114.5, y1), BACK_WALL_M)
        plan.room(name, "east", 103.0, y0 + 0.25, 114.25, y1 - 0.25)
    plan.walls.wall((102.5, 16.5), (114.5, 16.5), BACK_WALL_M, extend_m=BACK_WALL_M / 2)
    plan.room("G-core", "core", 77.0, -7.0, 87.0, 3.0)
    plan.extra += [
        feature(FeatureKind.PILLAR, rectangle(x - 0.2, 8.8, x + 0.2, 9.2), label="column")
        for x in (70, 78, 86, 94)
    ]
    plan.ground += [
        GroundPatch("stairs", _poly(0.15, 3.15, 6.45, 5.15)),
        GroundPatch("stairs", _poly(63.2, 3.5, 65.2, 9.0)),
    ]


def _large_hall_walls(plan: _Plan, passages: bool) -> None:
    """The hall (1 m concrete) and the reactor body (2 m) rise through both levels; only the ground
    level has the openings."""
    hall = {"w": [Opening(14.65, CLEAR_M, door=False)], "e": [Opening(6.5, 1.5), Opening(21.75, 1.5)]}
    _box_walls(plan, 62.5, -14.5, 102.5, 16.5, 1.0, hall if passages else {})
    _box_walls(plan, 76.0, -8.0, 88.0, 4.0, 2.0, {"e": [Opening(5.25, 1.5)]} if passages else {})


def _mezzanine(plan: _Plan) -> None:
    """A platform along the hall's north wall, behind a railing, with a control room at its end."""
    _large_hall_walls(plan, passages=False)
    rail = SurfaceProps(rough=True, reflectivity=0.3)
    for x0, x1 in ((63.0, 63.2), (65.2, 102.0)):  # the stairs arrive between these
        plan.extra.append(
            feature(
                FeatureKind.WALL, rectangle(x0, 8.975, x1, 9.025), props=rail, label="railing", height_m=1.1
            )
        )
    plan.walls.wall((90.0, 12.0), (102.0, 12.0), 0.2, [Opening(2.0, DOOR_M)])
    plan.walls.wall((90.0, 12.0), (90.0, 16.0), 0.2)
    plan.room("M-deck", "mezzanine", 63.0, 9.0, 102.0, 11.9)
    plan.room("M-control", "control", 90.1, 12.1, 102.0, 16.0)
    plan.ground.append(GroundPatch("stairs", _poly(63.2, 3.5, 65.2, 9.0)))
    # The platform's slab as the CAD draws it: the floor a robot can drive on at this level.
    plan.ground.append(GroundPatch("deck", _poly(63.0, 9.0, 102.0, 16.0)))


def _lower_floor(plan: _Plan) -> None:
    """The stairwell, a 72 m hallway east and a 30 m hallway south, rooms on all their sides."""
    rooms_a = {1: [(0.0, 6.6, "stairs"), *_slots(6.6, 69.3)], -1: _slots(0.0, 69.3, skip=((7.35, 15.65),))}
    _hallway(plan, "L-A", _Frame((0.0, 1.5), 0), 72.0, rooms_a, passages={-1: [(10.15, CLEAR_M)]})
    plan.walls.wall((0.0, -2.4), (0.0, 5.4), BACK_WALL_M, extend_m=BACK_WALL_M / 2)
    plan.walls.wall((72.0, 0.0), (72.0, 3.0), BACK_WALL_M)
    south = _Frame((11.5, 0.0), 270)
    _hallway(plan, "L-B", south, 30.0, {1: _slots(0.3, 30.0), -1: _slots(0.3, 30.0)})
    plan.walls.wall(south.at(30.0, -1.5), south.at(30.0, 1.5), BACK_WALL_M)
    plan.ground += [
        GroundPatch("stairs", _poly(0.15, 3.15, 6.45, 5.15)),
        GroundPatch("water", _poly(30.0, 0.15, 42.0, 2.85)),
    ]


def _poly(x0: float, y0: float, x1: float, y1: float) -> tuple[Point, ...]:
    return ((x0, y0), (x1, y0), (x1, y1), (x0, y1))


def _closed_doors(plan: _Plan, fraction: float, rng: np.random.Generator) -> None:
    """Some room doors are shut: a leaf in the opening, in the world only (the map shows it open)."""
    for f in list(plan.walls.features):
        # Only the small room doors: the gate, stairwells and hall doors stand open for the robots.
        if f.kind != FeatureKind.DOOR or f.lines[0].length_m > DOOR_M + 1e-6 or rng.random() >= fraction:
            continue
        (x0, y0), (x1, y1) = f.lines[0].p1_m, f.lines[0].p2_m
        t = 0.025  # half the leaf's thickness; walls here are axis-aligned
        if abs(y1 - y0) < 1e-9:
            box = rectangle(min(x0, x1), y0 - t, max(x0, x1), y0 + t)
        else:
            box = rectangle(x0 - t, min(y0, y1), x0 + t, max(y0, y1))
        plan.extra.append(feature(FeatureKind.OBSTACLE, box, label="closed-door", height_m=2.0))


def _rubble(plan: _Plan, count: int, rng: np.random.Generator) -> None:
    """Debris in the large hall, clear of the reactor, the stairs and the columns."""
    keep_out = ((74.0, -10.0, 90.0, 6.0), (62.5, 3.0, 66.0, 9.5), (68.0, 8.0, 96.0, 10.0))
    placed = 0
    while placed < count:
        x, y, size = (
            float(rng.uniform(64, 101)),
            float(rng.uniform(-13.5, 15.0)),
            float(rng.uniform(0.4, 1.0)),
        )
        if any(a - size < x < c and b - size < y < d for a, b, c, d in keep_out):
            continue
        height = float(rng.uniform(0.3, 0.8))
        plan.extra.append(
            feature(
                FeatureKind.OBSTACLE, rectangle(x, y, x + size, y + size), label="rubble", height_m=height
            )
        )
        placed += 1


# ---------------------------------------------------------------------------------------------
# Truth: phones among access points, gas sources (seed 002 §4.2, §4.3, §6.3).


def _mac(rng: np.random.Generator) -> str:
    octets = rng.integers(0, 256, size=6)
    octets[0] = (octets[0] & 0xFC) | 0x02  # locally administered, unicast
    return ":".join(f"{int(o):02x}" for o in octets)


def _inside(room: dict[str, Any], rng: np.random.Generator, margin_m: float = 0.3) -> Point:
    (x0, y0), _, (x1, y1), _ = room["polygon_m"]
    return (
        float(rng.uniform(x0 + margin_m, x1 - margin_m)),
        float(rng.uniform(y0 + margin_m, y1 - margin_m)),
    )


def _pick(
    rooms: list[dict[str, Any]], rng: np.random.Generator, floor: int, kinds: tuple[str, ...]
) -> dict[str, Any]:
    choice = [r for r in rooms if r["floor"] == floor and r["kind"] in kinds] or rooms
    return choice[int(rng.integers(len(choice)))]


# Where the seed's phones were: a side room by the hallway, the mezzanine, the lower floor, and one
# in a recess just below the 8 m ceiling of a big room (reached by reflections only).
PHONE_PLACES = (
    (1, ("side",), 0.1, 1.5),
    (2, ("mezzanine", "control"), 0.1, 1.2),
    (0, ("side",), 0.1, 1.5),
    (1, ("east",), 7.5, 7.5),
)


def _phones(
    cfg: BuildingConfig, rooms: list[dict[str, Any]], rng: np.random.Generator
) -> list[dict[str, Any]]:
    out: list[dict[str, Any]] = []
    z_of = {i: z for i, _, z, _ in FLOORS}
    chars = np.array(list("ABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789"))
    for k in range(cfg.phones):
        floor, kinds, z0, z1 = PHONE_PLACES[k % len(PHONE_PLACES)]
        room = _pick(rooms, rng, floor, kinds)
        x, y = _inside(room, rng)
        suffix = "".join(rng.choice(chars, size=2))
        channel = int(rng.choice([1, 6, 11]))
        z_m = z_of[floor] + float(rng.uniform(z0, z1))
        rssi = float(rng.uniform(-35.0, -28.0))
        out.append({
            "bssid": _mac(rng), "ssid": f"PhoneArtifact{suffix}", "x_m": x, "y_m": y, "z_m": z_m,
            "floor": floor, "room": room["name"], "rssi_at_1m_dbm": rssi, "channel": channel,
            "frequency_mhz": 2407 + 5 * channel,
        })  # fmt: skip
    return out


def _access_points(
    cfg: BuildingConfig, rooms: list[dict[str, Any]], rng: np.random.Generator
) -> list[dict[str, Any]]:
    """Other radios the scans see: the team's relays and whatever the building still runs."""
    names = ("CTU-relay", "SubT-base", "plant-office", "HP-printer", "eduroam", "iot-sensor")
    out: list[dict[str, Any]] = []
    z_of = {i: z for i, _, z, _ in FLOORS}
    for k in range(cfg.access_points):
        room = rooms[int(rng.integers(len(rooms)))]
        x, y = _inside(room, rng)
        five = bool(rng.random() < 0.3)
        channel = int(rng.choice([36, 44])) if five else int(rng.choice([1, 6, 11]))
        out.append({
            "bssid": _mac(rng), "ssid": f"{names[k % len(names)]}-{k}", "x_m": x, "y_m": y,
            "z_m": z_of[room["floor"]] + 2.5, "floor": room["floor"], "room": room["name"],
            "rssi_at_1m_dbm": float(rng.uniform(-40.0, -25.0)), "channel": channel,
            "frequency_mhz": 5000 + 5 * channel if five else 2407 + 5 * channel,
        })  # fmt: skip
    return out


# Sources in small rooms by the hallways and in a room entered from the large hall (seed §6.3.3).
GAS_PLACES = ((1, ("side",)), (0, ("side",)), (1, ("east",)))


def _gas(cfg: BuildingConfig, rooms: list[dict[str, Any]], rng: np.random.Generator) -> list[dict[str, Any]]:
    """Emission as in ``sim.co2.GasSource``: about 20 ppm m²/s holds a small room 2000 ppm up."""
    out: list[dict[str, Any]] = []
    places = [(*GAS_PLACES[k % len(GAS_PLACES)], False) for k in range(cfg.gas_sources)]
    places += [(0, ("side",), True)] * cfg.decoy_gas_sources
    for floor, kinds, decoy in places:
        room = _pick(rooms, rng, floor, kinds)
        x, y = _inside(room, rng)
        emission = float(rng.uniform(8.0, 12.0)) if decoy else float(rng.uniform(20.0, 30.0))
        name = ""
        while not name or any(g["name"] == name for g in out):  # names are how sources are scored
            name = f"{int(rng.integers(10, 100))}G{'G' if rng.random() < 0.5 else '-'}"
        out.append({"name": name, "x_m": x, "y_m": y, "floor": floor, "room": room["name"],
                    "emission_ppm_m2_per_s": emission, "decoy": decoy})  # fmt: skip
    return out


def _moved(item: dict[str, Any], ox: float, oy: float) -> dict[str, Any]:
    moved = dict(item)
    if "x_m" in moved:
        moved["x_m"], moved["y_m"] = item["x_m"] + ox, item["y_m"] + oy
    if "polygon_m" in moved:
        moved["polygon_m"] = [[x + ox, y + oy] for x, y in item["polygon_m"]]
    return moved


def make_building(cfg: BuildingConfig | None = None, seed: int = 0) -> Venue:
    """The three floors, their given maps and the truth; the same seed gives the same venue."""
    cfg = cfg or BuildingConfig()
    rng = seeded(seed, 0)
    ox, oy = cfg.origin_m
    floors, rooms = [], []
    for (index, name, elevation, _ceiling), draw in zip(
        FLOORS, (_lower_floor, _ground_floor, _mezzanine), strict=True
    ):
        plan = _Plan(index)
        draw(plan)
        _closed_doors(plan, cfg.closed_door_fraction, rng)
        if name == "ground":
            _rubble(plan, cfg.rubble, rng)
        local = WorldMap(tuple(plan.walls.features + plan.extra), (), tuple(plan.ground))
        world = translated_world(local, ox, oy)
        given = given_map(world, seeded(seed, 10 + index), **dataclasses.asdict(cfg.given))
        floors.append(Floor(name, index, elevation, world, given))
        rooms += plan.rooms
    truth = {
        "seed": seed,
        "config": dataclasses.asdict(cfg),
        "perfect_map": cfg.given.is_perfect,
        "ceilings_m": {name: ceiling for _, name, _, ceiling in FLOORS},
        "phones": [_moved(p, ox, oy) for p in _phones(cfg, rooms, rng)],
        "access_points": [_moved(p, ox, oy) for p in _access_points(cfg, rooms, rng)],
        "gas_sources": [_moved(g, ox, oy) for g in _gas(cfg, rooms, rng)],
        "rooms": [_moved(r, ox, oy) for r in rooms],
        "stairs": [
            {
                "from_floor": 0,
                "to_floor": 1,
                "polygon_m": _moved({"polygon_m": _poly(0.15, 3.15, 6.45, 5.15)}, ox, oy)["polygon_m"],
            },
            {
                "from_floor": 1,
                "to_floor": 2,
                "polygon_m": _moved({"polygon_m": _poly(63.2, 3.5, 65.2, 9.0)}, ox, oy)["polygon_m"],
            },
        ],
    }
    return Venue("building", tuple(floors), truth)
