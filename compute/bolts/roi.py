"""Regions of interest cut from the full-resolution cleaned cloud, and network inputs.

A ``RoiSet`` holds R spherical ROIs over a *pool*: the union of their points, each
pool point with its three normalised eigenvalues (local covariance at
``feature_radius`` in the full-resolution cloud). Network input per ROI point:
(xyz - centre) / radius and the eigenvalues divided by their sum (scale free).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


@dataclass
class RoiSet:
    centres: np.ndarray  # (R, 3) local frame
    radius: float  # m
    pool_idx: np.ndarray  # (U,) indices into the full-resolution cloud
    pool_xyz: np.ndarray  # (U, 3)
    pool_feat: np.ndarray  # (U, 3) eigenvalues / their sum
    members: list[np.ndarray]  # R arrays of indices into the pool
    from_protrusion: np.ndarray | None = None  # (R,) bool: cut around a protrusion candidate; None: none was

    def __len__(self) -> int:
        return len(self.centres)

    def inputs(self, r: int, sel: np.ndarray) -> np.ndarray:
        """Network input (6, len(sel)) float32 for ROI r's members ``sel`` (pool indices)."""
        xyz = (self.pool_xyz[sel] - self.centres[r]) / self.radius
        return np.concatenate([xyz, self.pool_feat[sel]], axis=1).T.astype(np.float32)


def _grid_frame(xyz: np.ndarray, centres: np.ndarray, reach, cell: float | None):
    """(lo (3,), cell, pad, dims (3,), centre cells (C, 3) int64 incl. pad, block
    half-widths (C,) int64) for ``_near_cells_mask``."""
    reach = np.broadcast_to(np.asarray(reach, dtype=np.float64), (len(centres),))
    cell = float(cell or reach.max())
    blk = np.maximum(np.ceil(reach / cell - 1e-9), 1).astype(np.int64)
    pad = int(blk.max())
    from compute.geom_kernel import bounds

    xlo, xhi = bounds(np.ascontiguousarray(xyz, dtype=np.float64), 64)
    lo = np.minimum(xlo, centres.min(0))  # centres may lie outside the points' box
    dims = np.floor((np.maximum(xhi, centres.max(0)) - lo) / cell).astype(np.int64) + 2 * pad + 1
    cc = np.floor((centres - lo) / cell).astype(np.int64) + pad
    return lo, cell, pad, dims, cc, blk


def _cell_grid(xyz: np.ndarray, centres: np.ndarray, reach, cell: float | None):
    """(lo (3,), cell, pad, dims (3,), wanted cell keys (sorted)) for the reference."""
    lo, cell, pad, dims, cc, blk = _grid_frame(xyz, centres, reach, cell)
    keys = []
    for b in np.unique(blk):
        off = np.stack(np.meshgrid(*[np.arange(-b, b + 1)] * 3, indexing="ij"), -1).reshape(-1, 3)
        c = (cc[blk == b][:, None, :] + off[None]).reshape(-1, 3)
        keys.append((c[:, 0] * dims[1] + c[:, 1]) * dims[2] + c[:, 2])
    return lo, cell, pad, dims, np.unique(np.concatenate(keys))


def near_cells_mask_reference(xyz: np.ndarray, centres: np.ndarray, reach, cell: float | None = None) -> np.ndarray:
    """Plain numpy ``_near_cells_mask``: every point's cell key, then a sorted search."""
    if len(centres) == 0 or len(xyz) == 0:
        return np.zeros(len(xyz), bool)
    lo, cell, pad, dims, need = _cell_grid(xyz, centres, reach, cell)
    ijk = np.floor((xyz - lo) / cell).astype(np.int64) + pad
    pk = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
    pos = np.clip(np.searchsorted(need, pk), 0, len(need) - 1)
    return need[pos] == pk


def _near_cells_mask(xyz: np.ndarray, centres: np.ndarray, reach, cell: float | None = None) -> np.ndarray:
    """Mask (M,) of points of xyz (M, 3) in grid cells (size ``cell``, default the largest
    reach) that may hold a point within ``reach`` (scalar or (C,) per centre) of a centre:
    each centre's block of ceil(reach / cell) cells either side. A superset, never a miss.
    Two numba passes (``compute.bolts.kernel``: mark each centre's block in a dense cell
    table, then look every point up) when the table fits 300 MB, else
    ``near_cells_mask_reference``."""
    if len(centres) == 0 or len(xyz) == 0:
        return np.zeros(len(xyz), bool)
    lo, cell, pad, dims, cc, blk = _grid_frame(xyz, centres, reach, cell)
    if int(np.prod(dims)) > 300_000_000:
        return near_cells_mask_reference(xyz, centres, reach, cell)
    from compute.bolts.kernel import cells_in_table, mark_blocks

    table = np.zeros(int(np.prod(dims)), bool)
    mark_blocks(cc, blk, dims, table)
    return cells_in_table(np.ascontiguousarray(xyz, dtype=np.float64), lo, cell, pad, dims, table)


def normalised_eigenvalues(ref_xyz: np.ndarray, query_xyz: np.ndarray, radius: float) -> np.ndarray:
    """Eigenvalues l1 >= l2 >= l3 of the covariance within ``radius`` (neighbours from
    ref_xyz (M, 3)) at query_xyz (Q, 3), divided by their sum -> (Q, 3) float32 (zeros with fewer than 3 neighbours)."""
    from compute.features import compute_features

    f = compute_features(ref_xyz, radius, query=query_xyz)
    ev = np.asarray(f["eigenvalues"] if isinstance(f, dict) else f.eigenvalues, dtype=np.float64)
    s = ev.sum(1, keepdims=True)
    out = ev / np.where(s > 0, s, 1.0)  # points without a neighbourhood stay (0, 0, 0)
    return out.astype(np.float32)


def cut_rois(full_xyz: np.ndarray, centres: np.ndarray, radius: float,
             feature_radius: float) -> RoiSet:
    """ROIs of ``radius`` around ``centres`` (R, 3) in the full-resolution cloud (M, 3)."""
    centres = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
    if len(centres) == 0 or len(full_xyz) == 0:
        z = np.zeros((0, 3))
        return RoiSet(centres, radius, np.zeros(0, np.int64), z, z.astype(np.float32), [])
    near = np.flatnonzero(_near_cells_mask(full_xyz, centres, radius + feature_radius, cell=0.05))
    sub = full_xyz[near]
    tree = cKDTree(sub)
    lists = tree.query_ball_point(centres, radius)
    allm = np.unique(np.concatenate([np.asarray(m, dtype=np.int64) for m in lists] + [np.zeros(0, np.int64)]))
    remap = np.full(len(sub), -1, dtype=np.int64)
    remap[allm] = np.arange(len(allm))
    members = [remap[np.asarray(m, dtype=np.int64)] for m in lists]
    pool_xyz = sub[allm]
    feat = normalised_eigenvalues(sub, pool_xyz, feature_radius) if len(allm) else np.zeros((0, 3), np.float32)
    return RoiSet(centres, radius, near[allm], pool_xyz, feat, members)


def cell_leaders(xyz: np.ndarray, perm: np.ndarray, voxel_m: float) -> np.ndarray:
    """The first point, in the order ``perm`` (M,), of every occupied cell of ``voxel_m`` m
    of xyz (M, 3) -> indices into xyz, cells in lexicographic (i, j, k) order: what
    np.unique(cells, axis=0, return_index=True) picks, from one int64 key per cell (a third
    of its cost)."""
    key = np.floor(xyz[perm] / voxel_m).astype(np.int64)
    key -= key.min(axis=0)
    span = key.max(axis=0) + 1
    _, first = np.unique((key[:, 0] * span[1] + key[:, 1]) * span[2] + key[:, 2], return_index=True)
    return perm[first]


def sample_roi(xyz: np.ndarray, n: int, voxel_m: float, rng: np.random.Generator) -> np.ndarray:
    """n indices into xyz (M, 3) spread evenly over the ROI: one random point per cell of
    ``voxel_m`` first (a random n of those when there are more), then other points, then
    repeats when M < n. Evenly spread keeps a thin bar visible among dense rock."""
    m = len(xyz)
    perm = rng.permutation(m)
    lead = cell_leaders(xyz, perm, voxel_m)
    if len(lead) >= n:
        return rng.choice(lead, n, replace=False)
    rest = np.setdiff1d(perm, lead, assume_unique=True)
    rest = rest[rng.permutation(len(rest))][: n - len(lead)]
    out = np.concatenate([lead, rest])
    if len(out) < n:
        out = np.concatenate([out, rng.choice(out, n - len(out), replace=True)])
    return out
