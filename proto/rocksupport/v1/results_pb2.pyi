from google.protobuf.internal import containers as _containers
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class Vec3(_message.Message):
    __slots__ = ("x", "y", "z")
    X_FIELD_NUMBER: _ClassVar[int]
    Y_FIELD_NUMBER: _ClassVar[int]
    Z_FIELD_NUMBER: _ClassVar[int]
    x: float
    y: float
    z: float
    def __init__(self, x: _Optional[float] = ..., y: _Optional[float] = ..., z: _Optional[float] = ...) -> None: ...

class InputInfo(_message.Message):
    __slots__ = ("path", "points_raw", "points_processed", "frame_offset", "format", "point_spacing_m", "support_radius_m")
    PATH_FIELD_NUMBER: _ClassVar[int]
    POINTS_RAW_FIELD_NUMBER: _ClassVar[int]
    POINTS_PROCESSED_FIELD_NUMBER: _ClassVar[int]
    FRAME_OFFSET_FIELD_NUMBER: _ClassVar[int]
    FORMAT_FIELD_NUMBER: _ClassVar[int]
    POINT_SPACING_M_FIELD_NUMBER: _ClassVar[int]
    SUPPORT_RADIUS_M_FIELD_NUMBER: _ClassVar[int]
    path: str
    points_raw: int
    points_processed: int
    frame_offset: Vec3
    format: str
    point_spacing_m: float
    support_radius_m: float
    def __init__(self, path: _Optional[str] = ..., points_raw: _Optional[int] = ..., points_processed: _Optional[int] = ..., frame_offset: _Optional[_Union[Vec3, _Mapping]] = ..., format: _Optional[str] = ..., point_spacing_m: _Optional[float] = ..., support_radius_m: _Optional[float] = ...) -> None: ...

class JointSet(_message.Message):
    __slots__ = ("id", "dip_deg", "dip_direction_deg", "normal", "fisher_k", "alpha95_deg", "point_count", "plane_count", "spacing_m", "persistence_m", "plane_fisher_k", "plane_alpha95_deg")
    ID_FIELD_NUMBER: _ClassVar[int]
    DIP_DEG_FIELD_NUMBER: _ClassVar[int]
    DIP_DIRECTION_DEG_FIELD_NUMBER: _ClassVar[int]
    NORMAL_FIELD_NUMBER: _ClassVar[int]
    FISHER_K_FIELD_NUMBER: _ClassVar[int]
    ALPHA95_DEG_FIELD_NUMBER: _ClassVar[int]
    POINT_COUNT_FIELD_NUMBER: _ClassVar[int]
    PLANE_COUNT_FIELD_NUMBER: _ClassVar[int]
    SPACING_M_FIELD_NUMBER: _ClassVar[int]
    PERSISTENCE_M_FIELD_NUMBER: _ClassVar[int]
    PLANE_FISHER_K_FIELD_NUMBER: _ClassVar[int]
    PLANE_ALPHA95_DEG_FIELD_NUMBER: _ClassVar[int]
    id: int
    dip_deg: float
    dip_direction_deg: float
    normal: Vec3
    fisher_k: float
    alpha95_deg: float
    point_count: int
    plane_count: int
    spacing_m: float
    persistence_m: float
    plane_fisher_k: float
    plane_alpha95_deg: float
    def __init__(self, id: _Optional[int] = ..., dip_deg: _Optional[float] = ..., dip_direction_deg: _Optional[float] = ..., normal: _Optional[_Union[Vec3, _Mapping]] = ..., fisher_k: _Optional[float] = ..., alpha95_deg: _Optional[float] = ..., point_count: _Optional[int] = ..., plane_count: _Optional[int] = ..., spacing_m: _Optional[float] = ..., persistence_m: _Optional[float] = ..., plane_fisher_k: _Optional[float] = ..., plane_alpha95_deg: _Optional[float] = ...) -> None: ...

class Plane(_message.Message):
    __slots__ = ("id", "set_id", "centroid", "normal", "dip_deg", "dip_direction_deg", "point_count", "area_m2", "outline")
    ID_FIELD_NUMBER: _ClassVar[int]
    SET_ID_FIELD_NUMBER: _ClassVar[int]
    CENTROID_FIELD_NUMBER: _ClassVar[int]
    NORMAL_FIELD_NUMBER: _ClassVar[int]
    DIP_DEG_FIELD_NUMBER: _ClassVar[int]
    DIP_DIRECTION_DEG_FIELD_NUMBER: _ClassVar[int]
    POINT_COUNT_FIELD_NUMBER: _ClassVar[int]
    AREA_M2_FIELD_NUMBER: _ClassVar[int]
    OUTLINE_FIELD_NUMBER: _ClassVar[int]
    id: int
    set_id: int
    centroid: Vec3
    normal: Vec3
    dip_deg: float
    dip_direction_deg: float
    point_count: int
    area_m2: float
    outline: _containers.RepeatedCompositeFieldContainer[Vec3]
    def __init__(self, id: _Optional[int] = ..., set_id: _Optional[int] = ..., centroid: _Optional[_Union[Vec3, _Mapping]] = ..., normal: _Optional[_Union[Vec3, _Mapping]] = ..., dip_deg: _Optional[float] = ..., dip_direction_deg: _Optional[float] = ..., point_count: _Optional[int] = ..., area_m2: _Optional[float] = ..., outline: _Optional[_Iterable[_Union[Vec3, _Mapping]]] = ...) -> None: ...

class Bolt(_message.Message):
    __slots__ = ("id", "centroid", "head", "collar", "axis", "exposed_length_m", "roof_deviation_deg", "trend_deg", "plunge_deg", "point_count", "score", "length_m", "status", "crossed_plane_ids", "crossed_set_ids", "inside_cone_set_ids", "confidence")
    ID_FIELD_NUMBER: _ClassVar[int]
    CENTROID_FIELD_NUMBER: _ClassVar[int]
    HEAD_FIELD_NUMBER: _ClassVar[int]
    COLLAR_FIELD_NUMBER: _ClassVar[int]
    AXIS_FIELD_NUMBER: _ClassVar[int]
    EXPOSED_LENGTH_M_FIELD_NUMBER: _ClassVar[int]
    ROOF_DEVIATION_DEG_FIELD_NUMBER: _ClassVar[int]
    TREND_DEG_FIELD_NUMBER: _ClassVar[int]
    PLUNGE_DEG_FIELD_NUMBER: _ClassVar[int]
    POINT_COUNT_FIELD_NUMBER: _ClassVar[int]
    SCORE_FIELD_NUMBER: _ClassVar[int]
    LENGTH_M_FIELD_NUMBER: _ClassVar[int]
    STATUS_FIELD_NUMBER: _ClassVar[int]
    CROSSED_PLANE_IDS_FIELD_NUMBER: _ClassVar[int]
    CROSSED_SET_IDS_FIELD_NUMBER: _ClassVar[int]
    INSIDE_CONE_SET_IDS_FIELD_NUMBER: _ClassVar[int]
    CONFIDENCE_FIELD_NUMBER: _ClassVar[int]
    id: int
    centroid: Vec3
    head: Vec3
    collar: Vec3
    axis: Vec3
    exposed_length_m: float
    roof_deviation_deg: float
    trend_deg: float
    plunge_deg: float
    point_count: int
    score: float
    length_m: float
    status: str
    crossed_plane_ids: _containers.RepeatedScalarFieldContainer[int]
    crossed_set_ids: _containers.RepeatedScalarFieldContainer[int]
    inside_cone_set_ids: _containers.RepeatedScalarFieldContainer[int]
    confidence: float
    def __init__(self, id: _Optional[int] = ..., centroid: _Optional[_Union[Vec3, _Mapping]] = ..., head: _Optional[_Union[Vec3, _Mapping]] = ..., collar: _Optional[_Union[Vec3, _Mapping]] = ..., axis: _Optional[_Union[Vec3, _Mapping]] = ..., exposed_length_m: _Optional[float] = ..., roof_deviation_deg: _Optional[float] = ..., trend_deg: _Optional[float] = ..., plunge_deg: _Optional[float] = ..., point_count: _Optional[int] = ..., score: _Optional[float] = ..., length_m: _Optional[float] = ..., status: _Optional[str] = ..., crossed_plane_ids: _Optional[_Iterable[int]] = ..., crossed_set_ids: _Optional[_Iterable[int]] = ..., inside_cone_set_ids: _Optional[_Iterable[int]] = ..., confidence: _Optional[float] = ...) -> None: ...

class Crossing(_message.Message):
    __slots__ = ("bolt_id", "plane_id", "set_id", "beta_deg", "depth_m", "point")
    BOLT_ID_FIELD_NUMBER: _ClassVar[int]
    PLANE_ID_FIELD_NUMBER: _ClassVar[int]
    SET_ID_FIELD_NUMBER: _ClassVar[int]
    BETA_DEG_FIELD_NUMBER: _ClassVar[int]
    DEPTH_M_FIELD_NUMBER: _ClassVar[int]
    POINT_FIELD_NUMBER: _ClassVar[int]
    bolt_id: int
    plane_id: int
    set_id: int
    beta_deg: float
    depth_m: float
    point: Vec3
    def __init__(self, bolt_id: _Optional[int] = ..., plane_id: _Optional[int] = ..., set_id: _Optional[int] = ..., beta_deg: _Optional[float] = ..., depth_m: _Optional[float] = ..., point: _Optional[_Union[Vec3, _Mapping]] = ...) -> None: ...

class Assessment(_message.Message):
    __slots__ = ("cone_half_angle_deg", "bolt_length_m", "persistence_margin_m", "bolts_outside_all_cones", "unsupported_set_ids", "per_set_bolt_count", "crossings", "per_set_crossing_count")
    class PerSetBoltCountEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: int
        def __init__(self, key: _Optional[str] = ..., value: _Optional[int] = ...) -> None: ...
    class PerSetCrossingCountEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: int
        def __init__(self, key: _Optional[str] = ..., value: _Optional[int] = ...) -> None: ...
    CONE_HALF_ANGLE_DEG_FIELD_NUMBER: _ClassVar[int]
    BOLT_LENGTH_M_FIELD_NUMBER: _ClassVar[int]
    PERSISTENCE_MARGIN_M_FIELD_NUMBER: _ClassVar[int]
    BOLTS_OUTSIDE_ALL_CONES_FIELD_NUMBER: _ClassVar[int]
    UNSUPPORTED_SET_IDS_FIELD_NUMBER: _ClassVar[int]
    PER_SET_BOLT_COUNT_FIELD_NUMBER: _ClassVar[int]
    CROSSINGS_FIELD_NUMBER: _ClassVar[int]
    PER_SET_CROSSING_COUNT_FIELD_NUMBER: _ClassVar[int]
    cone_half_angle_deg: float
    bolt_length_m: float
    persistence_margin_m: float
    bolts_outside_all_cones: _containers.RepeatedScalarFieldContainer[int]
    unsupported_set_ids: _containers.RepeatedScalarFieldContainer[int]
    per_set_bolt_count: _containers.ScalarMap[str, int]
    crossings: _containers.RepeatedCompositeFieldContainer[Crossing]
    per_set_crossing_count: _containers.ScalarMap[str, int]
    def __init__(self, cone_half_angle_deg: _Optional[float] = ..., bolt_length_m: _Optional[float] = ..., persistence_margin_m: _Optional[float] = ..., bolts_outside_all_cones: _Optional[_Iterable[int]] = ..., unsupported_set_ids: _Optional[_Iterable[int]] = ..., per_set_bolt_count: _Optional[_Mapping[str, int]] = ..., crossings: _Optional[_Iterable[_Union[Crossing, _Mapping]]] = ..., per_set_crossing_count: _Optional[_Mapping[str, int]] = ...) -> None: ...

class JointSetList(_message.Message):
    __slots__ = ("items",)
    ITEMS_FIELD_NUMBER: _ClassVar[int]
    items: _containers.RepeatedCompositeFieldContainer[JointSet]
    def __init__(self, items: _Optional[_Iterable[_Union[JointSet, _Mapping]]] = ...) -> None: ...

class PlaneList(_message.Message):
    __slots__ = ("items",)
    ITEMS_FIELD_NUMBER: _ClassVar[int]
    items: _containers.RepeatedCompositeFieldContainer[Plane]
    def __init__(self, items: _Optional[_Iterable[_Union[Plane, _Mapping]]] = ...) -> None: ...

class BoltList(_message.Message):
    __slots__ = ("items",)
    ITEMS_FIELD_NUMBER: _ClassVar[int]
    items: _containers.RepeatedCompositeFieldContainer[Bolt]
    def __init__(self, items: _Optional[_Iterable[_Union[Bolt, _Mapping]]] = ...) -> None: ...

class Result(_message.Message):
    __slots__ = ("schema", "input", "sets", "planes", "bolts", "assessment", "timings_s", "messages")
    class TimingsSEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: float
        def __init__(self, key: _Optional[str] = ..., value: _Optional[float] = ...) -> None: ...
    SCHEMA_FIELD_NUMBER: _ClassVar[int]
    INPUT_FIELD_NUMBER: _ClassVar[int]
    SETS_FIELD_NUMBER: _ClassVar[int]
    PLANES_FIELD_NUMBER: _ClassVar[int]
    BOLTS_FIELD_NUMBER: _ClassVar[int]
    ASSESSMENT_FIELD_NUMBER: _ClassVar[int]
    TIMINGS_S_FIELD_NUMBER: _ClassVar[int]
    MESSAGES_FIELD_NUMBER: _ClassVar[int]
    schema: str
    input: InputInfo
    sets: JointSetList
    planes: PlaneList
    bolts: BoltList
    assessment: Assessment
    timings_s: _containers.ScalarMap[str, float]
    messages: _containers.RepeatedScalarFieldContainer[str]
    def __init__(self, schema: _Optional[str] = ..., input: _Optional[_Union[InputInfo, _Mapping]] = ..., sets: _Optional[_Union[JointSetList, _Mapping]] = ..., planes: _Optional[_Union[PlaneList, _Mapping]] = ..., bolts: _Optional[_Union[BoltList, _Mapping]] = ..., assessment: _Optional[_Union[Assessment, _Mapping]] = ..., timings_s: _Optional[_Mapping[str, float]] = ..., messages: _Optional[_Iterable[str]] = ...) -> None: ...
