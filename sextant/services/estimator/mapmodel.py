"""The given map as the estimator uses it: wall lines, pillars made of exact parts, grid points.

Built once from a ``WorldMap`` read from ``map.dxf``. Walls are every straight part of a laser-visible
wall, sliding wall or building outline; pillars keep their lines and arcs (the seed fits them exactly,
§4.2.2). Surface properties travel with each part so the beam-width model is applied only where the
reflectivity is known (§4.1).

Each entity's CAD error is ``factors.MAP_SIGMA_M`` unless a venue survey says what is left of it
(``map_cov_m2``: a 2 x 2 covariance, map frame, per ``Entity``; ``survey.read_surveyed``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from sextant.world.map import Arc, FeatureKind, Line, WorldMap

WALL_KINDS = (FeatureKind.WALL, FeatureKind.SLIDING, FeatureKind.BUILDING)
MIN_WALL_LENGTH_M = 0.5

Entity = tuple[str, int]
"""A map entity whose CAD error is one rigid shift: ("map", feature index) or ("stick", grid index)."""


@dataclass(frozen=True)
class WallLines:
    """N map lines: end points (N, 2), unit direction, length, and surface properties."""

    p1_m: np.ndarray
    p2_m: np.ndarray
    dir: np.ndarray
    length_m: np.ndarray
    rough: np.ndarray
    reflectivity: np.ndarray
    feature: np.ndarray

    def __len__(self) -> int:
        return int(self.p1_m.shape[0])


@dataclass(frozen=True)
class Pillar:
    """One pillar: its centre (bounding-box middle), radius of its outline, and its exact parts."""

    index: int
    centre_m: np.ndarray
    radius_m: float
    lines: tuple[Line, ...]
    arcs: tuple[Arc, ...]
    rough: bool
    reflectivity: float

    @property
    def compensable(self) -> bool:
        """Beam-width compensation needs a rough surface of known reflectivity (seed §4.1, §4.2.1)."""
        return self.rough and math.isfinite(self.reflectivity)


@dataclass(frozen=True)
class MapModel:
    walls: WallLines
    pillars: tuple[Pillar, ...]
    pillar_centres_m: np.ndarray
    grid_m: np.ndarray
    bounds_m: tuple[float, float, float, float]
    map_cov_m2: Mapping[Entity, np.ndarray] = field(default_factory=dict)
    """Per entity, the covariance of its CAD error where a survey measured it (the rest: the default)."""

    @staticmethod
    def from_world(world: WorldMap, map_cov_m2: Mapping[Entity, np.ndarray] | None = None) -> MapModel:
        return MapModel(
            _walls(world),
            *_pillars(world),
            _grid(world),
            tuple(float(v) for v in world.bounds_m()),
            dict(map_cov_m2 or {}),
        )

    def entity_cov(self, entity: Entity, default_sigma_m: float) -> np.ndarray:
        """The covariance of the entity's CAD error (map frame): surveyed, or ``default_sigma_m`` round."""
        cov = self.map_cov_m2.get(entity)
        return default_sigma_m**2 * np.eye(2) if cov is None else cov


def _walls(world: WorldMap) -> WallLines:
    rows = []
    for index, f in enumerate(world.features):
        if f.kind not in WALL_KINDS:
            continue
        for line in f.lines:
            if line.length_m >= MIN_WALL_LENGTH_M:
                rows.append((*line.p1_m, *line.p2_m, f.props.rough, f.props.reflectivity, index))
    arr = np.array(rows, float).reshape(-1, 7)
    p1, p2 = arr[:, 0:2], arr[:, 2:4]
    length = np.hypot(*(p2 - p1).T)
    return WallLines(
        p1, p2, (p2 - p1) / np.maximum(length, 1e-12)[:, None], length, arr[:, 4] > 0.5, arr[:, 5],
        arr[:, 6].astype(int),
    )  # fmt: skip


def _pillars(world: WorldMap) -> tuple[tuple[Pillar, ...], np.ndarray]:
    out = []
    for index, f in enumerate(world.features):
        if f.kind != FeatureKind.PILLAR:
            continue
        x0, y0, x1, y1 = f.bounds_m()
        centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
        radius = 0.5 * math.hypot(x1 - x0, y1 - y0)
        out.append(Pillar(index, centre, radius, f.lines, f.arcs, f.props.rough, f.props.reflectivity))
    centres = np.array([p.centre_m for p in out]).reshape(-1, 2)
    return tuple(out), centres


def _grid(world: WorldMap) -> np.ndarray:
    return np.array(world.grid_points_m, float).reshape(-1, 2)
