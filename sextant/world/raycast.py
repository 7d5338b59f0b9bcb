"""Nearest-hit ray casting against a fixed set of 2D segments, vectorised for one scan's rays at a time.

Shared geometry: the simulated laser (:mod:`sextant.drivers.sim.laser`) draws its returns with it, and
the mission predicts from the map what the real laser will see (:mod:`sextant.services.mission.visibility`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from sextant.world.geometry import Segments


@dataclass(frozen=True)
class CastHits:
    """Nearest hit of each ray: horizontal range (inf for none), segment index (-1), |cos incidence|."""

    range_m: np.ndarray
    index: np.ndarray
    cos_incidence: np.ndarray

    @staticmethod
    def none(n_rays: int) -> CastHits:
        return CastHits(np.full(n_rays, np.inf), np.full(n_rays, -1, np.int64), np.zeros(n_rays))

    @staticmethod
    def nearest(n_rays: int, ray: np.ndarray, t: np.ndarray, index: np.ndarray, cos: np.ndarray) -> CastHits:
        """Each ray's nearest of the candidate hits (``ray[k]`` hits ``index[k]`` at range ``t[k]`` with
        |cos incidence| ``cos[k]``); rays without a candidate keep :meth:`none`'s values."""
        best = np.full(n_rays, np.inf)
        np.minimum.at(best, ray, t)
        win = t == best[ray]
        hits = CastHits(best, np.full(n_rays, -1, np.int64), np.zeros(n_rays))
        hits.index[ray[win]] = index[win]
        hits.cos_incidence[ray[win]] = cos[win]
        return hits


@dataclass(frozen=True)
class RayBundle:
    """Rays from nearby origins (one scan): per-ray origin (n, 2) and world bearing (n,).

    ``ref_xy_m``/``ref_yaw_rad`` are the bundle's centre and mean direction; every origin lies within
    ``motion_m`` of ``ref_xy_m``. ``rise`` (optional, per ray) is the tangent of the elevation of the
    beam's lower edge and ``base_height_m`` its height above the floor at the origin: a ray passes over
    anything whose top it clears.
    """

    origins_m: np.ndarray
    angles_rad: np.ndarray
    ref_xy_m: np.ndarray
    ref_yaw_rad: float
    motion_m: float
    rise: np.ndarray | None = None
    base_height_m: float = 0.0

    @staticmethod
    def from_rays(
        origins_m: np.ndarray,
        angles_rad: np.ndarray,
        rise: np.ndarray | None = None,
        base_height_m: float = 0.0,
    ) -> RayBundle:
        """A bundle whose centre and direction are the mean of its rays (``origins_m`` may repeat)."""
        ref = origins_m.mean(axis=0)
        motion = float(np.max(np.hypot(*(origins_m - ref).T))) + 1e-6
        mean_dir = math.atan2(np.sin(angles_rad).sum(), np.cos(angles_rad).sum())
        return RayBundle(origins_m, angles_rad, ref, mean_dir, motion, rise, base_height_m)

    @cached_property
    def bearings(self) -> _BearingIndex:
        return _BearingIndex(wrap_once(self.angles_rad - self.ref_yaw_rad))


class _BearingIndex:
    """Rays sorted by bearing (relative to the bundle's direction) with a bin table for range lookups.

    Finding the rays inside a bearing interval is a table lookup instead of a binary search: bins of
    ``BIN_RAD`` (a fifth of the sub-ray spacing) map to the first sorted ray at or after them. A lookup
    returns a superset by at most a bin at each end; the intersection test drops the extra rays.
    """

    BINS = 16384
    BIN_RAD = 2.0 * math.pi / BINS

    def __init__(self, rel_rad: np.ndarray) -> None:
        self.order = np.argsort(rel_rad, kind="stable")
        self.sorted_rad = rel_rad[self.order]
        bins = ((self.sorted_rad + math.pi) / self.BIN_RAD).astype(np.int64)
        counts = np.bincount(np.clip(bins, 0, self.BINS - 1), minlength=self.BINS)
        self.first = np.concatenate([[0], np.cumsum(counts)])  # first sorted ray of each bin, BINS + 1

    @property
    def span_rad(self) -> tuple[float, float]:
        return float(self.sorted_rad[0]), float(self.sorted_rad[-1])

    def pairs(self, start: np.ndarray, length: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(interval, ray) index pairs: rays whose bearing lies (about) in [start, start + length].

        ``start`` in (-3 pi, 3 pi); an interval running past +pi continues from -pi.
        """
        start = wrap_once(start)
        end = start + np.minimum(length, 2.0 * math.pi)
        wraps = np.flatnonzero(end >= math.pi)
        n = start.size
        lo = np.concatenate([start, np.full(wraps.size, -math.pi)])
        hi = np.concatenate([np.minimum(end, math.pi), end[wraps] - 2.0 * math.pi])
        b_lo = np.clip(((lo + math.pi) / self.BIN_RAD).astype(np.int64), 0, self.BINS)
        b_hi = np.clip(((hi + math.pi) / self.BIN_RAD).astype(np.int64) + 1, 0, self.BINS)
        begin = self.first[b_lo]
        count = np.maximum(self.first[b_hi] - begin, 0)
        owner = np.concatenate([np.arange(n), wraps])
        pos = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count - begin, count)
        return np.repeat(owner, count), self.order[pos]


class SegmentCaster:
    """Vectorised nearest-hit ray casting against a fixed set of segments, for one scan's rays at a time.

    Two stages. A coarse grid (``cell_m``) drops segments out of range or behind the scanner. Then,
    working in bearing, which suits a scanner, each remaining segment becomes the interval of bearings it
    covers from the scan's centre; with the rays sorted by bearing only the (ray, segment) pairs whose
    bearings overlap are intersected. A pillar segment 25 m away covers two or three rays, so the work
    grows with rays times depth complexity, not rays times segments. Origins may differ a little (the
    robot moves during a scan): the intervals are widened by the angle ``motion_m`` can make.
    """

    def __init__(
        self, segments: Segments, top_height_m: np.ndarray | None = None, cell_m: float = 8.0
    ) -> None:
        keep = np.asarray(segments.laser_visible, bool)
        self.segment_index = np.flatnonzero(keep)  # into the caller's Segments
        self.p1 = np.ascontiguousarray(segments.p1[keep], float)
        self.d = np.ascontiguousarray(segments.p2[keep] - segments.p1[keep], float)
        length = np.hypot(self.d[:, 0], self.d[:, 1])
        self._inv_length = np.where(length > 0.0, 1.0 / np.maximum(length, 1e-12), 0.0)
        self.top_m = np.full(len(self.p1), np.inf) if top_height_m is None else np.asarray(top_height_m)[keep]
        self._grid = _SegmentGrid(self.p1, self.p1 + self.d, cell_m) if len(self.p1) else None

    def __len__(self) -> int:
        return int(self.p1.shape[0])

    def cast(self, rays: RayBundle, max_range_m: float) -> CastHits:
        """The nearest hit of every ray of the bundle within ``max_range_m``."""
        n_rays = rays.angles_rad.size
        if self._grid is None or not n_rays:
            return CastHits.none(n_rays)
        seg, ray = self._pairs(rays, max_range_m)
        t, u, denom = self._intersect(seg, ray, rays.origins_m, rays.angles_rad)
        ok = (t > 1e-6) & (t <= max_range_m) & (u >= 0.0) & (u <= 1.0) & (np.abs(denom) > 1e-12)
        if rays.rise is not None:
            ok &= rays.base_height_m + t * rays.rise[ray] < self.top_m[seg]
        seg, ray, t, denom = seg[ok], ray[ok], t[ok], denom[ok]
        cos = np.abs(denom) * self._inv_length[seg]
        return CastHits.nearest(n_rays, ray, t, self.segment_index[seg], cos)

    def _pairs(self, rays: RayBundle, max_range_m: float) -> tuple[np.ndarray, np.ndarray]:
        """(segment, ray) index pairs whose bearing intervals overlap."""
        assert self._grid is not None  # cast() returns early for an empty caster
        index = rays.bearings
        lowest, highest = index.span_rad
        behind_m = max_range_m * max(0.0, math.sin(max(-lowest, highest) - 0.5 * math.pi))
        cand = self._grid.candidates(rays.ref_xy_m, rays.ref_yaw_rad, max_range_m + rays.motion_m, behind_m)
        # In the scan's own frame atan2 gives bearings relative to ref_yaw directly, without wrapping.
        c, s = math.cos(rays.ref_yaw_rad), math.sin(rays.ref_yaw_rad)
        wx = self.p1[cand, 0] - rays.ref_xy_m[0]
        wy = self.p1[cand, 1] - rays.ref_xy_m[1]
        x1, y1 = c * wx + s * wy, c * wy - s * wx
        dx, dy = c * self.d[cand, 0] + s * self.d[cand, 1], c * self.d[cand, 1] - s * self.d[cand, 0]
        dist = _point_segment_distance(x1, y1, dx, dy, self._inv_length[cand])
        near = dist <= max_range_m + rays.motion_m
        cand, x1, y1, dx, dy, dist = cand[near], x1[near], y1[near], dx[near], dy[near], dist[near]
        a1 = np.arctan2(y1, x1)
        a2 = np.arctan2(y1 + dy, x1 + dx)
        sweep = wrap_once(a2 - a1)  # the short way round: a straight segment subtends less than pi
        start = np.minimum(a1, a1 + sweep)
        # Moving the origin by m turns the bearing of a point at distance r by at most asin(m / r).
        ratio = rays.motion_m / np.maximum(dist, 1e-9)
        pad = np.where(ratio < 1.0, np.arcsin(np.minimum(ratio, 1.0)), math.pi) + 1e-9
        owner, ray = index.pairs(start - pad, np.abs(sweep) + 2.0 * pad)
        return cand[owner], ray

    def _intersect(
        self, seg: np.ndarray, ray: np.ndarray, origins: np.ndarray, angles: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Ray parameter t (metres along the unit ray), segment parameter u (0..1) and cross(dir, d)."""
        dx, dy = np.cos(angles)[ray], np.sin(angles)[ray]
        ex, ey = self.d[seg, 0], self.d[seg, 1]
        wx = self.p1[seg, 0] - origins[ray, 0]
        wy = self.p1[seg, 1] - origins[ray, 1]
        denom = dx * ey - dy * ex
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / denom
            t = (wx * ey - wy * ex) * inv
            u = (wx * dy - wy * dx) * inv
        return t, u, denom


class _SegmentGrid:
    """Uniform grid of cells listing the segments whose bounding boxes touch them (CSR layout)."""

    def __init__(self, p1: np.ndarray, p2: np.ndarray, cell_m: float) -> None:
        lo = np.minimum(p1, p2)
        hi = np.maximum(p1, p2)
        self.origin = lo.min(axis=0)
        self.cell_m = cell_m
        c0 = np.floor((lo - self.origin) / cell_m).astype(np.int64)
        c1 = np.floor((hi - self.origin) / cell_m).astype(np.int64)
        self.shape = tuple(int(v) for v in c1.max(axis=0) + 1)  # (nx, ny)
        span = c1 - c0 + 1
        count = span[:, 0] * span[:, 1]
        seg = np.repeat(np.arange(p1.shape[0]), count)
        k = np.arange(seg.size) - np.repeat(np.cumsum(count) - count, count)
        cx = c0[seg, 0] + k % span[seg, 0]
        cy = c0[seg, 1] + k // span[seg, 0]
        cell = cx * self.shape[1] + cy
        order = np.argsort(cell, kind="stable")
        self.segments = seg[order]
        self.offsets = np.searchsorted(cell[order], np.arange(self.shape[0] * self.shape[1] + 1))
        ix, iy = np.divmod(np.arange(self.shape[0] * self.shape[1]), self.shape[1])
        self.centres = self.origin + (np.column_stack([ix, iy]) + 0.5) * cell_m
        self._n = p1.shape[0]

    def candidates(self, ref_xy: np.ndarray, ref_yaw: float, reach_m: float, behind_m: float) -> np.ndarray:
        """Segments in cells within ``reach_m`` and not more than ``behind_m`` behind the scan's centre."""
        rel = self.centres - ref_xy
        half_diag = 0.7072 * self.cell_m
        ahead = rel[:, 0] * math.cos(ref_yaw) + rel[:, 1] * math.sin(ref_yaw)
        cells = np.flatnonzero(
            (np.hypot(rel[:, 0], rel[:, 1]) <= reach_m + half_diag) & (ahead >= -(behind_m + half_diag))
        )
        start, stop = self.offsets[cells], self.offsets[cells + 1]
        count = stop - start
        pos = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count - start, count)
        seen = np.zeros(self._n, bool)
        seen[self.segments[pos]] = True  # a segment may sit in several cells
        return np.flatnonzero(seen)


def wrap_once(a: np.ndarray) -> np.ndarray:
    """Wrap angles known to lie in (-3 pi, 3 pi) to [-pi, pi), cheaper than a float modulo."""
    a = np.where(a >= math.pi, a - 2.0 * math.pi, a)
    return np.where(a < -math.pi, a + 2.0 * math.pi, a)


def _point_segment_distance(
    x1: np.ndarray, y1: np.ndarray, dx: np.ndarray, dy: np.ndarray, inv_length: np.ndarray
) -> np.ndarray:
    """Distance from the origin to each segment (x1, y1) + s (dx, dy), s in [0, 1]."""
    s = np.clip(-(x1 * dx + y1 * dy) * inv_length**2, 0.0, 1.0)
    return np.hypot(x1 + s * dx, y1 + s * dy)
