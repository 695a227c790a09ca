"""Bar-piece prefilter: keep only candidate pieces shaped like an exposed bolt bar.

A bolt bar is a ~22 mm straight cylinder standing 7-25 cm off the rock, so at the 0.02 m
voxel grid its points are *linear* (not curved) and lie on a short straight segment,
and at full resolution nothing but the bar itself lies within a few centimetres of
that segment (the rock and the plate sit at its foot, beyond its end). Rock edges and
steps are linear too, but the rock surface continues beside them; cables are long.

``bar_pieces`` works in two passes, both vectorised over pieces:

1. processed cloud: points above a linearity percentile -> connected components
   ("pieces") -> per piece a PCA line (from grouped sums, no loop), its length and
   the RMS distance of its points from the line; pieces that are not short and
   straight are dropped;
2. full-resolution cloud, survivors only: points in the *core* (within ``core_m`` of
   the segment, over its length) and in the *shell* (``shell_m``); a bar's shell is
   (nearly) empty, a rock edge's is not. Kept: shell / core <= ``max_shell_ratio``,
   and an empty *end cap* on at least one side (the line continued 2-8 cm beyond the
   piece's end, within ``core_m``): a bar ends at its head, while a cable, a wire or a
   rock edge runs on (a fifth fewer ROIs at equal candidate recall on the held-out scans).

The kept pieces' centroids are the ROI centres, one ROI per piece. All local frame, m.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from compute.neighbours import radius_components


@dataclass
class Pieces:
    idx: np.ndarray  # (K,) processed-cloud indices of the candidate (linear) points
    comp: np.ndarray  # (K,) piece label per point, 0..P-1
    centre: np.ndarray  # (P, 3) centroid per piece
    axis: np.ndarray  # (P, 3) unit PCA direction per piece
    length: np.ndarray  # (P,) extent along the axis, m
    rms: np.ndarray  # (P,) RMS distance of the piece's points from its line, m
    core: np.ndarray  # (P, 2) full-resolution points in the core, per half (-1: not measured)
    shell: np.ndarray  # (P, 2) full-resolution points in the shell, per half (-1: not measured)
    caps: np.ndarray  # (P, 2) full-resolution points on the line beyond each end (-1: not measured)
    keep: np.ndarray  # (P,) bool, passes every test


def piece_lines(xyz: np.ndarray, comp: np.ndarray, n: int):
    """Per-piece PCA line of points xyz (K, 3) labelled comp (K,) in 0..n-1 ->
    (count (n,), centre (n, 3), axis (n, 3), length (n,), rms (n,)): grouped sums and a
    batched eigh, no per-piece loop."""
    cnt = np.bincount(comp, minlength=n).astype(np.float64)
    c = np.stack([np.bincount(comp, xyz[:, k], minlength=n) for k in range(3)], 1) / np.maximum(cnt, 1)[:, None]
    q = xyz - c[comp]
    cov = np.zeros((n, 3, 3))
    for a in range(3):
        for b in range(a, 3):
            cov[:, a, b] = cov[:, b, a] = np.bincount(comp, q[:, a] * q[:, b], minlength=n)
    _, vec = np.linalg.eigh(cov)
    axis = vec[:, :, 2]
    t = np.einsum("ij,ij->i", q, axis[comp])
    r2 = np.maximum(np.einsum("ij,ij->i", q, q) - t * t, 0.0)
    tmax = np.full(n, -np.inf)
    tmin = np.full(n, np.inf)
    np.maximum.at(tmax, comp, t)
    np.minimum.at(tmin, comp, t)
    rms = np.sqrt(np.bincount(comp, r2, minlength=n) / np.maximum(cnt, 1))
    return cnt.astype(np.int64), c, axis, np.where(cnt > 0, tmax - tmin, 0.0), rms


def shell_counts(full_tree: cKDTree, full_xyz: np.ndarray, centre: np.ndarray, axis: np.ndarray,
                 length: np.ndarray, core_m: float, shell_m: tuple[float, float],
                 cap_m: tuple[float, float] | None = None):
    """Full-resolution points near each segment (centre ± length/2 along axis), per half
    of the segment: within ``core_m`` of the line (core) and at shell_m[0] < r <= shell_m[1]
    (shell) -> (core (P, 2), shell (P, 2)) int64. A bar's outer half stands free even when
    its foot (tilted, or beside a rock step) has rock in the shell.

    With ``cap_m`` = (gap, end) also the end caps (P, 2): points within ``core_m`` of the
    line beyond each end of the segment, gap < |t| - length/2 <= end (a bar's tip has an
    empty cap, a cable or a wire continues) -> (core, shell, caps)."""
    core = np.zeros((len(centre), 2), np.int64)
    shell = np.zeros((len(centre), 2), np.int64)
    caps = np.zeros((len(centre), 2), np.int64)
    if len(centre) == 0:
        return (core, shell) if cap_m is None else (core, shell, caps)
    reach = max(shell_m[1], cap_m[1] if cap_m is not None else 0.0)
    lists = full_tree.query_ball_point(centre, length / 2 + reach)
    for i, (c, d, L, near) in enumerate(zip(centre, axis, length, lists)):
        if not near:
            continue
        q = full_xyz[near] - c
        t = q @ d
        r = np.sqrt(np.maximum(np.einsum("ij,ij->i", q, q) - t * t, 0.0))
        on = np.abs(t) <= L / 2
        hi = t > 0
        inc, ins = on & (r <= core_m), on & (r > shell_m[0]) & (r <= shell_m[1])
        core[i] = np.count_nonzero(inc & ~hi), np.count_nonzero(inc & hi)
        shell[i] = np.count_nonzero(ins & ~hi), np.count_nonzero(ins & hi)
        if cap_m is not None:
            beyond = np.abs(t) - L / 2
            inp = (r <= core_m) & (beyond > cap_m[0]) & (beyond <= cap_m[1])
            caps[i] = np.count_nonzero(inp & ~hi), np.count_nonzero(inp & hi)
    return (core, shell) if cap_m is None else (core, shell, caps)


def shell_counts_grid(full_xyz: np.ndarray, centre: np.ndarray, axis: np.ndarray, length: np.ndarray,
                      core_m: float, shell_m: tuple[float, float], cap_m: tuple[float, float],
                      cell: float = 0.05):
    """``shell_counts`` with end caps, same counts, without a KD-tree: the full-resolution
    points in grid cells near any segment (``roi._near_cells_mask``) are bucketed in cells
    of ``cell`` m (``neighbours.sorted_cells``) and one numba pass per segment visits the
    cells within its reach (``kernel.segment_counts``) -> (core, shell, caps) (P, 2)."""
    from compute.bolts.kernel import segment_counts
    from compute.bolts.roi import _near_cells_mask
    from compute.neighbours import grid_dims, sorted_cells

    P = len(centre)
    core, shell, caps = (np.zeros((P, 2), np.int64) for _ in range(3))
    if P == 0 or len(full_xyz) == 0:
        return core, shell, caps
    reach = length / 2 + max(shell_m[1], cap_m[1])
    pts = np.ascontiguousarray(full_xyz[_near_cells_mask(full_xyz, centre, reach, cell=cell)], dtype=np.float64)
    if len(pts) == 0:
        return core, shell, caps
    lo, dims = grid_dims(pts, cell)
    g = sorted_cells(pts, cell, lo, dims)
    segment_counts(np.ascontiguousarray(pts[g.order]), g.keys, g.start, g.end, g.lo, g.cell, g.dims,
                   np.ascontiguousarray(centre, dtype=np.float64), np.ascontiguousarray(axis, dtype=np.float64),
                   np.ascontiguousarray(length, dtype=np.float64), float(core_m), float(shell_m[0]),
                   float(shell_m[1]), float(cap_m[0]), float(cap_m[1]), core, shell, caps)
    return core, shell, caps


def bar_pieces(xyz: np.ndarray, linearity: np.ndarray, full_xyz: np.ndarray, cfg,
               full_tree: cKDTree | None = None) -> Pieces:
    """Candidate bar pieces of the processed cloud xyz (N, 3) with linearity (N,), tested
    against the full-resolution cloud full_xyz (M, 3). ``cfg``: BoltsConfig (fields
    ``bar_*``, ``min_component_points``). With ``full_tree`` (a KD-tree of full_xyz) the
    counts come from the plain ``shell_counts``, else from ``shell_counts_grid``."""
    e = np.zeros(0)
    if len(xyz) == 0 or len(full_xyz) == 0:
        z = np.zeros((0, 3))
        zi = np.zeros((0, 2), np.int64)
        return Pieces(np.zeros(0, np.int64), np.zeros(0, np.int64), z, z, e, e, zi, zi, zi, e.astype(bool))
    idx = np.flatnonzero(linearity > np.percentile(linearity, cfg.bar_linearity_percentile))
    comp = radius_components(xyz[idx], cfg.bar_link_m)
    n = int(comp.max()) + 1 if len(comp) else 0
    cnt, centre, axis, length, rms = piece_lines(xyz[idx], comp, n)
    shape_ok = ((cnt >= cfg.min_component_points) & (length >= cfg.bar_min_length_m)
                & (length <= cfg.bar_max_length_m) & (rms <= cfg.bar_max_rms_m))
    core = np.full((n, 2), -1, np.int64)
    shell = np.full((n, 2), -1, np.int64)
    caps = np.full((n, 2), -1, np.int64)
    cap_m = (cfg.bar_cap_gap_m, cfg.bar_cap_end_m)
    todo = np.flatnonzero(shape_ok)
    if len(todo):
        shell_m = (cfg.bar_shell_inner_m, cfg.bar_shell_outer_m)
        if full_tree is None:
            core[todo], shell[todo], caps[todo] = shell_counts_grid(
                full_xyz, centre[todo], axis[todo], length[todo], cfg.bar_core_m, shell_m, cap_m)
        else:  # the plain path, over a KD-tree of full_xyz
            core[todo], shell[todo], caps[todo] = shell_counts(
                full_tree, full_xyz, centre[todo], axis[todo], length[todo], cfg.bar_core_m, shell_m, cap_m)
    # the freer half decides: shell / core there
    ratio = np.min(shell / np.maximum(core, 1), axis=1)
    keep = shape_ok & (core.sum(1) >= cfg.bar_min_core_points) & (ratio <= cfg.bar_max_shell_ratio)
    # and ends free on one side (its tip): a cable, a wire or a rock edge runs on
    keep &= caps.min(1) <= cfg.bar_max_cap_points
    return Pieces(idx, comp, centre, axis, length, rms, core, shell, caps, keep)
