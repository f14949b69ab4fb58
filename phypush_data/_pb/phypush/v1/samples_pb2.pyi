from google.protobuf.internal import containers as _containers
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable
from typing import ClassVar as _ClassVar, Optional as _Optional

DESCRIPTOR: _descriptor.FileDescriptor

class EndEffectorStateBlock(_message.Message):
    __slots__ = ("push_id", "t_ns", "position_m", "orientation_xyzw", "linear_velocity_mps", "angular_velocity_radps", "cmd_linear_velocity_mps", "cmd_angular_velocity_radps", "joint_count", "joint_position_rad", "joint_velocity_radps")
    PUSH_ID_FIELD_NUMBER: _ClassVar[int]
    T_NS_FIELD_NUMBER: _ClassVar[int]
    POSITION_M_FIELD_NUMBER: _ClassVar[int]
    ORIENTATION_XYZW_FIELD_NUMBER: _ClassVar[int]
    LINEAR_VELOCITY_MPS_FIELD_NUMBER: _ClassVar[int]
    ANGULAR_VELOCITY_RADPS_FIELD_NUMBER: _ClassVar[int]
    CMD_LINEAR_VELOCITY_MPS_FIELD_NUMBER: _ClassVar[int]
    CMD_ANGULAR_VELOCITY_RADPS_FIELD_NUMBER: _ClassVar[int]
    JOINT_COUNT_FIELD_NUMBER: _ClassVar[int]
    JOINT_POSITION_RAD_FIELD_NUMBER: _ClassVar[int]
    JOINT_VELOCITY_RADPS_FIELD_NUMBER: _ClassVar[int]
    push_id: int
    t_ns: _containers.RepeatedScalarFieldContainer[int]
    position_m: _containers.RepeatedScalarFieldContainer[float]
    orientation_xyzw: _containers.RepeatedScalarFieldContainer[float]
    linear_velocity_mps: _containers.RepeatedScalarFieldContainer[float]
    angular_velocity_radps: _containers.RepeatedScalarFieldContainer[float]
    cmd_linear_velocity_mps: _containers.RepeatedScalarFieldContainer[float]
    cmd_angular_velocity_radps: _containers.RepeatedScalarFieldContainer[float]
    joint_count: int
    joint_position_rad: _containers.RepeatedScalarFieldContainer[float]
    joint_velocity_radps: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, push_id: _Optional[int] = ..., t_ns: _Optional[_Iterable[int]] = ..., position_m: _Optional[_Iterable[float]] = ..., orientation_xyzw: _Optional[_Iterable[float]] = ..., linear_velocity_mps: _Optional[_Iterable[float]] = ..., angular_velocity_radps: _Optional[_Iterable[float]] = ..., cmd_linear_velocity_mps: _Optional[_Iterable[float]] = ..., cmd_angular_velocity_radps: _Optional[_Iterable[float]] = ..., joint_count: _Optional[int] = ..., joint_position_rad: _Optional[_Iterable[float]] = ..., joint_velocity_radps: _Optional[_Iterable[float]] = ...) -> None: ...

class ObjectTruthBlock(_message.Message):
    __slots__ = ("push_id", "t_ns", "position_m", "orientation_xyzw", "linear_velocity_mps", "angular_velocity_radps", "com_acceleration_mps2", "push_force_n", "friction_force_n", "normal_force_n", "net_force_n")
    PUSH_ID_FIELD_NUMBER: _ClassVar[int]
    T_NS_FIELD_NUMBER: _ClassVar[int]
    POSITION_M_FIELD_NUMBER: _ClassVar[int]
    ORIENTATION_XYZW_FIELD_NUMBER: _ClassVar[int]
    LINEAR_VELOCITY_MPS_FIELD_NUMBER: _ClassVar[int]
    ANGULAR_VELOCITY_RADPS_FIELD_NUMBER: _ClassVar[int]
    COM_ACCELERATION_MPS2_FIELD_NUMBER: _ClassVar[int]
    PUSH_FORCE_N_FIELD_NUMBER: _ClassVar[int]
    FRICTION_FORCE_N_FIELD_NUMBER: _ClassVar[int]
    NORMAL_FORCE_N_FIELD_NUMBER: _ClassVar[int]
    NET_FORCE_N_FIELD_NUMBER: _ClassVar[int]
    push_id: int
    t_ns: _containers.RepeatedScalarFieldContainer[int]
    position_m: _containers.RepeatedScalarFieldContainer[float]
    orientation_xyzw: _containers.RepeatedScalarFieldContainer[float]
    linear_velocity_mps: _containers.RepeatedScalarFieldContainer[float]
    angular_velocity_radps: _containers.RepeatedScalarFieldContainer[float]
    com_acceleration_mps2: _containers.RepeatedScalarFieldContainer[float]
    push_force_n: _containers.RepeatedScalarFieldContainer[float]
    friction_force_n: _containers.RepeatedScalarFieldContainer[float]
    normal_force_n: _containers.RepeatedScalarFieldContainer[float]
    net_force_n: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, push_id: _Optional[int] = ..., t_ns: _Optional[_Iterable[int]] = ..., position_m: _Optional[_Iterable[float]] = ..., orientation_xyzw: _Optional[_Iterable[float]] = ..., linear_velocity_mps: _Optional[_Iterable[float]] = ..., angular_velocity_radps: _Optional[_Iterable[float]] = ..., com_acceleration_mps2: _Optional[_Iterable[float]] = ..., push_force_n: _Optional[_Iterable[float]] = ..., friction_force_n: _Optional[_Iterable[float]] = ..., normal_force_n: _Optional[_Iterable[float]] = ..., net_force_n: _Optional[_Iterable[float]] = ...) -> None: ...
