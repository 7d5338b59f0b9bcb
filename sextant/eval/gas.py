"""``sextant eval gas``: CO2 sources in the urban plant found by the fleet's SCD30s (seed 002 §4.3, §6.3.3).

The plant, routes, noisy-truth poses and lock-step run are those of :mod:`sextant.eval.rf` (urban).
The gas was released ``DriveConfig.start_s`` before the robots set off (``GasPlume.spin_up``); each
robot's SCD30 (``sim.co2.Co2Sensor``: 2 s interval, 20 s lag, unit offset and gain, noise) reads the
shared plume at its true position. The base merges gas detections by place and reports at most
``FusionConfig.gas_guesses``. A real source is scored when a reported point lies within 5 m of it on
its floor; a decoy (a weak release below the 2000 ppm scoring level) found or any report near no real
source is a false detection. Failures are listed with their reasons.
"""

from __future__ import annotations

import argparse
import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from google.protobuf.message import Message

from sextant.drivers.sim.co2 import Co2Sensor, Co2SensorConfig, GasPlume, GasSource, PlumeConfig
from sextant.eval.rf import (
    NS,
    ROUTE_RULES,
    SCORE_M,
    DriveConfig,
    PoseNoiseConfig,
    RecordRelay,
    SensorFn,
    Trajectory,
    conditions,
    drive,
    messages,
    scene_urban,
)
from sextant.services.basestation.fusion import FleetFusion, FusionConfig
from sextant.services.bus import streams as st
from sextant.services.bus.lockstep import LockstepRunner
from sextant.services.detector.core import DetectorConfig, DetectorCore
from sextant.services.detector.gas import RULES, RoomMap

log = logging.getLogger(__name__)

HELP = "gas search: CO2 sources in the urban plant, detections within 5 m, false detections (issue 7)"


@dataclass
class GasRun:
    seed: int
    sources: int
    scored: int
    false_detections: int
    reports: int
    failures: list[dict[str, Any]]
    errors_m: list[float]
    wall_s: float
    false_reports: list[dict[str, Any]] = field(default_factory=list)
    """Each false detection with where it was and the source nearest to it."""


def co2_sensor(plume: GasPlume, seed: int, height_m: float) -> SensorFn:
    """Per robot an SCD30 unit of its own, read every 2 s (the sensor keeps its own schedule)."""
    sensors: dict[str, Co2Sensor] = {}
    next_ns: dict[str, int] = {}

    def sense(robot: str, traj: Trajectory, i: int) -> list[tuple[str, Message]]:
        stamp = int(traj.stamp_ns[i])
        if robot not in sensors:
            rng = np.random.default_rng([seed, 13, int(robot[1:]) if robot[1:].isdigit() else 0])
            sensors[robot], next_ns[robot] = Co2Sensor(plume, Co2SensorConfig(), rng), stamp
        if stamp < next_ns[robot]:
            return []
        next_ns[robot] = stamp + int(Co2SensorConfig().scd30.measurement_interval_s * NS)
        x, y, _ = traj.truth_m[i]
        reading = sensors[robot].measure(stamp, float(x), float(y), int(traj.floor[i]), height_m)
        reading.header.robot = robot
        return [(st.robot_key(robot, "co2"), reading)]

    return sense


def run_once(
    seed: int,
    noise: PoseNoiseConfig,
    drive_cfg: DriveConfig,
    detector: DetectorConfig,
    routes: str = "explore",
) -> GasRun:
    wall0 = time.perf_counter()
    scene = scene_urban(seed, routes=routes)
    sources = [
        GasSource(g["name"], g["x_m"], g["y_m"], g["floor"], g["emission_ppm_m2_per_s"]) for g in scene.gas
    ]
    plume = GasPlume(sources, scene.walls, PlumeConfig())
    plume.spin_up(drive_cfg.start_s)
    plume.advance_to(int(drive_cfg.start_s * NS))
    rng = np.random.default_rng([seed, 3])
    trajectories = {r: drive(route, scene, drive_cfg, noise, rng) for r, route in scene.routes.items()}
    rooms = RoomMap(scene.map_walls)  # the given map's rooms (emission rule), never the world's
    cores = [DetectorCore(r, detector, rooms=rooms) for r in trajectories]
    fusion = FleetFusion(FusionConfig())
    runner = LockstepRunner([*cores, RecordRelay(), fusion])
    sensor = co2_sensor(plume, seed, drive_cfg.antenna_height_m)
    for key, msg in messages(scene, trajectories, [sensor], noise):
        for _ in runner.run([(key, msg)]):
            pass
    return score(seed, scene.gas, fusion.report()["gas"], time.perf_counter() - wall0)


def score(seed: int, truth: list[dict[str, Any]], reports: list, wall_s: float) -> GasRun:
    """Each report is matched to the nearest source on its floor; only real sources within 5 m score."""
    real = [g for g in truth if not g.get("decoy")]
    found: dict[str, float] = {}
    false: list[dict[str, Any]] = []
    for det in reports:
        xy = np.array([det.position.x_m, det.position.y_m])
        same_floor = [g for g in truth if g["floor"] == det.floor]
        dist = [float(np.linalg.norm(xy - np.array([g["x_m"], g["y_m"]]))) for g in same_floor]
        k = int(np.argmin(dist)) if dist else -1
        if k < 0 or dist[k] > SCORE_M or same_floor[k].get("decoy"):
            nearest = (
                f"nearest source {same_floor[k]['name']}{' (decoy)' if same_floor[k].get('decoy') else ''}"
                f" at {dist[k]:.1f} m"
                if k >= 0
                else "no source on its floor"
            )
            where = f"({xy[0]:.1f}, {xy[1]:.1f}) floor {det.floor}"
            false.append({"seed": seed, "reason": f"false detection at {where}: {nearest}; {det.note}"})
            continue
        name = same_floor[k]["name"]
        found[name] = min(found.get(name, np.inf), dist[k])
    failures = [
        {"seed": seed, "source": g["name"], "room": g["room"], "reason": "not detected within 5 m"}
        for g in real
        if g["name"] not in found
    ]
    errors = sorted(found.values())
    return GasRun(seed, len(real), len(found), len(false), len(reports), failures, errors, wall_s, false)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--runs", type=int, default=3, help="seeds from --first-seed")
    p.add_argument("--first-seed", type=int, default=1000, help="reported figures use seeds >= 1000")
    p.add_argument("--json", required=True, type=Path, help="metrics output")
    p.add_argument("--routes", choices=ROUTE_RULES, default="explore", help="robots' routes (see eval.rf)")
    p.add_argument(
        "--gas-rule", choices=RULES, default=DetectorConfig().gas_rule, help="detection rule (GasConfig.rule)"
    )
    p.add_argument(
        "--gas-emission-ppm-m2",
        type=float,
        default=DetectorConfig().gas_emission_threshold_ppm_m2,
        help="emission rule: threshold on rise x map-room area, ppm m2 (gas_emission_threshold_ppm_m2)",
    )
    p.add_argument(
        "--gas-room-radius-m",
        type=float,
        default=DetectorConfig().gas_room_radius_m,
        help="emission rule: the room floor counted around a reading (gas_room_radius_m)",
    )


def run(args: argparse.Namespace) -> int:
    seeds = list(range(args.first_seed, args.first_seed + args.runs))
    if any(s < 1000 for s in seeds):
        log.warning("seeds below 1000 are for tuning: these figures must not be reported")
    noise, drive_cfg = PoseNoiseConfig(), DriveConfig()
    detector = DetectorConfig(
        gas_rule=args.gas_rule,
        gas_emission_threshold_ppm_m2=args.gas_emission_ppm_m2,
        gas_room_radius_m=args.gas_room_radius_m,
    )
    wall0 = time.perf_counter()
    runs = [run_once(s, noise, drive_cfg, detector, args.routes) for s in seeds]
    sources = sum(r.sources for r in runs)
    scored = sum(r.scored for r in runs)
    fraction = [r.scored / r.sources for r in runs if r.sources]
    out: dict[str, Any] = {
        "sources": sources,
        "scored": scored,
        "scored_fraction": scored / sources if sources else float("nan"),
        "false_detections": sum(r.false_detections for r in runs),
        "reports": sum(r.reports for r in runs),
        "seed_scored_fraction": {"mean": float(np.mean(fraction)), "std": float(np.std(fraction))},
        "errors_m": [e for r in runs for e in r.errors_m],
        "failures": [f for r in runs for f in r.failures],
        "false_reports": [f for r in runs for f in r.false_reports],
        "per_seed": [r.__dict__ for r in runs],
    }
    out["conditions"] = conditions(
        seeds,
        time.perf_counter() - wall0,
        args.routes,
        pose_noise=noise,
        drive=drive_cfg,
        detector=detector,
        plume=PlumeConfig(),
        co2=Co2SensorConfig(),
    )
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=2, default=float))
    print(f"{'seed':>6}{'sources':>9}{'scored':>8}{'false':>7}{'reports':>9}")
    for r in runs:
        print(f"{r.seed:>6}{r.sources:>9}{r.scored:>8}{r.false_detections:>7}{r.reports:>9}")
    print(f"{'all':>6}{sources:>9}{scored:>8}{out['false_detections']:>7}{out['reports']:>9}")
    return 0
