"""Read a RockSupport stage (``scene.usdc``, ``georef.usda`` or a proposal layer) back into
a ``compute.model.Result`` in the input frame. The viewer reads stages only through this."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from pxr import Sdf, Usd, UsdGeom

from compute.errors import InputError
from compute.model import SCHEMA, Assessment, Bolt, Crossing, InputInfo, JointSet, Plane, PointCloud, Result
from usd_export import attrs, schema


def open_stage(path: str | os.PathLike) -> Usd.Stage:
    """A freshly composed stage of ``path`` (layers already open are reloaded from disk)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such USD file")
    layer = Sdf.Layer.Find(str(path))
    if layer is not None:
        layer.Reload(force=True)
    try:
        stage = Usd.Stage.Open(str(path))
    except Exception as e:  # pxr raises Tf.ErrorException
        raise InputError(f"{path}: cannot open as a USD stage ({str(e).strip().splitlines()[-1]})") from None
    if stage is None:
        raise InputError(f"{path}: cannot open as a USD stage")
    return stage


def _children(stage: Usd.Stage, path: str) -> list[Usd.Prim]:
    prim = stage.GetPrimAtPath(path)
    return list(prim.GetFilteredChildren(Usd.PrimAllPrimsPredicate)) if prim else []


def _points(prim: Usd.Prim, offset: np.ndarray) -> PointCloud:
    pts = UsdGeom.Points(prim)
    local = np.asarray(pts.GetPointsAttr().Get(), dtype=np.float32).reshape(-1, 3)
    n = len(local)
    pv = UsdGeom.PrimvarsAPI(prim)

    def primvar(name, dtype):
        p = pv.GetPrimvar(name)
        if not p or p.Get() is None:
            return None
        a = np.asarray(p.Get(), dtype=dtype)
        if len(a) != n:
            raise InputError(f"usd stage: {prim.GetPath()} primvar {name} has {len(a)} values for {n} points")
        return a

    ids = {}
    for name, key in (("setId", "set_id"), ("planeId", "plane_id"), ("boltId", "bolt_id")):
        a = primvar(name, np.int32)
        ids[key] = a if a is not None else np.full(n, -1, np.int32)
    normals = pts.GetNormalsAttr().Get()
    return PointCloud(xyz=local.astype(np.float64) + offset, intensity=primvar("intensity", np.float32),
                      normals=None if normals is None else np.asarray(normals, dtype=np.float32).reshape(n, 3),
                      **ids)


def _bolt(prim: Usd.Prim, plane_ids: dict[str, int]) -> Bolt:
    d = attrs.read_fields(prim, schema.BOLT_FIELDS)
    rel = prim.GetRelationship(schema.CROSSED_PLANES_REL)
    targets = [str(t) for t in rel.GetTargets()] if rel else []
    unknown = [t for t in targets if t not in plane_ids]
    if unknown:
        raise InputError(f"usd stage: {prim.GetPath()} crosses unknown planes {unknown}")
    d["crossed_plane_ids"] = [plane_ids[t] for t in targets]
    if not prim.IsActive():
        d["status"] = "removed"
    return Bolt(**d)


def _assessment(prim: Usd.Prim) -> Assessment:
    d = attrs.read_fields(prim, schema.ASSESSMENT_FIELDS)
    for field, attr in schema.COUNT_DICTS.items():
        keys = prim.GetAttribute(f"{schema.NS}{attr}:keys").Get()
        values = prim.GetAttribute(f"{schema.NS}{attr}:values").Get()
        d[field] = {str(k): int(v) for k, v in zip(keys or [], values or [])}
    cols = attrs.read_fields(prim, schema.CROSSING_FIELDS)
    n = len(cols["bolt_id"])
    if any(len(v) != n for v in cols.values()):
        raise InputError(f"usd stage: {prim.GetPath()} crossing arrays differ in length")
    d["crossings"] = [Crossing(**{k: v[i] for k, v in cols.items()}) for i in range(n)]
    return Assessment(**d)


def read_stage(path: str | os.PathLike) -> Result:
    """Result of the stage at ``path``: sets, planes (outlines in the input frame), bolts
    (removed ones with status 'removed'), assessment, and ``points`` when it has a Scan."""
    stage = open_stage(path)
    world = stage.GetPrimAtPath(schema.WORLD)
    off_attr = world.GetAttribute(schema.NS + "frameOffset") if world else None
    if not off_attr or off_attr.Get() is None:
        raise InputError(f"{path}: not a RockSupport stage (no /World with rocksupport:frameOffset)")
    meta = stage.GetRootLayer().customLayerData.get(schema.LAYER_KEY, {})
    version = meta.get("resultsSchema")
    if version is not None and version != SCHEMA:
        raise InputError(f"{path}: results schema {version!r}, this reader understands {SCHEMA!r}")
    offset = np.asarray(off_attr.Get(), dtype=np.float64)
    info = InputInfo(**attrs.read_fields(world, schema.INPUT_FIELDS))
    sets, planes, plane_ids = [], [], {}
    for sp in _children(stage, schema.SETS):
        sets.append(JointSet(**attrs.read_fields(sp, schema.SET_FIELDS)))
        for pp in sp.GetFilteredChildren(Usd.PrimAllPrimsPredicate):
            d = attrs.read_fields(pp, schema.PLANE_FIELDS)
            local = np.asarray(UsdGeom.Mesh(pp).GetPointsAttr().Get(), dtype=np.float64).reshape(-1, 3)
            d["outline"] = (local + offset).tolist()
            planes.append(Plane(**d))
            plane_ids[str(pp.GetPath())] = d["id"]
    bolts = [_bolt(bp, plane_ids) for bp in _children(stage, schema.BOLTS)]
    a_prim = stage.GetPrimAtPath(schema.ASSESSMENT)
    def custom(key, default):
        v = world.GetCustomDataByKey("rocksupport:" + key)  # nested dict rocksupport/key
        return default if v is None else v

    absent = set(custom("absent", []))
    result = Result(
        input=info,
        sets=None if "sets" in absent else sorted(sets, key=lambda s: s.id),
        planes=None if "planes" in absent else sorted(planes, key=lambda p: p.id),
        bolts=None if "bolts" in absent else sorted(bolts, key=lambda b: b.id),
        assessment=_assessment(a_prim) if a_prim else None,
        timings_s={str(k): float(v) for k, v in dict(custom("timings_s", {})).items()},
        messages=[str(m) for m in custom("messages", [])],
    )
    scan = stage.GetPrimAtPath(schema.SCAN)
    if scan:
        result.points = _points(scan, offset)
    return result
