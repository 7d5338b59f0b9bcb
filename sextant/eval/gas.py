"""``sextant eval gas``: CO2 sources in the urban plant found by the fleet's SCD30s (seed 002 §4.3, §6.3.3).

The plant, routes, noisy-truth poses and lock-step run are those of :mod:`sextant.eval.rf` (urban),
but the robots are driven one pose at a time (``Follower``), so a route can react to the detector: a
robot whose gas detector asks for a survey of a big room (a ``SurveyRequest`` on its ``survey``
stream, as the service sends it) gets the sweep its route planner answers (``Explorer.survey``) and
then goes on with its route (``--no-survey``: the requests go unanswered, the routes as planned).
The gas was released ``DriveConfig.start_s`` before the robots set off (``GasPlume.spin_up``); each
robot's SCD30 (``sim.co2.Co2Sensor``: 2 s interval, 20 s lag, unit offset and gain, noise) reads the
shared plume at its true position. The base merges gas detections by place and reports at most
``FusionConfig.gas_guesses``. A real source is scored when a reported point lies within 5 m of it on
its floor; a decoy (a weak release below the 2000 ppm scoring level) found or any report near no real
source is a false detection. Failures are listed with their reasons.
"""

from __future__ import annotations

import argparse
import itertools
import json
import logging
import math
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from google.protobuf.message import Message

from sextant.drivers.sim.co2 import Co2Sensor, Co2SensorConfig, GasPlume, GasSource, PlumeConfig
from sextant.eval.explore import ExploreConfig, Explorer
from sextant.eval.rf import (
    NS,
    ROUTE_RULES,
    SCORE_M,
    DriveConfig,
    PoseNoiseConfig,
    RecordRelay,
    Scene,
    SensorFn,
    Trajectory,
    Waypoint,
    conditions,
    pose_message,
    scene_urban,
)
from sextant.schemas.estimation_pb2 import SurveyRequest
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
    surveys: list[dict[str, Any]] = field(default_factory=list)
    """Each survey a detector asked for: robot, where, and the length of the sweep driven (m)."""
    route_m: dict[str, float] = field(default_factory=dict)
    """Per robot, the length driven (m), surveys included."""


class Follower:
    """One robot driving its waypoints at ``speed_mps``, one pose per tick, as ``rf.drive`` does in one
    go (dwelling where asked, the floor changing on arrival, the pose truth + drift + white noise),
    that can take a detour at any tick and then goes on from where it left its route."""

    def __init__(
        self, route: list[Waypoint], scene: Scene, drive_cfg: DriveConfig, noise: PoseNoiseConfig,
        rng: np.random.Generator,
    ) -> None:  # fmt: skip
        self.scene, self.cfg, self.noise, self.rng = scene, drive_cfg, noise, rng
        self.dt_s = 1.0 / noise.rate_hz
        self.here: tuple[int, float, float] = (route[0][0], route[0][1], route[0][2]) if route else (0, 0, 0)
        self.pending: deque[tuple[int, float, float]] = deque(
            itertools.chain.from_iterable(self._leg(a, b) for a, b in itertools.pairwise(route))
        )
        self.tick = 0 if route else -1
        self.last_tick = int(drive_cfg.budget_s / self.dt_s)
        self.drift_m = np.zeros(2)
        self.driven_m = 0.0

    def _leg(self, a: Waypoint, b: Waypoint) -> list[tuple[int, float, float]]:
        """The poses from waypoint ``a`` to ``b`` and the dwell at ``b`` (``rf.drive``'s sampling)."""
        (f0, x0, y0, _), (f1, x1, y1, dwell_s) = a, b
        n = max(1, int(math.hypot(x1 - x0, y1 - y0) / (self.cfg.speed_mps * self.dt_s)))
        at = [(x0 + (x1 - x0) * k / n, y0 + (y1 - y0) * k / n) for k in range(1, n + 1)]
        out = [(f1 if k == n else f0, *at[k - 1]) for k in range(1, n + 1)]
        return out + [(f1, x1, y1)] * int(dwell_s / self.dt_s)

    def detour(self, waypoints: list[Waypoint]) -> float:
        """Drive ``waypoints`` from here before the rest of the route, and come back here; returns the
        detour's length (m)."""
        if not waypoints:
            return 0.0
        f, x, y = self.here
        path = [(f, x, y, 0.0), *waypoints, (f, x, y, 0.0)]
        legs = [p for a, b in itertools.pairwise(path) for p in self._leg(a, b)]
        self.pending.extendleft(reversed(legs))
        return float(sum(math.hypot(b[1] - a[1], b[2] - a[2]) for a, b in itertools.pairwise(path)))

    def step(self) -> Trajectory | None:
        """The next pose (a one-sample ``Trajectory``), or ``None`` when the route or the budget is done."""
        if self.tick < 0 or self.tick > self.last_tick or (self.tick > 0 and not self.pending):
            return None
        if self.tick > 0:
            nxt = self.pending.popleft()
            step_m = math.hypot(nxt[1] - self.here[1], nxt[2] - self.here[2])
            self.driven_m += step_m
            self.drift_m += self.rng.normal(size=2) * self.noise.drift_m_per_sqrt_m * math.sqrt(step_m)
            self.here = nxt
        f, x, y = self.here
        truth = np.array([[x, y, self.scene.elevation_m[f] + self.cfg.antenna_height_m]])
        pose = truth.copy()
        pose[0, :2] += self.drift_m + self.rng.normal(0.0, self.noise.white_sigma_m, size=2)
        stamp = int(self.cfg.start_s * NS) + int(self.tick * self.dt_s * NS)
        self.tick += 1
        return Trajectory(np.array([stamp], np.int64), truth, np.array([f]), pose)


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
    survey: bool = True,
) -> GasRun:
    wall0 = time.perf_counter()
    scene = scene_urban(seed, routes=routes)
    sources = [
        GasSource(g["name"], g["x_m"], g["y_m"], g["floor"], g["emission_ppm_m2_per_s"]) for g in scene.gas
    ]
    plume = GasPlume(sources, scene.walls, PlumeConfig())
    plume.spin_up(drive_cfg.start_s)
    plume.advance_to(int(drive_cfg.start_s * NS))
    robots = sorted(scene.routes)
    followers = {
        r: Follower(scene.routes[r], scene, drive_cfg, noise, np.random.default_rng([seed, 3, k]))
        for k, r in enumerate(robots)
    }
    rooms = RoomMap(scene.map_walls)  # the given map's rooms (emission rule), never the world's
    cores = {r: DetectorCore(r, detector, rooms=rooms) for r in robots}
    fusion = FleetFusion(FusionConfig())
    runner = LockstepRunner([*cores.values(), RecordRelay(), fusion])
    sensor = co2_sensor(plume, seed, drive_cfg.antenna_height_m)
    surveys: list[dict[str, Any]] = []
    active = list(robots)
    closest: dict[str, tuple[float, str]] = {}
    while active:
        for r in list(active):  # one tick of every robot, in stamp order as rf.messages merges them
            sample = followers[r].step()
            if sample is None:
                active.remove(r)
                continue
            approach(closest, scene.gas, r, sample)
            batch = [(st.robot_key(r, "pose"), pose_message(r, sample, 0, noise.white_sigma_m))]
            asked = [m for _, m in runner.run(batch + sensor(r, sample, 0)) if isinstance(m, SurveyRequest)]
            if survey and scene.planner is not None:
                surveys += answer_surveys(asked, followers, scene.planner)
    result = score(seed, scene.gas, fusion.report()["gas"], time.perf_counter() - wall0, closest)
    result.surveys = surveys
    result.route_m = {r: round(f.driven_m, 1) for r, f in followers.items()}
    return result


def approach(
    closest: dict[str, tuple[float, str]], sources: list[dict[str, Any]], robot: str, at: Trajectory
) -> None:
    """The evaluator's record of how near each source a robot came (truth; no service sees it)."""
    x, y, _ = at.truth_m[0]
    for g in sources:
        if g["floor"] == int(at.floor[0]):
            d = math.hypot(x - g["x_m"], y - g["y_m"])
            if d < closest.get(g["name"], (math.inf, ""))[0]:
                closest[g["name"]] = (d, robot)


def answer_surveys(
    requests: list[SurveyRequest], followers: dict[str, Follower], planner: Explorer
) -> list[dict[str, Any]]:
    """The robots' explore service answering the survey requests their detectors sent (the
    ``survey`` stream's messages) with sweeps."""
    out = []
    for req in requests:
        robot, follower = req.header.robot, followers[req.header.robot]
        sweep = planner.survey((req.floor, req.x_m, req.y_m), follower.here, req.radius_m)
        length_m = follower.detour(sweep)
        out.append({
            "robot": robot, "floor": req.floor, "x_m": round(req.x_m, 2), "y_m": round(req.y_m, 2),
            "radius_m": req.radius_m, "stops": sum(1 for w in sweep if w[3] > 0.0),
            "sweep_m": round(length_m, 1),
        })  # fmt: skip
    return out


def score(
    seed: int,
    truth: list[dict[str, Any]],
    reports: list,
    wall_s: float,
    closest: dict[str, tuple[float, str]] | None = None,
) -> GasRun:
    """Each report is matched to the nearest source on its floor; only real sources within 5 m score.
    ``closest``: per source, the nearest any robot came to it (m, robot), named in its failure."""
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

    def missed(name: str) -> str:
        if closest is None or name not in closest:
            return "not detected within 5 m"
        return f"not detected within 5 m; closest approach {closest[name][0]:.1f} m ({closest[name][1]})"

    failures = [
        {"seed": seed, "source": g["name"], "room": g["room"], "reason": missed(g["name"])}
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
        "--gas-deconvolve",
        action=argparse.BooleanOptionalAction,
        default=DetectorConfig().gas_deconvolve,
        help="invert the SCD30's lag before the rule (gas_deconvolve)",
    )
    p.add_argument(
        "--no-survey",
        dest="survey",
        action="store_false",
        help="leave the detectors' survey requests unanswered (routes driven as planned)",
    )
    p.add_argument(
        "--gas-rule",
        choices=("auto", *RULES),
        default=DetectorConfig().gas_rule,
        help="detection rule (DetectorConfig.gas_rule; auto: emission, the robots have the map's rooms)",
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
        gas_deconvolve=args.gas_deconvolve,
    )
    wall0 = time.perf_counter()
    runs = [run_once(s, noise, drive_cfg, detector, args.routes, args.survey) for s in seeds]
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
        "surveys": sum(len(r.surveys) for r in runs),
        "route_m": {"mean": float(np.mean([v for r in runs for v in r.route_m.values()]))},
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
    out["conditions"]["gas_rule_in_effect"] = detector.gas(have_rooms=True).rule  # the map's rooms are given
    out["conditions"]["survey"] = (
        "answered: a detector's survey request gets its robot the explore planner's sweep of the map room "
        f"(stops {ExploreConfig().survey_spacing_m} m apart, {ExploreConfig().survey_dwell_s} s each), "
        "or for a corridor's or hall's detection a stop in each map room within the request's radius"
        if args.survey
        else "requests unanswered: routes driven as planned"
    )
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=2, default=float))
    print(f"{'seed':>6}{'sources':>9}{'scored':>8}{'false':>7}{'reports':>9}{'surveys':>9}{'route m':>9}")
    for r in runs:
        route = np.mean(list(r.route_m.values()))
        print(
            f"{r.seed:>6}{r.sources:>9}{r.scored:>8}{r.false_detections:>7}{r.reports:>9}"
            f"{len(r.surveys):>9}{route:>9.0f}"
        )
    print(
        f"{'all':>6}{sources:>9}{scored:>8}{out['false_detections']:>7}{out['reports']:>9}"
        f"{out['surveys']:>9}{out['route_m']['mean']:>9.0f}"
    )
    return 0
