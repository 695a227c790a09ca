"""Labelled ROIs from simulated scans, for training and validating the bolt segmenter.

``scan_rois(seed)`` simulates a drive, runs the pipeline's own preprocessing and feature
stages on it (so candidates and ROIs are exactly what inference sees), cuts the ROIs and
labels every ROI point with the simulator's class (1 = bar, 0 = anything else, plate and
nut kept apart so the loss can treat them as negatives and the IoU can ignore them).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from compute.bolts.roi import RoiSet


@dataclass
class ScanRois:
    seed: int
    rois: RoiSet
    pool_class: np.ndarray  # (U,) simulator class id per pool point
    pool_gt_bolt: np.ndarray  # (U,) simulator bolt id per pool point (-1 none)
    gt_bolts: list  # compute.model.GTBolt, local frame
    n_raw: int
    xyz: np.ndarray  # processed cloud (local)
    curvature: np.ndarray
    linearity: np.ndarray
    clean_xyz: np.ndarray  # full resolution (local)
    clean_class: np.ndarray
    clean_bolt: np.ndarray


def training_sim_config(seed: int, kind: str = "train", shotcrete_round_m: float | None = None):
    """Simulator config for a training/validation seed: a short drive scanned at the
    density of the paper-sized preset (angular step varied per seed), distractors on.
    ``shotcrete_round_m``: the liner's rounding (m; None: the simulator's default)."""
    from compute.synthetic import SimConfig

    liner = {} if shotcrete_round_m is None else {"shotcrete_round_m": float(shotcrete_round_m)}
    if kind == "paper":
        return SimConfig.paper(seed, **liner)
    rng = np.random.default_rng(seed)
    step = float(rng.uniform(0.1, 0.16))
    return SimConfig.small(seed, angular_step_deg=step, distractors=True, **liner)


def liner_m(value) -> float:
    """The liner rounding (m) of a ``--shotcrete-round`` value (None: the simulator's
    default), checked against the simulator's range (0..0.5 m) before any scan is made."""
    from compute.errors import InputError
    from compute.synthetic import SimConfig

    m = SimConfig.shotcrete_round_m if value is None else float(value)
    if not 0.0 <= m <= 0.5:
        raise InputError(f"--shotcrete-round={m}: expected 0..0.5 m")
    return m


def liner_tag(shotcrete_round_m: float | None) -> str:
    """'' for the simulator's default liner, else '_round{M}' (cache file names)."""
    from compute.synthetic import SimConfig

    if shotcrete_round_m is None or float(shotcrete_round_m) == SimConfig.shotcrete_round_m:
        return ""
    return f"_round{float(shotcrete_round_m):g}"


def prepare_scan(xyz_input: np.ndarray, labels: dict, gt, pipeline_cfg=None):
    """Run read-equivalent + preprocess + features on simulator output; returns the
    Context (local frame) and per-clean-point class / bolt id."""
    from scipy.spatial import cKDTree

    from compute.config import PipelineConfig
    from compute.features import features_stage
    from compute.io import local_origin
    from compute.model import InputInfo, Result
    from compute.pipeline import Context
    from compute.preprocess import floor_stage, outlier_stage, spacing_stage, voxel_stage

    cfg = pipeline_cfg or PipelineConfig()
    ctx = Context(scan_path="<simulated>", out_dir=None, progress=lambda *a: None, cancel=lambda: False)
    ctx.result = Result(input=InputInfo(path="<simulated>", points_raw=len(xyz_input)))
    ctx.offset = local_origin(xyz_input, cfg.read.origin_round_m)
    raw = np.asarray(xyz_input, dtype=np.float64) - ctx.offset
    ctx.raw_xyz = raw
    outlier_stage(ctx, cfg.outliers)
    voxel_stage(ctx, cfg.voxel)
    floor_stage(ctx, cfg.floor)
    spacing_stage(ctx, cfg.spacing)
    features_stage(ctx, cfg.features)
    _, j = cKDTree(raw).query(ctx.clean_xyz, k=1, workers=-1)
    cls = np.asarray(labels["class_id"])[j].astype(np.int32)
    bid = np.asarray(labels["bolt_id"])[j].astype(np.int32)
    return ctx, cls, bid


def prepared_scan(seed: int, kind: str = "train", cache=None, sim=None,
                  shotcrete_round_m: float | None = None) -> dict:
    """Simulate seed (or use ``sim``) and preprocess it: the bolt stage's inputs plus the
    labels -> dict of arrays (local frame) and ``gt_bolts`` (GTBolt list, local frame).
    With ``cache`` (a folder) the arrays are kept in CACHE/{kind}_{seed}[_round{M}]_prepared_v4.npz,
    so that ROIs can be cut again (another candidate filter) without simulating again.
    ``shotcrete_round_m``: the simulated liner (``training_sim_config``)."""
    import dataclasses
    import json
    from pathlib import Path

    from compute.model import GTBolt

    # v2: scans of the simulator whose step walls give no returns (4612c34); v3: with the
    # points outlier removal dropped (``outlier_xyz``, for bolts.bar_count_removed); v4: the
    # liner in the name (``liner_tag``; the simulator's default rounds its edges since 2026-12-18)
    f = None if cache is None else Path(cache) / f"{kind}_{seed}{liner_tag(shotcrete_round_m)}_prepared_v4.npz"
    if f is not None and f.is_file() and sim is None:
        z = np.load(f, allow_pickle=False)
        d = {k: z[k] for k in z.files if k != "gt_json"}
        d["gt_bolts"] = [GTBolt(**g) for g in json.loads(str(z["gt_json"]))]
        return d
    if sim is None:
        from compute.synthetic import simulate

        sim = simulate(training_sim_config(seed, kind, shotcrete_round_m))
    ctx, cls, bid = prepare_scan(sim.xyz, sim.labels, sim.gt)
    off = ctx.offset
    gts = [dataclasses.replace(g, head=list(np.asarray(g.head) - off), collar=list(np.asarray(g.collar) - off),
                               tip=list(np.asarray(g.tip) - off)) for g in sim.gt.bolts]
    d = {"xyz": ctx.xyz, "curvature": np.asarray(ctx.curvature), "linearity": np.asarray(ctx.linearity),
         "clean_xyz": ctx.clean_xyz, "clean_class": cls, "clean_bolt": bid, "n_raw": np.array([len(sim.xyz)]),
         "outlier_xyz": ctx.outlier_xyz}
    if f is not None:
        from compute.atomic import atomic_path

        f.parent.mkdir(parents=True, exist_ok=True)
        gj = json.dumps([{k: (np.asarray(v).tolist() if isinstance(v, (np.ndarray, tuple)) else v)
                          for k, v in dataclasses.asdict(g).items()} for g in gts])
        with atomic_path(f) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, gt_json=np.array(gj), **d)
    d["gt_bolts"] = gts
    return d


def scan_rois(seed: int, bolts_cfg, kind: str = "train", sim=None, cache=None,
              shotcrete_round_m: float | None = None) -> ScanRois:
    """Simulate seed (or use ``sim``), preprocess (cached in ``cache``, see
    ``prepared_scan``), cut and label the ROIs with the candidate filter of ``bolts_cfg``."""
    from compute.bolts.stage import candidates_and_rois

    d = prepared_scan(seed, kind, cache, sim, shotcrete_round_m)
    cls, bid = d["clean_class"], d["clean_bolt"]
    _, rois = candidates_and_rois(d["xyz"], d["curvature"], d["clean_xyz"], bolts_cfg, d["linearity"],
                                  d["outlier_xyz"])
    return ScanRois(seed, rois, cls[rois.pool_idx], bid[rois.pool_idx], d["gt_bolts"], int(d["n_raw"][0]),
                    d["xyz"], d["curvature"], d["linearity"], d["clean_xyz"], cls, bid)


def candidate_recall(s: ScanRois, min_raw_points: int = 20, min_cover: float = 0.9) -> dict:
    """Share of GT bolts (>= ``min_raw_points`` raw bar points) whose full-resolution bar
    points lie at least ``min_cover`` inside the ROIs; also the bar-point coverage."""
    from compute.model import CLASS_ID

    in_roi = np.zeros(len(s.clean_xyz), bool)
    in_roi[s.rois.pool_idx] = True
    bar = s.clean_class == CLASS_ID["bolt"]
    hit = tot = 0
    for g in s.gt_bolts:
        if g.raw_point_count < min_raw_points:
            continue
        m = bar & (s.clean_bolt == g.id)
        if not m.any():
            continue
        tot += 1
        hit += in_roi[m].mean() >= min_cover
    return {"bolts": tot, "recalled": int(hit), "recall": hit / tot if tot else None,
            "bar_point_coverage": float(in_roi[bar].mean()) if bar.any() else None,
            "rois": len(s.rois), "pool_points": int(len(s.rois.pool_idx))}
