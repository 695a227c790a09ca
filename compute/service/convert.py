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
from compute.config import is_number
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


# How each field of a (dataclass, message) pair converts, worked out once per pair
_MAP, _REP_VEC3, _REP_MSG, _VEC, _MSG, _REP_SCALAR, _SCALAR = range(7)
_PLANS: dict[tuple[type, str], list] = {}


def _plan(cls, desc) -> list[tuple[str, int, Any]]:
    """[(field name, kind, extra)] for the fields ``cls`` and message ``desc`` share."""
    key = (cls, desc.full_name)
    plan = _PLANS.get(key)
    if plan is None:
        plan = []
        fields = desc.fields_by_name
        for f in dataclasses.fields(cls):
            fd = fields.get(f.name)
            if fd is None:
                continue
            mt = fd.message_type
            if mt is not None and mt.GetOptions().map_entry:
                plan.append((f.name, _MAP, mt.fields_by_name["value"]))
            elif mt is not None and fd.is_repeated:
                plan.append((f.name, _REP_VEC3, None) if mt.full_name == _VEC3
                            else (f.name, _REP_MSG, _BY_MSG[mt.full_name]))
            elif mt is not None:
                plan.append((f.name, _VEC, None) if mt.full_name == _VEC3
                            else (f.name, _MSG, _BY_MSG[mt.full_name]))
            elif fd.is_repeated:
                plan.append((f.name, _REP_SCALAR, fd))
            else:
                plan.append((f.name, _SCALAR, fd))
        _PLANS[key] = plan
    return plan


def _fill(obj, msg) -> Any:
    """Copy dataclass ``obj`` into protobuf ``msg`` (same field names)."""
    for name, kind, x in _plan(type(obj), msg.DESCRIPTOR):
        v = getattr(obj, name)
        if v is None:
            continue
        if kind == _VEC:
            t = getattr(msg, name)
            t.SetInParent()  # present even when (0, 0, 0)
            t.x, t.y, t.z = (float(c) for c in v)
        elif kind == _SCALAR:
            if isinstance(v, float) and not math.isfinite(v):
                continue  # JSON drops non-finite values; do the same (unset)
            setattr(msg, name, _cast(x, v))
        elif kind == _REP_SCALAR:
            getattr(msg, name).extend(_cast(x, i) for i in v)
        elif kind == _REP_VEC3:
            getattr(msg, name).extend(vec3(p) for p in v)
        elif kind == _REP_MSG:
            target = getattr(msg, name)
            for item in v:
                _fill(item, target.add())
        elif kind == _MSG:
            _fill(v, getattr(msg, name))
        else:  # _MAP
            getattr(msg, name).update({str(k): _cast(x, i) for k, i in v.items()})
    return msg


def _read(cls, msg):
    """Build dataclass ``cls`` from protobuf ``msg``."""
    kw = {}
    for name, kind, x in _plan(cls, msg.DESCRIPTOR):
        if kind == _SCALAR:
            kw[name] = None if x.has_presence and not msg.HasField(name) else getattr(msg, name)
        elif kind == _VEC:
            if msg.HasField(name):
                v = getattr(msg, name)
                kw[name] = [v.x, v.y, v.z]
        elif kind == _REP_SCALAR:
            kw[name] = list(getattr(msg, name))
        elif kind == _REP_VEC3:
            kw[name] = [[p.x, p.y, p.z] for p in getattr(msg, name)]
        elif kind == _REP_MSG:
            kw[name] = [_read(x, i) for i in getattr(msg, name)]
        elif kind == _MSG:
            if msg.HasField(name):
                kw[name] = _read(x, getattr(msg, name))
        else:  # _MAP
            kw[name] = dict(getattr(msg, name))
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
            elif isinstance(v, (list, tuple)) and all(is_number(x) for x in v):
                ov = spb.OptionValue(number_list=spb.NumberList(values=[float(x) for x in v]))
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
        value = None if kind == "null_value" else getattr(ov, kind)
        out.setdefault(stage, {})[name] = list(value.values) if kind == "number_list" else value
    return out
