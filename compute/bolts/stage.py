"""The bolts pipeline stage: candidates (bar-piece prefilter) -> ROIs -> segmentation -> bolt geometry.

``detect(...)`` is the pure function (local frame arrays in, ``Detection`` out) shared by
the stage, the training/validation code and the benchmark; ``bolts_stage(ctx, cfg)``
adapts it to the pipeline ``Context``.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from compute.bolts.candidates import candidate_components, label_groups, roi_centres
from compute.bolts.geometry import BoltGeom, bolt_geometry, head_cap_points, instances
from compute.bolts.roi import RoiSet, cut_rois
from compute.bolts.verify import DEFAULT_VERIFIER, FEATURES, detection_features, load_verifier


@dataclass
class Detection:
    bolts: list[BoltGeom]  # local frame
    scores: list[float]
    pool_bolt_id: np.ndarray  # (U,) instance per ROI pool point, -1 none
    pool_prob: np.ndarray  # (U,)
    rois: RoiSet
    candidate_idx: np.ndarray  # (K,) processed-cloud indices of candidate points
    timings: dict[str, float] = field(default_factory=dict)
    features: np.ndarray | None = None  # (B, F) ``verify.FEATURES`` per bolt (network method; else None)
    confidences: list[float | None] = field(default_factory=list)  # verifier's probability per bolt; None: verifier off


def candidates_and_rois(xyz, curvature, full_xyz, cfg, linearity=None, removed_xyz=None) -> tuple[np.ndarray, RoiSet]:
    """Candidate points of the processed cloud and the ROIs cut around them from full_xyz
    (removed_xyz: the full-resolution points outlier removal dropped, for the prefilter's
    counts; ``prefilter.bar_pieces``).

    With ``cfg.prefilter`` (default) one ROI per bar-like piece of linear points
    (``compute.bolts.prefilter``; needs ``linearity``) and, with ``cfg.protrusion``
    (on by default), one per group of points standing clear of the surface around them
    (``compute.bolts.protrusion``); otherwise the paper's path: ROIs
    covering every high-curvature (and, with ``linearity_percentile``, high-linearity)
    component."""
    from_protrusion = None
    if cfg.prefilter:
        from compute.bolts.prefilter import bar_pieces
        from compute.errors import InputError

        if linearity is None:
            raise InputError("bolts.prefilter: needs the processed cloud's linearity (features stage)")
        pc = bar_pieces(xyz, np.asarray(linearity), full_xyz, cfg, removed_xyz=removed_xyz)
        idx = pc.idx[pc.keep[pc.comp]]
        centres = pc.centre[pc.keep]
        if cfg.protrusion:
            from compute.bolts.protrusion import protrusion_centres

            more = protrusion_centres(xyz, curvature, np.asarray(linearity), cfg, covered=centres)
            from_protrusion = np.arange(len(centres) + len(more)) >= len(centres)
            centres = np.concatenate([centres, more])
    else:
        idx, comp = candidate_components(xyz, curvature, cfg.curvature_percentile,
                                         cfg.candidate_link_m, cfg.min_component_points,
                                         linearity, cfg.linearity_percentile)
        centres = roi_centres(xyz, idx, comp, cfg.roi_spacing_m)
    rois = cut_rois(full_xyz, centres, cfg.roi_radius_m, cfg.roi_feature_radius_m)
    rois.from_protrusion = from_protrusion
    return idx, rois


def check_models(cfg, load: bool = True) -> None:
    """Load the segmenter and (when on) the verifier that ``cfg`` names, so that a missing
    or unusable file is an InputError before a tool prepares its scans, not after;
    ``load=False`` only checks that the files exist (no torch import: the pipeline's
    check before its first stage)."""
    from compute.bolts.infer import DEFAULT_WEIGHTS, cached_model, require_weights
    from compute.bolts.verify import require_verifier

    if cfg.method == "dgcnn":
        (cached_model if load else require_weights)(str(cfg.weights or DEFAULT_WEIGHTS))
        if cfg.verifier:
            (load_verifier if load else require_verifier)(str(cfg.verifier_weights or DEFAULT_VERIFIER))


def segment(rois: RoiSet, cfg) -> np.ndarray:
    """Bolt probability (U,) per ROI pool point with the configured method."""
    if len(rois.pool_idx) == 0:
        return np.zeros(0)
    if cfg.method == "geometric":
        from compute.bolts.geometric import predict_pool as geo

        return geo(rois)
    from compute.bolts.infer import DEFAULT_WEIGHTS, cached_model, predict_pool

    model, meta = cached_model(str(cfg.weights or DEFAULT_WEIGHTS))
    return predict_pool(model, rois, int(meta.get("n_points", 512)), float(meta.get("sample_voxel_m", 0.01)),
                        seed=cfg.sampling_seed, draws=cfg.inference_draws, redraw_min_prob=cfg.redraw_min_prob)


def _valid(g: BoltGeom, cfg) -> bool:
    return (cfg.min_exposed_m <= g.exposed_length_m <= cfg.max_exposed_m
            and g.radial_rms_m <= cfg.max_radial_rms_m
            and not g.radius_m < cfg.bar_min_radius_m)  # nan (too few points to fit): not tested


def bar_piece_points(rois: RoiSet) -> np.ndarray | None:
    """(U,) bool: the pool points inside a bar-piece ROI; None when no ROI came from the
    protrusion candidates (then every one is a bar-piece ROI)."""
    fp = rois.from_protrusion
    if fp is None or not fp.any():
        return None
    seen = np.zeros(len(rois.pool_idx), dtype=bool)
    for r in np.flatnonzero(~fp):
        seen[rois.members[r]] = True
    return seen


def removed_near(groups: list[np.ndarray], removed_xyz: np.ndarray | None, radius: float) -> np.ndarray:
    """(G,) int64: per group of points (K_g, 3), how many of the points outlier removal
    dropped, removed_xyz (O, 3), lie within radius (m) of any of its points (0 without any)."""
    out = np.zeros(len(groups), np.int64)
    if not groups or removed_xyz is None or len(removed_xyz) == 0 or radius <= 0:
        return out
    from compute.bolts.roi import _near_cells_mask

    near = removed_xyz[_near_cells_mask(removed_xyz, np.concatenate(groups), radius)]
    if len(near) == 0:
        return out
    tree = cKDTree(near)
    for i, g in enumerate(groups):
        hits = tree.query_ball_point(g, radius)
        out[i] = len(set().union(*hits)) if len(hits) else 0
    return out


def detect(xyz: np.ndarray, curvature: np.ndarray, full_xyz: np.ndarray, cfg,
           progress=None, linearity=None, removed_xyz=None) -> Detection:
    """Bolts in a processed cloud xyz (N, 3) with curvature (N,) and linearity (N,) (needed
    by the default prefilter, and by ``cfg.linearity_percentile``), ROIs cut from the
    full-resolution cloud full_xyz (M, 3); removed_xyz (O, 3) or None: the full-resolution
    points that outlier removal dropped (``candidates_and_rois``); all local frame, metres."""
    tm = {}
    t0 = time.perf_counter()
    cidx, rois = candidates_and_rois(xyz, curvature, full_xyz, cfg, linearity, removed_xyz)
    tm["candidates_rois"] = time.perf_counter() - t0
    if progress:
        progress(0.2, f"{len(rois)} ROIs from {len(cidx)} candidate points")
    t0 = time.perf_counter()
    prob = segment(rois, cfg)
    tm["segment"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    is_bolt = prob > cfg.threshold
    pool_id = np.full(len(prob), -1, dtype=np.int32)
    bolts, scores, confidences = [], [], []
    features = np.zeros((0, len(FEATURES))) if cfg.method == "dgcnn" else None
    if is_bolt.any():
        bidx = np.flatnonzero(is_bolt)
        lab = instances(rois.pool_xyz[bidx], cfg.instance_link_m)
        groups = [bidx[g] for g in label_groups(lab)]
        size = np.array([len(g) for g in groups])
        if cfg.removed_count_m > 0:  # off by default: no per-group copies on the hot path
            small = np.flatnonzero((size < cfg.min_bolt_points) & (size >= 3))  # a line needs 3 points of its own
            size[small] += removed_near([rois.pool_xyz[groups[i]] for i in small], removed_xyz, cfg.removed_count_m)
        groups = [(m, float(prob[m].mean())) for m, k in zip(groups, size) if k >= cfg.min_bolt_points]
        seen = bar_piece_points(rois)
        verify = cfg.verifier and cfg.method == "dgcnn"
        if not verify:  # a group seen only in protrusion ROIs (more rock steps and knobs there) needs the higher score
            groups = [(m, sc) for m, sc in groups
                      if sc >= (cfg.min_bolt_score if seen is None or seen[m].any() else cfg.protrusion_min_bolt_score)]
        rock, tree = rock_near(xyz, [rois.pool_xyz[m] for m, _ in groups], cfg.roof_normal_scale_m)
        kept = []
        for members, score in groups:
            g = bolt_geometry(rois.pool_xyz[members], rock, tree, surface_scale=cfg.roof_normal_scale_m,
                              collar_max_depth_m=cfg.collar_max_depth_m)
            cap = head_cap_points(g, rock, tree) if g is not None and _valid(g, cfg) else None
            if cap is not None and cap <= cfg.head_cap_max_points:
                kept.append((members, score, g, cap))
        if cfg.method == "dgcnn":
            features = detection_features([k[2] for k in kept], [prob[k[0]] for k in kept],
                                          [seen is not None and not seen[k[0]].any() for k in kept],
                                          [k[3] for k in kept], rois.pool_xyz)
        conf = [None] * len(kept)
        if verify:
            p = load_verifier(str(cfg.verifier_weights or DEFAULT_VERIFIER)).prob(features)
            ok = p >= cfg.min_verifier_prob
            kept = [k for k, o in zip(kept, ok) if o]
            features, conf = features[ok], [float(v) for v in p[ok]]
        for (members, score, g, _), c in zip(kept, conf):
            pool_id[members] = len(bolts)
            bolts.append(g)
            scores.append(score)
            confidences.append(c)
    tm["geometry"] = time.perf_counter() - t0
    return Detection(bolts, scores, pool_id, prob, rois, cidx, tm, features, confidences)


def rock_near(xyz: np.ndarray, bars: list[np.ndarray], scale: float) -> tuple[np.ndarray, cKDTree]:
    """The processed points (N, 3) that ``bolt_geometry`` can reach from any of the bars
    (each (P, 3): its line centre lies among its points, so within the bar's own radius of
    its centroid, plus ``scale``) and a KD-tree over them -> (points (K, 3) in their order
    in xyz, tree). Same geometry as with the whole cloud (it sorts its neighbours), without
    a tree over millions of points."""
    from compute.bolts.roi import _near_cells_mask

    if not bars:
        sub = xyz[:0]
        return sub, cKDTree(sub.reshape(0, 3))
    cen = np.array([b.mean(0) for b in bars])
    reach = np.array([np.linalg.norm(b - c, axis=1).max() for b, c in zip(bars, cen)]) + scale + 1e-6
    sub = xyz[_near_cells_mask(xyz, cen, reach, cell=0.1)]
    return sub, cKDTree(sub)


def processed_labels_reference(xyz: np.ndarray, det: Detection, reach_m: float) -> np.ndarray:
    """Plain ``processed_labels``: every processed point queried against the bolt points."""
    out = np.full(len(xyz), -1, dtype=np.int32)
    if not det.bolts:
        return out
    d, _ = cKDTree(det.rois.pool_xyz[det.pool_bolt_id >= 0]).query(xyz, k=1, distance_upper_bound=reach_m)
    cand = np.flatnonzero(np.isfinite(d))
    _, j = cKDTree(det.rois.pool_xyz).query(xyz[cand], k=1)
    out[cand] = det.pool_bolt_id[j]
    return out


def processed_labels(xyz: np.ndarray, det: Detection, reach_m: float) -> np.ndarray:
    """Carry pool instance ids to the processed cloud: a processed point within ``reach_m``
    of a bolt pool point takes the id of its nearest pool point -> (N,) int32, -1 none.
    Only the processed points in grid cells near a bolt point are queried (same result as
    ``processed_labels_reference``)."""
    from compute.bolts.roi import _near_cells_mask

    out = np.full(len(xyz), -1, dtype=np.int32)
    if not det.bolts:
        return out
    bolt_pts = det.rois.pool_xyz[det.pool_bolt_id >= 0]
    near = np.flatnonzero(_near_cells_mask(xyz, bolt_pts, reach_m, cell=0.05))
    d, _ = cKDTree(bolt_pts).query(xyz[near], k=1, distance_upper_bound=reach_m)
    cand = near[np.isfinite(d)]
    _, j = cKDTree(det.rois.pool_xyz).query(xyz[cand], k=1)
    out[cand] = det.pool_bolt_id[j]
    return out


def bolts_stage(ctx, cfg) -> None:
    """Fill ctx.bolt_id (N,) and ctx.result.bolts (input frame)."""
    from compute.errors import InputError
    from compute.model import Bolt
    from compute.orientation import line_trend_plunge

    if ctx.xyz is None or ctx.curvature is None:
        raise InputError("bolts: needs the processed cloud and its curvature (features stage)")
    full = ctx.clean_xyz if ctx.clean_xyz is not None else ctx.xyz
    lin = None if ctx.linearity is None else np.asarray(ctx.linearity)
    det = detect(ctx.xyz, np.asarray(ctx.curvature), full, cfg,
                 progress=lambda f, m: ctx.progress("bolts", f, m), linearity=lin, removed_xyz=ctx.outlier_xyz)
    ctx.check_cancel()
    ctx.bolt_id = processed_labels(ctx.xyz, det, cfg.label_reach_m)
    out = []
    for i, (g, s, c) in enumerate(zip(det.bolts, det.scores, det.confidences)):
        tr, pl = line_trend_plunge(g.axis)
        out.append(Bolt(
            id=i, centroid=ctx.to_input_frame(g.centroid).tolist(), head=ctx.to_input_frame(g.head).tolist(),
            collar=ctx.to_input_frame(g.collar).tolist(), axis=[float(v) for v in g.axis],
            exposed_length_m=float(g.exposed_length_m), roof_deviation_deg=g.roof_deviation_deg,
            trend_deg=float(tr), plunge_deg=float(pl), point_count=int(g.point_count), score=float(s),
            confidence=c,
        ))
    ctx.result.bolts = out
    ctx.extra["bolts_timings_s"] = {k: round(v, 4) for k, v in det.timings.items()}
    if not out:
        ctx.result.messages.append("bolts: no rock bolts found")
