"""Hall estimator benchmark: per-scan update latency, sustained scans per second, memory over a long run.

    python benchmarks/estimator.py [--scans 3000] [--seed 0] [--json OUT]

The simulated robot (full default hall, 361-beam LMS 291 scans, full given map) drives an S-curve
through the hall; only the estimator's ``handle`` calls are timed (the simulator runs between them).
Latency per scan is the time of the call that processed it (feature extraction, factors, smoother
update, marginal covariance, pose output); ``cpu_ms`` is the CPU time of the same calls, which a
loaded machine inflates less (the 1-minute load average is recorded beside them). Memory is the
process RSS sampled along the run; a 4.5 h mission is 162 000 scans at 10 Hz (``--scans 162000``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from sextant.drivers.sim.robot import SimConfig, SimRobot
from sextant.drivers.sim.venues.common import write_venue
from sextant.drivers.sim.venues.hall import make_hall
from sextant.schemas import Header, InitialPose, VelocityCommand
from sextant.services.estimator.core import EstimatorCore
from sextant.services.estimator.mapmodel import MapModel
from sextant.world.map import read_dxf

NS = 1_000_000_000


def rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096 / 1e6


def run(scans: int, seed: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        venue = Path(tmp)
        write_venue(venue, make_hall(seed=seed))
        model = MapModel.from_world(read_dxf(venue / "map.dxf"))
        start = [200.0, 50.0, 0.0]
        robot = SimRobot(SimConfig(venue=venue, seed=seed, start=start), "r1", 0)
    core = EstimatorCore("r1", model)
    init = InitialPose(header=Header(stamp_ns=0), x_m=start[0], y_m=start[1], yaw_rad=start[2])
    init.covariance.extend(np.diag([0.01, 0.01, 0.001]).ravel().tolist())
    core.handle("sx/r1/initial_pose", init)
    latency, cpu, memory, busy_s, i = [], [], [], 0.0, 0
    while core.scans_processed < scans:
        # Loops of ~60 m: out along x and back, so the robot stays inside the hall for any length.
        turn = 0.2 if (i // 600) % 2 else -0.2
        robot.command(VelocityCommand(linear_mps=0.5, angular_radps=turn * math.sin(i / 30.0)))
        i += 1
        for stream, msg in robot.advance(robot.stamp_ns + NS // 10):
            if stream not in ("odom", "scan"):
                continue
            before = core.scans_processed
            t0, c0 = time.perf_counter(), time.thread_time()
            core.handle(f"sx/r1/{stream}", msg)
            dt = time.perf_counter() - t0
            busy_s += dt
            if core.scans_processed > before:
                latency.append(dt)
                cpu.append(time.thread_time() - c0)
                if core.scans_processed % 250 == 0:
                    memory.append((core.scans_processed, rss_mb()))
    lat_ms = np.array(latency) * 1000
    cpu_ms = np.array(cpu) * 1000
    mem = np.array(memory) if memory else np.zeros((0, 2))
    slope = float(np.polyfit(mem[:, 0], mem[:, 1], 1)[0] * 1000) if len(mem) > 3 else float("nan")
    return {
        "scans": len(latency),
        "beams_per_scan": 361,
        "map": {
            "wall_lines": len(model.walls),
            "pillars": len(model.pillars),
            "grid_points": len(model.grid_m),
        },
        "latency_ms": {
            "p50": float(np.percentile(lat_ms, 50)),
            "p99": float(np.percentile(lat_ms, 99)),
            "max": float(lat_ms.max()),
        },
        "cpu_ms": {
            "p50": float(np.percentile(cpu_ms, 50)),
            "p99": float(np.percentile(cpu_ms, 99)),
            "max": float(cpu_ms.max()),
        },
        "scans_per_s": len(latency) / busy_s,
        "scans_per_cpu_s": len(cpu) / max(float(cpu_ms.sum()) / 1000, 1e-9),
        "load_average_1min": os.getloadavg()[0],
        "rss_mb": {
            "start": float(mem[0, 1]) if len(mem) else rss_mb(),
            "end": rss_mb(),
            "slope_mb_per_1000_scans": slope,
        },
        "python": platform.python_version(),
        "machine": platform.machine(),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scans", type=int, default=3000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", type=Path)
    args = p.parse_args()
    out = run(args.scans, args.seed)
    lat = out["latency_ms"]
    mem = out["rss_mb"]
    cpu = out["cpu_ms"]
    print(
        f"{'scans':>8} {'p50 ms':>8} {'p99 ms':>8} {'max ms':>8} {'scans/s':>9} {'RSS MB':>8} {'MB/kscan':>9}"
        f" {'cpu p50':>8} {'cpu p99':>8} {'scans/cpu-s':>11} {'load':>6}"
    )
    row = f"{out['scans']:>8} {lat['p50']:>8.2f} {lat['p99']:>8.2f} {lat['max']:>8.2f}"
    row += f" {out['scans_per_s']:>9.0f}"
    row += f" {mem['end']:>8.1f} {mem['slope_mb_per_1000_scans']:>9.3f}"
    row += f" {cpu['p50']:>8.2f} {cpu['p99']:>8.2f} {out['scans_per_cpu_s']:>11.0f}"
    row += f" {out['load_average_1min']:>6.1f}"
    print(row)
    if args.json:
        args.json.write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
