"""``rocksupport score GT_DIR OUT``: score a result folder against simulator ground truth.

``score(gt, result, gt_points, gt_labels, points)`` is a pure function returning a plain
dict (the content of ``score.json``); the CLI loads the folders, prints a table and writes
the JSON atomically. Every matching rule (thresholds, one-to-one assignment, which ground
truth counts where) is described in docs/results.md, "Scoring"; ``ScoreConfig`` holds the
thresholds. All geometry is in the input frame (float64).
"""
from __future__ import annotations

import argparse
import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from compute.errors import InputError

_UNMATCHED = 1e9  # assignment cost of a pair outside the matching threshold


@dataclass
class ScoreConfig:
    set_max_angle_deg: float = 20.0  # set match: axial angle between set normals
    dd_min_dip_deg: float = 5.0  # below this GT dip the dip direction is not scored
    plane_min_area_m2: float = 0.5  # GT faces counted for plane recovery (area >)
    plane_min_scan_points: int = 100  # ... and for recovery_scanned also scanned with >= this many raw points
    plane_max_centroid_m: float = 0.6  # plane match: centroid distance
    plane_max_angle_deg: float = 10.0  # plane match: axial angle between normals
    bolt_max_dist_m: float = 0.10  # bolt match: detection centroid to GT exposed bar segment
    bolt_min_points: int = 20  # the "well-sampled" bolt subset: raw_point_count >=
    distractor_radius_m: float = 0.10  # a false bolt is "near a distractor" within this
    drive_length_per_m: float = 20.0  # false bolts near distractors are reported per this length

    def validate(self) -> "ScoreConfig":
        for k, v in asdict(self).items():
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise InputError(f"score option {k}={v!r} must be a finite number >= 0")
        return self


# ---- small helpers -------------------------------------------------------------------------
def _ratio(num: int, den: int) -> float | None:
    return num / den if den else None


def _f1(p: float | None, r: float | None) -> float | None:
    if p is None or r is None:
        return None
    return 0.0 if p + r == 0 else 2 * p * r / (p + r)


def _stats(values) -> dict:
    """mean/median/max of a 1-D sequence (None when empty)."""
    v = np.asarray(list(values), dtype=np.float64)
    if v.size == 0:
        return {"mean": None, "median": None, "max": None}
    return {"mean": float(v.mean()), "median": float(np.median(v)), "max": float(v.max())}


def match_one_to_one(cost: np.ndarray, max_cost: float) -> list[tuple[int, int]]:
    """One-to-one assignment (Hungarian) of rows to columns using only pairs with
    cost <= max_cost: maximises the number of such pairs, then minimises their total cost.
    cost: (M, N) -> list of (row, col) sorted by row."""
    from scipy.optimize import linear_sum_assignment

    cost = np.asarray(cost, dtype=np.float64)
    if cost.size == 0:
        return []
    ok = np.isfinite(cost) & (cost <= max_cost)
    rows, cols = linear_sum_assignment(np.where(ok, cost, _UNMATCHED))
    return sorted((int(i), int(j)) for i, j in zip(rows, cols) if ok[i, j])


def point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distances from points p (N, 3) to segments a->b (M, 3 each) -> (N, M), metres."""
    p = np.asarray(p, dtype=np.float64).reshape(-1, 1, 3)
    a = np.asarray(a, dtype=np.float64).reshape(1, -1, 3)
    ab = np.asarray(b, dtype=np.float64).reshape(1, -1, 3) - a
    ll = np.sum(ab * ab, axis=-1)
    t = np.sum((p - a) * ab, axis=-1) / np.where(ll > 0, ll, 1.0)
    t = np.clip(np.where(ll > 0, t, 0.0), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1)


def _vecs(items, attr: str) -> np.ndarray:
    return np.asarray([getattr(x, attr) for x in items], dtype=np.float64).reshape(-1, 3)


def match_bolts(gt_bolts, bolts, max_dist_m: float) -> tuple[list[tuple[int, int]], np.ndarray]:
    """(pairs (GT index, detection index), distances (G, P) m): each detection's centroid
    to each GT bolt's exposed bar segment (collar -> head), matched one-to-one within
    ``max_dist_m``. gt_bolts and bolts: anything with collar/head resp. centroid (3,)."""
    dist = point_segment_distance(_vecs(bolts, "centroid"), _vecs(gt_bolts, "collar"), _vecs(gt_bolts, "head")).T
    return match_one_to_one(dist, max_dist_m), dist


# ---- joint sets ----------------------------------------------------------------------------
def _aligned_dip_dd(gt_normal: np.ndarray, normal: np.ndarray) -> tuple[float, float]:
    """Dip/dd of ``normal`` taken in the sense closest to ``gt_normal`` (upward).

    For sub-vertical sets the upward normals of two nearby planes can lie on opposite
    sides of the horizontal (e.g. 88/040 and 89/220 are 3 deg apart); the predicted one is
    then written as dip 180 - dip, dd + 180 so that the differences measure the real error.
    """
    from compute.orientation import normal_to_dip_dd, unit, upward

    g, p = upward(unit(gt_normal)), unit(normal)
    if float(np.dot(g, p)) < 0:
        p = -p
    dip, dd = (float(x) for x in normal_to_dip_dd(p))
    if p[2] < 0:
        dip, dd = 180.0 - dip, (dd + 180.0) % 360.0
    return dip, dd


def wrap180(deg: float) -> float:
    """An angle difference wrapped to [-180, 180)."""
    return (deg + 180.0) % 360.0 - 180.0


def scanned_set_normals(gt_sets, gt_faces) -> list:
    """Per GT set: the area-weighted orientation-tensor mean (3,) of its GT faces that the
    scanner hit (``point_count`` > 0), or None when it hit none. A GT set's own orientation
    averages every face the simulator generated, the unseen ones too; for a widely spread
    sub-vertical set the two can differ by a few degrees."""
    from compute.synthetic.gtfaces import faces_mean

    return [faces_mean([f for f in gt_faces if f.set_id == st.id and (f.point_count or 0) > 0]) for st in gt_sets]


def score_sets(gt_sets, sets, cfg: ScoreConfig, gt_faces=None) -> dict:
    """Match predicted joint sets to GT sets one-to-one by axial angle between normals; with
    ``gt_faces`` also each match's angle to the mean of its set's scanned faces
    (``scanned_set_normals``), as a diagnostic beside the scored angle."""
    from compute.orientation import axial_angle_deg, normal_to_dip_dd

    g, p = _vecs(gt_sets, "normal"), _vecs(sets, "normal")
    seen = scanned_set_normals(gt_sets, gt_faces) if gt_faces is not None else [None] * len(gt_sets)
    ang = axial_angle_deg(g[:, None, :], p[None, :, :]) if len(g) and len(p) else np.zeros((len(g), len(p)))
    pairs = match_one_to_one(ang, cfg.set_max_angle_deg)
    per_set = []
    for i, j in pairs:
        gdip, gdd = (float(x) for x in normal_to_dip_dd(g[i]))
        pdip, pdd = _aligned_dip_dd(g[i], p[j])
        dd_ok = gdip >= cfg.dd_min_dip_deg
        per_set.append({
            "gt_id": gt_sets[i].id, "id": sets[j].id,
            "gt_dip_deg": gdip, "gt_dip_direction_deg": gdd,
            "dip_deg": float(sets[j].dip_deg), "dip_direction_deg": float(sets[j].dip_direction_deg),
            "angle_deg": float(ang[i, j]),
            "ddip_deg": pdip - gdip,
            "ddd_deg": wrap180(pdd - gdd) if dd_ok else None,
            "angle_to_scanned_deg": None if seen[i] is None else float(axial_angle_deg(seen[i], p[j])),
        })
    matched_g, matched_p = {i for i, _ in pairs}, {j for _, j in pairs}
    dds = [abs(m["ddd_deg"]) for m in per_set if m["ddd_deg"] is not None]
    return {
        "available": True,
        "gt_count": len(gt_sets), "count": len(sets), "found": len(pairs),
        "missing_gt_ids": [s.id for k, s in enumerate(gt_sets) if k not in matched_g],
        "extra_ids": [s.id for k, s in enumerate(sets) if k not in matched_p],
        "extra": len(sets) - len(pairs),
        "mean_abs_ddip_deg": _stats(abs(m["ddip_deg"]) for m in per_set)["mean"],
        "mean_abs_ddd_deg": _stats(dds)["mean"],
        "mean_angle_deg": _stats(m["angle_deg"] for m in per_set)["mean"],
        "mean_angle_to_scanned_deg": _stats(m["angle_to_scanned_deg"] for m in per_set
                                            if m["angle_to_scanned_deg"] is not None)["mean"],
        "dd_not_scored_gt_ids": [m["gt_id"] for m in per_set if m["ddd_deg"] is None],
        "matches": per_set,
    }


# ---- joint planes --------------------------------------------------------------------------
def score_planes(gt_faces, planes, cfg: ScoreConfig) -> dict:
    """Plane recovery (GT faces > min area matched by any predicted plane; also over the
    faces the scanner saw with >= plane_min_scan_points raw points) and precision
    (predicted planes matching any GT face of any size); one-to-one counts beside them."""
    from compute.orientation import axial_angle_deg

    gc, gn = _vecs(gt_faces, "centroid"), _vecs(gt_faces, "normal")
    pc, pn = _vecs(planes, "centroid"), _vecs(planes, "normal")
    if len(gc) and len(pc):
        dist = np.linalg.norm(gc[:, None, :] - pc[None, :, :], axis=-1)
        ang = axial_angle_deg(gn[:, None, :], pn[None, :, :])
        ok = (dist <= cfg.plane_max_centroid_m) & (ang <= cfg.plane_max_angle_deg)
    else:
        dist = ang = np.zeros((len(gc), len(pc)))
        ok = np.zeros((len(gc), len(pc)), dtype=bool)
    big = np.asarray([f.area_m2 > cfg.plane_min_area_m2 for f in gt_faces], dtype=bool)
    seen = big & np.asarray([(f.point_count or 0) >= cfg.plane_min_scan_points for f in gt_faces], dtype=bool)
    recovered = ok.any(axis=1) & big
    precise = ok.any(axis=0)
    # one-to-one: a GT face counts once however many fragments match it
    cost = np.where(ok, dist / max(cfg.plane_max_centroid_m, 1e-12) + ang / max(cfg.plane_max_angle_deg, 1e-12), np.inf)
    pairs = match_one_to_one(cost, np.inf)
    return {
        "available": True,
        "gt_count": len(gt_faces), "gt_count_over_min_area": int(big.sum()), "count": len(planes),
        "recovered": int(recovered.sum()),
        "recovery": _ratio(int(recovered.sum()), int(big.sum())),
        "gt_count_scanned": int(seen.sum()),
        "recovered_scanned": int((recovered & seen).sum()),
        "recovery_scanned": _ratio(int((recovered & seen).sum()), int(seen.sum())),
        "matching": int(precise.sum()),
        "precision": _ratio(int(precise.sum()), len(planes)),
        "one_to_one_matches": len(pairs),
        "precision_one_to_one": _ratio(len(pairs), len(planes)),
        "unmatched_ids": [pl.id for k, pl in enumerate(planes) if not precise[k]],
        "missed_gt_ids": [f.id for k, f in enumerate(gt_faces) if big[k] and not recovered[k]],
        "median_centroid_dist_m": _stats(dist[i, j] for i, j in pairs)["median"],
        "median_angle_deg": _stats(ang[i, j] for i, j in pairs)["median"],
    }


# ---- bolts ---------------------------------------------------------------------------------
def _prf(tp: int, fp: int, fn: int) -> dict:
    p, r = _ratio(tp, tp + fp), _ratio(tp, tp + fn)
    return {"tp": tp, "fp": fp, "fn": fn, "precision": p, "recall": r, "f1": _f1(p, r)}


def score_bolts(gt_bolts, bolts, cfg: ScoreConfig, raw=None, drive_length_m: float | None = None) -> dict:
    """Bolt detection: TP when a detection's centroid lies within ``bolt_max_dist_m`` of a GT
    bolt's exposed bar segment (collar -> head), one-to-one (Hungarian on that distance).

    raw: optional (tree, class_id) of the raw scan, used to find false bolts near distractors.
    """
    from compute.model import CLASS_ID
    from compute.orientation import axial_angle_deg

    cen = _vecs(bolts, "centroid")
    pairs, dist = match_bolts(gt_bolts, bolts, cfg.bolt_max_dist_m)
    matches = []
    for i, j in pairs:
        g, b = gt_bolts[i], bolts[j]
        matches.append({
            "gt_id": g.id, "id": b.id, "dist_m": float(dist[i, j]),
            "axis_error_deg": float(axial_angle_deg(np.asarray(g.axis), np.asarray(b.axis))),
            "exposed_length_error_m": float(b.exposed_length_m) - float(g.exposed_length_m),
            "gt_raw_point_count": int(g.raw_point_count),
        })
    matched_g, matched_p = {i for i, _ in pairs}, {j for _, j in pairs}
    fp_idx = [j for j in range(len(bolts)) if j not in matched_p]
    out = {"available": True, "gt_count": len(gt_bolts), "count": len(bolts)}
    out["all"] = _prf(len(pairs), len(fp_idx), len(gt_bolts) - len(pairs))
    # well-sampled subset: GT bolts with enough raw points; detections matched to the
    # other GT bolts are neither TP nor FP there, unmatched detections stay FP
    well = {i for i, g in enumerate(gt_bolts) if g.raw_point_count >= cfg.bolt_min_points}
    tp_w = sum(1 for i, _ in pairs if i in well)
    out[f"min_{cfg.bolt_min_points}_points"] = _prf(tp_w, len(fp_idx), len(well) - tp_w)
    out["axis_error_deg"] = _stats(m["axis_error_deg"] for m in matches)
    out["exposed_length_abs_error_m"] = _stats(abs(m["exposed_length_error_m"]) for m in matches)
    out["exposed_length_bias_m"] = _stats(m["exposed_length_error_m"] for m in matches)["mean"]
    out["centroid_dist_m"] = _stats(m["dist_m"] for m in matches)
    out["fn_gt_ids"] = [g.id for i, g in enumerate(gt_bolts) if i not in matched_g]
    out["fp_ids"] = [bolts[j].id for j in fp_idx]
    if raw is not None:
        tree, cls = raw
        near = 0
        for j in fp_idx:
            idx = tree.query_ball_point(cen[j], cfg.distractor_radius_m)
            near += bool(np.any(cls[np.asarray(idx, dtype=np.int64)] == CLASS_ID["distractor"]))
        out["fp_near_distractors"] = near
        if drive_length_m:
            out["fp_near_distractors_per_length"] = near * cfg.drive_length_per_m / drive_length_m
            out["per_length_m"] = cfg.drive_length_per_m
    out["matches"] = matches
    return out


def nearest_raw(raw_tree, xyz: np.ndarray) -> np.ndarray:
    """Index (N,) of each processed point's nearest raw scan point (``raw_tree`` over them):
    one query serves every per-point label taken from the raw scan."""
    if len(xyz) == 0:
        return np.zeros(0, dtype=np.int64)
    return raw_tree.query(xyz, k=1, workers=-1)[1]


def mixed_at(labels, idx: np.ndarray) -> np.ndarray | None:
    """(N,) bool: the simulator's mixed-pixel flag of the raw points ``idx`` (N,), from the
    labels dict (``mixed``, (R,)); None when the labels carry no such flag."""
    mixed = labels.get("mixed") if isinstance(labels, dict) else None
    return None if mixed is None else np.asarray(mixed)[idx] > 0


def score_bolt_points(pred_bolt_id: np.ndarray, gt_class: np.ndarray, gt_mixed: np.ndarray | None = None) -> dict:
    """Point-level bolt IoU/precision/recall; points whose GT class is plate_nut are ignored.
    pred_bolt_id, gt_class: (N,) per processed point. With gt_mixed (N,) bool (the point's
    nearest raw point is a mixed pixel: the simulator keeps the foreground's class on a
    return placed between the object and what lies behind it, up to the background), the
    same counts with those points ignored too are added as ``without_mixed``."""
    from compute.model import CLASS_ID

    def overlap(pred, true):  # counts and ratios of predicted vs GT bolt points, (N,) bool each
        inter = int(np.sum(pred & true))
        return {"predicted": int(pred.sum()), "gt": int(true.sum()), "intersection": inter,
                "iou": _ratio(inter, int(np.sum(pred | true))), "precision": _ratio(inter, int(pred.sum())),
                "recall": _ratio(inter, int(true.sum()))}

    keep = gt_class != CLASS_ID["plate_nut"]
    pred = (np.asarray(pred_bolt_id) >= 0) & keep
    true = (gt_class == CLASS_ID["bolt"]) & keep
    out = {"available": True, "points": int(len(gt_class)), "ignored_plate_nut": int(np.sum(~keep)),
           **overlap(pred, true)}
    if gt_mixed is not None:
        m = np.asarray(gt_mixed, dtype=bool)
        out["without_mixed"] = {"ignored_mixed": int(np.sum(m & keep)), **overlap(pred & ~m, true & ~m)}
    return out


# ---- the whole score -----------------------------------------------------------------------
def _missing(reason: str) -> dict:
    return {"available": False, "reason": reason}


def _drive_length(gt) -> float | None:
    for k in ("length_m", "length"):
        v = gt.drive.get(k)
        if isinstance(v, (int, float)) and v > 0:
            return float(v)
    return None


def _raw_index(gt_points, gt_labels):
    """(KD-tree of the raw scan, its class ids) or None; validates shapes."""
    if gt_points is None or gt_labels is None:
        return None
    from scipy.spatial import cKDTree

    xyz = np.asarray(gt_points, dtype=np.float64)
    cls = gt_labels["class_id"] if isinstance(gt_labels, dict) else gt_labels
    cls = np.asarray(cls).astype(np.int32)
    if xyz.ndim != 2 or xyz.shape[1] != 3 or cls.shape != (len(xyz),):
        raise InputError(f"ground truth: scan has {xyz.shape} points but labels have {cls.shape} class ids")
    if len(xyz) == 0:
        return None
    return cKDTree(xyz, balanced_tree=False, compact_nodes=False), cls


def score(gt, result, gt_points=None, gt_labels=None, points=None, cfg: ScoreConfig | None = None,
          raw=None) -> dict:
    """Score ``result`` (compute.model.Result) against ``gt`` (compute.model.GroundTruth).

    gt_points: (R, 3) float64 raw scan xyz; gt_labels: (R,) class ids or a dict with
    ``class_id`` (and optionally ``mixed``); points: compute.model.PointCloud (default
    ``result.points``); raw: ``_raw_index(gt_points, gt_labels)`` when the caller has built
    it already. Sections whose inputs are absent come back as {"available": false, "reason": ...}.
    """
    cfg = (cfg or ScoreConfig()).validate()
    points = points if points is not None else getattr(result, "points", None)
    raw = raw if raw is not None else _raw_index(gt_points, gt_labels)
    out: dict[str, Any] = {"schema": "rocksupport.score/1", "config": asdict(cfg), "gt_seed": gt.seed}
    out["sets"] = score_sets(gt.sets, result.sets, cfg, gt.faces) if result.sets is not None else _missing("result has no sets")
    out["planes"] = (score_planes(gt.faces, result.planes, cfg) if result.planes is not None
                     else _missing("result has no planes"))
    if result.bolts is None:
        out["bolts"] = _missing("result has no bolts")
    else:
        out["bolts"] = score_bolts(gt.bolts, result.bolts, cfg, raw, _drive_length(gt))
    if points is None or raw is None:
        out["bolt_points"] = _missing("needs points.ply and the raw scan with labels")
    elif result.bolts is None:
        out["bolt_points"] = _missing("result has no bolts")
    else:
        idx = nearest_raw(raw[0], np.asarray(points.xyz, dtype=np.float64))
        out["bolt_points"] = score_bolt_points(points.bolt_id, raw[1][idx], mixed_at(gt_labels, idx))
    return out


# ---- presentation --------------------------------------------------------------------------
def _fmt(v, pct: bool = False, unit: str = "", nd: int = 2) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, float):
        return f"{100 * v:.1f} %" if pct else f"{v:.{nd}f}{unit}"
    return f"{v}{unit}"


def format_table(s: dict) -> str:
    """A readable multi-line summary of a score dict."""
    lines = []

    def row(name, value):
        lines.append(f"  {name:<34} {value}")

    st = s["sets"]
    lines.append("joint sets")
    if not st["available"]:
        row("-", st["reason"])
    else:
        row("found / GT / predicted", f"{st['found']} / {st['gt_count']} / {st['count']}")
        row("missing GT set ids", st["missing_gt_ids"] or "-")
        row("extra predicted sets", f"{st['extra']} {st['extra_ids'] or ''}".strip())
        row("mean |ddip| / |ddd| / angle", f"{_fmt(st['mean_abs_ddip_deg'])} / {_fmt(st['mean_abs_ddd_deg'])} / "
            f"{_fmt(st['mean_angle_deg'])} deg")
        for m in st["matches"]:
            row(f"  GT {m['gt_id']} ({m['gt_dip_deg']:.1f}/{m['gt_dip_direction_deg']:05.1f}) -> {m['id']}",
                f"ddip {m['ddip_deg']:+.2f}  ddd {_fmt(m['ddd_deg'])}  angle {m['angle_deg']:.2f} deg"
                f"  (to scanned faces {_fmt(m.get('angle_to_scanned_deg'))})")
    pl = s["planes"]
    lines.append("joint planes")
    if not pl["available"]:
        row("-", pl["reason"])
    else:
        row("recovery (GT faces > min area)", f"{_fmt(pl['recovery'], True)}  ({pl['recovered']}/"
            f"{pl['gt_count_over_min_area']})")
        row("recovery (of those, scanned)", f"{_fmt(pl['recovery_scanned'], True)}  ({pl['recovered_scanned']}/"
            f"{pl['gt_count_scanned']})")
        row("precision", f"{_fmt(pl['precision'], True)}  ({pl['matching']}/{pl['count']})")
        row("precision one-to-one", f"{_fmt(pl['precision_one_to_one'], True)}  ({pl['one_to_one_matches']})")
    bo = s["bolts"]
    lines.append("bolts")
    if not bo["available"]:
        row("-", bo["reason"])
    else:
        for key in [k for k in bo if k == "all" or k.startswith("min_")]:
            m = bo[key]
            row(f"{key.replace('_', ' ')}: TP/FP/FN", f"{m['tp']}/{m['fp']}/{m['fn']}  P {_fmt(m['precision'], True)}"
                f"  R {_fmt(m['recall'], True)}  F1 {_fmt(m['f1'], True)}")
        row("axis error median / mean", f"{_fmt(bo['axis_error_deg']['median'])} / "
            f"{_fmt(bo['axis_error_deg']['mean'])} deg")
        row("exposed length |error| median / bias", f"{_fmt(bo['exposed_length_abs_error_m']['median'], unit=' m', nd=4)} / "
            f"{_fmt(bo['exposed_length_bias_m'], unit=' m', nd=4)}")
        if "fp_near_distractors" in bo:
            per = bo.get("fp_near_distractors_per_length")
            row("false bolts near distractors", f"{bo['fp_near_distractors']}"
                + (f"  ({per:.2f} per {bo['per_length_m']:g} m)" if per is not None else ""))
    bp = s["bolt_points"]
    lines.append("bolt points")
    if not bp["available"]:
        row("-", bp["reason"])
    else:
        row("IoU / precision / recall", f"{_fmt(bp['iou'], True)} / {_fmt(bp['precision'], True)} / "
            f"{_fmt(bp['recall'], True)}")
        row("predicted / GT / ignored plate+nut", f"{bp['predicted']} / {bp['gt']} / {bp['ignored_plate_nut']}")
        wm = bp.get("without_mixed")
        if wm:
            row("  mixed pixels also ignored", f"{_fmt(wm['iou'], True)} / {_fmt(wm['precision'], True)} / "
                f"{_fmt(wm['recall'], True)}  ({wm['ignored_mixed']} points)")
    return "\n".join(lines)


def _json_safe(obj):
    """Plain JSON types; non-finite floats -> null (None values are kept)."""
    if isinstance(obj, dict):
        return {str(k): _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


# ---- loading and the CLI -------------------------------------------------------------------
def load_ground_truth(gt_dir: Path, with_points: bool = True, with_mixed: bool = False):
    """-> (GroundTruth, raw xyz (R, 3) or None, class ids (R,) or None); with ``with_mixed``
    the labels as {"class_id": (R,), "mixed": (R,), "bolt_id": (R,)} (either of the last two
    absent when labels.ply lacks it) instead of the class ids."""
    from compute.model import GroundTruth
    from compute.plyio import read_ply

    if not (gt_dir / "gt.json").is_file():
        raise InputError(f"{gt_dir}: no gt.json (not a simulator output folder)")
    try:
        gt = GroundTruth.load(gt_dir / "gt.json")
    except (ValueError, KeyError, TypeError) as e:
        raise InputError(f"{gt_dir / 'gt.json'}: {e}") from None
    if not with_points or not (gt_dir / "scan.ply").is_file() or not (gt_dir / "labels.ply").is_file():
        return gt, None, None
    try:
        scan, labels = read_ply(gt_dir / "scan.ply"), read_ply(gt_dir / "labels.ply")
    except ValueError as e:
        raise InputError(str(e)) from None
    if "class_id" not in labels:
        raise InputError(f"{gt_dir / 'labels.ply'}: no 'class_id' property")
    xyz = np.stack([scan["x"], scan["y"], scan["z"]], axis=1).astype(np.float64)
    if len(labels["class_id"]) != len(xyz):
        raise InputError(f"{gt_dir}: labels.ply has {len(labels['class_id'])} points, scan.ply {len(xyz)}")
    cls = labels["class_id"].astype(np.int32)
    if with_mixed:
        lab = {"class_id": cls}
        for k in ("mixed", "bolt_id"):
            if k in labels and len(labels[k]) == len(xyz):
                lab[k] = np.asarray(labels[k]).astype(np.int64 if k == "bolt_id" else np.int32)
        return gt, xyz, lab
    return gt, xyz, cls


def load_result(out_dir: Path, with_points: bool = True):
    from compute.model import PointCloud, Result

    if not (out_dir / "results.json").is_file():
        raise InputError(f"{out_dir}: no results.json (not a result folder)")
    try:
        result = Result.load(out_dir / "results.json")
        if with_points and (out_dir / "points.ply").is_file():
            result.points = PointCloud.load(out_dir / "points.ply")
    except (ValueError, KeyError, TypeError) as e:
        raise InputError(f"{out_dir}: {e}") from None
    return result


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("gt_dir", metavar="GT_DIR", help="simulator output folder (gt.json, scan.ply, labels.ply)")
    p.add_argument("out", metavar="OUT", help="result folder (results.json, points.ply)")
    p.add_argument("--json", metavar="FILE", help="where to write the score (default OUT/score.json)")
    p.add_argument("--no-points", action="store_true",
                   help="skip the point-level metrics (do not read scan.ply/labels.ply/points.ply)")
    g = p.add_argument_group("matching thresholds (see docs/results.md, Scoring)")
    for f, default in ScoreConfig.__dataclass_fields__.items():
        g.add_argument("--" + f.replace("_", "-"), dest=f, type=type(default.default), default=default.default,
                       metavar="X", help="default %(default)s")


def check_same_scan(gt_dir, out_dir, raw_tree, points, max_median_m: float = 0.1, sample: int = 2000) -> None:
    """InputError unless the result's processed points (``PointCloud``, input frame) lie on
    the ground truth's raw scan (``raw_tree``, the KD-tree ``score`` uses): the median
    distance from up to ``sample`` of them to their nearest raw point must be at most
    ``max_median_m`` (voxel centroids of the same scan: ~0.01 m). Scoring another scan's
    result would give a silent, meaningless score."""
    if points is None or raw_tree is None or len(points.xyz) == 0:
        return
    xyz = np.asarray(points.xyz, dtype=np.float64)
    q = xyz[np.random.default_rng(0).choice(len(xyz), min(sample, len(xyz)), replace=False)]
    med = float(np.median(raw_tree.query(q, k=1, workers=-1)[0]))
    if not med <= max_median_m:
        raise InputError(f"{out_dir}: its points do not lie on the scan of {gt_dir} (median distance {med:.3g} m "
                         f"to the nearest ground-truth point, at most {max_median_m} m expected): the result was "
                         "computed from another scan")


def main(args: argparse.Namespace) -> int:
    from compute.atomic import atomic_write_text

    cfg = ScoreConfig(**{f: getattr(args, f) for f in ScoreConfig.__dataclass_fields__})
    gt_dir, out_dir = Path(args.gt_dir), Path(args.out)
    gt, xyz, cls = load_ground_truth(gt_dir, with_points=not args.no_points, with_mixed=True)
    result = load_result(out_dir, with_points=not args.no_points)
    raw = _raw_index(xyz, cls)  # one KD-tree over the raw scan for the check and the score
    check_same_scan(gt_dir, out_dir, None if raw is None else raw[0], result.points)
    s = score(gt, result, xyz, cls, cfg=cfg, raw=raw)
    s["gt_dir"], s["result_dir"] = str(gt_dir), str(out_dir)
    target = Path(args.json) if args.json else out_dir / "score.json"
    atomic_write_text(target, json.dumps(_json_safe(s), indent=1))
    print(format_table(s))
    print(f"score written to {target}")
    return 0
