"""Grids of cells over points, and connected components of the radius graph.

``sorted_cells`` buckets points (N, 3) into cubic cells (numba keys, a radix argsort) for
the grid kernels of ``compute.geom_kernel``: the voxel grid and the outlier k-NN search
(``compute.preprocess``) and ``radius_components`` here. ``radius_components`` (union-find
over neighbouring cells) is the fast path used by the joint planes and the bolt
candidates; ``radius_components_reference`` is the plain KD-tree + sparse-graph version it
is tested against. Points float64, metres.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MAX_CELLS = 2**62  # linear cell keys are int64


def grid_dims(xyz: np.ndarray, cell: float, parallel: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Grid corner lo (3,) (the points' minimum) and cells per axis dims (3,) int64.

    ``parallel``: the bounds from one parallel numba pass over contiguous xyz (N, 3)
    (``geom_kernel.bounds``; 20 M points: ~0.1 s against ~1 s for min and max)."""
    if parallel and len(xyz) and xyz.flags.c_contiguous and xyz.dtype == np.float64:
        from compute.geom_kernel import bounds

        lo, hi = bounds(xyz, 64)
    else:
        lo, hi = xyz.min(axis=0), xyz.max(axis=0)
    return lo, np.floor((hi - lo) / cell).astype(np.int64) + 1


def cell_order(xyz: np.ndarray, cell: float, lo: np.ndarray, dims: np.ndarray,
               parallel: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Linear cell key (N,) int64 of each point and the stable order (N,) that sorts them.

    ``parallel``: keys by the parallel numba kernel and a radix argsort (large clouds);
    else plain numpy, which the forked joint-plane workers must use (numba's thread pool
    is not usable after a fork). Both give the same keys and order."""
    if not parallel:
        ijk = np.floor((xyz - lo) / cell).astype(np.int64)
        key = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
        return key, np.argsort(key, kind="stable")
    from compute.geom_kernel import radix_argsort, voxel_keys

    key = np.empty(len(xyz), dtype=np.int64)
    voxel_keys(xyz, lo, float(cell), dims, key)
    bits = max(1, int(np.ceil(np.log2(float(dims[0]) * dims[1] * dims[2]))))
    return key, (radix_argsort(key, bits) if bits <= 44 else np.argsort(key, kind="stable"))


@dataclass
class CellGrid:
    """Points sorted by cell: ``order`` (N,) sorted -> original index; per occupied cell
    (C,) its ``keys``, point range ``start``/``end`` in the sorted points, integer coords
    ``key3`` (C, 3); grid corner ``lo`` (3,), cell edge ``cell`` m, ``dims`` (3,)."""

    order: np.ndarray
    keys: np.ndarray
    start: np.ndarray
    end: np.ndarray
    key3: np.ndarray
    lo: np.ndarray
    cell: float
    dims: np.ndarray


def sorted_cells(xyz: np.ndarray, cell: float, lo: np.ndarray, dims: np.ndarray,
                 parallel: bool = True) -> CellGrid:
    """``CellGrid`` of points xyz (N, 3) contiguous float64 (grid from ``grid_dims``)."""
    key, order = cell_order(xyz, cell, lo, dims, parallel)
    keys, start, count = np.unique(key[order], return_index=True, return_counts=True)
    key3 = np.stack([keys // (dims[1] * dims[2]), (keys // dims[2]) % dims[1], keys % dims[2]], axis=1)
    return CellGrid(order, keys, start.astype(np.int64), (start + count).astype(np.int64),
                    key3.astype(np.int64), np.asarray(lo, dtype=np.float64), float(cell), dims)


def radius_components_reference(xyz: np.ndarray, link_r: float) -> np.ndarray:
    """Connected components of points (N, 3) linked within ``link_r`` m -> labels (N,),
    numbered by the lowest point index of each component (scipy csgraph)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    n = len(xyz)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    pairs = cKDTree(xyz).query_pairs(link_r, output_type="ndarray")
    g = coo_matrix((np.ones(len(pairs), dtype=np.int8), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    return connected_components(g, directed=False)[1].astype(np.int64)


def radius_components(xyz: np.ndarray, link_r: float) -> np.ndarray:
    """Same labels as ``radius_components_reference``, without building the pair list
    (a 0.06 m link on a dense surface has ~40 pairs per point)."""
    from compute.geom_kernel import grid_union

    p = np.ascontiguousarray(xyz, dtype=np.float64)
    n = len(p)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    r = float(link_r)
    if not r > 0:
        return np.arange(n, dtype=np.int64)
    lo, dims = grid_dims(p, r)
    if float(dims[0]) * dims[1] * dims[2] > MAX_CELLS:  # absurd extent for the radius
        return radius_components_reference(p, r)
    g = sorted_cells(p, r, lo, dims, parallel=False)  # serial: it runs in the plane workers
    return grid_union(p[g.order], g.order, g.keys, g.start, g.end, g.key3, dims, r * r)
