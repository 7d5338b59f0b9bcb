"""The page's view of the fleet, fed real messages: ellipses, marks per job, the time left, the report."""

from __future__ import annotations

import math

import pytest

from sextant.schemas import Detection, DetectionKind, MarkResult, MissionState, MissionStatus
from sextant.schemas.estimation_pb2 import GlobalInitResult, ObjectHeatMap
from sextant.services.ui.state import CHI2_2DOF_95, BadMessage, FleetView, ellipse_95, overlay_marks


def test_the_95_percent_ellipse_of_a_rotated_covariance():
    angle = math.radians(30.0)
    c, s = math.cos(angle), math.sin(angle)
    var_major, var_minor = 4.0, 1.0  # rotate diag(4, 1) by 30°
    cxx = c * c * var_major + s * s * var_minor
    cyy = s * s * var_major + c * c * var_minor
    cxy = c * s * (var_major - var_minor)
    e = ellipse_95(cxx, cxy, cyy)
    assert e["a_m"] == pytest.approx(math.sqrt(CHI2_2DOF_95 * 4.0))
    assert e["b_m"] == pytest.approx(math.sqrt(CHI2_2DOF_95 * 1.0))
    assert e["angle_rad"] == pytest.approx(angle)


def _status(job: str, done: int, failed: int, stamp_s: float) -> MissionStatus:
    status = MissionStatus(mission_id=job, state=MissionState.MISSION_STATE_RUNNING, points_total=10)
    status.points_done, status.points_failed = done, failed
    status.header.stamp_ns = int(stamp_s * 1e9)
    return status


def test_marks_belong_to_the_job_and_the_time_left_follows_the_pace():
    view = FleetView()
    view.on_mission("r1", _status("hall-a", 0, 0, 100.0))
    view.on_mark("r1", MarkResult(point_id="7", marked=False, failure_reason="occupied"))
    view.on_mission("r1", _status("hall-a", 3, 1, 100.0 + 4 * 60.0))  # 4 points in 4 minutes
    assert view.robots["r1"].mission["time_left_s"] == pytest.approx(6 * 60.0)
    points = [{"id": 7, "marked": False, "failure": ""}, {"id": 8, "marked": False, "failure": ""}]
    assert overlay_marks(points, view.marks_for("hall-a"))[0]["failure"] == "occupied"
    assert view.marks_for("hall-b") == {}
    view.on_mission("r1", _status("hall-b", 0, 0, 900.0))  # a new job: hall-a's marks are in its report
    assert view.marks_for("hall-a") == {} and view.marks_for("hall-b") == {}


def test_the_report_ranks_guesses_per_kind_and_keeps_a_robots_own_where_nothing_is_fused():
    view = FleetView()
    for source, ident, confidence in (("joint", "p1", 0.4), ("joint", "p2", 0.9), ("r1", "p1", 0.8)):
        det = Detection(kind=DetectionKind.DETECTION_KIND_PHONE, id=ident, confidence=confidence)
        view.on_detection(source, det)
    view.on_detection("r2", Detection(kind=DetectionKind.DETECTION_KIND_GAS, id="gas-1", confidence=0.5))
    report = view.rf({"phone": 1, "gas": 6})["report"]
    rows = [(d["kind"], d["id"], d["source"], d["rank"], d["guess"]) for d in report]
    assert rows == [("gas", "gas-1", "r2", 1, True), ("phone", "p2", "joint", 1, True),
                    ("phone", "p1", "joint", 2, False)]  # fmt: skip


def test_a_heat_map_whose_cells_do_not_fit_is_refused_by_name():
    view = FleetView()
    with pytest.raises(BadMessage, match="heat map 'p1' floor 2: 1 bytes of cells for 2 x 2"):
        heat = ObjectHeatMap(artifact_id="p1", floor=2, resolution_m=1, width=2, height=2, cells=b"x")
        view.on_heatmap(heat)
    with pytest.raises(BadMessage, match=r"resolution_m 0\.0 or origin"):
        view.on_heatmap(ObjectHeatMap(artifact_id="p1", width=1, height=1, cells=b"a"))
    assert view.heatmap_list() == [] and view.versions["heatmap"] == 0


def _answer(chosen: int, *poses: tuple[float, float, float, float]) -> GlobalInitResult:
    result = GlobalInitResult(chosen=chosen, ambiguous=chosen < 0, reason="two aisles look alike")
    for x, y, yaw, score in poses:
        result.hypotheses.add(x_m=x, y_m=y, yaw_rad=yaw, score=score)
    return result


def test_a_global_init_answer_is_shown_until_the_pose_is_set():
    view = FleetView()
    version = view.versions["fleet"]
    view.on_global_init("r1", _answer(-1, (3.0, 4.0, 0.5, 0.9), (13.0, 4.0, 0.5, 0.88)))
    shown = view.fleet(0.0)["robots"]["r1"]["global_init"]
    assert view.versions["fleet"] > version
    assert (shown["chosen"], shown["ambiguous"], len(shown["hypotheses"])) == (-1, True, 2)
    assert shown["hypotheses"][1] == pytest.approx({"x_m": 13.0, "y_m": 4.0, "yaw_rad": 0.5, "score": 0.88})
    view.clear_global_init("r1")
    assert view.fleet(0.0)["robots"]["r1"]["global_init"] is None


def test_a_global_init_answer_choosing_a_pose_it_lacks_is_refused():
    view = FleetView()
    with pytest.raises(BadMessage, match="global init of r2: chosen 2 of 1 hypotheses"):
        view.on_global_init("r2", _answer(2, (1.0, 1.0, 0.0, 0.5)))
    with pytest.raises(BadMessage, match="non-finite"):
        view.on_global_init("r2", _answer(0, (math.nan, 1.0, 0.0, 0.5)))
    assert "r2" not in view.robots or view.robots["r2"].global_init is None
