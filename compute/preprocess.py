"""Preprocessing: outlier removal, voxel grid, floor removal (cloth simulation), spacing.

Order (docs/design.md, "Preprocessing order"): the paper removes outliers on the raw cloud
and then voxelises. Here the raw cloud is voxelised first and the statistical outlier test
runs on the voxel centroids (~40x fewer points); a raw point is an outlier when its voxel
is. ``clean_xyz`` keeps the full-resolution points of surviving voxels (bolt ROIs use it).

Pure functions: ``voxel_grid``, ``statistical_outliers``, ``point_spacing``,
``support_radius``, ``cloth_floor``. Arrays are (N, 3) float64 in the local frame, metres.
"""
from __future__ import annotations

import numpy as np

from compute.errors import InputError


# ---- pure functions ------------------------------------------------------------------
def voxel_grid(xyz: np.ndarray, size: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Voxel centroids of ``xyz`` (N, 3) at cell ``size`` m.

    Returns (centroids (V, 3) float64, inverse (N,) int64 voxel of each point, counts (V,)).
    """
    lo = xyz.min(axis=0)
    ijk = np.floor((xyz - lo) / size).astype(np.int64)
    dims = ijk.max(axis=0) + 1
    if float(dims[0]) * dims[1] * dims[2] > 2**62:
        raise InputError(f"voxel grid of {size} m over an extent of {(dims * size).tolist()} m is too large")
    key = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
    del ijk
    _, inv, counts = np.unique(key, return_inverse=True, return_counts=True)
    del key
    cent = np.empty((len(counts), 3))
    for i in range(3):
        cent[:, i] = np.bincount(inv, weights=xyz[:, i], minlength=len(counts)) / counts
    return cent, inv, counts


def voxel_mean(values: np.ndarray, inv: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Per-voxel mean of a per-point scalar (N,) -> (V,) float32."""
    return (np.bincount(inv, weights=values, minlength=len(counts)) / counts).astype(np.float32)


def statistical_outliers(xyz: np.ndarray, k: int = 6, std_ratio: float = 1.0,
                         workers: int = -1) -> np.ndarray:
    """Statistical outlier removal: keep mask (N,) bool.

    A point is an outlier when its mean distance to its k nearest neighbours exceeds the
    global mean of that statistic by more than ``std_ratio`` standard deviations.
    """
    from scipy.spatial import cKDTree

    if len(xyz) <= k:
        return np.ones(len(xyz), dtype=bool)
    d, _ = cKDTree(xyz).query(xyz, k=k + 1, workers=workers)
    md = d[:, 1:].mean(axis=1)
    return md <= md.mean() + std_ratio * md.std()


def point_spacing(xyz: np.ndarray, sample: int = 200_000, method: str = "knn", seed: int = 0) -> float:
    """Nominal point spacing PS (m): mean distance from a point to its nearest neighbour.

    ``knn``: a KD-tree query for a random sample of points against the whole cloud.
    ``delaunay`` (the paper's way, slow): the shortest 3-D Delaunay edge at every point;
    the nearest neighbour of a point is always one of its Delaunay neighbours, so both
    estimate the same quantity (compared on simulated scans by ``rocksupport bench``).
    """
    from scipy.spatial import Delaunay, cKDTree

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
    q = xyz if len(xyz) <= sample else xyz[rng.choice(len(xyz), sample, replace=False)]
    d, _ = cKDTree(xyz).query(q, k=2, workers=-1)
    return float(d[:, 1].mean())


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
    with threadpool_limits(1, user_api="openmp"):
        csf.do_filtering(ground, rest, False)
    mask = np.zeros(len(xyz), dtype=bool)
    mask[np.asarray(ground, dtype=np.int64)] = True
    return mask


# ---- stages ----------------------------------------------------------------------------
def _raw(ctx):
    if ctx.raw_xyz is None:
        raise InputError("preprocessing needs a read scan (the read stage did not run)")
    return ctx.raw_xyz


def outlier_stage(ctx, cfg) -> None:
    """Statistical outlier removal on voxel centroids -> ctx.clean_xyz (full resolution)."""
    raw = _raw(ctx)
    ctx.progress("outliers", 0.1, f"voxel grid {cfg.grid_m} m on {len(raw):,} points")
    cent, inv, counts = voxel_grid(raw, cfg.grid_m)
    ctx.check_cancel()
    ctx.progress("outliers", 0.5, f"outlier test on {len(cent):,} voxel centroids")
    keep_v = statistical_outliers(cent, cfg.k, cfg.std_ratio)
    ctx.check_cancel()
    keep = keep_v[inv]
    ctx.clean_xyz = raw[keep]
    ctx.clean_intensity = None if ctx.raw_intensity is None else ctx.raw_intensity[keep]
    inten = None if ctx.raw_intensity is None else voxel_mean(ctx.raw_intensity, inv, counts)[keep_v]
    # the voxel stage reuses these centroids when it uses the same grid
    ctx.extra["voxel_cache"] = (cfg.grid_m, cent[keep_v], inten)
    ctx.extra["outliers_removed"] = int(len(raw) - keep.sum())
    ctx.raw_xyz = ctx.raw_intensity = None  # free the raw copy; clean_xyz holds what is needed


def voxel_stage(ctx, cfg) -> None:
    """Voxel-grid downsampling (centroids) -> ctx.xyz, ctx.intensity."""
    cache = ctx.extra.pop("voxel_cache", None)
    if cache is not None and abs(cache[0] - cfg.size_m) < 1e-12:
        ctx.xyz, ctx.intensity = cache[1], cache[2]
        return
    src = ctx.clean_xyz if ctx.clean_xyz is not None else _raw(ctx)
    src_i = ctx.clean_intensity if ctx.clean_xyz is not None else ctx.raw_intensity
    if ctx.clean_xyz is None:  # outlier stage disabled: the raw cloud is the clean cloud
        ctx.clean_xyz, ctx.clean_intensity = src, src_i
    cent, inv, counts = voxel_grid(src, cfg.size_m)
    ctx.xyz = cent
    ctx.intensity = None if src_i is None else voxel_mean(src_i, inv, counts)


def processed(ctx) -> np.ndarray:
    """The processed cloud, falling back to the clean or raw cloud when stages are disabled."""
    if ctx.xyz is None:
        if ctx.clean_xyz is None:
            ctx.clean_xyz, ctx.clean_intensity = _raw(ctx), ctx.raw_intensity
        ctx.xyz, ctx.intensity = ctx.clean_xyz, ctx.clean_intensity
    return ctx.xyz


def floor_stage(ctx, cfg) -> None:
    """Cloth-simulation floor removal -> ctx.xyz without floor, ctx.floor_xyz."""
    xyz = processed(ctx)
    ps = ctx.spacing if ctx.spacing is not None else point_spacing(xyz)
    res = cfg.cloth_resolution_factor * ps
    ctx.progress("floor", 0.2, f"cloth simulation, resolution {res:.3f} m, {cfg.iterations} iterations")
    floor = cloth_floor(xyz, res, cfg.iterations, cfg.threshold_m, cfg.rigidness)
    ctx.check_cancel()
    if floor.all():
        ctx.result.messages.append("floor removal classified every point as floor; kept them all")
        floor[:] = False
    ctx.floor_xyz = xyz[floor]
    ctx.xyz = xyz[~floor]
    if ctx.intensity is not None:
        ctx.intensity = ctx.intensity[~floor]


def spacing_stage(ctx, cfg) -> None:
    """Point spacing PS and support radius r of the processed cloud."""
    xyz = processed(ctx)
    ctx.spacing = point_spacing(xyz, cfg.sample, cfg.method)
    ctx.radius = support_radius(ctx.spacing, cfg)
    inp = ctx.result.input
    inp.points_processed = len(xyz)
    inp.point_spacing_m = round(ctx.spacing, 6)
    inp.support_radius_m = round(ctx.radius, 6)
