"""Global initialisation: where in the whole map could the robot, standing still, be?

The seed's operator clicks the robot's position because the hall is "highly symmetric and huge"
(seed 000, Appendix A, note 6). Asked for it, this module searches x, y and heading over the free
space of the map (or a region the operator gives) for one or a few scans taken standing still,
optionally turning in place, and returns every distinct pose that explains them about as well as the
best, choosing one only when it is clearly better than the next.

1. **Fields.** A raster over the map holds the distance from every cell to the nearest drawn wall or
   pillar surface (``scipy.ndimage.distance_transform_edt``), built once per map. Sliding walls are
   left out: the seed's maps have them metres from where they stand, and matching them pulls the pose.
2. **Headings.** Straight runs of scan points give line directions; correlated with the map's wall and
   pillar-face directions they give a few candidate headings (the hall is rectilinear: four). A scan
   without straight runs falls back to the whole circle.
3. **Coarse.** For each candidate heading the end-point likelihood of every translation on a 0.5 m
   grid is one FFT correlation of the scan's points with a blurred likelihood field. Each point's
   score is bounded (0 for a point near nothing drawn: clutter costs little, it does not explain).
4. **Fine.** The best few hundred local maxima are hill-climbed on the fine field, coarse to fine.
5. **Beams.** Each refined pose is scored beam by beam: a beam ending near a drawn surface scores up
   to 1, a beam ending in free space (material, people, a missing wall) 0, and a beam that passed
   through a drawn surface before its end (found by sphere tracing the distance field) -1: it
   contradicts the map, which clutter never does.
6. **Answer.** Distinct hypotheses (``distinct_m``/``distinct_rad`` apart) best first, with scores;
   the best is chosen only when it leads the next distinct one by ``margin`` (mean beam score), and
   also every other local maximum nearer than that but more than ``resolve_m``/``resolve_rad`` away
   (a pose that slides along a row of pillars is not known to the 0.2 m a start needs); otherwise the
   answer is ambiguous and the operator picks one (or clicks). A wrong choice costs more than a click,
   so the best must also lead without the through penalty (``hit_margin``): an object drawn in the map
   but not standing there penalises the true pose, and the hall's mirror image can then win.

The search has a CPU budget (``cpu_budget_s``): the coarse stage takes headings in an interleaved
order (bit-reversed: the headings tried so far always spread over the whole set) until
``coarse_budget_share`` of it is spent, and the later stages thin their candidates once it is over.
A search cut short says so in its reason, and chooses only with a lead of ``partial_margin``: the
headings it did not try may hold the truth.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import fft as sp_fft
from scipy import ndimage

from sextant.schemas import Header, InitialPose, LaserScan
from sextant.schemas.estimation_pb2 import GlobalInitResult
from sextant.services.estimator.laser import Beams, Mount, OdomTrack, relative_poses, scan_beams
from sextant.services.estimator.mapmodel import MapModel
from sextant.world.geometry import wrap_angle
from sextant.world.map import FeatureKind, WorldMap


@dataclass(frozen=True)
class GlobalInitConfig:
    cell_m: float = 0.1
    """Fine raster of the distance field."""
    coarse_cell_m: float = 0.5
    coarse_sigma_m: float = 0.35
    coarse_max_range_m: float = 80.0
    """Points beyond this range are left out of the coarse correlation (a heading step moves them most),
    unless fewer than ``coarse_points / 2`` lie within it."""
    coarse_points: int = 150
    coarse_heading_step_rad: float = math.radians(1.0)
    heading_window_rad: float = math.radians(3.0)
    """Coarse headings tried either side of each direction-histogram peak."""
    heading_peaks: int = 6
    candidates: int = 200
    """Coarse local maxima refined on the fine field."""
    per_scan_candidates: int = 40
    """With several scans, this many refined poses get each scan's pose fitted on its own."""
    fine_points: int = 240
    """Beams per scan in the fine stages ..."""
    max_fine_points: int = 600
    """... and over all scans."""
    levels: tuple[tuple[float, float, float], ...] = (
        (0.30, 0.25, math.radians(0.5)),
        (0.15, 0.10, math.radians(0.2)),
        (0.08, 0.04, math.radians(0.08)),
    )
    """Hill-climbing levels: (end-point sigma m, step m, step rad)."""
    sigma_m: float = 0.1
    """End-point sigma of the final beam score."""
    voxel_m: float = 0.2
    """One ray per so many metres of end points for the fine stages."""
    through_tol_m: float = 0.3
    """A beam counts as passing through a drawn surface when one lies this far before its end."""
    through_penalty: float = 2.0
    movable_within_m: float = 3.0
    movable_score: float = 0.5
    """A beam ending within ``movable_within_m`` of a drawn sliding wall scores this (it moves)."""
    clearance_m: float = 0.3
    """The robot's centre stands at least this far from any drawn surface."""
    distinct_m: float = 1.0
    distinct_rad: float = math.radians(10.0)
    keep: int = 12
    margin: float = 0.08
    """The best is chosen only when it leads the next distinct hypothesis by this mean beam score."""
    choose_min_score: float = 0.5
    """... and scores at least this ..."""
    min_rays_to_choose: int = 60
    """... from at least this many beams (after thinning): a handful of beams fits too many places."""
    min_score: float = 0.25
    """A best hypothesis scoring less: nothing fits."""
    sparse_points: int = 48
    """Up to this many coarse points are correlated by shifted sums, more by FFT."""
    resolve_m: float = 0.25
    resolve_rad: float = math.radians(2.0)
    """Local maxima farther apart than this are different answers, even within ``distinct_m``."""
    cpu_budget_s: float = 3.0
    """CPU seconds a search may take; past it, it answers with what it has and says so."""
    coarse_budget_share: float = 0.6
    """The share of the budget the coarse stage may take (the fine stages cost under a second)."""
    partial_margin: float = 0.2
    """The lead a search cut short by the budget needs to choose."""
    hit_margin: float = 0.02
    """The chosen pose's lead, without the through penalty, over every other hypothesis: a map with an
    object drawn that is not there (or a wall drawn where it does not stand) penalises the true pose's
    beams, and the hall's mirror image of the true pose, free of that, scores better."""
    heading_chunk: int = 16
    """Headings correlated per FFT batch (the budget is checked between batches)."""

    def validate(self) -> None:
        for name in ("cell_m", "coarse_cell_m", "coarse_sigma_m", "coarse_max_range_m", "sigma_m"):
            if getattr(self, name) <= 0:
                raise ValueError(f"global initialisation: {name} must be positive")
        if self.coarse_cell_m < self.cell_m:
            raise ValueError("global initialisation: coarse_cell_m must not be finer than cell_m")
        if self.keep < 1 or self.candidates < 1 or self.coarse_points < 3 or self.fine_points < 3:
            raise ValueError("global initialisation: keep, candidates and point counts must be positive")
        for name, ok in (
            ("cpu_budget_s", self.cpu_budget_s > 0),
            ("coarse_budget_share", 0 < self.coarse_budget_share <= 1),
            ("heading_chunk", self.heading_chunk >= 1),
        ):
            if not ok:
                raise ValueError(f"global initialisation: {name} out of range: {getattr(self, name)}")


@dataclass(frozen=True)
class Hypothesis:
    x_m: float
    y_m: float
    yaw_rad: float
    score: float
    """Mean beam score in [-through_penalty, 1]."""
    hit_score: float = math.nan
    """The same without the penalty for beams through drawn surfaces, in [0, 1]."""


@dataclass(frozen=True)
class GlobalResult:
    hypotheses: tuple[Hypothesis, ...]
    """Distinct poses, best first."""
    chosen: Hypothesis | None
    """The best, when it is clearly better than the next; None when ambiguous or nothing fits."""
    reason: str
    cpu_s: float
    budget_hit: bool = False
    """The search ran out of its CPU budget and answered with what it had."""

    @property
    def ambiguous(self) -> bool:
        return self.chosen is None and len(self.hypotheses) > 1


@dataclass(frozen=True)
class Rays:
    """Beams of one or more scans: origins and ends in the frame of the robot at the first scan
    (``origin_m``, ``end_m``), and in the frame of their own scan (``local_*``), which ``scan`` numbers;
    ``rel`` (scans, 3) is each scan's odometry pose in the first one's frame."""

    origin_m: np.ndarray
    end_m: np.ndarray
    local_origin_m: np.ndarray
    local_end_m: np.ndarray
    scan: np.ndarray
    rel: np.ndarray

    def __len__(self) -> int:
        return int(self.end_m.shape[0])

    @staticmethod
    def from_beams(scans: Sequence[Beams], odom: Sequence[np.ndarray] | None = None) -> Rays:
        """Scans (robot frame at each scan) and the odometry pose (x, y, yaw) at each, if more than one."""
        if not scans:
            raise ValueError("global initialisation: no scans given")
        if len(scans) > 1 and (odom is None or len(odom) != len(scans)):
            raise ValueError(f"global initialisation: {len(scans)} scans need as many odometry poses")
        rel = relative_poses(np.asarray(odom[0]), np.asarray(odom)) if odom else np.zeros((1, 3))
        local_o = np.concatenate([b.origin_m for b in scans]).reshape(-1, 2)
        local_e = np.concatenate([b.points() for b in scans]).reshape(-1, 2)
        scan = np.concatenate([np.full(len(b), k) for k, b in enumerate(scans)]).astype(int)
        return Rays(_move(rel[scan], local_o), _move(rel[scan], local_e), local_o, local_e, scan, rel)

    @property
    def scans(self) -> int:
        return int(self.rel.shape[0])

    def subset(self, n: int, voxel_m: float = 0.0) -> Rays:
        """At most ``n`` rays, one per ``voxel_m`` square of end points (a near wall gets no more say
        than a far pillar for being hit by more beams), then evenly by beam."""
        idx = np.arange(len(self))
        if voxel_m > 0:
            _, first = np.unique(np.floor(self.end_m / voxel_m).astype(np.int64), axis=0, return_index=True)
            idx = np.sort(first)
        return self.take(idx[np.linspace(0, len(idx) - 1, min(n, len(idx))).astype(int)])

    def take(self, idx: np.ndarray) -> Rays:
        return Rays(
            self.origin_m[idx], self.end_m[idx], self.local_origin_m[idx], self.local_end_m[idx],
            self.scan[idx], self.rel,
        )  # fmt: skip


def _move(poses: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Each point (n, 2) moved by its own pose (n, 3)."""
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    return np.column_stack(
        [poses[:, 0] + c * pts[:, 0] - s * pts[:, 1], poses[:, 1] + s * pts[:, 0] + c * pts[:, 1]]
    )


def _compose(poses: np.ndarray, rel: np.ndarray) -> np.ndarray:
    """Poses (K, 3) composed with one relative pose (3,)."""
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    return np.column_stack(
        [poses[:, 0] + c * rel[0] - s * rel[1], poses[:, 1] + s * rel[0] + c * rel[1], poses[:, 2] + rel[2]]
    )


class Field:
    """Distance from every cell to the nearest drawn fixed wall or pillar surface.

    ``dist_m`` is indexed [ix, iy] from ``origin_m`` in cells of ``cell_m``; cells outside the raster
    count as far from everything.
    """

    def __init__(
        self, model: MapModel, cell_m: float = 0.1, margin_m: float = 1.0, movable: np.ndarray | None = None
    ) -> None:
        x0, y0, x1, y1 = model.bounds_m
        self.cell_m = cell_m
        self.origin_m = np.array([x0 - margin_m, y0 - margin_m])
        self.bounds_m = (x0, y0, x1, y1)
        shape = (math.ceil((x1 - x0 + 2 * margin_m) / cell_m), math.ceil((y1 - y0 + 2 * margin_m) / cell_m))
        self.shape = shape
        fixed = np.ones(len(model.walls), bool) if movable is None else ~np.asarray(movable, bool)
        if fixed.shape != (len(model.walls),):
            raise ValueError(
                f"global initialisation: movable has {fixed.size} rows, the map {len(model.walls)} walls"
            )
        # Movable (sliding) walls are left out: where the map draws one, the wall may stand metres away,
        # and matching it would pull the pose (a beam hitting it scores as clutter, passing it costs nothing).
        self.dist_m = self._edt(surface_points(model, 0.5 * cell_m, fixed), shape)
        self.far_m = float(self.dist_m.max())
        # one cell of "far" all round: a point off the raster is clipped onto it
        self._padded = np.pad(self.dist_m, 1, constant_values=np.float32(self.far_m))
        # how far from a drawn movable wall (far everywhere when there is none)
        movable_pts = surface_points(model, 0.5 * cell_m, ~fixed) if not fixed.all() else np.zeros((0, 2))
        self.movable_m = self._edt(movable_pts, shape) if len(movable_pts) else None

    def _edt(self, pts: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
        if not len(pts):
            raise ValueError("global initialisation: the map has no walls or pillars to match")
        free = np.ones(shape, bool)
        idx = self.index(pts)
        ok = self.inside(idx)
        free[idx[ok, 0], idx[ok, 1]] = False
        return ndimage.distance_transform_edt(free).astype(np.float32) * np.float32(self.cell_m)

    def index(self, pts_m: np.ndarray) -> np.ndarray:
        return np.floor((pts_m - self.origin_m) / self.cell_m).astype(np.int64)

    def inside(self, idx: np.ndarray) -> np.ndarray:
        return (
            (idx[..., 0] >= 0)
            & (idx[..., 1] >= 0)
            & (idx[..., 0] < self.shape[0])
            & (idx[..., 1] < self.shape[1])
        )

    def distance(self, pts_m: np.ndarray) -> np.ndarray:
        """Distance to the nearest drawn fixed surface for points (..., 2)."""
        q = (pts_m - (self.origin_m - self.cell_m)) / self.cell_m
        ix = np.clip(q[..., 0], 0, self.shape[0] + 1).astype(np.intp)
        iy = np.clip(q[..., 1], 0, self.shape[1] + 1).astype(np.intp)
        return self._padded[ix, iy]

    def near_movable(self, pts_m: np.ndarray, within_m: float) -> np.ndarray:
        """Whether points (..., 2) lie within ``within_m`` of a drawn movable wall."""
        if self.movable_m is None:
            return np.zeros(pts_m.shape[:-1], bool)
        idx = self.index(pts_m)
        ok = self.inside(idx)
        ix = np.clip(idx[..., 0], 0, self.shape[0] - 1)
        iy = np.clip(idx[..., 1], 0, self.shape[1] - 1)
        return ok & (self.movable_m[ix, iy] < within_m)


def movable_walls(world: WorldMap, model: MapModel) -> np.ndarray:
    """Per wall line of ``model`` (built from ``world``): whether it is a sliding wall, which moves."""
    return np.array([world.features[i].kind == FeatureKind.SLIDING for i in model.walls.feature], bool)


def surface_points(model: MapModel, step_m: float, walls: np.ndarray | None = None) -> np.ndarray:
    """Points every ``step_m`` along every wall line (or those ``walls`` selects) and pillar part."""
    rows = np.ones(len(model.walls), bool) if walls is None else walls
    chains = [np.array([a, b]) for a, b in zip(model.walls.p1_m[rows], model.walls.p2_m[rows], strict=True)]
    for pillar in model.pillars:
        chains += [np.asarray(part.chord_points(0.01)) for part in (*pillar.lines, *pillar.arcs)]
    out = []
    for chain in chains:
        for a, b in itertools.pairwise(chain):
            k = max(2, math.ceil(float(np.hypot(*(b - a))) / step_m) + 1)
            out.append(a + np.linspace(0.0, 1.0, k)[:, None] * (b - a))
    return np.concatenate(out) if out else np.zeros((0, 2))


def _map_directions(model: MapModel, bins: int) -> np.ndarray:
    """Histogram of drawn line directions (mod pi), weighted by length."""
    hist = np.zeros(bins)
    segs = [(model.walls.p1_m, model.walls.p2_m)]
    for pillar in model.pillars:
        if pillar.lines:
            segs.append(
                (np.array([ln.p1_m for ln in pillar.lines]), np.array([ln.p2_m for ln in pillar.lines]))
            )
    for p1, p2 in segs:
        d = p2 - p1
        ang = np.mod(np.arctan2(d[:, 1], d[:, 0]), math.pi)
        np.add.at(hist, (ang / math.pi * bins).astype(int) % bins, np.hypot(d[:, 0], d[:, 1]))
    return hist


def _scan_directions(end_m: np.ndarray, bins: int, max_gap_m: float = 0.5) -> np.ndarray:
    """Histogram of the directions (mod pi) between neighbouring scan points on straight runs."""
    d = end_m[2:] - end_m[:-2]
    step1, step2 = end_m[1:-1] - end_m[:-2], end_m[2:] - end_m[1:-1]
    n1, n2 = np.hypot(*step1.T), np.hypot(*step2.T)
    cross = np.abs(step1[:, 0] * step2[:, 1] - step1[:, 1] * step2[:, 0])
    straight = (n1 < max_gap_m) & (n2 < max_gap_m) & (n1 > 1e-3) & (n2 > 1e-3) & (cross < 0.05 * n1 * n2)
    ang = np.mod(np.arctan2(d[straight, 1], d[straight, 0]), math.pi)
    hist = np.zeros(bins)
    np.add.at(hist, (ang / math.pi * bins).astype(int) % bins, 1.0)
    return hist


class GlobalSearch:
    """Global initialisation against one map; the fields are built once, each search reuses them."""

    def __init__(
        self, model: MapModel, config: GlobalInitConfig | None = None, movable: np.ndarray | None = None
    ) -> None:
        """``movable``: per map wall line, whether it may have moved (a sliding wall): a beam may pass it."""
        self.config = config or GlobalInitConfig()
        self.config.validate()
        cfg = self.config
        self.model = model
        self.field = Field(model, cfg.cell_m, movable=movable)
        k = max(1, round(cfg.coarse_cell_m / cfg.cell_m))
        self._k = k
        nx, ny = (s // k for s in self.field.dist_m.shape)
        blocks = self.field.dist_m[: nx * k, : ny * k].reshape(nx, k, ny, k)
        near = blocks.min(axis=(1, 3))  # the closest any part of the coarse cell comes to a surface
        self._coarse_cell_m = k * cfg.cell_m
        self._coarse_like = np.exp(-0.5 * (near / cfg.coarse_sigma_m) ** 2).astype(np.float32)
        self._coarse_free = blocks.max(axis=(1, 3)) >= cfg.clearance_m
        self._bins = 180
        self._map_dirs = _map_directions(model, self._bins)
        self._like_fft: tuple[tuple[int, int], np.ndarray] | None = None  # (FFT shape, the field's rfft2)

    # --- the search
    def search(
        self,
        rays: Rays,
        region_m: tuple[float, float, float, float] | None = None,
    ) -> GlobalResult:
        """Hypotheses for the robot's pose at the first scan of ``rays``; ``region_m`` (x0, y0, x1, y1)."""
        c0 = time.process_time()
        cfg = self.config
        if len(rays) < 10:
            return GlobalResult((), None, f"only {len(rays)} valid beams: nothing to match", 0.0)
        headings = self._headings(rays)
        coarse_deadline = c0 + cfg.coarse_budget_share * cfg.cpu_budget_s
        poses, tried = self._coarse(rays, headings, region_m, coarse_deadline)
        if not len(poses):
            return GlobalResult((), None, "no free space to search in the region", time.process_time() - c0)
        fine = rays.subset(min(cfg.fine_points * rays.scans, cfg.max_fine_points), cfg.voxel_m)
        for i, level in enumerate(cfg.levels):  # coarse to fine: fewer points and fewer poses first
            last = i == len(cfg.levels) - 1
            if time.process_time() - c0 > cfg.cpu_budget_s:  # over budget: only the best few go on
                poses = poses[: cfg.per_scan_candidates]
            pts = fine.end_m if last else fine.subset(cfg.fine_points // (len(cfg.levels) - i)).end_m
            poses = self._refine(poses, pts, [level])
            if not last:
                order = np.argsort(-self.end_score(poses, pts, level[0]))
                poses = poses[order[: max(cfg.per_scan_candidates, len(poses) // 2)]]
        poses = self._in_free_space(poses, region_m)
        if rays.scans > 1:  # the best by the odometry's alignment of the scans go on to the per-scan fit
            poses = poses[np.argsort(-self.beam_score(poses, fine))[: cfg.per_scan_candidates]]
        poses, score, hit = self._per_scan(poses, fine)
        hyps = _distinct(poses, score, hit, cfg.distinct_m, cfg.distinct_rad, cfg.keep)
        hyps = self._with_rivals(hyps, poses, score, hit)
        partial = tried < len(headings)
        chosen, reason = self._choose(hyps, len(fine), cfg.partial_margin if partial else cfg.margin)
        cpu_s = time.process_time() - c0
        hit = partial or cpu_s > cfg.cpu_budget_s
        if hit:
            budget = f"hit the CPU budget of {cfg.cpu_budget_s:g} s"
            reason += f" ({budget}: {tried} of {len(headings)} headings searched)"
        return GlobalResult(tuple(hyps), chosen, reason, cpu_s, hit)

    def _with_rivals(
        self, hyps: list[Hypothesis], poses: np.ndarray, score: np.ndarray, hit: np.ndarray
    ) -> list[Hypothesis]:
        """The hypotheses with the best's two rivals added, if not among them, for the choice to weigh.

        The near rival: the best other pose within ``distinct_m`` (which ``_distinct`` hides) but more
        than ``resolve_m`` (or ``resolve_rad``) away: the best is then not known along that direction
        (a row of pillars seen side on, a long wall). The hit rival: the pose with the best score
        without the through penalty, more than ``resolve_m`` away: where the map draws something that is
        not there, the true pose's beams are penalised and it may fall out of the list.
        """
        cfg = self.config
        if not hyps:
            return hyps
        best = hyps[0]
        dist_m = np.hypot(poses[:, 0] - best.x_m, poses[:, 1] - best.y_m)
        turn = np.abs(wrap_angle(poses[:, 2] - best.yaw_rad))
        other = (dist_m > cfg.resolve_m) | (turn > cfg.resolve_rad)
        near = other & (dist_m < cfg.distinct_m) & (turn < cfg.distinct_rad)
        rivals: list[Hypothesis] = []
        for mask, key in ((near, score), (other, hit)):
            if not mask.any():
                continue
            i = np.flatnonzero(mask)[np.argmax(key[mask])]
            rival = Hypothesis(*(float(v) for v in poses[i]), float(score[i]), float(hit[i]))
            if all(math.dist((h.x_m, h.y_m), (rival.x_m, rival.y_m)) > cfg.resolve_m for h in hyps + rivals):
                rivals.append(rival)
        kept = hyps[: max(1, cfg.keep - len(rivals))]  # the rivals stay in the list: they stop a choice
        return sorted([*kept, *rivals], key=lambda h: -h.score)

    def _choose(self, hyps: list[Hypothesis], rays: int, margin: float) -> tuple[Hypothesis | None, str]:
        cfg = self.config
        if rays < cfg.min_rays_to_choose and hyps:
            return (
                None,
                f"ambiguous: only {rays} beams answered (at least {cfg.min_rays_to_choose} to choose)",
            )
        if not hyps or hyps[0].score < cfg.min_score:
            best = hyps[0].score if hyps else float("nan")
            return None, f"nothing fits: best score {best:.3f} < {cfg.min_score}"
        if len(hyps) > 1 and hyps[0].score - hyps[1].score < margin:
            close = sum(h.score > hyps[0].score - margin for h in hyps)
            return None, (
                f"ambiguous: {close} distinct poses within {margin:g} of the best score {hyps[0].score:.3f}"
            )
        rival_hit = max((h.hit_score for h in hyps[1:]), default=-math.inf)
        if hyps[0].hit_score - rival_hit < cfg.hit_margin:
            return None, (
                "ambiguous: without the penalty for beams through drawn surfaces (which an object drawn"
                f" but not there also earns) another pose explains the beams as well ({rival_hit:.3f}"
                f" against {hyps[0].hit_score:.3f})"
            )
        if hyps[0].score < cfg.choose_min_score:
            return None, f"ambiguous: the best explains the beams too little to choose ({hyps[0].score:.3f})"
        lead = hyps[0].score - hyps[1].score if len(hyps) > 1 else float("inf")
        return hyps[0], f"chosen: score {hyps[0].score:.3f}, {lead:.3f} ahead of the next"

    def _headings(self, rays: Rays) -> np.ndarray:
        """Candidate headings: peaks of the scan-to-map line-direction correlation, or the whole circle."""
        cfg = self.config
        full = np.arange(-math.pi, math.pi, cfg.coarse_heading_step_rad)
        scan = _scan_directions(rays.end_m, self._bins)
        if scan.sum() < 20:
            return full
        kernel = np.array([0.25, 0.5, 1.0, 0.5, 0.25])
        smooth = lambda h: np.convolve(np.concatenate([h[-2:], h, h[:2]]), kernel, "valid")  # noqa: E731
        s, m = smooth(scan), smooth(self._map_dirs)
        # corr[j]: the map's directions against the scan's turned by j bins (heading = j bins, mod pi)
        corr = np.array([np.dot(np.roll(s, j), m) for j in range(self._bins)])
        if corr.max() <= 0 or corr.max() < 2.0 * corr.mean():
            return full
        peaks = [
            j
            for j in np.argsort(-corr)
            if corr[j] >= corr[j - 1]
            and corr[j] >= corr[(j + 1) % self._bins]
            and corr[j] >= 0.3 * corr.max()
        ][: cfg.heading_peaks]
        bin_rad = math.pi / self._bins
        offsets = np.arange(
            -cfg.heading_window_rad, cfg.heading_window_rad + 1e-9, cfg.coarse_heading_step_rad
        )
        out = [(j + 0.5) * bin_rad + turn + offsets for j in peaks for turn in (0.0, math.pi)]
        return np.unique(np.round(wrap_angle(np.concatenate(out)), 6))

    def _coarse(
        self,
        rays: Rays,
        headings: np.ndarray,
        region_m: tuple[float, float, float, float] | None,
        deadline_cpu_s: float = math.inf,
    ) -> tuple[np.ndarray, int]:
        """The best local maxima of the end-point correlation over translations, for every heading
        tried before the process CPU clock passes ``deadline_cpu_s`` (at least one batch); and how many
        headings were tried (interleaved, so that any number of them spreads over all)."""
        cfg = self.config
        cell = self._coarse_cell_m
        free = self._coarse_free & self._region_mask(region_m)
        near = np.hypot(*(rays.end_m - rays.origin_m).T) < cfg.coarse_max_range_m
        near_rays = rays.take(np.flatnonzero(near)) if near.sum() >= cfg.coarse_points // 2 else rays
        pts = near_rays.subset(cfg.coarse_points, cell).end_m
        pad = math.ceil(np.hypot(*pts.T).max() / cell) + 1
        order = _interleaved(len(headings))
        parts: dict[int, np.ndarray] = {}
        for start in range(0, len(order), cfg.heading_chunk):
            if parts and time.process_time() > deadline_cpu_s:
                break
            chunk = order[start : start + cfg.heading_chunk]
            kernels = np.zeros((len(chunk), 2 * pad + 1, 2 * pad + 1), np.float32)
            for h, yaw in enumerate(headings[chunk]):
                c, s = math.cos(yaw), math.sin(yaw)
                q = np.round((pts @ np.array([[c, s], [-s, c]])) / cell).astype(int) + pad
                np.add.at(kernels[h], (q[:, 0], q[:, 1]), 1.0)
            parts.update(zip(chunk.tolist(), self._correlate(kernels, pad), strict=True))
        tried = np.array(sorted(parts))
        headings = headings[tried]  # in order again: the peak filter below looks at neighbouring headings
        score = np.stack([parts[int(h)] for h in tried]) / len(pts)
        score = np.where(free[None], score, -np.inf)
        peak = score == ndimage.maximum_filter(
            score, size=3, mode=("nearest", "constant", "constant"), cval=-np.inf
        )
        peak &= np.isfinite(score)
        idx = np.argwhere(peak)
        if not len(idx):
            return np.zeros((0, 3)), len(tried)
        best = idx[np.argsort(-score[peak])[: cfg.candidates]]
        xy = self.field.origin_m + (best[:, 1:] + 0.5) * cell
        return np.column_stack([xy, headings[best[:, 0]]]), len(tried)

    def _correlate(self, kernels: np.ndarray, pad: int) -> np.ndarray:
        """score[h, t] = sum_q K_h[q] L[t + q] for every heading h and coarse cell t."""
        like = self._coarse_like
        nx, ny = like.shape
        if np.count_nonzero(kernels[0]) > self.config.sparse_points:
            # a correlation is a convolution with the flipped kernel; the field's transform is made once
            shape = (sp_fft.next_fast_len(nx + 2 * pad, True), sp_fft.next_fast_len(ny + 2 * pad, True))
            if self._like_fft is None or self._like_fft[0] != shape:
                self._like_fft = (shape, sp_fft.rfft2(like, shape))
            full = sp_fft.irfft2(sp_fft.rfft2(kernels[:, ::-1, ::-1], shape) * self._like_fft[1], shape)
            return full[:, pad : pad + nx, pad : pad + ny]
        padded = np.zeros((nx + 2 * pad, ny + 2 * pad), np.float32)
        padded[pad : pad + nx, pad : pad + ny] = like
        out = np.zeros((len(kernels), nx, ny), np.float32)
        for h, kernel in enumerate(kernels):
            for qx, qy in np.argwhere(kernel):
                out[h] += kernel[qx, qy] * padded[qx : qx + nx, qy : qy + ny]
        return out

    def _region_mask(self, region_m: tuple[float, float, float, float] | None) -> np.ndarray:
        nx, ny = self._coarse_free.shape
        centres_x = self.field.origin_m[0] + (np.arange(nx) + 0.5) * self._coarse_cell_m
        centres_y = self.field.origin_m[1] + (np.arange(ny) + 0.5) * self._coarse_cell_m
        x0, y0, x1, y1 = region_m if region_m is not None else self.field.bounds_m
        if x1 <= x0 or y1 <= y0:
            raise ValueError(f"global initialisation: region {region_m} is empty (want x0 < x1, y0 < y1)")
        return ((centres_x >= x0) & (centres_x <= x1))[:, None] & ((centres_y >= y0) & (centres_y <= y1))[
            None
        ]

    def _in_free_space(
        self, poses: np.ndarray, region_m: tuple[float, float, float, float] | None
    ) -> np.ndarray:
        x0, y0, x1, y1 = region_m if region_m is not None else self.field.bounds_m
        ok = self.field.distance(poses[:, :2]) >= self.config.clearance_m
        ok &= (poses[:, 0] >= x0) & (poses[:, 0] <= x1) & (poses[:, 1] >= y0) & (poses[:, 1] <= y1)
        return poses[ok]

    # --- scores
    def end_score(self, poses: np.ndarray, pts_r: np.ndarray, sigma_m: float) -> np.ndarray:
        """Mean bounded end-point likelihood of the points ``pts_r`` (robot frame) from each pose (K, 3)."""
        d = self.field.distance(_transform(poses, pts_r))
        return np.exp(-0.5 * (d / sigma_m) ** 2).mean(axis=1)

    def beam_score(self, poses: np.ndarray, rays: Rays) -> np.ndarray:
        """Mean beam score: up to 1 for an end on a drawn surface, 0 in free space, -penalty through one."""
        hit, through = self.beam_parts(poses, rays)
        return hit - self.config.through_penalty * through

    def beam_parts(self, poses: np.ndarray, rays: Rays) -> tuple[np.ndarray, np.ndarray]:
        """Per pose: the mean end score (up to 1 on a drawn surface), the fraction of beams through one."""
        cfg = self.config
        origin, end = _transform(poses, rays.origin_m), _transform(poses, rays.end_m)
        hit = np.exp(-0.5 * (self.field.distance(end) / cfg.sigma_m) ** 2)
        # a sliding wall stands somewhere near where it is drawn: a beam ending there is half explained
        hit = np.maximum(hit, cfg.movable_score * self.field.near_movable(end, cfg.movable_within_m))
        through = self._passes_surface(origin, end)
        return hit.mean(axis=1), through.mean(axis=1)

    def _passes_surface(self, origin: np.ndarray, end: np.ndarray, max_steps: int = 96) -> np.ndarray:
        """Whether a drawn surface lies on each ray more than ``through_tol_m`` before its end."""
        shape = end.shape[:-1]
        origin, end = origin.reshape(-1, 2), end.reshape(-1, 2)
        cell = self.field.cell_m
        d = end - origin
        length = np.hypot(d[..., 0], d[..., 1])
        u = d / np.maximum(length, 1e-9)[..., None]
        stop = length - self.config.through_tol_m
        t = np.full(length.shape, 2.0 * cell)  # leave the robot's own cell
        hit = np.zeros(length.shape, bool)
        active = t < stop
        for _ in range(max_steps):
            if not active.any():
                break
            p = origin[active] + t[active][:, None] * u[active]
            dist = self.field.distance(p)
            on = dist < cell
            sub = np.flatnonzero(active)
            hit[sub[on]] = True
            t[sub] += np.maximum(dist - cell, 0.5 * cell)
            active[sub[on]] = False
            active &= t < stop
        return hit.reshape(shape)

    def _per_scan(self, poses: np.ndarray, rays: Rays) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Each scan's pose refined on its own from the hypothesis and the odometry (which is not exact
        in a turn), then the mean beam score over all of them; the first scan's poses, the scores and
        the scores without the through penalty."""
        if rays.scans == 1:
            hit, through = self.beam_parts(poses, rays)
            return poses, hit - self.config.through_penalty * through, hit
        total, hits, first = np.zeros(len(poses)), np.zeros(len(poses)), poses
        for k in range(rays.scans):
            own = rays.take(np.flatnonzero(rays.scan == k))
            if not len(own):
                continue
            pk = self._refine(_compose(poses, rays.rel[k]), own.local_end_m, self.config.levels[1:])
            local = Rays(
                own.local_origin_m, own.local_end_m, own.local_origin_m, own.local_end_m, own.scan, rays.rel
            )
            hit, through = self.beam_parts(pk, local)
            total += (hit - self.config.through_penalty * through) * len(own)
            hits += hit * len(own)
            if k == 0:
                first = pk
        return first, total / len(rays), hits / len(rays)

    def _refine(
        self, poses: np.ndarray, pts_r: np.ndarray, levels: Sequence[tuple[float, float, float]]
    ) -> np.ndarray:
        """Hill-climb every pose over its 3 x 3 x 3 neighbourhood, level by level."""
        grid = np.stack(np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1], indexing="ij"), -1).reshape(-1, 3)
        for sigma, step_m, step_rad in levels:
            moves = grid * np.array([step_m, step_m, step_rad])
            for _ in range(4):
                cand = (poses[:, None, :] + moves[None]).reshape(-1, 3)
                score = self.end_score(cand, pts_r, sigma).reshape(len(poses), len(moves))
                best = score.argmax(axis=1)
                poses = cand.reshape(len(poses), len(moves), 3)[np.arange(len(poses)), best]
                if (best == len(moves) // 2).all():
                    break
        poses = poses.copy()
        poses[:, 2] = wrap_angle(poses[:, 2])
        return poses


def _interleaved(n: int) -> np.ndarray:
    """0 .. n-1 in bit-reversed order: every prefix is spread evenly over the whole range."""
    bits = max(1, (n - 1).bit_length())
    keys = [int(f"{i:0{bits}b}"[::-1], 2) for i in range(n)]
    return np.argsort(keys, kind="stable")


def _transform(poses: np.ndarray, pts_r: np.ndarray) -> np.ndarray:
    """Points (N, 2) in the robot frame to the map frame from each pose (K, 3): (K, N, 2)."""
    c, s = np.cos(poses[:, 2])[:, None], np.sin(poses[:, 2])[:, None]
    x = poses[:, 0:1] + c * pts_r[None, :, 0] - s * pts_r[None, :, 1]
    y = poses[:, 1:2] + s * pts_r[None, :, 0] + c * pts_r[None, :, 1]
    return np.stack([x, y], axis=-1)


def _distinct(
    poses: np.ndarray, score: np.ndarray, hit: np.ndarray, distinct_m: float, distinct_rad: float, keep: int
) -> list[Hypothesis]:
    """The best ``keep`` poses, best first, none within ``distinct_m`` and ``distinct_rad`` of a better."""
    out: list[int] = []
    for i in np.argsort(-score):
        near = any(
            math.dist(poses[i, :2], poses[j, :2]) < distinct_m
            and abs(float(wrap_angle(poses[i, 2] - poses[j, 2]))) < distinct_rad
            for j in out
        )
        if not near:
            out.append(int(i))
        if len(out) == keep:
            break
    return [
        Hypothesis(float(p[0]), float(p[1]), float(p[2]), float(score[i]), float(hit[i]))
        for i, p in zip(out, poses[out], strict=True)
    ]


# ------------------------------------------------------------------------- the estimator's request
START_COV = np.diag([0.25, 0.25, 0.03])
"""The estimator starts from a chosen hypothesis as from an operator's click: 0.5 m, 10 deg."""


def wants_global(msg: InitialPose, cov: np.ndarray, variance_m2: float) -> bool:
    """An initial-pose request asks for global initialisation: its flag, or a position looser than that."""
    return bool(msg.global_search) or float(cov[0, 0] + cov[1, 1]) > 2 * variance_m2


class GlobalRequest:
    """One global initialisation in progress: the next ``scans`` scans (the robot standing still, or
    turning in place) are searched; then the answer for the operator, and the start pose if chosen."""

    def __init__(self, search: GlobalSearch, msg: InitialPose, robot: str, scans: int = 1) -> None:
        if len(msg.region_m) not in (0, 4):
            raise ValueError(f"initial_pose region_m: want x0, y0, x1, y1, got {len(msg.region_m)} values")
        self.search = search
        self.robot = robot
        self.region = tuple(float(v) for v in msg.region_m) if len(msg.region_m) == 4 else None
        if self.region and not (self.region[0] < self.region[2] and self.region[1] < self.region[3]):
            raise ValueError(f"initial_pose region_m: {list(self.region)} is empty (want x0 < x1, y0 < y1)")
        self.scans = scans
        self._beams: list[Beams] = []
        self._odom: list[np.ndarray] = []

    def add(
        self, scan: LaserScan, odom: OdomTrack, mount: Mount
    ) -> tuple[GlobalInitResult, InitialPose | None] | None:
        stamp = int(scan.header.stamp_ns)
        self._beams.append(scan_beams(scan, mount, odom, True))
        self._odom.append(odom.at(np.array([stamp]))[0])
        if len(self._beams) < self.scans:
            return None
        result = self.search.search(Rays.from_beams(self._beams, self._odom), self.region)  # type: ignore[arg-type]
        out = GlobalInitResult(
            header=Header(stamp_ns=stamp, frame_id="map", robot=self.robot),
            chosen=0 if result.chosen is not None else -1,
            ambiguous=result.ambiguous,
            reason=result.reason,
            cpu_s=result.cpu_s,
        )
        for h in result.hypotheses:
            out.hypotheses.add(x_m=h.x_m, y_m=h.y_m, yaw_rad=h.yaw_rad, score=h.score)
        if result.chosen is None:
            return out, None
        # the pose at the first scan, moved by the odometry since (standing still: nothing)
        c = result.chosen
        moved = _compose(
            np.array([[c.x_m, c.y_m, c.yaw_rad]]), relative_poses(self._odom[0], self._odom[-1][None])[0]
        )
        start = InitialPose(
            header=Header(stamp_ns=stamp, frame_id="map", robot=self.robot),
            x_m=float(moved[0, 0]),
            y_m=float(moved[0, 1]),
            yaw_rad=float(moved[0, 2]),
        )
        start.covariance.extend(START_COV.ravel().tolist())
        return out, start


def failed_result(robot: str, msg: InitialPose, reason: str) -> GlobalInitResult:
    """The answer to a request that could not be searched (a bad region, a map without walls)."""
    return GlobalInitResult(
        header=Header(stamp_ns=int(msg.header.stamp_ns), frame_id="map", robot=robot),
        chosen=-1,
        reason=reason,
    )
