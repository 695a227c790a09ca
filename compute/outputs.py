"""Write stage: ``results.json`` (Result.save) and ``points.ply`` (PointCloud.save), atomically.

points.ply holds the processed cloud in the input frame with int32 ``set_id``,
``plane_id``, ``bolt_id`` (-1 = none, also when the labelling stage did not run),
``intensity`` when the scan has it and the point normals when features ran.
"""
from __future__ import annotations

import numpy as np

from compute.model import PointCloud


def point_cloud(ctx) -> PointCloud:
    """The processed cloud of ``ctx`` as a PointCloud in the input frame."""
    from compute.preprocess import processed

    xyz = processed(ctx)
    n = len(xyz)

    def ids(a):
        return np.full(n, -1, dtype=np.int32) if a is None else np.asarray(a, dtype=np.int32)

    return PointCloud(
        xyz=ctx.to_input_frame(xyz), set_id=ids(ctx.set_id), plane_id=ids(ctx.plane_id),
        bolt_id=ids(ctx.bolt_id), intensity=ctx.intensity,
        normals=None if ctx.normals is None else ctx.normals.astype(np.float32))


def write_stage(ctx, cfg) -> None:
    """Write points.ply then results.json into ctx.out_dir (each atomic)."""
    if ctx.out_dir is None:
        return
    ctx.out_dir.mkdir(parents=True, exist_ok=True)
    pc = point_cloud(ctx)
    ctx.result.input.points_processed = len(pc)
    ctx.progress("write", 0.2, f"points.ply ({len(pc):,} points)")
    pc.save(ctx.out_dir / "points.ply")
    ctx.result.save(ctx.out_dir / "results.json")
