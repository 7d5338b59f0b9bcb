"""Door detection throughput: LMS 291 scans (361 beams) per second on one core through the modified
Hough transform (seed 001 §3.2: 5 per second on a Pentium 166; target >= 500), and the wall
orientation histogram beside it.

``python benchmarks/doors.py --json out/doors.json``
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from sextant.drivers.sim.laser import LaserConfig, Lms291
from sextant.drivers.sim.venues.campus import make_campus
from sextant.services.estimator.outdoor_features import DoorConfig, DoorDetector, WallOrientation


def campus_scans(count: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Scans taken along the campus's 520 m track, where doors, walls, cars and trees are in view."""
    venue = make_campus(seed=seed)
    track = max(venue.world.tracks, key=lambda t: t.length_m)
    laser = Lms291(LaserConfig(mount_x_m=1.3), venue.world.laser_segments(), np.random.default_rng(seed))
    pts = np.asarray(track.points_m)
    seg = np.diff(pts, axis=0)
    cum = np.concatenate([[0.0], np.cumsum(np.hypot(*seg.T))])
    scans = []
    for s in np.linspace(0.0, cum[-1] - 1.0, count):
        i = int(np.searchsorted(cum, s, side="right") - 1)
        d = seg[i] / np.hypot(*seg[i])
        xy = pts[i] + d * (s - cum[i])
        yaw = math.atan2(d[1], d[0])

        def pose_at(stamps: np.ndarray, xy=xy, yaw=yaw) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            n = len(stamps)
            return np.full(n, xy[0]), np.full(n, xy[1]), np.full(n, yaw)

        scan = laser.measure(0, pose_at)
        angles = scan.angle_min_rad + scan.angle_increment_rad * np.arange(len(scan.ranges_m))
        scans.append((np.asarray(scan.ranges_m, float), angles))
    return scans


def rate(
    fn: Callable[[np.ndarray, np.ndarray], object],
    scans: list[tuple[np.ndarray, np.ndarray]],
    repeat: int,
    clock: Callable[[], float] = time.perf_counter,
) -> float:
    """Scans per second of ``clock``: wall time, or this process's CPU time (one core, whatever the load)."""
    t0 = clock()
    for _ in range(repeat):
        for ranges, angles in scans:
            fn(ranges, angles)
    return repeat * len(scans) / (clock() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scans", type=int, default=300)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    scans = campus_scans(args.scans, args.seed)
    out = {
        "scans": len(scans),
        "beams_per_scan": len(scans[0][0]),
        "door_scans_per_s": rate(DoorDetector().detect, scans, args.repeat),
        "door_scans_per_cpu_s": rate(DoorDetector().detect, scans, args.repeat, time.process_time),
        "door_scans_per_s_without_line_refinement": rate(
            DoorDetector(DoorConfig(refine_lines=False)).detect, scans, args.repeat
        ),
        "wall_histogram_scans_per_s": rate(WallOrientation().scan_orientation_rad, scans, args.repeat),
        "target_door_scans_per_s": 500,
    }
    print(f"{'what':42s} {'scans/s':>10s}")  # a benchmark prints its table
    keys = ("door_scans_per_s", "door_scans_per_cpu_s", "door_scans_per_s_without_line_refinement")
    for key in (*keys, "wall_histogram_scans_per_s"):
        print(f"{key:42s} {out[key]:10.0f}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
