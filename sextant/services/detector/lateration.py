"""Multilateration of a transmitter from RSSI measured at known receiver positions.

Two estimators on the same chunked data:

* :class:`ThesisLaterator` — the seed's baseline (002 §4.2.3–4.2.4, eq. 9–13): RSSI to distance with
  eq. 7, 10 cm chunks averaging distance, linear least squares against the first chunk, rows weighted by
  ``sqrt(c) / r``. Kept as it was, including its failure in straight hallways.
* :class:`RobustLaterator` — Sextant's: nonlinear least squares on the signal model itself
  (``rssi = a - 10 n log10 d``) over position and exponent, a Huber kernel against reflections and
  blocked paths, priors on ``n`` and height, a loss per map wall and per floor slab between the
  storeys the track was heard from (:class:`Storeys`), the covariance from the information matrix, and an
  incremental update (a chunk's statistics change, then a couple of Gauss-Newton steps warm-started from
  the last solution) so every measurement updates the estimate. It detects degenerate geometry
  (receiver positions on a line) and then reports the two mirror solutions instead of a false point.
  A periodic multi-start guards against a wrong basin; it is a job spread over updates (one start,
  and with a map a bounded amount of wall counting, per update), so no update pays for all of it.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Generator, Iterator
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from sextant.services.detector.pathloss import PathLossModel
from sextant.services.detector.walls import WallMap, distinct

LN10 = math.log(10.0)
SOFT_DISTANCE_M = 0.3  # d = sqrt(|p - q|² + SOFT²): no singularity on top of a measurement
N_PARAMS = 6  # x, y, z, n, o (RSSI offset from the model's a: transmit power, a shut door), w (dB/wall)
MAX_STEP_M = 3.0  # a windowed Newton step moves the position at most this far
EXPONENT_RANGE = (1.5, 6.0)
OFFSET_MAX_DB = 3.0  # reflections and a louder handset than ``a`` add a little; walls take a lot
WALL_LOSS_RANGE_DB = (3.0, 20.0)
"""A wall on the map costs at least this much (plasterboard at 2.4 GHz, ~3 dB; block and concrete more).
Free walls let a far phone explain weak readings by distance alone: on tuning room seeds 15-74 the
estimate went behind the room, in the quadrant no route saw, with the wall loss at 0 (4 misses of 60)."""
CROSSING_REUSE_M = 0.25  # a chunk's wall count is recounted once the estimate moved this far
RESEED_MARGIN = 2.0  # Huber cost units a multi-start must win by to replace the current solution
REFINE_ITERATIONS = 10  # Gauss-Newton steps per start of the full restart (``refine``)
REFINE_SCAN_M = 2.0  # grid of the full restart's coarse cost scan
REFINE_MARGIN_M = 8.0  # the scan reaches this far beyond the receivers
REFINE_STARTS = 4  # distinct best scan points polished (at least 4 m apart)
HEIGHT_SPAN_M = 12.0  # the height profile looks this far above the lowest receiver
HEIGHT_STEP_M = 1.0
PROFILE_ITERATIONS = 6  # Gauss-Newton steps per start of a fixed-height fit
HEIGHT_DELTA_COST = 2.0  # heights within this much Huber cost (2 sigma, one parameter) fit as well
HEIGHT_DECIDED_M = 4.0  # a range no wider than this: the data place the height
HEIGHT_OFF_STOREY_M = 1.5  # a range starting this far above the storey's receivers moves the phone off it
HEIGHT_OTHER_CHUNKS = 10
"""Chunks measured at other heights (another storey) needed before a range lifted off the storey is
adopted: a few far scans from a mezzanine, ruled by reflections, otherwise decide a confident wrong
height (tuning seed 6, session 7: 9 scans from 24-30 m put a phone 7.5 m up at 2.4-3.9 m, sigma
0.8 m). 20 left the right lifted range of the phone 7.5 m up open on tuning urban seeds 7 (19 deck
chunks) and 10, both scored with 10; receivers at one height (every small scenario) have none, so
for them any value is the same."""


@dataclass(frozen=True)
class LaterationConfig:
    chunk_m: float = 0.5
    """Receiver positions are pooled into cubes this big; RSSI averaged per chunk."""
    huber_k: float = 1.5
    """Huber threshold in sigmas of a chunk residual."""
    estimate_exponent: bool = True
    exponent_prior_sigma: float = 0.6
    height_prior_sigma_m: float = 1.5
    estimate_offset: bool = True
    """Fit an RSSI offset to ``a``: walls between every receiver and a phone in a closed room attenuate
    all of its measurements alike, which a fixed ``a`` mistakes for distance."""
    offset_prior_sigma_db: float = 8.0
    wall_loss_prior_db: float = 6.0
    """Loss per map wall crossed (multi-wall model), estimated from the data about this prior."""
    wall_loss_prior_sigma_db: float = 3.0
    line_spread_m: float = 0.8
    """Receiver positions whose spread across their main axis is below this are on a line."""
    min_extent_m: float = 1.0
    """Receiver positions spanning less than this cannot locate anything."""
    iterations_per_update: int = 2
    reseed_every: int = 32
    window_chunks: int = 256
    """Chunks relinearised per update (round-robin) once there are more; caps the work per update."""
    reseed_chunks: int = 256
    reseed_work_per_update: int = 12_000
    """With a map, the multi-start counts walls for every candidate against every chunk of its
    subsample; per update it does at most one start, and once the data outgrew the subsample
    (``reseed_chunks``) no more counting than this (in ``WallMap.work`` units, about 0.1 ms per
    thousand) once a count was done: this bounds the update's time on a big data set. Smaller
    tracks keep one whole start per update (their multi-start must keep pace with a short route)."""
    """The multi-start runs on at most this many chunks (evenly spread over the data)."""
    max_chunk_weight: float = 8.0
    """Weight of a chunk is sqrt(count) (the seed's diminishing returns), capped here."""
    slab_loss_db: float = 15.0
    """Loss of a floor slab between a receiver and the phone (ITU-R P.1238, offices: 15 dB for one
    floor). A track heard from several storeys knows their slabs: see :class:`Storeys`."""
    antenna_height_m: float = 0.4
    """The receiving antenna above the floor it drives on: a storey's slab lies this far below its
    receivers."""

    def validate(self) -> None:
        if self.chunk_m <= 0.0 or self.huber_k <= 0.0:
            raise ValueError("chunk_m and huber_k must be positive")
        sigmas = (self.exponent_prior_sigma, self.height_prior_sigma_m, self.offset_prior_sigma_db)
        if min(*sigmas, self.wall_loss_prior_sigma_db) <= 0.0:
            raise ValueError("prior sigmas must be positive")
        if min(self.iterations_per_update, self.reseed_every, self.reseed_work_per_update) < 1:
            raise ValueError("iterations_per_update, reseed_every, reseed_work_per_update must be >= 1")
        if self.window_chunks < 8 or self.reseed_chunks < 8:
            raise ValueError("window_chunks and reseed_chunks must be >= 8")
        if self.slab_loss_db < 0.0 or self.antenna_height_m < 0.0:
            raise ValueError("slab_loss_db and antenna_height_m must be >= 0")

    def __post_init__(self) -> None:
        self.validate()


@dataclass
class Estimate:
    """What a laterator believes now. ``alternatives`` holds mirror solutions of degenerate geometry."""

    position_m: np.ndarray
    covariance_m2: np.ndarray
    exponent: float
    floor: int
    measurements: int
    chunks: int
    offset_db: float = 0.0
    degenerate: str = ""
    alternatives: list[np.ndarray] = field(default_factory=list)
    note: str = ""
    height_range_m: tuple[float, float] | None = None
    """Heights the data fit about as well as the estimate's (the last full restart's profile)."""

    @property
    def horizontal_sigma_m(self) -> float:
        return float(math.sqrt(max(np.linalg.eigvalsh(self.covariance_m2[:2, :2]).max(), 0.0)))


class ChunkStore:
    """Per-chunk sums of measurements, in growable arrays (amortised O(1) per measurement)."""

    def __init__(self, chunk_m: float, capacity: int = 256) -> None:
        self.chunk_m = chunk_m
        self._index: dict[tuple[int, int, int, int], int] = {}
        self.size = 0
        self.sum_pos = np.zeros((capacity, 3))
        self.sum_rssi = np.zeros(capacity)
        self.sum_dist = np.zeros(capacity)
        self.count = np.zeros(capacity)
        self.floor = np.zeros(capacity, int)
        self.keys = np.zeros((capacity, 3))
        self.per_floor: dict[int, list[float]] = {}
        """Per floor: sum of receiver heights, count, min x, min y, max x, max y (every measurement)."""

    def add(self, position_m: np.ndarray, floor: int, rssi_dbm: float, distance_m: float) -> int:
        cell = (*tuple(int(v) for v in np.floor(position_m / self.chunk_m)), int(floor))
        i = self._index.get(cell)  # type: ignore[arg-type]
        if i is None:
            i = self._append(cell)
        self.sum_pos[i] += position_m
        self.sum_rssi[i] += rssi_dbm
        self.sum_dist[i] += distance_m
        self.count[i] += 1.0
        self._floor_stats(position_m, int(floor))
        return i

    def _floor_stats(self, position_m: np.ndarray, floor: int) -> None:
        x, y, z = float(position_m[0]), float(position_m[1]), float(position_m[2])
        st = self.per_floor.get(floor)
        if st is None:
            self.per_floor[floor] = [z, 1.0, x, y, x, y]
            return
        st[0] += z
        st[1] += 1.0
        st[2], st[3], st[4], st[5] = min(st[2], x), min(st[3], y), max(st[4], x), max(st[5], y)

    def _append(self, cell: tuple[int, ...]) -> int:
        if self.size == self.count.size:
            self._grow()
        i = self.size
        self._index[cell] = i  # type: ignore[index]
        self.floor[i] = cell[3]
        self.keys[i] = (np.asarray(cell[:3], float) + 0.5) * self.chunk_m
        self.size += 1
        return i

    def _grow(self) -> None:
        for name in ("sum_pos", "sum_rssi", "sum_dist", "count", "floor", "keys"):
            old = getattr(self, name)
            new = np.zeros((old.shape[0] * 2, *old.shape[1:]), old.dtype)
            new[: old.shape[0]] = old
            setattr(self, name, new)

    def view(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(mean position (N, 3), mean RSSI (N,), count (N,)) of the filled chunks."""
        n = self.size
        c = self.count[:n]
        return self.sum_pos[:n] / c[:, None], self.sum_rssi[:n] / c, c


# -- the thesis's baseline ---------------------------------------------------------------------------


class ThesisLaterator:
    """Eq. 9–13 over 10 cm chunks; ``estimate`` re-solves everything (it cannot update incrementally)."""

    def __init__(self, model: PathLossModel, chunk_m: float = 0.1) -> None:
        self.model = model
        self.chunks = ChunkStore(chunk_m)
        self.measurements = 0

    def add(self, position_m: np.ndarray, floor: int, rssi_dbm: float) -> None:
        distance = float(self.model.distance_m(rssi_dbm))
        self.chunks.add(np.asarray(position_m, float), floor, rssi_dbm, distance)
        self.measurements += 1

    def estimate(self) -> np.ndarray | None:
        """Weighted linear least squares; ``None`` with fewer than four chunks (3D needs four)."""
        n = self.chunks.size
        if n < 4:
            return None
        q = self.chunks.keys[:n]  # chunk centres, as in the seed
        c = self.chunks.count[:n]
        r = self.chunks.sum_dist[:n] / c
        a = r[0] ** 2 - r[1:] ** 2 + np.sum(q[1:] ** 2, axis=1) - np.sum(q[0] ** 2)
        b = 2.0 * (q[1:] - q[0])
        w = np.sqrt(c[1:]) / r[1:]
        # Both sides weighted (eq. 12 prints the weights on the left only); lstsq is the pseudo-inverse
        # the seed's (BᵀB)⁻¹Bᵀ becomes when all chunks share one height.
        sol, *_ = np.linalg.lstsq(b * w[:, None], a * w, rcond=None)
        return sol


# -- Sextant's estimator ----------------------------------------------------------------------------


def huber_weights(f: np.ndarray, k: float) -> np.ndarray:
    """IRLS weights of the Huber kernel: 1 inside ±k, k/|f| outside."""
    a = np.abs(f)
    return np.where(a <= k, 1.0, k / np.maximum(a, 1e-12))


def huber_cost(f: np.ndarray, k: float) -> float:
    """0.5 Σ ρ(f): quadratic inside ±k, linear outside (scipy's ``loss="huber"`` with ``f_scale=k``)."""
    a = np.abs(f)
    return float(np.sum(np.where(a <= k, 0.5 * a * a, k * a - 0.5 * k * k)))


SLAB_MARGIN_M = 1.0  # a storey's slab reaches this far beyond where its receivers went


@dataclass(frozen=True)
class Storeys:
    """The storeys a track was heard from: each one's slab (its receivers' mean height less the
    antenna's) and the box its receivers drove over, where the slab is at least. A straight path from
    the phone to a receiver that passes a slab's height inside its box pays ``loss_db``; a deck that
    does not reach over a room is not charged for a phone high in that room."""

    elevation_m: np.ndarray  # (S,)
    lo_xy: np.ndarray  # (S, 2)
    hi_xy: np.ndarray  # (S, 2)
    loss_db: float

    @staticmethod
    def of(chunks: ChunkStore, antenna_height_m: float, loss_db: float) -> Storeys | None:
        """``None`` unless receivers stood on at least two storeys (one storey knows no slab)."""
        if len(chunks.per_floor) < 2 or loss_db == 0.0:
            return None
        st = np.array(list(chunks.per_floor.values()))
        elevation_m = st[:, 0] / st[:, 1] - antenna_height_m
        return Storeys(elevation_m, st[:, 2:4] - SLAB_MARGIN_M, st[:, 4:6] + SLAB_MARGIN_M, loss_db)

    def loss(self, theta: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Slab loss (dB) of the path from the phone at θ to each receiver ``q`` (N, 3)."""
        out = np.zeros(q.shape[0])
        z, dz = theta[2], theta[2] - q[:, 2]
        safe = np.where(np.abs(dz) > 1e-9, dz, 1.0)
        for e, lo, hi in zip(self.elevation_m, self.lo_xy, self.hi_xy, strict=True):
            through = (np.minimum(z, q[:, 2]) < e) & (e < np.maximum(z, q[:, 2]))
            t = (e - q[:, 2]) / safe
            at = q[:, :2] + t[:, None] * (theta[:2] - q[:, :2])
            out += through & np.all((at >= lo) & (at <= hi), axis=1)
        return out * self.loss_db


@dataclass(frozen=True)
class Problem:
    """The chunked data and priors of one solve: everything ``residuals`` needs, nothing else."""

    q: np.ndarray  # (N, 3) mean receiver position per chunk
    rssi: np.ndarray  # (N,) mean RSSI per chunk
    scale: np.ndarray  # (N,) sqrt(weight) / sigma per chunk
    a_dbm: float
    n0: float
    sigma_n: float
    z0_m: float
    sigma_z_m: float
    fit_exponent: bool
    sigma_o_db: float = 8.0
    fit_offset: bool = False
    walls: WallMap | None = None
    floor: np.ndarray | None = None  # (N,) floor of each chunk, for the wall counts
    w0_db: float = 6.0
    sigma_w_db: float = 3.0
    storeys: Storeys | None = None
    _memo: dict[tuple[float, float], np.ndarray] = field(default_factory=dict, compare=False, repr=False)

    def crossings(self, theta: np.ndarray) -> np.ndarray:
        """Map walls between the candidate position and each chunk (zeros without a map); residuals
        and Jacobian at one point share the count."""
        if self.walls is None or self.floor is None:
            return np.zeros(self.q.shape[0])
        key = (float(theta[0]), float(theta[1]))
        if key not in self._memo:
            if len(self._memo) > 16:
                self._memo.clear()
            self._memo[key] = self.walls.crossings(theta[:2], self.q[:, :2], self.floor)
        return self._memo[key]


def residuals(theta: np.ndarray, p: Problem) -> np.ndarray:
    """Whitened residuals: data ``(rssi - predicted) * scale``, then the exponent and height priors."""
    delta = theta[:3][None, :] - p.q
    d2 = np.einsum("ij,ij->i", delta, delta) + SOFT_DISTANCE_M**2
    n = theta[3] if p.fit_exponent else p.n0
    predicted = p.a_dbm + (theta[4] if p.fit_offset else 0.0) - 5.0 * n * np.log10(d2)
    predicted = predicted - theta[5] * p.crossings(theta)
    if p.storeys is not None:
        predicted = predicted - p.storeys.loss(theta, p.q)
    return np.concatenate([
        (p.rssi - predicted) * p.scale,
        [(theta[3] - p.n0) / p.sigma_n, (theta[2] - p.z0_m) / p.sigma_z_m, theta[4] / p.sigma_o_db,
         (theta[5] - p.w0_db) / p.sigma_w_db],
    ])  # fmt: skip


def jacobian(theta: np.ndarray, p: Problem) -> np.ndarray:
    """d residuals / d (x, y, z, n, o, w), analytic (wall counts are piecewise constant in x, y)."""
    delta = theta[:3][None, :] - p.q
    d2 = np.einsum("ij,ij->i", delta, delta) + SOFT_DISTANCE_M**2
    n = theta[3] if p.fit_exponent else p.n0
    m = p.q.shape[0]
    jac = np.zeros((m + 4, N_PARAMS))
    jac[:m, :3] = (p.scale * (10.0 * n / LN10) / d2)[:, None] * delta
    if p.fit_exponent:
        jac[:m, 3] = p.scale * 5.0 * np.log10(d2)
    if p.fit_offset:
        jac[:m, 4] = -p.scale
    jac[m, 3] = 1.0 / p.sigma_n
    jac[m + 1, 2] = 1.0 / p.sigma_z_m
    jac[m + 2, 4] = 1.0 / p.sigma_o_db
    jac[:m, 5] = p.scale * p.crossings(theta)
    jac[m + 3, 5] = 1.0 / p.sigma_w_db
    return jac


def project(theta: np.ndarray, walls: WallMap | None = None) -> np.ndarray:
    """Keep θ physical: walls and bodies attenuate, so the RSSI offset may be large only downwards, and
    the exponent stays within the seed's Table 4 (indoor line of sight 1.6 .. through floors 6); a
    flatter "exponent" is a distant source faking a near one with the offset. With a map, the position
    stays inside the mapped area."""
    if walls is not None and walls.bounds_m is not None:
        xy = walls.clamp(theta[:2])
        if not np.array_equal(xy, theta[:2]):
            theta = theta.copy()
            theta[:2] = xy
    n = min(max(theta[3], EXPONENT_RANGE[0]), EXPONENT_RANGE[1])
    w = min(max(theta[5], WALL_LOSS_RANGE_DB[0]), WALL_LOSS_RANGE_DB[1])
    if theta[4] > OFFSET_MAX_DB or n != theta[3] or w != theta[5]:
        theta = theta.copy()
        theta[3], theta[4], theta[5] = n, min(theta[4], OFFSET_MAX_DB), w
    return theta


def gauss_newton_steps(
    theta: np.ndarray, p: Problem, k: float, iterations: int
) -> Generator[int, None, tuple[np.ndarray, float]]:
    """Damped IRLS Gauss-Newton steps on the Huber cost; a step that raises the cost is shortened.
    Returns the last (θ, cost). With a map it yields the work of each wall count (``WallMap.work``;
    every trial point is counted: the counts decide whether a step into a room pays), so a caller can
    spread the work over updates."""
    meter = WorkMeter(p.walls)
    f = residuals(theta, p)
    cost = huber_cost(f, k)
    if p.walls is not None:
        yield meter.take()
    for _ in range(iterations):
        jac = jacobian(theta, p)
        w = huber_weights(f, k)
        h = jac.T @ (jac * w[:, None]) + 1e-9 * np.eye(N_PARAMS)
        step = np.linalg.solve(h, -(jac.T @ (w * f)))
        for _ in range(6):
            trial = project(theta + step, p.walls)
            f_trial = residuals(trial, p)
            c_trial = huber_cost(f_trial, k)
            if p.walls is not None:
                yield meter.take()
            if c_trial <= cost:
                theta, f, cost = trial, f_trial, c_trial
                break
            step = 0.5 * step
    return theta, cost


class WorkMeter:
    """The wall-counting work done since the last ``take`` (0 without a map)."""

    def __init__(self, walls: WallMap | None) -> None:
        self.walls = walls
        self._seen = walls.work if walls is not None else 0

    def take(self) -> int:
        if self.walls is None:
            return 0
        done, self._seen = self.walls.work - self._seen, self.walls.work
        return done


def gauss_newton(theta: np.ndarray, p: Problem, k: float, iterations: int) -> tuple[np.ndarray, float]:
    """``gauss_newton_steps`` run to the end."""
    steps = gauss_newton_steps(theta, p, k, iterations)
    while True:
        try:
            next(steps)
        except StopIteration as done:
            return done.value


def solve_batch(p: Problem, seeds: list[np.ndarray], k: float) -> tuple[np.ndarray, float]:
    """The reference solve: scipy's trust-region least squares with the same Huber kernel, best seed."""
    best: tuple[np.ndarray, float] | None = None
    for seed in seeds:
        sol = least_squares(
            residuals, seed, jac=jacobian, args=(p,), loss="huber", f_scale=k, method="trf", x_scale="jac"
        )
        if best is None or sol.cost < best[1]:
            best = (sol.x, float(sol.cost))
    assert best is not None
    return best


def storey_height(z_m: np.ndarray, weights: np.ndarray, floors: np.ndarray, rssi_dbm: np.ndarray) -> float:
    """Where the prior of a height the data leave open is centred: the receivers' mean height on the
    storey that hears the phone best (the floor of the strongest chunk). Receivers on two storeys (a
    robot on the ground floor and the mezzanine) do not make a phone between the two plausible."""
    on = floors == floors[int(np.argmax(rssi_dbm))]
    if float(weights[on].sum()) <= 0.0:
        on = np.ones_like(on)
    if float(weights[on].sum()) <= 0.0:
        return float(np.mean(z_m[on]))
    return float(np.average(z_m[on], weights=weights[on]))


def fold_height(theta: np.ndarray, receiver_z_m: np.ndarray, z0_m: float) -> np.ndarray:
    """Receivers all at one height see a transmitter below them as its mirror above (same distances);
    a phone lies on or above the floor the robots drive on, so take the upper one."""
    if float(np.ptp(receiver_z_m)) > 0.5 or theta[2] >= z0_m:
        return theta
    out = theta.copy()
    out[2] = 2.0 * z0_m - theta[2]
    return out


def line_geometry(q: np.ndarray, weight: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Weighted centroid, main horizontal axis, spread along it and across it (m)."""
    w = weight / weight.sum()
    centre = w @ q
    xy = q[:, :2] - centre[:2]
    cov = (xy * w[:, None]).T @ xy
    vals, vecs = np.linalg.eigh(cov)
    return centre, vecs[:, 1], float(math.sqrt(max(vals[1], 0.0))), float(math.sqrt(max(vals[0], 0.0)))


class LinearisedTerms:
    """Per-chunk Gauss-Newton terms, each at the point where it was last linearised, and their sums.

    A chunk's term is ``H_i = w Jᵀ J`` and ``b_i = w J f - H_i θ_i``, so the gradient of the summed
    quadratic models at any θ is ``b + H θ``: chunks linearised at different points combine exactly
    (iSAM2's fluid relinearisation). Only the chunk that changed and a round-robin window are
    relinearised per update, which caps the work per measurement whatever the data size.
    """

    def __init__(self, capacity: int = 256) -> None:
        self.h = np.zeros((capacity, N_PARAMS, N_PARAMS))
        self.b = np.zeros((capacity, N_PARAMS))
        self.wf2 = np.zeros(capacity)
        self.moment_w = np.zeros(capacity)
        self.moment_q = np.zeros((capacity, 3))
        self.h_sum = np.zeros((N_PARAMS, N_PARAMS))
        self.b_sum = np.zeros(N_PARAMS)
        self.wf2_sum = 0.0
        self.cursor = 0

    def ensure(self, size: int) -> None:
        if size <= self.wf2.size:
            return
        for name in ("h", "b", "wf2", "moment_w", "moment_q"):
            old = getattr(self, name)
            new = np.zeros((max(2 * old.shape[0], size), *old.shape[1:]))
            new[: old.shape[0]] = old
            setattr(self, name, new)

    def replace(self, idx: np.ndarray, h: np.ndarray, b: np.ndarray, wf2: np.ndarray) -> None:
        self.h_sum += h.sum(axis=0) - self.h[idx].sum(axis=0)
        self.b_sum += b.sum(axis=0) - self.b[idx].sum(axis=0)
        self.wf2_sum += float(wf2.sum() - self.wf2[idx].sum())
        self.h[idx], self.b[idx], self.wf2[idx] = h, b, wf2

    def resum(self, size: int) -> None:
        """Exact sums again (the running ones pick up rounding over many replacements)."""
        self.h_sum = self.h[:size].sum(axis=0)
        self.b_sum = self.b[:size].sum(axis=0)
        self.wf2_sum = float(self.wf2[:size].sum())

    def geometry(self, size: int) -> tuple[np.ndarray, np.ndarray, float, float]:
        """``line_geometry`` of the chunks from their stored weights and positions."""
        return line_geometry(self.moment_q[:size], self.moment_w[:size])


class RobustLaterator:
    """Incremental robust multilateration of one transmitter (see the module docstring)."""

    def __init__(
        self, model: PathLossModel, config: LaterationConfig | None = None, walls: WallMap | None = None
    ) -> None:
        self.model = model
        self.config = config or LaterationConfig()
        self.walls = walls
        self._crossed = np.zeros(256)
        self._crossed_at = np.full((256, 2), np.inf)
        self.chunks = ChunkStore(self.config.chunk_m)
        self.measurements = 0
        self.terms = LinearisedTerms()
        self._theta: np.ndarray | None = None
        self._since_reseed = 0
        self._reseed_job: Iterator[None] | None = None
        self._height_range: tuple[float, float] | None = None
        self._height_anchor: float | None = None
        """Where the height prior is centred once the data alone placed the phone's height (else at
        the receivers' mean height)."""
        self._linearised_model: PathLossModel | None = None
        self._storey_key: tuple[int, PathLossModel] | None = None
        self._storey_value = 0.0
        self.switches = 0
        """How often a multi-start replaced the solution (for benchmarks and diagnosis)."""

    # -- data --------------------------------------------------------------------------------------

    def add(self, position_m: np.ndarray, floor: int, rssi_dbm: float) -> None:
        """Take one measurement and update the estimate (see :class:`LinearisedTerms`)."""
        meter = WorkMeter(self.walls)
        i = self.chunks.add(np.asarray(position_m, float), floor, float(rssi_dbm), 0.0)
        if i < len(self._crossed_at):
            self._crossed_at[i] = np.inf
        self.measurements += 1
        self._since_reseed += 1
        self.terms.ensure(self.chunks.size)
        if self.chunks.size < 3:
            return
        if self._theta is None or self.model is not self._linearised_model:
            self._start()
        elif self.chunks.size <= self.config.window_chunks:
            self._exact_update()
        else:
            self._windowed_update(i)
        self._step_reseed(meter.take())
        n = self.chunks.size
        self._theta = fold_height(self._theta, self.terms.moment_q[:n, 2], self._prior_problem().z0_m)

    def _start(self) -> None:
        problem = self.problem()
        self._theta, _ = self._best_seed(problem, self.config.iterations_per_update + 2)
        self._relinearise(np.arange(self.chunks.size))
        self._linearised_model = self.model

    def _exact_update(self) -> None:
        """Few chunks: damped Gauss-Newton on the whole problem, then every term relinearised."""
        problem = self.problem()
        self._theta, _ = gauss_newton(
            self._theta, problem, self.config.huber_k, self.config.iterations_per_update
        )
        self._relinearise(np.arange(self.chunks.size))

    def _windowed_update(self, changed: int) -> None:
        """The changed chunk and the next ``window_chunks`` round-robin, then one capped Newton step."""
        n, k = self.chunks.size, self.config.window_chunks
        start = self.terms.cursor
        window = (start + np.arange(k)) % n
        self.terms.cursor = (start + k) % n
        if self.terms.cursor < start:
            self.terms.resum(n)
        self._relinearise(distinct(np.append(window, changed)))
        self._theta = self._newton_step()

    def _chunk_data(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        c = self.chunks.count[idx]
        q = self.chunks.sum_pos[idx] / c[:, None]
        rssi = self.chunks.sum_rssi[idx] / c
        weight = np.minimum(np.sqrt(c), self.config.max_chunk_weight)
        return q, rssi, np.sqrt(weight) / self.model.sigma_of_db(rssi)

    def _relinearise(self, idx: np.ndarray) -> None:
        assert self._theta is not None
        theta = self._theta
        q, rssi, scale = self._chunk_data(idx)
        n = theta[3] if self.config.estimate_exponent else self.model.exponent
        delta = theta[:3][None, :] - q
        d2 = np.einsum("ij,ij->i", delta, delta) + SOFT_DISTANCE_M**2
        offset = theta[4] if self.config.estimate_offset else 0.0
        crossed = self._crossings(theta, q, idx)
        predicted = self.model.rssi_at_1m_dbm + offset - 5.0 * n * np.log10(d2) - theta[5] * crossed
        storeys = self._storeys()
        if storeys is not None:
            predicted = predicted - storeys.loss(theta, q)
        f = (rssi - predicted) * scale
        jac = np.zeros((idx.size, N_PARAMS))
        jac[:, :3] = (scale * (10.0 * n / LN10) / d2)[:, None] * delta
        if self.config.estimate_exponent:
            jac[:, 3] = scale * 5.0 * np.log10(d2)
        if self.config.estimate_offset:
            jac[:, 4] = -scale
        jac[:, 5] = scale * crossed
        w = huber_weights(f, self.config.huber_k)
        h = w[:, None, None] * jac[:, :, None] * jac[:, None, :]
        b = (w * f)[:, None] * jac - np.einsum("nij,j->ni", h, theta)
        self.terms.replace(idx, h, b, w * f * f)
        self.terms.moment_w[idx], self.terms.moment_q[idx] = scale, q

    def _crossings(self, theta: np.ndarray, q: np.ndarray, idx: np.ndarray) -> np.ndarray:
        """Wall counts of the chunks ``idx`` from θ, recounted only where θ moved (the cost of a
        window's relinearisation stays that of the Gauss-Newton terms once the estimate settles)."""
        if self.walls is None:
            return np.zeros(idx.size)
        if self._crossed.size < self.chunks.size:
            grow = max(2 * self._crossed.size, self.chunks.size)
            self._crossed = np.resize(self._crossed, grow)
            fresh = np.full((grow - len(self._crossed_at), 2), np.inf)
            self._crossed_at = np.vstack([self._crossed_at, fresh])
        moved = np.linalg.norm(self._crossed_at[idx] - theta[:2], axis=1) > CROSSING_REUSE_M
        stale = idx[moved]
        if stale.size:
            self._crossed[stale] = self.walls.crossings(theta[:2], q[moved, :2], self.chunks.floor[stale])
            self._crossed_at[stale] = theta[:2]
        return self._crossed[idx]

    def _prior_terms(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Information, gradient and residuals of the exponent, height, offset and wall priors at θ."""
        assert self._theta is not None
        p, th = self._prior_problem(), self._theta
        sig = np.array([p.sigma_z_m, p.sigma_n, p.sigma_o_db, p.sigma_w_db])
        info = np.diag(np.r_[0.0, 0.0, 1.0 / sig**2])
        r = np.array([
            (th[3] - p.n0) / p.sigma_n, (th[2] - p.z0_m) / p.sigma_z_m, th[4] / p.sigma_o_db,
            (th[5] - p.w0_db) / p.sigma_w_db,
        ])  # fmt: skip
        grad = np.r_[0.0, 0.0, r[[1, 0, 2, 3]] / sig]
        return info, grad, r

    def _mean_rssi(self, n: int) -> np.ndarray:
        return self.chunks.sum_rssi[:n] / self.chunks.count[:n]

    def _prior_problem(self) -> Problem:
        """A Problem holding only the priors (height from the stored chunk weights)."""
        z0 = self._storey_m() if self._height_anchor is None else self._height_anchor
        empty = np.zeros((0, 3)), np.zeros(0), np.zeros(0)
        return Problem(
            *empty, self.model.rssi_at_1m_dbm, self.model.exponent, self.config.exponent_prior_sigma,
            z0, self.config.height_prior_sigma_m, self.config.estimate_exponent,
            self.config.offset_prior_sigma_db, self.config.estimate_offset,
            None, None, self.config.wall_loss_prior_db, self.config.wall_loss_prior_sigma_db,
        )  # fmt: skip

    def _newton_step(self) -> np.ndarray:
        assert self._theta is not None
        info, grad, _ = self._prior_terms()
        h = self.terms.h_sum + info + 1e-9 * np.eye(N_PARAMS)
        step = np.linalg.solve(h, -(self.terms.b_sum + self.terms.h_sum @ self._theta + grad))
        # The quadratic model is only trusted nearby: metres in position, a little in n.
        step[:3] *= min(1.0, MAX_STEP_M / max(float(np.linalg.norm(step[:3])), 1e-12))
        step[3] = float(np.clip(step[3], -0.2, 0.2))
        step[4] = float(np.clip(step[4], -3.0, 3.0))
        step[5] = float(np.clip(step[5], -3.0, 3.0))
        return project(self._theta + step, self.walls)

    # -- the multi-start, spread over updates ------------------------------------------------------

    def _step_reseed(self, counted: int = 0) -> None:
        """Every ``reseed_every`` updates a multi-start on a bounded subsample, spread over updates:
        each update runs it for at most one start and ``reseed_work_per_update`` of wall counting, less
        what the update's own recounting (``counted``) already took (an estimate still moving recounts
        its window), so the update's total stays bounded. A start that explains the subsample clearly
        better than the current solution replaces it."""
        if self._reseed_job is None:
            if self._since_reseed < self.config.reseed_every:
                return
            self._since_reseed = 0
            self._reseed_job = self._reseed()
        spread = self.chunks.size > self.config.reseed_chunks
        share = max(self.config.reseed_work_per_update - counted, 0)
        budget, spent, last = share if spread else 2**62, 0, 0
        while spent + last <= budget:  # the next count will cost about what the last one did
            try:
                last = next(self._reseed_job)
            except StopIteration:
                self._reseed_job = None
                return
            spent += last

    def _reseed(self) -> Generator[int, None, None]:
        """The multi-start as a job: it yields the work of each wall count, and more than any budget
        after a start (one start per update)."""
        p, k = self.problem(self._subsample()), self.config.huber_k
        end_of_start = 2**62 + 1  # more than any budget: the update's share ends with the start
        results = []
        for seed in self.seeds(p)[1:]:
            results.append((yield from gauss_newton_steps(seed, p, k, self.config.iterations_per_update + 2)))
            yield end_of_start
        assert self._theta is not None
        meter = WorkMeter(self.walls)
        current = huber_cost(residuals(self._theta, p), k)
        yield meter.take()
        best = min(results, key=lambda r: r[1])
        # On a subsample a start fitted to it looks better than it is: ask for a clear win there.
        margin = RESEED_MARGIN + 0.01 * current if self.chunks.size > self.config.reseed_chunks else 0.0
        if best[1] >= current - margin:
            return
        self._theta = best[0]
        self.switches += 1
        # Relinearise a few windows; the round-robin brings the rest within n / window updates.
        for _ in range(4):
            n, w = self.chunks.size, self.config.window_chunks
            self._relinearise((self.terms.cursor + np.arange(min(w, n))) % n)
            self.terms.cursor = (self.terms.cursor + min(w, n)) % n
            yield meter.take()

    def _subsample(self) -> np.ndarray | None:
        n = self.chunks.size
        if n <= self.config.reseed_chunks:
            return None
        return np.linspace(0, n - 1, self.config.reseed_chunks).astype(int)

    def problem(self, idx: np.ndarray | None = None) -> Problem:
        """The chunked data (all, or the chunks ``idx``) and priors, for a solve from scratch."""
        idx = np.arange(self.chunks.size) if idx is None else idx
        q, rssi, scale = self._chunk_data(idx)
        return Problem(
            q, rssi, scale, self.model.rssi_at_1m_dbm, self.model.exponent, self.config.exponent_prior_sigma,
            storey_height(q[:, 2], scale, self.chunks.floor[idx], rssi) if self._height_anchor is None
            else self._height_anchor, self.config.height_prior_sigma_m,
            self.config.estimate_exponent, self.config.offset_prior_sigma_db, self.config.estimate_offset,
            self.walls, self.chunks.floor[idx], self.config.wall_loss_prior_db,
            self.config.wall_loss_prior_sigma_db, self._storeys(),
        )  # fmt: skip

    def _storeys(self) -> Storeys | None:
        return Storeys.of(self.chunks, self.config.antenna_height_m, self.config.slab_loss_db)

    def seeds(self, problem: Problem) -> list[np.ndarray]:
        """Start points: the current solution, and around the strongest chunk (with its mirror)."""
        strongest = problem.q[int(np.argmax(problem.rssi))]
        _centre, axis, _, _ = line_geometry(problem.q, problem.scale)
        across = np.array([-axis[1], axis[0], 0.0])
        out = [] if self._theta is None else [self._theta.copy()]
        # A route around the phone (a circle, a room) has it near the centroid of the strong chunks.
        top = problem.rssi >= np.quantile(problem.rssi, 0.75)
        starts = [strongest + offset * across for offset in (2.0, -2.0, 6.0, -6.0)]
        starts.append(np.average(problem.q[top], axis=0, weights=problem.scale[top]))
        for p in starts:
            theta = np.array([p[0], p[1], problem.z0_m, problem.n0, 0.0, problem.w0_db])
            out.append(project(theta, self.walls))
        return out

    def _best_seed(self, problem: Problem, iterations: int) -> tuple[np.ndarray, float]:
        results = [gauss_newton(s, problem, self.config.huber_k, iterations) for s in self.seeds(problem)]
        return min(results, key=lambda r: r[1])

    # -- the full restart, outside the per-update budget --------------------------------------------

    def refine(self) -> bool:
        """A multi-start on all the data, run when the track is reported (not per update): a coarse
        scan of the cost over the data's area plus the usual starts, each polished by Gauss-Newton on
        every chunk; the best replaces the current solution if it explains the data better. The
        answer then no longer depends on when the spread-out multi-start last ran. Returns whether
        the solution changed."""
        if self._theta is None or self.chunks.size < 3:
            return False
        p, k = self.problem(), self.config.huber_k
        current = gauss_newton(self._theta, p, k, REFINE_ITERATIONS)
        scan = self.problem(self._subsample())
        starts = self.seeds(p)[1:] + self._scan_starts(scan)
        results = [gauss_newton(s, p, k, REFINE_ITERATIONS) for s in starts]
        best = min(results, key=lambda r: r[1])
        changed = best[1] < current[1] - 1e-9
        theta = best[0] if changed else current[0]
        n = self.chunks.size
        self._theta = fold_height(theta, self.terms.moment_q[:n, 2], self._prior_problem().z0_m)
        self.switches += int(changed)
        self._reseed_job, self._since_reseed = None, 0
        self._height_range, best = self._height_profile(p)
        lo, hi = self._height_range
        decided, unsupported = self._height_decided(p, lo, hi)
        if unsupported:
            # A range off the storey that too few receivers elsewhere support is the model's, not the
            # data's: the height stays open from the storey up to the profile's top.
            self._height_range = (min(lo, self._storey_m()), float(p.q[:, 2].min()) + HEIGHT_SPAN_M)
        if decided:
            # The data place the height (receivers at several heights): the prior follows them.
            self._height_anchor = float(best[2])
            self._theta = project(best, self.walls)
        else:
            self._height_anchor = None
        self._relinearise(np.arange(n))
        self.terms.resum(n)
        return changed

    def _storey_m(self) -> float:
        """``storey_height`` of the stored chunks, computed once per measurement and model (an update
        asks up to three times; the stored weights and positions change only with a measurement)."""
        key = (self.measurements, self.model)
        if self._storey_key != key:
            n = self.chunks.size
            self._storey_value = storey_height(
                self.terms.moment_q[:n, 2], self.terms.moment_w[:n], self.chunks.floor[:n], self._mean_rssi(n)
            )
            self._storey_key = key
        return self._storey_value

    def _height_decided(self, p: Problem, lo: float, hi: float) -> tuple[bool, bool]:
        """(whether the profile's range places the height, whether it lifts the phone off the storey
        that hears it best without that backing). It places it when narrow, below the profile's top and,
        if lifted off the storey, backed by ``HEIGHT_OTHER_CHUNKS`` chunks measured at other heights."""
        n = self.chunks.size
        storey_m = self._storey_m()
        lifted = lo > storey_m + HEIGHT_OFF_STOREY_M
        elsewhere = np.abs(self.terms.moment_q[:n, 2] - storey_m) > HEIGHT_OFF_STOREY_M
        supported = not lifted or int(elsewhere.sum()) >= HEIGHT_OTHER_CHUNKS
        narrow = hi - lo <= HEIGHT_DECIDED_M and hi < float(p.q[:, 2].min()) + HEIGHT_SPAN_M
        return narrow and supported, lifted and not supported

    def _height_profile(self, p: Problem) -> tuple[tuple[float, float], np.ndarray]:
        """The heights, from the lowest receiver up ``HEIGHT_SPAN_M``, whose best fit (position, n,
        offset and wall loss re-fitted, the height prior left out) is within ``HEIGHT_DELTA_COST``
        (scaled by the residuals' own spread) of the best height's, and the best fit. Where the range
        is narrow (``HEIGHT_DECIDED_M``) and below the profile's top, the data decide the height and
        ``refine`` takes it; otherwise
        the estimate keeps its height (the prior's pull to the receivers' height) and only its
        variance is widened to cover the range: receivers all at one height leave the height unknown
        within a wide range, not known to be the receivers'."""
        assert self._theta is not None
        base = float(p.q[:, 2].min())
        heights = base + np.arange(0.0, HEIGHT_SPAN_M + 1e-9, HEIGHT_STEP_M)
        fits = self._profile_fits(p, heights)
        costs = np.array([c for c, _ in fits])
        dof = max(self.chunks.size + 4 - N_PARAMS, 1)
        spread = max(1.0, 2.0 * float(costs.min()) / dof)
        near = heights[costs <= costs.min() + HEIGHT_DELTA_COST * spread]
        top = float(near.max()) + 0.5 * HEIGHT_STEP_M * (near.max() < heights[-1])
        return (float(near.min()), top), fits[int(np.argmin(costs))][1]

    def _profile_fits(self, p: Problem, heights: np.ndarray) -> list[tuple[float, np.ndarray]]:
        """(cost without the height's pin, θ) of the best fit at each fixed height: started from the
        current solution and, sweeping up then down, from the neighbouring height's fit. One start
        alone stays in the basin of the current height: a second basin (a phone high in a room, or on
        the floor with a weaker offset) then looked ruled out (tuning urban seed 7: a range 0.4-1.9 m
        decided for a phone 7.5 m up whose own basin, 6-7 m, fits within 0.4 cost units)."""
        k = self.config.huber_k
        assert self._theta is not None

        def fit(z: float, start: np.ndarray) -> tuple[float, np.ndarray]:
            fixed = dataclasses.replace(p, z0_m=z, sigma_z_m=0.01, _memo={})
            theta = start.copy()
            theta[2] = z
            theta, cost = gauss_newton(theta, fixed, k, PROFILE_ITERATIONS)
            return cost - 0.5 * ((theta[2] - z) / 0.01) ** 2, theta

        fits = [fit(float(z), self._theta) for z in heights]
        for order in (range(1, len(heights)), range(len(heights) - 2, -1, -1)):
            for i in order:
                prev = fits[i - 1] if order.step == 1 else fits[i + 1]
                trial = fit(float(heights[i]), prev[1])
                if trial[0] < fits[i][0]:
                    fits[i] = trial
        return fits

    def _scan_starts(self, p: Problem) -> list[np.ndarray]:
        """The ``REFINE_STARTS`` best points of a ``REFINE_SCAN_M`` grid over the receivers' area
        (widened by ``REFINE_MARGIN_M``, clamped to the map), at the prior's n, offset and wall loss."""
        lo = p.q[:, :2].min(axis=0) - REFINE_MARGIN_M
        hi = p.q[:, :2].max(axis=0) + REFINE_MARGIN_M
        xs = np.arange(lo[0], hi[0] + 1e-9, REFINE_SCAN_M)
        ys = np.arange(lo[1], hi[1] + 1e-9, REFINE_SCAN_M)
        cands = []
        for x in xs:
            for y in ys:
                theta = project(np.array([x, y, p.z0_m, p.n0, 0.0, p.w0_db]), self.walls)
                cands.append((huber_cost(residuals(theta, p), self.config.huber_k), tuple(theta)))
        cands.sort(key=lambda c: c[0])
        out: list[np.ndarray] = []
        for _, theta in cands:
            t = np.array(theta)
            if all(np.linalg.norm(t[:2] - o[:2]) > 2.0 * REFINE_SCAN_M for o in out):
                out.append(t)
            if len(out) == REFINE_STARTS:
                break
        return out

    def solve_batch(self) -> np.ndarray:
        """From scratch, with scipy, for checking the incremental solution."""
        problem = self.problem()
        return solve_batch(problem, self.seeds(problem), self.config.huber_k)[0]

    # -- result ------------------------------------------------------------------------------------

    def estimate(self) -> Estimate | None:
        """The current estimate with covariance, or ``None`` while the data cannot locate anything."""
        if self._theta is None:
            return None
        n = self.chunks.size
        centre, axis, along_m, across_m = self.terms.geometry(n)
        if along_m < self.config.min_extent_m / 2.0:
            return None
        theta = self._theta
        cov = self._covariance()
        floor = int(self.chunks.floor[int(np.argmax(self._mean_rssi(n)))])
        est = Estimate(
            theta[:3].copy(), cov[:3, :3], float(theta[3]), floor, self.measurements, n, float(theta[4])
        )
        if self._height_range is not None:
            self._cover_height(est)
        if across_m < self.config.line_spread_m:
            problem = self.problem(self._subsample())
            self._mirror(est, theta, problem, centre, axis, across_m)
        return est

    def _cover_height(self, est: Estimate) -> None:
        """Widen the height's variance to cover the profile's range (2 sigma either way)."""
        assert self._height_range is not None
        lo, hi = self._height_range
        z = float(est.position_m[2])
        half = max(z - lo, hi - z, 0.0) / 2.0
        if half**2 > est.covariance_m2[2, 2]:
            est.covariance_m2 = est.covariance_m2.copy()
            est.covariance_m2[2, 2] = half**2
        est.height_range_m = (lo, hi)
        est.note = "; ".join(s for s in (est.note, f"height {lo:.1f}..{hi:.1f} m fits the data") if s)

    def _covariance(self) -> np.ndarray:
        info_prior, _, r = self._prior_terms()
        info = self.terms.h_sum + info_prior
        dof = max(self.chunks.size + 4 - N_PARAMS, 1)
        scale = max(1.0, (self.terms.wf2_sum + float(r @ r)) / dof)
        return np.linalg.pinv(info) * scale

    def _mirror(
        self,
        est: Estimate,
        theta: np.ndarray,
        problem: Problem,
        centre: np.ndarray,
        axis: np.ndarray,
        across_m: float,
    ) -> None:
        """Measurements on a line: both sides explain them; report both and the point between them."""
        across = np.array([-axis[1], axis[0], 0.0])
        offset_m = float((theta[:3] - centre) @ across)
        mirror = theta.copy()
        mirror[:3] -= 2.0 * offset_m * across
        mirror, _ = gauss_newton(mirror, problem, self.config.huber_k, 3)
        mirror_offset_m = float((mirror[:3] - centre) @ across)
        half_m = 0.5 * abs(offset_m - mirror_offset_m)
        est.position_m = 0.5 * (theta[:3] + mirror[:3])
        # The unknown side dominates the uncertainty across the line.
        est.covariance_m2 = est.covariance_m2 + half_m**2 * np.outer(across, across)
        est.alternatives = [theta[:3].copy(), mirror[:3].copy()]
        est.degenerate = "line"
        est.note = (
            f"degenerate: measurements on a line (spread across {across_m:.2f} m); "
            f"mirror solutions {half_m:.1f} m either side"
        )
