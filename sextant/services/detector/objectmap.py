"""The seed's object probability map (002 §4.2.2) redone so that it fits: tiled, sparse, analytic.

Instead of drawing a circle per measurement and Gaussian-blurring the whole map, each measurement adds
its *ring log-likelihood ratio* ``log(N(rssi; a - 10 n log10 d, sigma) + outlier) - log(outlier)`` to
the cells within ``max_range_m`` of the receiver, computed in closed form from the cell's distance;
cells out of range keep the outlier level, so nothing far away is touched. Cells live in square tiles
allocated only near receiver positions, per floor; a new tile is filled by replaying the pooled
history, and when the byte budget is reached the least likely tile is dropped (and stays excluded).
Measurements are buffered in batches; each batch becomes jobs of one tile and a few receivers each,
and every ``add`` runs ``jobs_per_update`` of them, so the work per measurement is bounded (``flush``
runs the rest before the map is read).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from sextant.services.detector.lateration import LN10, SOFT_DISTANCE_M, ChunkStore
from sextant.services.detector.pathloss import PathLossModel

TileKey = tuple[int, int, int]  # floor, tile column, tile row
Job = tuple[TileKey, np.ndarray, np.ndarray, np.ndarray]  # tile, receivers xy, RSSI, count


@dataclass(frozen=True)
class ObjectMapConfig:
    cell_m: float = 0.5
    tile_cells: int = 32
    max_range_m: float = 40.0
    budget_bytes: int = 10_000_000
    """Per floor and transmitter: the issue's bound (the seed needed 800 MB per 200 x 200 m floor)."""
    outlier_density: float = 0.05
    """Mixture floor of the ring likelihood: one reflection cannot veto a cell."""
    measurement_weight: float = 0.3
    """Measurements close together are correlated (shadowing): each counts for this much."""
    batch: int = 64
    receivers_per_job: int = 64
    """A job is one tile and at most this many receivers: tile_cells² x this bounds one job's work."""
    jobs_per_update: int = 1
    """Jobs run per ``add``; the jobs of a batch must take fewer adds than the batch has measurements."""

    def __post_init__(self) -> None:
        if self.cell_m <= 0.0 or self.tile_cells < 4 or self.max_range_m <= 0.0:
            raise ValueError("cell_m, max_range_m must be positive and tile_cells >= 4")
        if min(self.batch, self.jobs_per_update, self.receivers_per_job) < 1:
            raise ValueError("batch, jobs_per_update and receivers_per_job must be >= 1")
        if self.budget_bytes < self.tile_bytes:
            raise ValueError(f"budget_bytes {self.budget_bytes} is smaller than one tile")

    @property
    def tile_m(self) -> float:
        return self.cell_m * self.tile_cells

    @property
    def tile_bytes(self) -> int:
        return self.tile_cells * self.tile_cells * 4


@dataclass(frozen=True)
class Peak:
    position_m: np.ndarray  # x, y
    floor: int
    log_likelihood: float
    mass: float
    """Share of the map's probability within 2.5 m of the peak."""


class ObjectMap:
    """Log-likelihood of a transmitter's position, per floor, in float32 tiles."""

    def __init__(self, model: PathLossModel, config: ObjectMapConfig | None = None) -> None:
        self.model = model
        self.config = config or ObjectMapConfig()
        self.tiles: dict[TileKey, np.ndarray] = {}
        self.excluded: set[TileKey] = set()
        self._history = ChunkStore(self.config.cell_m)
        self._pending: list[tuple[float, float, int, float]] = []
        self._jobs: deque[Job] = deque()
        self._open: dict[TileKey, int] = {}
        """Jobs still queued per tile: such a tile is not complete, so it is not evicted yet."""
        n = self.config.tile_cells
        ix, iy = np.meshgrid(np.arange(n), np.arange(n))
        self._offsets = np.column_stack([ix.ravel(), iy.ravel()]).astype(float) * self.config.cell_m
        self._offsets += 0.5 * self.config.cell_m
        self._offsets32 = self._offsets.astype(np.float32)

    def add(self, position_m: np.ndarray, floor: int, rssi_dbm: float) -> None:
        self._pending.append((float(position_m[0]), float(position_m[1]), int(floor), float(rssi_dbm)))
        if len(self._pending) >= self.config.batch:
            self._queue_pending()
        self._run_jobs(self.config.jobs_per_update)

    def flush(self) -> None:
        """Apply everything measured so far (before reading the map)."""
        self._queue_pending()
        self._run_jobs(len(self._jobs))

    def _queue_pending(self) -> None:
        if not self._pending:
            return
        batch = np.array(self._pending, float)
        self._pending.clear()
        for floor in np.unique(batch[:, 2]).astype(int):
            self._queue_floor(batch[batch[:, 2] == floor], int(floor))

    def _queue_floor(self, batch: np.ndarray, floor: int) -> None:
        for key in self._tiles_near(batch[:, :2], floor):
            if key not in self.tiles:
                self._create(key)
            self._push((key, batch[:, :2], batch[:, 3], np.ones(len(batch))))
        for x, y, _, rssi in batch:
            self._history.add(np.array([x, y, 0.0]), floor, rssi, 0.0)
        self._enforce_budget()

    def _push(self, job: Job) -> None:
        key, xy, rssi, count = job
        step = self.config.receivers_per_job
        for start in range(0, len(rssi), step):
            part = slice(start, start + step)
            self._jobs.append((key, xy[part], rssi[part], count[part]))
            self._open[key] = self._open.get(key, 0) + 1

    def _run_jobs(self, count: int) -> None:
        for _ in range(min(count, len(self._jobs))):
            key, xy, rssi, weight = self._jobs.popleft()
            self._open[key] -= 1
            if not self._open[key]:
                del self._open[key]
            if key in self.tiles:  # else evicted meanwhile
                self.tiles[key] += self._ring(key, xy, rssi, weight)

    def _tiles_near(self, xy: np.ndarray, floor: int) -> list[TileKey]:
        t, r = self.config.tile_m, self.config.max_range_m
        lo = np.floor((xy.min(axis=0) - r) / t).astype(int)
        hi = np.floor((xy.max(axis=0) + r) / t).astype(int)
        keys = []
        for tx in range(lo[0], hi[0] + 1):
            for ty in range(lo[1], hi[1] + 1):
                # Nearest point of the tile to any receiver within range?
                near = np.clip(xy, [tx * t, ty * t], [(tx + 1) * t, (ty + 1) * t])
                if np.min(np.linalg.norm(near - xy, axis=1)) <= r and (floor, tx, ty) not in self.excluded:
                    keys.append((floor, tx, ty))
        return keys

    def _ring(self, key: TileKey, xy: np.ndarray, rssi: np.ndarray, count: np.ndarray) -> np.ndarray:
        """Σ over receivers of weight · (log(N(rssi; model(d), sigma) + outlier) - log(outlier)) for each
        cell of a tile; a receiver out of range of a cell adds nothing."""
        t, r = self.config.tile_m, self.config.max_range_m
        origin = np.array([key[1], key[2]], float) * t
        nearest = np.clip(xy, origin, origin + t)
        near = np.linalg.norm(nearest - xy, axis=1) <= r
        out = np.zeros(self._offsets.shape[0], np.float32)
        if not near.any():
            return out
        # float32 relative to the tile's corner, and z as c1 + c2 ln d²: the costly part of every update.
        rel = (xy[near] - origin).astype(np.float32)
        rssi = rssi[near]
        sigma = self.model.sigma_of_db(rssi)
        c1 = ((rssi - self.model.rssi_at_1m_dbm) / sigma).astype(np.float32)
        c2 = (5.0 * self.model.exponent / LN10 / sigma).astype(np.float32)
        weight = (self.config.measurement_weight * count[near]).astype(np.float32)
        cx, cy = self._offsets32[:, 0:1], self._offsets32[:, 1:2]
        d2 = (cx - rel[:, 0]) ** 2 + (cy - rel[:, 1]) ** 2 + np.float32(SOFT_DISTANCE_M**2)
        z = c1 + c2 * np.log(d2)
        ratio = np.log1p(np.exp(np.float32(-0.5) * z * z) * np.float32(1.0 / self.config.outlier_density))
        ratio[d2 > np.float32(r * r)] = 0.0
        return ratio @ weight

    def _create(self, key: TileKey) -> None:
        """A new tile, and jobs that replay the history within range of it (``batch`` receivers each)."""
        self.tiles[key] = np.zeros(self.config.tile_cells**2, np.float32)
        n = self._history.size
        if not n:
            return
        q, rssi, count = self._history.view()
        t, r = self.config.tile_m, self.config.max_range_m
        origin = np.array([key[1], key[2]], float) * t
        nearest = np.clip(q[:, :2], origin, origin + t)
        mine = (self._history.floor[:n] == key[0]) & (np.linalg.norm(nearest - q[:, :2], axis=1) <= r)
        if mine.any():
            self._push((key, q[mine, :2], rssi[mine], count[mine]))

    def _enforce_budget(self) -> None:
        per_floor: dict[int, list[TileKey]] = {}
        for key in self.tiles:
            per_floor.setdefault(key[0], []).append(key)
        limit = self.config.budget_bytes // self.config.tile_bytes
        for keys in per_floor.values():
            if len(keys) <= limit:
                continue
            # Complete tiles first: one still being filled only looks unlikely.
            by_best = sorted(keys, key=lambda k: (k in self._open, float(self.tiles[k].max())))
            for key in by_best[: len(keys) - limit]:
                del self.tiles[key]
                self.excluded.add(key)

    @property
    def nbytes(self) -> int:
        return sum(t.nbytes for t in self.tiles.values())

    def peaks(self, count: int = 2, separation_m: float = 3.0) -> list[Peak]:
        """The most likely places, at least ``separation_m`` apart, with their probability mass."""
        self.flush()
        if not self.tiles:
            return []
        keys = list(self.tiles)
        stack = np.stack([self.tiles[k] for k in keys])
        top = float(stack.max())
        prob = np.exp(stack.astype(float) - top)
        total = float(prob.sum())
        centres = np.stack([self._offsets + np.array(k[1:], float) * self.config.tile_m for k in keys])
        floors = np.array([k[0] for k in keys])
        order = np.argsort(stack, axis=None)[::-1]
        out: list[Peak] = []
        for flat in order[:20000]:
            ti, ci = divmod(int(flat), stack.shape[1])
            xy = centres[ti, ci]
            if any(p.floor == floors[ti] and np.linalg.norm(p.position_m - xy) < separation_m for p in out):
                continue
            near = (floors == floors[ti])[:, None] & (np.linalg.norm(centres - xy, axis=2) < 2.5)
            out.append(
                Peak(xy.copy(), int(floors[ti]), float(stack[ti, ci]), float(prob[near].sum() / total))
            )
            if len(out) == count:
                break
        return out

    def grid(self, floor: int) -> tuple[np.ndarray, np.ndarray, float]:
        """The floor's log-likelihood as one dense array (rows = y) for a heat map, its origin, cell size."""
        self.flush()
        keys = [k for k in self.tiles if k[0] == floor]
        n, t = self.config.tile_cells, self.config.tile_m
        if not keys:
            return np.zeros((0, 0), np.float32), np.zeros(2), self.config.cell_m
        cols = np.array([k[1] for k in keys])
        rows = np.array([k[2] for k in keys])
        out = np.full(((rows.ptp() + 1) * n, (cols.ptp() + 1) * n), np.nan, np.float32)
        for k in keys:
            r0, c0 = (k[2] - rows.min()) * n, (k[1] - cols.min()) * n
            out[r0 : r0 + n, c0 : c0 + n] = self.tiles[k].reshape(n, n)
        return out, np.array([cols.min() * t, rows.min() * t]), self.config.cell_m
