"""The transport mission's core and follower, the DGPS plane and motion compensation, without processes."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from sextant.drivers.sim.kinematics import constant_twist
from sextant.drivers.sim.laser import LaserConfig, Lms291
from sextant.drivers.sim.venues.campus import make_campus
from sextant.drivers.sim.venues.common import feature
from sextant.schemas import GnssFix, Header, InitialPose, MissionCommand, MissionState, PoseEstimate, Severity
from sextant.services.bus.config import ConfigError
from sextant.services.bus.lockstep import LockstepRunner
from sextant.services.estimator.outdoor import (
    GnssConfig,
    LocalTangentPlane,
    OutdoorConfig,
    OutdoorCore,
    OutdoorMap,
    beam_stamps_ns,
)
from sextant.services.estimator.outdoor_features import motion_compensate
from sextant.services.mission.transport import TrackFollower, TransportConfig, TransportCore
from sextant.world.geometry import Pose2
from sextant.world.map import FeatureKind, Line, Track, WorldMap
from tests.outdoor.campus_scenes import short_track
from tests.outdoor.test_outdoor_estimator import _messages

L_TRACK = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])


def _pose(x: float, y: float, yaw: float, sigma_m: float, stamp_ns: int = 1) -> PoseEstimate:
    cov = np.diag([sigma_m**2, (0.5 * sigma_m) ** 2, 1e-4])
    return PoseEstimate(header=Header(stamp_ns=stamp_ns), x_m=x, y_m=y, yaw_rad=yaw, covariance=cov.ravel())


def _core(max_sigma_m: float = 0.3) -> TransportCore:
    given = make_campus(seed=11).given
    world = dataclasses.replace(given, tracks=(short_track(given),))
    return TransportCore.from_map(
        "r1", world, TransportConfig(map_path="map.dxf", max_sigma_m=max_sigma_m), "t"
    )


def test_follower_progress_and_steering_along_an_l_shaped_track() -> None:
    f = TrackFollower(L_TRACK)
    assert f.length_m == pytest.approx(20.0)
    assert f.progress_m(np.array([4.0, 0.3])) == pytest.approx(4.0)
    assert f.progress_m(np.array([9.7, 6.0])) == pytest.approx(16.0)
    assert f.progress_m(np.array([10.0, 11.0])) == pytest.approx(21.0)  # past the end it keeps counting
    left = f.command(np.array([4.0, -0.5, 0.0]))  # right of the track: steer left, at cruise speed
    right = f.command(np.array([4.0, 0.5, 0.0]))
    assert left.angular_radps > 0.0 > right.angular_radps and left.linear_mps == pytest.approx(1.0)
    assert f.command(np.array([10.0, 8.0, math.pi / 2])).linear_mps == pytest.approx(0.3)  # near the door


def test_mission_drives_only_after_the_command_and_stops_with_an_alert_over_the_bound() -> None:
    core = _core(max_sigma_m=0.3)
    (x0, y0), (x1, y1) = core.track.points_m[:2]
    yaw = math.atan2(y1 - y0, x1 - x0)
    assert core.handle("sx/r1/pose", _pose(x0, y0, yaw, 0.05)) == []  # not started: no command
    started = core.handle("sx/r1/mission_cmd", MissionCommand(state=MissionState.MISSION_STATE_RUNNING))
    assert [o.msg.message for o in started if o.stream == "mission"] == ["leaving the start door"]
    out = core.handle("sx/r1/pose", _pose(x0, y0, yaw, 0.05))
    assert [o.stream for o in out] == ["cmd_vel"] and out[0].msg.linear_mps > 0.5
    out = core.handle("sx/r1/pose", _pose(x0, y0 + 0.5, yaw, 0.31, stamp_ns=7))
    by_stream = {o.stream: o.msg for o in out}
    assert by_stream["cmd_vel"].linear_mps == 0.0 and by_stream["cmd_vel"].angular_radps == 0.0
    alert = by_stream["alert"]
    assert alert.code == "pose.uncertain" and alert.severity == Severity.SEVERITY_ERROR
    assert alert.source == "transport" and alert.header.stamp_ns == 7 and "0.31 m" in alert.text
    assert by_stream["mission"].state == MissionState.MISSION_STATE_FAILED
    assert core.handle("sx/r1/pose", _pose(x0, y0, yaw, 0.05)) == []  # stopped: stays stopped


def test_mission_reports_the_phases_and_arrives_in_the_target_door() -> None:
    core = _core()
    core.start(0)
    pts = np.asarray(core.track.points_m)
    states = []
    for s in np.arange(0.0, core.follower.length_m + 0.5, 0.25):
        p = core.follower.point_at(float(s))
        for o in core.handle("sx/r1/pose", _pose(p[0], p[1], 0.0, 0.05)):
            if o.stream == "mission":
                states.append((o.msg.state, o.msg.message))
    assert [m for _, m in states] == [
        "following the track",
        "entering the target door",
        "arrived in the target door",
    ]
    assert states[-1][0] == MissionState.MISSION_STATE_DONE
    assert core.handle("sx/r1/pose", _pose(*pts[-1], 0.0, 0.05)) == []


def test_a_track_that_does_not_end_in_a_door_is_refused_naming_it() -> None:
    given = make_campus(seed=11).given
    track = short_track(given)
    off = Track("short", (*track.points_m[:-1], (track.points_m[-1][0] + 5.0, track.points_m[-1][1])))
    with pytest.raises(ConfigError, match=r"t: the track's end \(.*\) m is in no door"):
        TransportCore.from_map(
            "r1", dataclasses.replace(given, tracks=(off,)), TransportConfig(map_path="m"), "t"
        )
    with pytest.raises(ConfigError, match="no track 'long'"):
        TransportCore.from_map("r1", given, TransportConfig(map_path="m", track="long"), "t")


# ------------------------------------------------------------------------------------------ DGPS
ORIGIN = GnssConfig(origin_deg=(50.7753, 6.0839), origin_alt_m=200.0, origin_map_m=(3500.0, 2200.0))
A, E2 = 6378137.0, 0.00669437999014


def test_local_tangent_plane_matches_the_ellipsoids_radii_and_round_trips() -> None:
    plane = LocalTangentPlane(ORIGIN)
    lat = math.radians(ORIGIN.origin_deg[0])
    w = 1.0 - E2 * math.sin(lat) ** 2
    meridian_m, prime_m = A * (1.0 - E2) / w**1.5, A / math.sqrt(w)  # radii of curvature
    d_deg = 0.001  # ~111 m north, ~70 m east
    north = plane.to_map(ORIGIN.origin_deg[0] + d_deg, ORIGIN.origin_deg[1], 200.0)
    east = plane.to_map(ORIGIN.origin_deg[0], ORIGIN.origin_deg[1] + d_deg, 200.0)
    assert north - np.array(ORIGIN.origin_map_m) == pytest.approx(
        [0.0, meridian_m * math.radians(d_deg)], abs=0.01
    )
    assert east[0] - 3500.0 == pytest.approx(
        (prime_m + 200.0) * math.cos(lat) * math.radians(d_deg), abs=0.01
    )
    for xy in ([3500.0, 2200.0], [3712.5, 2031.0], [2900.0, 2800.0]):
        lat_deg, lon_deg, alt_m = plane.to_geodetic(np.array(xy))
        assert plane.to_map(lat_deg, lon_deg, alt_m) == pytest.approx(xy, abs=1e-6)


def test_map_yaw_and_scale_turn_east_north_into_the_map_axes() -> None:
    plane = LocalTangentPlane(dataclasses.replace(ORIGIN, map_yaw_rad=math.pi / 2))  # map x points north
    north = plane.to_map(ORIGIN.origin_deg[0] + 0.001, ORIGIN.origin_deg[1], 200.0) - np.array(
        ORIGIN.origin_map_m
    )
    assert north[0] == pytest.approx(111.2, abs=0.5) and abs(north[1]) < 0.01
    utm = LocalTangentPlane(dataclasses.replace(ORIGIN, map_yaw_rad=math.pi / 2, map_scale=0.9996))
    scaled = utm.to_map(ORIGIN.origin_deg[0] + 0.001, ORIGIN.origin_deg[1], 200.0) - np.array(
        ORIGIN.origin_map_m
    )
    assert scaled[0] == pytest.approx(0.9996 * north[0], abs=1e-6)  # 4.4 cm less over these 111 m
    assert utm.to_map(*utm.to_geodetic(np.array([3600.0, 2100.0]))) == pytest.approx(
        [3600.0, 2100.0], abs=1e-6
    )


def test_bad_gnss_origin_is_refused() -> None:
    with pytest.raises(ValueError, match="origin_deg"):
        OutdoorConfig(gnss=GnssConfig(origin_deg=(95.0, 6.0))).validate()


def test_dgps_fixes_pull_a_wrong_start_towards_the_truth() -> None:
    venue, truth, messages = _messages(seed=11, seconds=6.0)
    gnss = dataclasses.replace(ORIGIN, origin_map_m=(truth.x_m, truth.y_m))
    plane = LocalTangentPlane(gnss)
    key, init = messages[0]
    wrong = InitialPose(header=init.header, x_m=init.x_m + 1.0, y_m=init.y_m, yaw_rad=init.yaw_rad)
    stream: list = [(key, wrong)]
    rng = np.random.default_rng(3)
    for key, msg in messages[1:]:
        stream.append((key, msg))
        if key.endswith("/truth") and msg.header.stamp_ns % 500_000_000 == 0:  # a 2 Hz DGPS receiver
            lat, lon, alt = plane.to_geodetic(np.array([msg.x_m, msg.y_m]) + rng.normal(0.0, 0.3, 2))
            fix = GnssFix(header=msg.header, latitude_deg=lat, longitude_deg=lon, altitude_m=alt, fix_type=2)
            stream.append(("sx/r1/gnss", fix))
    assert sum(k.endswith("/gnss") for k, _ in stream) >= 10
    config = OutdoorConfig(use_doors=False, use_walls=False, start_sigmas=(1.0, 1.0, math.radians(1.0)))
    ends = {}
    for name, cfg in (
        ("without", config),
        ("with", dataclasses.replace(config, gnss=gnss, dgps_sigma_m=0.3)),
    ):
        core = OutdoorCore("r1", OutdoorMap(venue.given), cfg)
        poses = [m for k, m in LockstepRunner([core]).run(stream) if k.endswith("/pose")]
        ends[name] = math.hypot(poses[-1].x_m - truth.x_m, poses[-1].y_m - truth.y_m)
    assert ends["without"] > 0.8 and ends["with"] < 0.4


# ------------------------------------------------------------------------------------------ motion
def test_motion_compensation_straightens_a_wall_seen_while_turning() -> None:
    wall = WorldMap((feature(FeatureKind.WALL, [Line((4.0, -20.0), (4.0, 20.0))]),))
    # The scanner's own errors off, so that what is left is the motion alone.
    exact = LaserConfig(
        range_noise_std_m=0.0,
        systematic_max_m=0.0,
        systematic_offset_std_m=0.0,
        systematic_angular_std_m=0.0,
        range_resolution_m=0.0,
        beam_width_rad=0.0,
    )
    laser = Lms291(exact, wall.laser_segments(), np.random.default_rng(0))
    stamp0 = 1_000_000_000
    twist = constant_twist(Pose2(0.0, 0.0, 0.0), stamp0, 1.0, 1.0)  # 1 m/s while turning at 1 rad/s
    scan = laser.measure(stamp0, twist)
    stamps = beam_stamps_ns(scan)
    ref_ns = int(stamps.max())
    x, y, yaw = twist(np.append(stamps, ref_ns))
    poses = np.column_stack([x, y, yaw])
    ranges = np.asarray(scan.ranges_m, float)
    angles = scan.angle_min_rad + scan.angle_increment_rad * np.arange(len(ranges))
    mount = (laser.config.mount_x_m, laser.config.mount_y_m)

    def wall_residual_m(r: np.ndarray, a: np.ndarray) -> float:
        """How far the points, put in the world by the reference pose, lie from the wall x = 4."""
        px, py = mount[0] + r * np.cos(a), mount[1] + r * np.sin(a)
        c, s = math.cos(poses[-1, 2]), math.sin(poses[-1, 2])
        wx = poses[-1, 0] + c * px - s * py
        ok = np.isfinite(wx) & (r > 0) & (r < 8.0)
        return float(np.sqrt(np.mean((wx[ok] - 4.0) ** 2)))

    r2, a2 = motion_compensate(ranges, angles, poses[:-1], poses[-1], mount)
    raw, fixed = wall_residual_m(ranges, angles), wall_residual_m(r2, a2)
    assert raw > 0.03 and fixed < 1e-4, (raw, fixed)
