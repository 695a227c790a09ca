"""Joint sets (pole clustering) and joint planes (connected components, plane fits).

Sets: the normals of planar points are mapped to the axial embedding of n n^T
(``axial_embedding``), in which n and -n are the same point and the Euclidean distance is
sqrt(2) sin(angle), and clustered there with HDBSCAN. There is no projection seam, so a
sub-vertical set whose normals straddle the primitive circle stays one cluster and its
mean (orientation tensor) is right. HDBSCAN parameters scale with the number of points
clustered (``scaled_cluster_params``, docs/design.md). Clusters are then refined: every
planar point joins the nearest mean within ``assign_angle_deg`` and means are recomputed.

Planes: per set, connected components of its points (link radius ~ support radius); each
large enough component is fitted by least squares, checked (normal near the set mean,
small residual), coplanar fragments are merged, and the outline is the boundary of an
alpha shape (or the convex hull) of its points on the plane. Set means are then
re-estimated from the planes by EM (``mixture_planes``) and the planes regrown about them;
the sets run side by side in worker processes (``_SetPool``).

All arrays are in the local frame (metres); results are converted with ctx.to_input_frame.
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from compute import orientation as ori
from compute.neighbours import radius_components as components  # (M, 3), link m -> labels (M,)

_S2 = np.sqrt(2.0)


# ---- sets ---------------------------------------------------------------------------------
def axial_embedding(n: np.ndarray) -> np.ndarray:
    """Unit normals (N, 3) -> (N, 6) coordinates of n n^T; |e(a) - e(b)| = sqrt(2) sin(angle)."""
    n = ori.unit(n)
    x, y, z = n[:, 0], n[:, 1], n[:, 2]
    return np.stack([x * x, y * y, z * z, _S2 * x * y, _S2 * x * z, _S2 * y * z], axis=1)


def scaled_cluster_params(n_points: int, cfg) -> tuple[int, int]:
    """HDBSCAN (min_cluster_size, min_samples) for ``n_points`` clustered poles.

    The paper's 10 000 / 100 refer to ~``cfg.paper_planar_points`` planar points: both
    scale linearly with the number of points, so a set needs the same share of the planar
    points (10 000 / 300 000 = 3.3 %) at any density; floors keep HDBSCAN meaningful.
    """
    f = n_points / float(cfg.paper_planar_points)
    mcs = max(cfg.min_cluster_floor, int(round(cfg.min_cluster_size * f)))
    ms = max(5, int(round(cfg.min_samples * f)))
    return mcs, min(ms, mcs)


def _assign(n: np.ndarray, means: np.ndarray, max_angle_deg: float) -> np.ndarray:
    """Label of the axially nearest mean within ``max_angle_deg``, else -1. n (N,3), means (K,3).

    From 100 k vectors on, a parallel numba kernel (``geom_kernel.nearest_axial``; the
    plane passes run it on ~2 M flat points in the main process while the workers wait);
    ``_assign_reference`` is the numpy version it is tested against."""
    if len(means) == 0:
        return np.full(len(n), -1, dtype=np.int32)
    if len(n) < 100_000:
        return _assign_reference(n, means, max_angle_deg)
    from compute.geom_kernel import nearest_axial

    out = np.empty(len(n), dtype=np.int32)
    nearest_axial(np.ascontiguousarray(n, dtype=np.float64), np.ascontiguousarray(means, dtype=np.float64),
                  float(np.cos(np.radians(max_angle_deg))), out)
    return out


def _assign_reference(n: np.ndarray, means: np.ndarray, max_angle_deg: float) -> np.ndarray:
    """``_assign`` in numpy: (N, K) |n . m| table, argmax, cut at ``max_angle_deg``."""
    c = np.abs(n @ means.T)
    lab = np.argmax(c, axis=1).astype(np.int32)
    lab[c[np.arange(len(n)), lab] < np.cos(np.radians(max_angle_deg))] = -1
    return lab


def _merge_means(means: list[np.ndarray], sizes: list[int], angle_deg: float):
    """Greedily merge cluster means closer than ``angle_deg`` (axial), weighted by size."""
    means, sizes = [ori.unit(m) for m in means], list(sizes)
    merged = True
    while merged and len(means) > 1:
        merged = False
        M = np.array(means)
        a = ori.axial_angle_deg(M[:, None, :], M[None, :, :])
        np.fill_diagonal(a, 180.0)
        i, j = np.unravel_index(np.argmin(a), a.shape)
        if a[i, j] < angle_deg:
            mi, mj = means[i], means[j] * np.sign(means[i] @ means[j] or 1.0)
            means[i] = ori.unit(mi * sizes[i] + mj * sizes[j])
            sizes[i] += sizes[j]
            del means[j], sizes[j]
            merged = True
    return means, sizes


def hdbscan_labels(normals: np.ndarray, min_cluster_size: int, min_samples: int, selection: str) -> np.ndarray:
    """HDBSCAN cluster labels (N,) (-1 noise) of unit normals (N, 3) in the axial embedding.

    ``fast_hdbscan`` runs on one numba thread: on two its parallel tree build breaks ties
    differently from run to run (the demo sample: other labels in 1 run of 6, and 221
    instead of 223 planes downstream); one thread costs ~0.25 s on 60 000 poles."""
    import fast_hdbscan
    import numba

    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        return fast_hdbscan.HDBSCAN(min_cluster_size=min_cluster_size, min_samples=min_samples,
                                    cluster_selection_method=selection).fit_predict(axial_embedding(normals))
    finally:
        numba.set_num_threads(threads)


def _residual_clusters(rest: np.ndarray, n_all: int, n_sub: int, mcs: int, ms: int, cfg, rng) -> np.ndarray:
    """Means (K, 3) of pole clusters among the normals (R, 3) no set took (none within the
    assign angle), at ``cfg.residual_share`` of the first clustering's minimum share of all
    ``n_all`` planar points (``mcs`` of the ``n_sub`` sampled). A set exposed on fewer
    points than the paper's 3.3 % (drive 205: 75/235, 3 % within 15 deg) is a cluster in
    what the larger sets left; searching the whole sample at the lower share instead
    splits the large sets (drives 201, 1082)."""
    if len(rest) == 0:
        return np.zeros((0, 3))
    sub = rest if len(rest) <= cfg.max_cluster_points else rest[rng.choice(len(rest), cfg.max_cluster_points,
                                                                            replace=False)]
    scale = len(sub) / n_sub * n_all / len(rest)  # sample points of the residual per point of the first sample
    mcs_r = max(cfg.min_cluster_floor, int(round(cfg.residual_share * mcs * scale)))
    ms_r = min(max(5, int(round(ms * scale))), mcs_r)
    if len(sub) < max(2 * ms_r, mcs_r):
        return np.zeros((0, 3))
    lab = hdbscan_labels(sub, mcs_r, ms_r, cfg.cluster_selection)
    out = [ori.orientation_tensor_mean(sub[lab == k]) for k in range(lab.max() + 1) if (lab == k).sum() >= 3]
    return np.array(out).reshape(-1, 3)


def cluster_poles(normals: np.ndarray, cfg, seed: int = 0, return_residual: bool = False):
    """Joint sets from unit normals (N, 3) of planar points.

    Returns (means (K, 3) upward unit, labels (N,) int32 in 0..K-1 or -1), sets ordered by
    size; with ``return_residual`` also (K,) bool: the set came from the second clustering
    of the poles no set took (``_residual_clusters``), a candidate the plane stage tests.
    HDBSCAN runs on at most ``cfg.max_cluster_points`` randomly sampled normals; where it
    finds no cluster, all of them form one set if ``cfg.single_set_min_share`` of
    them lie within ``cfg.assign_angle_deg`` of their mean (a scan of a single joint face).
    """
    n = ori.unit(np.asarray(normals, dtype=np.float64))
    N = len(n)
    rng = np.random.default_rng(seed)
    sub = n if N <= cfg.max_cluster_points else n[rng.choice(N, cfg.max_cluster_points, replace=False)]
    mcs, ms = scaled_cluster_params(len(sub), cfg)
    if len(sub) < max(2 * ms, mcs):
        none = np.zeros((0, 3)), np.full(N, -1, dtype=np.int32)
        return (*none, np.zeros(0, bool)) if return_residual else none
    lab = hdbscan_labels(sub, mcs, ms, cfg.cluster_selection)
    means, sizes = [], []
    for k in range(lab.max() + 1):
        m = lab == k
        if m.sum() >= 3:
            means.append(ori.orientation_tensor_mean(sub[m]))
            sizes.append(int(m.sum()))
    if not means:  # one tight cluster has no split, and HDBSCAN never picks its root
        m = ori.orientation_tensor_mean(sub)
        near = np.abs(sub @ m) >= np.cos(np.radians(cfg.assign_angle_deg))
        if near.mean() >= cfg.single_set_min_share:
            means, sizes = [m], [int(near.sum())]
    means, sizes = _merge_means(means, sizes, cfg.merge_angle_deg)
    M = np.array(means).reshape(-1, 3)
    # refine: all points join the nearest mean within the assign angle; means re-estimated
    for _ in range(cfg.refine_iterations):
        labels = _assign(n, M, cfg.assign_angle_deg)
        keep = [k for k in range(len(M)) if (labels == k).sum() >= 3]
        M = np.array([ori.orientation_tensor_mean(n[labels == k]) for k in keep]).reshape(-1, 3)
        M, _ = _merge_means(list(M), [int((labels == k).sum()) for k in keep], cfg.merge_angle_deg)
        M = np.array(M).reshape(-1, 3)
    labels = _assign(n, M, cfg.assign_angle_deg)
    first = len(M)
    if cfg.residual_share < 1 and len(M):
        extra = _residual_clusters(n[labels < 0], N, len(sub), mcs, ms, cfg, rng)
        cos_a = np.cos(np.radians(cfg.assign_angle_deg))
        for _ in range(3 if len(extra) else 0):  # to the density peak: the residual lacks the sets' cores
            near = [n[np.abs(n @ m) >= cos_a] for m in extra]
            extra = np.array([ori.orientation_tensor_mean(q) if len(q) >= 3 else m for q, m in zip(near, extra)])
        if len(extra):  # a cluster within twice the assign angle of a set is that set's tail
            extra = extra[ori.axial_angle_deg(extra[:, None, :], M[None, :, :]).min(axis=1)
                          >= 2 * cfg.assign_angle_deg]
        if len(extra):
            M = np.concatenate([M, extra])
            labels = _assign(n, M, cfg.assign_angle_deg)
    counts = np.bincount(labels[labels >= 0], minlength=len(M))
    order = np.argsort(-counts, kind="stable")
    order = order[counts[order] >= mcs // 2] if len(order) else order
    remap = np.full(len(M) + 1, -1, dtype=np.int32)
    remap[order] = np.arange(len(order), dtype=np.int32)
    out = ori.upward(M[order]).reshape(-1, 3), remap[labels]
    return (*out, order >= first) if return_residual else out


def make_set(k: int, normals: np.ndarray, mean: np.ndarray | None = None, fisher_sample: int = 200_000):
    """A JointSet from its member normals (M, 3); ``mean`` defaults to their tensor mean."""
    from compute.model import JointSet

    m = ori.orientation_tensor_mean(normals) if mean is None else ori.upward(ori.unit(mean))
    s = normals if len(normals) <= fisher_sample else normals[
        np.random.default_rng(k).choice(len(normals), fisher_sample, replace=False)]
    kf, a95 = ori.fisher_stats(s, m)
    dip, dd = ori.normal_to_dip_dd(m)
    return JointSet(id=k, dip_deg=round(float(dip), 3), dip_direction_deg=round(float(dd), 3),
                    normal=[float(v) for v in m], fisher_k=round(kf, 3), alpha95_deg=round(a95, 4),
                    point_count=int(len(normals)))


def sets_stage(ctx, cfg) -> None:
    """Planar points -> joint sets: ctx.set_id (N,) and result.sets."""
    from compute.errors import InputError

    if ctx.planarity is None or ctx.normals is None:
        raise InputError("joint sets need point features (the features stage did not run)")
    planar = np.flatnonzero(ctx.planarity > cfg.planarity_min)
    ctx.progress("joint_sets", 0.1, f"clustering poles of {len(planar):,} planar points")
    means, lab, residual = cluster_poles(ctx.normals[planar], cfg, return_residual=True)
    ctx.extra["residual_sets"] = residual  # (K,) bool, the plane stage's candidates
    ctx.check_cancel()
    set_id = np.full(len(ctx.xyz), -1, dtype=np.int32)
    set_id[planar] = lab
    ctx.set_id = set_id
    ctx.result.sets = [make_set(k, ctx.normals[planar[lab == k]], means[k]) for k in range(len(means))]
    if not ctx.result.sets:
        ctx.result.messages.append(
            f"no joint sets: {len(planar):,} planar points (planarity > {cfg.planarity_min}) "
            "formed no pole cluster; the scan shows no planar rock (e.g. all shotcrete)")


# ---- planes -------------------------------------------------------------------------------
@dataclass
class PlaneFit:
    """One fitted plane (local frame): member indices into the set's points, centroid (3,),
    upward unit normal (3,), rms residual (m), outline (V, 3), area (m2), extent (m)."""

    idx: np.ndarray
    centroid: np.ndarray
    normal: np.ndarray
    rms: float
    outline: np.ndarray | None = None
    area: float = 0.0
    extent: float = 0.0


def fit_plane_reference(p: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares plane of points (M, 3) -> (centroid, upward unit normal, rms residual m)."""
    c = p.mean(axis=0)
    d = p - c
    w, v = np.linalg.eigh(d.T @ d / len(p))  # the biased covariance (np.cov is ~2x slower)
    return c, ori.upward(v[:, 0]), float(np.sqrt(max(w[0], 0.0)))


def fit_plane(p: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """``fit_plane_reference`` with the moments in one numba pass (the plane stage fits
    ~17 000 planes on s201, mostly small, where numpy's per-call overhead dominated)."""
    from compute.geom_kernel import plane_fit

    c, n, rms = plane_fit(np.ascontiguousarray(p, dtype=np.float64))
    return c, n, float(rms)


def bow(uv: np.ndarray, h: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """How a patch bends, from its best-fit quadric: (sagitta over the extent m, principal
    curvatures (2,) 1/m, sagitta along each principal direction (2,) m).

    uv (M, 2) in-plane coordinates, h (M,) offsets from the fitted plane; zeros under 12
    points. A flat, rough joint face bends by noise only; a curved smooth surface
    (shotcrete over the arched back, radius about the drive's half-span) bows by
    ~w^2 / 2R over a half-width w. The sagitta over the extent takes the larger
    curvature times the patch's longest half-extent squared, so a long, narrow face's
    poorly fixed curvature across it counts over its length; per direction each
    curvature goes with the half-extent in its own direction (|k| w^2 / 2).
    """
    if len(uv) < 12:
        return 0.0, np.zeros(2), np.zeros(2)
    u, v = uv[:, 0], uv[:, 1]
    A = np.stack([u * u, u * v, v * v, u, v, np.ones_like(u)], axis=1)
    coef, *_ = np.linalg.lstsq(A, h, rcond=None)
    k, e = np.linalg.eigh(np.array([[2 * coef[0], coef[1]], [coef[1], 2 * coef[2]]]))
    w = 0.5 * np.ptp(uv @ e, axis=0)
    extent = 0.5 * float(np.ptp(uv, axis=0).max())
    return float(np.abs(k).max() * extent * extent / 2.0), k, np.abs(k) * w * w / 2.0


def curved(uv: np.ndarray, h: np.ndarray, max_bow_m: float, radius_m: float = 0.0,
           min_sagitta_m: float = 0.0) -> bool:
    """Whether a patch (``bow``'s uv (M, 2), h (M,)) is curved, not a joint face: its
    sagitta over the extent exceeds ``max_bow_m``, or (``radius_m`` > 0) in some direction
    it bends with a radius under ``radius_m`` and by a sagitta over ``min_sagitta_m``
    (more than the noise makes)."""
    extent, k, sag = bow(uv, h)
    return bool(extent > max_bow_m or ((np.abs(k) * radius_m > 1.0) & (sag > min_sagitta_m)).any())


def outline_2d(uv: np.ndarray, method: str = "cells", max_edge: float = 0.05,
               max_vertices: int = 200, min_area: float = 0.0, cell: float | None = None
               ) -> tuple[np.ndarray, float]:
    """Outline polygon (V, 2) and area (m2) of points on a plane (M, 2).

    ``cells`` (default): the points' occupied grid cells of edge ``cell`` (default
    0.3 x ``max_edge``), closed over one-cell gaps; area from ``cells_area``, the polygon
    is the longest boundary loop of the cells' union (corner vertices, straight runs
    joined). ``concave``: the plain reference, the alpha shape (Delaunay triangles whose
    edges are all <= ``max_edge``), the longest boundary loop, area = sum of kept
    triangles; the two areas agree within a few per cent on scanned faces (test).
    ``convex``: the convex hull. Degenerate input gives the convex hull or an empty
    outline. Outlines of less than ``min_area`` are not traced (empty polygon)."""
    from scipy.spatial import ConvexHull, Delaunay, QhullError

    if len(uv) < 3:
        return np.zeros((0, 2)), 0.0
    if method == "cells":
        return outline_cells(uv, cell or 0.3 * max_edge, max_vertices, min_area)
    try:
        if method == "concave":
            tri = Delaunay(uv)
            s = tri.simplices
            a, b, c = uv[s[:, 0]], uv[s[:, 1]], uv[s[:, 2]]
            le = np.stack([np.linalg.norm(a - b, axis=1), np.linalg.norm(b - c, axis=1),
                           np.linalg.norm(c - a, axis=1)], axis=1)
            keep = le.max(axis=1) <= max_edge
            if keep.sum() >= 1:
                s = s[keep]
                d1, d2 = b[keep] - a[keep], c[keep] - a[keep]
                area = float(0.5 * np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]).sum())
                if area < min_area:  # too small to keep: skip tracing its outline
                    return np.zeros((0, 2)), area
                loop = _longest_boundary_loop(s)
                if len(loop) >= 3:
                    step = max(1, int(np.ceil(len(loop) / max_vertices)))
                    return uv[loop[::step]], area
        hull = ConvexHull(uv)
        v = hull.vertices
        step = max(1, int(np.ceil(len(v) / max_vertices)))
        return uv[v[::step]], float(hull.volume)
    except (QhullError, ValueError):
        return np.zeros((0, 2)), 0.0


MAX_OUTLINE_CELLS = 25_000_000  # larger grids (a strip tens of metres long) get coarser cells


def plane_cells(uv: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Occupancy grid of points on a plane uv (M, 2), M > 0, cells of edge ``cell`` (m),
    closed (dilated, then eroded, by a 3 x 3 square) so that one-cell gaps between
    scan lines fill -> (grid (I, J) bool with two empty cells of margin, origin (2,) of
    cell (0, 0), the cell edge used: ``cell``, or coarser where the grid would exceed
    MAX_OUTLINE_CELLS)."""
    from scipy.ndimage import binary_closing

    lo = uv.min(axis=0)
    ext = np.ptp(uv, axis=0) + 5 * cell
    if ext[0] * ext[1] > MAX_OUTLINE_CELLS * cell * cell:  # bounded memory: coarser cells
        cell = float(np.sqrt(ext[0] * ext[1] / MAX_OUTLINE_CELLS))
    ij = np.floor((uv - lo) / cell).astype(np.int64) + 2
    g = np.zeros((int(ij[:, 0].max()) + 3, int(ij[:, 1].max()) + 3), dtype=bool)
    g[ij[:, 0], ij[:, 1]] = True
    return binary_closing(g, np.ones((3, 3), dtype=bool)), lo - 2 * cell, cell


def cells_area(grid: np.ndarray, cell: float) -> float:
    """Area (m2) of a closed occupancy grid (I, J): its cells less a quarter cell per
    exposed cell edge. The outline through the outermost points runs inside the cells'
    border; this correction matches the alpha shape's area (median ratio 1.00 over
    s201's 800 planes) and comes within 2-6 % of a uniformly sampled square's true area."""
    exposed = int((grid[1:] != grid[:-1]).sum() + (grid[:, 1:] != grid[:, :-1]).sum())
    return max(float(grid.sum()) - 0.25 * exposed, 0.0) * cell * cell


def outline_cells(uv: np.ndarray, cell: float, max_vertices: int = 200, min_area: float = 0.0
                  ) -> tuple[np.ndarray, float]:
    """``outline_2d``'s ``cells`` method: uv (M, 2) -> (polygon (V, 2), area m2)."""
    from compute.geom_kernel import longest_loop

    if len(uv) < 3:
        return np.zeros((0, 2)), 0.0
    g, org, cell = plane_cells(uv, cell)
    area = cells_area(g, cell)
    if area < min_area or area == 0.0:
        return np.zeros((0, 2)), area
    # the border of the cells' union as directed edges between cell corners (counter-
    # clockwise about each cell: bottom, right, top, left where the neighbour is empty);
    # edges shared by two occupied cells are left out, so the rest close into loops
    nj = g.shape[1] + 1
    i, j = np.nonzero(g)
    a, b = [], []
    for free, (ia, ja), (ib, jb) in ((~g[i, j - 1], (0, 0), (1, 0)), (~g[i + 1, j], (1, 0), (1, 1)),
                                      (~g[i, j + 1], (1, 1), (0, 1)), (~g[i - 1, j], (0, 1), (0, 0))):
        a.append((i[free] + ia) * nj + j[free] + ja)
        b.append((i[free] + ib) * nj + j[free] + jb)
    loop = longest_loop(np.concatenate(a), np.concatenate(b), (g.shape[0] + 1) * nj)
    if len(loop) < 3:
        return np.zeros((0, 2)), area
    v = np.stack([loop // nj, loop % nj], axis=1).astype(np.float64)
    d_in, d_out = v - np.roll(v, 1, axis=0), np.roll(v, -1, axis=0) - v
    v = v[d_in[:, 0] * d_out[:, 1] != d_in[:, 1] * d_out[:, 0]]  # corners only
    step = max(1, int(np.ceil(len(v) / max_vertices)))
    return org + v[::step] * cell, area


def _boundary_edges(tris: np.ndarray) -> np.ndarray:
    """Directed edges (B, 2) used by exactly one triangle of a set (T, 3), in triangle order."""
    e = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]]).astype(np.int64)
    n = int(e.max()) + 1 if len(e) else 1
    key = np.minimum(e[:, 0], e[:, 1]) * n + np.maximum(e[:, 0], e[:, 1])
    _, inv, cnt = np.unique(key, return_inverse=True, return_counts=True)
    return e[cnt[inv] == 1]


def _longest_boundary_loop(tris: np.ndarray) -> np.ndarray:
    """Vertex indices of the longest closed boundary loop of a triangle set (T, 3)."""
    from compute.geom_kernel import longest_loop

    bnd = _boundary_edges(tris)
    if len(bnd) == 0:
        return np.zeros(0, dtype=np.int64)
    return longest_loop(bnd[:, 0].copy(), bnd[:, 1].copy(), int(bnd.max()) + 1)


def _longest_boundary_loop_reference(tris: np.ndarray) -> np.ndarray:
    """Plain Python walk of ``_longest_boundary_loop`` (the test compares them)."""
    bnd = _boundary_edges(tris)
    if len(bnd) == 0:
        return np.zeros(0, dtype=np.int64)
    nxt: dict[int, list[int]] = {}
    for a, b in bnd:
        nxt.setdefault(int(a), []).append(int(b))
    used: set[tuple[int, int]] = set()
    best: list[int] = []
    for a0, b0 in bnd:
        if (int(a0), int(b0)) in used:
            continue
        loop, a, b = [int(a0)], int(a0), int(b0)
        used.add((a, b))
        while b != loop[0] and len(loop) < len(bnd) + 1:
            loop.append(b)
            cand = [c for c in nxt.get(b, []) if (b, c) not in used]
            if not cand:
                break
            a, b = b, cand[0]
            used.add((a, b))
        if len(loop) > len(best):
            best = loop
    return np.array(best, dtype=np.int64)


def _merge_coplanar(p: np.ndarray, fits: list[PlaneFit], angle_deg: float, dist_m: float,
                    gap_m: float, max_rms_m: float = np.inf) -> list[PlaneFit]:
    """Union fragments of one face: normals within ``angle_deg``, each centroid within
    ``dist_m`` of the other's plane, and point sets closer than ``gap_m``; a union whose
    plane fit is worse than ``max_rms_m`` stays apart."""
    from scipy.spatial import cKDTree

    k = len(fits)
    if k < 2:
        return fits
    parent = list(range(k))

    def root(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    lo = np.array([p[f.idx].min(axis=0) for f in fits])
    hi = np.array([p[f.idx].max(axis=0) for f in fits])
    nrm = np.array([f.normal for f in fits])
    cen = np.array([f.centroid for f in fits])
    # the cheap tests for all pairs at once (k ~ 800 fits per set): boxes within gap_m,
    # normals within angle_deg, each centroid within dist_m of the other's plane
    near = ~((lo[None, :, :] > hi[:, None, :] + gap_m).any(-1) | (lo[:, None, :] > hi[None, :, :] + gap_m).any(-1))
    near &= ori.axial_angle_deg(nrm[:, None, :], nrm[None, :, :]) <= angle_deg
    off = np.abs(np.einsum("ijk,ik->ij", cen[None, :, :] - cen[:, None, :], nrm))  # (i, j): j's centroid off i's plane
    near &= (off <= dist_m) & (off.T <= dist_m)
    trees: dict[int, object] = {}
    for i in range(k):
        for j in np.flatnonzero(near[i, i + 1:]) + i + 1:
            fi, fj = fits[i], fits[j]
            if i not in trees:
                trees[i] = cKDTree(p[fi.idx])
            d, _ = trees[i].query(p[fj.idx], k=1, distance_upper_bound=gap_m)
            if np.isfinite(d).any():
                parent[root(j)] = root(i)
    groups: dict[int, list[int]] = {}
    for i in range(k):
        groups.setdefault(root(i), []).append(i)
    out = []
    for g in groups.values():
        if len(g) == 1:
            out.append(fits[g[0]])
            continue
        idx = np.concatenate([fits[i].idx for i in g])
        c, n, rms = fit_plane(p[idx])
        if rms > max_rms_m:
            out.extend(fits[i] for i in g)
        else:
            out.append(PlaneFit(idx=idx, centroid=c, normal=n, rms=rms))
    return out


def noise_floor(eigenvalues: np.ndarray, planarity: np.ndarray, planarity_min: float = 0.8,
                quantile: float = 25.0) -> float:
    """Surface noise sigma (m) of a scan: a low quantile of sqrt(l3) over planar points.

    sqrt(l3) at the support radius is the local rms off the tangent plane; on joint faces it
    is scanner noise plus fine roughness, on blast-broken rock several times more. A low
    quantile (not the median) reads the joint faces as long as a quarter of the planar
    points lie on them. eigenvalues (N, 3), planarity (N,).
    """
    sel = planarity > planarity_min
    if sel.sum() < 100:
        return float("nan")
    return float(np.percentile(np.sqrt(np.clip(eigenvalues[sel, 2], 0.0, None)), quantile))


def cell_purity(p: np.ndarray, inl: np.ndarray, c: np.ndarray, n: np.ndarray, cell: float,
                reach_m: float) -> np.ndarray:
    """Per inlier, the share of inliers among the points over its cell (0..1).

    The plane (point c (3,), unit normal n (3,)) is cut into ``cell``-sized squares; the
    points over a square are those of ``p`` (M, 3) projecting into it within ``reach_m`` of
    the plane. On a joint face nearly all of them are inliers (``inl``, indices into p); on
    broken rock that the plane happens to cut, the rest of the rough surface lies just off
    it and the share is low. Returns (len(inl),) float.
    """
    e1, e2 = ori.plane_basis(n)
    d = p - c
    near = np.flatnonzero(np.abs(d @ n) <= reach_m)
    dn = d[near]
    ij = np.floor(np.stack([dn @ e1, dn @ e2], axis=1) / cell).astype(np.int64)
    key = (ij[:, 0] - ij[:, 0].min()) * (int(np.ptp(ij[:, 1])) + 1) + (ij[:, 1] - ij[:, 1].min())
    if int(key.max(initial=0)) < 8 * len(key) + 1024:  # dense enough: count per key, no sort
        cell_of = key
    else:
        _, cell_of = np.unique(key, return_inverse=True)
    is_in = np.zeros(len(p), dtype=bool)
    is_in[inl] = True
    share = np.bincount(cell_of, weights=is_in[near]) / np.maximum(np.bincount(cell_of), 1)
    out_share = np.zeros(len(p))
    out_share[near] = share[cell_of]
    return out_share[inl]


def hypothesis_counts_reference(p: np.ndarray, n: np.ndarray, hyp: np.ndarray, ev: np.ndarray,
                                inlier: float, cos_min: float) -> np.ndarray:
    """Per hypothesis (point p[hyp[j]] (N, 3), unit normal n[hyp[j]]): the points p[ev]
    within ``inlier`` m of its plane whose normals are within acos(cos_min) of it -> (H,)
    counts. The plain numpy version of ``geom_kernel.plane_hypothesis_counts``."""
    nh = n[hyp]
    d = np.abs(nh @ p[ev].T - np.einsum("hk,hk->h", nh, p[hyp])[:, None])
    return ((d <= inlier) & (np.abs(nh @ n[ev].T) >= cos_min)).sum(axis=1)


def hypothesis_counts(p, n, hyp, ev, inlier, cos_min) -> np.ndarray:
    """``hypothesis_counts_reference`` in one serial numba pass (no (H, E) temporaries)."""
    from compute.geom_kernel import plane_hypothesis_counts

    out = np.zeros(len(hyp), np.int64)
    plane_hypothesis_counts(np.ascontiguousarray(p), np.ascontiguousarray(n), np.asarray(hyp, np.int64),
                            np.asarray(ev, np.int64), float(inlier), float(cos_min), out)
    return out


def plane_inliers_reference(p: np.ndarray, n: np.ndarray, c: np.ndarray, m: np.ndarray,
                            inlier: float, cos_min: float) -> np.ndarray:
    """(N,) bool: points p (N, 3) within ``inlier`` m of the plane (c (3,), unit normal m)
    with normals n (N, 3) within acos(cos_min) of m. Plain numpy."""
    return (np.abs((p - c) @ m) <= inlier) & (np.abs(n @ m) >= cos_min)


def plane_inliers(p, n, c, m, inlier, cos_min) -> np.ndarray:
    """``plane_inliers_reference`` in one serial numba pass."""
    from compute.geom_kernel import plane_inlier_mask

    out = np.empty(len(p), dtype=np.bool_)
    plane_inlier_mask(np.ascontiguousarray(p), np.ascontiguousarray(n), np.asarray(c, np.float64),
                      np.asarray(m, np.float64), float(inlier), float(cos_min), out)
    return out


def split_component(q: np.ndarray, qn: np.ndarray, link_r: float, min_points: int, inlier_m: float,
                    angle_deg: float, max_rms_m: float, max_planes: int = 30,
                    hypotheses: int = 48, seed: int = 0, eval_points: int = 4000,
                    min_purity: float = 0.0) -> list[np.ndarray]:
    """Planes of one connected component: indices (into q) of each plane's points.

    A component whose least-squares plane is good (rms <= ``max_rms_m``) is one plane.
    Otherwise (a face joined to broken rock, or two parallel faces touching) planes are
    taken out one at a time: the hypothesis (a point and its normal) with most points
    within ``inlier_m`` of its plane and ``angle_deg`` of its normal wins, is refitted by
    least squares on those points, and its largest connected piece becomes a plane;
    repeat on the rest until no piece of ``min_points`` is left. q (M, 3), qn (M, 3).
    """
    c, n, rms = fit_plane(q)
    if rms <= max_rms_m:
        return [np.arange(len(q))]
    rng = np.random.default_rng(seed)
    cos_a = np.cos(np.radians(angle_deg))
    rest = np.arange(len(q))
    out: list[np.ndarray] = []
    misses = 0
    while len(rest) >= min_points and len(out) < max_planes:
        pr, nr = q[rest], qn[rest]
        h = rng.choice(len(rest), min(hypotheses, len(rest)), replace=False)
        # score the hypotheses on at most eval_points of the rest (scaled counts)
        ev = rng.choice(len(rest), eval_points, replace=False) if len(rest) > eval_points else np.arange(len(rest))
        best = h[int(np.argmax(hypothesis_counts(pr, nr, h, ev, inlier_m, cos_a)))]
        c, n = pr[best], nr[best]
        for _ in range(3):  # inliers of the plane, then refit by least squares on them
            inl = np.flatnonzero(plane_inliers(pr, nr, c, n, inlier_m, cos_a))
            if len(inl) < min_points:
                break
            c, n, _ = fit_plane(pr[inl])
        if len(inl) < min_points:
            break
        dropped = inl
        if min_purity > 0:  # drop inliers in cells the plane does not own (rough rock it cuts)
            inl = inl[cell_purity(pr, inl, c, n, link_r, 4 * inlier_m) >= min_purity]
        piece = inl[:0]
        if len(inl) >= min_points:
            lab = components(pr[inl], link_r)
            piece = inl[lab == np.argmax(np.bincount(lab))]
        if len(piece) >= min_points:
            out.append(rest[piece])
            rest = np.delete(rest, piece)
        else:  # scattered inliers (broken rock near one plane): no plane, drop them
            rest = np.delete(rest, dropped)
            misses += 1
            if misses > 3:
                break
    return out


def split_at_seams(p: np.ndarray, fit: PlaneFit, link_m: float, min_points: int) -> list[PlaneFit]:
    """One plane per exposure: the fit's points (indices into p (M, 3)) linked within
    ``link_m``; every piece of ``min_points`` or more becomes a plane of its own (refitted),
    the smaller pieces join the nearest of those. Exposures of one joint that a strip of
    broken rock or a shadow parts by more than ``link_m`` are separate faces, though the
    components (at the support radius) and the coplanar merge join them."""
    from scipy.spatial import cKDTree

    if len(fit.idx) < 2 * min_points:  # no room for two exposures
        return [fit]
    lab = components(p[fit.idx], link_m)
    sizes = np.bincount(lab)
    big = np.flatnonzero(sizes >= min_points)
    if len(big) <= 1:
        return [fit]
    is_big = np.isin(lab, big)
    if not is_big.all():  # small pieces: to the nearest big one
        _, j = cKDTree(p[fit.idx[is_big]]).query(p[fit.idx[~is_big]], k=1)
        lab = lab.copy()
        lab[~is_big] = lab[is_big][j]
    out = []
    for b in big:
        idx = fit.idx[lab == b]
        c, n, rms = fit_plane(p[idx])
        out.append(PlaneFit(idx=idx, centroid=c, normal=n, rms=rms))
    return out


def set_planes(p: np.ndarray, set_normal: np.ndarray, cfg, link_r: float, min_points: int,
               spacing: float, pn: np.ndarray | None = None, sigma: float | None = None,
               outline: bool = True) -> list[PlaneFit]:
    """Planes of one set from its points (M, 3) and their normals pn (M, 3): components,
    split into planes (``split_component``), checks, merge, outlines. ``sigma``: the
    scan's surface noise (``noise_floor``); inlier distance and the largest accepted rms
    scale with it (cfg.inlier_sigma, cfg.rms_sigma), bounded by cfg.max_rms_m.

    ``outline=False`` (an intermediate pass, which needs only normals and areas) skips
    the outline polygon and takes the area from the plane's cells (``cells_area``, cells
    of ``cfg.outline_cell_factor`` spacings), whatever ``cfg.outline`` is."""
    if pn is None:
        pn = np.tile(ori.unit(set_normal), (len(p), 1))
    s = sigma if sigma is not None and np.isfinite(sigma) else cfg.max_rms_m / cfg.rms_sigma
    max_rms = float(np.clip(cfg.rms_sigma * s, cfg.min_rms_m, cfg.max_rms_m))
    inlier = float(np.clip(cfg.inlier_sigma * s, cfg.min_rms_m, 2 * cfg.max_rms_m))
    lab = components(p, link_r)
    counts = np.bincount(lab)
    order = np.argsort(lab, kind="stable")
    starts = np.concatenate([[0], np.cumsum(counts)])
    fits = []
    for c in np.flatnonzero(counts >= min_points):
        comp = order[starts[c]:starts[c + 1]]
        for sub in split_component(p[comp], pn[comp], link_r, min_points, inlier, cfg.max_angle_deg,
                                   max_rms, seed=int(c), min_purity=cfg.min_purity):
            idx = comp[sub]
            cen, n, rms = fit_plane(p[idx])
            if ori.axial_angle_deg(n, set_normal) > cfg.max_angle_deg or rms > max_rms:
                continue
            fits.append(PlaneFit(idx=idx, centroid=cen, normal=n, rms=rms))
    fits = _merge_coplanar(p, fits, cfg.merge_angle_deg, cfg.merge_dist_m, cfg.merge_gap_m, max_rms)
    if cfg.seam_spacing_factor > 0:
        fits = [g for f in fits for g in split_at_seams(p, f, cfg.seam_spacing_factor * spacing, min_points)]
    out = []
    cell = cfg.outline_cell_factor * spacing
    for f in fits:
        e1, e2 = ori.plane_basis(f.normal)
        d = p[f.idx] - f.centroid
        uv = np.stack([d @ e1, d @ e2], axis=1)
        if curved(uv, d @ f.normal, cfg.max_bow_m, cfg.curved_radius_m, cfg.curved_sigma * s):
            continue
        if not outline:
            grid, _, used = plane_cells(uv, cell)
            f.area = cells_area(grid, used)
            if f.area >= cfg.min_area_m2:
                out.append(f)
            continue
        poly, area = outline_2d(uv, cfg.outline, cfg.outline_edge_factor * spacing, min_area=cfg.min_area_m2,
                                cell=cell)
        if area < cfg.min_area_m2 or len(poly) < 3:
            continue
        f.outline = f.centroid + poly[:, :1] * e1 + poly[:, 1:2] * e2
        f.area = area
        dd = poly[:, None, :] - poly[None, :, :]
        f.extent = float(np.sqrt((dd ** 2).sum(-1)).max())
        out.append(f)
    return out


def set_spacing(normal: np.ndarray, centroids: np.ndarray, same_plane_m: float = 0.05) -> float | None:
    """Normal spacing of a set: median gap between its planes' positions along the pole (m)."""
    if len(centroids) < 2:
        return None
    d = np.sort(centroids @ ori.unit(normal))
    gaps = np.diff(d)
    gaps = gaps[gaps > same_plane_m]
    return float(np.median(gaps)) if len(gaps) else None


def relabel_planes(normals: np.ndarray, areas: np.ndarray, labels: np.ndarray, max_angle_deg: float,
                   iterations: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Set means from planes and planes to sets, alternately.

    normals (P, 3), areas (P,), labels (P,) initial set per plane. Each set's mean is the
    area-weighted orientation-tensor mean of its planes' normals (as the ground truth of a
    fabric is defined: per face, not per scanned point); each plane then joins the
    axially nearest mean within ``max_angle_deg`` (-1 beyond). Returns (labels (P,),
    means (K, 3)) with K = the number of initial sets; a set left without planes keeps a
    NaN mean.
    """
    k = int(labels.max()) + 1 if len(labels) else 0

    def set_means(labels):
        means = np.full((k, 3), np.nan)
        for j in range(k):
            m = labels == j
            if m.any():
                means[j] = ori.orientation_tensor_mean(normals[m], areas[m])
        return means

    for _ in range(max(1, iterations)):
        means = set_means(labels)
        ok = np.isfinite(means[:, 0])
        if not ok.any():
            break
        lab = _assign(normals, means[ok], max_angle_deg)
        labels = np.where(lab >= 0, np.flatnonzero(ok)[np.maximum(lab, 0)], -1)
    return labels, set_means(labels)


def largest_joint_share(normals: np.ndarray, centroids: np.ndarray, areas: np.ndarray,
                        angle_deg: float = 10.0, offset_m: float = 0.1, tilt_deg: float = 1.0,
                        seeds: int = 64) -> float:
    """Share of the plane area that lies on one joint, the joint holding most: normals
    (P, 3) unit, centroids (P, 3) m, areas (P,) m2 of one set's planes. A plane is on the
    joint of plane i when its normal is within ``angle_deg`` of plane i's and its centroid
    within offset_m + d sin(tilt_deg) of that plane (d: distance between the centroids, for
    the fit's tilt far from a fragment). Measured from each of the ``seeds`` largest planes
    in turn (not by chaining neighbours, which would join parallel joints one spacing apart)."""
    a = np.asarray(areas, dtype=np.float64)
    if len(a) == 0 or a.sum() <= 0:
        return 0.0
    n, c = np.asarray(normals, dtype=np.float64), np.asarray(centroids, dtype=np.float64)
    best = 0.0
    for i in np.argsort(-a)[:seeds]:
        best = max(best, float(a[_on_joint(n, c, i, angle_deg, offset_m, tilt_deg)].sum()))
    return best / float(a.sum())


def _on_joint(n: np.ndarray, c: np.ndarray, i: int, angle_deg: float, offset_m: float, tilt_deg: float) -> np.ndarray:
    """(P,) bool: the planes (normals n (P, 3) unit, centroids c (P, 3) m) on plane i's joint
    (``largest_joint_share``)."""
    d = c - c[i]
    tol = offset_m + np.linalg.norm(d, axis=1) * np.sin(np.radians(tilt_deg))
    return (np.abs(d @ n[i]) <= tol) & (np.abs(n @ n[i]) >= np.cos(np.radians(angle_deg)))


def joint_groups(normals: np.ndarray, centroids: np.ndarray, areas: np.ndarray, angle_deg: float = 10.0,
                 offset_m: float = 0.1, tilt_deg: float = 1.0) -> np.ndarray:
    """(P,) int64 joint per plane: the largest plane not yet grouped and the ungrouped planes
    on its joint (``largest_joint_share``'s test) are one joint, and so on down by area."""
    n, c = np.asarray(normals, dtype=np.float64), np.asarray(centroids, dtype=np.float64)
    g = np.full(len(n), -1, np.int64)
    k = 0
    for i in np.argsort(-np.asarray(areas, dtype=np.float64), kind="stable"):
        if g[i] < 0:
            g[(g < 0) & _on_joint(n, c, i, angle_deg, offset_m, tilt_deg)] = k
            k += 1
    return g


def _weighted_mean(n: np.ndarray, a: np.ndarray, aw: np.ndarray, on: np.ndarray) -> np.ndarray:
    """Orientation-tensor mean (3,) of the planes ``on`` by their mean weights aw, by their
    areas a where all of those are 0 (``mixture_planes``)."""
    return ori.orientation_tensor_mean(n[on], aw[on] if aw[on].sum() > 1e-12 else a[on])


def joint_shares(normals: np.ndarray, centroids: np.ndarray, areas: np.ndarray) -> np.ndarray:
    """(J,) share of one set's plane area on each of its joints (``joint_groups``), largest
    first: normals (P, 3) unit, centroids (P, 3) m, areas (P,) m2; empty for no area."""
    a = np.asarray(areas, dtype=np.float64)
    if len(a) == 0 or a.sum() <= 0:
        return np.zeros(0)
    ja = np.bincount(joint_groups(normals, centroids, a), weights=a)
    return np.sort(ja)[::-1] / a.sum()


def persistent_joints(n: np.ndarray, centroids: np.ndarray, a: np.ndarray, aw: np.ndarray, comp: np.ndarray,
                      means: np.ndarray, share: float) -> np.ndarray:
    """Planes to sets, one persistent joint at a time: comp (P,) set per plane (-1 none) of
    sets with means (K, 3); n (P, 3) unit normals, centroids (P, 3), areas a and mean
    weights aw (P,). A joint (``joint_groups``) holding at least ``share`` of its set's plane
    area is one observation of the set's scatter however many planes it is exposed as, so it
    must not decide by a mean it pulled: it goes to the set whose mean is nearest its own,
    its own set's mean taken without it. Returns the new comp (P,)."""
    out = comp.copy()
    live = np.array([(comp == j).any() for j in range(len(means))])
    if live.sum() < 2:
        return out
    group = joint_groups(n, centroids, a)
    for j in np.flatnonzero(live):
        ink = comp == j
        for g in np.unique(group[ink]):
            on = ink & (group == g)
            if a[on].sum() < share * a[ink].sum() or on.sum() == ink.sum():
                continue
            mine = _weighted_mean(n, a, aw, on)
            ang = np.where(live, ori.axial_angle_deg(mine[None, :], means), np.inf)
            ang[j] = ori.axial_angle_deg(mine, _weighted_mean(n, a, aw, ink & ~on))
            out[on] = int(np.argmin(ang))
    return out


def surface_patches(xyz: np.ndarray, centroids: np.ndarray, normals: np.ndarray, areas: np.ndarray,
                    max_area_m2: float = 0.15, angle_deg: float = 8.0, scale_m: float = 1.0,
                    sample_share: float = 0.1, seed: int = 0, sample: tuple | None = None) -> np.ndarray:
    """(P,) bool: the planes that are small patches along the excavation surface.

    xyz (N, 3) processed cloud; centroids, normals (P, 3), areas (P,) m2. A plane under
    ``max_area_m2`` whose normal lies within ``angle_deg`` of the excavation surface's
    normal at its centroid (smallest principal axis of a seeded ``sample_share`` of the
    points within ``scale_m``) is such a patch: flat bits of broken rock on a
    smooth-blasted wall or the face. Joints cut the excavation at any angle; where one
    makes the surface itself it is a large face. ``sample``: ``cloud_sample(xyz,
    sample_share, seed)`` when the caller has it already."""
    small = np.flatnonzero(np.asarray(areas) < max_area_m2)
    flagged = np.zeros(len(areas), bool)
    if len(small):
        keep, tree = sample or cloud_sample(xyz, sample_share, seed)
        sub = xyz[keep]
        cos_a = np.cos(np.radians(angle_deg))
        for i, nb in zip(small, tree.query_ball_point(np.asarray(centroids)[small], scale_m)):
            if len(nb) < 10:
                continue
            q = sub[nb] - sub[nb].mean(axis=0)
            surf = np.linalg.eigh(q.T @ q)[1][:, 0]
            flagged[i] = abs(float(surf @ normals[i])) >= cos_a
    return flagged


def cloud_sample(xyz: np.ndarray, share: float, seed: int = 0):
    """A seeded ``share`` of the cloud (N, 3) for neighbourhood statistics at the plane
    scale -> (indices (M,), cKDTree over xyz[indices])."""
    from scipy.spatial import cKDTree

    keep = np.flatnonzero(np.random.default_rng(seed).random(len(xyz)) < share)
    return keep, cKDTree(xyz[keep])


def along_outline(outline: np.ndarray, step_m: float, max_points: int) -> np.ndarray:
    """Points (M, 3) spaced evenly along the closed polygon ``outline`` (V, 3), about
    ``step_m`` apart and at most ``max_points`` (a cell outline's vertices are its corners)."""
    ring = np.vstack([outline, outline[:1]])
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(ring, axis=0), axis=1))])
    if cum[-1] <= 0:
        return outline[:1]
    at = np.linspace(0.0, cum[-1], min(max_points, max(3, int(np.ceil(cum[-1] / step_m)))), endpoint=False)
    return np.stack([np.interp(at, cum, ring[:, k]) for k in range(3)], axis=1)


def edge_sharpness(xyz: np.ndarray, curvature: np.ndarray, fits: list, radius_m: float,
                   sample_share: float = 0.1, max_points: int = 40, min_points: int = 10,
                   seed: int = 0, sample: tuple | None = None) -> tuple[np.ndarray, np.ndarray]:
    """How much more curved the surface along each plane's outline is than the plane.

    xyz (N, 3) processed cloud (local frame), curvature (N,) its lambda3 / sum(lambda) at
    the support radius; fits: PlaneFit with global ``idx`` and an ``outline`` (V, 3). Over
    a seeded ``sample_share`` of the cloud: the median curvature of the points within
    ``radius_m`` of up to ``max_points`` points spaced evenly along the outline (the
    plane's own left out), over the median curvature of the plane's own points. A joint
    face ends at an edge (another joint, a step, broken rock) whose points straddle two
    surfaces; a sprayed liner rounds its edges, so the ratio stays near 1-2.
    -> (sharpness (P,), own median curvature (P,)); NaN where fewer than ``min_points``
    points lie along the outline or on the plane. ``sample``: ``cloud_sample(xyz,
    sample_share, seed)`` when the caller has it already."""
    keep, tree = sample or cloud_sample(xyz, sample_share, seed)
    owner = np.full(len(xyz), -1, dtype=np.int64)
    for i, f in enumerate(fits):
        owner[f.idx] = i
    owner, curv = owner[keep], curvature[keep]
    order = np.argsort(owner, kind="stable")
    bounds = np.searchsorted(owner[order], np.arange(len(fits) + 1))
    sharp, own = np.full(len(fits), np.nan), np.full(len(fits), np.nan)
    todo = [i for i, f in enumerate(fits) if f.outline is not None and len(f.outline)
            and bounds[i + 1] - bounds[i] >= min_points]
    pts = [along_outline(fits[i].outline, radius_m, max_points) for i in todo]
    if not todo:
        return sharp, own
    hits = tree.query_ball_point(np.concatenate(pts), radius_m, workers=-1)  # one query for all planes
    ends = np.cumsum([len(p) for p in pts])
    for i, a, b in zip(todo, np.concatenate([[0], ends[:-1]]), ends):
        mine = order[bounds[i]:bounds[i + 1]]
        nb = np.unique(np.concatenate(hits[a:b]).astype(np.int64))
        nb = nb[owner[nb] != i]
        if len(nb) < min_points:
            continue
        own[i] = float(np.median(curv[mine]))
        sharp[i] = float(np.median(curv[nb])) / max(own[i], 1e-9)
    return sharp, own


def rounded_planes(sharp: np.ndarray, own: np.ndarray, min_sharpness: float, max_own_curvature: float) -> np.ndarray:
    """(P,) bool: the planes that end in rounded edges, from ``edge_sharpness``'s sharpness
    and own curvature (P,): sharpness under ``min_sharpness`` where the plane's own
    curvature is at most ``max_own_curvature``; NaN (nothing measured) is not rounded."""
    with np.errstate(invalid="ignore"):
        return (np.asarray(sharp) < min_sharpness) & (np.asarray(own) <= max_own_curvature)


def rounded_share(sharp: np.ndarray, own: np.ndarray, areas: np.ndarray, labels: np.ndarray, nsets: int,
                  min_sharpness: float, max_own_curvature: float) -> np.ndarray:
    """(K,) share of each set's plane area on planes that end in rounded edges: sharp (P,)
    under ``min_sharpness`` where their own curvature own (P,) is at most
    ``max_own_curvature`` (noisier planes, and those with nothing measured along their
    outline, count as not rounded). areas (P,) m2, labels (P,) set per plane, -1 none."""
    return _set_share(rounded_planes(sharp, own, min_sharpness, max_own_curvature), labels, nsets, areas)


def _set_share(flag: np.ndarray, labels: np.ndarray, nsets: int, areas: np.ndarray | None = None) -> np.ndarray:
    """(K,) share of each set's planes (labels (P,), -1 none) that are flagged (P,) bool, by
    count, or by area with areas (P,); 0 for a set without planes."""
    labels = np.asarray(labels)
    on = labels >= 0
    w = np.ones(len(labels)) if areas is None else np.asarray(areas, dtype=np.float64)
    hit = on & np.asarray(flag, bool)
    total = np.bincount(labels[on], weights=w[on], minlength=nsets)[:nsets]
    part = np.bincount(labels[hit], weights=w[hit], minlength=nsets)[:nsets]
    return np.where(total > 0, part / np.where(total > 0, total, 1.0), 0.0)


def surface_patch_share(patch: np.ndarray, labels: np.ndarray, nsets: int, areas: np.ndarray | None = None) -> np.ndarray:
    """(K,) share of each set's planes that are ``surface_patches`` (patch (P,) bool,
    labels (P,) set per plane, -1 none); with areas (P,) m2 the share of its plane area."""
    return _set_share(patch, labels, nsets, areas)


def mixture_planes(normals: np.ndarray, areas: np.ndarray, labels: np.ndarray, max_angle_deg: float,
                   iterations: int = 30, background: float = 0.1,
                   kappa_range: tuple[float, float] = (5.0, 100.0), merge_spread: float = 0.0,
                   centroids: np.ndarray | None = None, single_joint_share: float = 0.8,
                   single_joint_merge_deg: float = 30.0, tentative: np.ndarray | None = None,
                   tentative_min_deg: float = 30.0, mean_weight: np.ndarray | None = None,
                   persistent_joint_share: float = 1.0, two_joint_share: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Set means from planes by EM over a mixture of axial Fisher sets and a uniform
    background, then planes to sets.

    normals (P, 3), areas (P,) m2, labels (P,) initial set per plane (-1 none). Two sets
    whose cones touch (e.g. 64/114 and 38/108, with different scatter) share their border
    planes by likelihood, not by the bisector, so neither mean is dragged toward the
    other; scattered planes of no set fall to the background. Planes are weighted by
    area (a fabric's ground truth is area-weighted per face). Each set k has mean mu_k,
    concentration kappa_k (from its weighted resultant, ~1/(1 - Rbar)) and share pi_k;
    density ~ kappa/(2 pi) exp(kappa (|n.mu| - 1)) on the lower hemisphere, the background
    1/(2 pi). ``kappa_range`` bounds kappa: with no upper bound one large, tight joint
    gives its set a narrow cone and the set's other joints go to a neighbour (measured on
    the paper-fabric drives 201-203: mean |ddip| 1.82/3.85/1.13 deg uncapped, 1.47/3.89/1.17
    at 100). With ``merge_spread`` > 0, two sets whose means are closer than
    merge_spread x (theta_a + theta_b), theta = 81 deg / sqrt(kappa) the angle holding 63 %
    of a Fisher set, are one set whose layers scatter widely (e.g. 75/308 and 60/308 on
    drive 201, one simulated set of K 60): the smaller joins the larger and EM runs again.
    With ``centroids`` (P, 3) and ``single_joint_share`` < 1, a set one joint makes (one
    joint holds more than that share of its plane area, ``largest_joint_share``) is no
    set: a set is a family of parallel joints, and one persistent joint exposed along the
    drive, fragmented into many planes, otherwise takes a tight set of its own beside the
    set it belongs to (drive 202: a 12 m2 joint at 26/125 split 38/108 into 26/125 and
    49/105). After EM its planes join the nearest set within ``single_joint_merge_deg``
    that is not a lone joint too (none: it stays a set); EM with the two as one component
    would leave the joint's planes beyond that set's cone. So is a set whose two largest
    joints (``joint_shares``) hold more than ``two_joint_share`` of its area (bedding drive
    304: two persistent joints of the 60/110 set, 18 deg off it, 97 % of a 69.8/92.6 set's
    area; real sets on drives 201-204, 206 and 301-305 hold at most 84 % on two joints).
    ``tentative`` (K,) bool marks
    the sets found only among the poles no other set took (``cluster_poles``): one whose
    mean ends within ``tentative_min_deg`` of a set that is not tentative took that set's
    planes (drive 1082: a sub-horizontal candidate from the crown's broken rock ended at
    22/129, beside the 32/108 set) and its planes join that set likewise.
    ``mean_weight`` (P,) in 0..1 scales each plane's area in the set means and
    concentrations only (not in the shares, so which sets exist and which planes are
    likelier in which set still go by area): 0 for a plane that ends in rounded edges,
    a sprayed liner over a joint's face rather than the face (bedding drive 303: such
    planes pulled the 83/020 set 2.5 deg off its scanned faces). A set whose planes all
    have weight 0 keeps the area-weighted mean. With ``centroids`` and
    ``persistent_joint_share`` < 1, a joint holding at least that share of its set's plane
    area then joins the set nearest it by the means without it (``persistent_joints``;
    drive 202: a persistent 55/107 joint, a third of the 64/114 set's area, had pulled the
    38/108 set's mean to itself, 4.7 deg off both sets).
    Returns (labels (P,): the most likely set, -1 for the background or beyond
    ``max_angle_deg`` of its mean; means (K, 3), NaN for a set left without weight or
    merged into another; a set a lone or persistent joint joined or left has the
    area-weighted mean of its planes).
    """
    labels, means = relabel_planes(normals, areas, labels, max_angle_deg, iterations=1)
    k = len(means)
    live = np.isfinite(means[:, 0])
    if not live.any() or len(normals) < 2:
        return labels, means
    n = ori.unit(np.asarray(normals, dtype=np.float64))
    a = np.asarray(areas, dtype=np.float64)
    a = a / max(a.sum(), 1e-12)
    aw = a if mean_weight is None else a * np.clip(np.asarray(mean_weight, dtype=np.float64), 0.0, 1.0)
    M = means[live].copy()
    kap = np.full(len(M), 50.0)
    share = np.full(len(M) + 1, (1.0 - background) / len(M))
    share[-1] = background
    for j, kk in enumerate(np.flatnonzero(live)):
        m = labels == kk
        if m.sum() >= 2:
            kap[j] = np.clip(ori.fisher_stats(n[m], M[j])[0], *kappa_range)

    def log_density():  # (P, K) log share x density of each set, (P,) of the background
        c = np.abs(n @ M.T)
        return (np.log(share[:-1]) + np.log(kap / (2 * np.pi)) + kap * (c - 1.0), c,
                np.full(len(n), np.log(share[-1] / (2 * np.pi))))

    def em():
        nonlocal share
        for _ in range(iterations):
            lp, _, lb = log_density()
            logp = np.concatenate([lp, lb[:, None]], axis=1)
            logp -= logp.max(axis=1, keepdims=True)
            r = np.exp(logp)
            r /= r.sum(axis=1, keepdims=True)
            w = r * a[:, None]  # (P, K + 1)
            share = np.clip(w.sum(axis=0), 1e-9, None)
            share /= share.sum()
            wm = w if aw is a else r * aw[:, None]
            for j in range(len(M)):
                wj = wm[:, j] if wm[:, j].sum() > 1e-9 else w[:, j]
                if wj.sum() <= 1e-9:
                    continue
                M[j] = ori.orientation_tensor_mean(n, wj)
                rbar = float((wj * np.abs(n @ M[j])).sum() / wj.sum())
                kap[j] = np.clip(1.0 / max(1.0 - rbar, 1e-9), *kappa_range)

    ids = np.flatnonzero(live)
    em()
    while merge_spread > 0 and len(M) > 1:
        theta = 81.0 / np.sqrt(kap)
        ang = ori.axial_angle_deg(M[:, None, :], M[None, :, :])
        close = ang < merge_spread * (theta[:, None] + theta[None, :])
        np.fill_diagonal(close, False)
        if not close.any():
            break
        j, l = np.unravel_index(np.argmin(np.where(close, ang, np.inf)), ang.shape)
        small = l if share[l] < share[j] else j
        big = j if small == l else l
        share[big] += share[small]
        keep = np.arange(len(M)) != small
        M, kap, ids = M[keep], kap[keep], ids[keep]
        share = np.append(share[:-1][keep], share[-1])
        em()
    logp, c, lb = log_density()
    best = np.argmax(logp, axis=1)
    bg = lb > logp.max(axis=1)
    far = c[np.arange(len(n)), best] < np.cos(np.radians(max_angle_deg))
    comp = np.where(bg | far, -1, best)  # (P,) component per plane
    target = np.arange(len(M))  # planes of a lone joint or a drifted candidate go to the
    if len(M) > 1:  # nearest set (not EM again)
        ang = ori.axial_angle_deg(M[:, None, :], M[None, :, :])
        np.fill_diagonal(ang, np.inf)
        lone = np.zeros(len(M), bool)
        if centroids is not None and single_joint_share < 1:
            for j in range(len(M)):
                m = comp == j
                lone[j] = m.any() and (largest_joint_share(n[m], centroids[m], a[m]) > single_joint_share
                                       or two_joint_share < 1
                                       and joint_shares(n[m], centroids[m], a[m])[:2].sum() > two_joint_share)
        tent = np.zeros(len(M), bool) if tentative is None else np.asarray(tentative, bool)[ids]
        reach = np.where(lone, single_joint_merge_deg, np.where(tent, tentative_min_deg, -1.0))  # (K,) deg
        for j in np.flatnonzero(reach > 0):
            cand = np.flatnonzero(~lone & ~tent & (ang[j] < reach[j]))
            if len(cand):
                target[j] = cand[np.argmin(ang[j, cand])]
    comp = np.where(comp >= 0, target[np.maximum(comp, 0)], -1)
    changed = np.array([(target == j).sum() > 1 for j in range(len(M))])
    if centroids is not None and persistent_joint_share < 1:
        moved = persistent_joints(n, centroids, a, aw, comp, M, persistent_joint_share)
        diff = moved != comp
        changed[comp[diff]] = changed[moved[diff]] = True  # the sets a joint left and joined
        comp = moved
    out = np.where(comp >= 0, ids[np.maximum(comp, 0)], -1)
    means = np.full((k, 3), np.nan)
    for j, kk in enumerate(ids):
        if (comp == j).any():
            means[kk] = ori.upward(_weighted_mean(n, a, aw, comp == j) if changed[j] else M[j])
    return out, means


_WORKER_ARRAYS: tuple = ()  # (xyz (N, 3), normals (N, 3)) in a pool worker (``_worker_init``)


def _set_planes_job(args, arrays: tuple | None = None) -> list[PlaneFit]:
    """``set_planes`` on one set's packed arguments, on one BLAS thread. The set's points
    come as indices into ``arrays`` = (xyz (N, 3), normals (N, 3)); in a pool worker
    those are the arrays it inherited (``_worker_init``)."""
    from threadpoolctl import threadpool_limits

    members, mean, cfg, link_r, min_pts, ps, sigma, outline = args
    xyz, normals = _WORKER_ARRAYS if arrays is None else arrays
    with threadpool_limits(1):
        return set_planes(xyz[members], mean, cfg, link_r, min_pts, ps, pn=normals[members], sigma=sigma,
                          outline=outline)


def _worker_init(parent_pid: int, arrays: tuple) -> None:
    """Pool worker initializer: keep the parent's point arrays (inherited by the fork, not
    pickled: a job then carries only its set's indices) and die with the parent."""
    global _WORKER_ARRAYS
    _WORKER_ARRAYS = arrays
    _die_with_parent(parent_pid)


def _die_with_parent(parent_pid: int) -> None:
    """SIGKILL this process when its parent dies (Linux PR_SET_PDEATHSIG), e.g. a service
    worker killed for ignoring a cancel."""
    import ctypes
    import signal

    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL))  # 1 = PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # not Linux: the worker ends when its task pipe closes
        pass
    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        os._exit(1)


class _SetPool:
    """Runs the sets' plane extraction side by side: in ``workers`` processes (0: one per
    usable core) when there are at least ``min_parallel`` plane-member points, else in this
    process. The sets are independent and the work is mostly small numpy calls under the
    GIL, so threads do not help. Workers are forked: no re-import of the caller's main
    module (spawn and forkserver would re-run an unguarded script) and ``arrays`` (xyz
    (N, 3), normals (N, 3)) are shared copy-on-write, so a job sends only its set's point
    indices; a worker runs only serial numpy/scipy/numba code, none of the thread pools
    (numba parallel, OpenMP) that are unsafe after a fork."""

    def __init__(self, workers: int, arrays: tuple, min_parallel: int = 300_000, n_points: int | None = None):
        n = workers if workers and workers > 0 else len(os.sched_getaffinity(0))
        self.arrays = arrays
        self.n = n if (len(arrays[0]) if n_points is None else n_points) >= min_parallel else 1
        self._ex = None
        self._daemonic = None  # this process, when it is daemonic (its flag is lifted meanwhile)

    def __enter__(self) -> "_SetPool":
        if self.n > 1:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor

            # the service runs pipelines in daemonic worker processes, which multiprocessing
            # forbids to start children; ours are killed when this process dies
            # (``_die_with_parent``), so they cannot outlive it
            me = mp.current_process()
            if me.daemon:
                self._daemonic, me.daemon = me, False
            self._ex = ProcessPoolExecutor(self.n, mp_context=mp.get_context("fork"),
                                           initializer=_worker_init, initargs=(os.getpid(), self.arrays))
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if self._ex is not None:
            self._ex.shutdown(wait=exc_type is None, cancel_futures=True)
        if self._daemonic is not None:
            self._daemonic.daemon = True

    def map_sets(self, jobs: dict, check_cancel):
        """Yield (set, fits) for packed ``_set_planes_job`` arguments per set, largest set
        first (so the longest job starts at once); ``check_cancel`` runs between sets."""
        order = sorted(jobs, key=lambda k: -len(jobs[k][0]))
        if self._ex is None:
            for k in order:
                check_cancel()
                yield k, _set_planes_job(jobs[k], self.arrays)
            return
        from concurrent.futures import as_completed

        futures = {self._ex.submit(_set_planes_job, jobs[k]): k for k in order}
        for fut in as_completed(futures):
            check_cancel()
            yield futures[fut], fut.result()


def _members(label: np.ndarray, keys: np.ndarray) -> dict[int, np.ndarray]:
    """Indices (ascending) of the entries of label (N,) equal to each key -> {key: (M,)};
    one stable sort instead of a pass over label per key."""
    order = np.argsort(label, kind="stable")
    sorted_label = label[order]
    lo = np.searchsorted(sorted_label, keys, side="left")
    hi = np.searchsorted(sorted_label, keys, side="right")
    return {int(k): order[a:b] for k, a, b in zip(keys, lo, hi)}


def _patches(xyz: np.ndarray, fits: list, areas: np.ndarray, cfg, sample: tuple | None = None) -> np.ndarray:
    """``surface_patches`` of the fitted planes with cfg's options -> (P,) bool."""
    return surface_patches(xyz, np.array([f.centroid for f in fits]), np.array([f.normal for f in fits]), areas,
                           cfg.surface_patch_area_m2, cfg.surface_patch_angle_deg, cfg.surface_scale_m,
                           sample=sample)


def _plane_passes(ctx, cfg, pool, means, flat, link_r, min_pts, ps, sigma, sample, radius):
    """The plane extraction passes of ``planes_stage`` -> (fits, set label per fit (P,),
    fit areas (P,), set means from the planes (K, 3), NaN for a set without planes,
    ``edge_sharpness`` of the fits or None where not measured).

    Pass 1 grows planes about the pole-cluster means; later passes about the means of the
    planes found (cluster means lean towards the excavation surface, whose broken rock is
    planar too, and the cones about them cut off part of a set). Sets run in ``pool``.
    In the last pass (the one with outlines) planes that end in rounded edges weigh
    ``cfg.rounded_plane_weight`` of their area in the set means. ``sample``:
    ``cloud_sample(ctx.xyz, 0.1)``, needed for that; ``radius`` (m) the support radius the
    edges are measured at."""
    xyz, nsets = ctx.xyz, len(means)
    passes = max(1, cfg.passes)
    tentative = ctx.extra.get("residual_sets")
    if tentative is not None and len(tentative) != nsets:
        tentative = None
    f_idx = np.flatnonzero(flat)
    edges = None
    for it in range(passes):
        grown = np.full(len(xyz), -1, dtype=np.int32)
        ok = np.flatnonzero(np.isfinite(means[:, 0]))
        if len(ok) == 0:  # no set (e.g. a scan with no planar rock): no planes
            return [], np.zeros(0, dtype=np.int64), np.zeros(0), np.full((nsets, 3), np.nan), None
        lab0 = _assign(ctx.normals[f_idx], means[ok], cfg.grow_angle_deg)
        grown[f_idx] = np.where(lab0 >= 0, ok[np.maximum(lab0, 0)], -1)
        members = _members(grown, ok)
        last = it == passes - 1  # only the final planes need outlines
        lr, mp, sp = link_r, min_pts, ps
        if not last and cfg.first_pass_share < 1:  # means only: a seeded share of the points
            rng = np.random.default_rng(it)
            members = {k: m[rng.random(len(m)) < cfg.first_pass_share] for k, m in members.items()}
            dens = np.sqrt(1.0 / cfg.first_pass_share)  # spacing grows by this
            lr, mp, sp = link_r * dens, max(10, int(round(min_pts * cfg.first_pass_share))), ps * dens
        jobs = {k: (m, means[k], cfg, lr, mp, sp, sigma, last) for k, m in members.items()}
        found_by_set: dict[int, list[PlaneFit]] = {}
        for k, found in pool.map_sets(jobs, ctx.check_cancel):
            for f in found:
                f.idx = members[k][f.idx]  # global point indices from here on
            found_by_set[k] = found
            ctx.progress("joint_planes", (it + len(found_by_set) / max(len(jobs), 1)) / passes,
                         f"planes of set {k}, pass {it + 1}")
        # set order, not completion order: the result does not depend on the workers
        fits = [f for k in sorted(found_by_set) for f in found_by_set[k]]
        first = [k for k in sorted(found_by_set) for _ in found_by_set[k]]
        if not fits:
            return [], np.zeros(0, dtype=np.int64), np.zeros(0), np.full((nsets, 3), np.nan), None
        pn = np.array([f.normal for f in fits])
        pa = np.array([f.area for f in fits])
        weight = None
        if last and sample is not None and ctx.curvature is not None and min(cfg.rounded_plane_weight,
                                                                             cfg.max_rounded_share) < 1:
            edges = edge_sharpness(xyz, ctx.curvature, fits, radius, sample=sample)
            if cfg.rounded_plane_weight < 1:
                rounded = rounded_planes(*edges, cfg.min_edge_sharpness, cfg.edge_max_plane_curvature)
                weight = np.where(rounded, cfg.rounded_plane_weight, 1.0)
        lab, pmeans = mixture_planes(pn, pa, np.array(first), cfg.max_angle_deg, cfg.relabel_iterations,
                                     cfg.background_share, (5.0, cfg.set_max_kappa), cfg.set_merge_spread,
                                     np.array([f.centroid for f in fits]), cfg.single_joint_share,
                                     cfg.single_joint_merge_deg, tentative, cfg.candidate_min_deg, weight,
                                     cfg.persistent_joint_share, cfg.two_joint_share)
        if len(pmeans) < nsets:
            pmeans = np.concatenate([pmeans, np.full((nsets - len(pmeans), 3), np.nan)])
        means = pmeans
    return fits, lab, pa, pmeans, edges


def planes_stage(ctx, cfg) -> None:
    """Joint planes per set: ctx.plane_id (N,), result.planes; set plane_count, spacing_m,
    persistence_m, plane_fisher_k, plane_alpha95_deg. Sets are re-estimated from their
    planes (``mixture_planes``); sets without planes, or whose planes cover less than
    cfg.min_set_area_share of all plane area, or more than cfg.surface_patch_share of
    whose planes, holding more than cfg.surface_patch_area_share of its plane area, are
    small patches along the excavation surface (``surface_patch_share``),
    or more than cfg.max_rounded_share of whose plane area is on planes that end in rounded
    edges (``edge_sharpness``, ``rounded_share``: a sprayed liner), are dropped (and the
    rest renumbered by plane area)."""
    from compute.errors import InputError
    from compute.model import Plane

    if ctx.set_id is None or ctx.result.sets is None:
        raise InputError("joint planes need joint sets (the joint_sets stage did not run)")
    xyz, ps = ctx.xyz, float(ctx.spacing or 0.012)
    r = float(ctx.radius or 0.058)
    link_r = cfg.link_radius_m or r
    # minimum size: the paper's points at its spacing, scaled to the same area at ours
    min_pts = max(10, int(round(cfg.min_points * (cfg.paper_spacing_m / ps) ** 2)))
    nsets = len(ctx.result.sets)
    # plane members: the set's planar points plus the other flat points (curvature below
    # grow_curvature; planarity is low on voxel-aliased flat patches) whose normals are
    # nearest that set mean within grow_angle_deg
    sigma = noise_floor(ctx.eigenvalues, ctx.planarity) if ctx.eigenvalues is not None else None
    ctx.extra["noise_sigma_m"] = sigma
    flat = (ctx.curvature < cfg.grow_curvature) | (ctx.set_id >= 0)
    means = np.array([s.normal for s in ctx.result.sets]).reshape(-1, 3)
    # the patch and edge tests' seeded 10 % of the cloud
    tests = min(cfg.surface_patch_share, cfg.max_rounded_share, cfg.rounded_plane_weight) < 1
    sample = cloud_sample(xyz, 0.1) if tests and len(xyz) else None
    with _SetPool(cfg.workers, (xyz, ctx.normals), cfg.parallel_min_points, n_points=int(flat.sum())) as pool:
        fits, lab, pa, pmeans, edges = _plane_passes(ctx, cfg, pool, means, flat, link_r, min_pts, ps, sigma,
                                                     sample, r)
    area = np.array([pa[lab == k].sum() for k in range(nsets)]) if fits else np.zeros(nsets)
    largest = np.array([pa[lab == k].max(initial=0.0) for k in range(nsets)]) if fits else np.zeros(nsets)
    total = float(area.sum())
    keep = [k for k in np.argsort(-area, kind="stable")
            if area[k] > 0 and area[k] >= cfg.min_set_area_share * total
            and largest[k] >= cfg.min_set_plane_area_m2]
    patches = []
    if fits and cfg.surface_patch_share < 1 and keep:
        patch = _patches(xyz, fits, pa, cfg, sample)
        share, area_share = surface_patch_share(patch, lab, nsets), surface_patch_share(patch, lab, nsets, pa)
        patches = [k for k in keep if share[k] > cfg.surface_patch_share and area_share[k] > cfg.surface_patch_area_share]
        keep = [k for k in keep if k not in patches]
    rounded = []
    if fits and cfg.max_rounded_share < 1 and keep and edges is not None:
        share = rounded_share(*edges, pa, lab, nsets, cfg.min_edge_sharpness, cfg.edge_max_plane_curvature)
        rounded = [(k, share[k]) for k in keep if share[k] > cfg.max_rounded_share]
        keep = [k for k in keep if share[k] <= cfg.max_rounded_share]
    plane_id = np.full(len(xyz), -1, dtype=np.int32)
    new_set_id = np.full(len(xyz), -1, dtype=np.int32)
    sets, planes = [], []
    for k, old in enumerate(keep):
        mine = [fits[i] for i in np.flatnonzero(lab == old)]
        in_planes = np.concatenate([f.idx for f in mine])
        js = make_set(k, ctx.normals[in_planes], pmeans[old])
        if len(mine) >= 2:
            pk, pa95 = ori.fisher_stats(np.array([f.normal for f in mine]), pmeans[old])
            js.plane_fisher_k = round(pk, 3) if np.isfinite(pk) else None
            js.plane_alpha95_deg = round(pa95, 4)
        new_set_id[in_planes] = k
        for f in mine:
            pid = len(planes)
            plane_id[f.idx] = pid
            dip, dd = ori.normal_to_dip_dd(f.normal)
            planes.append(Plane(
                id=pid, set_id=k, centroid=ctx.to_input_frame(f.centroid).tolist(),
                normal=[float(v) for v in f.normal], dip_deg=round(float(dip), 3),
                dip_direction_deg=round(float(dd), 3), point_count=int(len(f.idx)),
                area_m2=round(f.area, 4), outline=ctx.to_input_frame(f.outline).round(4).tolist()))
        js.plane_count = len(mine)
        js.spacing_m = set_spacing(np.array(js.normal), np.array([f.centroid for f in mine]))
        js.persistence_m = round(float(np.mean([f.extent for f in mine])), 3)
        sets.append(js)
    for k in patches:
        dip, dd = ori.normal_to_dip_dd(pmeans[k])
        ctx.result.messages.append(
            f"pole cluster {float(dip):.0f}/{float(dd):03.0f} dropped: over {cfg.surface_patch_share:.0%} of its "
            f"planes, and over {cfg.surface_patch_area_share:.0%} of its plane area, are patches under "
            f"{cfg.surface_patch_area_m2} m2 along the excavation surface (wall or face texture, not a joint set)")
    for k, share in rounded:
        dip, dd = ori.normal_to_dip_dd(pmeans[k])
        ctx.result.messages.append(
            f"pole cluster {float(dip):.0f}/{float(dd):03.0f} dropped: {share:.0%} of its plane area is on planes "
            f"that end in rounded edges (the surface along their outlines under {cfg.min_edge_sharpness:g} x as "
            f"curved as the plane, where a joint face ends at an edge): a sprayed liner or another smooth "
            f"surface, not a joint set")
    dropped = nsets - len(sets) - len(patches) - len(rounded)
    if dropped:
        ctx.result.messages.append(
            f"{dropped} pole cluster(s) dropped: no joint plane of at least {min_pts} points, or "
            f"their planes cover less than {cfg.min_set_area_share:.0%} of the plane area, or none is "
            f"{cfg.min_set_plane_area_m2} m2 (not a joint set), or merged into a set within their "
            f"joint spread")
    if nsets and not sets:
        ctx.result.messages.append("no joint sets: no planar rock face found (e.g. all shotcrete)")
    ctx.set_id, ctx.plane_id = new_set_id, plane_id
    ctx.result.sets, ctx.result.planes = sets, planes
