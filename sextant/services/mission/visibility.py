"""What will the laser see from here? A prediction from the map, for choosing how to approach a mark.

The estimator's covariance at a mark is bounded below by the CAD error of the map entities it sees
(each wall line and pillar drawn ~1 cm off, the same on every scan): a direction seen by one entity
only cannot be known better than that entity's CAD error, which is already about the gate's limit.
So before choosing the direction of a run-up the mission casts the laser's beams on the *map* from
poses along the run-up and asks which entities it would use: walls whose beams meet them within
15 degrees of their normal (the estimator's rule, seed 000 §4.2.1), pillars near enough for a fit of
their outline (five beams or more, §4.2.2) and farther ones by bearing. Each entity adds its
directions' information, scaled by what its CAD error and its measurement noise leave; the weakest
direction's sigma (:attr:`View.sigma_m`) ranks the approaches. It uses only the map and the laser's
geometry: what a real robot has before it drives there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sextant.world.geometry import Pose2, SegmentKind
from sextant.world.map import WorldMap
from sextant.world.raycast import RayBundle, SegmentCaster

WALL_KINDS = (SegmentKind.WALL, SegmentKind.SLIDING_WALL, SegmentKind.BUILDING)


@dataclass(frozen=True)
class ViewConfig:
    """The ``[mission.view]`` table: the laser's geometry and the estimator's rules, as predicted."""

    fov_rad: float = math.pi
    beam_step_rad: float = math.radians(0.5)
    max_range_m: float = 60.0
    perpendicular_rad: float = math.radians(15.0)
    min_wall_beams: int = 6
    min_pillar_beams: int = 5
    """A pillar with this many beams or more is fitted in two dimensions; fewer: its bearing."""
    cad_sigma_m: float = 0.012
    """A map entity's CAD error (the same on every scan)."""
    noise_m: float = 0.01
    """One beam's range noise."""
    bearing_sigma_rad: float = 0.003
    """A far pillar's bearing error."""

    def validate(self) -> None:
        if not 0 < self.fov_rad <= 2 * math.pi or self.beam_step_rad <= 0 or self.max_range_m <= 0:
            raise ValueError("view: fov_rad within (0, 2 pi], beam_step_rad and max_range_m positive")
        if self.cad_sigma_m <= 0 or self.noise_m <= 0 or self.bearing_sigma_rad <= 0:
            raise ValueError("view: cad_sigma_m, noise_m, bearing_sigma_rad must be positive")


@dataclass(frozen=True)
class View:
    """What the laser would use from a set of poses: entities, and the position information."""

    walls: int
    pillars_near: int
    pillars_far: int
    info: np.ndarray
    """2 x 2 position information (m^-2) of the entities seen, each counted once."""

    @property
    def sigma_m(self) -> float:
        """The predicted sigma of the weakest direction (inf: a direction nothing sees)."""
        low = float(np.linalg.eigvalsh(self.info)[0])
        return 1.0 / math.sqrt(low) if low > 1e-12 else math.inf

    def summary(self) -> str:
        return (
            f"{self.walls} walls, {self.pillars_near} near and {self.pillars_far} far pillars, "
            f"predicted sigma {self.sigma_m * 1e3:.1f} mm"
        )


class MapView:
    """Ray casting on the map's laser-visible walls and pillars."""

    def __init__(self, world: WorldMap, config: ViewConfig | None = None) -> None:
        self.config = config or ViewConfig()
        self.config.validate()
        segments = world.laser_segments()
        self.kind = np.asarray(segments.kind)
        self.owner = np.asarray(segments.owner)
        d = segments.p2 - segments.p1
        self.normal = np.column_stack([-d[:, 1], d[:, 0]]) / np.maximum(np.hypot(*d.T), 1e-12)[:, None]
        self.caster = SegmentCaster(segments)

    def view(self, laser_poses: list[Pose2]) -> View:
        """The entities used from any of ``laser_poses`` (the laser's pose in the map), each once:
        its best view (the most beams) decides how much it tells."""
        cfg = self.config
        best: dict[tuple[str, int], tuple[int, np.ndarray]] = {}
        n = round(cfg.fov_rad / cfg.beam_step_rad) + 1
        rel = np.linspace(-cfg.fov_rad / 2, cfg.fov_rad / 2, n)
        for pose in laser_poses:
            angles = pose.yaw_rad + rel
            origin = np.array([pose.x_m, pose.y_m])
            hits = self.caster.cast(RayBundle.from_rays(np.tile(origin, (n, 1)), angles), cfg.max_range_m)
            for key, count, info in self._entities(origin, angles, hits.range_m, hits.index):
                if key not in best or count > best[key][0]:
                    best[key] = (count, info)
        total = np.zeros((2, 2))
        for _, info in best.values():
            total += info
        kinds = [k for k, _ in best]
        near = sum(
            1 for (kind, _), (count, _) in best.items() if kind == "pillar" and count >= cfg.min_pillar_beams
        )
        return View(kinds.count("wall"), near, kinds.count("pillar") - near, total)

    def _entities(self, origin: np.ndarray, angles: np.ndarray, ranges: np.ndarray, index: np.ndarray):
        cfg = self.config
        hit = np.isfinite(ranges) & (index >= 0)
        seg = np.where(hit, index, 0)
        kind, owner = self.kind[seg], self.owner[seg]
        beam = np.column_stack([np.cos(angles), np.sin(angles)])
        cos_inc = np.abs(np.einsum("ij,ij->i", self.normal[seg], beam))
        walls = hit & np.isin(kind, WALL_KINDS) & (cos_inc >= math.cos(cfg.perpendicular_rad))
        for o in np.unique(owner[walls]):
            k = walls & (owner == o)
            # the line of this owner with the most beams (one measurement per entity, as the estimator)
            segs, counts = np.unique(seg[k], return_counts=True)
            if counts.max() < cfg.min_wall_beams:
                continue
            j = segs[counts.argmax()]
            nrm = self.normal[j]
            sigma2 = cfg.cad_sigma_m**2 + cfg.noise_m**2 / counts.max()
            yield ("wall", int(o)), int(counts.max()), np.outer(nrm, nrm) / sigma2
        pillars = hit & (kind == SegmentKind.PILLAR)
        for o in np.unique(owner[pillars]):
            k = pillars & (owner == o)
            count = int(k.sum())
            r = float(ranges[k].mean())
            u = beam[k].mean(axis=0)
            u /= max(float(np.hypot(*u)), 1e-12)
            v = np.array([-u[1], u[0]])
            if count >= cfg.min_pillar_beams:
                sigma2 = cfg.cad_sigma_m**2 + cfg.noise_m**2 / count
                info = np.eye(2) / sigma2
            else:
                across2 = cfg.cad_sigma_m**2 + (r * cfg.bearing_sigma_rad) ** 2
                along2 = cfg.cad_sigma_m**2 + (3 * cfg.noise_m) ** 2
                info = np.outer(v, v) / across2 + np.outer(u, u) / along2
            yield ("pillar", int(o)), count, info
