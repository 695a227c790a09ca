"""Bolt-stage timing for ``make bench``: the network and the geometric baseline on the
same prepared scan, side by side.

``bench_bolts(scan)`` runs the pipeline up to the features stage once (the bolt stage's
inputs: processed cloud, curvature, full-resolution cleaned cloud), then the bolt stage
with each method and returns plain numbers (seconds, per-step timings, ROI and bolt
counts). The network's weights are loaded before the clock starts, as in a warm worker;
that one-off cost is reported separately.
"""
from __future__ import annotations

import dataclasses
import time
from pathlib import Path


def bench_prepared(xyz, curvature, full_xyz, methods=("dgcnn", "geometric"), cfg=None, repeat: int = 1,
                   linearity=None, removed_xyz=None) -> dict:
    """Bolt-stage seconds per method on prepared local-frame arrays:
    xyz (N, 3) processed cloud, curvature (N,), full_xyz (M, 3) cleaned full resolution,
    linearity (N,) (the default prefilter needs it), removed_xyz (O, 3) or None: the points
    outlier removal dropped.
    -> {method: {"seconds", "timings", "rois", "bolts"}, "model_load_s": float}."""
    import numpy as np

    from compute.bolts.stage import detect
    from compute.config import BoltsConfig

    base = cfg or BoltsConfig()
    out = {}
    if "dgcnn" in methods:
        from compute.bolts.infer import DEFAULT_WEIGHTS, cached_model

        t0 = time.perf_counter()
        cached_model(str(base.weights or DEFAULT_WEIGHTS))
        out["model_load_s"] = round(time.perf_counter() - t0, 3)
    for m in methods:
        c = dataclasses.replace(base, method=m)
        best = None
        for _ in range(max(1, repeat)):
            t0 = time.perf_counter()
            t1 = time.process_time()
            det = detect(xyz, np.asarray(curvature), full_xyz, c, linearity=linearity, removed_xyz=removed_xyz)
            cpu = time.process_time() - t1
            dt = time.perf_counter() - t0
            if best is None or dt < best[0]:
                best = (dt, det, cpu)
        dt, det, cpu = best
        out[m] = {"seconds": round(dt, 3), "cpu_seconds": round(cpu, 3), "timings": {k: round(v, 3) for k, v in det.timings.items()},
                  "rois": len(det.rois), "candidate_points": int(len(det.candidate_idx)),
                  "bolts": len(det.bolts)}
    return out


def bench_bolts(scan: str | Path, methods=("dgcnn", "geometric"), config=None, repeat: int = 1) -> dict:
    """Run the pipeline on ``scan`` up to features, then time the bolt stage per method
    (see ``bench_prepared``); adds the raw/processed/full-resolution point counts."""
    import numpy as np
    import torch

    torch.set_num_threads(2)
    ctx, points = prepare(scan, config)
    res = bench_prepared(ctx.xyz, ctx.curvature, ctx.clean_xyz if ctx.clean_xyz is not None else ctx.xyz,
                         methods, cfg=getattr(config, "bolts", None), repeat=repeat,
                         linearity=None if ctx.linearity is None else np.asarray(ctx.linearity),
                         removed_xyz=ctx.outlier_xyz)
    res["points"] = points
    return res


def prepare(scan: str | Path, config=None):
    """The bolt stage's inputs: the pipeline on ``scan`` up to features -> (Context, point
    counts {raw, processed, full_resolution}). Shared with ``compute.bolts.evaluate``."""
    from compute.pipeline import run_pipeline

    _, ctx = run_pipeline(scan, None, config, stop_after="features")
    points = {"raw": int(ctx.result.input.points_raw), "processed": int(len(ctx.xyz)),
              "full_resolution": int(len(ctx.clean_xyz)) if ctx.clean_xyz is not None else None}
    return ctx, points


if __name__ == "__main__":  # python -m compute.bolts.bench SCAN
    import json
    import sys

    print(json.dumps(bench_bolts(sys.argv[1]), indent=2))
