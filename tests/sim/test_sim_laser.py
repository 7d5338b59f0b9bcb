"""Statistical checks that the LMS 291 model produces what it claims (``sextant.drivers.sim.laser``)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from sextant.drivers.sim.kinematics import constant_twist
from sextant.drivers.sim.laser import LaserConfig, Lms291
from sextant.drivers.sim.obstacles import Circles
from sextant.schemas import LaserScan
from sextant.world.geometry import Pose2, SegmentKind, Segments
from sextant.world.raycast import RayBundle, SegmentCaster

ORIGIN = Pose2(0.0, 0.0, 0.0)
# Mount at the robot origin so that geometry in the tests is the sensor's own.
CLEAN = LaserConfig(mount_x_m=0.0, range_noise_std_m=0.0, systematic_max_m=0.0, range_resolution_m=0.0)


def segments(
    p1: list,
    p2: list,
    *,
    kind: SegmentKind = SegmentKind.WALL,
    reflectivity: float = 0.5,
    rough: bool = True,
    visible: bool = True,
    owner: int = 0,
) -> Segments:
    a, b = np.array(p1, float).reshape(-1, 2), np.array(p2, float).reshape(-1, 2)
    n = a.shape[0]
    return Segments(
        a,
        b,
        np.full(n, reflectivity),
        np.full(n, rough),
        np.full(n, visible),
        np.full(n, int(kind), np.int8),
        np.full(n, owner, np.int32),
    )


def wall_x(x_m: float, half_length_m: float = 100.0, **kw: object) -> Segments:
    """A wall along y at x = x_m, facing a sensor at the origin looking along +x."""
    return segments([[x_m, -half_length_m]], [[x_m, half_length_m]], **kw)


def scan(
    world: Segments, config: LaserConfig = CLEAN, seed: int = 0, **kw: object
) -> tuple[np.ndarray, Lms291]:
    laser = Lms291(config, world, np.random.default_rng(seed))
    msg = laser.measure(0, constant_twist(ORIGIN, 0, 0.0, 0.0), **kw)
    return np.array(msg.ranges_m), laser


def angles(laser: Lms291) -> np.ndarray:
    return laser.beam_angles_rad


def near_edge_m(
    distance_m: float, bearing_rad: np.ndarray, beta_rad: float = CLEAN.beam_width_rad
) -> np.ndarray:
    """The seed's model of a rough wall at normal distance d: the footprint's nearest point returns."""
    return distance_m / np.cos(np.maximum(np.abs(bearing_rad) - beta_rad / 2, 0.0))


def fit_direction_rad(points: np.ndarray) -> float:
    """Direction of the total-least-squares line through the points, in (-pi/2, pi/2]."""
    centred = points - points.mean(axis=0)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    d = vt[0]
    return math.atan2(d[1], d[0])


# ------------------------------------------------------------------------------------ beam width
@pytest.mark.parametrize("distance_m", [8.0, 15.0])
def test_oblique_rough_wall_reads_the_near_edge_of_the_footprint(distance_m: float) -> None:
    ranges, laser = scan(wall_x(distance_m))
    a = angles(laser)
    beta = CLEAN.beam_width_rad
    sel = (a > math.radians(20)) & (a < math.radians(65))
    # Seed eq. (1): r = d / cos(alpha - beta/2), not the centre model d / cos(alpha).
    expected = distance_m / np.cos(a[sel] - beta / 2)
    np.testing.assert_allclose(ranges[sel], expected, atol=1e-6)
    assert np.all(distance_m / np.cos(a[sel]) - ranges[sel] > 0.01)


def test_line_direction_bias_is_half_the_beam_width_and_towards_the_sensor() -> None:
    config = dataclasses.replace(CLEAN, range_noise_std_m=0.01, range_resolution_m=0.01)
    ranges, laser = scan(wall_x(10.0), config, seed=3)
    a = angles(laser)
    sel = (a > math.radians(25)) & (a < math.radians(65)) & np.isfinite(ranges)
    pts = np.column_stack([ranges[sel] * np.cos(a[sel]), ranges[sel] * np.sin(a[sel])])
    direction = fit_direction_rad(pts)
    # The true wall runs along +y (pi/2). The far end of the fitted line comes towards the sensor
    # (x falls as y grows), i.e. the direction turns beyond pi/2 by gamma ~ beta/2 (seed eq. 2).
    gamma = direction - math.pi / 2 if direction > 0 else direction + math.pi / 2
    beta = config.beam_width_rad
    assert gamma == pytest.approx(beta / 2, rel=0.15)


def test_smooth_wall_has_a_smaller_bias_than_a_rough_one() -> None:
    rough, laser = scan(wall_x(10.0, rough=True))
    smooth, _ = scan(wall_x(10.0, rough=False, reflectivity=0.9))
    a = angles(laser)
    sel = (a > math.radians(20)) & (a < math.radians(45))
    centre = 10.0 / np.cos(a[sel])
    rough_shift = np.mean(centre - rough[sel])
    smooth_shift = np.nanmean(centre - smooth[sel])
    assert rough_shift > 0.03
    assert -1e-5 <= smooth_shift < 0.4 * rough_shift


def test_zero_beam_width_has_no_bias() -> None:
    ranges, laser = scan(wall_x(10.0), dataclasses.replace(CLEAN, beam_width_rad=0.0, sub_rays=1))
    a = angles(laser)
    sel = np.abs(a) < math.radians(65)
    np.testing.assert_allclose(ranges[sel], 10.0 / np.cos(a[sel]), atol=1e-6)


# ------------------------------------------------------------------------------------- interlace
def test_interlaced_sweeps_are_one_mirror_turn_apart_and_monotone_within_a_sweep() -> None:
    laser = Lms291(LaserConfig(), wall_x(10.0), np.random.default_rng(0))
    msg = laser.measure(123_000_000, constant_twist(ORIGIN, 0, 0.0, 0.0))
    phase = np.array(msg.interlace_phase)
    offset_us = np.array(msg.beam_time_offset_us)
    period_us = 1e6 / 75.0
    assert len(msg.ranges_m) == 361 and msg.header.stamp_ns == 123_000_000
    assert msg.angle_increment_rad == pytest.approx(math.radians(0.5))
    assert list(phase[:4]) == [0, 1, 0, 1] and phase.sum() == 180
    for p in (0, 1):
        assert np.all(np.diff(offset_us[phase == p]) > 0)
    # The beam 0.5 deg after a phase-0 beam is taken one mirror turn (13.33 ms) plus 0.5/360 of a turn later.
    lag = offset_us[1::2] - offset_us[0:-1:2]
    np.testing.assert_allclose(lag, period_us * (1 + 0.5 / 360), atol=1.0)
    assert offset_us[0] == 0 and offset_us.max() < 2 * period_us


def test_each_beam_is_cast_from_the_pose_at_its_own_time() -> None:
    rate = 1.0  # rad/s, a fast turn makes the two sweeps visibly disagree
    laser = Lms291(CLEAN, wall_x(10.0), np.random.default_rng(0))
    ranges = np.array(laser.measure(0, constant_twist(ORIGIN, 0, 0.0, rate)).ranges_m)
    a = laser.beam_angles_rad + rate * laser.beam_time_offsets_s
    sel = np.abs(a) < math.radians(60)
    own_time = near_edge_m(10.0, a[sel])
    from_start = near_edge_m(10.0, laser.beam_angles_rad[sel])
    assert np.max(np.abs(ranges[sel] - own_time)) < 1e-3
    assert np.max(np.abs(ranges[sel] - from_start)) > 0.1


# --------------------------------------------------------------------------------- range errors
def test_range_noise_and_systematic_error_match_the_configuration() -> None:
    config = LaserConfig(mount_x_m=0.0)
    laser = Lms291(config, wall_x(10.0, reflectivity=0.5), np.random.default_rng(7))
    a = laser.beam_angles_rad
    sel = np.abs(a) < math.radians(10)
    readings = np.array([laser.measure(i, constant_twist(ORIGIN, i, 0.0, 0.0)).ranges_m for i in range(300)])[
        :, sel
    ]
    truth = near_edge_m(10.0, a[sel])
    error = readings - truth
    # Per beam, the mean error is this device's systematic error (within what 300 scans resolve).
    np.testing.assert_allclose(error.mean(axis=0), laser.systematic_error_m[sel], atol=0.0025)
    # Scatter: 10 mm statistical error (slightly more for the echo's energy) plus 1 cm quantisation.
    energy = 0.5 * (30.0 / 10.0) ** 2 / 0.1
    expected = math.hypot(0.01 * math.sqrt(1 + 1 / energy), 0.01 / math.sqrt(12))
    assert error.std(axis=0).mean() == pytest.approx(expected, rel=0.1)
    assert np.all(np.abs(laser.systematic_error_m) <= config.systematic_max_m)


def test_systematic_error_is_centimetres_and_differs_between_devices() -> None:
    biases = [
        Lms291(LaserConfig(), wall_x(10.0), np.random.default_rng(s)).systematic_error_m for s in range(40)
    ]
    offsets = np.array([b.mean() for b in biases])
    assert 0.008 < offsets.std() < 0.03
    assert np.max(np.abs(np.concatenate(biases))) <= 0.035


def test_maximum_range_depends_on_reflectivity() -> None:
    dark, _ = scan(wall_x(35.0, reflectivity=0.1))
    grey, laser = scan(wall_x(35.0, reflectivity=0.2))
    centre = np.abs(angles(laser)) < math.radians(5)
    assert np.all(np.isnan(dark[centre]))  # 30 m at 10 %
    assert np.all(np.isfinite(grey[centre]))  # 30 m * sqrt(2) = 42 m at 20 %
    far, _ = scan(wall_x(85.0, reflectivity=1.0))
    assert np.all(np.isnan(far))  # 80 m is the device's limit whatever the target


# --------------------------------------------------------------------------- what is (not) seen
def test_glass_is_not_seen_and_the_beam_goes_through() -> None:
    glass = wall_x(5.0, half_length_m=3.0, kind=SegmentKind.GLASS, visible=False)
    world = Segments.concat([glass, wall_x(10.0)])
    ranges, laser = scan(world)
    centre = np.abs(angles(laser)) < math.radians(20)
    assert np.all(ranges[centre] > 9.9)
    opaque = Segments.concat([wall_x(5.0, half_length_m=3.0, owner=1), wall_x(10.0)])
    seen, _ = scan(opaque)
    assert np.all(seen[centre] < 5.5)


def box(cx: float, cy: float, half_m: float, owner: int) -> Segments:
    c = np.array(
        [
            [cx - half_m, cy - half_m],
            [cx + half_m, cy - half_m],
            [cx + half_m, cy + half_m],
            [cx - half_m, cy + half_m],
        ]
    )
    return segments(c, np.roll(c, -1, axis=0), kind=SegmentKind.PILLAR, owner=owner)


def test_mixed_pixels_lie_between_foreground_and_background() -> None:
    front_face, back_m = 10.0, 10.6  # closer together than a pulse length: echoes merge
    world = Segments.concat([box(front_face + 0.5, 0.0, 0.5, owner=1), wall_x(back_m, owner=2)])
    ranges, laser = scan(world)
    a = angles(laser)
    sel = np.abs(a) < math.radians(8)
    fore, back = near_edge_m(front_face, a[sel]), near_edge_m(back_m, a[sel])
    r = ranges[sel]
    assert np.all((r >= fore - 1e-5) & (r <= back + 1e-5))
    between = (r > fore + 0.05) & (r < back - 0.05)
    assert between.sum() >= 2  # both edges of the pillar


def test_separated_surfaces_give_no_mixed_pixels() -> None:
    front_face, back_m = 10.0, 14.0
    world = Segments.concat([box(front_face + 0.5, 0.0, 0.5, owner=1), wall_x(back_m, owner=2)])
    ranges, laser = scan(world, LaserConfig(mount_x_m=0.0), seed=5)
    a = angles(laser)
    sel = np.abs(a) < math.radians(8)
    fore, back = near_edge_m(front_face, a[sel]), near_edge_m(back_m, a[sel])
    r = ranges[sel]
    near_either = (np.abs(r - fore) < 0.06) | (np.abs(r - back) < 0.06)
    assert np.all(near_either)
    assert np.any(np.abs(r - fore) < 0.06) and np.any(np.abs(r - back) < 0.06)


def test_nose_down_tilt_puts_long_beams_into_the_floor() -> None:
    world = wall_x(50.0, reflectivity=0.9)
    level, laser = scan(world)
    pitch = math.radians(0.5)  # REP-103: positive pitch is nose down
    tilted, _ = scan(world, tilt_rad=(pitch, 0.0))
    centre = np.abs(angles(laser)) < math.radians(2)
    assert np.all(np.abs(level[centre] - 50.0) < 0.05)
    # The lower half of the beam reaches the floor first: h / tan(pitch + edge * beta / 2).
    expected = CLEAN.mount_height_m / math.tan(pitch + CLEAN.floor_edge_fraction * CLEAN.beam_width_rad / 2)
    np.testing.assert_allclose(tilted[centre], expected, rtol=0.02)


def test_nose_up_tilt_sends_beams_over_low_obstacles() -> None:
    low = wall_x(40.0, half_length_m=5.0, kind=SegmentKind.OBSTACLE, owner=1)  # 1 m high
    world = Segments.concat([low, wall_x(60.0, reflectivity=0.9, owner=2)])
    level, laser = scan(world)
    up, _ = scan(world, tilt_rad=(math.radians(-2.0), 0.0))
    centre = np.abs(angles(laser)) < math.radians(2)
    assert np.all(np.abs(level[centre] - 40.0) < 0.05)
    assert np.all(np.abs(up[centre] - 60.0) < 0.1)


def test_people_and_extra_segments_are_seen() -> None:
    people = Circles.people(np.array([[5.0, 0.0]]))
    ranges, laser = scan(wall_x(10.0), circles=people)
    centre = np.abs(angles(laser)) < math.radians(0.3)
    np.testing.assert_allclose(ranges[centre], 4.75, atol=0.01)
    board = segments([[3.0, -0.5]], [[3.0, 0.5]], kind=SegmentKind.OBSTACLE, owner=9)
    with_board, _ = scan(wall_x(10.0), extra=board)
    np.testing.assert_allclose(with_board[centre], 3.0, atol=0.01)


# ----------------------------------------------------------------------------------- repeatable
def test_same_seed_same_scan_and_a_different_seed_differs() -> None:
    world = Segments.concat([wall_x(10.0), box(6.0, 2.0, 0.4, owner=3)])

    def run(seed: int) -> list[LaserScan]:
        laser = Lms291(LaserConfig(), world, np.random.default_rng(seed))
        return [laser.measure(i * 10**8, constant_twist(ORIGIN, 0, 0.5, 0.2)) for i in range(5)]

    a, b, c = run(11), run(11), run(12)
    assert [m.SerializeToString() for m in a] == [m.SerializeToString() for m in b]
    assert [m.ranges_m for m in a] != [m.ranges_m for m in c]


def test_bad_configuration_is_refused_with_its_name() -> None:
    with pytest.raises(ValueError, match="resolution_rad"):
        LaserConfig(resolution_rad=math.radians(0.3))
    with pytest.raises(ValueError, match="beam_width_rad"):
        LaserConfig(beam_width_rad=-0.01)


# ------------------------------------------------------------------------------ the acceleration
def brute_force_ranges(
    world: Segments, origins: np.ndarray, angles_rad: np.ndarray, max_m: float
) -> np.ndarray:
    d = np.column_stack([np.cos(angles_rad), np.sin(angles_rad)])[:, None, :]
    o = origins[:, None, :]
    p1, e = world.p1[None, :, :], (world.p2 - world.p1)[None, :, :]
    w = p1 - o
    denom = d[..., 0] * e[..., 1] - d[..., 1] * e[..., 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w[..., 0] * e[..., 1] - w[..., 1] * e[..., 0]) / denom
        u = (w[..., 0] * d[..., 1] - w[..., 1] * d[..., 0]) / denom
    ok = (t > 1e-6) & (t <= max_m) & (u >= 0) & (u <= 1) & world.laser_visible[None, :]
    return np.where(ok, t, np.inf).min(axis=1)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_accelerated_caster_agrees_with_brute_force(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = 800
    mid = rng.uniform(-60, 60, (n, 2))
    half = rng.uniform(0.05, 4.0, n)[:, None] * np.column_stack(
        [np.cos(t := rng.uniform(0, np.pi, n)), np.sin(t)]
    )
    world = segments(mid - half, mid + half, visible=True)
    world = dataclasses.replace(world, laser_visible=rng.random(n) > 0.1)
    # A whole-turn fan of rays from origins spread by 2 cm (a robot moving during its scan).
    rays = 2000
    angles_rad = rng.uniform(-np.pi, np.pi, rays) + rng.uniform(-np.pi, np.pi)
    origins = rng.uniform(-5, 5, 2) + rng.normal(0, 0.01, (rays, 2))
    hits = SegmentCaster(world, cell_m=5.0).cast(RayBundle.from_rays(origins, angles_rad), 50.0)
    expected = brute_force_ranges(world, origins, angles_rad, 50.0)
    np.testing.assert_array_equal(np.isfinite(hits.range_m), np.isfinite(expected))
    np.testing.assert_allclose(
        hits.range_m[np.isfinite(expected)], expected[np.isfinite(expected)], rtol=1e-9
    )
