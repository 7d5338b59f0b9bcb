"""``sextant eval docking`` and ``sextant eval marker``: the seed's docking and marker-selection experiments.

Docking: the seed's start points (left, centre, right at ±100 mm / ±10°, three each) and random starts
inside that envelope, lux drawn from 7–90, each run with Sextant's fusion and with the seed's raw-ArUco
baseline (legacy pose, no fusion) on the same seeds. Marker: recognition rate at 2 m per margin ×
material × lux (the seed's Figure 10); the simulated sensor is easier than the seed's, so its thin-margin
failures are not reproduced (label the figure so).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict
from pathlib import Path

import numpy as np

from sextant.drivers.sim.camera import DockingCamera, DockingSceneConfig, MarkerConfig, lighting_for_lux
from sextant.drivers.sim.inertial import ImuConfig
from sextant.errors import CommandError
from sextant.eval import plots
from sextant.paths import git_commit
from sextant.services.docking.core import DockingConfig
from sextant.services.docking.markers import MarkerDetectorConfig, MarkerPoseEstimator
from sextant.services.docking.simulation import DOCKING_ROBOT, Scenario, d_to_world, run_docking
from sextant.world.geometry import Pose2

HELP = "simulated dockings from the hand-over envelope over 7-90 lux (seed 003)"
SEED_STARTS = [(-0.1, -10.0), (0.0, 0.0), (0.1, 10.0)]
VARIANTS = {
    "sextant": ("pose", "ippe_square"),
    "seed_amel": ("amel", "legacy"),
    "seed_raw_aruco": ("raw", "legacy"),
}
"""Name -> (fusion, pose method): Sextant's, the seed's AMEL, the seed's raw-ArUco baseline."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--runs", type=int, default=9, help="runs (the first 9 are the seed's start points)")
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument(
        "--variants",
        default=",".join(VARIANTS),
        help=f"comma-separated of {', '.join(VARIANTS)} (default: all, side by side)",
    )
    parser.add_argument("--json", help="write the metrics here (and <stem>-<variant>.png: Figures 13-16)")


def scenarios(runs: int, seed: int) -> list[Scenario]:
    rng = np.random.default_rng(seed)
    out = []
    for i in range(runs):
        if i < 9:
            lateral_m, yaw_deg = SEED_STARTS[i // 3]
            lateral_m, yaw_deg = lateral_m, yaw_deg if lateral_m else 0.0
        else:
            lateral_m, yaw_deg = rng.uniform(-0.1, 0.1), rng.uniform(-10.0, 10.0)
        out.append(
            Scenario(lateral_m, math.radians(yaw_deg), lux=float(rng.uniform(7.0, 90.0)), seed=seed + i)
        )
    return out


def _one(args: tuple[Scenario, str, str]) -> dict:
    s, fusion, method = args
    config = DockingConfig(fusion=fusion, marker=MarkerDetectorConfig(pose_method=method))
    r = run_docking(s, config)
    return {
        "seed": s.seed,
        "start_lateral_mm": round(s.lateral_m * 1e3, 1),
        "start_yaw_deg": round(math.degrees(s.yaw_rad), 2),
        "lux": round(s.lux, 1),
        "outcome": r.outcome,
        "time_s": r.duration_s,
        "along_mm": round(r.along_mm, 2),
        "lateral_mm": round(r.lateral_mm, 2),
        "yaw_deg": round(r.yaw_deg, 3),
        "success": bool(r.success),
        "_trace": _trace(r),
    }


def _trace(r) -> list[list[float]]:
    """Per frame: time (s), raw and fused marker pose in the camera frame, robot pose in the marker's."""
    t0 = min((f.stamp_ns for f in r.core.trace), default=0)
    nan3 = [math.nan] * 3

    def xyy(p: Pose2 | None) -> list[float]:
        return [p.x_m, p.y_m, p.yaw_rad] if p is not None else nan3

    return [
        [(f.stamp_ns - t0) / 1e9, *xyy(f.raw_camera_from_marker), *xyy(f.fused_camera_from_marker),
         *xyy(f.robot_in_marker)]
        for f in r.core.trace
    ]  # fmt: skip


def write_plots(path: Path, rows: list[dict]) -> None:
    """The seed's Figures 13-16 for one variant: raw vs fused in the camera frame, the robot's path in
    the marker frame, yaw raw vs fused over time, and the arrival errors."""
    grey, blue, red = (170, 170, 170), (180, 110, 40), (40, 40, 200)
    cam, path_xy, yaw_t, yaw_f = [], [], [], []
    for row in rows:
        tr = np.array(row["_trace"], float).reshape(-1, 10)
        cam += [(tr[:, [1, 2]], grey, "dots"), (tr[:, [4, 5]], blue, "line")]
        path_xy.append((tr[:, [7, 8]], blue, "line"))
        off = (np.degrees(tr[:, [3, 6]]) + 360.0) % 360.0 - 180.0  # the marker faces the camera: 180 deg
        yaw_t += [(np.c_[tr[:, 0], off[:, 0]], grey, "dots")]
        yaw_f += [(np.c_[tr[:, 0], off[:, 1]], blue, "line")]
    arrived = np.array([[r["lateral_mm"], r["yaw_deg"]] for r in rows if r["outcome"] == "arrived"])
    plots.write_panels(
        path,
        [
            plots.xy_panel(cam, "marker in the camera frame: raw (grey) vs fused", "x m", "y m"),
            plots.xy_panel(path_xy, "robot in the marker frame", "x m", "y m"),
            plots.xy_panel(yaw_t + yaw_f, "marker yaw - 180 deg: raw (grey) vs fused", "t s", "deg"),
            plots.xy_panel([(arrived.reshape(-1, 2), red, "dots")], "arrival", "lateral mm", "yaw deg"),
        ],
    )


def summarise(rows: list[dict]) -> dict:
    arrived = [r for r in rows if r["outcome"] == "arrived"]
    pos = np.array([[r["along_mm"], r["lateral_mm"]] for r in arrived]) if arrived else np.zeros((0, 2))
    yaw = np.array([r["yaw_deg"] for r in arrived])
    n = len(rows)
    return {
        "runs": n,
        "success_rate": sum(r["success"] for r in rows) / n if n else math.nan,
        "pos_std_mm": float(pos.std(axis=0).max()) if len(pos) > 1 else math.nan,
        "lateral_std_mm": float(pos[:, 1].std()) if len(pos) > 1 else math.nan,
        "along_std_mm": float(pos[:, 0].std()) if len(pos) > 1 else math.nan,
        "pos_max_mm": float(np.abs(pos).max()) if len(pos) else math.nan,
        "yaw_std_deg": float(yaw.std()) if len(yaw) > 1 else math.nan,
        "yaw_max_deg": float(np.abs(yaw).max()) if len(yaw) else math.nan,
        "max_time_s": max((r["time_s"] for r in arrived), default=math.nan),
        "failures": [{"seed": r["seed"], "outcome": r["outcome"]} for r in rows if not r["success"]],
        "per_run": rows,
    }


def run(args: argparse.Namespace) -> int:
    t0 = time.time()
    cases = scenarios(args.runs, args.seed)
    names = [v.strip() for v in args.variants.split(",") if v.strip()]
    unknown = [v for v in names if v not in VARIANTS]
    if unknown or "sextant" not in names:
        raise CommandError(
            f"--variants: {', '.join(unknown) or 'sextant missing'}; known: {', '.join(VARIANTS)}"
        )
    variants = {name: VARIANTS[name] for name in names}
    result: dict = {}
    with ProcessPoolExecutor(args.workers) as pool:
        for name, (fusion, method) in variants.items():
            rows = list(pool.map(_one, [(s, fusion, method) for s in cases]))
            if args.json:
                write_plots(Path(args.json).with_name(f"{Path(args.json).stem}-{name}.png"), rows)
            for row in rows:
                del row["_trace"]
            result[name] = summarise(rows)
    result.update(
        {
            k: result["sextant"][k]
            for k in (
                "runs",
                "success_rate",
                "pos_std_mm",
                "pos_max_mm",
                "yaw_std_deg",
                "yaw_max_deg",
                "max_time_s",
            )
        }
    )
    result["conditions"] = {
        "seeds": [s.seed for s in cases],
        "variants": list(variants),
        "git_commit": git_commit(),
        "git_dirty": "not checked (uncommitted changes are possible)",
        "imaging": asdict(cases[0].imaging),
        "imu": asdict(ImuConfig()),
        "robot": asdict(DOCKING_ROBOT),
        "docking": asdict(DockingConfig()),
        "camera_exposure": "metered on the marker by the docking core (sextant variant and baselines alike)",
        "lux_regimes": "below 20 lux a soft shadow across the marker; above 60 lux a lamp behind the camera",
        "lux_range": [7.0, 90.0],
        "success_window": "|along|,|lateral| <= 50 mm, |yaw| <= 6 deg, arrived within 20 s",
        "pos_std_mm": "max over along-track and lateral std of the arrival error",
        "wall_time_s": round(time.time() - t0, 1),
    }
    print(
        f"{'variant':16} {'success':>8} {'lat std':>8} {'along std':>9}"
        f" {'yaw std':>8} {'pos max':>8} {'yaw max':>8}"
    )
    for name in variants:
        m = result[name]
        print(
            f"{name:16} {m['success_rate']:8.2%} {m['lateral_std_mm']:8.1f} {m['along_std_mm']:9.1f}"
            f" {m['yaw_std_deg']:8.2f} {m['pos_max_mm']:8.1f} {m['yaw_max_deg']:8.2f}"
        )
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(result, f, indent=2, default=float)
    return 0


def recognition_rate(margin_m: float, material: str, lux: float, frames: int, seed: int) -> float:
    """Fraction of frames at 2 m in which the marker is recognised (the seed's §V-A experiment)."""
    marker = MarkerConfig(margin_m=margin_m, material=material)
    camera = DockingCamera(
        DockingSceneConfig(marker=marker), np.random.default_rng(seed), lighting=lighting_for_lux(lux)
    )
    estimator = MarkerPoseEstimator(MarkerDetectorConfig(code_size_m=marker.code_size_m), camera.intrinsics)
    pose = d_to_world(Pose2(2.0 + camera.mount.x_m, -camera.mount.y_m, math.pi))
    return sum(bool(estimator.detect(camera.render(pose))) for _ in range(frames)) / frames
