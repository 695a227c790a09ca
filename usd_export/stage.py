"""Write one USD stage per result (``write_stage``), following ``usd_export.schema``.

Geometry is float32 in the local frame (input minus the stage's frame offset); every
metric and every input-frame coordinate that must survive exactly is a double attribute.
"""
from __future__ import annotations

import os
import uuid
from pathlib import Path

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom, UsdShade, Vt

from compute.errors import InputError
from compute.model import SCHEMA, Assessment, Bolt, Result
from usd_export import attrs, schema
from usd_export.geometry import (BOLT_VISIBLE_RADIUS_M, DEFAULT_BOLT_LENGTH_M, EXPOSED_RAMP_M, bolt_bar,
                                 metric_colour, quat_from_z, set_colour, stage_offset)


# ---- files -----------------------------------------------------------------------------
def temp_sibling(path: str | os.PathLike) -> Path:
    """A hidden temporary path beside ``path`` with the same extension (USD picks the
    file format from it)."""
    path = Path(path)
    return path.parent / f".{path.stem}.{uuid.uuid4().hex[:8]}.tmp{path.suffix}"


def save_layer_atomic(layer: Sdf.Layer, path: str | os.PathLike) -> None:
    """Export ``layer`` to a temporary sibling of ``path``, then rename it onto ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_sibling(path)
    try:
        if not layer.Export(str(tmp)):
            raise OSError(f"cannot write {path}")
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    reloaded = Sdf.Layer.Find(str(path))
    if reloaded is not None:  # an open layer of the old file would shadow the new one
        reloaded.Reload(force=True)


def init_layer_metadata(stage: Usd.Stage, offset: np.ndarray, extra: dict | None = None) -> None:
    """Stage metadata: metres, Z up, /World default prim, schema and frame offset."""
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    layer = stage.GetRootLayer()
    data = {"resultsSchema": SCHEMA, "frameOffset": Gf.Vec3d(*offset.tolist()),
            "writer": "rocksupport usd_export"}
    data.update(extra or {})
    layer.customLayerData = {schema.LAYER_KEY: data}
    layer.documentation = "RockSupport result stage (local frame = input frame - frameOffset)"


# ---- prims -----------------------------------------------------------------------------
def _world(stage: Usd.Stage, result: Result, offset: np.ndarray) -> Usd.Prim:
    world = UsdGeom.Xform.Define(stage, schema.WORLD).GetPrim()
    stage.SetDefaultPrim(world)
    attrs.create(world, schema.NS + "frameOffset", "double3", offset,
                 "input-frame position (m) of this stage's local origin: input = local + frameOffset")
    attrs.write_fields(world, schema.INPUT_FIELDS, result.input)
    world.SetCustomDataByKey("rocksupport:timings_s", {k: float(v) for k, v in result.timings_s.items()})
    world.SetCustomDataByKey("rocksupport:messages", Vt.StringArray([str(m) for m in result.messages]))
    absent = [k for k in ("sets", "planes", "bolts") if getattr(result, k) is None]
    world.SetCustomDataByKey("rocksupport:absent", Vt.StringArray(absent))  # None, not []
    for p in (schema.SETS, schema.BOLTS):
        UsdGeom.Xform.Define(stage, p)
    UsdGeom.Scope.Define(stage, schema.LOOKS)
    return world


def _scan(stage: Usd.Stage, result: Result, offset: np.ndarray) -> None:
    pc = result.points
    xyz = np.asarray(pc.xyz, dtype=np.float64)
    n = len(xyz)
    if xyz.shape != (n, 3) or not np.all(np.isfinite(xyz)):
        raise InputError("usd export: points.xyz must be a finite (N, 3) array")
    for k in ("set_id", "plane_id", "bolt_id"):
        if np.shape(getattr(pc, k)) != (n,):
            raise InputError(f"usd export: points.{k} has shape {np.shape(getattr(pc, k))}, expected ({n},)")
    local = (xyz - offset).astype(np.float32)
    pts = UsdGeom.Points.Define(stage, schema.SCAN)
    pts.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(local))
    width = 2.0 * float(result.input.point_spacing_m or 0.01)
    pts.CreateWidthsAttr(Vt.FloatArray([width]))
    pts.SetWidthsInterpolation(UsdGeom.Tokens.constant)
    if n:
        lo, hi = local.min(axis=0) - width / 2, local.max(axis=0) + width / 2
        pts.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(*lo.tolist()), Gf.Vec3f(*hi.tolist())]))
    set_id = np.asarray(pc.set_id, dtype=np.int32)
    palette_ids = np.unique(np.concatenate([[-1], set_id]))  # sorted; index 0 is -1 (no set)
    pv = UsdGeom.PrimvarsAPI(pts)
    colour = pv.CreatePrimvar("displayColor", Sdf.ValueTypeNames.Color3fArray, UsdGeom.Tokens.vertex)
    colour.Set(Vt.Vec3fArray([Gf.Vec3f(*set_colour(int(s))) for s in palette_ids]))
    colour.SetIndices(Vt.IntArray.FromNumpy(np.searchsorted(palette_ids, set_id).astype(np.int32)))
    for name, key in (("setId", "set_id"), ("planeId", "plane_id"), ("boltId", "bolt_id")):
        p = pv.CreatePrimvar(name, Sdf.ValueTypeNames.IntArray, UsdGeom.Tokens.vertex)
        p.Set(Vt.IntArray.FromNumpy(np.asarray(getattr(pc, key), dtype=np.int32)))
        p.GetAttr().SetDocumentation(f"per-point {key.replace('_', ' ')} (-1 = none)")
    if pc.intensity is not None:
        p = pv.CreatePrimvar("intensity", Sdf.ValueTypeNames.FloatArray, UsdGeom.Tokens.vertex)
        p.Set(Vt.FloatArray.FromNumpy(np.asarray(pc.intensity, dtype=np.float32).reshape(n)))
    if pc.normals is not None:
        pts.CreateNormalsAttr(Vt.Vec3fArray.FromNumpy(np.asarray(pc.normals, dtype=np.float32).reshape(n, 3)))


def preview_material(stage: Usd.Stage, path: str, rgb) -> UsdShade.Material:
    """The Material at ``path`` (made once) with a UsdPreviewSurface of colour ``rgb``."""
    mat = UsdShade.Material.Get(stage, path)
    if mat:
        return mat
    mat = UsdShade.Material.Define(stage, path)
    shader = UsdShade.Shader.Define(stage, path + "/PreviewSurface")
    shader.CreateIdAttr("UsdPreviewSurface")
    shader.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).Set(Gf.Vec3f(*rgb))
    shader.CreateInput("roughness", Sdf.ValueTypeNames.Float).Set(0.8)
    shader.CreateInput("metallic", Sdf.ValueTypeNames.Float).Set(0.0)
    mat.CreateSurfaceOutput().ConnectToSource(shader.ConnectableAPI(), "surface")
    return mat


def _material(stage: Usd.Stage, set_id: int) -> UsdShade.Material:
    return preview_material(stage, schema.material_path(set_id), set_colour(set_id))


def _sets_and_planes(stage: Usd.Stage, result: Result, offset: np.ndarray) -> dict[int, str]:
    """Author sets and their planes; returns {plane id: prim path}."""
    set_ids = [s.id for s in result.sets or []]
    if len(set(set_ids)) != len(set_ids):
        raise InputError(f"usd export: duplicate set ids {set_ids}")
    for s in result.sets or []:
        prim = UsdGeom.Xform.Define(stage, schema.set_path(s.id)).GetPrim()
        attrs.write_fields(prim, schema.SET_FIELDS, s)
    paths: dict[int, str] = {}
    for p in result.planes or []:
        if p.id in paths:
            raise InputError(f"usd export: duplicate plane id {p.id}")
        if p.set_id not in set_ids:
            raise InputError(f"usd export: plane {p.id} refers to unknown set {p.set_id}")
        outline = np.asarray(p.outline, dtype=np.float64)
        if outline.ndim != 2 or outline.shape[1:] != (3,) or len(outline) < 3 or not np.all(np.isfinite(outline)):
            raise InputError(f"usd export: plane {p.id} outline must be >= 3 finite [x, y, z] vertices")
        path = schema.plane_path(p.set_id, p.id)
        mesh = UsdGeom.Mesh.Define(stage, path)
        local = (outline - offset).astype(np.float32)
        mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(local))
        mesh.CreateFaceVertexCountsAttr(Vt.IntArray([len(local)]))
        mesh.CreateFaceVertexIndicesAttr(Vt.IntArray(list(range(len(local)))))
        mesh.CreateDoubleSidedAttr(True)
        mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
        mesh.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(*local.min(axis=0).tolist()),
                                             Gf.Vec3f(*local.max(axis=0).tolist())]))
        mesh.CreateDisplayColorPrimvar(UsdGeom.Tokens.constant).Set(Vt.Vec3fArray([Gf.Vec3f(*set_colour(p.set_id))]))
        attrs.write_fields(mesh.GetPrim(), schema.PLANE_FIELDS, p)
        UsdShade.MaterialBindingAPI.Apply(mesh.GetPrim()).Bind(_material(stage, p.set_id))
        paths[p.id] = path
    return paths


def plane_paths_of(stage: Usd.Stage) -> dict[int, str]:
    """{plane id: prim path} of the plane prims already on ``stage``."""
    out = {}
    sets = stage.GetPrimAtPath(schema.SETS)
    for s in sets.GetChildren() if sets else []:
        for p in s.GetChildren():
            a = p.GetAttribute(schema.NS + "planeId")
            if a and a.Get() is not None:
                out[int(a.Get())] = str(p.GetPath())
    return out


def bolt_transform(b: Bolt, offset: np.ndarray, default_length_m: float):
    """(translate Gf.Vec3d local, orient Gf.Quatd, height m) of bolt ``b``'s cylinder."""
    bar = bolt_bar(b, default_length_m)
    w, x, y, z = quat_from_z(bar.direction)
    return Gf.Vec3d(*(bar.mid - offset).tolist()), Gf.Quatd(w, Gf.Vec3d(x, y, z)), bar.length


def check_bolt(b: Bolt, plane_paths: dict[int, str]) -> None:
    if b.status not in schema.BOLT_STATUSES:
        raise InputError(f"usd export: bolt {b.id} status {b.status!r} is not one of {schema.BOLT_STATUSES}")
    missing = [p for p in b.crossed_plane_ids if p not in plane_paths]
    if missing:
        raise InputError(f"usd export: bolt {b.id} crosses unknown plane ids {missing}")


def author_bolt(stage: Usd.Stage, b: Bolt, offset: np.ndarray, default_length_m: float,
                plane_paths: dict[int, str]) -> Usd.Prim:
    """Define bolt ``b`` as a Cylinder prim with its transform, metrics and crossings."""
    check_bolt(b, plane_paths)
    translate, orient, height = bolt_transform(b, offset, default_length_m)
    cyl = UsdGeom.Cylinder.Define(stage, schema.bolt_path(b.id))
    cyl.CreateAxisAttr(UsdGeom.Tokens.z)
    r = BOLT_VISIBLE_RADIUS_M
    cyl.CreateRadiusAttr(r)
    cyl.CreateHeightAttr(height)
    cyl.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(-r, -r, -height / 2), Gf.Vec3f(r, r, height / 2)]))
    cyl.AddTranslateOp(UsdGeom.XformOp.PrecisionDouble).Set(translate)
    cyl.AddOrientOp(UsdGeom.XformOp.PrecisionDouble).Set(orient)
    cyl.CreateDisplayColorPrimvar(UsdGeom.Tokens.constant).Set(
        Vt.Vec3fArray([Gf.Vec3f(*metric_colour(b.exposed_length_m, *EXPOSED_RAMP_M))]))
    prim = cyl.GetPrim()
    attrs.write_fields(prim, schema.BOLT_FIELDS, b)
    attrs.create(prim, schema.INSIDE_CONE_ATTR, "bool", bool(b.inside_cone_set_ids),
                 "the bar lies inside at least one set's pole cone")
    rel = prim.CreateRelationship(schema.CROSSED_PLANES_REL, custom=True)
    rel.SetDocumentation("joint plane prims the embedded bar crosses")
    rel.SetTargets([Sdf.Path(plane_paths[p]) for p in b.crossed_plane_ids])
    if b.status == "removed":
        prim.SetActive(False)
    return prim


def author_assessment(stage: Usd.Stage, a: Assessment) -> None:
    """The assessment block as attributes of /World/Assessment (over in a proposal)."""
    prim = UsdGeom.Scope.Define(stage, schema.ASSESSMENT).GetPrim()
    attrs.write_fields(prim, schema.ASSESSMENT_FIELDS, a)
    for field, attr in schema.COUNT_DICTS.items():
        d = getattr(a, field) or {}
        attrs.create(prim, f"{schema.NS}{attr}:keys", "string[]", list(d.keys()), f"{field}: set ids")
        attrs.create(prim, f"{schema.NS}{attr}:values", "int[]", list(d.values()), f"{field}: counts")
    for f in schema.CROSSING_FIELDS:
        attrs.create(prim, f.name, f.kind, [getattr(c, f.field) for c in a.crossings], f.doc)


def build_stage(result: Result) -> Usd.Stage:
    """The in-memory stage of ``result`` (see usd_export.schema for the layout)."""
    offset = stage_offset(result)
    stage = Usd.Stage.CreateInMemory("scene.usda")
    init_layer_metadata(stage, offset)
    _world(stage, result, offset)
    if result.points is not None:
        _scan(stage, result, offset)
    plane_paths = _sets_and_planes(stage, result, offset)
    default_len = result.assessment.bolt_length_m if result.assessment else DEFAULT_BOLT_LENGTH_M
    ids = [b.id for b in result.bolts or []]
    if len(set(ids)) != len(ids):
        raise InputError(f"usd export: duplicate bolt ids in {ids}")
    for b in result.bolts or []:
        author_bolt(stage, b, offset, default_len, plane_paths)
    if result.assessment is not None:
        author_assessment(stage, result.assessment)
    return stage


def write_stage(result: Result, path: str | os.PathLike) -> None:
    """Write ``result`` (with ``result.points`` if set) as a USD stage at ``path``
    (.usdc binary, .usda text), atomically."""
    stage = build_stage(result)
    save_layer_atomic(stage.GetRootLayer(), path)


def write_georef(scene_path: str | os.PathLike, path: str | os.PathLike, offset) -> None:
    """A small .usda whose /World references ``scene_path`` under a double-precision
    translate by ``offset`` (m), so tools see mine coordinates. Authored as a bare layer
    (Sdf), so the referenced scene is not opened or composed while writing."""
    path = Path(path)
    off = np.asarray(offset, dtype=np.float64).reshape(3)
    rel = os.path.relpath(Path(scene_path).resolve(), path.resolve().parent)
    rel = rel if rel.startswith(".") else "./" + rel
    layer = Sdf.Layer.CreateAnonymous(".usda")
    root = layer.pseudoRoot
    root.SetInfo(UsdGeom.Tokens.metersPerUnit, 1.0)
    root.SetInfo(UsdGeom.Tokens.upAxis, UsdGeom.Tokens.z)
    layer.customLayerData = {schema.LAYER_KEY: {
        "resultsSchema": SCHEMA, "frameOffset": Gf.Vec3d(0.0, 0.0, 0.0), "writer": "rocksupport usd_export",
        "georeferenced": True, "inputFrameOffset": Gf.Vec3d(*off.tolist())}}
    layer.documentation = "RockSupport georeferenced wrapper: /World of the scene under a translate to mine coordinates"
    world = Sdf.PrimSpec(layer, schema.WORLD.lstrip("/"), Sdf.SpecifierDef, "Xform")
    layer.defaultPrim = world.name
    world.referenceList.Prepend(Sdf.Reference(rel))
    op = Sdf.AttributeSpec(world, "xformOp:translate", Sdf.ValueTypeNames.Double3)
    op.default = Gf.Vec3d(*off.tolist())
    order = Sdf.AttributeSpec(world, "xformOpOrder", Sdf.ValueTypeNames.TokenArray, variability=Sdf.VariabilityUniform)
    order.default = Vt.TokenArray(["xformOp:translate"])
    save_layer_atomic(layer, path)
