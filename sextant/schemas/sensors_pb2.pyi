from sextant.schemas import header_pb2 as _header_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class LaserScan(_message.Message):
    __slots__ = ("header", "angle_min_rad", "angle_increment_rad", "ranges_m", "intensities", "angles_rad", "beam_width_rad", "interlace_phase", "beam_time_offset_us", "range_min_m", "range_max_m", "device_status")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    ANGLE_MIN_RAD_FIELD_NUMBER: _ClassVar[int]
    ANGLE_INCREMENT_RAD_FIELD_NUMBER: _ClassVar[int]
    RANGES_M_FIELD_NUMBER: _ClassVar[int]
    INTENSITIES_FIELD_NUMBER: _ClassVar[int]
    ANGLES_RAD_FIELD_NUMBER: _ClassVar[int]
    BEAM_WIDTH_RAD_FIELD_NUMBER: _ClassVar[int]
    INTERLACE_PHASE_FIELD_NUMBER: _ClassVar[int]
    BEAM_TIME_OFFSET_US_FIELD_NUMBER: _ClassVar[int]
    RANGE_MIN_M_FIELD_NUMBER: _ClassVar[int]
    RANGE_MAX_M_FIELD_NUMBER: _ClassVar[int]
    DEVICE_STATUS_FIELD_NUMBER: _ClassVar[int]
    header: _header_pb2.Header
    angle_min_rad: float
    angle_increment_rad: float
    ranges_m: _containers.RepeatedScalarFieldContainer[float]
    intensities: _containers.RepeatedScalarFieldContainer[float]
    angles_rad: _containers.RepeatedScalarFieldContainer[float]
    beam_width_rad: float
    interlace_phase: _containers.RepeatedScalarFieldContainer[int]
    beam_time_offset_us: _containers.RepeatedScalarFieldContainer[int]
    range_min_m: float
    range_max_m: float
    device_status: int
    def __init__(self, header: _Optional[_Union[_header_pb2.Header, _Mapping]] = ..., angle_min_rad: _Optional[float] = ..., angle_increment_rad: _Optional[float] = ..., ranges_m: _Optional[_Iterable[float]] = ..., intensities: _Optional[_Iterable[float]] = ..., angles_rad: _Optional[_Iterable[float]] = ..., beam_width_rad: _Optional[float] = ..., interlace_phase: _Optional[_Iterable[int]] = ..., beam_time_offset_us: _Optional[_Iterable[int]] = ..., range_min_m: _Optional[float] = ..., range_max_m: _Optional[float] = ..., device_status: _Optional[int] = ...) -> None: ...

class WheelOdometry(_message.Message):
    __slots__ = ("header", "wheel_distance_m", "wheel_ticks", "steering_angle_rad", "x_m", "y_m", "yaw_rad", "linear_mps", "angular_radps")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    WHEEL_DISTANCE_M_FIELD_NUMBER: _ClassVar[int]
    WHEEL_TICKS_FIELD_NUMBER: _ClassVar[int]
    STEERING_ANGLE_RAD_FIELD_NUMBER: _ClassVar[int]
    X_M_FIELD_NUMBER: _ClassVar[int]
    Y_M_FIELD_NUMBER: _ClassVar[int]
    YAW_RAD_FIELD_NUMBER: _ClassVar[int]
    LINEAR_MPS_FIELD_NUMBER: _ClassVar[int]
    ANGULAR_RADPS_FIELD_NUMBER: _ClassVar[int]
    header: _header_pb2.Header
    wheel_distance_m: _containers.RepeatedScalarFieldContainer[float]
    wheel_ticks: _containers.RepeatedScalarFieldContainer[int]
    steering_angle_rad: float
    x_m: float
    y_m: float
    yaw_rad: float
    linear_mps: float
    angular_radps: float
    def __init__(self, header: _Optional[_Union[_header_pb2.Header, _Mapping]] = ..., wheel_distance_m: _Optional[_Iterable[float]] = ..., wheel_ticks: _Optional[_Iterable[int]] = ..., steering_angle_rad: _Optional[float] = ..., x_m: _Optional[float] = ..., y_m: _Optional[float] = ..., yaw_rad: _Optional[float] = ..., linear_mps: _Optional[float] = ..., angular_radps: _Optional[float] = ...) -> None: ...

class GyroRate(_message.Message):
    __slots__ = ("header", "rate_radps", "angle_rad", "status", "valid")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    RATE_RADPS_FIELD_NUMBER: _ClassVar[int]
    ANGLE_RAD_FIELD_NUMBER: _ClassVar[int]
    STATUS_FIELD_NUMBER: _ClassVar[int]
    VALID_FIELD_NUMBER: _ClassVar[int]
    header: _header_pb2.Header
    rate_radps: float
    angle_rad: float
    status: int
    valid: bool
    def __init__(self, header: _Optional[_Union[_header_pb2.Header, _Mapping]] = ..., rate_radps: _Optional[float] = ..., angle_rad: _Optional[float] = ..., status: _Optional[int] = ..., valid: _Optional[bool] = ...) -> None: ...

class Imu(_message.Message):
    __slots__ = ("header", "angular_velocity_x_radps", "angular_velocity_y_radps", "angular_velocity_z_radps", "linear_acceleration_x_mps2", "linear_acceleration_y_mps2", "linear_acceleration_z_mps2", "has_orientation", "orientation_w", "orientation_x", "orientation_y", "orientation_z")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    ANGULAR_VELOCITY_X_RADPS_FIELD_NUMBER: _ClassVar[int]
    ANGULAR_VELOCITY_Y_RADPS_FIELD_NUMBER: _ClassVar[int]
    ANGULAR_VELOCITY_Z_RADPS_FIELD_NUMBER: _ClassVar[int]
    LINEAR_ACCELERATION_X_MPS2_FIELD_NUMBER: _ClassVar[int]
    LINEAR_ACCELERATION_Y_MPS2_FIELD_NUMBER: _ClassVar[int]
    LINEAR_ACCELERATION_Z_MPS2_FIELD_NUMBER: _ClassVar[int]
    HAS_ORIENTATION_FIELD_NUMBER: _ClassVar[int]
    ORIENTATION_W_FIELD_NUMBER: _ClassVar[int]
    ORIENTATION_X_FIELD_NUMBER: _ClassVar[int]
    ORIENTATION_Y_FIELD_NUMBER: _ClassVar[int]
    ORIENTATION_Z_FIELD_NUMBER: _ClassVar[int]
    header: _header_pb2.Header
    angular_velocity_x_radps: float
    angular_velocity_y_radps: float
    angular_velocity_z_radps: float
    linear_acceleration_x_mps2: float
    linear_acceleration_y_mps2: float
    linear_acceleration_z_mps2: float
    has_orientation: bool
    orientation_w: float
    orientation_x: float
    orientation_y: float
    orientation_z: float
    def __init__(self, header: _Optional[_Union[_header_pb2.Header, _Mapping]] = ..., angular_velocity_x_radps: _Optional[float] = ..., angular_velocity_y_radps: _Optional[float] = ..., angular_velocity_z_radps: _Optional[float] = ..., linear_acceleration_x_mps2: _Optional[float] = ..., linear_acceleration_y_mps2: _Optional[float] = ..., linear_acceleration_z_mps2: _Optional[float] = ..., has_orientation: _Optional[bool] = ..., orientation_w: _Optional[float] = ..., orientation_x: _Optional[float] = ..., orientation_y: _Optional[float] = ..., orientation_z: _Optional[float] = ...) -> None: ...

class Bumpers(_message.Message):
    __slots__ = ("header", "front", "rear")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    FRONT_FIELD_NUMBER: _ClassVar[int]
    REAR_FIELD_NUMBER: _ClassVar[int]
    header: _header_pb2.Header
    front: _containers.RepeatedScalarFieldContainer[bool]
    rear: _containers.RepeatedScalarFieldContainer[bool]
    def __init__(self, header: _Optional[_Union[_header_pb2.Header, _Mapping]] = ..., front: _Optional[_Iterable[bool]] = ..., rear: _Optional[_Iterable[bool]] = ...) -> None: ...

class Battery(_message.Message):
    __slots__ = ("header", "voltage_v", "current_a", "charge_fraction", "charging")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    VOLTAGE_V_FIELD_NUMBER: _ClassVar[int]
    CURRENT_A_FIELD_NUMBER: _ClassVar[int]
    CHARGE_FRACTION_FIELD_NUMBER: _ClassVar[int]
    CHARGING_FIELD_NUMBER: _ClassVar[int]
    header: _header_pb2.Header
    voltage_v: float
    current_a: float
    charge_fraction: float
    charging: bool
    def __init__(self, header: _Optional[_Union[_header_pb2.Header, _Mapping]] = ..., voltage_v: _Optional[float] = ..., current_a: _Optional[float] = ..., charge_fraction: _Optional[float] = ..., charging: _Optional[bool] = ...) -> None: ...

class WifiObservation(_message.Message):
    __slots__ = ("bssid", "ssid", "rssi_dbm", "channel", "frequency_mhz")
    BSSID_FIELD_NUMBER: _ClassVar[int]
    SSID_FIELD_NUMBER: _ClassVar[int]
    RSSI_DBM_FIELD_NUMBER: _ClassVar[int]
    CHANNEL_FIELD_NUMBER: _ClassVar[int]
    FREQUENCY_MHZ_FIELD_NUMBER: _ClassVar[int]
    bssid: str
    ssid: str
    rssi_dbm: float
    channel: int
    frequency_mhz: int
    def __init__(self, bssid: _Optional[str] = ..., ssid: _Optional[str] = ..., rssi_dbm: _Optional[float] = ..., channel: _Optional[int] = ..., frequency_mhz: _Optional[int] = ...) -> None: ...

class WifiScan(_message.Message):
    __slots__ = ("header", "interface", "observations")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    INTERFACE_FIELD_NUMBER: _ClassVar[int]
    OBSERVATIONS_FIELD_NUMBER: _ClassVar[int]
    header: _header_pb2.Header
    interface: str
    observations: _containers.RepeatedCompositeFieldContainer[WifiObservation]
    def __init__(self, header: _Optional[_Union[_header_pb2.Header, _Mapping]] = ..., interface: _Optional[str] = ..., observations: _Optional[_Iterable[_Union[WifiObservation, _Mapping]]] = ...) -> None: ...

class Co2Reading(_message.Message):
    __slots__ = ("header", "co2_ppm", "temperature_c", "humidity_pct", "valid")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    CO2_PPM_FIELD_NUMBER: _ClassVar[int]
    TEMPERATURE_C_FIELD_NUMBER: _ClassVar[int]
    HUMIDITY_PCT_FIELD_NUMBER: _ClassVar[int]
    VALID_FIELD_NUMBER: _ClassVar[int]
    header: _header_pb2.Header
    co2_ppm: float
    temperature_c: float
    humidity_pct: float
    valid: bool
    def __init__(self, header: _Optional[_Union[_header_pb2.Header, _Mapping]] = ..., co2_ppm: _Optional[float] = ..., temperature_c: _Optional[float] = ..., humidity_pct: _Optional[float] = ..., valid: _Optional[bool] = ...) -> None: ...

class CameraFrame(_message.Message):
    __slots__ = ("header", "encoding", "data", "width", "height", "intrinsics_id", "exposure_s", "gain")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    ENCODING_FIELD_NUMBER: _ClassVar[int]
    DATA_FIELD_NUMBER: _ClassVar[int]
    WIDTH_FIELD_NUMBER: _ClassVar[int]
    HEIGHT_FIELD_NUMBER: _ClassVar[int]
    INTRINSICS_ID_FIELD_NUMBER: _ClassVar[int]
    EXPOSURE_S_FIELD_NUMBER: _ClassVar[int]
    GAIN_FIELD_NUMBER: _ClassVar[int]
    header: _header_pb2.Header
    encoding: str
    data: bytes
    width: int
    height: int
    intrinsics_id: str
    exposure_s: float
    gain: float
    def __init__(self, header: _Optional[_Union[_header_pb2.Header, _Mapping]] = ..., encoding: _Optional[str] = ..., data: _Optional[bytes] = ..., width: _Optional[int] = ..., height: _Optional[int] = ..., intrinsics_id: _Optional[str] = ..., exposure_s: _Optional[float] = ..., gain: _Optional[float] = ...) -> None: ...

class GnssFix(_message.Message):
    __slots__ = ("header", "latitude_deg", "longitude_deg", "altitude_m", "position_covariance", "fix_type")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    LATITUDE_DEG_FIELD_NUMBER: _ClassVar[int]
    LONGITUDE_DEG_FIELD_NUMBER: _ClassVar[int]
    ALTITUDE_M_FIELD_NUMBER: _ClassVar[int]
    POSITION_COVARIANCE_FIELD_NUMBER: _ClassVar[int]
    FIX_TYPE_FIELD_NUMBER: _ClassVar[int]
    header: _header_pb2.Header
    latitude_deg: float
    longitude_deg: float
    altitude_m: float
    position_covariance: _containers.RepeatedScalarFieldContainer[float]
    fix_type: int
    def __init__(self, header: _Optional[_Union[_header_pb2.Header, _Mapping]] = ..., latitude_deg: _Optional[float] = ..., longitude_deg: _Optional[float] = ..., altitude_m: _Optional[float] = ..., position_covariance: _Optional[_Iterable[float]] = ..., fix_type: _Optional[int] = ...) -> None: ...
