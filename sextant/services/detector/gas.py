"""CO2 source detection from an SCD30 on a moving robot (seed 002 §4.3, §6.3.3, §6.4).

Readings are smoothed by a sliding average of five (the seed's fix for rotor noise), then attributed
to where the robot was ``lag_s`` earlier: the SCD30 answers a rising edge with a ~20 s first-order lag,
so the value read now was breathed in back along the path. Above the threshold (1800 ppm in the seed's
runs) a detection is made; a stronger reading within ``separation_m`` moves that detection to the
stronger place (the seed's own improvement: the strongest reading of the area, not the first over the
threshold) instead of making another one, so there is at most one detection per 5 m.

Two rules decide when a reading counts (``GasConfig.rule``): ``threshold``, the seed's absolute
level, and ``rise``, a reading that rises ``rise_margin_ppm`` above the local background (the median
of the robot's own smoothed readings over the last ``background_s``): a plume recognised by standing
out of the air around it, however weak the room around the source leaves it. Both then keep the
strongest (lag-compensated) reading of the area. Neither tells a strong source in a large room from a
weak one in a small room: both rise and peak, and the small room's peak is the higher (see
``DetectorConfig.gas_rule``).

The third rule, ``emission``, detects on the source's strength instead of the air's: what tells a
cylinder or a machine from a person or a vent is how much gas it gives off per second, Q. Where the
room's air mixes and is exchanged at some rate, the excess it holds scales like Q / (room volume × air
change), so a weak source in a small room reads as high as a strong one in a big room, while excess ×
floor area stays ∝ Q. The detector estimates that product from the map alone (``RoomMap``): the rise
of a reading above the robot's own background times the floor area of the map room it was taken in
(doors shut), counted only within ``room_radius_m`` of the reading, so a corridor counts the stretch
around the reading and an open hall a bounded disc, not the whole building. The sensor's air may come
from anywhere along the last ``path_lags`` lags of path, so the smallest room there is charged. One
detection per map room (no longer than ``room_merge_m``), at its strongest reading. The simulator
(``sim.co2.GasPlume``) shares the physics the rule relies on (walls hold gas, doors pass it, uniform
ventilation), but a room mixes there only over about sqrt(diffusivity × decay time), 4 m: a reading in a
big room depends on how far from the source it is taken, not only on the room's size.

Placing a source in a big room needs readings next to it. Read on the move, the strongest reading is
placed by the lag, which fits a step (a stop) but not a pass by the source, whose reading peaks soon
after it; so under ``emission`` a reading that gets part of the way to a detection in a big map room asks
for a survey (``SurveyRequest`` in ``surveys``, once per room): the robot's explore service answers with a
sweep of the room, a stop every few metres, and the room's one detection moves to the strongest settled
reading, next to the source. A detection read in a corridor or a hall (the seed's Alpha runs: gas placed
5-6 m out of the room it came from) asks instead for a look into the rooms within ``room_radius_m``, and
a stronger reading in one of them takes the detection in. The detector only asks: a robot without a
planner that answers drives on.
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from sextant.world.geometry import SegmentKind, Segments

NS_PER_S = 1_000_000_000
RULES = ("threshold", "rise", "emission")
ROOM_BARRIERS = frozenset(
    {
        SegmentKind.WALL,
        SegmentKind.PILLAR,
        SegmentKind.GLASS,
        SegmentKind.SLIDING_WALL,
        SegmentKind.BUILDING,
        SegmentKind.DOOR,
    }
)
"""What bounds a room on the map: its walls and its doors taken as shut (a room, not the building)."""


@dataclass(frozen=True)
class GasConfig:
    threshold_ppm: float = 1800.0
    window: int = 5
    lag_s: float = 20.0
    separation_m: float = 5.0
    pose_history_s: float = 120.0
    deconvolve: bool = True
    """Invert the sensor's first-order lag (input = y + lag_s dy/dt, slope fitted over the window):
    a short visit to a room then reads what the room holds, not a third of it."""
    rule: str = "threshold"
    """``threshold``: a reading at or above ``threshold_ppm``; ``rise``: ``rise_margin_ppm`` above the
    local background (see the module docstring)."""
    rise_margin_ppm: float = 200.0
    background_s: float = 300.0
    emission_threshold_ppm_m2: float = 4700.0
    """``emission``: (reading − local background) × map-room floor area at or above this. The product
    is the excess the source holds in its room, ∝ its emission rate Q (module docstring)."""
    room_radius_m: float = 6.0
    """``emission``: only the room's floor within this distance of the reading counts (a corridor's
    stretch around the reading, a disc of an open hall)."""
    path_lags: float = 3.0
    """``emission``: the path stretch, in sensor lags back from now, whose smallest room is charged."""
    room_merge_m: float = 20.0
    """``emission``: detections in one map room no longer than this are one (moved to its strongest
    reading): a big room's air is over the threshold in places more than ``separation_m`` apart."""
    survey_fraction: float = 0.5
    """A reading whose emission estimate reaches this fraction of ``emission_threshold_ppm_m2``, in a
    map room of at least ``survey_min_area_m2`` (and no longer than ``room_merge_m``), asks for a
    survey of that room (``GasDetector.surveys``): in a big room the route's strongest reading is
    not next to the source, the strongest of a stop-and-read sweep is (0 turns the requests off)."""
    survey_min_area_m2: float = 30.0
    """Smaller rooms are crossed end to end with a stop at each end already: one look places them."""

    def validate(self) -> None:
        if self.threshold_ppm <= 0.0 or self.window < 1 or self.lag_s < 0.0 or self.separation_m <= 0.0:
            raise ValueError("gas: threshold_ppm, separation_m must be positive; window >= 1; lag_s >= 0")
        if self.rule not in RULES:
            raise ValueError(f"gas: rule {self.rule!r} is not one of {', '.join(RULES)}")
        if self.rise_margin_ppm <= 0.0 or self.background_s <= 0.0:
            raise ValueError("gas: rise_margin_ppm and background_s must be positive")
        emission = (self.emission_threshold_ppm_m2, self.room_radius_m, self.room_merge_m)
        if min(emission) <= 0.0 or self.path_lags < 0.0:
            raise ValueError(
                "gas: emission_threshold_ppm_m2, room_radius_m, room_merge_m must be positive; path_lags >= 0"
            )
        if not 0.0 <= self.survey_fraction <= 1.0 or self.survey_min_area_m2 < 0.0:
            raise ValueError("gas: survey_fraction must be in [0, 1] and survey_min_area_m2 >= 0")

    def __post_init__(self) -> None:
        self.validate()


@dataclass
class GasDetection:
    index: int
    position_m: np.ndarray
    floor: int
    peak_ppm: float
    stamp_ns: int
    readings: int = 1


@dataclass(frozen=True)
class SurveyRequest:
    """The detector asks the robot's explore service to sweep a map room (stop and read across it)
    before the room's detection is taken as placed; the room is the map's around (x, y) on ``floor``."""

    stamp_ns: int
    floor: int
    x_m: float
    y_m: float
    emission_ppm_m2: float
    radius_m: float = 0.0
    """0: sweep the map room of (x, y); > 0 (a corridor's or a hall's reading): look into every map
    room within this distance of it, where the air read may have come from."""


class PoseTrail:
    """Recent poses (stamp, x, y, z, floor), for looking up where the robot was at a past stamp."""

    def __init__(self, history_s: float) -> None:
        self.history_ns = int(history_s * NS_PER_S)
        self.stamps: deque[int] = deque()
        self.poses: deque[tuple[float, float, float, int]] = deque()

    def add(self, stamp_ns: int, x_m: float, y_m: float, z_m: float, floor: int) -> None:
        if self.stamps and stamp_ns <= self.stamps[-1]:
            return  # out of order: the trail keeps only a monotonic path
        self.stamps.append(stamp_ns)
        self.poses.append((x_m, y_m, z_m, floor))
        while self.stamps and self.stamps[0] < stamp_ns - self.history_ns:
            self.stamps.popleft()
            self.poses.popleft()

    def between(self, first_ns: int, last_ns: int, step_ns: int = NS_PER_S) -> list[tuple[np.ndarray, int]]:
        """The poses stamped in [first_ns, last_ns], at most one per ``step_ns``."""
        out: list[tuple[np.ndarray, int]] = []
        next_ns = first_ns
        for k in range(bisect.bisect_left(self.stamps, first_ns), len(self.stamps)):
            stamp = self.stamps[k]
            if stamp > last_ns:
                break
            if stamp >= next_ns:
                out.append((np.array(self.poses[k][:3]), self.poses[k][3]))
                next_ns = stamp + step_ns
        return out

    def at(self, stamp_ns: int, tolerance_ns: int = 2 * NS_PER_S) -> tuple[np.ndarray, int] | None:
        """Linear interpolation between the poses around ``stamp_ns``; ``None`` outside the trail."""
        if (
            not self.stamps
            or stamp_ns < self.stamps[0] - tolerance_ns
            or stamp_ns > self.stamps[-1] + tolerance_ns
        ):
            return None
        i = bisect.bisect_left(self.stamps, stamp_ns)
        if i <= 0 or i >= len(self.stamps):
            j = 0 if i <= 0 else len(self.stamps) - 1
            return np.array(self.poses[j][:3]), self.poses[j][3]
        t0, t1 = self.stamps[i - 1], self.stamps[i]
        p0, p1 = np.array(self.poses[i - 1][:3]), np.array(self.poses[i][:3])
        w = (stamp_ns - t0) / max(t1 - t0, 1)
        floor = self.poses[i - 1][3] if w < 0.5 else self.poses[i][3]
        return p0 + w * (p1 - p0), floor


class RoomMap:
    """The rooms of the robot's map, per floor: walls and doors (shut) drawn on a grid of ``cell_m``;
    ``area_m2`` says how much floor joins a point (4-neighbour, without crossing a wall or a door)
    within a radius of it. Built from the map, never the world."""

    def __init__(self, by_floor: Mapping[int, Segments], cell_m: float = 0.25, margin_m: float = 2.0) -> None:
        if cell_m <= 0.0:
            raise ValueError("rooms: cell_m must be positive")
        self.cell_m = cell_m
        self._floors: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        """floor -> (grid origin (x, y), room label per cell (rows x, cols y), 0 on walls and doors)."""
        self._extent_m: dict[int, list[float]] = {}
        """floor -> per room label - 1, the longer side of the room's bounding box."""
        self._room_m2: dict[int, np.ndarray] = {}
        """floor -> per room label, the room's floor area (m²)."""
        self._areas: dict[tuple[int, int, int, float], float] = {}
        for floor, segments in by_floor.items():
            keep = np.isin(segments.kind, [int(k) for k in ROOM_BARRIERS])
            p1, p2 = np.asarray(segments.p1, float)[keep], np.asarray(segments.p2, float)[keep]
            if not len(p1):
                continue
            pts = np.vstack([p1, p2])
            origin = pts.min(axis=0) - margin_m
            shape = np.ceil((pts.max(axis=0) + margin_m - origin) / cell_m).astype(int)
            barrier = _raster(p1, p2, origin, cell_m, (int(shape[0]), int(shape[1])))
            labels, _ = ndimage.label(~barrier)
            self._floors[int(floor)] = (origin, labels)
            self._room_m2[int(floor)] = np.bincount(labels.ravel()) * cell_m**2
            self._extent_m[int(floor)] = [
                max(sl[0].stop - sl[0].start, sl[1].stop - sl[1].start) * cell_m
                for sl in ndimage.find_objects(labels)
            ]

    def area_m2(self, x_m: float, y_m: float, floor: int, radius_m: float) -> float:
        """Floor area (m²) of the map region around (x, y) within ``radius_m``; the disc's area where
        the floor has no map or the point lies outside it, on a wall cell the nearest region's."""
        grid = self._floors.get(floor)
        if grid is None:
            return math.pi * radius_m**2
        i, j = (int(v) for v in np.floor((np.array([x_m, y_m]) - grid[0]) / self.cell_m))
        key = (floor, i, j, radius_m)
        if key not in self._areas:  # a robot passes the same cells again and again: count each once
            self._areas[key] = self._area(grid[1], i, j, radius_m)
        return self._areas[key]

    def room_of(self, x_m: float, y_m: float, floor: int, max_extent_m: float) -> tuple[int, int] | None:
        """(floor, room label) of the map room around (x, y) if that room is no longer than
        ``max_extent_m`` (a room, not a corridor or a hall); ``None`` otherwise or off the map."""
        grid = self._floors.get(floor)
        if grid is None:
            return None
        i, j = (int(v) for v in np.floor((np.array([x_m, y_m]) - grid[0]) / self.cell_m))
        labels = grid[1]
        if not (0 <= i < labels.shape[0] and 0 <= j < labels.shape[1]) or not labels[i, j]:
            return None
        label = int(labels[i, j])
        return (floor, label) if self._extent_m[floor][label - 1] <= max_extent_m else None

    def room_area_m2(self, room: tuple[int, int]) -> float:
        """The whole floor area of a room from ``room_of`` (m²)."""
        floor, label = room
        return float(self._room_m2[floor][label])

    def _area(self, labels: np.ndarray, i: int, j: int, radius_m: float) -> float:
        """The free cells joined to cell (i, j) without leaving the disc: a room's floor around the
        point, not the cells behind a wall that join it only the long way round."""
        disc = math.pi * radius_m**2
        r = math.ceil(radius_m / self.cell_m)
        i0, i1 = max(i - r, 0), min(i + r + 1, labels.shape[0])
        j0, j1 = max(j - r, 0), min(j + r + 1, labels.shape[1])
        if i0 >= i1 or j0 >= j1:
            return disc
        ii, jj = np.meshgrid(np.arange(i0, i1) - i, np.arange(j0, j1) - j, indexing="ij")
        dist2 = (ii**2 + jj**2) * self.cell_m**2
        local, _ = ndimage.label((labels[i0:i1, j0:j1] > 0) & (dist2 <= radius_m**2))
        if 0 <= i < labels.shape[0] and 0 <= j < labels.shape[1] and local[i - i0, j - j0]:
            label = local[i - i0, j - j0]
        else:  # on a wall cell or off the grid: the nearest free cell's room
            free = local > 0
            if not free.any():
                return disc
            label = local[free][int(np.argmin(dist2[free]))]
        return float(np.count_nonzero(local == label)) * self.cell_m**2


def _raster(
    p1: np.ndarray, p2: np.ndarray, origin: np.ndarray, cell_m: float, shape: tuple[int, int]
) -> np.ndarray:
    """Cells touched by the segments (sampled at a fifth of a cell)."""
    out = np.zeros(shape, bool)
    length = np.linalg.norm(p2 - p1, axis=1)
    n = np.maximum(2, np.ceil(length / (cell_m / 5.0)).astype(int) + 1)
    seg = np.repeat(np.arange(len(length)), n)
    t = np.concatenate([np.linspace(0.0, 1.0, k) for k in n])
    ij = np.floor((p1[seg] + (p2[seg] - p1[seg]) * t[:, None] - origin) / cell_m).astype(int)
    ok = (ij[:, 0] >= 0) & (ij[:, 0] < shape[0]) & (ij[:, 1] >= 0) & (ij[:, 1] < shape[1])
    out[ij[ok, 0], ij[ok, 1]] = True
    return out


class GasDetector:
    """Per robot: poses in, CO2 readings in, detections (new or moved) out. The ``emission`` rule needs
    the robot's map (``rooms``)."""

    def __init__(self, config: GasConfig | None = None, rooms: RoomMap | None = None) -> None:
        self.config = config or GasConfig()
        if self.config.rule == "emission" and rooms is None:
            raise ValueError("gas: rule 'emission' needs the robot's map ([detector] maps) for room areas")
        self.rooms = rooms
        self.trail = PoseTrail(max(self.config.pose_history_s, self.config.lag_s + 10.0))
        self._window: deque[float] = deque(maxlen=self.config.window)
        self._stamps: deque[int] = deque(maxlen=self.config.window)
        self._recent: deque[tuple[int, float]] = deque()
        """(stamp, smoothed reading) over the last ``background_s``, for the local background."""
        self.detections: list[GasDetection] = []
        self.surveys: list[SurveyRequest] = []
        """Rooms this detector asked to have swept, in the order asked (see ``GasConfig.survey_fraction``);
        each room is asked for once."""
        self._surveyed: set[tuple[int, int]] = set()

    def add_pose(self, stamp_ns: int, position_m: np.ndarray, floor: int) -> None:
        self.trail.add(stamp_ns, float(position_m[0]), float(position_m[1]), float(position_m[2]), floor)

    def add_reading(self, stamp_ns: int, co2_ppm: float, valid: bool = True) -> GasDetection | None:
        """One reading; returns the detection it created or moved, if any."""
        if not valid or not np.isfinite(co2_ppm):
            return None
        self._window.append(float(co2_ppm))
        self._stamps.append(stamp_ns)
        if len(self._window) < self.config.window:
            return None
        smoothed, at_ns = self._input_estimate()
        rise_ppm = self._rise(stamp_ns, smoothed)
        where = self.trail.at(at_ns)
        if where is None:
            return None
        emission = 0.0
        if self.config.rule == "emission" and rise_ppm > 0.0:
            emission = self.emission_ppm_m2(stamp_ns, rise_ppm, where[0], where[1])
            self._ask_survey(stamp_ns, where[0], where[1], emission)
        if not self._counts(smoothed, rise_ppm, emission):
            return None
        if self.config.rule == "emission" and self._room(where[0], where[1]) is None:
            self._ask_look_around(stamp_ns, where[0], where[1], emission)
        return self._place(stamp_ns, where[0], where[1], smoothed)

    def _ask_look_around(
        self, stamp_ns: int, position_m: np.ndarray, floor: int, emission_ppm_m2: float
    ) -> None:
        """A detection's reading in a corridor or a hall: ask to look into the rooms around it (once per
        ``room_radius_m``), whose air it may be, so the detection can move into the room."""
        radius = self.config.room_radius_m
        if self.config.survey_fraction <= 0.0 or any(
            r.radius_m > 0.0 and r.floor == floor and math.dist((r.x_m, r.y_m), position_m[:2]) < radius
            for r in self.surveys
        ):
            return
        x, y = float(position_m[0]), float(position_m[1])
        self.surveys.append(SurveyRequest(stamp_ns, floor, x, y, emission_ppm_m2, radius))

    def _ask_survey(self, stamp_ns: int, position_m: np.ndarray, floor: int, emission_ppm_m2: float) -> None:
        """A survey request for the big map room of a reading that is a good part of the way to a
        detection, once per room: a sweep finds where in the room the air is strongest."""
        cfg = self.config
        floor_ppm_m2 = cfg.survey_fraction * cfg.emission_threshold_ppm_m2
        if cfg.survey_fraction <= 0.0 or emission_ppm_m2 < floor_ppm_m2:
            return
        room = self._room(position_m, floor)
        if room is None or room in self._surveyed or self.rooms is None:
            return
        if self.rooms.room_area_m2(room) < cfg.survey_min_area_m2:
            return
        self._surveyed.add(room)
        x, y = float(position_m[0]), float(position_m[1])
        self.surveys.append(SurveyRequest(stamp_ns, floor, x, y, emission_ppm_m2))

    def _rise(self, stamp_ns: int, smoothed_ppm: float) -> float:
        """The reading above the local background: the median of the robot's own smoothed readings over
        the last ``background_s`` (this one included)."""
        self._recent.append((stamp_ns, smoothed_ppm))
        horizon_ns = stamp_ns - int(self.config.background_s * NS_PER_S)
        while self._recent[0][0] < horizon_ns:
            self._recent.popleft()
        return smoothed_ppm - float(np.median([v for _, v in self._recent]))

    def emission_ppm_m2(self, stamp_ns: int, rise_ppm: float, position_m: np.ndarray, floor: int) -> float:
        """The ``emission`` rule's estimate: the rise times the floor area of the smallest map room
        (within ``room_radius_m``) among the lag-compensated place and the places of the last
        ``path_lags`` × ``lag_s`` of path. The sensor's first-order cell still holds air breathed along
        that stretch (a reading in the corridor just after a small room is the small room's air), so
        the gas is charged to the smallest room it may have come from: the lower bound of the rate."""
        assert self.rooms is not None
        radius = self.config.room_radius_m
        first_ns = stamp_ns - int(self.config.path_lags * self.config.lag_s * NS_PER_S)
        places = [(position_m, floor), *self.trail.between(first_ns, stamp_ns)]
        area = min(self.rooms.area_m2(float(p[0]), float(p[1]), f, radius) for p, f in places)
        return rise_ppm * area

    def _counts(self, smoothed_ppm: float, rise_ppm: float, emission_ppm_m2: float) -> bool:
        """Whether this smoothed reading (its rise, its emission estimate) is a detection's reading."""
        if self.config.rule == "threshold":
            return smoothed_ppm >= self.config.threshold_ppm
        if self.config.rule == "rise":
            return rise_ppm >= self.config.rise_margin_ppm
        return rise_ppm > 0.0 and emission_ppm_m2 >= self.config.emission_threshold_ppm_m2

    def _input_estimate(self) -> tuple[float, int]:
        """(concentration the sensor was exposed to, the stamp it refers to)."""
        y = np.array(self._window)
        mean = float(y.mean())
        lag_ns = int(self.config.lag_s * NS_PER_S)
        if not self.config.deconvolve or len(y) < 3:
            # The sliding average itself lags by (window - 1) / 2 samples; the sensor by lag_s.
            return mean, self._stamps[-1] - lag_ns
        t_s = (np.array(self._stamps) - self._stamps[0]) / NS_PER_S
        slope = float(np.polyfit(t_s, y, 1)[0]) if np.ptp(t_s) > 0 else 0.0
        centre_ns = int(np.mean(self._stamps))
        return mean + self.config.lag_s * slope, centre_ns

    def _room(self, position_m: np.ndarray, floor: int) -> tuple[int, int] | None:
        """Under the ``emission`` rule, the map room a place is in (one source per room: the rule
        estimates the room's source); ``None`` for the other rules, corridors and halls."""
        if self.config.rule != "emission" or self.rooms is None:
            return None
        return self.rooms.room_of(float(position_m[0]), float(position_m[1]), floor, self.config.room_merge_m)

    def _joins(
        self, det: GasDetection, position_m: np.ndarray, floor: int, room: tuple[int, int] | None
    ) -> bool:
        """Whether a reading at ``position_m`` (in map room ``room``) belongs to detection ``det``:
        within ``separation_m``; under ``emission`` also in the same map room, or within
        ``room_radius_m`` where one of the two is in a corridor or a hall (whose air is a room's)."""
        if det.floor != floor:
            return False
        dist = float(np.linalg.norm(det.position_m[:2] - position_m[:2]))
        if dist < self.config.separation_m:
            return True
        if self.config.rule != "emission":
            return False
        other = self._room(det.position_m, det.floor)
        return (room is not None and other == room) or (
            (room is None or other is None) and dist < self.config.room_radius_m
        )

    def _place(self, stamp_ns: int, position_m: np.ndarray, floor: int, ppm: float) -> GasDetection | None:
        room = self._room(position_m, floor)
        near = [d for d in self.detections if self._joins(d, position_m, floor, room)]
        if not near:
            det = GasDetection(len(self.detections), position_m.copy(), floor, ppm, stamp_ns)
            self.detections.append(det)
            return det
        det = max(near, key=lambda d: d.peak_ppm)
        det.readings += 1
        if ppm <= det.peak_ppm:
            return None
        det.position_m, det.peak_ppm, det.stamp_ns = position_m.copy(), ppm, stamp_ns
        return det
