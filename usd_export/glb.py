"""``scene.glb`` written with trimesh from the in-memory result (not converted from USD).

Node tree: ``World`` (the Z-up -> Y-up rotation about +X; glTF is Y-up) holding ``Scan``
(POINTS, colour by set), ``Plane_NNNN`` meshes (triangulated outlines, double-sided set
colour) and ``Bolt_NNN`` cylinders (full bar head -> tip, colour by exposed length).
Geometry is float32 in the same local frame as the USD stage; the frame offset, sets,
assessment and per-object metrics are in glTF ``extras``.
"""
from __future__ import annotations

import os

import numpy as np

from compute.atomic import atomic_write_bytes
from compute.model import Result
from usd_export import schema
from usd_export.geometry import (BOLT_VISIBLE_RADIUS_M, DEFAULT_BOLT_LENGTH_M, EXPOSED_RAMP_M, bolt_bar,
                                 cylinder_mesh, metric_colour, quat_from_z, quat_rotate, set_colour, stage_offset,
                                 triangulate_polygon)

Z_UP_TO_Y_UP = np.array([[1, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0], [0, 0, 0, 1]], dtype=np.float64)


def _rgba(rgb, alpha: float = 1.0) -> list[int]:
    return [int(round(255 * c)) for c in rgb] + [int(round(255 * alpha))]


def _material(rgb, name: str):
    from trimesh.visual.material import PBRMaterial

    return PBRMaterial(name=name, baseColorFactor=_rgba(rgb), metallicFactor=0.0, roughnessFactor=0.8,
                       doubleSided=True)


def build_scene(result: Result):
    """The trimesh.Scene of ``result`` (see the module docstring)."""
    import trimesh
    from trimesh.visual import TextureVisuals

    offset = stage_offset(result)
    d = result.to_dict()
    scene = trimesh.Scene()
    scene.metadata.update({"rocksupport": {
        "resultsSchema": result.schema, "frameOffset": offset.tolist(), "input": d["input"],
        "sets": d.get("sets"), "assessment": d.get("assessment"), "upAxisSource": "Z",
        "note": "geometry in the local frame: input = local + frameOffset (before the World Y-up rotation)"}})
    scene.graph.update(frame_from=scene.graph.base_frame, frame_to="World", matrix=Z_UP_TO_Y_UP)
    if result.points is not None and len(result.points):
        pc = result.points
        colours = np.array([_rgba(set_colour(int(s))) for s in np.unique(pc.set_id)], dtype=np.uint8)
        idx = np.searchsorted(np.unique(pc.set_id), pc.set_id)
        cloud = trimesh.PointCloud((np.asarray(pc.xyz) - offset).astype(np.float32), colors=colours[idx])
        cloud.metadata.update({"kind": "scan", "pointCount": int(len(pc))})
        scene.add_geometry(cloud, node_name="Scan", geom_name="Scan", parent_node_name="World")
    planes_by_id = {p["id"]: p for p in d.get("planes") or []}
    for p in result.planes or []:
        outline = np.asarray(p.outline, dtype=np.float64)
        faces = triangulate_polygon(outline, p.normal)
        mesh = trimesh.Trimesh(vertices=(outline - offset).astype(np.float32), faces=faces, process=False,
                               visual=TextureVisuals(material=_material(set_colour(p.set_id), f"Set_{p.set_id:02d}")))
        meta = {k: v for k, v in planes_by_id[p.id].items() if k != "outline"}
        mesh.metadata.update({"kind": "plane", **meta})
        name = schema.plane_name(p.id)
        scene.add_geometry(mesh, node_name=name, geom_name=name, parent_node_name="World")
    default_len = result.assessment.bolt_length_m if result.assessment else DEFAULT_BOLT_LENGTH_M
    for b, bd in zip(result.bolts or [], d.get("bolts") or []):
        bar = bolt_bar(b, default_len)
        verts, faces = cylinder_mesh(BOLT_VISIBLE_RADIUS_M, bar.length)
        m = np.eye(4)
        m[:3, :3] = quat_rotate(quat_from_z(bar.direction), np.eye(3)).T
        m[:3, 3] = bar.mid - offset
        rgb = metric_colour(b.exposed_length_m, *EXPOSED_RAMP_M)
        mesh = trimesh.Trimesh(vertices=verts, faces=faces, process=False,
                               visual=TextureVisuals(material=_material(rgb, "Bolt")))
        mesh.metadata.update({"kind": "bolt", "insideCone": bool(b.inside_cone_set_ids),
                              "tip": bar.tip.tolist(), **bd})
        name = schema.bolt_name(b.id)
        scene.add_geometry(mesh, node_name=name, geom_name=name, parent_node_name="World", transform=m)
    return scene


def _empty_glb(scene) -> bytes:
    """A valid GLB with only the World node (trimesh refuses to export empty scenes)."""
    import json
    import struct

    doc = {"asset": {"version": "2.0", "generator": "rocksupport usd_export"}, "scene": 0,
           "scenes": [{"nodes": [0], "extras": scene.metadata}],
           "nodes": [{"name": "World", "matrix": Z_UP_TO_Y_UP.T.reshape(-1).tolist()}]}
    body = json.dumps(doc).encode()
    body += b" " * (-len(body) % 4)
    return struct.pack("<4sII", b"glTF", 2, 12 + 8 + len(body)) + struct.pack("<I4s", len(body), b"JSON") + body


def write_glb(result: Result, path: str | os.PathLike) -> None:
    """Write ``result`` as binary glTF at ``path``, atomically."""
    scene = build_scene(result)
    data = scene.export(file_type="glb") if scene.geometry else _empty_glb(scene)
    atomic_write_bytes(path, data)
