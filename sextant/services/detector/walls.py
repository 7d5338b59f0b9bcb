"""Walls of the robot's map, for the multi-wall path-loss model (the map, never the world).

A closed room or a corner makes a phone's signal weaker at every receiver behind a wall; a model that
knows only distance then prefers a far point on the other side of the path, where no wall is needed to
explain the weak readings. Counting the map's walls on the straight line from a candidate position to
each receiver lets the laterator charge a per-wall loss (estimated from the data, like ``a`` and ``n``).

Two faces of one thick wall (one ``owner``) count once, as they are one obstacle for the radio.
The map also bounds the search: a phone is inside the mapped area, not beyond the walls' extent (a far
mirror solution beyond the map otherwise fits weak readings about as well as the true one).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from sextant.world.geometry import SegmentKind, Segments

ATTENUATING_KINDS = frozenset(
    {SegmentKind.WALL, SegmentKind.PILLAR, SegmentKind.BUILDING, SegmentKind.SLIDING_WALL}
)
"""Doors, glass, sticks and clutter are left out: a map cannot say whether a door is shut."""
BOUNDS_MARGIN_M = 1.0


@dataclass(frozen=True)
class FloorWalls:
    """One floor's attenuating segments, sorted by owner, with each owner group's first column."""

    p1: np.ndarray  # (S, 2)
    p2: np.ndarray  # (S, 2)
    group_start: np.ndarray  # (G,) first column of each owner's run

    @staticmethod
    def build(segments: Segments) -> FloorWalls:
        keep = np.isin(segments.kind, [int(k) for k in ATTENUATING_KINDS])
        owner = np.where(segments.owner[keep] >= 0, segments.owner[keep], -1 - np.arange(int(keep.sum())))
        order = np.argsort(owner, kind="stable")
        owner = owner[order]
        starts = np.flatnonzero(np.r_[True, owner[1:] != owner[:-1]]) if owner.size else np.zeros(0, int)
        return FloorWalls(segments.p1[keep][order], segments.p2[keep][order], starts)

    def __len__(self) -> int:
        return int(self.p1.shape[0])


class WallMap:
    """Per-floor walls; ``crossings`` counts the walls between one point and many receivers."""

    def __init__(self, by_floor: Mapping[int, Segments], margin_m: float = BOUNDS_MARGIN_M) -> None:
        self.floors = {int(f): FloorWalls.build(s) for f, s in by_floor.items()}
        ends = [np.vstack([s.p1, s.p2]) for s in by_floor.values() if len(s)]
        self.bounds_m: tuple[np.ndarray, np.ndarray] | None = None
        """Lower and upper corner of the mapped area (x, y), widened by the margin; a phone is inside."""
        if ends:
            pts = np.vstack(ends)
            self.bounds_m = (pts.min(axis=0) - margin_m, pts.max(axis=0) + margin_m)

    def clamp(self, point_xy: np.ndarray) -> np.ndarray:
        """The point moved into the mapped area (unchanged without walls)."""
        if self.bounds_m is None:
            return point_xy
        return np.clip(point_xy, self.bounds_m[0], self.bounds_m[1])

    def crossings(self, point_xy: np.ndarray, receiver_xy: np.ndarray, floor: np.ndarray) -> np.ndarray:
        """Walls (distinct owners) crossed by the segment point → receiver, on the receiver's floor."""
        out = np.zeros(receiver_xy.shape[0])
        for f in np.unique(floor):
            walls = self.floors.get(int(f))
            if walls is None or len(walls) == 0:
                continue
            sel = np.flatnonzero(floor == f)
            out[sel] = _count(point_xy, receiver_xy[sel], walls)
        return out


def _count(a: np.ndarray, b: np.ndarray, walls: FloorWalls) -> np.ndarray:
    """Proper crossings of the segments a → b[i] with the walls, distinct owners per path."""
    lo, hi = np.minimum(b, a), np.maximum(b, a)  # (P, 2)
    near = (
        (np.minimum(walls.p1[:, 0], walls.p2[:, 0])[None, :] <= hi[:, None, 0])
        & (np.maximum(walls.p1[:, 0], walls.p2[:, 0])[None, :] >= lo[:, None, 0])
        & (np.minimum(walls.p1[:, 1], walls.p2[:, 1])[None, :] <= hi[:, None, 1])
        & (np.maximum(walls.p1[:, 1], walls.p2[:, 1])[None, :] >= lo[:, None, 1])
    )
    hit = np.zeros(near.shape, bool)
    pi, si = np.nonzero(near)
    if pi.size:
        r = b[pi] - a  # path direction
        s = walls.p2[si] - walls.p1[si]
        qp = walls.p1[si] - a
        denom = r[:, 0] * s[:, 1] - r[:, 1] * s[:, 0]
        ok = np.abs(denom) > 1e-12
        safe = np.where(ok, denom, 1.0)
        t = (qp[:, 0] * s[:, 1] - qp[:, 1] * s[:, 0]) / safe
        u = (qp[:, 0] * r[:, 1] - qp[:, 1] * r[:, 0]) / safe
        hit[pi, si] = ok & (t > 0.0) & (t < 1.0) & (u >= 0.0) & (u <= 1.0)
    return np.maximum.reduceat(hit, walls.group_start, axis=1).sum(axis=1).astype(float)
