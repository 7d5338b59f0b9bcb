"""Benchmark: LMS 291 simulation speed against a large hall-like map.

Builds a synthetic 70 x 250 m hall (outer walls split every 5 m, ~400 pillars of 16 segments each,
some glass), then times full ``Lms291.measure()`` scans and raw ``SegmentCaster.cast()`` calls from
poses spread over the hall. Prints a table and a JSON line.

    .venv/bin/python benchmarks/sim_laser.py [--scans 300] [--seed 1] [--pillars 400] [--rounds 5]
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import time
from collections.abc import Callable

import numpy as np

from sextant.drivers.sim.kinematics import FloorField, FloorFieldConfig, constant_twist
from sextant.drivers.sim.laser import LaserConfig, Lms291
from sextant.drivers.sim.obstacles import Circles
from sextant.world.geometry import Pose2, SegmentKind, Segments
from sextant.world.raycast import RayBundle, SegmentCaster

HALL_X_M = 250.0
HALL_Y_M = 70.0


def _segments(
    p1: np.ndarray, p2: np.ndarray, kind: SegmentKind, owner: np.ndarray, visible: bool
) -> Segments:
    n = p1.shape[0]
    return Segments(
        p1,
        p2,
        np.full(n, 0.5),
        np.ones(n, bool),
        np.full(n, visible),
        np.full(n, int(kind), np.int8),
        owner.astype(np.int32),
    )


def hall(n_pillars: int, pillar_sides: int = 16, pillar_radius_m: float = 0.35) -> Segments:
    """Outer walls (one long side glass in the middle third) and a grid of polygonal pillars."""
    corners = np.array([[0, 0], [HALL_X_M, 0], [HALL_X_M, HALL_Y_M], [0, HALL_Y_M], [0, 0]], float)
    p1s, p2s = [], []
    for a, b in itertools.pairwise(corners):
        n = max(1, math.ceil(np.hypot(*(b - a)) / 5.0))
        t = np.linspace(0.0, 1.0, n + 1)[:, None]
        pts = a + t * (b - a)
        p1s.append(pts[:-1])
        p2s.append(pts[1:])
    p1, p2 = np.concatenate(p1s), np.concatenate(p2s)
    mid = (p1 + p2) / 2
    glass = (mid[:, 1] > HALL_Y_M - 0.1) & (mid[:, 0] > HALL_X_M / 3) & (mid[:, 0] < 2 * HALL_X_M / 3)
    walls = _segments(p1[~glass], p2[~glass], SegmentKind.WALL, np.zeros((~glass).sum()), True)
    glass_s = _segments(p1[glass], p2[glass], SegmentKind.GLASS, np.ones(glass.sum()), False)
    cols = max(1, round(math.sqrt(n_pillars * HALL_X_M / HALL_Y_M)))
    rows = max(1, math.ceil(n_pillars / cols))
    xs = (np.arange(cols) + 0.5) * HALL_X_M / cols
    ys = (np.arange(rows) + 0.5) * HALL_Y_M / rows
    centres = np.array([(x, y) for y in ys for x in xs])[:n_pillars]
    ang = np.linspace(0.0, 2 * math.pi, pillar_sides + 1)
    ring = pillar_radius_m * np.column_stack([np.cos(ang), np.sin(ang)])
    pp1 = (centres[:, None, :] + ring[None, :-1, :]).reshape(-1, 2)
    pp2 = (centres[:, None, :] + ring[None, 1:, :]).reshape(-1, 2)
    owner = 2 + np.repeat(np.arange(len(centres)), pillar_sides)
    pillars = _segments(pp1, pp2, SegmentKind.PILLAR, owner, True)
    return Segments.concat([walls, glass_s, pillars])


def poses(n: int, rng: np.random.Generator) -> list[Pose2]:
    xy = rng.uniform([5.0, 5.0], [HALL_X_M - 5.0, HALL_Y_M - 5.0], (n, 2))
    yaw = rng.uniform(-math.pi, math.pi, n)
    return [Pose2(float(x), float(y), float(t)) for (x, y), t in zip(xy, yaw, strict=True)]


def timed(run: Callable[[], None], n: int, rounds: int) -> tuple[float, float]:
    """(best, median) seconds per item over ``rounds`` passes: the machine may be shared, so the best
    pass is the cost of the code and the median what a busy machine gives."""
    per_item = []
    for _ in range(rounds):
        start = time.perf_counter()
        run()
        per_item.append((time.perf_counter() - start) / n)
    return min(per_item), float(np.median(per_item))


def bench_measure(
    laser: Lms291,
    ps: list[Pose2],
    rounds: int,
    floor: FloorField | None = None,
    tilt_rad: tuple[float, float] = (0.0, 0.0),
    circles: Circles | None = None,
) -> tuple[float, float]:
    def run() -> None:
        for i, p in enumerate(ps):
            pose_at = constant_twist(p, i * 10**8, 0.6, 0.3)  # moving and turning during the scan
            laser.measure(i * 10**8, pose_at, tilt_rad=tilt_rad, floor=floor, circles=circles)

    return timed(run, len(ps), rounds)


def bench_cast(world: Segments, ps: list[Pose2], rays: int, rounds: int) -> tuple[float, float]:
    caster = SegmentCaster(world)
    rel = np.linspace(-math.pi / 2, math.pi / 2, rays)
    bundles = [RayBundle.from_rays(np.tile([p.x_m, p.y_m], (rays, 1)), p.yaw_rad + rel) for p in ps]

    def run() -> None:
        for bundle in bundles:
            caster.cast(bundle, 80.0)

    return timed(run, len(ps), rounds)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--scans", type=int, default=300)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--pillars", type=int, default=400)
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    world = hall(args.pillars)
    ps = poses(args.scans, rng)
    cfg = LaserConfig()
    laser = Lms291(cfg, world, np.random.default_rng(args.seed))
    floor = FloorField.random(FloorFieldConfig(), (0.0, 0.0), (HALL_X_M, HALL_Y_M), rng)
    people = Circles.people(rng.uniform([0, 0], [HALL_X_M, HALL_Y_M], (30, 2)))
    bench_measure(laser, ps[:10], 1)  # warm-up
    k = cfg.beam_count * cfg.sub_rays
    cases = {
        "measure, flat floor": (bench_measure(laser, ps, args.rounds), k),
        "measure, floor field + 30 people": (
            bench_measure(laser, ps, args.rounds, floor=floor, tilt_rad=(0.003, -0.002), circles=people),
            k,
        ),
        f"cast only, {cfg.beam_count} rays": (
            bench_cast(world, ps, cfg.beam_count, args.rounds),
            cfg.beam_count,
        ),
        f"cast only, {k} rays": (bench_cast(world, ps, k, args.rounds), k),
    }
    print(
        f"hall {HALL_X_M:.0f} x {HALL_Y_M:.0f} m, {len(world)} segments ({args.pillars} pillars x 16), "
        f"{cfg.beam_count} beams x {cfg.sub_rays} sub-rays, {args.scans} poses, best of {args.rounds} rounds"
    )
    print(f"{'case':<36} {'ms/scan':>8} {'median':>8} {'scans/s':>9} {'rays/s':>11}")
    result = {}
    for name, ((best, median), rays) in cases.items():
        print(f"{name:<36} {best * 1e3:8.3f} {median * 1e3:8.3f} {1 / best:9.0f} {rays / best:11.0f}")
        result[name] = {
            "ms_per_scan": best * 1e3,
            "ms_per_scan_median": median * 1e3,
            "rays_per_s": rays / best,
        }
    print(
        json.dumps({"benchmark": "sim_laser", "segments": len(world), "rays_per_scan": k, "results": result})
    )


if __name__ == "__main__":
    main()
