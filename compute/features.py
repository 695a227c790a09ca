"""Per-point PCA features over a fixed radius: eigenvalues, normal, planarity, curvature.

``compute_features(xyz, radius, query=None)`` is the fast path: a uniform grid of cell =
radius, query points processed cell by cell in parallel (numba, all cores), covariance
sums of offsets from the query point, and a closed-form symmetric 3x3 eigen solver.
``compute_features_reference`` is the plain version (KD-tree ball query + numpy eigh) that
the tests compare it with.

Definitions (l1 >= l2 >= l3 of the biased covariance of the neighbours within ``radius``,
the query point included when it belongs to ``xyz``):
planarity = (l2 - l3)/l1, linearity = (l1 - l2)/l1, curvature = l3/(l1 + l2 + l3);
normal = unit eigenvector of l3, upward. Points with fewer than 3 neighbours get zero
eigenvalues and features and the normal (0, 0, 1); ``count`` tells them apart.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Features:
    """Q query points: eigenvalues (Q, 3) float64 descending, normals (Q, 3) unit upward,
    planarity/linearity/curvature (Q,) float32, count (Q,) int32 neighbours within r."""

    eigenvalues: np.ndarray
    normals: np.ndarray
    planarity: np.ndarray
    linearity: np.ndarray
    curvature: np.ndarray
    count: np.ndarray


def _derived(ev: np.ndarray, normals: np.ndarray, count: np.ndarray) -> Features:
    l1, l2, l3 = ev[:, 0], ev[:, 1], ev[:, 2]
    ok = (count >= 3) & (l1 > 0)
    s = np.where(ok, l1, 1.0)
    tot = np.where(ok, l1 + l2 + l3, 1.0)
    z = np.float32(0)
    return Features(
        eigenvalues=ev,
        normals=normals,
        planarity=np.where(ok, (l2 - l3) / s, z).astype(np.float32),
        linearity=np.where(ok, (l1 - l2) / s, z).astype(np.float32),
        curvature=np.where(ok, l3 / tot, z).astype(np.float32),
        count=count.astype(np.int32),
    )


# ---- fast path ----------------------------------------------------------------------------
def compute_features(xyz: np.ndarray, radius: float, query: np.ndarray | None = None,
                     workers: int = 0) -> Features:
    """Features of ``query`` (Q, 3) (default: every point of ``xyz``) from the points of
    ``xyz`` (N, 3) within ``radius`` m. ``workers``: threads (0 = all cores)."""
    import numba as nb

    from compute.neighbours import sorted_cells

    data = np.ascontiguousarray(xyz, dtype=np.float64)
    q = data if query is None else np.ascontiguousarray(query, dtype=np.float64)
    Q = len(q)
    ev = np.zeros((Q, 3))
    nrm = np.zeros((Q, 3))
    cnt = np.zeros(Q, dtype=np.int64)
    if Q == 0 or len(data) == 0:
        nrm[:, 2] = 1.0
        return _derived(ev, nrm, cnt)
    lo = np.minimum(data.min(axis=0), q.min(axis=0)) - radius
    dims = (np.floor((np.maximum(data.max(axis=0), q.max(axis=0)) - lo) / radius) + 1).astype(np.int64)

    # points sorted by cell (parallel keys and radix sort: the same order as numpy's
    # argsort(kind="stable")); the query side is the same grid when the query is the cloud
    g = sorted_cells(data, float(radius), lo, dims)
    qg = g if query is None else sorted_cells(q, float(radius), lo, dims)
    qcell_start = np.append(qg.start, Q).astype(np.int64)
    from compute.features_kernel import grid_features as run

    old = nb.get_num_threads()
    if workers and workers > 0:
        nb.set_num_threads(min(workers, nb.config.NUMBA_NUM_THREADS))
    try:
        run(data[g.order], g.keys, g.start, g.end, q, qg.order, qcell_start, qg.key3,
            dims, float(radius) ** 2, ev, nrm, cnt)
    finally:
        nb.set_num_threads(old)
    return _derived(ev, nrm, cnt)


def compute_features_reference(xyz: np.ndarray, radius: float, query: np.ndarray | None = None) -> Features:
    """Plain reference: KD-tree ball query, then numpy covariance and eigh per point."""
    from scipy.spatial import cKDTree

    xyz = np.asarray(xyz, dtype=np.float64)
    q = xyz if query is None else np.asarray(query, dtype=np.float64)
    tree = cKDTree(xyz)
    ev = np.zeros((len(q), 3))
    nrm = np.tile([0.0, 0.0, 1.0], (len(q), 1))
    cnt = np.zeros(len(q), dtype=np.int64)
    for i, nbrs in enumerate(tree.query_ball_point(q, radius)):
        cnt[i] = len(nbrs)
        if len(nbrs) < 3:
            continue
        p = xyz[nbrs]
        c = np.cov(p.T, bias=True)
        w, v = np.linalg.eigh(c)
        ev[i] = np.maximum(w[::-1], 0.0)
        n = v[:, 0]
        nrm[i] = n if n[2] >= 0 else -n
    return _derived(ev, nrm, cnt)


# ---- the stage ------------------------------------------------------------------------------
def features_stage(ctx, cfg) -> None:
    """Per-point features of the processed cloud over the support radius."""
    from compute.errors import InputError
    from compute.preprocess import point_spacing, processed, support_radius

    xyz = processed(ctx)
    r = cfg.radius_m
    if r is None:
        if ctx.radius is None:
            ctx.spacing = point_spacing(xyz)
            ctx.radius = support_radius(ctx.spacing)
        r = ctx.radius
    if len(xyz) < 3:
        raise InputError(f"{ctx.scan_path}: only {len(xyz)} points left after preprocessing")
    ctx.progress("features", 0.1, f"PCA over r = {r:.3f} m on {len(xyz):,} points")
    f = compute_features(xyz, r, workers=cfg.workers)
    ctx.check_cancel()
    ctx.eigenvalues, ctx.normals = f.eigenvalues, f.normals
    ctx.planarity, ctx.curvature, ctx.linearity = f.planarity, f.curvature, f.linearity
    ctx.extra["neighbour_count"] = f.count
