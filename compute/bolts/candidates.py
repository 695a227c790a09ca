"""Bolt candidates: high-curvature points -> connected components -> ROI centres.

Works on the processed (voxelised) cloud. A bar keeps only ~10 voxel points, its plate
and nut more, so the size filter is deliberately loose (recall first); the network
sorts the regions out. Every component is covered by ROI centres spaced at most
``spacing`` apart, so a long component (a rock edge that touches a bolt) still gets the
bolt inside some ROI.
"""
from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree


def radius_components(xyz: np.ndarray, link_m: float) -> np.ndarray:
    """Connected components of points linked within ``link_m``. xyz (N, 3) -> labels (N,)."""
    n = len(xyz)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    pairs = cKDTree(xyz).query_pairs(link_m, output_type="ndarray")
    g = coo_matrix((np.ones(len(pairs), dtype=np.int8), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    return connected_components(g, directed=False)[1]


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


def roi_centres(xyz: np.ndarray, idx: np.ndarray, comp: np.ndarray, spacing: float) -> np.ndarray:
    """ROI centres (R, 3) covering every candidate component (see ``cover_centres``)."""
    if len(idx) == 0:
        return np.zeros((0, 3))
    order = np.argsort(comp, kind="stable")
    bounds = np.flatnonzero(np.diff(comp[order])) + 1
    out = [cover_centres(xyz[idx[g]], spacing) for g in np.split(order, bounds)]
    return np.concatenate(out, axis=0)


# ---- pieces: candidate components cut into ROI-sized parts, with descriptors ------------
PIECE_FEATURES = (
    "n", "extent", "lin_set", "plan_set", "curv_mean", "curv_max", "lin_mean", "plan_mean",
    "prot_max", "prot_mean", "prot_out", "dens_01", "dens_02", "normal_spread", "n_comp",
)


def pieces(xyz: np.ndarray, idx: np.ndarray, comp: np.ndarray, piece_m: float) -> np.ndarray:
    """Cut each candidate component into pieces of about ``piece_m``: every candidate
    point joins its nearest greedy-cover centre within its component. -> piece (K,)."""
    out = np.zeros(len(idx), dtype=np.int64)
    if len(idx) == 0:
        return out
    order = np.argsort(comp, kind="stable")
    bounds = np.flatnonzero(np.diff(comp[order])) + 1
    nxt = 0
    for g in np.split(order, bounds):
        p = xyz[idx[g]]
        cen = cover_centres(p, piece_m)
        if len(cen) == 1:
            out[g] = nxt
        else:
            out[g] = nxt + cKDTree(cen).query(p, k=1)[1]
        nxt += len(cen)
    _, out = np.unique(out, return_inverse=True)
    return out


def _pca(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    c = p.mean(0)
    if len(p) < 3:
        return np.array([1.0, 0.0, 0.0]), np.eye(3)
    w, v = np.linalg.eigh(np.cov((p - c).T, bias=True))
    return np.maximum(w[::-1], 0.0), v[:, ::-1]


def piece_descriptors(xyz: np.ndarray, tree: cKDTree, curvature: np.ndarray, linearity: np.ndarray,
                      planarity: np.ndarray, normals: np.ndarray, idx: np.ndarray, comp: np.ndarray,
                      piece: np.ndarray, ring_m: tuple[float, float] = (0.2, 0.4)) -> tuple[np.ndarray, np.ndarray]:
    """Per piece: centre (P, 3) and descriptor row (P, len(PIECE_FEATURES)).

    Protrusion = distance of the piece's points from the rock plane fitted to processed
    points in a ring of ``ring_m`` around its centre (a bar head stands 5-25 cm out).
    """
    P = int(piece.max()) + 1 if len(piece) else 0
    D = np.zeros((P, len(PIECE_FEATURES)))
    C = np.zeros((P, 3))
    comp_size = np.bincount(comp) if len(comp) else np.zeros(0)
    order = np.argsort(piece, kind="stable")
    bounds = np.flatnonzero(np.diff(piece[order])) + 1
    for k, g in enumerate(np.split(order, bounds) if P else []):
        ii = idx[g]
        p = xyz[ii]
        c = p.mean(0)
        C[k] = c
        w, _ = _pca(p)
        s = max(w[0], 1e-12)
        nb = np.asarray(tree.query_ball_point(c, ring_m[1]), dtype=np.int64)
        q = xyz[nb]
        r = np.linalg.norm(q - c, axis=1)
        far = q[r > ring_m[0]]
        if len(far) >= 10:
            fc = far.mean(0)
            _, vf = _pca(far)
            n = vf[:, 2]
            if np.dot(n, c - fc) < 0:
                n = -n
            h = (p - fc) @ n
            prot = (np.abs(h).max(), np.abs(h).mean(), h.max())
        else:
            prot = (0.0, 0.0, 0.0)
        nn = normals[ii]
        spread = 1.0 - np.linalg.norm(np.abs(nn.T @ nn) / len(nn), 2)
        D[k] = [len(g), np.linalg.norm(p.max(0) - p.min(0)), (w[0] - w[1]) / s, (w[1] - w[2]) / s,
                curvature[ii].mean(), curvature[ii].max(), linearity[ii].mean(), planarity[ii].mean(),
                *prot, (r < 0.1).sum(), (r < 0.2).sum(), spread, comp_size[comp[g[0]]]]
    return C, D
