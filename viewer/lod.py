"""Level of detail for the browser: one point per voxel, the voxel grown until the cloud
fits a point budget (software WebGL draws ~1 M points at ~1 fps)."""
from __future__ import annotations

import numpy as np


def voxel_pick(xyz: np.ndarray, size: float) -> np.ndarray:
    """Indices (sorted) of one point per occupied voxel of edge ``size`` m. xyz: (N, 3)."""
    key = np.floor((xyz - xyz.min(axis=0)) / size).astype(np.int64)
    key -= key.min(axis=0)
    dims = key.max(axis=0) + 1
    flat = (key[:, 0] * dims[1] + key[:, 1]) * dims[2] + key[:, 2]
    _, first = np.unique(flat, return_index=True)
    return np.sort(first)


def lod_indices(xyz: np.ndarray, max_points: int, voxel_m: float = 0.0) -> tuple[np.ndarray, float]:
    """Indices of at most ``max_points`` points and the voxel size used (0 = all points).

    Starts from ``voxel_m`` (0: no thinning unless over budget); a scan is a surface, so
    the count falls about with the square of the voxel: each retry scales the voxel by
    sqrt(count / budget) (plus 5 %), which converges in two or three passes.
    """
    if max_points <= 0:
        raise ValueError(f"max_points must be > 0, got {max_points}")
    idx = np.arange(len(xyz)) if voxel_m <= 0 else voxel_pick(xyz, voxel_m)
    size = float(voxel_m)
    if len(idx) <= max_points:
        return idx, size
    if size <= 0:
        ext = np.ptp(xyz, axis=0)
        area = 2 * (ext[0] * ext[1] + ext[1] * ext[2] + ext[0] * ext[2])
        size = float(np.sqrt(area / len(xyz)))
    for _ in range(12):
        size *= float(np.sqrt(len(idx) / max_points)) * 1.05
        idx = voxel_pick(xyz, size)
        if len(idx) <= max_points:
            return idx, size
    return np.sort(np.random.default_rng(0).choice(len(xyz), max_points, replace=False)), size
