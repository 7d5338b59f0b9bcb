from sextant.schemas import header_pb2 as _header_pb2
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class VelocityCommand(_message.Message):
    __slots__ = ("header", "linear_mps", "angular_radps")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    LINEAR_MPS_FIELD_NUMBER: _ClassVar[int]
    ANGULAR_RADPS_FIELD_NUMBER: _ClassVar[int]
    header: _header_pb2.Header
    linear_mps: float
    angular_radps: float
    def __init__(self, header: _Optional[_Union[_header_pb2.Header, _Mapping]] = ..., linear_mps: _Optional[float] = ..., angular_radps: _Optional[float] = ...) -> None: ...

class PrintTrigger(_message.Message):
    __slots__ = ("header", "symbol", "text", "direction_rad", "duration_s")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    SYMBOL_FIELD_NUMBER: _ClassVar[int]
    TEXT_FIELD_NUMBER: _ClassVar[int]
    DIRECTION_RAD_FIELD_NUMBER: _ClassVar[int]
    DURATION_S_FIELD_NUMBER: _ClassVar[int]
    header: _header_pb2.Header
    symbol: str
    text: str
    direction_rad: float
    duration_s: float
    def __init__(self, header: _Optional[_Union[_header_pb2.Header, _Mapping]] = ..., symbol: _Optional[str] = ..., text: _Optional[str] = ..., direction_rad: _Optional[float] = ..., duration_s: _Optional[float] = ...) -> None: ...

class CameraExposure(_message.Message):
    __slots__ = ("header", "exposure_s", "gain")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    EXPOSURE_S_FIELD_NUMBER: _ClassVar[int]
    GAIN_FIELD_NUMBER: _ClassVar[int]
    header: _header_pb2.Header
    exposure_s: float
    gain: float
    def __init__(self, header: _Optional[_Union[_header_pb2.Header, _Mapping]] = ..., exposure_s: _Optional[float] = ..., gain: _Optional[float] = ...) -> None: ...
