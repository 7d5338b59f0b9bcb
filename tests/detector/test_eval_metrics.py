"""The RF and gas evaluations compute what they claim: the thesis's KPIs, Algorithm 1, scoring within
5 m, failures kept in the figures, false gas detections counted; checked on hand-made cases."""

from __future__ import annotations

import math

import numpy as np

from sextant.eval import gas as gas_eval
from sextant.eval import rf
from sextant.schemas import Detection, DetectionKind


def test_error_history_kpis_and_algorithm_1() -> None:
    metric = rf.ErrorHistoryMetric(acceptable_m=5.0)
    metric.process_data([(10, math.nan), (20, 12.0), (30, 6.0), (40, 4.0), (50, 2.0), (60, 7.0)])
    errors = np.array([12.0, 6.0, 4.0, 2.0, 7.0])
    assert metric.get_statistic(rf.Statistic.SMALLEST) == 2.0
    assert math.isclose(metric.get_statistic(rf.Statistic.MEAN), errors.mean())
    assert math.isclose(metric.get_statistic(rf.Statistic.RMSE), math.sqrt(np.mean(errors**2)))
    assert metric.data_amount() == 40  # the first estimate within 5 m came after 40 measurements
    never = rf.ErrorHistoryMetric()
    never.process_data([(10, 9.0), (20, 8.0)])
    assert math.isnan(never.data_amount())


def phone_history(bssid: str, truth: tuple[float, float, float], final: tuple[float, ...] | None):
    ph = rf.PhoneHistory(bssid, np.array(truth), 0)
    ph.samples["sextant"] = [(5, 3.0)] if final is not None else []
    ph.final_m["sextant"] = None if final is None else np.array(final)
    ph.reported["sextant"] = final is not None
    if final is None:
        ph.reason["sextant"] = "no estimate"
    ph.samples["thesis"], ph.final_m["thesis"], ph.reported["thesis"] = [], None, False
    return ph


def test_summary_scores_in_3d_and_keeps_failures() -> None:
    phones = [
        phone_history("a", (0.0, 0.0, 0.0), (3.0, 0.0, 0.0)),  # scored
        phone_history("b", (0.0, 0.0, 0.0), (4.0, 0.0, 4.0)),  # 5.66 m in 3D, 4 m in 2D: not scored
        phone_history("c", (0.0, 0.0, 0.0), None),  # never estimated: a failure, not left out
    ]
    run = rf.RunResult("urban", 1000, phones)
    summary = rf.method_summary([run], "sextant")
    assert summary["phones"] == 3
    assert math.isclose(summary["scored_fraction"], 1 / 3)
    assert math.isclose(summary["scored_fraction_2d"], 2 / 3)
    assert math.isclose(summary["detected_fraction"], 2 / 3)
    reasons = {f["phone"]: f["reason"] for f in summary["failures"]}
    assert set(reasons) == {"b", "c"} and reasons["c"] == "no estimate" and "5.7" in reasons["b"]


def gas_report(x: float, y: float, floor: int) -> Detection:
    det = Detection(kind=DetectionKind.DETECTION_KIND_GAS, floor=floor)
    det.position.x_m, det.position.y_m = x, y
    return det


def test_gas_scoring_counts_each_source_once_and_false_reports() -> None:
    truth = [
        {"name": "g1", "x_m": 0.0, "y_m": 0.0, "floor": 0, "room": "r1"},
        {"name": "g2", "x_m": 50.0, "y_m": 0.0, "floor": 1, "room": "r2"},
        {"name": "g3", "x_m": 90.0, "y_m": 0.0, "floor": 0, "room": "r3"},
        {"name": "d1", "x_m": 20.0, "y_m": 0.0, "floor": 0, "room": "r4", "decoy": True},
    ]
    reports = [
        gas_report(3.0, 0.0, 0),  # g1 within 5 m
        gas_report(0.0, 4.0, 0),  # g1 again: scored once
        gas_report(50.0, 1.0, 0),  # g2's place on the wrong floor: false
        gas_report(20.5, 0.0, 0),  # the decoy: false
        gas_report(90.0, 6.0, 0),  # 6 m from g3: false, and g3 a failure
    ]
    run = gas_eval.score(1000, truth, reports, 0.0)
    assert (run.sources, run.scored, run.false_detections, run.reports) == (3, 1, 3, 5)
    assert run.errors_m == [3.0]
    assert sorted(f["source"] for f in run.failures) == ["g2", "g3"]


def test_drive_walks_the_route_at_speed_with_dwell() -> None:
    scene = rf.Scene("t", {0: rf.Segments.empty()}, {0: 0.0}, [])
    route = [(0, 0.0, 0.0, 0.0), (0, 10.0, 0.0, 4.0)]
    noise = rf.PoseNoiseConfig(white_sigma_m=0.0, drift_m_per_sqrt_m=0.0, rate_hz=5.0)
    traj = rf.drive(route, scene, rf.DriveConfig(speed_mps=0.5), noise, np.random.default_rng(0))
    duration_s = (traj.stamp_ns[-1] - traj.stamp_ns[0]) / rf.NS
    assert math.isclose(duration_s, 10.0 / 0.5 + 4.0, abs_tol=0.3)
    assert np.allclose(traj.truth_m[-1], [10.0, 0.0, 0.4]) and np.array_equal(traj.pose_m, traj.truth_m)


def test_conditions_name_the_commit_without_running_git() -> None:
    commit = rf.git_commit()
    assert commit == "unknown" or len(commit) == 40
