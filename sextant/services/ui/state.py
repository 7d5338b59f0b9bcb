"""What the operator's page shows, gathered from the bus: poses, batteries, mission records, alerts,
detections (per robot and joint) and object heat maps.

Pure bookkeeping (no I/O, no clock: receive times are passed in); the service feeds it from Zenoh
threads under its own lock. Each part of the page (``fleet``, ``marks``, ``rf``, ``heatmap``) has a
version that changes with it, so the websocket sends a part only when it changed.
"""

from __future__ import annotations

import base64
import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from sextant.schemas import (
    Alert,
    Battery,
    Detection,
    DetectionKind,
    MarkResult,
    MissionState,
    MissionStatus,
    PoseEstimate,
    PoseStatus,
    Severity,
)
from sextant.schemas.estimation_pb2 import GlobalInitResult, ObjectHeatMap, SurveyRequest

CHI2_2DOF_95 = 5.991
"""Squared Mahalanobis radius of the 95 % ellipse of a 2-D Gaussian."""
MAX_HEATMAP_CELLS = 4_000_000
MAX_HYPOTHESES = 20
"""A global initialisation's answer shows at most this many of its poses (best first)."""


class BadMessage(ValueError):
    """A message the page cannot show; the message says which and why."""


def ellipse_95(cxx: float, cxy: float, cyy: float) -> dict[str, float]:
    """Semi-axes (m) and orientation (rad, of the major axis from +x) of the 95 % ellipse."""
    mean, diff = (cxx + cyy) / 2.0, math.hypot((cxx - cyy) / 2.0, cxy)
    major, minor = max(mean + diff, 0.0), max(mean - diff, 0.0)
    return {
        "a_m": math.sqrt(CHI2_2DOF_95 * major),
        "b_m": math.sqrt(CHI2_2DOF_95 * minor),
        "angle_rad": 0.5 * math.atan2(2.0 * cxy, cxx - cyy),
    }


def _xy_ellipse(cov: list[float], dim: int) -> dict[str, float] | None:
    if len(cov) != dim * dim or not all(math.isfinite(v) for v in cov):
        return None
    return ellipse_95(cov[0], cov[1], cov[dim + 1])


@dataclass
class RobotView:
    pose: dict[str, Any] | None = None
    pose_received_s: float | None = None
    battery: float | None = None
    mission: dict[str, Any] = field(default_factory=dict)
    marks: dict[str, dict[str, Any]] = field(default_factory=dict)
    """Mark results of the robot's current job, by point id."""
    started_ns: int = 0
    localisation_broken: bool = False
    global_init: dict[str, Any] | None = None
    """The estimator's last answer to "Find robot" (None: none asked for or the pose was set since)."""


class FleetView:
    def __init__(self, max_messages: int = 50) -> None:
        self.robots: dict[str, RobotView] = {}
        self.messages: deque[dict[str, Any]] = deque(maxlen=max_messages)
        self.detections: dict[tuple[str, str, str], dict[str, Any]] = {}
        self.heatmaps: dict[tuple[str, int], dict[str, Any]] = {}
        self.versions = {"fleet": 0, "marks": 0, "rf": 0, "heatmap": 0}

    def _touch(self, *parts: str) -> None:
        for part in parts:
            self.versions[part] += 1

    def robot(self, name: str) -> RobotView:
        return self.robots.setdefault(name, RobotView())

    def on_pose(self, robot: str, pose: PoseEstimate, received_s: float = 0.0) -> None:
        view = self.robot(robot)
        view.pose = {
            "x_m": pose.x_m, "y_m": pose.y_m, "yaw_rad": pose.yaw_rad, "floor": pose.floor,
            "covariance": list(pose.covariance), "status": PoseStatus.Name(pose.status),
            "stamp_ns": pose.header.stamp_ns, "ellipse": _xy_ellipse(list(pose.covariance), 3),
        }  # fmt: skip
        view.pose_received_s = received_s
        self._touch("fleet")

    def on_battery(self, robot: str, battery: Battery) -> None:
        self.robot(robot).battery = battery.charge_fraction
        self._touch("fleet")

    def on_mark(self, robot: str, mark: MarkResult) -> None:
        self.robot(robot).marks[mark.point_id] = {"marked": mark.marked, "reason": mark.failure_reason}
        self._touch("fleet", "marks")

    def on_mission(self, robot: str, status: MissionStatus) -> None:
        view = self.robot(robot)
        if view.mission.get("job") not in (None, status.mission_id):
            view.marks.clear()  # a new job: the old job's marks belong to its report
            self._touch("marks")
        if status.state == MissionState.MISSION_STATE_RUNNING and not view.started_ns:
            view.started_ns = status.header.stamp_ns
        view.mission = {
            "job": status.mission_id, "state": MissionState.Name(status.state).removeprefix("MISSION_STATE_"),
            "total": status.points_total, "done": status.points_done, "failed": status.points_failed,
            "current": status.current_point_id, "message": status.message, "stamp_ns": status.header.stamp_ns,
            "time_left_s": _time_left_s(view, status),
        }  # fmt: skip
        self._touch("fleet")

    def on_alert(self, robot: str, alert: Alert) -> None:
        self.messages.appendleft({
            "robot": robot, "code": alert.code, "text": alert.text, "stamp_ns": alert.header.stamp_ns,
            "severity": Severity.Name(alert.severity).removeprefix("SEVERITY_").lower(),
        })  # fmt: skip
        self._touch("fleet")

    def on_survey(self, robot: str, request: SurveyRequest) -> None:
        """A detector asks for a place to be swept (gas rising in a big room): the operator sees it."""
        self.messages.appendleft({
            "robot": robot, "code": "survey", "text": request.reason or "survey requested",
            "stamp_ns": request.header.stamp_ns, "severity": "info",
        })  # fmt: skip
        self._touch("fleet")

    def on_operator_mark(self, robot: str, broken: bool) -> None:
        self.robot(robot).localisation_broken = broken
        self._touch("fleet")

    def on_global_init(self, robot: str, result: GlobalInitResult) -> None:
        hyps = [h for h in result.hypotheses[:MAX_HYPOTHESES]
                if all(math.isfinite(v) for v in (h.x_m, h.y_m, h.yaw_rad, h.score))]  # fmt: skip
        if len(hyps) != min(len(result.hypotheses), MAX_HYPOTHESES):
            raise BadMessage(f"global init of {robot}: a hypothesis with a non-finite pose or score")
        if not -1 <= result.chosen < len(hyps):
            raise BadMessage(f"global init of {robot}: chosen {result.chosen} of {len(hyps)} hypotheses")
        self.robot(robot).global_init = {
            "hypotheses": [{"x_m": h.x_m, "y_m": h.y_m, "yaw_rad": h.yaw_rad, "score": h.score}
                           for h in hyps],
            "chosen": result.chosen, "ambiguous": result.ambiguous or result.chosen < 0,
            "reason": result.reason, "stamp_ns": result.header.stamp_ns,
        }  # fmt: skip
        self._touch("fleet")

    def clear_global_init(self, robot: str) -> None:
        """A new search asked for, or the pose set: the old answer's arrows go."""
        if robot in self.robots and self.robots[robot].global_init is not None:
            self.robots[robot].global_init = None
            self._touch("fleet")

    def on_detection(self, source: str, det: Detection) -> None:
        """``source``: the robot of a per-robot detection, or ``joint`` for the base's fused estimate."""
        kind = DetectionKind.Name(det.kind).removeprefix("DETECTION_KIND_").lower()
        ellipse = _xy_ellipse(list(det.covariance), 3)
        self.detections[source, kind, det.id] = {
            "source": source, "kind": kind, "id": det.id, "floor": det.floor,
            "x_m": det.position.x_m, "y_m": det.position.y_m, "z_m": det.position.z_m,
            "ellipse": ellipse, "precision_m": ellipse["a_m"] if ellipse else None,
            "confidence": det.confidence, "evidence": det.evidence_count,
            "robots": list(det.contributing_robots), "note": det.note,
            "alternatives": [[a.x_m, a.y_m] for a in det.alternatives], "stamp_ns": det.header.stamp_ns,
        }  # fmt: skip
        self._touch("rf")

    def on_heatmap(self, heat: ObjectHeatMap) -> None:
        cells = heat.width * heat.height
        where = f"heat map {heat.artifact_id!r} floor {heat.floor}"
        if not 0 < cells <= MAX_HEATMAP_CELLS:
            raise BadMessage(f"{where}: {heat.width} x {heat.height} cells (1..{MAX_HEATMAP_CELLS})")
        if len(heat.cells) != cells:
            raise BadMessage(f"{where}: {len(heat.cells)} bytes of cells for {heat.width} x {heat.height}")
        if not (heat.resolution_m > 0 and math.isfinite(heat.origin_x) and math.isfinite(heat.origin_y)):
            raise BadMessage(f"{where}: resolution_m {heat.resolution_m} or origin not usable")
        self.heatmaps[heat.artifact_id, heat.floor] = {
            "artifact_id": heat.artifact_id, "floor": heat.floor, "origin_x": heat.origin_x,
            "origin_y": heat.origin_y, "resolution_m": heat.resolution_m, "width": heat.width,
            "height": heat.height, "cells_b64": base64.b64encode(heat.cells).decode(),
            "stamp_ns": heat.header.stamp_ns,
        }  # fmt: skip
        self._touch("heatmap")

    # -- the page's parts ----------------------------------------------------------------------

    def fleet(self, now_s: float) -> dict[str, Any]:
        robots = {}
        for name, view in self.robots.items():
            row = {k: v for k, v in view.__dict__.items() if k not in ("marks", "pose_received_s")}
            row["pose_age_s"] = None if view.pose_received_s is None else now_s - view.pose_received_s
            robots[name] = row
        return {"robots": robots, "messages": list(self.messages)}

    def marks_for(self, job: str) -> dict[str, dict[str, Any]]:
        """Mark results of every robot now working on ``job``, by point id."""
        out: dict[str, dict[str, Any]] = {}
        for view in self.robots.values():
            if view.mission.get("job") == job:
                out.update(view.marks)
        return out

    def rf(self, guesses: dict[str, int] | None = None) -> dict[str, Any]:
        """The report list: fused estimates, plus a robot's own where nothing is fused (gas, a lone
        phone), most confident first per kind; the first ``guesses[kind]`` of a kind are the guesses."""
        joint = [d for d in self.detections.values() if d["source"] == "joint"]
        per_robot = [d for d in self.detections.values() if d["source"] != "joint"]
        fused = {(d["kind"], d["id"]) for d in joint}
        report = joint + [d for d in per_robot if (d["kind"], d["id"]) not in fused]
        report.sort(key=lambda d: (d["kind"], -d["confidence"]))
        ranks: dict[str, int] = {}
        rows = []
        for d in report:
            rank = ranks[d["kind"]] = ranks.get(d["kind"], 0) + 1
            limit = (guesses or {}).get(d["kind"])
            rows.append({**d, "rank": rank, "guess_limit": limit, "guess": limit is None or rank <= limit})
        return {"report": rows, "per_robot": per_robot}

    def heatmap_list(self) -> list[dict[str, Any]]:
        return list(self.heatmaps.values())


def overlay_marks(points: list[dict[str, Any]], marks: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """The job's points as its file says, updated by the mark records that arrived since."""
    out = []
    for p in points:
        mark = marks.get(str(p["id"]))
        if mark is not None:
            p = {
                **p,
                "marked": mark["marked"],
                "failure": "" if mark["marked"] else mark["reason"] or "failed",
            }
        out.append(p)
    return out


def _time_left_s(view: RobotView, status: MissionStatus) -> float | None:
    """From the pace so far: elapsed time per point tried times the points left."""
    tried = status.points_done + status.points_failed
    if not view.started_ns or tried == 0:
        return None
    per_point_s = (status.header.stamp_ns - view.started_ns) / 1e9 / tried
    return per_point_s * max(status.points_total - tried, 0)
