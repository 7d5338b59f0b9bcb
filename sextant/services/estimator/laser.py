"""Laser geometry for the estimator: odometry interpolation, per-beam motion compensation, beam width.

The LMS 291 builds a 0.5 deg scan from two interlaced 1 deg sweeps 13.3 ms apart (seed 000 §5.2); the
scan carries each beam's time offset. Every beam is placed from where the robot was at its own time
(odometry interpolated), expressed in the robot frame at the scan's stamp, which the seed skipped.

Beam width (seed 000 §4.1, Figure 2a, eqs. (1)-(2)): on a rough surface the nearest part of the
footprint answers first, so a beam reads the range along the edge of its cone that is closest to the
surface normal. :func:`beam_width_angles` moves each associated beam to that edge (or to the normal
itself when the normal lies inside the cone), which removes the beta/2 bias of a line's direction.
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from sextant.schemas import LaserScan, WheelOdometry
from sextant.world.geometry import wrap_angle


@dataclass(frozen=True)
class Mount:
    """Laser pose on the robot body (metres, radians)."""

    x_m: float = 0.15
    y_m: float = 0.0
    yaw_rad: float = 0.0


class OdomTrack:
    """Recent odometry poses (odom frame, unwrapped yaw) for interpolation at arbitrary stamps.

    A restarted odometry driver starts its integrated pose again at zero (and its sequence numbers at
    one): that jump is not motion. The track notices it (sequence going back, or a step faster than
    ``max_speed_mps`` plus ``max_step_m``) and re-anchors, so the odom frame stays continuous and the
    robot is taken to have stood still across the gap.
    """

    def __init__(self, max_len: int = 400, max_speed_mps: float = 3.0, max_step_m: float = 0.5) -> None:
        self._stamps: deque[int] = deque(maxlen=max_len)
        self._poses: deque[tuple[float, float, float]] = deque(maxlen=max_len)
        self.max_speed_mps = max_speed_mps
        self.max_step_m = max_step_m
        self._anchor = np.zeros(3)  # driver pose -> track pose: track = anchor (+) driver
        self._last_raw: tuple[float, float, float] | None = None
        self._last_seq = 0
        self.resets = 0

    def add(self, msg: WheelOdometry) -> None:
        stamp = int(msg.header.stamp_ns)
        if self._stamps and stamp <= self._stamps[-1]:
            return  # stale or duplicate: odometry must move forward in time
        raw = (float(msg.x_m), float(msg.y_m), float(msg.yaw_rad))
        seq = int(msg.header.seq)
        if self._last_raw is not None and self._is_reset(raw, seq, stamp):
            self.resets += 1
            last = np.array(self._poses[-1])
            c, s = math.cos(last[2] - raw[2]), math.sin(last[2] - raw[2])
            self._anchor = np.array(
                [last[0] - (c * raw[0] - s * raw[1]), last[1] - (s * raw[0] + c * raw[1]), last[2] - raw[2]]
            )
        self._last_raw, self._last_seq = raw, seq
        ax, ay, ayaw = self._anchor
        c, s = math.cos(ayaw), math.sin(ayaw)
        x, y, yaw = ax + c * raw[0] - s * raw[1], ay + s * raw[0] + c * raw[1], ayaw + raw[2]
        if self._poses:
            yaw = self._poses[-1][2] + float(wrap_angle(yaw - self._poses[-1][2]))
        self._stamps.append(stamp)
        self._poses.append((x, y, yaw))

    def _is_reset(self, raw: tuple[float, float, float], seq: int, stamp: int) -> bool:
        assert self._last_raw is not None
        if 0 < seq < self._last_seq:
            return True
        dt = (stamp - self._stamps[-1]) * 1e-9
        step = math.hypot(raw[0] - self._last_raw[0], raw[1] - self._last_raw[1])
        return step > self.max_step_m + self.max_speed_mps * dt

    def __len__(self) -> int:
        return len(self._stamps)

    @property
    def last_stamp_ns(self) -> int:
        return self._stamps[-1] if self._stamps else -1

    def at(self, stamps_ns: np.ndarray) -> np.ndarray:
        """(n, 3) poses at the stamps; linear inter- and extrapolation from the nearest two samples."""
        q = np.atleast_1d(np.asarray(stamps_ns, np.float64))
        # Scans and poses ask about the last second or so: look at the recent tail first.
        tail = 64 if len(self._stamps) > 64 and q.min() >= self._stamps[-64] else len(self._stamps)
        t = np.fromiter(itertools.islice(self._stamps, len(self._stamps) - tail, None), np.float64, tail)
        p = np.array(list(itertools.islice(self._poses, len(self._poses) - tail, None)), np.float64)
        if len(t) == 1:
            return np.repeat(p, q.size, axis=0)
        i = np.clip(np.searchsorted(t, q) - 1, 0, len(t) - 2)
        w = ((q - t[i]) / (t[i + 1] - t[i]))[:, None]
        return p[i] + w * (p[i + 1] - p[i])


def relative_poses(ref: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """(n, 3) poses expressed in the frame of the single pose ``ref`` (all (x, y, yaw))."""
    c, s = math.cos(ref[2]), math.sin(ref[2])
    dx, dy = poses[:, 0] - ref[0], poses[:, 1] - ref[1]
    return np.column_stack([c * dx + s * dy, -s * dx + c * dy, poses[:, 2] - ref[2]])


@dataclass(frozen=True)
class Beams:
    """Valid beams of one scan in the robot frame at the scan's stamp.

    ``origin_m`` (n, 2): where the laser was at the beam's time; ``angle_rad``: the beam direction;
    ``range_m``; ``index``: the beam's number in the scan; ``half_width_rad``: half the beam cone;
    ``beam_count`` and ``spacing_rad``: the scan's number of beams and their spacing.
    """

    origin_m: np.ndarray
    angle_rad: np.ndarray
    range_m: np.ndarray
    index: np.ndarray
    half_width_rad: float
    beam_count: int = 0
    """Beams in the scan, valid or not (0: unknown)."""
    spacing_rad: float = math.radians(0.5)
    """Angle between neighbouring beams."""

    def __len__(self) -> int:
        return int(self.range_m.size)

    def points(self, angle_rad: np.ndarray | None = None) -> np.ndarray:
        a = self.angle_rad if angle_rad is None else angle_rad
        return self.origin_m + self.range_m[:, None] * np.column_stack([np.cos(a), np.sin(a)])


def scan_beams(
    scan: LaserScan, mount: Mount, odom: OdomTrack | None, motion_compensation: bool = True
) -> Beams:
    """The scan's valid beams, each cast from the robot's pose at its own time (if odometry is given)."""
    ranges = np.asarray(scan.ranges_m, np.float64)
    n = ranges.size
    if len(scan.angles_rad) == n:
        beam = np.asarray(scan.angles_rad, np.float64)
    else:
        beam = scan.angle_min_rad + scan.angle_increment_rad * np.arange(n)
    lo = scan.range_min_m if scan.range_min_m > 0 else 0.05
    hi = scan.range_max_m if scan.range_max_m > 0 else np.inf
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(ranges) & (ranges > lo) & (ranges < hi)
    idx = np.flatnonzero(ok)
    rel = np.zeros((idx.size, 3))
    if motion_compensation and odom is not None and len(odom) and len(scan.beam_time_offset_us) == n:
        offsets_ns = np.asarray(scan.beam_time_offset_us, np.int64)[idx] * 1000
        stamps = scan.header.stamp_ns + offsets_ns
        poses = odom.at(np.concatenate([[scan.header.stamp_ns], stamps]))
        rel = relative_poses(poses[0], poses[1:])
    c, s = np.cos(rel[:, 2]), np.sin(rel[:, 2])
    origin = np.column_stack(
        [rel[:, 0] + c * mount.x_m - s * mount.y_m, rel[:, 1] + s * mount.x_m + c * mount.y_m]
    )
    angle = rel[:, 2] + mount.yaw_rad + beam[idx]
    spacing = float(np.median(np.abs(np.diff(beam)))) if n > 1 else math.radians(0.5)
    return Beams(origin, angle, ranges[idx], idx, 0.5 * float(scan.beam_width_rad), n, spacing)


def beam_width_angles(
    angle_rad: np.ndarray, surface_normal_rad: np.ndarray, half_width_rad: float, apply: np.ndarray
) -> np.ndarray:
    """Beam directions moved to where the footprint first touched the surface (seed Figure 2a).

    ``surface_normal_rad``: direction of each hit surface's normal pointing back at the sensor. The
    nearest footprint point lies along the cone edge closest to the reversed normal; if the reversed
    normal lies inside the cone, along the normal itself. ``apply`` False keeps the beam's centre
    (smooth surfaces, unknown reflectivity: compensating those wrongly is as bad as not at all).
    """
    toward = np.asarray(surface_normal_rad) + math.pi
    offset = np.clip(wrap_angle(toward - angle_rad), -half_width_rad, half_width_rad)
    return np.where(apply, angle_rad + offset, angle_rad)


def line_direction_bias_rad(incidence_rad: float, beam_width_rad: float) -> float:
    """Equation (1) of the seed: the bias of a line's direction from the centre-point model."""
    a, b = incidence_rad, beam_width_rad
    return ((math.cos(b / 2) - 1.0) * math.cos(a) + math.sin(a) * math.sin(b / 2)) / math.sin(a)
