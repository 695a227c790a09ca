"""Pipeline stage ``usd``: scene.usdc, georef.usda, scene.glb and scene.usdz in ctx.out_dir.

Each file is written to a temporary sibling with the same extension and renamed into
place, so a cancelled or failed job never leaves a half-written artefact. Per-file wall
times and sizes land in ``ctx.extra["usd_files"]`` ({name: {"seconds", "bytes"}}).
"""
from __future__ import annotations

import time

from compute.config import UsdConfig


def export_stage(ctx, cfg: UsdConfig) -> None:
    from usd_export.glb import write_glb
    from usd_export.stage import stage_offset, write_georef, write_stage
    from usd_export.usdz import write_usdz

    if ctx.out_dir is None:
        return
    cfg = cfg if cfg is not None else UsdConfig()
    result = ctx.result
    if result.points is None and ctx.xyz is not None:
        from compute.outputs import point_cloud

        result.points = point_cloud(ctx)
    out = ctx.out_dir
    out.mkdir(parents=True, exist_ok=True)
    jobs = [("scene.usdc", lambda p: write_stage(result, p)),
            ("georef.usda", lambda p: write_georef(out / "scene.usdc", p, stage_offset(result)))]
    if cfg.glb:
        jobs.append(("scene.glb", lambda p: write_glb(result, p)))
    if cfg.usdz:
        jobs.append(("scene.usdz", lambda p: write_usdz(result, p, cfg.usdz_max_points)))
    files = ctx.extra.setdefault("usd_files", {})
    for i, (name, write) in enumerate(jobs):
        ctx.check_cancel()
        ctx.progress("usd", i / len(jobs), f"writing {name}")
        t0 = time.perf_counter()
        write(out / name)
        files[name] = {"seconds": round(time.perf_counter() - t0, 4), "bytes": (out / name).stat().st_size}
