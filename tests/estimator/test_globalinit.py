"""Global initialisation against real DXF maps and simulated LMS 291 scans, with clutter.

The hall comes from the venue generator (``world.dxf`` scanned by the simulator, ``map.dxf`` given to the
search: CAD error, moved sliding walls, material and leaned objects that are not in the map).
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from sextant.drivers.sim.robot import SimConfig, SimRobot
from sextant.drivers.sim.venues.common import feature, rectangle, rotate_parts, write_venue
from sextant.drivers.sim.venues.hall import PILLAR_SHAPES, make_hall
from sextant.schemas import Header, InitialPose, VelocityCommand
from sextant.schemas.estimation_pb2 import GlobalInitResult
from sextant.services.estimator.core import EstimatorCore
from sextant.services.estimator.globalinit import GlobalInitConfig, GlobalSearch, Rays, movable_walls
from sextant.services.estimator.laser import Mount, OdomTrack, scan_beams
from sextant.services.estimator.mapmodel import MapModel
from sextant.world.geometry import wrap_angle
from sextant.world.map import FeatureKind, WorldMap, read_dxf, write_dxf

NS = 1_000_000_000
HALL_SEED = 7  # a development seed: the reported figures come from seeds >= 1000 (benchmarks/estimator.py)


def near(h, truth: np.ndarray, m: float = 0.2, deg: float = 3.0) -> bool:
    return (
        math.dist((h.x_m, h.y_m), truth[:2]) < m and abs(math.degrees(wrap_angle(h.yaw_rad - truth[2]))) < deg
    )


def views(venue: Path, pose: np.ndarray, seed: int, turn: bool = False) -> Rays:
    """Scans of the simulated robot standing at ``pose`` (or turning in place from it), as rays."""
    robot = SimRobot(SimConfig(venue=venue, seed=seed, start=list(pose)), "r1", 0)
    odom, scans = OdomTrack(), []
    while robot.stamp_ns < (12.0 if turn else 0.3) * NS:
        if turn and robot.stamp_ns > 0.3 * NS:
            robot.command(VelocityCommand(linear_mps=0.0, angular_radps=0.6))
        for stream, msg in robot.advance(robot.stamp_ns + NS // 20):
            if stream == "odom":
                odom.add(msg)
            elif stream == "scan":
                scans.append(msg)
    still = [s for s in scans if s.header.stamp_ns < 0.1 * NS] or scans[:1]  # before the turn starts
    chosen = still[-1:]
    if turn:
        later = [s for s in scans if s.header.stamp_ns > chosen[0].header.stamp_ns]
        chosen += later[len(later) // 6 :: max(1, len(later) // 6)][:5]
    beams = [scan_beams(s, Mount(), odom, True) for s in chosen]
    return Rays.from_beams(beams, [odom.at(np.array([s.header.stamp_ns]))[0] for s in chosen])


def distance_to(world: WorldMap, xy: np.ndarray) -> float:
    segs = world.laser_segments()
    d = segs.p2 - segs.p1
    t = np.clip(((xy - segs.p1) * d).sum(1) / np.maximum((d * d).sum(1), 1e-12), 0.0, 1.0)
    return float(np.hypot(*(segs.p1 + t[:, None] * d - xy).T).min())


@pytest.fixture(scope="module")
def hall(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, WorldMap, GlobalSearch]:
    venue = tmp_path_factory.mktemp("hall")
    write_venue(venue, make_hall(seed=HALL_SEED))
    given = read_dxf(venue / "map.dxf")
    model = MapModel.from_world(given)
    return venue, read_dxf(venue / "world.dxf"), GlobalSearch(model, movable=movable_walls(given, model))


def open_floor_poses(world: WorldMap, search: GlobalSearch, n: int, seed: int) -> list[np.ndarray]:
    """Random poses at least 3 m from anything in the world (the truth, which only the test reads)."""
    rng = np.random.default_rng(seed)
    x0, y0, x1, y1 = search.field.bounds_m
    out: list[np.ndarray] = []
    while len(out) < n:
        p = np.array(
            [rng.uniform(x0 + 3, x1 - 3), rng.uniform(y0 + 3, y1 - 3), rng.uniform(-math.pi, math.pi)]
        )
        if distance_to(world, p[:2]) > 3.0:
            out.append(p)
    return out


def test_truth_is_among_the_hypotheses_and_a_choice_is_right(hall) -> None:
    venue, world, search = hall
    for k, truth in enumerate(open_floor_poses(world, search, 3, seed=5)):
        result = search.search(views(venue, truth, seed=k))
        assert result.hypotheses, result.reason
        assert [h.score for h in result.hypotheses] == sorted(
            (h.score for h in result.hypotheses), reverse=True
        )
        assert any(near(h, truth) for h in result.hypotheses), (truth, result.hypotheses[:3], result.reason)
        if result.chosen is not None:
            assert near(result.chosen, truth), (truth, result.chosen, result.reason)
        assert result.cpu_s < 30.0  # generous: the machine is shared; the benchmark reports the figure


def test_turning_in_place_sees_more_and_still_finds_the_truth(hall) -> None:
    venue, world, search = hall
    truth = open_floor_poses(world, search, 1, seed=9)[0]
    rays = views(venue, truth, seed=3, turn=True)
    assert rays.scans == 6 and len(rays) > 600
    result = search.search(rays)
    assert any(near(h, truth) for h in result.hypotheses), (truth, result.hypotheses[:3], result.reason)
    if result.chosen is not None:
        assert near(result.chosen, truth)


def test_clutter_around_the_robot_does_not_win(hall, tmp_path: Path) -> None:
    """Boxes around the robot that the map lacks: their beams end in free space and cost little."""
    venue, world, search = hall
    truth = open_floor_poses(world, search, 1, seed=21)[0]
    boxes = [
        feature(
            FeatureKind.OBSTACLE,
            rotate_parts(
                rectangle(-0.4, -0.3, 0.4, 0.3),
                angle,
                (truth[0] + 2.5 * math.cos(angle), truth[1] + 2.5 * math.sin(angle)),
            ),
        )
        for angle in np.linspace(0, 2 * math.pi, 4, endpoint=False) + 0.3
    ]
    cluttered = tmp_path / "cluttered"
    cluttered.mkdir()
    for name in ("map.dxf", "world.json", "mission.xml"):
        (cluttered / name).write_bytes((venue / name).read_bytes())
    write_dxf(WorldMap(world.features + tuple(boxes), world.grid_points_m), cluttered / "world.dxf")
    close = lambda r: int((np.hypot(*(r.end_m - r.origin_m).T) < 3.2).sum())  # noqa: E731
    clean, rays = views(venue, truth, seed=4), views(cluttered, truth, seed=4)
    assert close(rays) > close(clean) + 20  # the boxes are in the scan
    result = search.search(rays)
    assert any(near(h, truth) for h in result.hypotheses), (truth, result.hypotheses[:3], result.reason)
    if result.chosen is not None:
        assert near(result.chosen, truth)


def symmetric_hall(directory: Path) -> Path:
    """A 100 x 40 m hall with identical pillars on a regular grid: turned by 180 deg it is itself."""
    walls = [feature(FeatureKind.WALL, list(rectangle(0.0, 0.0, 100.0, 40.0)))]
    pillars = [
        feature(FeatureKind.PILLAR, rotate_parts(PILLAR_SHAPES["rounded"](), 0.0, (x, y)), label="rounded")
        for x in (12.5, 37.5, 62.5, 87.5)
        for y in (12.5, 27.5)
    ]
    world = WorldMap(tuple(walls + pillars))
    directory.mkdir(parents=True, exist_ok=True)
    for name in ("world.dxf", "map.dxf"):
        write_dxf(world, directory / name)
    (directory / "world.json").write_text("{}")
    return directory


def test_a_truly_symmetric_spot_is_ambiguous(tmp_path: Path) -> None:
    venue = symmetric_hall(tmp_path / "sym")
    search = GlobalSearch(MapModel.from_world(read_dxf(venue / "map.dxf")))
    truth = np.array([30.0, 18.0, 0.4])
    mirror = np.array([100.0 - truth[0], 40.0 - truth[1], float(wrap_angle(truth[2] + math.pi))])
    result = search.search(views(venue, truth, seed=1, turn=True))
    assert result.chosen is None and result.ambiguous, result.reason
    assert "ambiguous" in result.reason
    assert any(near(h, truth) for h in result.hypotheses)
    assert any(near(h, mirror) for h in result.hypotheses)


def test_a_region_limits_the_search(tmp_path: Path) -> None:
    """The operator's region around one of the two symmetric places: that one is found and chosen."""
    venue = symmetric_hall(tmp_path / "sym")
    search = GlobalSearch(MapModel.from_world(read_dxf(venue / "map.dxf")))
    truth = np.array([30.0, 18.0, 0.4])
    result = search.search(views(venue, truth, seed=1, turn=True), region_m=(0.0, 0.0, 50.0, 40.0))
    assert all(h.x_m <= 50.0 for h in result.hypotheses)
    assert result.chosen is not None and near(result.chosen, truth), result.reason
    with pytest.raises(ValueError, match="region"):
        search.search(views(venue, truth, seed=1), region_m=(50.0, 0.0, 10.0, 40.0))


def test_the_estimator_starts_from_a_chosen_hypothesis(tmp_path: Path) -> None:
    """The core asked for global initialisation answers on ``global_init`` and then publishes poses."""
    venue = symmetric_hall(tmp_path / "sym")
    model = MapModel.from_world(read_dxf(venue / "map.dxf"))
    core = EstimatorCore("r1", model)
    truth = np.array([30.0, 18.0, 0.4])
    robot = SimRobot(SimConfig(venue=venue, seed=2, start=list(truth)), "r1", 0)
    request = InitialPose(header=Header(stamp_ns=0), global_search=True, region_m=[0.0, 0.0, 50.0, 40.0])
    assert core.handle("sx/r1/initial_pose", request) == []
    answers: list[GlobalInitResult] = []
    poses = []
    while robot.stamp_ns < 3 * NS:
        for stream, msg in robot.advance(robot.stamp_ns + NS // 20):
            if stream in ("odom", "scan"):
                for out in core.handle(f"sx/r1/{stream}", msg):
                    (answers if out.stream == "global_init" else poses).append(out.msg)
    assert len(answers) == 1
    answer = answers[0]
    assert answer.chosen == 0 and not answer.ambiguous, answer.reason
    assert math.dist((answer.hypotheses[0].x_m, answer.hypotheses[0].y_m), truth[:2]) < 0.2
    assert poses and math.dist((poses[-1].x_m, poses[-1].y_m), truth[:2]) < 0.1


def test_a_bad_request_is_answered_with_its_reason(tmp_path: Path) -> None:
    venue = symmetric_hall(tmp_path / "sym")
    core = EstimatorCore("r1", MapModel.from_world(read_dxf(venue / "map.dxf")))
    core.handle("sx/r1/initial_pose", InitialPose(global_search=True, region_m=[1.0, 2.0, 3.0]))
    robot = SimRobot(SimConfig(venue=venue, seed=2, start=[30.0, 18.0, 0.0]), "r1", 0)
    outs = []
    while robot.stamp_ns < NS:
        for stream, msg in robot.advance(robot.stamp_ns + NS // 20):
            if stream in ("odom", "scan"):
                outs += core.handle(f"sx/r1/{stream}", msg)
    answers = [o.msg for o in outs if o.stream == "global_init"]
    assert len(answers) == 1 and answers[0].chosen == -1
    assert "region_m" in answers[0].reason and "3 values" in answers[0].reason
    assert not [o for o in outs if o.stream == "pose"]  # no pose without a start


def test_a_search_over_its_cpu_budget_answers_with_what_it_has(hall) -> None:
    """A budget too small for every heading: the search stops early, says so, and does not choose
    unless the best leads by ``partial_margin`` (the untried headings may hold the truth)."""
    venue, world, _ = hall
    given = read_dxf(venue / "map.dxf")
    model = MapModel.from_world(given)
    config = GlobalInitConfig(cpu_budget_s=0.01, heading_chunk=4)
    search = GlobalSearch(model, config, movable=movable_walls(given, model))
    truth = open_floor_poses(world, search, 1, seed=9)[0]
    result = search.search(views(venue, truth, seed=3, turn=True))
    assert result.budget_hit, result.reason
    match = re.search(r"hit the CPU budget of 0.01 s: (\d+) of (\d+) headings searched", result.reason)
    assert match and 0 < int(match[1]) < int(match[2]), result.reason
    assert result.hypotheses
    if result.chosen is not None:
        assert result.hypotheses[0].score - result.hypotheses[1].score >= config.partial_margin
    unhurried = GlobalSearch(model, movable=movable_walls(given, model)).search(views(venue, truth, 3, True))
    assert not unhurried.budget_hit and "budget" not in unhurried.reason, unhurried.reason


@pytest.mark.parametrize(
    ("field", "value"), [("cpu_budget_s", 0.0), ("coarse_budget_share", 1.5), ("heading_chunk", 0)]
)
def test_a_bad_budget_is_refused_by_name(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        GlobalInitConfig(**{field: value}).validate()


def test_an_object_drawn_but_not_there_does_not_make_the_mirror_image_win(tmp_path: Path) -> None:
    """The map draws a wall beside the robot that the world lacks: the true pose's beams pass through it
    and are penalised, the hall's mirror image is not; that must not become a (wrong) choice."""
    venue = symmetric_hall(tmp_path / "sym")
    truth = np.array([30.0, 18.0, 0.4])
    mirror = np.array([100.0 - truth[0], 40.0 - truth[1], float(wrap_angle(truth[2] + math.pi))])
    box = feature(FeatureKind.WALL, list(rectangle(32.0, 18.5, 32.5, 20.5)))
    world = read_dxf(venue / "world.dxf")
    write_dxf(WorldMap((*world.features, box), world.grid_points_m), venue / "map.dxf")
    search = GlobalSearch(MapModel.from_world(read_dxf(venue / "map.dxf")))
    result = search.search(views(venue, truth, seed=1))
    best = result.hypotheses[0]
    assert near(best, mirror), (best, result.reason)  # the penalty alone ranks the mirror first
    assert result.chosen is None and "without the penalty" in result.reason, result.reason
    assert any(near(h, truth) for h in result.hypotheses)
