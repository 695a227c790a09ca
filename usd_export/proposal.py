"""Proposal layers: a small .usda that sublayers the as-built stage and overrides it.

Moved or rotated bolts are attribute overrides (transform, collar/head/axis, metrics),
removed bolts ``active = false``, new bolts new Cylinder prims; /World/Assessment is
overridden with the proposal's recomputed assessment. The base file is never written.
"""
from __future__ import annotations

import copy
import os
from pathlib import Path

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom, Vt

from compute.errors import InputError
from compute.model import Assessment, Bolt, Result
from usd_export import attrs, schema
from usd_export.geometry import EXPOSED_RAMP_M, metric_colour
from usd_export.reader import open_stage, read_stage
from usd_export.stage import (author_assessment, author_bolt, bolt_transform, check_bolt, init_layer_metadata,
                              plane_paths_of, temp_sibling)


def _final_layout(base: Result, layout: list[Bolt]) -> list[Bolt]:
    """Copies of ``layout`` with ids settled: as-built ids kept, new bolts with a negative
    id numbered after the largest id; as-built bolts left out count as removed."""
    if not all(isinstance(b, Bolt) for b in layout):
        raise InputError("write_proposal: layout must be a list of compute.model.Bolt")
    out = [copy.deepcopy(b) for b in layout]
    given = [b.id for b in out if b.id >= 0]
    if len(set(given)) != len(given):
        raise InputError(f"write_proposal: duplicate bolt ids in the layout {sorted(given)}")
    base_bolts = {b.id: b for b in base.bolts or []}
    next_id = max([*given, *base_bolts, -1]) + 1
    for b in out:
        if b.status not in schema.BOLT_STATUSES:
            raise InputError(f"write_proposal: bolt {b.id} status {b.status!r} not in {schema.BOLT_STATUSES}")
        if b.id < 0:
            b.id, next_id = next_id, next_id + 1
    listed = {b.id for b in out}
    for bid, b in base_bolts.items():
        if bid not in listed:
            gone = copy.deepcopy(b)
            gone.status = "removed"
            out.append(gone)
    return sorted(out, key=lambda b: b.id)


def _assess(base: Result, bolts: list[Bolt]) -> Assessment:
    """The proposal's assessment, recomputed with the base's parameters; fills the
    per-bolt crossed / inside-cone lists of ``bolts`` in place."""
    from compute.assessment import assess_result
    from compute.config import AssessmentConfig

    a = base.assessment
    cfg = AssessmentConfig() if a is None else AssessmentConfig(
        cone_half_angle_deg=a.cone_half_angle_deg, bolt_length_m=a.bolt_length_m,
        persistence_margin_m=a.persistence_margin_m)
    r = Result(input=base.input, sets=base.sets, planes=base.planes, bolts=bolts)
    return assess_result(r, cfg).assessment


def _override_bolt(stage: Usd.Stage, old: Bolt, new: Bolt, offset: np.ndarray, default_len: float,
                   plane_paths: dict[int, str]) -> None:
    """Author only what differs between the as-built ``old`` and the proposed ``new``."""
    prim = stage.GetPrimAtPath(schema.bolt_path(old.id))
    check_bolt(new, plane_paths)
    for f in schema.BOLT_FIELDS:
        v_old, v_new = getattr(old, f.field), getattr(new, f.field)
        if attrs.same(f.kind, v_old, v_new):
            continue
        if v_new is None:
            if not f.optional:
                raise InputError(f"write_proposal: bolt {new.id} field {f.field} is missing")
            prim.GetAttribute(f.name).Block()
        else:
            attrs.create(prim, f.name, f.kind, v_new, f.doc)
    if bool(old.inside_cone_set_ids) != bool(new.inside_cone_set_ids):
        attrs.create(prim, schema.INSIDE_CONE_ATTR, "bool", bool(new.inside_cone_set_ids))
    if old.crossed_plane_ids != new.crossed_plane_ids:
        prim.GetRelationship(schema.CROSSED_PLANES_REL).SetTargets(
            [Sdf.Path(plane_paths[p]) for p in new.crossed_plane_ids])
    t0, q0, h0 = bolt_transform(old, offset, default_len)
    t1, q1, h1 = bolt_transform(new, offset, default_len)
    cyl = UsdGeom.Cylinder(prim)
    if t0 != t1:
        prim.GetAttribute("xformOp:translate").Set(t1)
    if q0 != q1:
        prim.GetAttribute("xformOp:orient").Set(q1)
    if h0 != h1:
        r = float(cyl.GetRadiusAttr().Get())
        cyl.GetHeightAttr().Set(h1)
        cyl.GetExtentAttr().Set(Vt.Vec3fArray([Gf.Vec3f(-r, -r, -h1 / 2), Gf.Vec3f(r, r, h1 / 2)]))
    if old.exposed_length_m != new.exposed_length_m:
        cyl.GetDisplayColorPrimvar().Set(Vt.Vec3fArray([Gf.Vec3f(*metric_colour(new.exposed_length_m,
                                                                                   *EXPOSED_RAMP_M))]))
    if new.status == "removed":
        prim.SetActive(False)


def write_proposal(base: str | os.PathLike, layout: list[Bolt], path: str | os.PathLike,
                   assessment: Assessment | None = None) -> list[Bolt]:
    """Write the override layer ``path`` (.usda) for bolt ``layout`` over the as-built
    stage ``base``. ``assessment``: the layout's assessment (None: recomputed with
    ``compute.assessment``, which also fills the per-bolt lists). Returns the layout as
    written (settled ids; as-built bolts left out of ``layout`` appear as removed)."""
    base, path = Path(base), Path(path)
    if path.suffix != ".usda":
        raise InputError(f"write_proposal: {path} must be a .usda layer")
    if path.resolve() == base.resolve():
        raise InputError(f"write_proposal: refusing to overwrite the as-built stage {base}")
    as_built = read_stage(base)
    bolts = _final_layout(as_built, list(layout))
    if assessment is None:
        assessment = _assess(as_built, bolts)
    base_stage = open_stage(base)
    offset = np.asarray(base_stage.GetPrimAtPath(schema.WORLD).GetAttribute(schema.NS + "frameOffset").Get(),
                        dtype=np.float64)
    del base_stage
    default_len = assessment.bolt_length_m
    old = {b.id: b for b in as_built.bolts or []}
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_sibling(path)
    rel = os.path.relpath(base.resolve(), path.resolve().parent)
    rel = rel if rel.startswith(".") else "./" + rel
    try:
        stage = Usd.Stage.CreateNew(str(tmp))
        stage.GetRootLayer().subLayerPaths.append(rel)
        init_layer_metadata(stage, offset, {"proposalOf": rel})
        stage.GetRootLayer().documentation = "RockSupport proposal: overrides over the as-built stage"
        stage.SetDefaultPrim(stage.GetPrimAtPath(schema.WORLD))
        plane_paths = plane_paths_of(stage)
        for b in bolts:
            if b.id in old:
                _override_bolt(stage, old[b.id], b, offset, default_len, plane_paths)
            elif b.status != "removed":
                author_bolt(stage, b, offset, default_len, plane_paths)
        author_assessment(stage, assessment)
        stage.GetRootLayer().Save()
        del stage
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return [b for b in bolts if b.id in old or b.status != "removed"]
