"""Geometric baseline segmenter: linearity + bar-radius test on the ROI points.

Pool points whose local covariance (full resolution) is linear are grouped into
components; a component is a bar when its points sit at a near-constant distance from
a fitted line, close to a bar's radius (11 mm), over a plausible length. Its bar label then extends to every ROI point within
``bar_reach_m`` of the fitted segment. Returns a 0/1 "probability" per pool point so
that it drops into the same geometry step as the network.
"""
from __future__ import annotations

import numpy as np

from compute.bolts.candidates import label_groups
from compute.bolts.geometry import _line_dist, fit_line
from compute.bolts.roi import RoiSet
from compute.neighbours import radius_components


def predict_pool(rois: RoiSet, linearity_min: float = 0.6, link_m: float = 0.02,
                 radius_range_m: tuple[float, float] = (0.006, 0.016), radius_std_max_m: float = 0.004,
                 length_range_m: tuple[float, float] = (0.03, 0.45),
                 min_points: int = 6, bar_reach_m: float = 0.02) -> np.ndarray:
    """Bolt 'probability' (U,) in {0, 1} per pool point of ``rois``."""
    ev = rois.pool_feat.astype(np.float64)
    lin = (ev[:, 0] - ev[:, 1]) / np.maximum(ev[:, 0], 1e-12)
    out = np.zeros(len(ev))
    cand = np.flatnonzero(lin > linearity_min)
    if len(cand) == 0:
        return out
    lab = radius_components(rois.pool_xyz[cand], link_m)
    from scipy.spatial import cKDTree

    tree = cKDTree(rois.pool_xyz)
    # a `lab == c` mask per component would be O(components x points)
    for members in label_groups(lab):
        if len(members) < min_points:
            continue
        pts = rois.pool_xyz[cand[members]]
        ctr, d = fit_line(pts)
        rad = _line_dist(pts, ctr, d)
        t = (pts - ctr) @ d
        length = float(t.max() - t.min())
        ok_r = radius_range_m[0] <= rad.mean() <= radius_range_m[1] and rad.std() <= radius_std_max_m
        if not (ok_r and length_range_m[0] <= length <= length_range_m[1]):
            continue
        near = np.asarray(tree.query_ball_point(ctr, length / 2 + bar_reach_m), dtype=np.int64)
        q = rois.pool_xyz[near]
        tq = (q - ctr) @ d
        on = (_line_dist(q, ctr, d) <= bar_reach_m) & (tq >= t.min() - bar_reach_m) & (tq <= t.max() + bar_reach_m)
        out[near[on]] = 1.0
    return out
