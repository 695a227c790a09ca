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

A piece too long or too crooked for a bar (``bar_split``: a bar joined to mesh wire, a
strap, its own plate or a rock edge at its foot) is first cut into straight segments
(``split_lines``: RANSAC lines within ``bar_split_tol_m``, cut at gaps), which then take
the same tests. Last, a bar stands out of the rock, a wire, strap or rock edge lies along
it: a kept piece's line must lie within ``bar_max_surface_angle_deg`` of the surface
normal (PCA of the processed cloud within ``bar_surface_scale_m``).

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
    surface_angle: np.ndarray | None = None  # (P,) deg between line and surface normal (nan: not measured)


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


def _near_cell_grid(xyz: np.ndarray, centre: np.ndarray, reach, cell: float):
    """The points of xyz (M, 3) in grid cells near the centres (C, 3) (``roi._near_cells_mask``
    with ``reach``, scalar or (C,)), bucketed in cells of ``cell`` m -> (points (K, 3) in
    cell order, ``neighbours.CellGrid``) for the kernels, or None when there are none."""
    from compute.bolts.roi import _near_cells_mask
    from compute.neighbours import grid_dims, sorted_cells

    pts = np.ascontiguousarray(xyz[_near_cells_mask(xyz, centre, reach, cell=cell)], dtype=np.float64)
    if len(pts) == 0:
        return None
    lo, dims = grid_dims(pts, cell, parallel=True)
    g = sorted_cells(pts, cell, lo, dims)
    return np.ascontiguousarray(pts[g.order]), g


def shell_counts_grid(full_xyz: np.ndarray, centre: np.ndarray, axis: np.ndarray, length: np.ndarray,
                      core_m: float, shell_m: tuple[float, float], cap_m: tuple[float, float],
                      cell: float = 0.05):
    """``shell_counts`` with end caps, same counts, without a KD-tree: the full-resolution
    points in grid cells near any segment (``roi._near_cells_mask``) are bucketed in cells
    of ``cell`` m (``neighbours.sorted_cells``) and one numba pass per segment visits the
    cells within its reach (``kernel.segment_counts``) -> (core, shell, caps) (P, 2)."""
    from compute.bolts.kernel import segment_counts

    P = len(centre)
    core, shell, caps = (np.zeros((P, 2), np.int64) for _ in range(3))
    if P == 0 or len(full_xyz) == 0:
        return core, shell, caps
    grid = _near_cell_grid(full_xyz, centre, length / 2 + max(shell_m[1], cap_m[1]), cell)
    if grid is None:
        return core, shell, caps
    pts, g = grid
    segment_counts(pts, g.keys, g.start, g.end, g.lo, g.cell, g.dims,
                   np.ascontiguousarray(centre, dtype=np.float64), np.ascontiguousarray(axis, dtype=np.float64),
                   np.ascontiguousarray(length, dtype=np.float64), float(core_m), float(shell_m[0]),
                   float(shell_m[1]), float(cap_m[0]), float(cap_m[1]), core, shell, caps)
    return core, shell, caps


LINE_HYPOTHESES = 64  # RANSAC line hypotheses per round of ``split_lines``


def split_lines_reference(pts: np.ndarray, start: np.ndarray, end: np.ndarray, tol: float, min_pts: int,
                          link: float, max_lines: int, hypotheses: int = LINE_HYPOTHESES) -> np.ndarray:
    """Straight segments in each piece: pts (K, 3) grouped by piece (rows start[p]:end[p])
    -> labels (K,) int64, segment id 0.. in order of discovery, -1 in none.

    Per piece, up to ``max_lines`` rounds: of ``hypotheses`` lines through fixed pairs of
    the remaining points (``kernel._line_hypothesis``; pairs closer than 1 cm skipped) the
    one with most points within ``tol`` wins, is refitted (centroid and principal axis of
    those points), and its points within ``tol`` are cut along the line at gaps over
    ``link``; runs of >= ``min_pts`` points become segments; all of them leave the rest.
    The plain loop that ``kernel.split_lines`` is tested against."""
    from compute.bolts.kernel import _line_hypothesis

    def near(q, c, d):  # (mask of points within tol of the line c + t d, their t)
        v = q - c
        t = v @ d
        return np.einsum("ij,ij->i", v, v) - t * t <= tol * tol, t

    labels = np.full(len(pts), -1, np.int64)
    nseg = 0
    for s0, e0 in zip(start, end):
        left = np.arange(s0, e0)
        for _ in range(max_lines):
            if len(left) < min_pts:
                break
            q = pts[left]
            best, line = -1, None
            for k in range(hypotheses):
                a, b = _line_hypothesis(k, len(left))
                d = q[b] - q[a]
                L = np.sqrt(d @ d)
                if L <= 0.01:
                    continue
                d = d / L
                cnt = int(np.count_nonzero(near(q, q[a], d)[0]))
                if cnt > best:
                    best, line = cnt, (q[a], d)
            if best < min_pts:
                break
            inl = near(q, *line)[0]
            c = q[inl].mean(0)
            u = np.linalg.eigh((q[inl] - c).T @ (q[inl] - c))[1][:, 2]
            inl, t = near(q, c, u)
            pos = np.flatnonzero(inl)
            o = pos[np.argsort(t[pos], kind="stable")]
            for run in np.split(o, np.flatnonzero(np.diff(t[o]) > link) + 1):
                if len(run) >= min_pts:
                    labels[left[run]] = nseg
                    nseg += 1
            left = left[~inl]
    return labels


def split_rejected(pts: np.ndarray, comp: np.ndarray, rejected: np.ndarray, cfg, reference: bool = False) -> np.ndarray:
    """Piece labels (K,) with each ``rejected`` piece's straight segments (``split_lines``)
    as new pieces, numbered after the existing ones; its other points keep their label.
    pts (K, 3) the pieces' points, comp (K,) their labels 0..P-1, rejected (P,) bool."""
    from compute.bolts.candidates import label_groups

    groups = label_groups(comp)
    todo = [groups[c] for c in np.flatnonzero(rejected)]
    if not todo:
        return comp
    rows = np.concatenate(todo)
    lens = np.array([len(g) for g in todo])
    end = np.cumsum(lens)
    start = end - lens
    sub = np.ascontiguousarray(pts[rows], dtype=np.float64)
    args = (float(cfg.bar_split_tol_m), int(cfg.min_component_points), float(cfg.bar_link_m),
            int(cfg.bar_split_max_lines))
    if reference:
        lab = split_lines_reference(sub, start, end, *args)
    else:
        from compute.bolts.kernel import split_lines

        lab = np.full(len(sub), -1, np.int64)
        split_lines(sub, start.astype(np.int64), end.astype(np.int64), *args, LINE_HYPOTHESES, lab)
    out = comp.copy()
    hit = lab >= 0
    out[rows[hit]] = int(comp.max()) + 1 + lab[hit]
    return out


def surface_angles_reference(xyz: np.ndarray, centre: np.ndarray, axis: np.ndarray, scale: float) -> np.ndarray:
    """Angle (deg, (P,)) between each line (centre (P, 3), unit axis (P, 3)) and the surface
    normal there: the least-variance direction of the processed points xyz (N, 3) within
    ``scale`` of the centre (nan with fewer than 10). Plain KD-tree loop."""
    out = np.full(len(centre), np.nan)
    if len(centre) == 0 or len(xyz) == 0:
        return out
    tree = cKDTree(xyz)
    for i, near in enumerate(tree.query_ball_point(centre, scale)):
        if len(near) < 10:
            continue
        q = xyz[near] - xyz[near].mean(0)
        n = np.linalg.eigh(q.T @ q)[1][:, 0]
        out[i] = np.degrees(np.arccos(min(1.0, abs(float(n @ axis[i])))))
    return out


def surface_angles(xyz: np.ndarray, centre: np.ndarray, axis: np.ndarray, scale: float) -> np.ndarray:
    """``surface_angles_reference`` from one numba pass over the processed points near the
    centres bucketed in cells of ``scale`` (``kernel.ball_moments``) and a batched eigh."""
    from compute.bolts.kernel import ball_moments

    P = len(centre)
    out = np.full(P, np.nan)
    if P == 0 or len(xyz) == 0:
        return out
    grid = _near_cell_grid(xyz, centre, scale, scale)
    if grid is None:
        return out
    pts, g = grid
    count, mean, cov = np.zeros(P, np.int64), np.zeros((P, 3)), np.zeros((P, 3, 3))
    ball_moments(pts, g.keys, g.start, g.end, g.lo, g.cell, g.dims,
                 np.ascontiguousarray(centre, dtype=np.float64), float(scale), count, mean, cov)
    ok = count >= 10
    if ok.any():
        n = np.linalg.eigh(cov[ok])[1][:, :, 0]
        out[ok] = np.degrees(np.arccos(np.minimum(1.0, np.abs(np.einsum("ij,ij->i", n, axis[ok])))))
    return out


def _shape_ok(cnt: np.ndarray, length: np.ndarray, rms: np.ndarray, cfg) -> np.ndarray:
    """(P,) bool: a piece of cnt points, extent ``length`` and line RMS ``rms`` (each (P,))
    is as short and straight as a bar (``cfg``: BoltsConfig)."""
    return ((cnt >= cfg.min_component_points) & (length >= cfg.bar_min_length_m)
            & (length <= cfg.bar_max_length_m) & (rms <= cfg.bar_max_rms_m))


def bar_pieces(xyz: np.ndarray, linearity: np.ndarray, full_xyz: np.ndarray, cfg,
               full_tree: cKDTree | None = None, removed_xyz: np.ndarray | None = None) -> Pieces:
    """Candidate bar pieces of the processed cloud xyz (N, 3) with linearity (N,), tested
    against the full-resolution cloud full_xyz (M, 3). ``cfg``: BoltsConfig (fields
    ``bar_*``, ``min_component_points``). With ``full_tree`` (a KD-tree of full_xyz) the
    counts come from the plain ``shell_counts``, else from ``shell_counts_grid``.
    removed_xyz (O, 3): the full-resolution points that outlier removal dropped; with
    ``cfg.bar_count_removed`` the core, shell and cap counts include them (a sparse return
    beside a rock edge or a wire is still a surface there, see ``BoltsConfig``)."""
    e = np.zeros(0)
    if len(xyz) == 0 or len(full_xyz) == 0:
        z = np.zeros((0, 3))
        zi = np.zeros((0, 2), np.int64)
        return Pieces(np.zeros(0, np.int64), np.zeros(0, np.int64), z, z, e, e, zi, zi, zi, e.astype(bool), e)
    idx = np.flatnonzero(linearity > np.percentile(linearity, cfg.bar_linearity_percentile))
    comp = radius_components(xyz[idx], cfg.bar_link_m)
    n = int(comp.max()) + 1 if len(comp) else 0
    cnt, centre, axis, length, rms = piece_lines(xyz[idx], comp, n)
    if cfg.bar_split and n:  # too long or too crooked for a bar: its straight segments instead
        rejected = ((cnt >= cfg.min_component_points) & (length >= cfg.bar_min_length_m)
                    & (length <= cfg.bar_split_max_length_m) & ~_shape_ok(cnt, length, rms, cfg))
        comp = split_rejected(xyz[idx], comp, rejected, cfg)
        n = int(comp.max()) + 1
        cnt, centre, axis, length, rms = piece_lines(xyz[idx], comp, n)
    shape_ok = _shape_ok(cnt, length, rms, cfg)
    # a bar stands out of the rock, a wire, a strap or a rock edge lies along it (tested
    # before the full-resolution counts: it needs only the processed cloud)
    angle = np.full(n, np.nan)
    if cfg.bar_max_surface_angle_deg < 90:
        todo = np.flatnonzero(shape_ok)
        angle[todo] = surface_angles(xyz, centre[todo], axis[todo], cfg.bar_surface_scale_m)
        shape_ok &= ~(angle > cfg.bar_max_surface_angle_deg)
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
        if removed_xyz is not None and len(removed_xyz) and cfg.bar_count_removed:
            more = (shell_counts_grid(removed_xyz, centre[todo], axis[todo], length[todo], cfg.bar_core_m, shell_m, cap_m)
                    if full_tree is None else
                    shell_counts(cKDTree(removed_xyz), removed_xyz, centre[todo], axis[todo], length[todo],
                                 cfg.bar_core_m, shell_m, cap_m))
            for total, extra in zip((core, shell, caps), more):
                total[todo] += extra  # counts of disjoint point sets add
    # the freer half decides: shell / core there
    ratio = np.min(shell / np.maximum(core, 1), axis=1)
    keep = shape_ok & (core.sum(1) >= cfg.bar_min_core_points) & (ratio <= cfg.bar_max_shell_ratio)
    # and ends free on one side (its tip): a cable, a wire or a rock edge runs on
    keep &= caps.min(1) <= cfg.bar_max_cap_points
    return Pieces(idx, comp, centre, axis, length, rms, core, shell, caps, keep, angle)
