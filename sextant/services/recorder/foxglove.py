"""Foxglove companions: Sextant messages converted to Foxglove's protobuf schemas.

A recording keeps every message in its own Sextant schema (that is what replay republishes); channels a
person wants to look at are also written a second time, converted, on ``<topic>/foxglove`` so the file
opens in Foxglove with scans, poses, images and detections drawn. Each conversion is a small pure function
from one Sextant message to one Foxglove message (or None when the message has no Foxglove equivalent).

Frames: a robot's frames are named ``<robot>/base_link`` and ``<robot>/laser`` (from ``header.robot``), so
several robots' scans do not share one frame. Each pose is also a ``foxglove.FrameTransform`` map →
``<robot>/base_link`` (on ``<pose topic>/foxglove/tf``), and the first scan of each robot writes the laser's
mount, ``<robot>/base_link`` → ``<robot>/laser`` (on ``<scan topic>/foxglove/tf``, stamped 0: valid at every
time): with both, a 3D panel in frame ``map`` draws the scans over the map where the estimate puts them.
The map itself (the DXF the robot localises on) is drawn once as a ``foxglove.SceneUpdate`` on
``map/foxglove`` (:func:`map_scene`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.LaserScan_pb2 import LaserScan as FoxgloveLaserScan
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.Point3_pb2 import Point3 as FoxglovePoint3
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.SpherePrimitive_pb2 import SpherePrimitive
from foxglove_schemas_protobuf.TextPrimitive_pb2 import TextPrimitive
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf.message import Message
from google.protobuf.timestamp_pb2 import Timestamp

from sextant.schemas import CameraFrame, Detection, DetectionKind, Header, LaserScan, PoseEstimate, type_name
from sextant.world.map import FeatureKind, WorldMap

COMPANION_SUFFIX = "/foxglove"
COMPANION_METADATA_KEY = "sextant.companion_of"
"""Channel metadata key on a companion channel; its value is the topic it was converted from."""

DEFAULT_SCAN_FRAME = "laser"
DEFAULT_WORLD_FRAME = "map"
BASE_FRAME = "base_link"
TRANSFORM_SUFFIX = "/tf"
DEFAULT_LASER_MOUNT = (0.15, 0.0, 0.0)
"""The laser's (x_m, y_m, yaw_rad) on the robot when the config does not say: the estimator's default."""
COMPRESSED_FORMATS = frozenset({"jpeg", "png", "webp", "avif"})
DETECTION_MIN_SIZE_M = 0.1
DETECTION_DEFAULT_SIZE_M = 0.5  # when the covariance is missing or unusable
DETECTION_LABEL_HEIGHT_M = 0.5
DETECTION_COLOURS: Mapping[int, tuple[float, float, float]] = {
    DetectionKind.DETECTION_KIND_PHONE: (0.2, 0.5, 1.0),
    DetectionKind.DETECTION_KIND_GAS: (1.0, 0.6, 0.0),
    DetectionKind.DETECTION_KIND_DOOR: (0.3, 0.8, 0.3),
    DetectionKind.DETECTION_KIND_MARKER: (0.9, 0.2, 0.9),
    DetectionKind.DETECTION_KIND_STICK: (1.0, 1.0, 0.2),
}
DETECTION_ALPHA = 0.6
MAP_TOPIC = "map/foxglove"
MAP_CHORD_TOL_M = 0.01
MAP_LINE_PX = 1.5
MAP_COLOURS: Mapping[FeatureKind, tuple[float, float, float, float]] = {
    FeatureKind.GLASS: (0.4, 0.7, 1.0, 0.8),  # the laser sees through it
    FeatureKind.DOOR: (0.3, 0.8, 0.3, 0.8),
    FeatureKind.STICK: (1.0, 1.0, 0.2, 1.0),
}
MAP_DEFAULT_COLOUR = (0.75, 0.75, 0.75, 1.0)


def companion_topic(topic: str) -> str:
    """The topic of the Foxglove companion channel of ``topic``."""
    return f"{topic}{COMPANION_SUFFIX}"


def transform_topic(topic: str) -> str:
    """The topic of the Foxglove transforms derived from ``topic``."""
    return f"{companion_topic(topic)}{TRANSFORM_SUFFIX}"


def robot_frame(header: Header, frame: str) -> str:
    """``frame`` of the robot that sent ``header`` (``r1/laser``); unchanged when no robot is named."""
    return f"{header.robot}/{frame}" if header.robot else frame


def timestamp(header: Header) -> Timestamp:
    stamp = Timestamp()
    stamp.FromNanoseconds(header.stamp_ns)
    return stamp


def yaw_quaternion(yaw_rad: float) -> Quaternion:
    """Rotation by ``yaw_rad`` about +z."""
    return Quaternion(x=0.0, y=0.0, z=math.sin(yaw_rad / 2.0), w=math.cos(yaw_rad / 2.0))


def laser_scan(scan: LaserScan) -> FoxgloveLaserScan:
    """Foxglove assumes equally spaced beams from ``start_angle`` to ``end_angle``.

    Explicit ``angles_rad`` give the ends; a zero range (no return) becomes NaN so it is not drawn at the
    sensor origin.
    """
    count = len(scan.ranges_m)
    if scan.angles_rad:
        start_rad, end_rad = scan.angles_rad[0], scan.angles_rad[-1]
    else:
        start_rad = scan.angle_min_rad
        end_rad = scan.angle_min_rad + scan.angle_increment_rad * max(count - 1, 0)
    return FoxgloveLaserScan(
        timestamp=timestamp(scan.header),
        frame_id=robot_frame(scan.header, scan.header.frame_id or DEFAULT_SCAN_FRAME),
        pose=Pose(position=Vector3(), orientation=yaw_quaternion(0.0)),
        start_angle=start_rad,
        end_angle=end_rad,
        ranges=[r if r > 0.0 else math.nan for r in scan.ranges_m],
        intensities=list(scan.intensities),
    )


def pose_in_frame(estimate: PoseEstimate) -> PoseInFrame:
    return PoseInFrame(
        timestamp=timestamp(estimate.header),
        frame_id=estimate.header.frame_id or DEFAULT_WORLD_FRAME,
        pose=Pose(
            position=Vector3(x=estimate.x_m, y=estimate.y_m, z=estimate.z_m),
            orientation=yaw_quaternion(estimate.yaw_rad),
        ),
    )


def pose_transform(estimate: PoseEstimate) -> FrameTransform:
    """The estimate as the transform map → ``<robot>/base_link``."""
    return FrameTransform(
        timestamp=timestamp(estimate.header),
        parent_frame_id=estimate.header.frame_id or DEFAULT_WORLD_FRAME,
        child_frame_id=robot_frame(estimate.header, BASE_FRAME),
        translation=Vector3(x=estimate.x_m, y=estimate.y_m, z=estimate.z_m),
        rotation=yaw_quaternion(estimate.yaw_rad),
    )


def mount_transform(scan: LaserScan, mount: tuple[float, float, float]) -> FrameTransform:
    """``<robot>/base_link`` → the scan's frame, the laser's (x_m, y_m, yaw_rad) on the robot; stamped 0."""
    x_m, y_m, yaw_rad = mount
    return FrameTransform(
        timestamp=Timestamp(),
        parent_frame_id=robot_frame(scan.header, BASE_FRAME),
        child_frame_id=robot_frame(scan.header, scan.header.frame_id or DEFAULT_SCAN_FRAME),
        translation=Vector3(x=x_m, y=y_m, z=0.0),
        rotation=yaw_quaternion(yaw_rad),
    )


def compressed_image(frame: CameraFrame) -> CompressedImage | None:
    """None for raw encodings, which CompressedImage cannot carry."""
    image_format = "jpeg" if frame.encoding.lower() == "jpg" else frame.encoding.lower()
    if image_format not in COMPRESSED_FORMATS:
        return None
    return CompressedImage(
        timestamp=timestamp(frame.header),
        frame_id=frame.header.frame_id,
        data=frame.data,
        format=image_format,
    )


def detection_size_m(covariance: list[float]) -> Vector3:
    """Diameters of the one-sigma ellipsoid along x, y, z from a 3×3 row-major covariance."""
    if len(covariance) != 9 or not all(math.isfinite(c) for c in covariance):
        return Vector3(x=DETECTION_DEFAULT_SIZE_M, y=DETECTION_DEFAULT_SIZE_M, z=DETECTION_DEFAULT_SIZE_M)
    x, y, z = (max(2.0 * math.sqrt(max(covariance[i], 0.0)), DETECTION_MIN_SIZE_M) for i in (0, 4, 8))
    return Vector3(x=x, y=y, z=z)


def detection_label(detection: Detection) -> str:
    kind = DetectionKind.Name(detection.kind).removeprefix("DETECTION_KIND_").lower()
    return f"{kind} {detection.id}".strip()


def scene_update(detection: Detection) -> SceneUpdate:
    """One entity per detected object (a sphere sized by the covariance, and a label); the entity id is
    the object's, so a later estimate of the same object replaces the earlier one."""
    p = detection.position
    red, green, blue = DETECTION_COLOURS.get(detection.kind, (0.7, 0.7, 0.7))
    colour = Color(r=red, g=green, b=blue, a=DETECTION_ALPHA)
    at_object = Pose(position=Vector3(x=p.x_m, y=p.y_m, z=p.z_m), orientation=yaw_quaternion(0.0))
    above = Pose(
        position=Vector3(x=p.x_m, y=p.y_m, z=p.z_m + DETECTION_LABEL_HEIGHT_M),
        orientation=yaw_quaternion(0.0),
    )
    sphere = SpherePrimitive(pose=at_object, size=detection_size_m(list(detection.covariance)), color=colour)
    label = TextPrimitive(
        pose=above,
        billboard=True,
        font_size=14.0,
        scale_invariant=True,
        color=colour,
        text=detection_label(detection),
    )
    entity = SceneEntity(
        timestamp=timestamp(detection.header),
        frame_id=detection.header.frame_id or DEFAULT_WORLD_FRAME,
        id=f"{DetectionKind.Name(detection.kind)}/{detection.id}",
        spheres=[sphere],
        texts=[label],
    )
    return SceneUpdate(entities=[entity])


def _colour(rgba: tuple[float, float, float, float]) -> Color:
    return Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])


def map_scene(world: WorldMap, stamp_ns: int = 0) -> SceneUpdate:
    """The map's outlines in frame ``map``, one line list per kind of feature, shown at every time."""
    by_kind: dict[FeatureKind, list[FoxglovePoint3]] = {}
    for f in world.features:
        starts, ends = f.chord_segments(MAP_CHORD_TOL_M)
        points = by_kind.setdefault(f.kind, [])
        for (x1, y1), (x2, y2) in zip(starts.tolist(), ends.tolist(), strict=True):
            points += [FoxglovePoint3(x=x1, y=y1), FoxglovePoint3(x=x2, y=y2)]
    lines = [
        LinePrimitive(
            type=LinePrimitive.Type.LINE_LIST,
            pose=Pose(position=Vector3(), orientation=yaw_quaternion(0.0)),
            thickness=MAP_LINE_PX,
            scale_invariant=True,
            points=points,
            color=_colour(MAP_COLOURS.get(kind, MAP_DEFAULT_COLOUR)),
        )
        for kind, points in sorted(by_kind.items())
    ]
    stamp = Timestamp()
    stamp.FromNanoseconds(stamp_ns)
    entity = SceneEntity(timestamp=stamp, frame_id=DEFAULT_WORLD_FRAME, id="map", lines=lines)
    return SceneUpdate(entities=[entity])


Converter = Callable[[Any], Message | None]
CONVERTERS: Mapping[str, Converter] = {
    type_name(LaserScan): laser_scan,
    type_name(PoseEstimate): pose_in_frame,
    type_name(CameraFrame): compressed_image,
    type_name(Detection): scene_update,
}
"""Sextant type name → conversion to its Foxglove companion."""
