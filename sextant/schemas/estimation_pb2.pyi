from sextant.schemas import header_pb2 as _header_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class PoseStatus(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    POSE_STATUS_UNKNOWN: _ClassVar[PoseStatus]
    POSE_STATUS_LOCALISED: _ClassVar[PoseStatus]
    POSE_STATUS_UNCERTAIN: _ClassVar[PoseStatus]
    POSE_STATUS_LOST: _ClassVar[PoseStatus]

class DetectionKind(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    DETECTION_KIND_UNKNOWN: _ClassVar[DetectionKind]
    DETECTION_KIND_PHONE: _ClassVar[DetectionKind]
    DETECTION_KIND_GAS: _ClassVar[DetectionKind]
    DETECTION_KIND_DOOR: _ClassVar[DetectionKind]
    DETECTION_KIND_MARKER: _ClassVar[DetectionKind]
    DETECTION_KIND_STICK: _ClassVar[DetectionKind]
POSE_STATUS_UNKNOWN: PoseStatus
POSE_STATUS_LOCALISED: PoseStatus
POSE_STATUS_UNCERTAIN: PoseStatus
POSE_STATUS_LOST: PoseStatus
DETECTION_KIND_UNKNOWN: DetectionKind
DETECTION_KIND_PHONE: DetectionKind
DETECTION_KIND_GAS: DetectionKind
DETECTION_KIND_DOOR: DetectionKind
DETECTION_KIND_MARKER: DetectionKind
DETECTION_KIND_STICK: DetectionKind

class PoseEstimate(_message.Message):
    __slots__ = ("header", "x_m", "y_m", "yaw_rad", "covariance", "status", "z_m", "floor")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    X_M_FIELD_NUMBER: _ClassVar[int]
    Y_M_FIELD_NUMBER: _ClassVar[int]
    YAW_RAD_FIELD_NUMBER: _ClassVar[int]
    COVARIANCE_FIELD_NUMBER: _ClassVar[int]
    STATUS_FIELD_NUMBER: _ClassVar[int]
    Z_M_FIELD_NUMBER: _ClassVar[int]
    FLOOR_FIELD_NUMBER: _ClassVar[int]
    header: _header_pb2.Header
    x_m: float
    y_m: float
    yaw_rad: float
    covariance: _containers.RepeatedScalarFieldContainer[float]
    status: PoseStatus
    z_m: float
    floor: int
    def __init__(self, header: _Optional[_Union[_header_pb2.Header, _Mapping]] = ..., x_m: _Optional[float] = ..., y_m: _Optional[float] = ..., yaw_rad: _Optional[float] = ..., covariance: _Optional[_Iterable[float]] = ..., status: _Optional[_Union[PoseStatus, str]] = ..., z_m: _Optional[float] = ..., floor: _Optional[int] = ...) -> None: ...

class InitialPose(_message.Message):
    __slots__ = ("header", "x_m", "y_m", "yaw_rad", "covariance", "global_search", "region_m")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    X_M_FIELD_NUMBER: _ClassVar[int]
    Y_M_FIELD_NUMBER: _ClassVar[int]
    YAW_RAD_FIELD_NUMBER: _ClassVar[int]
    COVARIANCE_FIELD_NUMBER: _ClassVar[int]
    GLOBAL_SEARCH_FIELD_NUMBER: _ClassVar[int]
    REGION_M_FIELD_NUMBER: _ClassVar[int]
    header: _header_pb2.Header
    x_m: float
    y_m: float
    yaw_rad: float
    covariance: _containers.RepeatedScalarFieldContainer[float]
    global_search: bool
    region_m: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, header: _Optional[_Union[_header_pb2.Header, _Mapping]] = ..., x_m: _Optional[float] = ..., y_m: _Optional[float] = ..., yaw_rad: _Optional[float] = ..., covariance: _Optional[_Iterable[float]] = ..., global_search: _Optional[bool] = ..., region_m: _Optional[_Iterable[float]] = ...) -> None: ...

class PoseHypothesis(_message.Message):
    __slots__ = ("x_m", "y_m", "yaw_rad", "score")
    X_M_FIELD_NUMBER: _ClassVar[int]
    Y_M_FIELD_NUMBER: _ClassVar[int]
    YAW_RAD_FIELD_NUMBER: _ClassVar[int]
    SCORE_FIELD_NUMBER: _ClassVar[int]
    x_m: float
    y_m: float
    yaw_rad: float
    score: float
    def __init__(self, x_m: _Optional[float] = ..., y_m: _Optional[float] = ..., yaw_rad: _Optional[float] = ..., score: _Optional[float] = ...) -> None: ...

class GlobalInitResult(_message.Message):
    __slots__ = ("header", "hypotheses", "chosen", "ambiguous", "reason", "cpu_s")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    HYPOTHESES_FIELD_NUMBER: _ClassVar[int]
    CHOSEN_FIELD_NUMBER: _ClassVar[int]
    AMBIGUOUS_FIELD_NUMBER: _ClassVar[int]
    REASON_FIELD_NUMBER: _ClassVar[int]
    CPU_S_FIELD_NUMBER: _ClassVar[int]
    header: _header_pb2.Header
    hypotheses: _containers.RepeatedCompositeFieldContainer[PoseHypothesis]
    chosen: int
    ambiguous: bool
    reason: str
    cpu_s: float
    def __init__(self, header: _Optional[_Union[_header_pb2.Header, _Mapping]] = ..., hypotheses: _Optional[_Iterable[_Union[PoseHypothesis, _Mapping]]] = ..., chosen: _Optional[int] = ..., ambiguous: _Optional[bool] = ..., reason: _Optional[str] = ..., cpu_s: _Optional[float] = ...) -> None: ...

class GroundTruthPose(_message.Message):
    __slots__ = ("header", "x_m", "y_m", "z_m", "yaw_rad", "linear_mps", "angular_radps")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    X_M_FIELD_NUMBER: _ClassVar[int]
    Y_M_FIELD_NUMBER: _ClassVar[int]
    Z_M_FIELD_NUMBER: _ClassVar[int]
    YAW_RAD_FIELD_NUMBER: _ClassVar[int]
    LINEAR_MPS_FIELD_NUMBER: _ClassVar[int]
    ANGULAR_RADPS_FIELD_NUMBER: _ClassVar[int]
    header: _header_pb2.Header
    x_m: float
    y_m: float
    z_m: float
    yaw_rad: float
    linear_mps: float
    angular_radps: float
    def __init__(self, header: _Optional[_Union[_header_pb2.Header, _Mapping]] = ..., x_m: _Optional[float] = ..., y_m: _Optional[float] = ..., z_m: _Optional[float] = ..., yaw_rad: _Optional[float] = ..., linear_mps: _Optional[float] = ..., angular_radps: _Optional[float] = ...) -> None: ...

class Detection(_message.Message):
    __slots__ = ("header", "kind", "id", "position", "covariance", "evidence_count", "contributing_robots", "confidence", "alternatives", "note", "floor")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    KIND_FIELD_NUMBER: _ClassVar[int]
    ID_FIELD_NUMBER: _ClassVar[int]
    POSITION_FIELD_NUMBER: _ClassVar[int]
    COVARIANCE_FIELD_NUMBER: _ClassVar[int]
    EVIDENCE_COUNT_FIELD_NUMBER: _ClassVar[int]
    CONTRIBUTING_ROBOTS_FIELD_NUMBER: _ClassVar[int]
    CONFIDENCE_FIELD_NUMBER: _ClassVar[int]
    ALTERNATIVES_FIELD_NUMBER: _ClassVar[int]
    NOTE_FIELD_NUMBER: _ClassVar[int]
    FLOOR_FIELD_NUMBER: _ClassVar[int]
    header: _header_pb2.Header
    kind: DetectionKind
    id: str
    position: _header_pb2.Point3
    covariance: _containers.RepeatedScalarFieldContainer[float]
    evidence_count: int
    contributing_robots: _containers.RepeatedScalarFieldContainer[str]
    confidence: float
    alternatives: _containers.RepeatedCompositeFieldContainer[_header_pb2.Point3]
    note: str
    floor: int
    def __init__(self, header: _Optional[_Union[_header_pb2.Header, _Mapping]] = ..., kind: _Optional[_Union[DetectionKind, str]] = ..., id: _Optional[str] = ..., position: _Optional[_Union[_header_pb2.Point3, _Mapping]] = ..., covariance: _Optional[_Iterable[float]] = ..., evidence_count: _Optional[int] = ..., contributing_robots: _Optional[_Iterable[str]] = ..., confidence: _Optional[float] = ..., alternatives: _Optional[_Iterable[_Union[_header_pb2.Point3, _Mapping]]] = ..., note: _Optional[str] = ..., floor: _Optional[int] = ...) -> None: ...

class ObjectHeatMap(_message.Message):
    __slots__ = ("header", "artifact_id", "floor", "origin_x", "origin_y", "resolution_m", "width", "height", "cells")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    ARTIFACT_ID_FIELD_NUMBER: _ClassVar[int]
    FLOOR_FIELD_NUMBER: _ClassVar[int]
    ORIGIN_X_FIELD_NUMBER: _ClassVar[int]
    ORIGIN_Y_FIELD_NUMBER: _ClassVar[int]
    RESOLUTION_M_FIELD_NUMBER: _ClassVar[int]
    WIDTH_FIELD_NUMBER: _ClassVar[int]
    HEIGHT_FIELD_NUMBER: _ClassVar[int]
    CELLS_FIELD_NUMBER: _ClassVar[int]
    header: _header_pb2.Header
    artifact_id: str
    floor: int
    origin_x: float
    origin_y: float
    resolution_m: float
    width: int
    height: int
    cells: bytes
    def __init__(self, header: _Optional[_Union[_header_pb2.Header, _Mapping]] = ..., artifact_id: _Optional[str] = ..., floor: _Optional[int] = ..., origin_x: _Optional[float] = ..., origin_y: _Optional[float] = ..., resolution_m: _Optional[float] = ..., width: _Optional[int] = ..., height: _Optional[int] = ..., cells: _Optional[bytes] = ...) -> None: ...

class SurveyRequest(_message.Message):
    __slots__ = ("header", "kind", "floor", "x_m", "y_m", "radius_m", "evidence", "reason")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    KIND_FIELD_NUMBER: _ClassVar[int]
    FLOOR_FIELD_NUMBER: _ClassVar[int]
    X_M_FIELD_NUMBER: _ClassVar[int]
    Y_M_FIELD_NUMBER: _ClassVar[int]
    RADIUS_M_FIELD_NUMBER: _ClassVar[int]
    EVIDENCE_FIELD_NUMBER: _ClassVar[int]
    REASON_FIELD_NUMBER: _ClassVar[int]
    header: _header_pb2.Header
    kind: DetectionKind
    floor: int
    x_m: float
    y_m: float
    radius_m: float
    evidence: float
    reason: str
    def __init__(self, header: _Optional[_Union[_header_pb2.Header, _Mapping]] = ..., kind: _Optional[_Union[DetectionKind, str]] = ..., floor: _Optional[int] = ..., x_m: _Optional[float] = ..., y_m: _Optional[float] = ..., radius_m: _Optional[float] = ..., evidence: _Optional[float] = ..., reason: _Optional[str] = ...) -> None: ...
