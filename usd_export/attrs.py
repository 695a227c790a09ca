"""Typed attribute I/O for the field tables in ``usd_export.schema`` (needs usd-core)."""
from __future__ import annotations

import math
from typing import Any, Iterable

import numpy as np
from pxr import Gf, Sdf, Usd, Vt

from compute.errors import InputError
from usd_export.schema import Field

_TYPES = {
    "int": Sdf.ValueTypeNames.Int,
    "double": Sdf.ValueTypeNames.Double,
    "double3": Sdf.ValueTypeNames.Double3,
    "string": Sdf.ValueTypeNames.String,
    "token": Sdf.ValueTypeNames.Token,
    "bool": Sdf.ValueTypeNames.Bool,
    "int[]": Sdf.ValueTypeNames.IntArray,
    "double[]": Sdf.ValueTypeNames.DoubleArray,
    "double3[]": Sdf.ValueTypeNames.Double3Array,
    "string[]": Sdf.ValueTypeNames.StringArray,
}


def to_usd(kind: str, value: Any, where: str) -> Any:
    """Python/numpy value -> the USD value for ``kind``; InputError on bad values."""
    try:
        if kind == "int":
            return int(value)
        if kind == "double":
            v = float(value)
            if not math.isfinite(v):
                raise ValueError("not finite")
            return v
        if kind == "double3":
            a = np.asarray(value, dtype=np.float64).reshape(3)
            if not np.all(np.isfinite(a)):
                raise ValueError("not finite")
            return Gf.Vec3d(*a.tolist())
        if kind in ("string", "token"):
            return str(value)
        if kind == "bool":
            return bool(value)
        if kind == "int[]":
            return Vt.IntArray([int(x) for x in value])
        if kind == "double[]":
            return Vt.DoubleArray([float(x) for x in value])
        if kind == "double3[]":
            a = np.asarray(value, dtype=np.float64).reshape(-1, 3)
            return Vt.Vec3dArray([Gf.Vec3d(*r) for r in a.tolist()])
        if kind == "string[]":
            return Vt.StringArray([str(x) for x in value])
    except (TypeError, ValueError) as e:
        raise InputError(f"usd export: {where} = {value!r} is not a valid {kind} ({e})") from None
    raise ValueError(f"unknown attribute kind {kind!r}")


def from_usd(kind: str, value: Any) -> Any:
    """USD value -> plain Python (lists of floats / ints, str)."""
    if value is None:
        return None
    if kind == "int":
        return int(value)
    if kind == "double":
        return float(value)
    if kind == "double3":
        return [float(x) for x in value]
    if kind in ("string", "token"):
        return str(value)
    if kind == "bool":
        return bool(value)
    if kind == "int[]":
        return [int(x) for x in value]
    if kind == "double[]":
        return [float(x) for x in value]
    if kind == "double3[]":
        return [[float(x) for x in v] for v in value]
    if kind == "string[]":
        return [str(x) for x in value]
    raise ValueError(f"unknown attribute kind {kind!r}")


def create(prim: Usd.Prim, name: str, kind: str, value: Any, doc: str | None = None) -> Usd.Attribute:
    """Create (custom) attribute ``name`` of ``kind`` on ``prim``, set it, document it."""
    attr = prim.CreateAttribute(name, _TYPES[kind], custom=True)
    if doc:
        attr.SetDocumentation(doc)
    attr.Set(to_usd(kind, value, f"{prim.GetPath()}.{name}"))
    return attr


def write_fields(prim: Usd.Prim, fields: Iterable[Field], obj: Any) -> None:
    """Author every field of dataclass ``obj`` listed in ``fields`` (None: not authored)."""
    for f in fields:
        v = getattr(obj, f.field)
        if v is None:
            if not f.optional:
                raise InputError(f"usd export: {prim.GetPath()} field {f.field} is missing")
            continue
        create(prim, f.name, f.kind, v, f.doc)


def read_fields(prim: Usd.Prim, fields: Iterable[Field]) -> dict[str, Any]:
    """{field: value} read from ``prim``; absent or blocked optional fields give None."""
    out = {}
    for f in fields:
        attr = prim.GetAttribute(f.name)
        v = attr.Get() if attr else None
        if v is None and not f.optional:
            raise InputError(f"usd stage: {prim.GetPath()} has no attribute {f.name}")
        out[f.field] = from_usd(f.kind, v)
    return out


def same(kind: str, a: Any, b: Any) -> bool:
    """Whether two plain values of ``kind`` are equal (floats exactly, as stored)."""
    if a is None or b is None:
        return a is None and b is None
    if kind in ("double3", "double[]", "double3[]", "int[]"):
        x, y = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
        return x.shape == y.shape and bool(np.all(x == y))
    if kind == "double":
        return float(a) == float(b)
    return a == b
