"""Fixed-radius neighbourhoods of points: connected components of the radius graph.

``radius_components`` (numba, a grid of cells of edge r and union-find) is the fast path
used by the joint planes and the bolt candidates; ``radius_components_reference`` is the
plain KD-tree + sparse-graph version it is tested against. Points (N, 3) float64, metres.
"""
from __future__ import annotations

import numpy as np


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
    lo = p.min(axis=0)
    ijk = np.floor((p - lo) / r).astype(np.int64)
    dims = ijk.max(axis=0) + 1
    if float(dims[0]) * dims[1] * dims[2] > 2**62:  # absurd extent for the radius
        return radius_components_reference(p, r)
    key = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
    order = np.argsort(key, kind="stable")
    keys, start, count = np.unique(key[order], return_index=True, return_counts=True)
    return grid_union(p[order], order, keys, start.astype(np.int64), (start + count).astype(np.int64),
                      ijk[order[start]], dims, r * r)
