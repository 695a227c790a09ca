"""Detection verifier: gradient-boosted trees over per-detection features that decide which
of the segmenter's bar groups are bolts (instead of one threshold on the mean probability).

A group that passed the geometry tests (``stage._valid``, the head cap) is described by
``FEATURES``: the network's probabilities over its points (mean, share above 0.9 and 0.7,
spread), its size, the fitted bar radius and radial RMS, whether only a protrusion ROI saw it,
the head cap count, counts of the full-resolution ROI points around its axis (core and
shell on the outer half of the bar, the shell along the bar, a nut's ring just above the
collar, a plate's ring at the collar) and, finer, its *radial profile*: the points in rings
about the axis (``PROFILE_R_EDGES_M``) by distance out of the rock (``PROFILE_T_EDGES_M``),
log counts. A bolt is a full core out to its head, a plate disk and a nut at the collar, and
nothing around the bar; a rock rib or knob has rock in the outer rings along its length. The
mean probability alone mixes true bolts on big plates (a few bar points, most of the group on
the nut) with rock ribs of bar-like radius; the points around the axis tell them apart
better. The detection's own orientation and exposed length are left out on purpose: a badly
deviated or short-drilled bolt must not look less like a bolt.

Weights: ``weights/bolt_verifier.json`` (the trees: per node its feature, threshold, children
and leaf value; the baseline log-odds), fitted by ``python -m compute.bolts.verify`` with
scikit-learn's HistGradientBoostingClassifier on the training seeds' detections (``rocksupport
train-bolts`` seeds; labels from the simulator's ground truth); inference is numpy only
(``Verifier.prob``; a test checks it against scikit-learn's). All local frame, metres.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

DEFAULT_VERIFIER = Path(__file__).parent / "weights" / "bolt_verifier.json"

# radial profile: bins of distance t out of the rock from the collar along the axis, and of
# radius r from the axis (m); the rings stop at 0.13 m, inside a 0.15 m ROI around the bar
PROFILE_T_EDGES_M = np.round(np.arange(-0.04, 0.3401, 0.02), 3)  # (19,): 18 bins, -4..34 cm
PROFILE_R_EDGES_M = np.array([0.0, 0.01, 0.02, 0.03, 0.045, 0.06, 0.08, 0.10, 0.13])  # 8 rings
PROFILE_FEATURES = tuple(f"log_profile_t{i}_r{j}" for i in range(len(PROFILE_T_EDGES_M) - 1)
                         for j in range(len(PROFILE_R_EDGES_M) - 1))
BASE_FEATURES = ("score", "log_points", "share_p90", "share_p70", "radius_m", "radial_rms_m", "protrusion_only",
                 "log_core_outer", "log_shell_outer", "log_shell_near", "log_nut", "log_plate", "prob_std",
                 "head_cap_points")
FEATURES = BASE_FEATURES + PROFILE_FEATURES
# a tree's node arrays: the feature a node tests, its threshold, where a NaN goes, its
# children, the leaf value and whether it is a leaf
TREE_DTYPES = {"feature": np.int64, "threshold": np.float64, "missing_left": bool, "left": np.int64,
               "right": np.int64, "value": np.float64, "leaf": bool}
TREE_KEYS = tuple(TREE_DTYPES)


@dataclass
class Verifier:
    features: tuple  # names, in the column order of ``detection_features``
    baseline: float  # log-odds before the trees
    trees: list  # per tree a dict of (nodes,) arrays ``TREE_KEYS``; node 0 is the root
    meta: dict

    def prob(self, X: np.ndarray) -> np.ndarray:
        """Bolt probability (B,) of feature rows X (B, F): the sigmoid of the baseline plus
        each tree's leaf value (x <= threshold goes left, a NaN as ``missing_left`` says)."""
        X = np.asarray(X, dtype=np.float64).reshape(-1, len(self.features))
        z = np.full(len(X), self.baseline)
        rows = np.arange(len(X))
        for t in self.trees:
            node = np.zeros(len(X), np.int64)
            inner = ~t["leaf"][node]
            while inner.any():
                n = node[inner]
                x = X[rows[inner], t["feature"][n]]
                left = (x <= t["threshold"][n]) | (np.isnan(x) & t["missing_left"][n])
                node[inner] = np.where(left, t["left"][n], t["right"][n])
                inner = ~t["leaf"][node]
            z += t["value"][node]
        return 1.0 / (1.0 + np.exp(-z))

    def to_json(self) -> str:
        trees = [{k: t[k].tolist() for k in TREE_KEYS} for t in self.trees]
        return json.dumps({"model": "gradient-boosted trees", "features": list(self.features),
                           "baseline": self.baseline, "trees": trees, "meta": self.meta}, separators=(",", ":"))


def require_verifier(path: str) -> None:
    """InputError unless the verifier file ``path`` exists."""
    from compute.errors import InputError

    if not Path(path).is_file():
        raise InputError(f"bolts.verifier_weights: no verifier file at {path} (fit with "
                         "`python -m compute.bolts.verify`)")


def _tree(d: dict) -> dict:
    """One tree (a verifier file's, or exported by ``fit``) as typed (nodes,) arrays
    ``TREE_KEYS``, checked: its node links, and the features its inner nodes test (one of
    ``FEATURES``; numpy would read a negative index from the end)."""
    t = {k: np.asarray(d[k]).astype(TREE_DTYPES[k]) for k in TREE_KEYS}
    n = len(t["leaf"])
    if n == 0 or any(len(v) != n for v in t.values()):
        raise ValueError("a tree's node arrays differ in length")
    inner = np.flatnonzero(~t["leaf"])
    if not all(np.all((t[k][inner] > inner) & (t[k][inner] < n)) for k in ("left", "right")):
        raise ValueError("a tree's child links leave it")  # children after their parent: no cycle
    if np.any((t["feature"][inner] < 0) | (t["feature"][inner] >= len(FEATURES))):
        raise ValueError(f"a tree tests a feature outside the {len(FEATURES)}")
    return t


@lru_cache(maxsize=4)
def load_verifier(path: str) -> Verifier:
    """The verifier in the JSON file ``path``; an InputError names a missing or unusable file."""
    from compute.errors import InputError

    require_verifier(path)
    p = Path(path)
    try:
        d = json.loads(p.read_text())
        v = Verifier(tuple(d["features"]), float(d["baseline"]), [_tree(t) for t in d["trees"]], dict(d.get("meta", {})))
    except (ValueError, KeyError, TypeError) as e:
        raise InputError(f"bolts.verifier_weights: {path} is not a verifier file ({e})") from None
    if v.features != FEATURES:
        raise InputError(f"bolts.verifier_weights: {path} has features {list(v.features)[:4]}... "
                         f"({len(v.features)}), this code computes {len(FEATURES)} ({list(FEATURES)[:4]}...): fit it again")
    return v


def axis_counts(cloud: np.ndarray, collar: np.ndarray, axis: np.ndarray, length: float) -> tuple[int, ...]:
    """Counts of cloud points (M, 3) around a bar from collar (3,) along -axis (out of the
    rock) for ``length`` m: (core r <= 20 mm and shell 30-60 mm on the outer half, shell
    30-60 mm from 3 cm to the head, nut ring 14-30 mm within 5 cm of the collar, plate ring
    30-80 mm within -1..2 cm of it)."""
    q = cloud - collar
    t = q @ (-axis)
    r = np.sqrt(np.maximum(np.einsum("ij,ij->i", q, q) - t * t, 0.0))
    outer = (t > 0.5 * length) & (t < length)
    shell = (r > 0.03) & (r <= 0.06)
    return (int(np.count_nonzero((r <= 0.02) & outer)), int(np.count_nonzero(shell & outer)),
            int(np.count_nonzero(shell & (t > 0.03) & (t < length))),
            int(np.count_nonzero((r > 0.014) & (r <= 0.03) & (t > 0.0) & (t < 0.05))),
            int(np.count_nonzero((r > 0.03) & (r <= 0.08) & (t > -0.01) & (t < 0.02))))


def profile_counts(cloud: np.ndarray, collar: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Radial profile of a bar from collar (3,) along -axis (out of the rock): counts of the
    cloud points (M, 3) per (t, r) bin of ``PROFILE_T_EDGES_M`` x ``PROFILE_R_EDGES_M``,
    flattened t-major -> (len(PROFILE_FEATURES),) float."""
    q = cloud - collar
    t = q @ (-axis)
    r = np.sqrt(np.maximum(np.einsum("ij,ij->i", q, q) - t * t, 0.0))
    return np.histogram2d(t, r, bins=(PROFILE_T_EDGES_M, PROFILE_R_EDGES_M))[0].ravel()


def _profile_ball() -> tuple[float, float]:
    """(centre's distance out of the rock along the axis, radius) of a ball holding every
    profile bin: its cylinder t in the ``PROFILE_T_EDGES_M`` span, r <= the last ring."""
    lo, hi = float(PROFILE_T_EDGES_M[0]), float(PROFILE_T_EDGES_M[-1])
    return (lo + hi) / 2, float(np.hypot((hi - lo) / 2, PROFILE_R_EDGES_M[-1])) + 1e-6


def detection_features(geoms, probs, protrusion_only, caps, cloud: np.ndarray) -> np.ndarray:
    """Feature rows (B, F) in ``FEATURES`` order for B detections: geoms (``BoltGeom``), probs
    (each (P,) bar probabilities of its points), protrusion_only (B,) bool, caps (B,) head
    cap counts, cloud (M, 3) the full-resolution points around them (the ROI pool)."""
    from scipy.spatial import cKDTree

    from compute.bolts.roi import _near_cells_mask

    out = np.zeros((len(geoms), len(FEATURES)))
    if not len(geoms):
        return out
    off, ball = _profile_ball()
    mids = np.array([g.collar - g.axis * (g.exposed_length_m / 2) for g in geoms])
    reach = np.array([g.exposed_length_m / 2 + 0.1 for g in geoms])
    pmids = np.array([g.collar - g.axis * off for g in geoms])
    sub = cloud[_near_cells_mask(cloud, np.concatenate([mids, pmids]), np.r_[reach, np.full(len(geoms), ball)],
                                 cell=0.1)]
    tree = cKDTree(sub)
    for i, (g, p) in enumerate(zip(geoms, probs)):
        collar, axis = np.asarray(g.collar), np.asarray(g.axis)
        counts = axis_counts(sub[tree.query_ball_point(mids[i], reach[i])], collar, axis, float(g.exposed_length_m))
        prof = profile_counts(sub[tree.query_ball_point(pmids[i], ball)], collar, axis)
        rad = g.radius_m if g.radius_m == g.radius_m else 0.011  # too few points to fit: a bolt's radius
        out[i] = [float(p.mean()), np.log(len(p)), float((p > 0.9).mean()), float((p > 0.7).mean()), rad,
                  g.radial_rms_m, float(protrusion_only[i]), *np.log1p(counts), float(p.std()), float(caps[i]),
                  *np.log1p(prof)]
    return out


# ---- fitting -----------------------------------------------------------------------------
def seed_rows(seed: int, cache: Path, bcfg, shotcrete_round_m: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(features (B, F), is a true bolt (B,) bool) of every detection that passes the
    geometry tests on training seed ``seed`` (prepared scan from ``cache``), the score
    thresholds off; true = matched one-to-one to a ground-truth bolt like ``rocksupport score``."""
    import dataclasses

    from compute.bolts.dataset import prepared_scan
    from compute.bolts.stage import detect
    from compute.score import ScoreConfig, match_bolts

    d = prepared_scan(seed, "train", cache, shotcrete_round_m=shotcrete_round_m)
    cfg = dataclasses.replace(bcfg, verifier=False, min_bolt_score=0.0, protrusion_min_bolt_score=0.0)
    det = detect(d["xyz"], d["curvature"], d["clean_xyz"], cfg, linearity=d["linearity"], removed_xyz=d["outlier_xyz"])
    y = np.zeros(len(det.bolts), bool)
    for _, j in match_bolts(d["gt_bolts"], det.bolts, ScoreConfig().bolt_max_dist_m)[0]:
        y[j] = True
    return det.features, y


# the trees' settings (chosen on the validation drives 1080-1082 and 1090-1098, three
# sampling seeds, by the threshold rule of ``BoltsConfig.min_verifier_prob``; model card)
TREE_SETTINGS = {"max_iter": 300, "learning_rate": 0.05, "max_leaf_nodes": 16, "min_samples_leaf": 20}


def fit(X: np.ndarray, y: np.ndarray, meta: dict | None = None, **settings) -> Verifier:
    """Gradient-boosted trees (scikit-learn's HistGradientBoostingClassifier, ``TREE_SETTINGS``
    updated by ``settings``, no early stopping: deterministic) on features X (B, F), labels y
    (B,), exported as a ``Verifier``."""
    from sklearn.ensemble import HistGradientBoostingClassifier

    hgb = HistGradientBoostingClassifier(**{**TREE_SETTINGS, **settings}, early_stopping=False, random_state=0)
    hgb.fit(np.asarray(X, dtype=np.float64), np.asarray(y, dtype=bool))
    trees = []
    for (pred,) in hgb._predictors:  # one tree per iteration for a binary target
        nd = pred.nodes
        if nd["is_categorical"].any():
            raise ValueError("categorical splits are not supported")
        trees.append(_tree({"feature": nd["feature_idx"], "threshold": nd["num_threshold"],
                            "missing_left": nd["missing_go_to_left"], "left": nd["left"], "right": nd["right"],
                            "value": nd["value"], "leaf": nd["is_leaf"]}))
    meta = {**(meta or {}), "settings": {**TREE_SETTINGS, **settings}}
    return Verifier(FEATURES, float(np.ravel(hgb._baseline_prediction)[0]), trees, meta)


def _liners(text: str | None) -> list[float]:
    """Liner roundings (m) of --shotcrete-round 'M[,M...]'; the simulator's default if None."""
    from compute.bolts.dataset import liner_m
    from compute.errors import InputError

    if text is None:
        return [liner_m(None)]
    try:
        vals = [float(v) for v in str(text).split(",")]
    except ValueError:
        raise InputError(f"--shotcrete-round={text!r}: expected metres, e.g. 0 or 0,0.05") from None
    return [liner_m(v) for v in vals]


def main(argv=None) -> int:
    import argparse
    import dataclasses
    import time

    from compute.atomic import atomic_write_text
    from compute.bolts.evaluate import is_eval_seed
    from compute.bolts.protrusion import normal_scales
    from compute.bolts.stage import check_models
    from compute.bolts.train import _seeds
    from compute.errors import InputError
    from compute.pipeline_cli import read_config

    p = argparse.ArgumentParser(prog="python -m compute.bolts.verify", description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", default="1000-1039,1100-1139",
                   help="training simulator seeds (never evaluation seeds; default %(default)s: the committed verifier's)")
    p.add_argument("--out", default=str(DEFAULT_VERIFIER), help="verifier file to write (default: the committed one)")
    p.add_argument("--cache", default=str(Path.home() / ".cache" / "rocksupport" / "bolt_rois"),
                   help="prepared-scan cache shared with train-bolts")
    p.add_argument("--max-iter", type=int, default=TREE_SETTINGS["max_iter"], help="trees (default %(default)s)")
    p.add_argument("--max-leaf-nodes", type=int, default=TREE_SETTINGS["max_leaf_nodes"],
                   help="leaves per tree (default %(default)s)")
    p.add_argument("--config", default=None,
                   help="options JSON {stage: {option: value}} as for `rocksupport run`; its bolts options "
                        "(e.g. {\"bolts\": {\"weights\": \"new.pt\"}}: a verifier for another segmenter) "
                        "decide the detections fitted")
    p.add_argument("--shotcrete-round", default=None, metavar="M[,M...]",
                   help="simulate the drives with this liner rounding (m; several: every seed with each; "
                        "default: the simulator's, 0.05; the committed verifier: 0,0.05)")
    p.add_argument("--sampling-seeds", default=None, metavar="K[,K...]",
                   help="detect on every scan with each of these ROI sampling draws (bolts.sampling_seed), "
                        "all rows fitted together: one draw moves a sparse bar's probabilities, so more "
                        "draws show the trees more of how a bolt's and a rock knob's features vary "
                        "(default: the one of the options, 0; the committed verifier: 0)")
    a = p.parse_args(argv)
    try:
        seeds = _seeds(a.seeds)
        if a.max_iter < 1 or a.max_leaf_nodes < 2:
            raise InputError(f"--max-iter {a.max_iter} / --max-leaf-nodes {a.max_leaf_nodes}: at least 1 tree "
                             "of at least 2 leaves")
        if any(is_eval_seed(s) for s in seeds):
            raise InputError(f"--seeds {a.seeds}: evaluation seeds (< 1000) are reserved")
        liners = _liners(a.shotcrete_round)
        bcfg = dataclasses.replace(read_config(a.config).bolts, verifier=False)
        try:
            draws = [bcfg.sampling_seed] if a.sampling_seeds is None else _seeds(a.sampling_seeds)
        except InputError as e:
            raise InputError(f"--sampling-seeds: {e}") from None
        check_models(bcfg)
    except InputError as e:
        p.error(str(e))
    t0 = time.perf_counter()
    Xs, ys = [], []
    for k in draws:
        cfg_k = dataclasses.replace(bcfg, sampling_seed=k)
        for liner in liners:
            for s in seeds:
                X, y = seed_rows(s, Path(a.cache), cfg_k, liner)
                Xs.append(X)
                ys.append(y)
                print(f"seed {s} (liner {liner:g} m, sampling seed {k}): {len(y)} detections, {int(y.sum())} "
                      f"true ({time.perf_counter() - t0:.0f} s)", flush=True)
    X, y = np.concatenate(Xs), np.concatenate(ys)
    v = fit(X, y, {"seeds": seeds, "detections": int(len(y)), "true": int(y.sum()),
                   "weights": str(bcfg.weights or "committed"), "protrusion": bool(bcfg.protrusion),
                   "protrusion_normal_scales_m": list(normal_scales(bcfg)), "shotcrete_round_m": liners,
                   "sampling_seeds": draws},
            max_iter=a.max_iter, max_leaf_nodes=a.max_leaf_nodes)
    atomic_write_text(a.out, v.to_json() + "\n")
    print(f"wrote {a.out}: {len(y)} detections ({int(y.sum())} true), {len(v.trees)} trees "
          f"of up to {a.max_leaf_nodes} leaves ({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
