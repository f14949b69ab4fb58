from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class MassSource(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    MASS_SOURCE_UNKNOWN: _ClassVar[MassSource]
    MASS_SOURCE_SIMULATION: _ClassVar[MassSource]
    MASS_SOURCE_SCALE: _ClassVar[MassSource]

class MuSource(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    MU_SOURCE_UNKNOWN: _ClassVar[MuSource]
    MU_SOURCE_SIMULATION: _ClassVar[MuSource]
    MU_SOURCE_INCLINE: _ClassVar[MuSource]
    MU_SOURCE_OTHER: _ClassVar[MuSource]

class EventKind(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    EVENT_KIND_UNSPECIFIED: _ClassVar[EventKind]
    PUSH_START: _ClassVar[EventKind]
    CONTACT: _ClassVar[EventKind]
    PUSH_END: _ClassVar[EventKind]
    REFERENCE_WINDOW: _ClassVar[EventKind]

class PushStatus(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    PUSH_STATUS_UNSPECIFIED: _ClassVar[PushStatus]
    PUSH_OK: _ClassVar[PushStatus]
    PUSH_FAILED: _ClassVar[PushStatus]
MASS_SOURCE_UNKNOWN: MassSource
MASS_SOURCE_SIMULATION: MassSource
MASS_SOURCE_SCALE: MassSource
MU_SOURCE_UNKNOWN: MuSource
MU_SOURCE_SIMULATION: MuSource
MU_SOURCE_INCLINE: MuSource
MU_SOURCE_OTHER: MuSource
EVENT_KIND_UNSPECIFIED: EventKind
PUSH_START: EventKind
CONTACT: EventKind
PUSH_END: EventKind
REFERENCE_WINDOW: EventKind
PUSH_STATUS_UNSPECIFIED: PushStatus
PUSH_OK: PushStatus
PUSH_FAILED: PushStatus

class ObjectGeometry(_message.Message):
    __slots__ = ("shape", "size_m")
    SHAPE_FIELD_NUMBER: _ClassVar[int]
    SIZE_M_FIELD_NUMBER: _ClassVar[int]
    shape: str
    size_m: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, shape: _Optional[str] = ..., size_m: _Optional[_Iterable[float]] = ...) -> None: ...

class InclineMeasurement(_message.Message):
    __slots__ = ("theta_deg", "distance_m", "times_s")
    THETA_DEG_FIELD_NUMBER: _ClassVar[int]
    DISTANCE_M_FIELD_NUMBER: _ClassVar[int]
    TIMES_S_FIELD_NUMBER: _ClassVar[int]
    theta_deg: float
    distance_m: float
    times_s: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, theta_deg: _Optional[float] = ..., distance_m: _Optional[float] = ..., times_s: _Optional[_Iterable[float]] = ...) -> None: ...

class Labels(_message.Message):
    __slots__ = ("mass_kg", "mass_source", "mu", "mu_source", "incline")
    MASS_KG_FIELD_NUMBER: _ClassVar[int]
    MASS_SOURCE_FIELD_NUMBER: _ClassVar[int]
    MU_FIELD_NUMBER: _ClassVar[int]
    MU_SOURCE_FIELD_NUMBER: _ClassVar[int]
    INCLINE_FIELD_NUMBER: _ClassVar[int]
    mass_kg: float
    mass_source: MassSource
    mu: float
    mu_source: MuSource
    incline: InclineMeasurement
    def __init__(self, mass_kg: _Optional[float] = ..., mass_source: _Optional[_Union[MassSource, str]] = ..., mu: _Optional[float] = ..., mu_source: _Optional[_Union[MuSource, str]] = ..., incline: _Optional[_Union[InclineMeasurement, _Mapping]] = ...) -> None: ...

class NamedValue(_message.Message):
    __slots__ = ("name", "value", "unit")
    NAME_FIELD_NUMBER: _ClassVar[int]
    VALUE_FIELD_NUMBER: _ClassVar[int]
    UNIT_FIELD_NUMBER: _ClassVar[int]
    name: str
    value: float
    unit: str
    def __init__(self, name: _Optional[str] = ..., value: _Optional[float] = ..., unit: _Optional[str] = ...) -> None: ...

class PushHeader(_message.Message):
    __slots__ = ("push_id", "object_id", "object", "surface_id", "commanded_speed_mps", "direction", "labels", "seed", "has_seed", "notes", "randomized")
    PUSH_ID_FIELD_NUMBER: _ClassVar[int]
    OBJECT_ID_FIELD_NUMBER: _ClassVar[int]
    OBJECT_FIELD_NUMBER: _ClassVar[int]
    SURFACE_ID_FIELD_NUMBER: _ClassVar[int]
    COMMANDED_SPEED_MPS_FIELD_NUMBER: _ClassVar[int]
    DIRECTION_FIELD_NUMBER: _ClassVar[int]
    LABELS_FIELD_NUMBER: _ClassVar[int]
    SEED_FIELD_NUMBER: _ClassVar[int]
    HAS_SEED_FIELD_NUMBER: _ClassVar[int]
    NOTES_FIELD_NUMBER: _ClassVar[int]
    RANDOMIZED_FIELD_NUMBER: _ClassVar[int]
    push_id: int
    object_id: str
    object: ObjectGeometry
    surface_id: str
    commanded_speed_mps: float
    direction: _containers.RepeatedScalarFieldContainer[float]
    labels: Labels
    seed: int
    has_seed: bool
    notes: str
    randomized: _containers.RepeatedCompositeFieldContainer[NamedValue]
    def __init__(self, push_id: _Optional[int] = ..., object_id: _Optional[str] = ..., object: _Optional[_Union[ObjectGeometry, _Mapping]] = ..., surface_id: _Optional[str] = ..., commanded_speed_mps: _Optional[float] = ..., direction: _Optional[_Iterable[float]] = ..., labels: _Optional[_Union[Labels, _Mapping]] = ..., seed: _Optional[int] = ..., has_seed: _Optional[bool] = ..., notes: _Optional[str] = ..., randomized: _Optional[_Iterable[_Union[NamedValue, _Mapping]]] = ...) -> None: ...

class PushEvent(_message.Message):
    __slots__ = ("push_id", "kind", "status", "failure_reason", "quality_flags", "sample_index", "window_length", "detail")
    PUSH_ID_FIELD_NUMBER: _ClassVar[int]
    KIND_FIELD_NUMBER: _ClassVar[int]
    STATUS_FIELD_NUMBER: _ClassVar[int]
    FAILURE_REASON_FIELD_NUMBER: _ClassVar[int]
    QUALITY_FLAGS_FIELD_NUMBER: _ClassVar[int]
    SAMPLE_INDEX_FIELD_NUMBER: _ClassVar[int]
    WINDOW_LENGTH_FIELD_NUMBER: _ClassVar[int]
    DETAIL_FIELD_NUMBER: _ClassVar[int]
    push_id: int
    kind: EventKind
    status: PushStatus
    failure_reason: str
    quality_flags: _containers.RepeatedScalarFieldContainer[str]
    sample_index: int
    window_length: int
    detail: str
    def __init__(self, push_id: _Optional[int] = ..., kind: _Optional[_Union[EventKind, str]] = ..., status: _Optional[_Union[PushStatus, str]] = ..., failure_reason: _Optional[str] = ..., quality_flags: _Optional[_Iterable[str]] = ..., sample_index: _Optional[int] = ..., window_length: _Optional[int] = ..., detail: _Optional[str] = ...) -> None: ...
