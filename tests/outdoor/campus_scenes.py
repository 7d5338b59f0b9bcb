"""Campus scenes for the transport tests: a generated campus with a short door-to-door track."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from sextant.drivers.sim.venues.campus import make_campus
from sextant.drivers.sim.venues.common import Floor, Venue, write_venue
from sextant.world.map import Track, WorldMap


def _cross(a: np.ndarray, b: np.ndarray) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


def short_track(world: WorldMap, along_m: tuple[float, float] = (6.0, 16.0)) -> Track:
    """Out of the 50 m track's start door to the road, along it, and into the nearest door on the
    same side whose foot on the road lies ``along_m`` ahead (a 25-35 m door-to-door track)."""
    base = min(world.tracks, key=lambda t: t.length_m)
    door0, road0, road1 = (np.asarray(p, float) for p in base.points_m[:3])
    u = (road1 - road0) / np.hypot(*(road1 - road0))
    side = _cross(u, door0 - road0)
    best: tuple[float, np.ndarray, np.ndarray] | None = None
    for door in world.doors():
        c = np.asarray(door.centre_m, float)
        ahead = float((c - road0) @ u)
        off = _cross(u, c - road0)
        if along_m[0] <= ahead <= along_m[1] and abs(off - side) < 0.5 and (best is None or ahead < best[0]):
            best = (ahead, road0 + ahead * u, c)
    if best is None:
        raise LookupError("no door on the road side ahead of the 50 m track's start")
    pts = (door0, road0, best[1], best[2])
    return Track("short", tuple((float(p[0]), float(p[1])) for p in pts))


def write_short_track_campus(directory: Path, seed: int) -> Track:
    """The campus of ``seed`` in ``directory``, its given map carrying only the short track."""
    venue = make_campus(seed=seed)
    floor = venue.floors[0]
    track = short_track(floor.given)
    given = dataclasses.replace(floor.given, tracks=(track,))
    floor = Floor(floor.name, floor.index, floor.elevation_m, floor.world, given)
    write_venue(directory, Venue(venue.kind, (floor,), venue.truth))
    return track


def start_pose(track: Track) -> list[float]:
    (x0, y0), (x1, y1) = track.points_m[0], track.points_m[1]
    return [x0, y0, math.atan2(y1 - y0, x1 - x0)]
