"""The mission core's reactions: bumper recovery, the progress timeout, occupied points, pause/stop."""

from __future__ import annotations

import math

from sextant.eval.marking import reason_class
from sextant.schemas import Bumpers, MissionCommand, MissionState, PoseEstimate, PoseStatus, WheelOdometry
from sextant.services.mission.core import MissionConfig, MissionCore, Phase, SettleWatch
from sextant.services.mission.marking import GateDecision
from sextant.services.mission.visibility import MapView
from sextant.world.geometry import Pose2
from sextant.world.map import WorldMap
from sextant.world.mission import MissionPoint
from tests.estimator.scenes import pillar, wall

NS = 1_000_000_000
R = "r1"


def _points() -> list[MissionPoint]:
    return [
        MissionPoint(1, "F", False, True, "", "", 9000.0, 0.0, "VOID"),
        MissionPoint(2, "F", False, True, "A:1", "A:1", 10000.0, 0.0),
        MissionPoint(3, "F", False, True, "A:2", "A:2", 14000.0, 0.0),
    ]


class Feed:
    """Drives a core with odometry at 20 Hz and a fixed, good pose (the robot does not move)."""

    def __init__(self, core: MissionCore, x_m: float = 0.0, y_m: float = 0.0) -> None:
        self.core, self.t_ns, self.xy = core, 1_000 * NS, (x_m, y_m)
        self.variance, self.yaw_rad = 1e-6, 0.0
        self.outputs: list = []

    def cycle(self, n: int = 1) -> list:
        out = []
        for _ in range(n):
            self.t_ns += NS // 20
            odom = WheelOdometry(x_m=0.0, y_m=0.0, yaw_rad=0.0)
            odom.header.stamp_ns = self.t_ns
            out += self.core.handle(f"sx/{R}/odom", odom)
            pose = PoseEstimate(
                x_m=self.xy[0], y_m=self.xy[1], yaw_rad=self.yaw_rad, status=PoseStatus.POSE_STATUS_LOCALISED
            )
            v = self.variance
            pose.covariance.extend([v, 0, 0, 0, v, 0, 0, 0, 1e-6])
            pose.header.stamp_ns = self.t_ns
            out += self.core.handle(f"sx/{R}/pose", pose)
        self.outputs += out
        return out


def _started(config: MissionConfig | None = None) -> tuple[MissionCore, Feed]:
    core = MissionCore(R, config or MissionConfig(), _points(), "job")
    feed = Feed(core)
    feed.cycle(2)
    core.handle(f"sx/{R}/mission_cmd", MissionCommand(state=MissionState.MISSION_STATE_RUNNING))
    feed.cycle(2)
    return core, feed


def _streams(outputs, name):
    return [o.msg for o in outputs if o.stream == name]


def test_bumper_hit_backs_away_and_marks_the_grid():
    core, feed = _started()
    hit = Bumpers(front=[False, True, False, False, False], rear=[False] * 5)  # left of centre
    hit.header.stamp_ns = feed.t_ns
    core.handle(f"sx/{R}/bumpers", hit)
    cmds = _streams(feed.cycle(5), "cmd_vel")
    assert core.phase == Phase.RECOVER
    assert all(c.linear_mps < 0 for c in cmds) and all(c.angular_radps < 0 for c in cmds)  # nose turns away
    assert len(core.grid.obstacles_near(0.33, 0.12, 0.2)) > 0  # the obstacle the laser missed
    feed.cycle(40)
    assert core.phase == Phase.GOTO  # recovered, on its way again


def test_no_progress_declares_the_point_unreachable_once():
    core, feed = _started(MissionConfig(progress_timeout_s=5.0))
    feed.cycle(int(5.5 * 20))
    marks = _streams(feed.outputs, "mark")
    assert [m.point_id for m in marks] == ["2"] and not marks[0].marked
    assert marks[0].failure_reason.startswith("unreachable")
    assert core.points[1].failure.startswith("unreachable") and not core.points[1].marked
    feed.cycle(int(5.5 * 20))  # the next point is just as unreachable: still one stuck alert
    stuck = [a for a in _streams(feed.outputs, "alert") if a.code == "robot.stuck"]
    assert len(stuck) == 1
    assert [m.point_id for m in _streams(feed.outputs, "mark")] == ["2", "3"]
    assert core.phase == Phase.DONE
    assert any(a.code == "mission.done" for a in _streams(feed.outputs, "alert"))


def test_a_point_seen_occupied_is_skipped():
    core, feed = _started()
    feed.xy = (7.0, 0.0)  # within the occupied check distance
    core.grid.add_obstacle((10.0, 0.0), 0.3)
    feed.cycle(2)
    marks = _streams(feed.outputs, "mark")
    assert marks and marks[0].point_id == "2" and marks[0].failure_reason.startswith("occupied")


def test_pause_stops_the_robot_and_resume_goes_on():
    core, feed = _started()
    out = core.handle(f"sx/{R}/mission_cmd", MissionCommand(state=MissionState.MISSION_STATE_PAUSED))
    assert core.phase == Phase.PAUSED
    assert _streams(out, "cmd_vel")[-1].linear_mps == 0.0
    assert _streams(out, "mission")[-1].state == MissionState.MISSION_STATE_PAUSED
    assert not _streams(feed.cycle(10), "cmd_vel")
    core.handle(f"sx/{R}/mission_cmd", MissionCommand(state=MissionState.MISSION_STATE_RUNNING))
    assert core.phase == Phase.GOTO and _streams(feed.cycle(1), "cmd_vel")


def test_deselected_area_is_not_attempted():
    core = MissionCore(R, MissionConfig(), _points(), "job")
    cmd = MissionCommand(state=MissionState.MISSION_STATE_UNKNOWN, deselect_boxes_m=[9.5, -1, 10.5, 1])
    core.handle(f"sx/{R}/mission_cmd", cmd)
    assert not core.points[1].visible and core.points[2].visible
    core.start()
    assert core._attempt is not None and core.points[core._attempt.index].id == 3


def test_lost_localisation_stops_and_alerts_once():
    core, feed = _started()
    lost = PoseEstimate(status=PoseStatus.POSE_STATUS_LOST)
    for _ in range(3):
        lost.header.stamp_ns = feed.t_ns
        core.handle(f"sx/{R}/pose", lost)
        odom = WheelOdometry()
        feed.t_ns += NS // 20
        odom.header.stamp_ns = feed.t_ns
        out = core.handle(f"sx/{R}/odom", odom)
        assert _streams(out, "cmd_vel")[-1].linear_mps == 0.0
        feed.outputs += out
    assert [a.code for a in _streams(feed.outputs, "alert")] == ["pose.lost"]
    assert math.isfinite(core.pose.x_m)


RUNUP_START = (10.0 - 0.89, 0.0)  # point 2's run-up (settle 0.6 m, "A:1", gap, 5 cm) along +x


def test_marking_waits_until_a_converging_estimate_has_settled():
    config = MissionConfig(settle_s=2.0, settle_drift_m=0.004, settle_timeout_s=30.0, settle_still_s=0.0)
    core = MissionCore(R, config, _points(), "job")
    feed = Feed(core, *RUNUP_START)
    core.handle(f"sx/{R}/mission_cmd", MissionCommand(state=MissionState.MISSION_STATE_RUNNING))
    for _ in range(100):  # the estimator is still converging: 1 mm per cycle, 20 mm/s
        feed.xy = (feed.xy[0] + 0.001, 0.0)
        feed.cycle()
        assert core.phase in (Phase.GOTO, Phase.ALIGN, Phase.SETTLE)
    feed.xy = RUNUP_START
    feed.cycle(10)
    assert core.phase == Phase.SETTLE  # the gate passes, but not yet for settle_s
    assert all(c.linear_mps == 0.0 and c.angular_radps == 0.0 for c in _streams(feed.cycle(20), "cmd_vel"))
    feed.cycle(25)
    assert core.phase == Phase.RUNUP  # still for 2 s: go
    assert _streams(feed.cycle(1), "cmd_vel")[-1].linear_mps > 0


def test_an_estimate_that_never_settles_fails_the_point_after_both_directions():
    config = MissionConfig(
        settle_s=1.0, settle_timeout_s=4.0, settle_still_s=0.0, progress_timeout_s=600.0, defer_points=0
    )
    core = MissionCore(R, config, _points(), "job")
    feed = Feed(core, *RUNUP_START)
    feed.variance = 0.02**2  # 49 mm at 95 %: over the 30 mm gate
    core.handle(f"sx/{R}/mission_cmd", MissionCommand(state=MissionState.MISSION_STATE_RUNNING))
    feed.cycle(int(4.5 * 20))
    assert core._attempt is not None and core._attempt.number == 2  # now from the opposite side
    assert not _streams(feed.outputs, "mark")
    feed.xy, feed.yaw_rad = (10.0 + 0.89, 0.0), math.pi  # carried to the reversed run-up start
    for _ in range(6 * 20):
        feed.cycle()
    marks = _streams(feed.outputs, "mark")
    assert [m.point_id for m in marks] == ["2"] and not marks[0].marked
    assert "not settled" in marks[0].failure_reason and "uncertainty" in marks[0].failure_reason
    assert not _streams(feed.outputs, "print")


def test_an_estimate_that_does_not_settle_standing_makes_the_robot_look_around():
    config = MissionConfig(
        settle_still_s=4.0, look_over_gate_s=4.0, settle_timeout_s=60.0, look_localised=True
    )
    core = MissionCore(R, config, _points(), "job")
    feed = Feed(core, *RUNUP_START)
    feed.variance = 0.02**2
    core.handle(f"sx/{R}/mission_cmd", MissionCommand(state=MissionState.MISSION_STATE_RUNNING))
    feed.cycle(20)
    assert core.phase == Phase.SETTLE
    feed.cycle(int(3.5 * 20))
    assert core.phase == Phase.LOOK
    cmds = _streams(feed.cycle(3), "cmd_vel")
    assert all(c.linear_mps == 0.0 and c.angular_radps > 0.5 for c in cmds)  # turning in place
    for step in range(1, 9):  # the robot turns: a quarter turn per cycle, two full turns offered
        feed.yaw_rad = float(math.remainder(step * math.pi / 2, 2 * math.pi))
        feed.cycle()
        if core.phase != Phase.LOOK:
            break
    # One full turn (the feed's pose reaches the core one cycle late), then align again.
    assert step == 5 and core.phase == Phase.ALIGN
    feed.yaw_rad, feed.variance = 0.0, 1e-6  # the turn showed the walls behind: settled
    feed.cycle(int(3.5 * 20))
    assert core.phase == Phase.RUNUP and core._attempt is not None and core._attempt.number == 1


def test_a_point_whose_pose_fails_both_ways_is_deferred_once_then_failed():
    config = MissionConfig(settle_s=1.0, settle_timeout_s=2.0, settle_still_s=0.0, defer_points=6)
    core = MissionCore(R, config, _points(), "job")
    feed = Feed(core, *RUNUP_START)
    feed.variance = 0.02**2
    core.handle(f"sx/{R}/mission_cmd", MissionCommand(state=MissionState.MISSION_STATE_RUNNING))
    feed.cycle(int(2.5 * 20))
    feed.xy, feed.yaw_rad = (10.0 + 0.89, 0.0), math.pi  # at the reversed run-up start
    feed.cycle(int(3.0 * 20))
    assert core._attempt is not None and core.points[core._attempt.index].id == 3  # 2 waits
    assert not _streams(feed.outputs, "mark")
    deferred = [s.message for s in _streams(feed.outputs, "mission") if "deferred" in s.message]
    assert deferred and deferred[0].startswith("point 2 deferred: pose not settled")
    core._todo.pop(0)  # leave point 3 out: point 2's second round comes next
    core._next_point()
    assert core._attempt is not None and core.points[core._attempt.index].id == 2
    feed.xy, feed.yaw_rad = RUNUP_START, 0.0
    feed.cycle(int(2.5 * 20))
    feed.xy, feed.yaw_rad = (10.0 + 0.89, 0.0), math.pi
    feed.cycle(int(3.0 * 20))
    marks = _streams(feed.outputs, "mark")
    assert [m.point_id for m in marks] == ["2"] and not marks[0].marked
    assert marks[0].failure_reason.count("not settled") == 4  # two rounds, both directions


def test_settling_allows_for_odometry_error_while_driving_only():
    watch = SettleWatch(settle_s=1.0, drift_m=0.003, drift_per_m=0.01)
    ok = GateDecision(True, "ok", 0.005)
    t0 = 1_000 * NS
    for i in range(21):  # the correction creeps 10 mm in the window (3.5 mm between its thirds)
        watch.add(t0 + i * NS // 20, ok, True, Pose2(0.0005 * i, 0.0, 0.0))
    here = Pose2(0.0, 0.0, 0.0)
    assert not watch.settled(t0 + NS, here)  # standing: the estimate still moves
    assert "still moving" in watch.reason
    assert watch.settled(t0 + NS, here, travelled_m=0.45)  # 0.45 m driven: within 3 + 4.5 mm
    assert not watch.settled(t0 + NS, here, travelled_m=0.02)  # 3.2 mm allowed


def test_localised_but_over_the_gate_it_fails_over_instead_of_looking_around():
    """(look_localised off) The radius is the map's share (the entities in view): a look lends it the entities
    behind for the estimator's memory, which age out on the run-up. Before the run's first mark
    (the estimate converging from the click) it still looks."""
    config = MissionConfig(settle_still_s=2.0, gate_wait_s=6.0, settle_timeout_s=30.0, look_localised=False)
    core = MissionCore(R, config, _points(), "job")
    feed = Feed(core, *RUNUP_START)
    feed.variance = 0.02**2  # localised, 49 mm at 95 %
    core.handle(f"sx/{R}/mission_cmd", MissionCommand(state=MissionState.MISSION_STATE_RUNNING))
    feed.cycle(20 + int(2.5 * 20))
    assert core.phase == Phase.LOOK  # no mark yet in this run

    core = MissionCore(R, config, _points(), "job")
    feed = Feed(core, *RUNUP_START)
    feed.variance = 0.02**2
    core.handle(f"sx/{R}/mission_cmd", MissionCommand(state=MissionState.MISSION_STATE_RUNNING))
    core._marked_this_run = 1  # as after the run's first mark
    feed.cycle(20 + int(3.0 * 20))
    assert core.phase == Phase.SETTLE and core._attempt is not None and core._attempt.number == 1
    assert all(c.angular_radps == 0.0 for c in _streams(feed.cycle(20), "cmd_vel"))  # standing
    feed.cycle(int(3.0 * 20))
    assert core._attempt is not None and core._attempt.number == 2  # the opposite direction
    assert core.retries == {"not settled": 1}


def test_turn_settings_must_be_positive():
    for key in ("turn_radps", "turn_decel_radps2", "look_radps"):
        try:
            MissionConfig(**{key: 0.0}).validate()
        except ValueError as e:
            assert key in str(e)
        else:
            raise AssertionError(f"{key} = 0 was accepted")


def test_a_turn_in_place_brakes_into_the_heading():
    """Standing at the run-up start, the robot turns at full rate far from the line's heading and
    slows so as to stop on it (no proportional creep over the last degrees)."""
    rates = []
    for yaw_deg in (90.0, 2.0):
        core = MissionCore(R, MissionConfig(turn_radps=1.2, turn_decel_radps2=1.2), _points(), "job")
        feed = Feed(core, *RUNUP_START)
        feed.yaw_rad = math.radians(yaw_deg)
        core.handle(f"sx/{R}/mission_cmd", MissionCommand(state=MissionState.MISSION_STATE_RUNNING))
        feed.cycle(3)
        assert core.phase == Phase.ALIGN
        rates.append(_streams(feed.cycle(1), "cmd_vel")[-1].angular_radps)
    assert rates[0] == -1.2
    assert -0.4 < rates[1] < -0.2  # sqrt(2 * 1.2 rad/s^2 * 2 deg) = 0.29 rad/s, towards the heading


def _crosswise_core(crosswise: bool) -> tuple[MissionCore, Feed]:
    """Point 2 on a line along x, 3 m north of a long wall; pillars 8 m north of it: along the
    line the laser sees the wall (or nothing), across it northwards the pillars."""
    hall = WorldMap((wall(-50.0, -3.0, 60.0, -3.0), pillar(8.0, 8.0), pillar(12.0, 8.0)))
    config = MissionConfig(
        settle_s=1.0, settle_timeout_s=2.0, settle_still_s=0.0, defer_points=0, crosswise=crosswise
    )
    core = MissionCore(R, config, _points(), "job", view=MapView(hall))
    feed = Feed(core, *RUNUP_START)
    feed.variance = 0.02**2  # 49 mm at 95 %: over the gate both ways along the line
    core.handle(f"sx/{R}/mission_cmd", MissionCommand(state=MissionState.MISSION_STATE_RUNNING))
    feed.cycle(int(2.5 * 20))
    feed.xy, feed.yaw_rad = (10.0 + 0.89, 0.0), math.pi  # at the reversed run-up start
    feed.cycle(int(2.5 * 20))
    return core, feed


def test_a_point_refused_both_ways_along_its_line_is_tried_across_it_where_the_map_sees_more():
    core, feed = _crosswise_core(crosswise=True)
    att = core._attempt
    assert att is not None and att.number == 3 and core.points[att.index].id == 2
    assert att.yaw_rad == math.pi / 2  # northwards, towards the pillars (not the wall's side)
    assert math.isnan(att.run.text1_at_m)  # no text1 across the stand's line
    assert att.run.start_m == (10.0, -0.65)
    assert not _streams(feed.outputs, "mark")
    feed.xy, feed.yaw_rad, feed.variance = att.run.start_m, math.pi / 2, 1e-6  # there, and it sees
    feed.cycle(int(1.5 * 20))
    assert core.phase == Phase.RUNUP and core._attempt is att


def test_without_crosswise_attempts_the_point_fails_after_both_directions():
    core, feed = _crosswise_core(crosswise=False)
    marks = _streams(feed.outputs, "mark")
    assert [m.point_id for m in marks] == ["2"] and not marks[0].marked
    assert core._attempt is not None and core.points[core._attempt.index].id == 3


def test_localised_over_the_gate_the_first_look_around_starts_without_waiting():
    """Standing does not change the map's share of the covariance: look at once (look_over_gate_s)."""
    phases = []
    for wait_s in (0.3, 3.0):
        config = MissionConfig(settle_still_s=3.0, look_over_gate_s=wait_s, settle_timeout_s=30.0)
        core = MissionCore(R, config, _points(), "job")
        feed = Feed(core, *RUNUP_START)
        feed.variance = 0.02**2  # localised, 49 mm at 95 %
        core.handle(f"sx/{R}/mission_cmd", MissionCommand(state=MissionState.MISSION_STATE_RUNNING))
        feed.cycle(20)  # aligned and standing for most of a second
        phases.append(core.phase)
    assert phases == [Phase.LOOK, Phase.SETTLE]


def test_a_crosswise_attempt_that_cannot_get_there_fails_the_point_for_its_pose_not_as_unreachable():
    core, feed = _crosswise_core(crosswise=True)
    assert core._attempt is not None and core._attempt.number == 3
    feed.cycle(61 * 20)  # the robot never gets to the crosswise run-up (progress timeout 60 s)
    marks = _streams(feed.outputs, "mark")
    assert [m.point_id for m in marks] == ["2"] and not marks[0].marked
    reason = marks[0].failure_reason
    assert reason.startswith("across its line: unreachable") and reason.count("not settled") == 2
    assert reason_class(reason) == "pose not settled"


def test_after_max_looks_localised_over_the_gate_the_attempt_fails_over_without_waiting_on():
    numbers = []
    for max_looks in (1, 0):
        config = MissionConfig(
            settle_still_s=2.0, look_over_gate_s=0.3, settle_timeout_s=30.0, max_looks=max_looks
        )
        core = MissionCore(R, config, _points(), "job")
        feed = Feed(core, *RUNUP_START)
        feed.variance = 0.02**2  # localised, 49 mm at 95 %, whatever the robot sees
        core.handle(f"sx/{R}/mission_cmd", MissionCommand(state=MissionState.MISSION_STATE_RUNNING))
        feed.cycle(20)
        assert core.phase == Phase.LOOK
        for step in range(1, 6):  # one full turn, a quarter per cycle
            feed.yaw_rad = float(math.remainder(step * math.pi / 2, 2 * math.pi))
            feed.cycle()
        feed.yaw_rad = 0.0
        feed.cycle(int(4.0 * 20))  # aligned again, standing past settle_still_s
        assert core._attempt is not None
        numbers.append(core._attempt.number)
    assert numbers == [2, 1]  # bounded: the opposite direction; unbounded: still the first
    assert core.retries == {}


def test_a_look_around_brakes_into_the_end_of_its_turn():
    """(An overshoot past the full turn is what the align afterwards has to turn back.)"""
    config = MissionConfig(settle_still_s=2.0, look_over_gate_s=0.3, look_radps=1.6, turn_decel_radps2=1.2)
    core = MissionCore(R, config, _points(), "job")
    feed = Feed(core, *RUNUP_START)
    feed.variance = 0.02**2
    core.handle(f"sx/{R}/mission_cmd", MissionCommand(state=MissionState.MISSION_STATE_RUNNING))
    feed.cycle(20)
    assert core.phase == Phase.LOOK
    rates = []
    for step in range(1, 9):  # an eighth of a turn per cycle (the pose reaches the core a cycle late)
        feed.yaw_rad = float(math.remainder(step * math.pi / 4, 2 * math.pi))
        rates.append(_streams(feed.cycle(), "cmd_vel")[-1].angular_radps)
    assert rates[:4] == [1.6] * 4  # far from the end: full rate
    assert rates[-1] < 1.6 and rates[-1] == min(rates)  # sqrt(2 * 1.2 * pi / 4) = 1.37 rad/s, then less
