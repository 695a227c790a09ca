"""Bolt candidates: high-curvature points -> connected components -> ROI centres.

Works on the processed (voxelised) cloud. A bar keeps only ~10 voxel points, its plate
and nut more, so the size filter is deliberately loose (recall first); the network
sorts the regions out. Every component is covered by ROI centres spaced at most
``spacing`` apart, so a long component (a rock edge that touches a bolt) still gets the
bolt inside some ROI.
"""
from __future__ import annotations

import numpy as np

from compute.neighbours import radius_components


def candidate_components(xyz: np.ndarray, curvature: np.ndarray, percentile: float,
                         link_m: float, min_points: int, linearity: np.ndarray | None = None,
                         linearity_percentile: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """High-curvature points (optionally also high-linearity points) grouped into components.

    xyz (N, 3), curvature (N,) [, linearity (N,)] -> (idx (K,) indices into xyz of kept
    candidate points, comp (K,) component label per kept point, 0..C-1). Components below
    ``min_points`` are dropped. At the voxel scale a bar's own points are linear rather
    than curved (the curvature filter mostly fires on its plate), so with
    ``linearity_percentile`` the bar points join the candidates and long bars are covered.
    """
    if len(xyz) == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    thr = np.percentile(curvature, percentile)
    mask = curvature > thr
    if linearity is not None and linearity_percentile is not None:
        mask |= linearity > np.percentile(linearity, linearity_percentile)
    idx = np.flatnonzero(mask)
    comp = radius_components(xyz[idx], link_m)
    sizes = np.bincount(comp)
    keep = sizes[comp] >= min_points
    idx, comp = idx[keep], comp[keep]
    _, comp = np.unique(comp, return_inverse=True)
    return idx, comp.astype(np.int64)


def cover_centres(pts: np.ndarray, spacing: float) -> np.ndarray:
    """Greedy farthest-point cover: centres (C, 3) so every point of pts (P, 3) lies within
    ``spacing`` of one. The first centre is the point nearest the centroid."""
    if len(pts) == 0:
        return np.zeros((0, 3))
    d = np.linalg.norm(pts - pts.mean(0), axis=1)
    first = int(np.argmin(d))
    centres = [pts[first]]
    dist = np.linalg.norm(pts - pts[first], axis=1)
    while dist.max() > spacing:
        j = int(np.argmax(dist))
        centres.append(pts[j])
        dist = np.minimum(dist, np.linalg.norm(pts - pts[j], axis=1))
    return np.asarray(centres)


def label_groups(labels: np.ndarray) -> list[np.ndarray]:
    """Indices of each label's members, labels in ascending order: labels (K,) -> list of
    index arrays (one argsort, not a mask per label)."""
    if len(labels) == 0:
        return []
    order = np.argsort(labels, kind="stable")
    return np.split(order, np.flatnonzero(np.diff(labels[order])) + 1)


def roi_centres(xyz: np.ndarray, idx: np.ndarray, comp: np.ndarray, spacing: float) -> np.ndarray:
    """ROI centres (R, 3) covering every candidate component (see ``cover_centres``)."""
    if len(idx) == 0:
        return np.zeros((0, 3))
    return np.concatenate([cover_centres(xyz[idx[g]], spacing) for g in label_groups(comp)], axis=0)
