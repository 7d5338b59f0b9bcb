"""Foxglove companions: viewable channels are also written in Foxglove's schemas, and decode with them."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.LaserScan_pb2 import LaserScan as FoxgloveLaserScan
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from google.protobuf.descriptor_pb2 import FileDescriptorSet
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from sextant.drivers.sim.venues.common import feature
from sextant.schemas import (
    Alert,
    CameraFrame,
    Detection,
    DetectionKind,
    Header,
    LaserScan,
    Point3,
    PoseEstimate,
    type_name,
)
from sextant.services.estimator.core import EstimatorConfig
from sextant.services.recorder import RecordingWriter, read_recording
from sextant.services.recorder.foxglove import (
    COMPANION_METADATA_KEY,
    DEFAULT_LASER_MOUNT,
    detection_size_m,
    laser_scan,
    map_scene,
    yaw_quaternion,
)
from sextant.services.recorder.live import drawn_map, laser_mount
from sextant.world.map import Arc, FeatureKind, Line, WorldMap, read_dxf, write_dxf

STAMP_NS = 1_700_000_000_123_456_789
SCAN = LaserScan(
    header=Header(stamp_ns=STAMP_NS, frame_id="laser"),
    angle_min_rad=-1.5,
    angle_increment_rad=0.5,
    ranges_m=[1.0, 0.0, 2.5, 4.0, 0.25, 3.0, 7.5],
    intensities=[10, 0, 20, 30, 40, 50, 60],
)
POSE = PoseEstimate(header=Header(stamp_ns=STAMP_NS, frame_id="map"), x_m=3.0, y_m=-2.0, z_m=0.5, yaw_rad=2.0)
JPEG = CameraFrame(
    header=Header(stamp_ns=STAMP_NS, frame_id="cam"), encoding="jpeg", data=b"\xff\xd8 jpeg \xff\xd9"
)
RAW = CameraFrame(header=Header(stamp_ns=STAMP_NS), encoding="mono8", data=b"\x00" * 16, width=4, height=4)
DETECTION = Detection(
    header=Header(stamp_ns=STAMP_NS, frame_id="map"),
    kind=DetectionKind.DETECTION_KIND_GAS,
    id="gas-3",
    position=Point3(x_m=12.0, y_m=4.0, z_m=0.3),
    covariance=[0.25, 0, 0, 0, 1.0, 0, 0, 0, 0.04],
)
SOURCES = {"scan": SCAN, "pose": POSE, "cam": JPEG, "raw": RAW, "det": DETECTION, "alert": Alert(text="x")}


@pytest.fixture(scope="module")
def decoded(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[str, object, bytes]]:
    """Topic → (schema name, value decoded from the embedded schema, schema data) for every message."""
    path = tmp_path_factory.mktemp("fox") / "fox.mcap"
    with RecordingWriter(path) as writer:
        for i, (topic, message) in enumerate(SOURCES.items()):
            writer.write(topic, type_name(message), message.SerializeToString(), log_time_ns=i)
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        return {
            channel.topic: (schema.name, value, schema.data)
            for schema, channel, _, value in reader.iter_decoded_messages()
        }


def as_foxglove(value: object, cls: type) -> object:
    """The decoded value re-read with Foxglove's own generated class: same bytes, same schema."""
    return cls.FromString(value.SerializeToString())  # type: ignore[attr-defined]


def yaw_of(q) -> float:
    return 2.0 * math.atan2(q.z, q.w)


def test_only_viewable_types_get_a_companion(decoded) -> None:
    assert {topic for topic in decoded if topic.endswith("/foxglove")} == {
        "scan/foxglove",
        "pose/foxglove",
        "cam/foxglove",
        "det/foxglove",
    }
    assert {decoded[f"{t}/foxglove"][0] for t in ("scan", "pose", "cam", "det")} == {
        "foxglove.LaserScan",
        "foxglove.PoseInFrame",
        "foxglove.CompressedImage",
        "foxglove.SceneUpdate",
    }


def test_companion_schemas_carry_their_dependencies(decoded) -> None:
    files = [f.name for f in FileDescriptorSet.FromString(decoded["scan/foxglove"][2]).file]
    assert files[-1] == "foxglove/LaserScan.proto"
    assert {"google/protobuf/timestamp.proto", "foxglove/Pose.proto", "foxglove/Quaternion.proto"} <= set(
        files
    )


def test_laser_scan_companion(decoded) -> None:
    scan = as_foxglove(decoded["scan/foxglove"][1], FoxgloveLaserScan)
    assert scan.timestamp.ToNanoseconds() == STAMP_NS and scan.frame_id == "laser"
    assert (scan.start_angle, scan.end_angle) == pytest.approx((-1.5, 1.5))
    assert [r for r in scan.ranges if not math.isnan(r)] == [1.0, 2.5, 4.0, 0.25, 3.0, 7.5]
    assert math.isnan(scan.ranges[1]) and len(scan.ranges) == 7  # no return is not drawn at the sensor
    assert list(scan.intensities) == [10, 0, 20, 30, 40, 50, 60]


def test_pose_companion(decoded) -> None:
    pose = as_foxglove(decoded["pose/foxglove"][1], PoseInFrame)
    p = pose.pose.position
    assert (pose.frame_id, p.x, p.y, p.z) == ("map", 3.0, -2.0, 0.5)
    assert yaw_of(pose.pose.orientation) == pytest.approx(2.0)
    assert pose.timestamp.ToNanoseconds() == STAMP_NS


def test_image_companion_only_for_compressed_frames(decoded) -> None:
    image = as_foxglove(decoded["cam/foxglove"][1], CompressedImage)
    assert (image.format, image.data, image.frame_id) == ("jpeg", JPEG.data, "cam")
    assert "raw/foxglove" not in decoded and decoded["raw"][0] == "sextant.v1.CameraFrame"


def test_detection_companion(decoded) -> None:
    update = as_foxglove(decoded["det/foxglove"][1], SceneUpdate)
    [entity] = update.entities
    [sphere] = entity.spheres
    assert entity.id == "DETECTION_KIND_GAS/gas-3" and entity.frame_id == "map"
    assert (sphere.pose.position.x, sphere.pose.position.y, sphere.pose.position.z) == (12.0, 4.0, 0.3)
    assert (sphere.size.x, sphere.size.y, sphere.size.z) == pytest.approx((1.0, 2.0, 0.4))  # 2 sigma
    assert entity.texts[0].text == "gas gas-3"


def test_replay_reads_skip_companions_unless_asked(tmp_path: Path) -> None:
    path = tmp_path / "r.mcap"
    with RecordingWriter(path) as writer:
        writer.write("scan", "LaserScan", SCAN.SerializeToString(), 1)
        writer.write("scan", "LaserScan", b"\xff\xff not protobuf", 2)  # kept raw, no companion
    assert [(m.topic, m.log_time_ns) for m in read_recording(path)] == [("scan", 1), ("scan", 2)]
    companions = ["scan/foxglove", "scan/foxglove/tf"]  # the scan in Foxglove's schema, the laser's mount
    assert [m.topic for m in read_recording(path, companions=True)] == ["scan", *companions, "scan"]


def test_conversions_are_plain_functions() -> None:
    q = yaw_quaternion(math.pi / 2)
    assert (q.x, q.y, q.z, q.w) == pytest.approx((0.0, 0.0, math.sqrt(0.5), math.sqrt(0.5)))
    assert detection_size_m([math.nan] * 9).x == detection_size_m([]).x > 0
    explicit = LaserScan(ranges_m=[1.0, 2.0, 3.0], angles_rad=[0.1, 0.2, 0.3], angle_min_rad=9.0)
    assert (laser_scan(explicit).start_angle, laser_scan(explicit).end_angle) == pytest.approx((0.1, 0.3))


def test_robot_frames_and_transforms_put_scans_on_the_map(tmp_path: Path) -> None:
    """A robot's pose becomes map -> r7/base_link, its laser's mount r7/base_link -> r7/laser (once)."""
    scan = LaserScan(header=Header(stamp_ns=STAMP_NS, robot="r7", frame_id="laser"), ranges_m=[1.0, 2.0])
    pose = PoseEstimate(
        header=Header(stamp_ns=STAMP_NS, robot="r7", frame_id="map"), x_m=3.0, y_m=-2.0, yaw_rad=0.5
    )
    path = tmp_path / "tf.mcap"
    with RecordingWriter(path, laser_mount=(0.2, -0.05, 0.1)) as writer:
        for i, (topic, message) in enumerate(
            [("sx/r7/scan", scan), ("sx/r7/pose", pose), ("sx/r7/scan", scan)]
        ):
            writer.write(topic, type_name(message), message.SerializeToString(), log_time_ns=i)
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        got = [(c.topic, s.name, v) for s, c, _, v in reader.iter_decoded_messages()]
    transforms = {
        t: as_foxglove(v, FrameTransform) for t, name, v in got if name == "foxglove.FrameTransform"
    }
    assert [t for t, name, _ in got if name == "foxglove.FrameTransform"] == [
        "sx/r7/scan/foxglove/tf",  # the mount, written with the first scan only
        "sx/r7/pose/foxglove/tf",
    ]
    mount, at = transforms["sx/r7/scan/foxglove/tf"], transforms["sx/r7/pose/foxglove/tf"]
    assert (mount.parent_frame_id, mount.child_frame_id) == ("r7/base_link", "r7/laser")
    assert (mount.translation.x, mount.translation.y) == pytest.approx((0.2, -0.05))
    assert yaw_of(mount.rotation) == pytest.approx(0.1) and mount.timestamp.ToNanoseconds() == 0
    assert (at.parent_frame_id, at.child_frame_id) == ("map", "r7/base_link")
    assert (at.translation.x, at.translation.y, yaw_of(at.rotation)) == pytest.approx((3.0, -2.0, 0.5))
    assert at.timestamp.ToNanoseconds() == STAMP_NS
    scans = [as_foxglove(v, FoxgloveLaserScan) for t, _, v in got if t == "sx/r7/scan/foxglove"]
    assert [s.frame_id for s in scans] == ["r7/laser", "r7/laser"]
    assert [m.topic for m in read_recording(path)] == ["sx/r7/scan", "sx/r7/pose", "sx/r7/scan"]


def test_laser_mount_comes_from_the_estimator_table() -> None:
    defaults = EstimatorConfig()
    assert (defaults.mount_x_m, defaults.mount_y_m, defaults.mount_yaw_rad) == DEFAULT_LASER_MOUNT
    assert laser_mount({}, "robot.toml") == DEFAULT_LASER_MOUNT
    assert laser_mount({"estimator": {"mount_x_m": 0.3, "mount_yaw_rad": 0.02}}, "robot.toml") == (
        0.3,
        0.0,
        0.02,
    )
    with pytest.raises(ValueError, match=r"robot.toml \[estimator\] mount_y_m: must be a finite number"):
        laser_mount({"estimator": {"mount_y_m": "left"}}, "robot.toml")


def hall_map(path: Path) -> Path:
    """A DXF written with ezdxf: two walls, a round pillar and a glass pane."""
    world = WorldMap(
        features=(
            feature(FeatureKind.WALL, [Line((0.0, 0.0), (20.0, 0.0)), Line((20.0, 0.0), (20.0, 10.0))]),
            feature(FeatureKind.PILLAR, [Arc.circle((8.0, 5.0), 0.35)]),
            feature(FeatureKind.GLASS, [Line((0.0, 10.0), (20.0, 10.0))]),
        )
    )
    write_dxf(world, path)
    return path


def test_the_map_is_drawn_once_for_foxglove_and_replay_leaves_it_out(tmp_path: Path) -> None:
    world = read_dxf(hall_map(tmp_path / "hall.dxf"))
    path = tmp_path / "m.mcap"
    with RecordingWriter(path) as writer:
        writer.write_view("map/foxglove", map_scene(world, STAMP_NS), STAMP_NS, str(tmp_path / "hall.dxf"))
        writer.write("sx/r1/pose", type_name(POSE), POSE.SerializeToString(), STAMP_NS + 1)
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        views = [(c, v) for s, c, _, v in reader.iter_decoded_messages() if s.name == "foxglove.SceneUpdate"]
    [(channel, value)] = views
    assert channel.topic == "map/foxglove" and channel.metadata[COMPANION_METADATA_KEY].endswith("hall.dxf")
    [entity] = as_foxglove(value, SceneUpdate).entities
    assert (entity.id, entity.frame_id, entity.timestamp.ToNanoseconds()) == ("map", "map", STAMP_NS)
    glass, pillar, wall = entity.lines  # one line list per kind, by name
    assert [len(line.points) // 2 for line in (glass, wall)] == [1, 2]
    assert len(pillar.points) // 2 >= 8  # the circle as chords within 1 cm
    assert glass.color.b > glass.color.r and wall.color.r == wall.color.b  # glass drawn apart
    xs = [p.x for line in entity.lines for p in line.points]
    assert (min(xs), max(xs)) == pytest.approx((0.0, 20.0), abs=1e-6)
    assert [m.topic for m in read_recording(path)] == ["sx/r1/pose"]


def test_the_map_to_draw_comes_from_the_estimator_table(tmp_path: Path) -> None:
    dxf = hall_map(tmp_path / "hall.dxf")
    assert drawn_map({}, None, "robot.toml") is None
    assert len(drawn_map({"estimator": {"map_path": str(dxf)}}, None, "robot.toml").features) == 3
    (tmp_path / "bad.dxf").write_text("not a drawing")
    with pytest.raises(ValueError, match=r"robot.toml: the map to draw into the recording, .*bad.dxf"):
        drawn_map({"estimator": {"map_path": str(dxf)}}, tmp_path / "bad.dxf", "robot.toml")
