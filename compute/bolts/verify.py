"""Detection verifier: a logistic regression over per-detection features that decides which
of the segmenter's bar groups are bolts (instead of one threshold on the mean probability).

A group that passed the geometry tests (``stage._valid``, the head cap) is described by
``FEATURES``: the network's probabilities over its points (mean, share above 0.9 and 0.7,
spread), its size, the fitted bar radius and radial RMS, whether only a protrusion ROI saw it,
the head cap count, and counts of the full-resolution ROI points around its axis (core and
shell on the outer half of the bar, the shell along the bar, a nut's ring just above the
collar, a plate's ring at the collar). The mean probability alone mixes true bolts on
big plates (a few bar points, most of the group on the nut) with rock ribs of bar-like
radius; the counts around the axis tell them apart better. The detection's own orientation
and exposed length are left out on purpose: a badly deviated or short-drilled bolt must not
look less like a bolt.

Weights: ``weights/bolt_verifier.json`` (feature means and scales, coefficients,
intercept), fitted by ``python -m compute.bolts.verify`` on the training seeds' detections
(``rocksupport train-bolts`` seeds; labels from the simulator's ground truth); inference is
numpy only. All local frame, metres.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

DEFAULT_VERIFIER = Path(__file__).parent / "weights" / "bolt_verifier.json"

FEATURES = ("score", "log_points", "share_p90", "share_p70", "radius_m", "radial_rms_m", "protrusion_only",
            "log_core_outer", "log_shell_outer", "log_shell_near", "log_nut", "log_plate", "prob_std",
            "head_cap_points")


@dataclass
class Verifier:
    features: tuple  # names, in the column order of ``detection_features``
    mean: np.ndarray  # (F,) standardisation
    scale: np.ndarray  # (F,)
    coef: np.ndarray  # (F,)
    intercept: float
    meta: dict

    def prob(self, X: np.ndarray) -> np.ndarray:
        """Bolt probability (B,) of feature rows X (B, F)."""
        X = np.asarray(X, dtype=np.float64).reshape(-1, len(self.coef))
        z = ((X - self.mean) / self.scale) @ self.coef + self.intercept
        return 1.0 / (1.0 + np.exp(-z))

    def to_json(self) -> str:
        return json.dumps({"features": list(self.features), "mean": self.mean.tolist(), "scale": self.scale.tolist(),
                           "coef": self.coef.tolist(), "intercept": self.intercept, "meta": self.meta}, indent=1)


def require_verifier(path: str) -> None:
    """InputError unless the verifier file ``path`` exists."""
    from compute.errors import InputError

    if not Path(path).is_file():
        raise InputError(f"bolts.verifier_weights: no verifier file at {path} (fit with "
                         "`python -m compute.bolts.verify`)")


@lru_cache(maxsize=4)
def load_verifier(path: str) -> Verifier:
    """The verifier in the JSON file ``path``; an InputError names a missing or unusable file."""
    from compute.errors import InputError

    require_verifier(path)
    p = Path(path)
    try:
        d = json.loads(p.read_text())
        v = Verifier(tuple(d["features"]), np.asarray(d["mean"], float), np.asarray(d["scale"], float),
                     np.asarray(d["coef"], float), float(d["intercept"]), dict(d.get("meta", {})))
    except (ValueError, KeyError, TypeError) as e:
        raise InputError(f"bolts.verifier_weights: {path} is not a verifier file ({e})") from None
    if v.features != FEATURES or not (len(v.mean) == len(v.scale) == len(v.coef) == len(FEATURES)):
        raise InputError(f"bolts.verifier_weights: {path} has features {list(v.features)}, this code "
                         f"computes {list(FEATURES)}: fit it again")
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


def detection_features(geoms, probs, protrusion_only, caps, cloud: np.ndarray) -> np.ndarray:
    """Feature rows (B, F) in ``FEATURES`` order for B detections: geoms (``BoltGeom``), probs
    (each (P,) bar probabilities of its points), protrusion_only (B,) bool, caps (B,) head
    cap counts, cloud (M, 3) the full-resolution points around them (the ROI pool)."""
    from scipy.spatial import cKDTree

    from compute.bolts.roi import _near_cells_mask

    out = np.zeros((len(geoms), len(FEATURES)))
    if not len(geoms):
        return out
    mids = np.array([g.collar - g.axis * (g.exposed_length_m / 2) for g in geoms])
    reach = np.array([g.exposed_length_m / 2 + 0.1 for g in geoms])
    sub = cloud[_near_cells_mask(cloud, mids, reach, cell=0.1)]
    tree = cKDTree(sub)
    for i, (g, p) in enumerate(zip(geoms, probs)):
        near = sub[tree.query_ball_point(mids[i], reach[i])]
        counts = axis_counts(near, np.asarray(g.collar), np.asarray(g.axis), float(g.exposed_length_m))
        rad = g.radius_m if g.radius_m == g.radius_m else 0.011  # too few points to fit: a bolt's radius
        out[i] = [float(p.mean()), np.log(len(p)), float((p > 0.9).mean()), float((p > 0.7).mean()), rad,
                  g.radial_rms_m, float(protrusion_only[i]), *np.log1p(counts), float(p.std()), float(caps[i])]
    return out


# ---- fitting -----------------------------------------------------------------------------
def seed_rows(seed: int, cache: Path, bcfg) -> tuple[np.ndarray, np.ndarray]:
    """(features (B, F), is a true bolt (B,) bool) of every detection that passes the
    geometry tests on training seed ``seed`` (prepared scan from ``cache``), the score
    thresholds off; true = matched one-to-one to a ground-truth bolt like ``rocksupport score``."""
    import dataclasses

    from compute.bolts.dataset import prepared_scan
    from compute.bolts.stage import detect
    from compute.score import ScoreConfig, match_bolts

    d = prepared_scan(seed, "train", cache)
    cfg = dataclasses.replace(bcfg, verifier=False, min_bolt_score=0.0, protrusion_min_bolt_score=0.0)
    det = detect(d["xyz"], d["curvature"], d["clean_xyz"], cfg, linearity=d["linearity"], removed_xyz=d["outlier_xyz"])
    y = np.zeros(len(det.bolts), bool)
    for _, j in match_bolts(d["gt_bolts"], det.bolts, ScoreConfig().bolt_max_dist_m)[0]:
        y[j] = True
    return det.features, y


def fit(X: np.ndarray, y: np.ndarray, C: float = 1.0, meta: dict | None = None) -> Verifier:
    """Logistic regression (L2, ``C``) on standardised features X (B, F), labels y (B,)."""
    from sklearn.linear_model import LogisticRegression

    mean, scale = X.mean(0), X.std(0)
    scale = np.where(scale > 0, scale, 1.0)
    lr = LogisticRegression(C=C, max_iter=5000).fit((X - mean) / scale, y)
    return Verifier(FEATURES, mean, scale, lr.coef_[0].astype(float), float(lr.intercept_[0]), dict(meta or {}))


def main(argv=None) -> int:
    import argparse
    import dataclasses
    import time

    from compute.atomic import atomic_write_text
    from compute.bolts.evaluate import is_eval_seed
    from compute.bolts.stage import check_models
    from compute.bolts.train import _seeds
    from compute.errors import InputError
    from compute.pipeline_cli import read_config

    p = argparse.ArgumentParser(prog="python -m compute.bolts.verify", description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", default="1000-1039", help="training simulator seeds (never evaluation seeds)")
    p.add_argument("--out", default=str(DEFAULT_VERIFIER), help="verifier file to write (default: the committed one)")
    p.add_argument("--cache", default=str(Path.home() / ".cache" / "rocksupport" / "bolt_rois"),
                   help="prepared-scan cache shared with train-bolts")
    p.add_argument("--C", type=float, default=1.0, help="inverse L2 regularisation strength")
    p.add_argument("--config", default=None,
                   help="options JSON {stage: {option: value}} as for `rocksupport run`; its bolts options "
                        "(e.g. {\"bolts\": {\"weights\": \"new.pt\"}}: a verifier for another segmenter) "
                        "decide the detections fitted")
    a = p.parse_args(argv)
    try:
        seeds = _seeds(a.seeds)
        if any(is_eval_seed(s) for s in seeds):
            raise InputError(f"--seeds {a.seeds}: evaluation seeds (< 1000) are reserved")
        bcfg = dataclasses.replace(read_config(a.config).bolts, verifier=False)
        check_models(bcfg)
    except InputError as e:
        p.error(str(e))
    t0 = time.perf_counter()
    Xs, ys = [], []
    for s in seeds:
        X, y = seed_rows(s, Path(a.cache), bcfg)
        Xs.append(X)
        ys.append(y)
        print(f"seed {s}: {len(y)} detections, {int(y.sum())} true ({time.perf_counter() - t0:.0f} s)", flush=True)
    X, y = np.concatenate(Xs), np.concatenate(ys)
    v = fit(X, y, a.C, {"seeds": seeds, "detections": int(len(y)), "true": int(y.sum()), "C": a.C,
                        "weights": str(bcfg.weights or "committed"), "protrusion": bool(bcfg.protrusion)})
    atomic_write_text(a.out, v.to_json() + "\n")
    print(f"wrote {a.out}: {len(y)} detections ({int(y.sum())} true); coefficients "
          + ", ".join(f"{n} {c:+.2f}" for n, c in zip(FEATURES, v.coef)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
