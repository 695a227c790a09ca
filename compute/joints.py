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
alpha shape (or the convex hull) of its points on the plane.

All arrays are in the local frame (metres); results are converted with ctx.to_input_frame.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from compute import orientation as ori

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
    """Label of the axially nearest mean within ``max_angle_deg``, else -1. n (N,3), means (K,3)."""
    if len(means) == 0:
        return np.full(len(n), -1, dtype=np.int32)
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


def cluster_poles(normals: np.ndarray, cfg, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Joint sets from unit normals (N, 3) of planar points.

    Returns (means (K, 3) upward unit, labels (N,) int32 in 0..K-1 or -1), sets ordered by
    size. HDBSCAN runs on at most ``cfg.max_cluster_points`` randomly sampled normals.
    """
    import fast_hdbscan

    n = ori.unit(np.asarray(normals, dtype=np.float64))
    N = len(n)
    rng = np.random.default_rng(seed)
    sub = n if N <= cfg.max_cluster_points else n[rng.choice(N, cfg.max_cluster_points, replace=False)]
    mcs, ms = scaled_cluster_params(len(sub), cfg)
    if len(sub) < max(2 * ms, mcs):
        return np.zeros((0, 3)), np.full(N, -1, dtype=np.int32)
    lab = fast_hdbscan.HDBSCAN(min_cluster_size=mcs, min_samples=ms,
                               cluster_selection_method=cfg.cluster_selection).fit_predict(axial_embedding(sub))
    means, sizes = [], []
    for k in range(lab.max() + 1):
        m = lab == k
        if m.sum() >= 3:
            means.append(ori.orientation_tensor_mean(sub[m]))
            sizes.append(int(m.sum()))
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
    counts = np.bincount(labels[labels >= 0], minlength=len(M))
    order = np.argsort(-counts, kind="stable")
    order = order[counts[order] >= mcs // 2] if len(order) else order
    remap = np.full(len(M) + 1, -1, dtype=np.int32)
    remap[order] = np.arange(len(order), dtype=np.int32)
    return ori.upward(M[order]).reshape(-1, 3), remap[labels]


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
    means, lab = cluster_poles(ctx.normals[planar], cfg)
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


def components(xyz: np.ndarray, link_r: float) -> np.ndarray:
    """Connected components of points (M, 3) linked within ``link_r`` m -> labels (M,)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    if len(xyz) == 0:
        return np.zeros(0, dtype=np.int64)
    pairs = cKDTree(xyz).query_pairs(link_r, output_type="ndarray")
    g = coo_matrix((np.ones(len(pairs), dtype=np.int8), (pairs[:, 0], pairs[:, 1])),
                   shape=(len(xyz), len(xyz)))
    return connected_components(g, directed=False)[1]


def fit_plane(p: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares plane of points (M, 3) -> (centroid, upward unit normal, rms residual m)."""
    c = p.mean(axis=0)
    w, v = np.linalg.eigh(np.cov((p - c).T, bias=True))
    return c, ori.upward(v[:, 0]), float(np.sqrt(max(w[0], 0.0)))


def bow(uv: np.ndarray, h: np.ndarray) -> float:
    """Bow (m) of a patch: sagitta of its best-fit quadric over its extent.

    uv (M, 2) in-plane coordinates, h (M,) offsets from the fitted plane. A flat, rough
    joint face has a small bow at any size; a curved smooth surface (shotcrete over the
    arched back) bows by ~w^2 / 2R over a half-width w.
    """
    if len(uv) < 12:
        return 0.0
    u, v = uv[:, 0], uv[:, 1]
    A = np.stack([u * u, u * v, v * v, u, v, np.ones_like(u)], axis=1)
    coef, *_ = np.linalg.lstsq(A, h, rcond=None)
    k = np.linalg.eigvalsh(np.array([[2 * coef[0], coef[1]], [coef[1], 2 * coef[2]]]))
    w = 0.5 * float(np.ptp(uv, axis=0).max())
    return float(np.abs(k).max() * w * w / 2.0)


def _basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = ori.unit(np.cross(n, a))
    return e1, np.cross(n, e1)


def outline_2d(uv: np.ndarray, method: str = "concave", max_edge: float = 0.05,
               max_vertices: int = 200) -> tuple[np.ndarray, float]:
    """Outline polygon (V, 2) and area (m2) of points on a plane (M, 2).

    ``concave``: boundary of the alpha shape (Delaunay triangles whose edges are all
    <= ``max_edge``), the longest boundary loop, area = sum of kept triangles.
    ``convex``: the convex hull. Degenerate input gives the convex hull or an empty outline.
    """
    from scipy.spatial import ConvexHull, Delaunay, QhullError

    if len(uv) < 3:
        return np.zeros((0, 2)), 0.0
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


def _longest_boundary_loop(tris: np.ndarray) -> np.ndarray:
    """Vertex indices of the longest closed boundary loop of a triangle set (T, 3)."""
    e = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]])
    key = np.sort(e, axis=1)
    _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    bnd = e[cnt[inv.ravel()] == 1]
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
                    gap_m: float) -> list[PlaneFit]:
    """Union fragments of one face: normals within ``angle_deg``, each centroid within
    ``dist_m`` of the other's plane, and point sets closer than ``gap_m``."""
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
    trees: dict[int, object] = {}
    for i in range(k):
        for j in range(i + 1, k):
            if np.any(lo[j] > hi[i] + gap_m) or np.any(lo[i] > hi[j] + gap_m):
                continue
            fi, fj = fits[i], fits[j]
            if ori.axial_angle_deg(fi.normal, fj.normal) > angle_deg:
                continue
            if abs((fj.centroid - fi.centroid) @ fi.normal) > dist_m or \
                    abs((fi.centroid - fj.centroid) @ fj.normal) > dist_m:
                continue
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
        out.append(PlaneFit(idx=idx, centroid=c, normal=n, rms=rms))
    return out


def set_planes(p: np.ndarray, set_normal: np.ndarray, cfg, link_r: float, min_points: int,
               spacing: float) -> list[PlaneFit]:
    """Planes of one set from its points (M, 3): components, fits, checks, merge, outlines."""
    lab = components(p, link_r)
    counts = np.bincount(lab)
    order = np.argsort(lab, kind="stable")
    starts = np.concatenate([[0], np.cumsum(counts)])
    fits = []
    for c in np.flatnonzero(counts >= min_points):
        idx = order[starts[c]:starts[c + 1]]
        cen, n, rms = fit_plane(p[idx])
        if ori.axial_angle_deg(n, set_normal) > cfg.max_angle_deg or rms > cfg.max_rms_m:
            continue
        fits.append(PlaneFit(idx=idx, centroid=cen, normal=n, rms=rms))
    fits = _merge_coplanar(p, fits, cfg.merge_angle_deg, cfg.merge_dist_m, cfg.merge_gap_m)
    out = []
    for f in fits:
        e1, e2 = _basis(f.normal)
        d = p[f.idx] - f.centroid
        uv = np.stack([d @ e1, d @ e2], axis=1)
        if bow(uv, d @ f.normal) > cfg.max_bow_m:
            continue
        poly, area = outline_2d(uv, cfg.outline, cfg.outline_edge_factor * spacing)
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


def planes_stage(ctx, cfg) -> None:
    """Joint planes per set: ctx.plane_id (N,), result.planes; set plane_count, spacing_m,
    persistence_m; sets without any plane are dropped (and the rest renumbered)."""
    from compute.errors import InputError
    from compute.model import Plane

    if ctx.set_id is None or ctx.result.sets is None:
        raise InputError("joint planes need joint sets (the joint_sets stage did not run)")
    xyz, ps = ctx.xyz, float(ctx.spacing or 0.012)
    r = float(ctx.radius or 0.058)
    link_r = cfg.link_radius_m or r
    # minimum size: the paper's points at its spacing, scaled to the same area at ours
    min_pts = max(10, int(round(cfg.min_points * (cfg.paper_spacing_m / ps) ** 2)))
    plane_id = np.full(len(xyz), -1, dtype=np.int32)
    new_set_id = np.full(len(xyz), -1, dtype=np.int32)
    sets, planes = [], []
    nsets = len(ctx.result.sets)
    # plane members: the set's planar points plus the other flat points (curvature below
    # grow_curvature; planarity is low on voxel-aliased flat patches) whose normals are
    # nearest that set mean within grow_angle_deg
    grow = np.flatnonzero((ctx.curvature < cfg.grow_curvature) & (ctx.set_id < 0))
    means = np.array([s.normal for s in ctx.result.sets]).reshape(-1, 3)
    grown = ctx.set_id.copy()
    grown[grow] = _assign(ctx.normals[grow], means, cfg.grow_angle_deg)
    for s in ctx.result.sets:
        ctx.check_cancel()
        ctx.progress("joint_planes", 0.05 + 0.9 * s.id / max(nsets, 1), f"planes of set {s.id}")
        members = np.flatnonzero(grown == s.id)
        fits = set_planes(xyz[members], np.array(s.normal), cfg, link_r, min_pts, ps)
        if not fits:
            continue
        k = len(sets)
        in_planes = np.concatenate([members[f.idx] for f in fits])
        js = make_set(k, ctx.normals[in_planes]) if cfg.refine_sets else s
        js.id = k
        if not cfg.refine_sets:
            js.point_count = len(members)
        new_set_id[in_planes if cfg.refine_sets else members] = k
        for f in fits:
            pid = len(planes)
            plane_id[members[f.idx]] = pid
            dip, dd = ori.normal_to_dip_dd(f.normal)
            planes.append(Plane(
                id=pid, set_id=k, centroid=ctx.to_input_frame(f.centroid).tolist(),
                normal=[float(v) for v in f.normal], dip_deg=round(float(dip), 3),
                dip_direction_deg=round(float(dd), 3), point_count=int(len(f.idx)),
                area_m2=round(f.area, 4), outline=ctx.to_input_frame(f.outline).round(4).tolist()))
        js.plane_count = len(fits)
        js.spacing_m = set_spacing(np.array(js.normal), np.array([f.centroid for f in fits]))
        js.persistence_m = round(float(np.mean([f.extent for f in fits])), 3)
        sets.append(js)
    dropped = nsets - len(sets)
    if dropped:
        ctx.result.messages.append(f"{dropped} pole cluster(s) without any joint plane of at least "
                                   f"{min_pts} points were dropped (not planar rock)")
    if nsets and not sets:
        ctx.result.messages.append("no joint sets: no planar rock face found (e.g. all shotcrete)")
    ctx.set_id, ctx.plane_id = new_set_id, plane_id
    ctx.result.sets, ctx.result.planes = sets, planes
