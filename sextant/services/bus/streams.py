"""The streams of the Sextant bus: key expression, message type and quality of service of each.

Robot data lives at ``sx/<robot>/<stream>``. *Streams* are best-effort and latest-wins; *records*
(detections, mark results, mission state, alerts) are never published directly: they go through the
durable outbox (:mod:`sextant.services.bus.outbox`) as ``RecordEnvelope`` at ``sx/<robot>/rec/<source>``
and the base acknowledges them at ``sx/base/ack/<robot>/<source>``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import zenoh
from google.protobuf.message import Message

from sextant import schemas as s

PREFIX = "sx"
BASE = "base"
ALIVE = f"{PREFIX}/@alive"


@dataclass(frozen=True)
class Qos:
    """Zenoh quality of service of one stream.

    ``queue``: how many received samples wait for the service before the oldest is dropped
    (1 = latest wins). ``latched``: a late subscriber gets the last sample (zenoh.ext history).
    """

    priority: str = "DATA"
    """Name of a ``zenoh.Priority`` (REAL_TIME, INTERACTIVE_HIGH, ..., BACKGROUND)."""
    reliable: bool = True
    drop: bool = True
    express: bool = False
    queue: int = 16
    latched: bool = False

    @property
    def zenoh_priority(self) -> zenoh.Priority:
        return getattr(zenoh.Priority, self.priority)

    @property
    def congestion_control(self) -> zenoh.CongestionControl:
        return zenoh.CongestionControl.DROP if self.drop else zenoh.CongestionControl.BLOCK

    @property
    def reliability(self) -> zenoh.Reliability:
        return zenoh.Reliability.RELIABLE if self.reliable else zenoh.Reliability.BEST_EFFORT


@dataclass(frozen=True)
class Stream:
    name: str
    type: type[Message]
    qos: Qos
    record: bool = False


SENSOR = Qos(priority="DATA_HIGH", express=True, queue=256)
BULK = Qos(priority="DATA_LOW", reliable=False, queue=2)
CONTROL = Qos(priority="REAL_TIME", express=True, queue=4)
COMMAND = Qos(priority="INTERACTIVE_HIGH", drop=False, queue=64)
RECORD = Qos(priority="DATA_HIGH", drop=False, queue=4096)
STATUS = Qos(priority="DATA_LOW", queue=8, latched=True)

STREAMS: dict[str, Stream] = {
    st.name: st
    for st in (
        Stream("scan", s.LaserScan, Qos(priority="DATA_HIGH", express=True, queue=8)),
        Stream("odom", s.WheelOdometry, SENSOR),
        Stream("gyro", s.GyroRate, SENSOR),
        Stream("imu", s.Imu, SENSOR),
        Stream("bumpers", s.Bumpers, Qos(priority="REAL_TIME", drop=False, express=True, queue=16)),
        Stream("battery", s.Battery, STATUS),
        Stream("wifi", s.WifiScan, Qos(queue=64)),
        Stream("co2", s.Co2Reading, Qos(queue=64)),
        Stream("camera", s.CameraFrame, BULK),
        Stream("gnss", s.GnssFix, SENSOR),
        Stream("pose", s.PoseEstimate, Qos(priority="INTERACTIVE_HIGH", express=True, queue=64)),
        Stream("truth", s.GroundTruthPose, SENSOR),
        Stream("truth_mark", s.MarkResult, Qos(drop=False, queue=256)),  # simulator: printed marks
        Stream("cmd_vel", s.VelocityCommand, CONTROL),
        Stream("camera_exposure", s.control_pb2.CameraExposure, CONTROL),  # docking: marker-metered
        Stream("print", s.PrintTrigger, Qos(priority="REAL_TIME", drop=False, express=True, queue=16)),
        Stream("initial_pose", s.InitialPose, COMMAND),
        Stream("global_init", s.estimation_pb2.GlobalInitResult, STATUS),  # estimator: where could it be
        Stream("mission_cmd", s.MissionCommand, COMMAND),
        Stream("health", s.ServiceHealth, STATUS),
        # base: object-probability heat maps, every artifact in turn at a bounded rate (not latched:
        # one key carries all artifacts, a late page has them all within one round)
        Stream("heatmap", s.estimation_pb2.ObjectHeatMap, Qos(priority="DATA_LOW", queue=8)),
        Stream("detection", s.Detection, RECORD, record=True),
        # detector: sweep this room before the detection is placed (gas read on the move, big room)
        Stream("survey", s.estimation_pb2.SurveyRequest, RECORD, record=True),
        Stream("mark", s.MarkResult, RECORD, record=True),
        Stream("mission", s.MissionStatus, RECORD, record=True),
        Stream("alert", s.Alert, RECORD, record=True),
    )
}

ENVELOPE = Stream("rec", s.RecordEnvelope, RECORD)
ACK = Stream("ack", s.Ack, COMMAND)


class UnknownStream(KeyError):
    pass


def stream(name: str) -> Stream:
    try:
        return STREAMS[name]
    except KeyError:
        raise UnknownStream(f"unknown stream {name!r}; known streams: {', '.join(sorted(STREAMS))}") from None


ROBOT_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]*")
"""A robot's name is one chunk of every key ``sx/<robot>/...`` and a certificate's common name."""


def robot_name_problem(name: str) -> str | None:
    """Why ``name`` cannot name a robot, or None when it can."""
    if ROBOT_NAME.fullmatch(name):
        return None
    return "a robot name is letters, digits, '-' and '_', not starting with '-' or '_' (it is a key chunk)"


def robot_key(robot: str, stream_name: str) -> str:
    return f"{PREFIX}/{robot}/{stream_name}"


def record_key(robot: str, source: str) -> str:
    return f"{PREFIX}/{robot}/rec/{source}"


def ack_key(robot: str, source: str) -> str:
    return f"{PREFIX}/{BASE}/ack/{robot}/{source}"


def clock_key(robot: str, service: str) -> str:
    return f"{PREFIX}/{robot}/clock/{service}"


def alive_key(robot: str, service: str) -> str:
    return f"{ALIVE}/{robot}/{service}"


def base_record_key(robot: str, stream_name: str) -> str:
    """Where the base republishes a robot's acknowledged, clock-corrected records."""
    return f"{PREFIX}/{BASE}/records/{robot}/{stream_name}"


def stream_for_key(key: str) -> Stream | None:
    """The stream a concrete key like ``sx/r1/scan`` belongs to, if any."""
    parts = key.split("/")
    if len(parts) == 3 and parts[0] == PREFIX:
        return STREAMS.get(parts[2])
    return None
