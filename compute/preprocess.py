"""Preprocessing: outlier removal, voxel grid, floor removal (cloth simulation), spacing.

Order (docs/design.md, "Preprocessing order"): the paper removes outliers on the raw cloud
and then voxelises. Here the raw cloud is voxelised first and the statistical outlier test
runs on the voxel centroids (~40x fewer points); a raw point is an outlier when its voxel
is. ``clean_xyz`` keeps the full-resolution points of surviving voxels (bolt ROIs use it).

Pure functions: ``voxel_grid`` (and its plain ``voxel_grid_reference``), ``statistical_outliers``, ``point_spacing``,
``support_radius``, ``cloth_floor``. Arrays are (N, 3) float64 in the local frame, metres.
"""
from __future__ import annotations

from contextlib import contextmanager

import numpy as np

from compute.errors import InputError


# ---- pure functions ------------------------------------------------------------------
def voxel_grid_reference(xyz: np.ndarray, size: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Voxel centroids of ``xyz`` (N, 3) at cell ``size`` m (plain numpy: np.unique).

    Returns (centroids (V, 3) float64, inverse (N,) int64 voxel of each point, counts (V,)),
    voxels in the order of their linear cell key.
    """
    lo, dims = _voxel_dims(xyz, size)
    ijk = np.floor((xyz - lo) / size).astype(np.int64)
    key = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
    del ijk
    _, inv, counts = np.unique(key, return_inverse=True, return_counts=True)
    del key
    cent = np.empty((len(counts), 3))
    for i in range(3):
        cent[:, i] = np.bincount(inv, weights=xyz[:, i], minlength=len(counts)) / counts
    return cent, inv, counts


def _voxel_dims(xyz: np.ndarray, size: float) -> tuple[np.ndarray, np.ndarray]:
    """``neighbours.grid_dims``, refusing a grid too large for int64 cell keys."""
    from compute.neighbours import MAX_CELLS, grid_dims

    lo, dims = grid_dims(xyz, size, parallel=True)
    if float(dims[0]) * dims[1] * dims[2] > MAX_CELLS:
        raise InputError(f"voxel grid of {size} m over an extent of {(dims * size).tolist()} m is too large")
    return lo, dims


def voxel_grid(xyz: np.ndarray, size: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``voxel_grid_reference``, same output, in numba: keys in one parallel pass, a radix
    argsort, one grouping pass (no (N, 3) temporaries; ~3x faster on 20 M points)."""
    return voxel_grid_mean(xyz, size, None)[:3]


def voxel_grid_mean(xyz: np.ndarray, size: float, values: np.ndarray | None):
    """``voxel_grid`` plus ``voxel_mean(values, inv, counts)`` (None without values), the
    sums taken in the same grouping pass -> (centroids, inverse, counts, means)."""
    from compute.geom_kernel import group_sorted
    from compute.neighbours import cell_order

    xyz = np.ascontiguousarray(xyz, dtype=np.float64)
    if len(xyz) == 0:
        e = np.zeros(0, dtype=np.int64)
        return np.zeros((0, 3)), e, e, None if values is None else np.zeros(0, dtype=np.float32)
    lo, dims = _voxel_dims(xyz, size)
    key, order = cell_order(xyz, size, lo, dims)
    if values is None:
        vals = np.zeros(0, dtype=np.float32)
    else:  # float32 (scan intensities) as it is, summed in float64 like np.bincount's weights
        vals = np.ascontiguousarray(values, dtype=np.float32 if values.dtype == np.float32 else np.float64)
    inv, counts, cent, sums = group_sorted(key, order, xyz, vals)
    return cent, inv, counts, None if values is None else (sums / counts).astype(np.float32)


def voxel_mean(values: np.ndarray, inv: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Per-voxel mean of a per-point scalar (N,) -> (V,) float32 (plain numpy; the
    reference for the sums ``voxel_grid_mean`` takes in its grouping pass)."""
    return (np.bincount(inv, weights=values, minlength=len(counts)) / counts).astype(np.float32)


def _kd_knn_mean(xyz: np.ndarray, query: np.ndarray, k: int, workers: int = -1) -> np.ndarray:
    """Mean distance (Q,) from each query point (a point of xyz) to its k nearest others."""
    from scipy.spatial import cKDTree

    tree = cKDTree(xyz, balanced_tree=False, compact_nodes=False)
    d, _ = tree.query(query, k=k + 1, workers=workers)
    return d[:, 1:].mean(axis=1)


def knn_mean_distance_reference(xyz: np.ndarray, k: int, workers: int = -1) -> np.ndarray:
    """Mean distance (N,) from each point of ``xyz`` (N, 3) to its k nearest others (KD-tree)."""
    return _kd_knn_mean(xyz, xyz, k, workers)


def knn_mean_distance(xyz: np.ndarray, k: int, cell: float | None = None) -> np.ndarray:
    """``knn_mean_distance_reference`` on a grid of cells (numba, all cores), exact.

    ``cell`` (m, default from the point spacing: ``_grid_cell``) sets the grid; points
    whose k-th neighbour is farther than a cell (isolated points, often the outliers
    themselves) search wider shells of cells (``grid_knn_mean_far``, up to FAR_RINGS
    cells away), and those still without an answer ask a KD-tree."""
    from compute.geom_kernel import grid_knn_mean, grid_knn_mean_far
    from compute.neighbours import sorted_cells

    xyz = np.ascontiguousarray(xyz, dtype=np.float64)
    cell = float(cell or _grid_cell(xyz, k))
    lo, dims = _voxel_dims(xyz, cell)
    g = sorted_cells(xyz, cell, lo, dims)
    out_sorted = np.empty(len(xyz))
    data = xyz[g.order]
    grid_knn_mean(data, g.keys, g.start, g.end, g.key3, dims, cell, int(k), g.lo, out_sorted)
    far = np.flatnonzero(np.isnan(out_sorted))
    if len(far):  # wider shells of the same grid (s201: 39 k of 3.0 M centroids, all answered)
        grid_knn_mean_far(data, g.keys, g.start, g.end, g.key3, dims, cell, int(k), g.lo, far,
                          FAR_RINGS, out_sorted)
    out = np.empty(len(xyz))
    out[g.order] = out_sorted
    far = np.flatnonzero(np.isnan(out))
    if len(far):
        out[far] = _kd_knn_mean(xyz, xyz[far], k)
    return out


FAR_RINGS = 16  # shells of cells ``knn_mean_distance`` searches before asking a KD-tree


def _grid_cell(xyz: np.ndarray, k: int) -> float:
    """Grid cell (m) for a k-NN search: the nearest-neighbour spacing of a sample times
    ~2 sqrt(k) (on a scanned surface k neighbours lie within ~sqrt(k) spacings)."""
    ps = point_spacing(xyz, sample=20_000)
    return float(max(ps, 1e-6) * 2.0 * max(1.0, np.sqrt(k)))


def statistical_outliers(xyz: np.ndarray, k: int = 6, std_ratio: float = 1.0,
                         workers: int = -1, cell: float | None = None) -> np.ndarray:
    """Statistical outlier removal: keep mask (N,) bool.

    A point is an outlier when its mean distance to its k nearest neighbours exceeds the
    global mean of that statistic by more than ``std_ratio`` standard deviations. Large
    clouds use the grid search (``knn_mean_distance``, search ``cell`` m), small ones the
    KD-tree; both give the same distances.
    """
    if len(xyz) <= k:
        return np.ones(len(xyz), dtype=bool)
    md = (knn_mean_distance(xyz, k, cell) if len(xyz) > 50_000
          else knn_mean_distance_reference(xyz, k, workers))
    return md <= md.mean() + std_ratio * md.std()


def point_spacing(xyz: np.ndarray, sample: int = 200_000, method: str = "knn", seed: int = 0,
                  tree=None, keep: np.ndarray | None = None) -> float:
    """Nominal point spacing PS (m): mean distance from a point to its nearest neighbour.

    ``knn``: a KD-tree query for a random sample of points against the whole cloud.
    ``delaunay`` (the paper's way, slow): the shortest 3-D Delaunay edge at every point;
    the nearest neighbour of a point is always one of its Delaunay neighbours, so both
    estimate the same quantity (compared on simulated scans by ``rocksupport bench``).
    ``tree`` (knn only): a ``spacing_tree`` over xyz, or, with ``keep`` (C,) bool, over a
    larger cloud C whose points C[keep] are xyz in order (the floor stage's tree, before
    the floor was taken out): the same distances without building a tree over xyz.
    """
    from scipy.spatial import Delaunay

    xyz = np.asarray(xyz, dtype=np.float64)
    if len(xyz) < 2:
        raise InputError(f"point spacing needs at least 2 points, got {len(xyz)}")
    if method == "delaunay":
        tri = Delaunay(xyz)
        indptr, nbr = tri.vertex_neighbor_vertices
        owner = np.repeat(np.arange(len(xyz)), np.diff(indptr))
        edge = np.linalg.norm(xyz[nbr] - xyz[owner], axis=1)
        has = np.diff(indptr) > 0
        shortest = np.minimum.reduceat(edge, indptr[:-1][has])
        return float(shortest.mean())
    if method != "knn":
        raise InputError(f"spacing.method={method!r} is not knn or delaunay")
    rng = np.random.default_rng(seed)
    q = np.arange(len(xyz)) if len(xyz) <= sample else rng.choice(len(xyz), sample, replace=False)
    if tree is not None and keep is not None:
        return float(_nearest_kept(tree, keep, q, xyz).mean())
    d, _ = (tree or spacing_tree(xyz)).query(xyz[q], k=2, workers=-1)
    return float(d[:, 1].mean())


def spacing_tree(xyz: np.ndarray):
    """The KD-tree ``point_spacing`` queries. Unbalanced (sliding-midpoint splits): it
    builds in about half the time of the median-balanced default and answers the same
    exact nearest-neighbour distances."""
    from scipy.spatial import cKDTree

    return cKDTree(xyz, balanced_tree=False)


def _nearest_kept(tree, keep: np.ndarray, q: np.ndarray, kept_xyz: np.ndarray) -> np.ndarray:
    """Distance (S,) from each kept point q (S,) (positions in kept_xyz = the tree's cloud
    [keep], keep (C,) bool) to its nearest other kept point: the first kept one among
    ever more tree neighbours (2, 8, 32, 128); the few left (a point amid dropped ones)
    against every kept point, or, if more than ``_BRUTE_ROWS`` are left, a tree over them."""
    rows = np.flatnonzero(keep)[q]
    pts = kept_xyz[q]
    out = np.full(len(q), np.nan)
    todo = np.arange(len(q))
    k = 2
    while len(todo) and k <= 128:
        d, j = tree.query(pts[todo], k=min(k, tree.n), workers=-1)
        d, j = d.reshape(len(todo), -1), j.reshape(len(todo), -1)
        ok = (j < tree.n) & keep[np.minimum(j, tree.n - 1)] & (j != rows[todo, None])
        has = ok.any(axis=1)
        out[todo[has]] = d[has, ok[has].argmax(axis=1)]
        todo = todo[~has]
        k *= 4
    if len(todo) > _BRUTE_ROWS:
        d, _ = spacing_tree(kept_xyz).query(pts[todo], k=2, workers=-1)
        out[todo] = d[:, 1]
        return out
    for t in todo:
        d2 = ((kept_xyz - pts[t]) ** 2).sum(axis=1)
        d2[q[t]] = np.inf  # itself (a duplicate elsewhere still counts, at 0)
        out[t] = np.sqrt(d2.min()) if len(d2) > 1 else np.nan
    return out


_BRUTE_ROWS = 64


def support_radius(ps: float, cfg=None) -> float:
    """Support radius r = PS (5 - 16 PS) (paper, Eq. 1), guarded.

    The formula peaks at PS = 5/32 m and falls to zero at PS = 0.3125 m, so PS is capped at
    0.15 m inside it, r is kept >= 2.5 PS (enough neighbours for a covariance) and clamped
    to [cfg.min_radius_m, cfg.max_radius_m].
    """
    lo = getattr(cfg, "min_radius_m", 0.03)
    hi = getattr(cfg, "max_radius_m", 0.5)
    r = ps * (5.0 - 16.0 * min(ps, 0.15))
    r = max(r, 2.5 * ps)
    return float(min(max(r, lo), hi))


def cloth_floor(xyz: np.ndarray, resolution: float, iterations: int = 500, threshold: float = 0.5,
                rigidness: int = 3) -> np.ndarray:
    """Cloth simulation filter (Zhang et al. 2016, package ``CSF``): floor mask (N,) bool.

    CSF turns the cloud upside down internally and drapes a cloth of grid ``resolution``
    m over it, so the cloth settles on the floor from below; points within ``threshold``
    m of the settled cloth are floor. CSF's OpenMP cloth update races between threads
    (results differ run to run), so it runs on one thread: deterministic, and on two
    shared cores no slower.
    """
    import CSF
    from threadpoolctl import threadpool_limits  # installed with scikit-learn

    csf = CSF.CSF()
    csf.params.bSloopSmooth = False
    csf.params.cloth_resolution = float(resolution)
    csf.params.interations = int(iterations)
    csf.params.class_threshold = float(threshold)
    csf.params.rigidness = int(rigidness)
    csf.params.time_step = 0.65
    csf.setPointCloud(np.ascontiguousarray(xyz, dtype=np.float64))
    ground, rest = CSF.VecInt(), CSF.VecInt()
    with threadpool_limits(1, user_api="openmp"), _stdout_to_null():
        csf.do_filtering(ground, rest, False)
    mask = np.zeros(len(xyz), dtype=bool)
    mask[_vec_int_array(ground)] = True
    return mask


@contextmanager
def _stdout_to_null():
    """File descriptor 1 goes to /dev/null meanwhile: CSF's C++ prints its steps there
    ("[0] Configuring terrain...") with no option to stop it, under ``run -q`` too."""
    import os
    import sys

    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 1)
            yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


def _vec_int_array(v) -> np.ndarray:
    """Copy of a SWIG ``std::vector<int>`` (CSF.VecInt) as int64 (n,).

    Iterating it from Python costs ~0.7 s per million indices; the vector's own buffer
    (libstdc++ layout: begin and end pointers first) is read instead when its length and
    end values agree with the wrapper's, else the plain iteration."""
    import ctypes

    n = len(v)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    try:
        at = int(v.this)
        begin = ctypes.c_void_p.from_address(at).value
        end = ctypes.c_void_p.from_address(at + ctypes.sizeof(ctypes.c_void_p)).value
        if begin and end and end - begin == n * ctypes.sizeof(ctypes.c_int):
            a = np.ctypeslib.as_array((ctypes.c_int * n).from_address(begin)).astype(np.int64)
            if a[0] == v[0] and a[-1] == v[n - 1] and a[n // 2] == v[n // 2]:
                return a
    except (TypeError, ValueError, AttributeError):
        pass
    return np.fromiter(v, dtype=np.int64, count=n)


def wall_foot(xyz: np.ndarray, floor: np.ndarray, radius: float = 0.1, cell: float = 0.25,
              min_height: float = 0.1, max_normal_z: float = 0.6) -> np.ndarray:
    """Floor points that are really the foot of a wall: mask (N,) bool, a subset of ``floor``.

    CSF calls everything within its threshold (0.5 m) of the cloth floor, which takes the
    lowest half metre of every wall and the joint faces exposed there. A floor point is
    given back when it stands more than ``min_height`` m above the local floor level
    (lowest 10 % of floor heights in its ``cell`` m column, minimum over the 3 x 3 columns
    around it) and its surface is steep: |normal z| < ``max_normal_z`` from a PCA over
    ``radius`` m of the floor points. xyz (N, 3) local frame, z up; floor (N,) bool.
    """
    from compute.features import compute_features

    idx = np.flatnonzero(floor)
    out = np.zeros(len(xyz), dtype=bool)
    if len(idx) < 10:
        return out
    f = xyz[idx]
    ij = np.floor((f[:, :2] - f[:, :2].min(0)) / cell).astype(np.int64)
    nx, ny = int(ij[:, 0].max()) + 1, int(ij[:, 1].max()) + 1
    key = ij[:, 0] * ny + ij[:, 1]
    order = np.lexsort((f[:, 2], key))
    ks, start = np.unique(key[order], return_index=True)
    n = np.diff(np.append(start, len(order)))
    low = np.full(nx * ny, np.inf)
    low[ks] = f[order[start + (n // 10)], 2]  # 10th percentile of each column
    grid = low.reshape(nx, ny)
    pad = np.pad(grid, 1, constant_values=np.inf)
    level = np.min([pad[1 + a:1 + a + nx, 1 + b:1 + b + ny] for a in (-1, 0, 1) for b in (-1, 0, 1)], axis=0)
    h = f[:, 2] - level.ravel()[key]
    band = np.flatnonzero(h > min_height)
    if len(band) == 0:
        return out
    feats = compute_features(f, radius, query=f[band])
    steep = (feats.count >= 5) & (np.abs(feats.normals[:, 2]) < max_normal_z)
    out[idx[band[steep]]] = True
    return out


# ---- stages ----------------------------------------------------------------------------
def _raw(ctx):
    if ctx.raw_xyz is None:
        raise InputError("preprocessing needs a read scan (the read stage did not run)")
    return ctx.raw_xyz


def outlier_stage(ctx, cfg) -> None:
    """Statistical outlier removal on voxel centroids -> ctx.clean_xyz (full resolution)
    and ctx.outlier_xyz (the raw points of the dropped voxels)."""
    raw = _raw(ctx)
    ctx.progress("outliers", 0.1, f"voxel grid {cfg.grid_m} m on {len(raw):,} points")
    cent, inv, counts, inten_v = voxel_grid_mean(raw, cfg.grid_m, ctx.raw_intensity)
    ctx.check_cancel()
    ctx.progress("outliers", 0.5, f"outlier test on {len(cent):,} voxel centroids")
    # centroids of a grid_m grid lie ~grid_m apart: a 3-cell search holds their k neighbours
    keep_v = statistical_outliers(cent, cfg.k, cfg.std_ratio, cell=3.0 * cfg.grid_m)
    ctx.check_cancel()
    from compute.geom_kernel import keep_by_voxel

    # = raw[keep_v[inv]] and raw_intensity[keep_v[inv]], in parallel, in one pass
    ri = ctx.raw_intensity
    ctx.clean_xyz, ci = keep_by_voxel(raw, inv, keep_v, 64, np.zeros(0, np.float32) if ri is None else ri)
    ctx.clean_intensity = None if ri is None else ci
    # the few dropped points (~1 %) stay for the bolt prefilter's free-standing tests
    ctx.outlier_xyz = keep_by_voxel(raw, inv, ~keep_v, 64, np.zeros(0, np.float32))[0]
    inten = None if inten_v is None else inten_v[keep_v]
    # the voxel stage reuses these centroids when it uses the same grid
    ctx.extra["voxel_cache"] = (cfg.grid_m, cent[keep_v], inten)
    ctx.extra["outliers_removed"] = int(len(raw) - len(ctx.clean_xyz))
    ctx.raw_xyz = ctx.raw_intensity = None  # free the raw copy; clean_xyz holds what is needed


MIN_VOXELS = 10  # fewer occupied voxels cannot give features, sets or bolts


def voxel_stage(ctx, cfg) -> None:
    """Voxel-grid downsampling (centroids) -> ctx.xyz, ctx.intensity."""
    from compute.errors import InputError

    cache = ctx.extra.pop("voxel_cache", None)
    if cache is not None and abs(cache[0] - cfg.size_m) < 1e-12:
        ctx.xyz, ctx.intensity = cache[1], cache[2]
    else:
        src = ctx.clean_xyz if ctx.clean_xyz is not None else _raw(ctx)
        src_i = ctx.clean_intensity if ctx.clean_xyz is not None else ctx.raw_intensity
        if ctx.clean_xyz is None:  # outlier stage disabled: the raw cloud is the clean cloud
            ctx.clean_xyz, ctx.clean_intensity = src, src_i
        ctx.xyz, _, _, ctx.intensity = voxel_grid_mean(src, cfg.size_m, src_i)
    if len(ctx.xyz) < MIN_VOXELS:
        raise InputError(f"{ctx.scan_path}: only {len(ctx.xyz)} occupied {cfg.size_m} m voxel(s) from "
                         f"{len(ctx.clean_xyz):,} points; at least {MIN_VOXELS} are needed (do the points "
                         "coincide?)")


def processed(ctx) -> np.ndarray:
    """The processed cloud, falling back to the clean or raw cloud when stages are disabled."""
    if ctx.xyz is None:
        if ctx.clean_xyz is None:
            ctx.clean_xyz, ctx.clean_intensity = _raw(ctx), ctx.raw_intensity
        ctx.xyz, ctx.intensity = ctx.clean_xyz, ctx.clean_intensity
    return ctx.xyz


def floor_stage(ctx, cfg) -> None:
    """Cloth-simulation floor removal -> ctx.xyz without floor, ctx.floor_xyz."""
    import time

    xyz = processed(ctx)
    tree = None
    parts = {}  # seconds per step, for ``make bench``
    t0 = time.perf_counter()
    if ctx.spacing is not None:
        ps = ctx.spacing
    else:  # its tree serves the spacing stage too (``point_spacing(..., keep=...)``)
        tree = spacing_tree(xyz)
        ps = point_spacing(xyz, tree=tree)
        parts["spacing"] = time.perf_counter() - t0  # its KD-tree and PS
    res = cfg.cloth_resolution_factor * ps
    ctx.progress("floor", 0.2, f"cloth simulation, resolution {res:.3f} m, {cfg.iterations} iterations")
    t0 = time.perf_counter()
    floor = cloth_floor(xyz, res, cfg.iterations, cfg.threshold_m, cfg.rigidness)
    parts["cloth"] = time.perf_counter() - t0
    ctx.check_cancel()
    if cfg.wall_foot and floor.any():
        ctx.progress("floor", 0.8, "giving back the foot of the walls")
        t0 = time.perf_counter()
        back = wall_foot(xyz, floor, cfg.wall_foot_radius_m, cfg.wall_foot_cell_m,
                         cfg.wall_foot_min_height_m, cfg.wall_foot_max_normal_z)
        parts["wall_foot"] = time.perf_counter() - t0
        ctx.extra["wall_foot_points"] = int(back.sum())
        floor &= ~back
    ctx.extra["floor_parts_s"] = {k: round(v, 3) for k, v in parts.items()}
    if floor.all():
        ctx.result.messages.append("floor removal classified every point as floor; kept them all")
        floor[:] = False
    ctx.floor_xyz = xyz[floor]
    ctx.xyz = xyz[~floor]
    if tree is not None:
        ctx.extra["spacing_tree"] = (tree, ~floor)
    if ctx.intensity is not None:
        ctx.intensity = ctx.intensity[~floor]


def spacing_stage(ctx, cfg) -> None:
    """Point spacing PS and support radius r of the processed cloud."""
    xyz = processed(ctx)
    tree, keep = ctx.extra.pop("spacing_tree", (None, None))
    if tree is None or cfg.method != "knn" or int(keep.sum()) != len(xyz):
        tree = keep = None  # no floor stage before this one, or another cloud since
    ctx.spacing = point_spacing(xyz, cfg.sample, cfg.method, tree=tree, keep=keep)
    ctx.radius = support_radius(ctx.spacing, cfg)
    inp = ctx.result.input
    inp.points_processed = len(xyz)
    inp.point_spacing_m = round(ctx.spacing, 6)
    inp.support_radius_m = round(ctx.radius, 6)
