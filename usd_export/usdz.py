"""``scene.usdz``: an ARKit-safe package of the result (AR Quick Look, RealityKit).

Only what ARKit renders: triangle meshes with UsdPreviewSurface materials under a Y-up
root (``/Root``, rotateX -90 of the Z-up content), no Points, no Cylinder prims. The scan
is decimated to ``max_points`` and drawn as one small triangle per point (facing along
its normal when the cloud has normals), coloured by set through material-bind subsets;
``max_points = 0`` leaves it out. Geometry is in the local frame (offset in layer data).
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom, UsdShade, UsdUtils, Vt

from compute.errors import InputError
from compute.model import Result
from compute.orientation import unit
from usd_export import attrs, schema
from usd_export.geometry import (BOLT_VISIBLE_RADIUS_M, DEFAULT_BOLT_LENGTH_M, EXPOSED_RAMP_M, bolt_bar,
                                 cylinder_mesh, metric_colour, quat_from_z, set_colour, stage_offset,
                                 triangulate_polygon)
from usd_export.stage import preview_material, temp_sibling

ROOT = "/Root"
LOOKS = ROOT + "/Looks"


def _mesh(stage: Usd.Stage, path: str, verts: np.ndarray, faces: np.ndarray) -> UsdGeom.Mesh:
    mesh = UsdGeom.Mesh.Define(stage, path)
    v = np.asarray(verts, dtype=np.float32)
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(v))
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(faces), 3, dtype=np.int32)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(np.asarray(faces, dtype=np.int32).reshape(-1)))
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    mesh.CreateDoubleSidedAttr(True)
    mesh.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(*v.min(axis=0).tolist()), Gf.Vec3f(*v.max(axis=0).tolist())]))
    return mesh


def _bind(prim: Usd.Prim, mat: UsdShade.Material) -> None:
    UsdShade.MaterialBindingAPI.Apply(prim).Bind(mat)


def _splats(xyz: np.ndarray, normals: np.ndarray | None, size: float) -> tuple[np.ndarray, np.ndarray]:
    """One triangle per point: vertices (3N, 3), faces (N, 3)."""
    n = len(xyz)
    nrm = unit(normals) if normals is not None else np.tile([0.0, 0.0, 1.0], (n, 1))
    ref = np.where(np.abs(nrm[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    u = unit(np.cross(nrm, ref))
    w = np.cross(nrm, u)
    ang = np.radians([90.0, 210.0, 330.0])
    verts = xyz[:, None, :] + size * (np.cos(ang)[None, :, None] * u[:, None, :]
                                      + np.sin(ang)[None, :, None] * w[:, None, :])
    return verts.reshape(-1, 3), np.arange(3 * n, dtype=np.int32).reshape(n, 3)


def _scan(stage: Usd.Stage, result: Result, offset: np.ndarray, max_points: int) -> int:
    pc = result.points
    n = len(pc)
    keep = np.arange(n) if n <= max_points else np.sort(np.random.default_rng(0).choice(n, max_points, replace=False))
    xyz = np.asarray(pc.xyz, dtype=np.float64)[keep] - offset
    normals = None if pc.normals is None else np.asarray(pc.normals, dtype=np.float64)[keep]
    spacing = float(result.input.point_spacing_m or 0.01)
    size = 1.5 * spacing * np.sqrt(max(n / max(len(keep), 1), 1.0))
    verts, faces = _splats(xyz, normals, size)
    mesh = _mesh(stage, ROOT + "/Scan", verts, faces)
    set_id = np.asarray(pc.set_id)[keep]
    binding = UsdShade.MaterialBindingAPI.Apply(mesh.GetPrim())
    for s in np.unique(set_id):
        name = f"Set_{int(s):02d}" if s >= 0 else "NoSet"
        faces = Vt.IntArray.FromNumpy(np.flatnonzero(set_id == s).astype(np.int32))
        subset = binding.CreateMaterialBindSubset(name, faces)
        UsdShade.MaterialBindingAPI.Apply(subset.GetPrim()).Bind(
            preview_material(stage, f"{LOOKS}/{name}Material", set_colour(int(s))))
    binding.SetMaterialBindSubsetsFamilyType(UsdGeom.Tokens.partition)
    return len(keep)


def build_usdz_stage(result: Result, max_points: int) -> Usd.Stage:
    """The Y-up, meshes-only stage that is packaged into the .usdz."""
    if max_points < 0:
        raise InputError(f"usdz: max_points {max_points} must be >= 0")
    offset = stage_offset(result)
    stage = Usd.Stage.CreateInMemory("scene.usda")
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    root = UsdGeom.Xform.Define(stage, ROOT)
    root.AddRotateXOp().Set(-90.0)  # the result is Z-up
    stage.SetDefaultPrim(root.GetPrim())
    UsdGeom.Scope.Define(stage, LOOKS)
    shown = 0
    if result.points is not None and len(result.points) and max_points > 0:
        shown = _scan(stage, result, offset, max_points)
    stage.GetRootLayer().customLayerData = {schema.LAYER_KEY: {
        "resultsSchema": result.schema, "frameOffset": Gf.Vec3d(*offset.tolist()), "scanPointsShown": shown,
        "note": "local frame (input = local + frameOffset) under a Y-up rotation"}}
    UsdGeom.Xform.Define(stage, ROOT + "/Planes")
    for p in result.planes or []:
        outline = np.asarray(p.outline, dtype=np.float64) - offset
        mesh = _mesh(stage, f"{ROOT}/Planes/{schema.plane_name(p.id)}", outline, triangulate_polygon(outline, p.normal))
        attrs.write_fields(mesh.GetPrim(), schema.PLANE_FIELDS, p)
        _bind(mesh.GetPrim(), preview_material(stage, f"{LOOKS}/Set_{p.set_id:02d}Material", set_colour(p.set_id)))
    UsdGeom.Xform.Define(stage, ROOT + "/Bolts")
    default_len = result.assessment.bolt_length_m if result.assessment else DEFAULT_BOLT_LENGTH_M
    for b in result.bolts or []:
        if b.status == "removed":
            continue
        bar = bolt_bar(b, default_len)
        verts, faces = cylinder_mesh(BOLT_VISIBLE_RADIUS_M, bar.length)
        mesh = _mesh(stage, f"{ROOT}/Bolts/{schema.bolt_name(b.id)}", verts, faces)
        w, x, y, z = quat_from_z(bar.direction)
        mesh.AddTranslateOp(UsdGeom.XformOp.PrecisionDouble).Set(Gf.Vec3d(*(bar.mid - offset).tolist()))
        mesh.AddOrientOp(UsdGeom.XformOp.PrecisionDouble).Set(Gf.Quatd(w, Gf.Vec3d(x, y, z)))
        attrs.write_fields(mesh.GetPrim(), [f for f in schema.BOLT_FIELDS if f.kind != "int[]"], b)
        level = int(np.clip(np.floor(5 * b.exposed_length_m / EXPOSED_RAMP_M[1]), 0, 4))  # 5 colour bins
        rgb = metric_colour((level + 0.5) / 5 * EXPOSED_RAMP_M[1], *EXPOSED_RAMP_M)
        _bind(mesh.GetPrim(), preview_material(stage, f"{LOOKS}/BoltExposed{level}Material", rgb))
    return stage


def write_usdz(result: Result, path: str | os.PathLike, max_points: int = 200_000) -> None:
    """Write the ARKit-safe package ``path`` (.usdz), atomically."""
    path = Path(path)
    if path.suffix != ".usdz":
        raise InputError(f"usdz: {path} must end in .usdz")
    stage = build_usdz_stage(result, int(max_points))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_sibling(path)
    try:
        with tempfile.TemporaryDirectory(prefix="rs-usdz-") as d:
            src = Path(d) / "scene.usdc"
            stage.GetRootLayer().Export(str(src))
            if not UsdUtils.CreateNewARKitUsdzPackage(Sdf.AssetPath(str(src)), str(tmp)):
                raise OSError(f"cannot package {path}")
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
