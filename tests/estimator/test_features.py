"""Wall, pillar, bearing and stick measurements from simulated LMS 291 scans of small scenes."""

from __future__ import annotations

import math

import numpy as np

from sextant.services.estimator.features import (
    BearingMeasurement,
    FeatureConfig,
    FeatureExtractor,
    PointMeasurement,
    WallMeasurement,
)
from sextant.services.estimator.laser import line_direction_bias_rad
from sextant.services.estimator.mapmodel import MapModel
from sextant.world.geometry import Pose2
from sextant.world.map import WorldMap
from tests.estimator.scenes import DEG, beams, pillar, stick, vec, wall

EXACT = {"systematic_max_m": 0.0, "range_noise_std_m": 0.0, "range_resolution_m": 0.0}


def extractor(features, **cfg) -> FeatureExtractor:
    return FeatureExtractor(MapModel.from_world(WorldMap(tuple(features))), FeatureConfig(**cfg))


def measure(ex: FeatureExtractor, world, pose: Pose2, **laser):
    return ex.extract(beams(world, pose, **laser), vec(pose), 0.01, 0.001)


def test_wall_seen_square_on_gives_distance_and_orientation():
    w = [wall(-20.0, 10.0, 40.0, 10.0)]
    pose = Pose2(0.0, 0.0, math.pi / 2 - 0.1)
    (m,) = [m for m in measure(extractor(w), w, pose, **EXACT) if isinstance(m, WallMeasurement)]
    e, _ = m.error(vec(pose))
    assert abs(e[0]) < 0.005 and abs(e[1]) < 0.1 * DEG
    assert m.points > 30


def test_a_wall_seen_only_obliquely_is_not_used():
    # The wall's perpendicular from the robot lies 30 deg outside the field of view: only oblique beams.
    w = [wall(-20.0, 10.0, 60.0, 10.0)]
    pose = Pose2(0.0, 0.0, -math.radians(30.0))
    assert not [m for m in measure(extractor(w), w, pose) if isinstance(m, WallMeasurement)]
    # Turned so that the perpendicular is inside the view, the same wall is used again.
    pose = Pose2(0.0, 0.0, math.radians(60.0))
    assert [m for m in measure(extractor(w), w, pose) if isinstance(m, WallMeasurement)]


def test_the_fifteen_degree_rule_bounds_the_points_used():
    w = [wall(-60.0, 8.0, 60.0, 8.0)]
    ex = extractor(w)
    pose = Pose2(0.0, 0.0, math.pi / 2)
    (m,) = measure(ex, w, pose)
    beams_within = 2 * 15 / 0.5 + 1  # +-15 deg at 0.5 deg
    assert beams_within - 3 <= m.points <= beams_within + 1
    ex_wide = extractor(w, perpendicular_limit_rad=math.radians(40.0))
    assert measure(ex_wide, w, pose)[0].points > 1.5 * beams_within


def test_beam_width_bias_matches_the_seed_and_the_model_removes_it():
    assert abs(line_direction_bias_rad(math.radians(60.0), 0.01) - 0.005) < 0.001  # eq. (2): beta / 2
    # A wall seen only on one side, at 25-60 deg incidence: the centre-point model tilts the line.
    w = [wall(10.0, 20.0, 35.0, 20.0)]
    pose = Pose2(0.0, 0.0, math.pi / 4)
    wide = {"perpendicular_limit_rad": math.radians(80.0)}
    on = measure(extractor(w, **wide), w, pose, **EXACT)[0]
    off = measure(extractor(w, beam_width_model=False, **wide), w, pose, **EXACT)[0]
    err_on, err_off = abs(on.error(vec(pose))[0][1]), abs(off.error(vec(pose))[0][1])
    assert err_off > 0.003 and err_on < 0.3 * err_off, (err_on, err_off)


def test_pillar_icp_recovers_a_known_offset():
    truth = [pillar(8.0, 2.0, "flats"), wall(-5.0, -30, -5.0, 30)]
    offset = np.array([0.03, -0.02])
    drawn = [pillar(8.0 - offset[0], 2.0 - offset[1], "flats")]  # the map has the pillar 3.6 cm off
    pose = Pose2(0.0, 0.0, 0.2)
    ms = [m for m in measure(extractor(drawn), truth, pose) if isinstance(m, PointMeasurement)]
    (m,) = ms
    # The measured relative position is the true pillar's: the error against the map is the offset.
    e, _ = m.error(vec(pose))
    R = np.array([[math.cos(0.2), math.sin(0.2)], [-math.sin(0.2), math.cos(0.2)]])
    assert np.linalg.norm(e - (-(R @ offset))) < 0.006
    assert m.points >= 5


def test_far_pillars_give_bearings_only_without_far_ranges():
    world = [pillar(45.0, 1.0, "rounded")]
    pose = Pose2(0.0, 0.0, 0.0)
    ms = measure(extractor(world, far_pillar_ranges=False), world, pose)
    assert len(ms) == 1 and isinstance(ms[0], BearingMeasurement)
    assert abs(ms[0].error(vec(pose))[0][0]) < 3 * ms[0].sigma_rad
    near = measure(extractor(world), world, Pose2(38.0, 0.0, 0.0))
    assert isinstance(near[0], PointMeasurement)


def test_sticks_are_verified_only_where_a_grid_point_is():
    grid = ((10.0, 3.0), (12.0, -4.0))
    model_world = WorldMap((), grid)
    ex = FeatureExtractor(MapModel.from_world(model_world), FeatureConfig())
    world = [stick(10.0, 3.0), stick(7.0, -2.0)]  # one on a grid point, one where no grid point is
    pose = Pose2(0.0, 0.0, 0.0)
    for k in range(3):
        out = ex.extract(beams(world, pose, seed=k), vec(pose), 0.01, 0.001)
        assert bool(out) == (k == 2)  # unverified sightings are not used
    assert ex.sticks[0].verified and 1 not in ex.sticks
    (m,) = out
    assert m.kind == "stick" and m.ident == 0 and np.linalg.norm(m.error(vec(pose))[0]) < 0.03


def test_leaned_tube_points_in_front_of_the_pillar_are_cut_off_by_the_icp_gate():
    from sextant.drivers.sim.venues.hall import _leaned_object

    p = pillar(6.0, 1.0, "recessed")
    tube = _leaned_object("recessed", math.pi, (6.0, 1.0))  # in the recess facing the robot
    pose = Pose2(0.0, 0.5, 0.0)
    (clean,) = measure(extractor([p]), [p], pose)
    (robust,) = measure(extractor([p]), [p, tube], pose)
    assert robust.points < clean.points  # the tube's points are not the pillar's


def test_a_far_pillar_with_a_hidden_edge_gives_no_bearing():
    p = pillar(45.0, 1.0, "rounded")
    pose = Pose2(0.0, 0.0, 0.0)
    bearings = {"bearing_edge_check": True, "far_pillar_ranges": False}
    (seen,) = measure(extractor([p], **bearings), [p], pose, **EXACT)
    assert isinstance(seen, BearingMeasurement)
    # A screen at 30 m hides the pillar's lower edge (the silhouette spans ~0.014-0.030 rad): the mean
    # angle of what is left would be biased, so the pillar gives no bearing at all.
    screen = wall(30.0, -1.0, 30.0, 0.5)
    ms = measure(extractor([p], **bearings), [p, screen], pose, **EXACT)
    assert not [m for m in ms if isinstance(m, BearingMeasurement)]
    ms = measure(extractor([p], far_pillar_ranges=False), [p, screen], pose, **EXACT)  # check off
    assert [m for m in ms if isinstance(m, BearingMeasurement)]


def test_a_far_bearing_is_as_precise_as_the_beam_grid_allows():
    p = pillar(35.0, 2.0, "flats")
    errors, sigmas = [], []
    for k in range(40):
        pose = Pose2(0.0, 0.02 * k, 0.0011 * k)  # the beam grid falls differently on the silhouette
        ex = extractor([p], far_pillar_ranges=False)
        ms = [m for m in measure(ex, [p], pose, seed=k) if isinstance(m, BearingMeasurement)]
        if ms:
            errors.append(ms[0].error(vec(pose))[0][0])
            sigmas.append(ms[0].sigma_rad)
    assert len(errors) > 30
    spacing = math.radians(0.5)
    assert float(np.std(errors)) < 0.5 * spacing  # a beam spacing, uniformly: spacing / sqrt(12)
    assert float(np.std(errors)) < 1.2 * float(np.mean(sigmas))  # the stated sigma covers it


def test_a_far_pillar_gives_its_range_to_a_centimetre_and_its_bearing():
    p = pillar(30.0, 14.0, "rounded")  # 33 m ahead-left: too few points for ICP
    radial, stated, stated_across = [], [], []
    for k in range(30):
        pose = Pose2(0.05 * k, 0.02 * k, 0.0011 * k)  # the beam grid falls differently on the silhouette
        ms = measure(extractor([p]), [p], pose, seed=k)
        assert len(ms) == 1 and isinstance(ms[0], PointMeasurement) and ms[0].kind == "pillar_rb"
        m = ms[0]
        assert m.points < FeatureConfig().min_icp_points
        e, _ = m.error(vec(pose))
        u = (m.z - m.mount_m) / np.linalg.norm(m.z - m.mount_m)
        t = np.array([-u[1], u[0]])
        radial.append(float(e @ u))
        stated.append(math.sqrt(float(u @ m.cov @ u)))
        stated_across.append(math.sqrt(float(t @ m.cov @ t)))
    # The range to a centimetre or two (beam noise, quantisation, the device's bias of this seed's
    # LMS); across the line of sight only as well as the bearing (a beam spacing at 33 m is 0.29 m).
    rms = float(np.sqrt(np.mean(np.square(radial))))
    assert rms < 0.025
    assert rms < 1.5 * float(np.mean(stated))
    assert float(np.mean(stated_across)) > 3 * float(np.mean(stated))
    (bearing,) = measure(extractor([p], far_pillar_ranges=False), [p], Pose2(0.0, 0.0, 0.0))
    assert isinstance(bearing, BearingMeasurement)


def test_a_far_pillars_range_is_unbiased_where_the_beams_first_return_comes_from(rays: int = 5):
    # Noise-free scans of far pillars of every shape, the beam grid falling on each silhouette at
    # every phase (a beam spacing at 38 m is 0.33 m): the range model must put each beam's return
    # where the footprint's rays hit, not at the nearest point of the whole cone (that reads ~6 mm
    # long on average, which puts the robot behind the truth along its way).
    radial = []
    for shape in ("rounded", "flats", "recessed"):
        for q in range(4):
            p = pillar(38.0, 9.0, shape, q * math.pi / 4)
            for j in range(10):
                pose = Pose2(0.0, 0.034 * j, 0.0)
                for m in measure(extractor([p], footprint_rays=rays), [p], pose, **EXACT):
                    if getattr(m, "kind", "") == "pillar_rb":
                        e, _ = m.error(vec(pose))
                        u = (m.z - m.mount_m) / float(np.linalg.norm(m.z - m.mount_m))
                        radial.append(float(e @ u))
    assert len(radial) > 100
    assert abs(float(np.mean(radial))) < 0.003  # 1.8 mm (chords of the arcs); the whole cone: 6.1
    assert float(np.sqrt(np.mean(np.square(radial)))) < 0.006  # 4.3 mm; the whole cone: 7.9


def test_a_pillars_icp_position_is_unbiased_where_footprints_straddle_its_corners():
    # Noise-free scans of pillars of every shape 12-18 m away (footprints of 12-18 cm over corners,
    # recesses and rounded edges), the beam grid at several phases: the flat-surface beam-width
    # model alone puts them 3.0 mm near on average, rms 8.0 mm (recessed: 6.7 mm near); refined on
    # each beam's expected first return (``footprint_icp``): -0.4 mm, rms 4.9 mm.
    radial = []
    for shape in ("rounded", "flats", "recessed"):
        for dist in (12.0, 15.0, 18.0):
            for q in range(4):
                p = pillar(dist, 3.0, shape, q * math.pi / 4)
                for j in range(6):
                    pose = Pose2(0.0, 0.021 * j, 0.0)
                    for m in measure(extractor([p]), [p], pose, **EXACT):
                        if getattr(m, "kind", "") == "pillar":
                            e, _ = m.error(vec(pose))
                            u = (m.z - m.mount_m) / float(np.linalg.norm(m.z - m.mount_m))
                            radial.append(float(e @ u))
    assert len(radial) > 100
    assert abs(float(np.mean(radial))) < 0.0015
    assert float(np.sqrt(np.mean(np.square(radial)))) < 0.006
