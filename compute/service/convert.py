"""compute.model dataclasses <-> rocksupport.v1 protobuf messages, both ways.

One generic walk over the dataclass fields and the message descriptor: a field present
in both is converted by its protobuf type (Vec3, repeated Vec3, nested message, map,
scalar); ``None`` <-> unset (proto3 ``optional`` / message presence). A test checks that
every model field has a message field of the same name, so the two cannot drift apart.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any

from compute import model as m
from rocksupport.v1 import results_pb2 as pb

# dataclass <-> message pairs; list wrappers (JointSetList ...) are handled in Result
PAIRS: dict[type, type] = {
    m.InputInfo: pb.InputInfo, m.JointSet: pb.JointSet, m.Plane: pb.Plane, m.Bolt: pb.Bolt,
    m.Crossing: pb.Crossing, m.Assessment: pb.Assessment,
}
_BY_MSG = {v.DESCRIPTOR.full_name: k for k, v in PAIRS.items()}
_VEC3 = pb.Vec3.DESCRIPTOR.full_name
_LISTS = {"sets": m.JointSet, "planes": m.Plane, "bolts": m.Bolt}
_SCALAR_CAST = {
    "CPPTYPE_DOUBLE": float, "CPPTYPE_FLOAT": float, "CPPTYPE_INT32": int, "CPPTYPE_INT64": int,
    "CPPTYPE_UINT32": int, "CPPTYPE_UINT64": int, "CPPTYPE_BOOL": bool, "CPPTYPE_STRING": str,
}
_CPP = {getattr(pb.Vec3.DESCRIPTOR.fields_by_name["x"], n): n for n in _SCALAR_CAST}


def vec3(v) -> pb.Vec3:
    x, y, z = (float(c) for c in v)
    return pb.Vec3(x=x, y=y, z=z)


def from_vec3(v: pb.Vec3) -> list[float]:
    return [v.x, v.y, v.z]


def _cast(fd, value):
    cast = _SCALAR_CAST[_CPP[fd.cpp_type]]
    if cast is float:
        return float(value)
    return cast(value)


def _fill(obj, msg) -> Any:
    """Copy dataclass ``obj`` into protobuf ``msg`` (same field names)."""
    fields = msg.DESCRIPTOR.fields_by_name
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        fd = fields.get(f.name)
        if v is None or fd is None:
            continue
        mt = fd.message_type
        if mt is not None and mt.GetOptions().map_entry:
            vfd = mt.fields_by_name["value"]
            getattr(msg, f.name).update({str(k): _cast(vfd, x) for k, x in v.items()})
        elif mt is not None and fd.is_repeated:
            target = getattr(msg, f.name)
            if mt.full_name == _VEC3:
                target.extend(vec3(p) for p in v)
            else:
                for item in v:
                    _fill(item, target.add())
        elif mt is not None:
            if mt.full_name == _VEC3:
                getattr(msg, f.name).CopyFrom(vec3(v))
            else:
                _fill(v, getattr(msg, f.name))
        elif fd.is_repeated:
            getattr(msg, f.name).extend(_cast(fd, x) for x in v)
        else:
            if isinstance(v, float) and not math.isfinite(v):
                continue  # JSON drops non-finite values; do the same (unset)
            setattr(msg, f.name, _cast(fd, v))
    return msg


def _read(cls, msg):
    """Build dataclass ``cls`` from protobuf ``msg``."""
    fields = msg.DESCRIPTOR.fields_by_name
    kw = {}
    for f in dataclasses.fields(cls):
        fd = fields.get(f.name)
        if fd is None:
            continue
        mt = fd.message_type
        if mt is not None and mt.GetOptions().map_entry:
            kw[f.name] = dict(getattr(msg, f.name))
        elif mt is not None and fd.is_repeated:
            seq = getattr(msg, f.name)
            if mt.full_name == _VEC3:
                kw[f.name] = [from_vec3(p) for p in seq]
            else:
                kw[f.name] = [_read(_BY_MSG[mt.full_name], x) for x in seq]
        elif mt is not None:
            if msg.HasField(f.name):
                sub = getattr(msg, f.name)
                kw[f.name] = from_vec3(sub) if mt.full_name == _VEC3 else _read(_BY_MSG[mt.full_name], sub)
        elif fd.is_repeated:
            kw[f.name] = list(getattr(msg, f.name))
        elif fd.has_presence and not msg.HasField(f.name):
            kw[f.name] = None
        else:
            kw[f.name] = getattr(msg, f.name)
    return cls(**kw)


def to_proto(obj) -> Any:
    """A compute.model object (Result, Bolt, Assessment, ...) -> its protobuf message."""
    if isinstance(obj, m.Result):
        return result_to_proto(obj)
    return _fill(obj, PAIRS[type(obj)]())


def from_proto(cls, msg) -> Any:
    """Protobuf message -> compute.model ``cls``."""
    if cls is m.Result:
        return result_from_proto(msg)
    return _read(cls, msg)


def result_to_proto(r: m.Result) -> pb.Result:
    msg = pb.Result(schema=r.schema)
    _fill(r.input, msg.input)
    for name in _LISTS:
        items = getattr(r, name)
        if items is not None:
            wrapper = getattr(msg, name)
            wrapper.SetInParent()
            for x in items:
                _fill(x, wrapper.items.add())
    if r.assessment is not None:
        _fill(r.assessment, msg.assessment)
    msg.timings_s.update({k: float(v) for k, v in r.timings_s.items()})
    msg.messages.extend(r.messages)
    return msg


def result_from_proto(msg: pb.Result) -> m.Result:
    kw = {name: ([_read(cls, x) for x in getattr(msg, name).items] if msg.HasField(name) else None)
          for name, cls in _LISTS.items()}
    return m.Result(
        input=_read(m.InputInfo, msg.input),
        assessment=_read(m.Assessment, msg.assessment) if msg.HasField("assessment") else None,
        timings_s=dict(msg.timings_s),
        schema=msg.schema or m.SCHEMA,
        messages=list(msg.messages),
        **kw,
    )


def unmirrored_fields() -> list[str]:
    """Model fields with no same-named message field ('Class.field'); should be empty."""
    out = []
    for cls, msg in list(PAIRS.items()) + [(m.Result, pb.Result)]:
        names = msg.DESCRIPTOR.fields_by_name
        out += [f"{cls.__name__}.{f.name}" for f in dataclasses.fields(cls)
                if f.name not in names and f.name != "points"]
    return out


# ---- pipeline options: {stage: {field: value}} <-> map<"stage.field", OptionValue> ------
def options_to_proto(options: dict | None) -> dict:
    """Nested options -> {"stage.field": OptionValue} for SubmitJobRequest.options."""
    from rocksupport.v1 import service_pb2 as spb

    out = {}
    for stage, values in (options or {}).items():
        for k, v in values.items():
            if v is None:
                ov = spb.OptionValue(null_value=True)
            elif isinstance(v, bool):
                ov = spb.OptionValue(bool_value=v)
            elif isinstance(v, int):
                ov = spb.OptionValue(int_value=v)
            elif isinstance(v, float):
                ov = spb.OptionValue(double_value=v)
            elif isinstance(v, str):
                ov = spb.OptionValue(string_value=v)
            else:
                raise TypeError(f"option {stage}.{k}: unsupported value type {type(v).__name__}")
            out[f"{stage}.{k}"] = ov
    return out


def options_from_proto(opts) -> dict:
    """map<"stage.field", OptionValue> -> nested dict; ValueError on a malformed key."""
    out: dict[str, dict] = {}
    for key, ov in opts.items():
        stage, dot, name = key.partition(".")
        if not dot or not stage or not name:
            raise ValueError(f"option key {key!r} is not of the form stage.field")
        kind = ov.WhichOneof("kind")
        if kind is None:
            raise ValueError(f"option {key} has no value")
        out.setdefault(stage, {})[name] = None if kind == "null_value" else getattr(ov, kind)
    return out
