"""``sextant map survey --map HALL.dxf --recording RUN.mcap --out HALL-surveyed.dxf``.

Replays a recording's odometry and scans through the hall estimator on the given map, keeps the
survey's keyframes (``survey.SurveyLog``), solves the batch and writes the map with each surveyed
entity moved (``survey.write_surveyed``). The robot's start is the recording's first initial-pose
request, else its first published pose, else ``--start``.
"""

from __future__ import annotations

import argparse
import json
import math
import tomllib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from google.protobuf.message import DecodeError, Message

from sextant import schemas
from sextant.errors import CommandError
from sextant.schemas import Header, InitialPose
from sextant.services.estimator import survey
from sextant.services.estimator.core import EstimatorConfig, EstimatorCore
from sextant.services.estimator.mapmodel import MapModel
from sextant.services.recorder.mcap_io import RecordingDamaged, read_recording
from sextant.world.map import LayerConfig, MapReadError

NEEDED = ("odom", "scan")
INPUTS = ("odom", "scan", "bumpers", "initial_pose")
START_SIGMAS = (0.2, 0.2, math.radians(5.0))  # a start taken from a pose or --start, like a click


def register(map_sub: argparse._SubParsersAction) -> None:
    p = map_sub.add_parser(
        "survey", help="learn the as-built map from a recorded drive: each wall and pillar where it stands"
    )
    p.add_argument("--map", required=True, type=Path, help="the DXF the robot localised on")
    p.add_argument("--recording", required=True, type=Path, help="MCAP with the robot's odom and scan")
    p.add_argument("--out", required=True, type=Path, help="the surveyed DXF to write")
    p.add_argument("--robot", default=None, help="the robot in the recording (default: the only one)")
    p.add_argument("--config", type=Path, help="TOML whose [estimator] table the robot ran with")
    p.add_argument("--layers", default="", help="layer names, e.g. WALLS=MyWalls,PILLARS=Columns")
    p.add_argument("--start", default="", help="x_m,y_m,yaw_rad if the recording has no pose")
    p.add_argument("--json", type=Path, help="write the survey's summary here")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    try:
        layers = LayerConfig.parse(args.layers)
        world, covs = survey.read_surveyed(args.map, layers)
    except (ValueError, OSError, MapReadError) as exc:
        raise CommandError(f"--map {args.map}: {exc}") from exc
    config = _estimator_config(args.config)
    messages = list(_messages(args.recording))
    robot = _robot(messages, args.robot, args.recording)
    core = EstimatorCore(robot, MapModel.from_world(world, covs), config)
    log = survey.SurveyLog(config)
    core.on_scan = log.add
    core.handle(f"sx/{robot}/initial_pose", _start(messages, robot, args.start, args.recording))
    for topic, msg in messages:
        parts = topic.split("/")
        if len(parts) == 3 and parts[1] == robot and parts[2] in ("odom", "scan", "bumpers"):
            core.handle(topic, msg)
    try:
        solved = survey.solve(log)
        moved = survey.write_surveyed(args.map, args.out, world, solved.shifts.values())
    except ValueError as exc:
        raise CommandError(f"{args.recording}: {exc}") from exc
    summary = _summary(solved, moved, args)
    if args.json:
        args.json.write_text(json.dumps(summary, indent=2))
    print(
        f"surveyed {summary['entities']} entities over {summary['route_m']:.0f} m "
        f"({summary['keyframes']} keyframes): median shift {summary['shift_median_mm']:.1f} mm, "
        f"median sigma left {summary['sigma_median_mm']:.1f} mm; {moved} DXF entities moved -> {args.out}"
    )
    return 0


def _estimator_config(path: Path | None) -> EstimatorConfig:
    if path is None:
        return EstimatorConfig()
    try:
        table = tomllib.loads(path.read_text()).get("estimator", {})
        return EstimatorConfig(**table)
    except (OSError, tomllib.TOMLDecodeError, TypeError, ValueError) as exc:
        raise CommandError(f"--config {path} [estimator]: {exc}") from exc


def _messages(path: Path) -> Iterator[tuple[str, Message]]:
    """The recording's robot inputs, decoded, in log-time order."""
    try:
        for rec in read_recording(path):
            if rec.topic.rsplit("/", 1)[-1] not in (*INPUTS, "pose"):
                continue
            cls = getattr(schemas, rec.type_name.rsplit(".", 1)[-1], None)
            if cls is None:
                continue
            msg = cls()
            try:
                msg.ParseFromString(rec.payload)
            except DecodeError as exc:
                raise CommandError(f"{path}: a {rec.topic} message cannot be decoded: {exc}") from exc
            yield rec.topic, msg
    except RecordingDamaged as exc:
        raise CommandError(f"{path}: {exc}") from exc
    except OSError as exc:
        raise CommandError(f"{path}: cannot read: {exc}") from exc


def _robot(messages: list[tuple[str, Message]], wanted: str | None, path: Path) -> str:
    """The robot whose odometry and scans the recording holds (a clear error if they are not there)."""
    streams: dict[str, set[str]] = {}
    for topic, _ in messages:
        parts = topic.split("/")
        if len(parts) == 3 and parts[0] == "sx":
            streams.setdefault(parts[1], set()).add(parts[2])
    robots = [wanted] if wanted else sorted(streams)
    complete = [r for r in robots if all(s in streams.get(r, ()) for s in NEEDED)]
    if len(complete) == 1:
        return complete[0]
    if not complete:
        have = "; ".join(f"{r}: {', '.join(sorted(s))}" for r, s in sorted(streams.items())) or "none"
        who = f"robot {wanted!r} does not have both" if wanted else "no robot has both"
        need = " and ".join(f"sx/<robot>/{s}" for s in NEEDED)
        raise CommandError(
            f"{path}: a survey needs {need} of one robot; {who} (streams recorded: {have};"
            " record them with `sextant record 'sx/<robot>/**'`)"
        )
    raise CommandError(f"{path}: several robots have odom and scan ({', '.join(complete)}): give --robot")


def _start(messages: list[tuple[str, Message]], robot: str, start: str, path: Path) -> InitialPose:
    for topic, msg in messages:
        if topic == f"sx/{robot}/initial_pose":
            return msg  # type: ignore[return-value]
    x = y = yaw = None
    if start:
        try:
            x, y, yaw = (float(v) for v in start.split(","))
        except ValueError:
            raise CommandError(f"--start must be x_m,y_m,yaw_rad, got {start!r}") from None
    else:
        pose = next((m for t, m in messages if t == f"sx/{robot}/pose"), None)
        if pose is None:
            raise CommandError(
                f"{path}: no sx/{robot}/initial_pose or sx/{robot}/pose to start from: give --start"
            )
        x, y, yaw = pose.x_m, pose.y_m, pose.yaw_rad  # type: ignore[attr-defined]
        stamp = pose.header.stamp_ns  # type: ignore[attr-defined]
    init = InitialPose(header=Header(stamp_ns=0 if start else stamp), x_m=x, y_m=y, yaw_rad=yaw)
    init.covariance.extend(np.diag(np.square(START_SIGMAS)).ravel().tolist())
    return init


def _summary(solved: survey.SurveyResult, moved: int, args: argparse.Namespace) -> dict[str, Any]:
    shifts = [float(np.hypot(*s.shift_m)) for s in solved.shifts.values()]
    sigmas = [s.sigma_m for s in solved.shifts.values()]
    return {
        "map": str(args.map),
        "recording": str(args.recording),
        "out": str(args.out),
        "route_m": solved.travel_m,
        "duration_s": solved.duration_s,
        "keyframes": solved.keyframes,
        "measurements": solved.measurements,
        "entities": len(solved.shifts),
        "dxf_entities_moved": moved,
        "shift_median_mm": float(np.median(shifts)) * 1000,
        "sigma_median_mm": float(np.median(sigmas)) * 1000,
        "range_bias_m": solved.bias.tolist(),
    }
