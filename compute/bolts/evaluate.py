"""Held-out evaluation of the bolt stage and the seeds it reserves.

``EVAL_SEEDS`` are the simulator seeds used for evaluation (every seed below 1000 is
reserved too); ``rocksupport train-bolts`` refuses them. ``python -m
compute.bolts.evaluate DIR ...`` runs, on each simulator output folder (``rocksupport
simulate``: scan.ply, labels.ply, gt.json), the pipeline up to the bolt stage with the
network and the geometric baseline, prints the candidate recall and both methods' scores
per scan (with the point IoU also over the found bolts alone, ``bolt_points_found``), then
their counts pooled over all the scans (``totals``).
"""
from __future__ import annotations

EVAL_SEEDS = tuple(range(0, 1000))  # 101, 201-203, 301, ... : everything below 1000


def is_eval_seed(seed: int) -> bool:
    return 0 <= int(seed) < 1000


def roi_recall(gt_bolts, raw_xyz_local, raw_class, raw_bolt, centres, radius: float,
               min_raw_points: int = 20, min_cover: float = 0.9) -> dict:
    """Candidate recall: share of GT bolts with >= ``min_raw_points`` raw bar points whose
    raw bar points lie at least ``min_cover`` inside the ROIs (spheres of ``radius`` around
    ``centres``). raw_* (R, ...) in the detector's local frame."""
    import numpy as np
    from scipy.spatial import cKDTree

    from compute.model import CLASS_ID

    bar = np.flatnonzero(raw_class == CLASS_ID["bolt"])
    if len(centres):
        d, _ = cKDTree(centres).query(raw_xyz_local[bar], k=1)
        inside = d <= radius
    else:
        inside = np.zeros(len(bar), bool)
    tot = hit = 0
    missed = []
    for g in gt_bolts:
        if g.raw_point_count < min_raw_points:
            continue
        m = raw_bolt[bar] == g.id
        if not m.any():
            continue
        tot += 1
        if inside[m].mean() >= min_cover:
            hit += 1
        else:
            missed.append(int(g.id))
    return {"bolts": tot, "recalled": hit, "recall": hit / tot if tot else None,
            "bar_point_coverage": float(inside.mean()) if len(bar) else None, "missed_gt_ids": missed}


def processed_bolt_ids(nearest, raw_xyz, raw_class, raw_bolt, xyz):
    """GT bolt id (N,) of each processed point xyz (N, 3): that of its nearest raw point
    (``nearest`` (N,), ``score.nearest_raw``); a bar point whose nearest raw point has no
    id (the simulator's mixed pixels keep the class, not the id) takes that of the nearest
    raw bar point with one. -1: no bolt."""
    import numpy as np
    from scipy.spatial import cKDTree

    from compute.model import CLASS_ID

    ids = np.asarray(raw_bolt)[nearest]
    unk = (np.asarray(raw_class)[nearest] == CLASS_ID["bolt"]) & (ids < 0)
    ok = (raw_class == CLASS_ID["bolt"]) & (raw_bolt >= 0)
    if unk.any() and ok.any():
        ids[unk] = raw_bolt[ok][cKDTree(raw_xyz[ok]).query(xyz[unk], k=1)[1]]
    return ids


def found_only(pred_bolt_id, gt_class, gt_bolt_id, matches: list[dict]):
    """(pred (N,), classes (N,)) for ``score.score_bolt_points`` restricted to the matched
    bolts (``score_bolts``' matches: gt_id, id): predicted bolt points of unmatched
    detections and GT bolt points of missed bolts count as rock. Its IoU measures how
    well the found bolts are segmented; the full IoU also counts every missed bolt."""
    import numpy as np

    from compute.model import CLASS_ID

    pred = np.where(np.isin(pred_bolt_id, [m["id"] for m in matches]), pred_bolt_id, -1)
    cls = np.asarray(gt_class).copy()
    cls[(cls == CLASS_ID["bolt"]) & ~np.isin(gt_bolt_id, [m["gt_id"] for m in matches])] = CLASS_ID["rock"]
    return pred, cls


def method_config(bolts_cfg, method: str):
    """BoltsConfig for a method name: ``dgcnn``, ``geometric``, or ``dgcnn@K``, the network
    with ``sampling_seed`` K (another random draw of every ROI's samples)."""
    import dataclasses

    from compute.errors import InputError

    name, at, seed = method.partition("@")
    if name not in ("dgcnn", "geometric") or (at and (name != "dgcnn" or not seed.isdigit())):
        raise InputError(f"--methods: {method!r} is not dgcnn, geometric or dgcnn@SEED")
    return dataclasses.replace(bolts_cfg, method=name, **({"sampling_seed": int(seed)} if at else {}))


def evaluate_scan(gt_dir, methods=("dgcnn", "geometric"), config=None) -> dict:
    """Pipeline up to features on GT_DIR/scan.ply once, then the bolt stage per method
    (``method_config``), scored against the simulator's ground truth like ``rocksupport
    score``."""
    import dataclasses
    import time
    from pathlib import Path

    import numpy as np

    from compute.bolts.bench import prepare
    from compute.bolts.stage import bolts_stage, candidates_and_rois
    from compute.config import PipelineConfig
    from compute.score import (ScoreConfig, _drive_length, _raw_index, load_ground_truth, mixed_at,
                               nearest_raw, score_bolt_points, score_bolts)

    gt_dir = Path(gt_dir)
    cfg = config or PipelineConfig()
    gt, raw_xyz, labels = load_ground_truth(gt_dir, with_mixed=True)  # labels.ply read once, before any work
    if raw_xyz is None or "bolt_id" not in labels:
        from compute.errors import InputError

        raise InputError(f"{gt_dir}: needs scan.ply and labels.ply with a 'bolt_id' property")
    raw_cls, raw_bolt = labels["class_id"], labels["bolt_id"]
    t0 = time.perf_counter()
    ctx, points = prepare(gt_dir / "scan.ply", cfg)
    out = {"scan": str(gt_dir), "prepare_s": round(time.perf_counter() - t0, 1), "points": points}
    cidx, rois = candidates_and_rois(ctx.xyz, np.asarray(ctx.curvature), ctx.clean_xyz, cfg.bolts,
                                     np.asarray(ctx.linearity), ctx.outlier_xyz)
    out["candidates"] = {"points": int(len(cidx)), "rois": len(rois), "pool_points": int(len(rois.pool_idx)),
                         **roi_recall(gt.bolts, raw_xyz - ctx.offset, raw_cls, raw_bolt, rois.centres,
                                      cfg.bolts.roi_radius_m)}
    raw = _raw_index(raw_xyz, raw_cls)
    pxyz = ctx.to_input_frame(ctx.xyz)
    idx = nearest_raw(raw[0], pxyz)  # one query for every per-point label below
    gt_cls = raw[1][idx]
    gt_bolt = processed_bolt_ids(idx, raw_xyz, raw_cls, raw_bolt, pxyz)
    mixed = mixed_at(labels, idx)
    scfg = ScoreConfig()
    for m in methods:
        ctx.result.bolts, ctx.bolt_id, ctx.result.messages = None, None, []
        t0, c0 = time.perf_counter(), time.process_time()
        bolts_stage(ctx, method_config(cfg.bolts, m))
        res = {"seconds": round(time.perf_counter() - t0, 2), "cpu_seconds": round(time.process_time() - c0, 2),
               "timings": ctx.extra.get("bolts_timings_s")}
        s = score_bolts(gt.bolts, ctx.result.bolts, scfg, raw, _drive_length(gt))
        matches = s.pop("matches", [])
        res["bolts"] = s
        res["bolt_points"] = score_bolt_points(ctx.bolt_id, gt_cls, mixed)
        res["bolt_points_found"] = score_bolt_points(*found_only(ctx.bolt_id, gt_cls, gt_bolt, matches), mixed)
        out[m] = res
    return out


def totals(results: list[dict], methods=("dgcnn", "geometric")) -> dict:
    """Pooled bolt counts over ``evaluate_scan`` results: per method TP / FP / FN of the bolts
    with >= 20 raw points, precision, recall; and the candidate recall."""
    out = {}
    for m in methods:
        tp = fp = fn = 0
        for r in results:
            if m in r:
                w = r[m]["bolts"]["min_20_points"]
                tp, fp, fn = tp + w["tp"], fp + w["fp"], fn + w["fn"]
        if tp + fp + fn:
            out[m] = {"tp": tp, "fp": fp, "fn": fn, "precision": tp / (tp + fp) if tp + fp else None,
                      "recall": tp / (tp + fn) if tp + fn else None}
    hit = sum(r["candidates"]["recalled"] for r in results)
    tot = sum(r["candidates"]["bolts"] for r in results)
    out["candidates"] = {"recalled": hit, "bolts": tot, "recall": hit / tot if tot else None}
    return out


def main(argv=None) -> int:
    import argparse
    import json

    from compute.atomic import atomic_write_text

    p = argparse.ArgumentParser(prog="python -m compute.bolts.evaluate", description=__doc__)
    p.add_argument("gt_dirs", nargs="+", help="simulator output folders (scan.ply, labels.ply, gt.json)")
    p.add_argument("--methods", default="dgcnn,geometric",
                   help="comma-separated: dgcnn, geometric, dgcnn@SEED (the network with another "
                        "sampling seed: the spread of one random draw per ROI); default %(default)s")
    p.add_argument("--json", default=None, help="write the per-scan results and the totals to this file")
    p.add_argument("--config", default=None,
                   help="options JSON {stage: {option: value}} as for `rocksupport run`, e.g. {\"bolts\": "
                        "{\"weights\": \"new.pt\", \"verifier_weights\": \"new.json\"}} to evaluate "
                        "another segmenter and its verifier")
    a = p.parse_args(argv)
    from compute.bolts.stage import check_models
    from compute.errors import InputError
    from compute.pipeline_cli import read_config

    methods = tuple(m.strip() for m in a.methods.split(","))
    try:
        cfg = read_config(a.config)
        for m in methods:
            check_models(method_config(cfg.bolts, m))
    except InputError as e:
        p.error(str(e))
    allres = []
    for d in a.gt_dirs:
        r = evaluate_scan(d, methods, cfg)
        allres.append(r)
        print(json.dumps(r, indent=1, default=str), flush=True)
    tot = totals(allres, methods)
    for m, t in tot.items():
        if m == "candidates":
            print(f"all scans, candidate recall {t['recalled']}/{t['bolts']}")
        else:
            print(f"all scans, {m}: TP {t['tp']} / FP {t['fp']} / FN {t['fn']}, precision "
                  f"{t['precision']:.3f}, recall {t['recall']:.3f}")
    if a.json:
        atomic_write_text(a.json, json.dumps({"scans": allres, "totals": tot}, indent=1, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
