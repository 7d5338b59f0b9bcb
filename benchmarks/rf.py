"""RF-search compute: estimate update time at 4 000 and 16 000 measurements (the thesis's baseline
re-solve beside Sextant's incremental update) and object-map memory per floor per phone.

``python benchmarks/rf.py --json out/rf.json``

Update times are given as wall clock and as the thread's CPU time; on a loaded machine only the
latter measures the update itself. The JSON records the load average the run saw.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
import tracemalloc

import numpy as np

from sextant.services.detector.lateration import RobustLaterator, ThesisLaterator
from sextant.services.detector.objectmap import ObjectMap, ObjectMapConfig
from sextant.services.detector.pathloss import PathLossModel
from sextant.services.detector.walls import WallMap
from sextant.world.geometry import SegmentKind, Segments

MODEL = PathLossModel(-32.0, 2.5, 6.0)


def synthetic(count: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A random walk over 200 x 200 m at 0.5 m per scan, RSSI from the model plus 6 dB noise."""
    rng = np.random.default_rng(seed)
    steps = rng.normal(0.0, 0.5, size=(count, 2))
    xy = np.clip(np.cumsum(steps, axis=0) + 100.0, 0.0, 200.0)
    pos = np.column_stack([xy, np.full(count, 0.5)])
    d = np.linalg.norm(pos - np.array([105.0, 98.0, 1.0]), axis=1)
    rssi = MODEL.rssi_dbm(d) + rng.normal(0.0, 6.0, count)
    return pos, np.maximum(rssi, -79.0)


def room_grid(side_m: float = 200.0, room_m: float = 10.0, door_m: float = 1.0) -> WallMap:
    """A floor of square rooms, each wall with a door gap: the multi-wall model's worst case (every
    path crosses walls, 840 segments on 200 x 200 m)."""
    lines = []
    for k in np.arange(0.0, side_m + 1e-9, room_m):
        for s in np.arange(0.0, side_m - 1e-9, room_m):
            lines += [(k, s + door_m, k, s + room_m), (s + door_m, k, s + room_m, k)]
    arr = np.asarray(lines, float)
    n = len(arr)
    walls = Segments(
        arr[:, :2], arr[:, 2:], np.full(n, 0.5), np.zeros(n, bool), np.ones(n, bool),
        np.full(n, int(SegmentKind.WALL), np.int8), np.arange(n, dtype=np.int32),
    )  # fmt: skip
    return WallMap({0: walls})


def _timed(fn, *args) -> tuple[float, float]:
    """(wall-clock s, this thread's CPU s) of one call: on a shared machine the wall clock also
    counts the time other processes held the cores, the CPU time only this update's own work."""
    wall, cpu = time.perf_counter(), time.thread_time()
    fn(*args)
    return time.perf_counter() - wall, time.thread_time() - cpu


def _percentiles(name: str, samples: list[tuple[float, float]]) -> dict[str, float]:
    wall = 1e3 * np.array([s[0] for s in samples])
    cpu = 1e3 * np.array([s[1] for s in samples])
    return {
        f"{name}_ms_median": float(np.median(wall)),
        f"{name}_ms_p99": float(np.percentile(wall, 99)),
        f"{name}_cpu_ms_median": float(np.median(cpu)),
        f"{name}_cpu_ms_p99": float(np.percentile(cpu, 99)),
    }


def update_times(count: int, probes: int = 200, walls: WallMap | None = None) -> dict[str, float]:
    """One update = what the detector does per measurement: the laterator's update and estimate, and
    the object map's (batched) update; the thesis's baseline re-solves from scratch. With ``walls``
    the laterator counts the map's walls (multi-wall model)."""
    pos, rssi = synthetic(count, 1)
    robust, thesis = RobustLaterator(MODEL, walls=walls), ThesisLaterator(MODEL, 0.1)
    objects = ObjectMap(MODEL, ObjectMapConfig())
    for p, r in zip(pos[:-probes], rssi[:-probes], strict=True):
        robust.add(p, 0, r)
        thesis.add(p, 0, r)
        objects.add(p, 0, r)

    def sextant_update(p: np.ndarray, r: float) -> None:
        robust.add(p, 0, r)
        robust.estimate()
        objects.add(p, 0, r)

    def thesis_update(p: np.ndarray, r: float) -> None:
        thesis.add(p, 0, r)
        thesis.estimate()

    t_robust, t_thesis = [], []
    for p, r in zip(pos[-probes:], rssi[-probes:], strict=True):
        t_robust.append(_timed(sextant_update, p, r))
        t_thesis.append(_timed(thesis_update, p, r))
    return {
        "measurements": count,
        "map_walls": 0 if walls is None else sum(len(f) for f in walls.floors.values()),
        **_percentiles("sextant_update", t_robust),
        "sextant_chunks": robust.chunks.size,
        **_percentiles("thesis_solve", t_thesis),
        "thesis_chunks": thesis.chunks.size,
    }


def map_memory(side_m: float, floors: int) -> dict[str, float]:
    objects = ObjectMap(MODEL, ObjectMapConfig(cell_m=0.25, tile_cells=64))
    tracemalloc.start()
    for floor in range(floors):
        for y in np.arange(0.0, side_m, 20.0):
            xs = np.arange(0.0, side_m, 2.0)
            for x in xs:
                objects.add(np.array([x, y, 0.5]), floor, -70.0)
        objects.flush()
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return {
        "side_m": side_m,
        "floors": floors,
        "map_bytes": objects.nbytes,
        "map_mb_per_floor": objects.nbytes / floors / 1e6,
        "tiles": len(objects.tiles),
        "excluded_tiles": len(objects.excluded),
        "peak_traced_mb": peak / 1e6,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--json", help="write the figures here")
    parser.add_argument("--big", action="store_true", help="also 1 x 1 km x 3 floors (slow)")
    args = parser.parse_args()
    load_before = os.getloadavg()
    grid = room_grid()
    updates = [update_times(n) for n in (4000, 16000)] + [update_times(16000, walls=grid)]
    result = {"update": updates, "map": [map_memory(200.0, 1)]}
    result["conditions"] = {
        "load_average_before": load_before,
        "load_average_after": os.getloadavg(),
        "cpu_count": os.cpu_count(),
        "model": dataclasses.asdict(MODEL),
        "data": "random walk over 200 x 200 m, 0.5 m per scan, model RSSI + 6 dB noise",
    }
    if args.big:
        result["map"].append(map_memory(1000.0, 3))
    for row in result["update"]:
        print(
            f"{row['measurements']:>6} meas, {row['map_walls']:>4} map walls: "
            f"sextant {row['sextant_update_ms_median']:.2f} ms "
            f"(p99 {row['sextant_update_ms_p99']:.2f}; CPU {row['sextant_update_cpu_ms_median']:.2f}, "
            f"p99 {row['sextant_update_cpu_ms_p99']:.2f}) | thesis {row['thesis_solve_ms_median']:.1f} ms "
            f"(CPU {row['thesis_solve_cpu_ms_median']:.1f})"
        )
    for row in result["map"]:
        print(
            f"map {row['side_m']:.0f} m x {row['floors']} floors: {row['map_mb_per_floor']:.2f} MB per floor"
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=2)


if __name__ == "__main__":
    main()
