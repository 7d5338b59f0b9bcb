"""Docking benchmark: frames per second of the docking core (JPEG decode, marker detection, edge fit,
pose, filter, control) at 640×480 on one core, and its latency from a frame to its velocity command.

Frames are rendered first (the simulated C930 on an approach from 2.2 m to 1.3 m, 30 lux, motion
blur on), with the 100 Hz IMU and 20 Hz odometry between them; then only the core is timed, with
OpenCV and BLAS held to one thread. Latency is the time ``handle(frame)`` takes to return the
``cmd_vel``: the bus adds its own (``python benchmarks/bus.py``).

    python benchmarks/docking.py [--frames 250] [--json OUT]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from sextant.drivers.sim.camera import DockingCamera, DockingSceneConfig, lighting_for_lux  # noqa: E402
from sextant.paths import git_commit  # noqa: E402
from sextant.schemas import Header, Imu, WheelOdometry  # noqa: E402
from sextant.services.docking.core import DockingConfig, DockingCore, Phase  # noqa: E402
from sextant.services.docking.simulation import d_to_world  # noqa: E402
from sextant.world.geometry import Pose2  # noqa: E402

FRAME_NS = 40_000_000  # 25 FPS
SPEED_MPS = 0.25


def approach(frames: int, seed: int) -> list[tuple[str, object]]:
    """Messages of a straight approach along the line, 40 mm off it and 3° askew, with motion blur
    (the frames do not follow the core's commands: they only have to be real frames to work on)."""
    camera = DockingCamera(DockingSceneConfig(), np.random.default_rng(seed), lighting=lighting_for_lux(30.0))
    rng = np.random.default_rng(seed + 1)
    out: list[tuple[str, object]] = []
    for k in range(frames):
        stamp = (k + 1) * FRAME_NS
        moving = k >= frames // 5
        x = 2.2 - (SPEED_MPS * (k - frames // 5) * FRAME_NS * 1e-9 if moving else 0.0)
        pose = d_to_world(Pose2(max(x, 1.3), 0.0755, math.pi + math.radians(3.0)))
        for i in range(4):
            imu_stamp = stamp - FRAME_NS + (i + 1) * FRAME_NS // 4
            rate = float(rng.normal(0.0, 0.002))
            out.append(("sx/r1/imu", Imu(header=Header(stamp_ns=imu_stamp), angular_velocity_z_radps=rate)))
        v = SPEED_MPS if moving else 0.0
        out.append(("sx/r1/odom", WheelOdometry(header=Header(stamp_ns=stamp - 1), linear_mps=v)))
        out.append(("sx/r1/camera", camera.measure(stamp, pose, v, 0.0)))
    return out


def run_core(messages: list[tuple[str, object]]) -> dict:
    core = DockingCore("r1", DockingConfig())
    wall_s: list[float] = []
    cpu_s: list[float] = []
    t0, c0 = time.perf_counter(), time.thread_time()
    frames = 0
    for key, msg in messages:
        if core.phase in (Phase.DONE, Phase.FAILED):
            break  # a finished core skips frames: they would flatter the rate
        frames += key.endswith("/camera")
        start, cpu = time.perf_counter(), time.thread_time()
        out = core.handle(key, msg)  # type: ignore[arg-type]
        if key.endswith("/camera") and any(o.stream == "cmd_vel" for o in out):
            wall_s.append(time.perf_counter() - start)
            cpu_s.append(time.thread_time() - cpu)
    total_wall_s, total_cpu_s = time.perf_counter() - t0, time.thread_time() - c0
    result: dict = {
        "frames": frames,
        "frames_with_command": len(wall_s),
        "fps_wall": frames / total_wall_s,
        "fps_cpu": frames / total_cpu_s,
        "marker_seen_fraction": sum(t.seen for t in core.trace) / max(len(core.trace), 1),
    }
    for name, values in (("wall", wall_s), ("cpu", cpu_s)):
        ms = np.array(values) * 1e3
        for q in (50, 99):
            result[f"latency_{name}_ms_p{q}"] = float(np.percentile(ms, q)) if ms.size else math.nan
    return result


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--frames", type=int, default=250)
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    cv2.setNumThreads(1)
    messages = approach(args.frames, args.seed)
    result = run_core(messages)
    print(f"{'clock':6} {'frames':>7} {'FPS':>8} {'latency p50 ms':>15} {'p99 ms':>8}")
    for name in ("wall", "cpu"):
        print(
            f"{name:6} {result['frames']:7d} {result['fps_' + name]:8.1f}"
            f" {result[f'latency_{name}_ms_p50']:15.2f} {result[f'latency_{name}_ms_p99']:8.2f}"
        )
    print(
        f"marker seen in {result['marker_seen_fraction']:.1%} of frames;"
        f" load average {os.getloadavg()[0]:.1f}"
    )
    print(
        "targets: >= 150 FPS on one core, latency < 10 ms (cpu: this thread's CPU time, for a loaded machine)"
    )
    if args.json:
        conditions = {
            "seed": args.seed,
            "resolution": "640x480 JPEG (quality 80)",
            "threads": "OpenCV and BLAS: 1",
            "lux": 30.0,
            "git_commit": git_commit(),
            "python": sys.version.split()[0],
            "opencv": cv2.__version__,
            "cpu_count": os.cpu_count(),
            "load_average_1min": os.getloadavg()[0],
        }
        args.json.write_text(json.dumps({"result": result, "conditions": conditions}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
