"""Exploration routes for the urban eval, built from a building's given map only.

A search robot explores: the fleet is split into groups by floor (as in the seed's "Alpha" runs, 002
§5.3: two robots down the stairs, two on the upper floor), and each group's rooms and corridors are
shared among its robots. Everything that decides *where* a robot goes comes from the map it is given:

1. The map's walls (doors open) are drawn on a grid; the area a robot can reach from the entrance,
   over the map's stairs (a ``stairs`` patch drawn at the same place on two floors joins them), is
   what is explored. A floor with ``deck`` patches (a mezzanine's slab) is drivable only on them.
   Indoors is where the map's walls and doors stand in three of the four directions (so a wall the
   map left out does not open the building to the outside); a mapped wall that the laser finds
   absent (the map's extra features) does not block the way.
2. With the doors shut, that area falls into regions (rooms, corridors, halls). A small region is
   crossed (its two ends along its main axis); a large one is covered by one target per
   ``spacing_m`` square.
3. Each group's targets are ordered greedily, nearest next by path length on the map, from the
   entrance; the tour is cut into equal lengths, one share per robot.

How a robot drives between its targets also avoids what its laser finds on arrival (``FloorPlan.seen``:
a shut door, rubble, a wall the map left out), as a robot that replans would; a target it cannot reach
(a room behind a shut door) is looked at from the nearest reachable place. Nothing here sees the
artifacts, and the routes of two venues with the same building are the same.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.csgraph import connected_components, dijkstra

from sextant.world.geometry import SegmentKind, Segments
from sextant.world.map import WorldMap

Waypoint = tuple[int, float, float, float]  # floor, x_m, y_m, dwell_s
STEPS = ((0, 1, 1.0), (1, 0, 1.0), (1, 1, math.sqrt(2.0)), (1, -1, math.sqrt(2.0)))


@dataclass(frozen=True)
class ExploreConfig:
    cell_m: float = 0.25
    spacing_m: float = 4.0
    """A large region gets one target per square this big."""
    inset_m: float = 0.6
    """A small room is crossed between points this far in from its ends."""
    min_region_m2: float = 1.5
    """Smaller pockets (a cupboard) are not rooms."""
    min_width_m: float = 1.2
    """Nor are narrower ones (the inside of a thick wall drawn with both faces)."""
    stairs_m: float = 6.0
    """Path length of one flight of stairs."""
    room_dwell_s: float = 20.0
    """A robot stops this long at each end of a small room: the SCD30 answers a step in about 20 s
    (seed 002 §4.3), so a room crossed without stopping reads as little more than the corridor."""
    groups: tuple[tuple[tuple[int, ...], int], ...] = (((1, 2), 2), ((0,), 2))
    """(floors, robots) per group, robots named r1, r2, ... in this order."""
    survey_spacing_m: float = 3.0
    """A survey (``Explorer.survey``) stops once per square this big of the room: the room's strongest
    settled reading is then within about 2 m of any source in it."""
    survey_dwell_s: float = 25.0
    """How long a survey stop reads: a little over the SCD30's 20 s rising-edge lag."""

    def __post_init__(self) -> None:
        if min(self.cell_m, self.spacing_m, self.stairs_m, self.survey_spacing_m) <= 0.0:
            raise ValueError("explore: cell_m, spacing_m, stairs_m, survey_spacing_m must be positive")
        if self.inset_m < 0.0 or self.survey_dwell_s < 0.0:
            raise ValueError("explore: inset_m and survey_dwell_s must be >= 0")
        if not self.groups or any(k < 1 or not floors for floors, k in self.groups):
            raise ValueError("explore: every group needs floors and at least one robot")

    def rule(self) -> str:
        return (
            "exploration planned on the given map (no artifact is seen): the rooms are the map's "
            "(indoors by its walls and doors, doors shut, narrow pockets and cupboards left out), "
            "reachable from the entrance with doors open over stairs patches (deck patches bound a "
            "mezzanine), where a mapped wall the laser finds absent does not block; small regions "
            f"crossed end to end ({self.inset_m} m in, {self.room_dwell_s:g} s stop at each end), large "
            f"ones one target per {self.spacing_m} m square; per group of floors a greedy "
            "nearest-by-path tour cut into equal lengths per robot "
            f"(groups {self.groups}); driving also avoids what the laser finds on arrival (shut doors, "
            "rubble, unmapped walls); an unreachable target is looked at from the nearest reachable cell"
        )


@dataclass(frozen=True)
class FloorPlan:
    index: int
    given: WorldMap
    seen: WorldMap | None = None
    """What the robot's laser finds there (the simulated world); ``None``: the map is right."""


@dataclass
class _Grid:
    origin_m: np.ndarray
    shape: tuple[int, int]  # (nx, ny)
    cell_m: float
    floors: list[int]
    free: dict[int, np.ndarray] = field(default_factory=dict)

    def cell(self, x_m: float, y_m: float) -> tuple[int, int]:
        i, j = np.floor((np.array([x_m, y_m]) - self.origin_m) / self.cell_m).astype(int)
        return int(i), int(j)

    def centre(self, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        return self.origin_m + (np.column_stack([i, j]) + 0.5) * self.cell_m

    def node(self, floor: int, i: int, j: int) -> int:
        nx, ny = self.shape
        return (self.floors.index(floor) * nx + i) * ny + j

    def unnode(self, node: int) -> tuple[int, int, int]:
        nx, ny = self.shape
        k, rest = divmod(int(node), nx * ny)
        return self.floors[k], rest // ny, rest % ny


def _raster(segs: Segments, grid: _Grid) -> np.ndarray:
    """Cells touched by the segments (sampled at a fifth of a cell)."""
    out = np.zeros(grid.shape, bool)
    if not len(segs):
        return out
    length = np.linalg.norm(segs.p2 - segs.p1, axis=1)
    n = np.maximum(2, np.ceil(length / (grid.cell_m / 5.0)).astype(int) + 1)
    seg = np.repeat(np.arange(len(length)), n)
    t = np.concatenate([np.linspace(0.0, 1.0, k) for k in n])
    pts = segs.p1[seg] + (segs.p2[seg] - segs.p1[seg]) * t[:, None]
    ij = np.floor((pts - grid.origin_m) / grid.cell_m).astype(int)
    ok = (ij[:, 0] >= 0) & (ij[:, 0] < grid.shape[0]) & (ij[:, 1] >= 0) & (ij[:, 1] < grid.shape[1])
    out[ij[ok, 0], ij[ok, 1]] = True
    return out


def _indoors(walls: np.ndarray) -> np.ndarray:
    """Cells with a wall or door of the map in at least three of the four axis directions: indoors,
    even where a wall the map left out opens a room onto the outside (the outside of an L-shaped
    building sees walls in two directions at most)."""
    hits = np.zeros(walls.shape, int)
    for axis in (0, 1):
        hits += np.logical_or.accumulate(walls, axis=axis)
        hits += np.flip(np.logical_or.accumulate(np.flip(walls, axis=axis), axis=axis), axis=axis)
    return hits >= 3


def _in_polygons(polygons: list[tuple[tuple[float, float], ...]], grid: _Grid) -> np.ndarray:
    """Cells whose centre lies in any polygon (even-odd rule)."""
    ii, jj = np.meshgrid(np.arange(grid.shape[0]), np.arange(grid.shape[1]), indexing="ij")
    c = grid.centre(ii.ravel(), jj.ravel())
    x, y = c[:, 0], c[:, 1]
    out = np.zeros(x.size, bool)
    for poly in polygons:
        inside = np.zeros(x.size, bool)
        pts = list(poly)
        for (x1, y1), (x2, y2) in zip(pts, pts[1:] + pts[:1], strict=True):
            if y1 == y2:
                continue
            cross = ((y1 > y) != (y2 > y)) & (x < x1 + (y - y1) * (x2 - x1) / (y2 - y1))
            inside ^= cross
        out |= inside
    return out.reshape(grid.shape)


def _patches(plan: FloorPlan, material: str) -> list[tuple[tuple[float, float], ...]]:
    return [g.polygon_m for g in plan.given.ground if g.material == material]


def _segments(world: WorldMap, doors: bool) -> Segments:
    s = world.laser_segments(include_invisible=True)
    keep = (s.kind == int(SegmentKind.DOOR)) if doors else (s.kind != int(SegmentKind.DOOR))
    return Segments(*(getattr(s, name)[keep] for name in Segments.FIELDS))


def _graph(grid: _Grid, free: dict[int, np.ndarray], links: list[np.ndarray], stairs_m: float) -> csr_matrix:
    """8-connected cells of every floor, and the stairs between floors."""
    nx, ny = grid.shape
    rows, cols, cost = [], [], []
    for f, ok in free.items():
        base = grid.node(f, 0, 0)
        for di, dj, w in STEPS:
            j0, j1 = max(0, -dj), ny - max(0, dj)
            both = ok[: nx - di, j0:j1] & ok[di:, j0 + dj : j1 + dj]
            if di and dj:  # diagonal only where both side cells are free (no cutting a wall's corner)
                both &= ok[di:, j0:j1] & ok[: nx - di, j0 + dj : j1 + dj]
            i, j = np.nonzero(both)
            src = base + i * ny + (j + j0)
            dst = src + di * ny + dj
            rows += [src, dst]
            cols += [dst, src]
            cost += [np.full(i.size, w * grid.cell_m)] * 2
    for pair in links:
        rows += [pair[:, 0], pair[:, 1]]
        cols += [pair[:, 1], pair[:, 0]]
        cost += [np.full(len(pair), stairs_m)] * 2
    size = len(grid.floors) * nx * ny
    r, c, w = (np.concatenate(v) if v else np.zeros(0) for v in (rows, cols, cost))
    return coo_matrix((w, (r.astype(int), c.astype(int))), shape=(size, size)).tocsr()


def _stair_links(grid: _Grid, plans: dict[int, FloorPlan], free: dict[int, np.ndarray]) -> list[np.ndarray]:
    """Cells inside a stairs patch drawn on both of two floors join those floors."""
    stairs = {f: _in_polygons(_patches(p, "stairs"), grid) & free[f] for f, p in plans.items()}
    links = []
    floors = sorted(plans)
    for a, fa in enumerate(floors):
        for fb in floors[a + 1 :]:
            i, j = np.nonzero(stairs[fa] & stairs[fb])
            if i.size:
                base_a, base_b = grid.node(fa, 0, 0), grid.node(fb, 0, 0)
                idx = i * grid.shape[1] + j
                links.append(np.column_stack([base_a + idx, base_b + idx]))
    return links


@dataclass
class Target:
    floor: int
    node: int
    region: int
    dwell_s: float = 0.0


def _targets(
    grid: _Grid, floor: int, area: np.ndarray, doors: np.ndarray, cfg: ExploreConfig
) -> list[Target]:
    """Per region (the area with doors shut): its two ends if small, else one per spacing square."""
    labels, count = ndimage.label(area & ~doors)
    out: list[Target] = []
    min_cells = cfg.min_region_m2 / cfg.cell_m**2
    for region in range(1, count + 1):
        i, j = np.nonzero(labels == region)
        if i.size < min_cells:
            continue
        c = grid.centre(i, j)
        mean = c.mean(axis=0)
        vals, vecs = np.linalg.eigh(np.cov((c - mean).T))
        if math.sqrt(12.0 * max(vals[0], 0.0)) < cfg.min_width_m:
            continue  # the inside of a thick wall, not a room
        axis = vecs[:, 1]
        along = (c - mean) @ axis
        small = np.ptp(c[:, 0]) <= 1.5 * cfg.spacing_m and np.ptp(c[:, 1]) <= 1.5 * cfg.spacing_m
        if small:
            ends = [along.min() + cfg.inset_m, along.max() - cfg.inset_m]
            goals = [mean + e * axis for e in (ends if ends[0] < ends[1] else [0.0])]
        else:
            key = np.floor((c - c.min(axis=0)) / cfg.spacing_m).astype(int)
            _, inverse = np.unique(key, axis=0, return_inverse=True)
            goals = [c[inverse.ravel() == k].mean(axis=0) for k in range(int(inverse.max()) + 1)]
        for g in goals:
            k = int(np.argmin(np.sum((c - g) ** 2, axis=1)))
            dwell = cfg.room_dwell_s if small else 0.0
            out.append(Target(floor, grid.node(floor, int(i[k]), int(j[k])), region, dwell))
    return out


class Explorer:
    """See the module docstring. ``routes(start)`` gives every robot's waypoints."""

    def __init__(self, plans: list[FloorPlan], config: ExploreConfig | None = None) -> None:
        self.config = cfg = config or ExploreConfig()
        self.plans = {p.index: p for p in plans}
        boxes = np.array([p.given.bounds_m() for p in plans])
        margin = 2.0  # metres of outside around the map
        lo, hi = boxes[:, :2].min(axis=0) - margin, boxes[:, 2:].max(axis=0) + margin
        shape = tuple(int(v) for v in np.ceil((hi - lo) / cfg.cell_m))
        self.grid = _Grid(lo, (shape[0], shape[1]), cfg.cell_m, sorted(self.plans))
        self.map_free: dict[int, np.ndarray] = {}
        """Free on the given map (on a floor with deck patches: only on them and its stairs)."""
        self.plan_free: dict[int, np.ndarray] = {}
        """Free on the map or where the robot's laser shows the map wrong (an extra wall)."""
        self.drive_free: dict[int, np.ndarray] = {}
        """Where the robot can drive: the world as its laser finds it (shut doors, rubble)."""
        self.doors: dict[int, np.ndarray] = {}
        for f, plan in self.plans.items():
            walls = _raster(_segments(plan.given, doors=False), self.grid)
            self.doors[f] = _raster(_segments(plan.given, doors=True), self.grid)
            bounded = _indoors(walls | self.doors[f])
            bounded[[0, -1], :] = bounded[:, [0, -1]] = False
            decks = _patches(plan, "deck")
            if decks:
                bounded &= _in_polygons(decks + _patches(plan, "stairs"), self.grid)
            self.map_free[f] = bounded & ~walls
            if plan.seen is None:
                self.drive_free[f] = self.plan_free[f] = self.map_free[f]
                continue
            self.drive_free[f] = bounded & ~_raster(_segments(plan.seen, doors=False), self.grid)
            self.plan_free[f] = self.map_free[f] | self.drive_free[f]
        self.plan_graph = self._graph(self.plan_free)
        self.drive_graph = self._graph(self.drive_free)
        self._room_labels: dict[int, np.ndarray] = {}

    def _graph(self, free: dict[int, np.ndarray]) -> csr_matrix:
        return _graph(self.grid, free, _stair_links(self.grid, self.plans, free), self.config.stairs_m)

    def _start_node(self, floor: int, x_m: float, y_m: float, free: dict[int, np.ndarray]) -> int:
        i, j = self.grid.cell(x_m, y_m)
        inside = 0 <= i < self.grid.shape[0] and 0 <= j < self.grid.shape[1] and floor in free
        if not inside or not free[floor][i, j]:
            raise ValueError(f"explore: start ({x_m:.2f}, {y_m:.2f}) on floor {floor} is not free on the map")
        return self.grid.node(floor, i, j)

    def targets(self, start: tuple[int, float, float]) -> list[Target]:
        """Every target of the rooms reachable from ``start`` with the doors open."""
        start_node = self._start_node(*start, self.plan_free)
        _, labels = connected_components(self.plan_graph, directed=False)
        reach = (labels == labels[start_node]).reshape(len(self.grid.floors), *self.grid.shape)
        out: list[Target] = []
        for k, f in enumerate(self.grid.floors):
            out += _targets(self.grid, f, reach[k] & self.map_free[f], self.doors[f], self.config)
        return out

    def tour(self, start_node: int, targets: list[Target]) -> tuple[list[Target], list[float]]:
        """Nearest next by path length on the map; the cumulative length at each target."""
        left = {t.node: t for t in targets}
        order, lengths, here, total = [], [], start_node, 0.0
        limit = 10.0
        while left:
            dist = dijkstra(self.plan_graph, indices=here, limit=limit)
            nodes = np.fromiter(left, int)
            d = dist[nodes]
            if not np.isfinite(d).any():
                if math.isinf(limit):
                    break  # the rest cannot be reached (cannot happen for targets() of the same start)
                limit = limit * 4.0 if limit < 1e4 else math.inf
                continue
            k = int(np.argmin(d))
            here, total, limit = int(nodes[k]), total + float(d[k]), 10.0
            order.append(left.pop(here))
            lengths.append(total)
        return order, lengths

    def _drive_target(self, node: int, component: np.ndarray) -> int:
        """The target itself if the robot can reach it, else the nearest reachable cell of its floor."""
        if component[node]:
            return node
        f, i, j = self.grid.unnode(node)
        k = self.grid.floors.index(f)
        size = self.grid.shape[0] * self.grid.shape[1]
        ok = np.flatnonzero(component[k * size : (k + 1) * size])
        ii, jj = ok // self.grid.shape[1], ok % self.grid.shape[1]
        best = int(np.argmin((ii - i) ** 2 + (jj - j) ** 2))
        return k * size + int(ok[best])

    def _path(self, a: int, b: int) -> list[int]:
        dist, pred = dijkstra(self.drive_graph, indices=a, return_predecessors=True)
        if not np.isfinite(dist[b]):
            raise ValueError("explore: no drivable path between two reachable cells")
        out = [b]
        while out[-1] != a:
            out.append(int(pred[out[-1]]))
        return out[::-1]

    def _waypoints(self, nodes: list[int], dwell: dict[int, float]) -> list[Waypoint]:
        """The cell path as waypoints where it turns, changes floor or stops (``dwell``: path index
        to seconds)."""
        cells = [self.grid.unnode(n) for n in nodes]
        keep = [0]
        for k in range(1, len(cells) - 1):
            (f0, i0, j0), (f1, i1, j1), (f2, i2, j2) = cells[k - 1], cells[k], cells[k + 1]
            if f0 != f1 or f1 != f2 or (i1 - i0, j1 - j0) != (i2 - i1, j2 - j1) or k in dwell:
                keep.append(k)
        keep.append(len(cells) - 1)
        out: list[Waypoint] = []
        for k in keep:
            f, i, j = cells[k]
            x, y = self.grid.centre(np.array([i]), np.array([j]))[0]
            out.append((f, round(float(x), 3), round(float(y), 3), dwell.get(k, 0.0)))
        return out

    def routes(self, start: tuple[int, float, float]) -> dict[str, list[Waypoint]]:
        """Each robot's waypoints from ``start`` (floor, x_m, y_m) through its share of its group's tour."""
        map_start = self._start_node(*start, self.plan_free)
        drive_start = self._start_node(*start, self.drive_free)
        _, labels = connected_components(self.drive_graph, directed=False)
        component = labels == labels[drive_start]
        targets = self.targets(start)
        routes: dict[str, list[Waypoint]] = {}
        robot = 0
        for floors, count in self.config.groups:
            order, lengths = self.tour(map_start, [t for t in targets if t.floor in floors])
            total = lengths[-1] if lengths else 0.0
            for share in range(count):
                robot += 1
                mine = [
                    t
                    for t, s in zip(order, lengths, strict=True)
                    if share * total / count <= s < (share + 1) * total / count
                    or (share == count - 1 and s >= total)
                ]
                nodes, here, dwell = [drive_start], drive_start, {}
                for t in mine:
                    goal = self._drive_target(t.node, component)
                    if goal != here:
                        nodes += self._path(here, goal)[1:]
                        here = goal
                    if t.dwell_s > 0.0 and goal == t.node:  # looking through a shut door: no stop
                        dwell[len(nodes) - 1] = dwell.get(len(nodes) - 1, 0.0) + t.dwell_s
                routes[f"r{robot}"] = self._waypoints(nodes, dwell) if len(nodes) > 1 else []
        return routes

    def survey(
        self, room: tuple[int, float, float], here: tuple[int, float, float], radius_m: float = 0.0
    ) -> list[Waypoint]:
        """A sweep of the map room around ``room`` (floor, x_m, y_m; doors shut): from ``here`` (the
        robot, floor, x_m, y_m) through one stop per ``survey_spacing_m`` square of the room that the
        robot can reach, ``survey_dwell_s`` at each, nearest next, and back to ``here``, so the robot
        then goes on with its route. With ``radius_m`` > 0 (a corridor's or a hall's reading) one stop
        in each other map room that comes within ``radius_m`` of the point instead: a look into the
        rooms whose air the reading may be. The answer to a detector's ``SurveyRequest``; [] if the
        point is in no room of the map or nothing of it is reachable."""
        floor, x_m, y_m = room
        if floor not in self.map_free:
            return []
        labels = self._rooms(floor)
        cell = self._nearest(labels > 0, *self.grid.cell(x_m, y_m))
        if cell is None:
            return []
        goals = self._neighbours(labels, cell, radius_m) if radius_m > 0.0 else self._squares(labels, cell)
        start = self._drive_node(here)
        _, comp = connected_components(self.drive_graph, directed=False)
        stops = [n for n in (self.grid.node(floor, i, j) for i, j in goals) if comp[n] == comp[start]]
        if not stops:
            return []
        nodes, left = [start], set(stops)
        dwell: dict[int, float] = {}
        while left:
            dist = dijkstra(self.drive_graph, indices=nodes[-1], limit=200.0)
            nxt = min(left, key=lambda n: dist[n])
            left.discard(nxt)
            if nxt != nodes[-1]:
                nodes += self._path(nodes[-1], nxt)[1:]
            dwell[len(nodes) - 1] = self.config.survey_dwell_s
        if nodes[-1] != start:
            nodes += self._path(nodes[-1], start)[1:]
        return self._waypoints(nodes, dwell)

    def _squares(self, labels: np.ndarray, cell: tuple[int, int]) -> list[tuple[int, int]]:
        """One cell per ``survey_spacing_m`` square of the region of ``cell``, nearest the square's centre."""
        ii, jj = np.nonzero(labels == labels[cell])
        c = self.grid.centre(ii, jj)
        key = np.floor((c - c.min(axis=0)) / self.config.survey_spacing_m).astype(int)
        _, inverse = np.unique(key, axis=0, return_inverse=True)
        inverse = inverse.ravel()
        out = []
        for k in range(int(inverse.max()) + 1):
            g = c[inverse == k].mean(axis=0)
            best = int(np.argmin(np.sum((c - g) ** 2, axis=1)))
            out.append((int(ii[best]), int(jj[best])))
        return out

    def _neighbours(
        self, labels: np.ndarray, cell: tuple[int, int], radius_m: float
    ) -> list[tuple[int, int]]:
        """Per other region with a cell within ``radius_m`` of ``cell``, its cell nearest its centre."""
        r = math.ceil(radius_m / self.grid.cell_m)
        i0, j0 = max(cell[0] - r, 0), max(cell[1] - r, 0)
        window = labels[i0 : cell[0] + r + 1, j0 : cell[1] + r + 1]
        wi, wj = np.nonzero(window)
        close = (wi + i0 - cell[0]) ** 2 + (wj + j0 - cell[1]) ** 2 <= r**2
        out = []
        for label in set(window[wi[close], wj[close]].tolist()) - {int(labels[cell])}:
            ii, jj = np.nonzero(labels == label)
            if ii.size * self.grid.cell_m**2 < self.config.min_region_m2:
                continue  # a cupboard or the inside of a thick wall
            c = self.grid.centre(ii, jj)
            best = int(np.argmin(np.sum((c - c.mean(axis=0)) ** 2, axis=1)))
            out.append((int(ii[best]), int(jj[best])))
        return out

    def _rooms(self, floor: int) -> np.ndarray:
        """The map's regions of a floor with the doors shut (labels per cell, 0 off the floor)."""
        if floor not in self._room_labels:
            self._room_labels[floor] = ndimage.label(self.map_free[floor] & ~self.doors[floor])[0]
        return self._room_labels[floor]

    def _nearest(self, ok: np.ndarray, i: int, j: int, reach: int = 8) -> tuple[int, int] | None:
        """The cell of ``ok`` nearest (i, j) within ``reach`` cells; ``None`` if there is none."""
        i0, j0 = max(i - reach, 0), max(j - reach, 0)
        window = ok[i0 : i + reach + 1, j0 : j + reach + 1]
        if not window.any():
            return None
        wi, wj = np.nonzero(window)
        k = int(np.argmin((wi + i0 - i) ** 2 + (wj + j0 - j) ** 2))
        return int(wi[k] + i0), int(wj[k] + j0)

    def _drive_node(self, here: tuple[int, float, float]) -> int:
        """The drivable cell nearest a robot's place (it stands on a route, so one is next to it)."""
        floor, x_m, y_m = here
        cell = self._nearest(self.drive_free[floor], *self.grid.cell(x_m, y_m))
        if cell is None:
            raise ValueError(f"explore: ({x_m:.2f}, {y_m:.2f}) on floor {floor} is not near a drivable cell")
        return self.grid.node(floor, *cell)


def route_length_m(route: list[Waypoint]) -> float:
    return float(sum(math.hypot(b[1] - a[1], b[2] - a[2]) for a, b in itertools.pairwise(route)))
