"""Protrusion candidates: processed points that stand clear above all the surface around them.

A bolt's bar and nut stand 5-25 cm off the rock and are only a few centimetres wide, so
the top of a bolt lies more than ``min_height`` above every point of a lateral annulus
around it (4-8 cm: beyond the nut, over the plate and the rock at its rim), while nothing at
its own height lies a few centimetres beside it (the *ring*). A rock step or block edge
has the upper face at its own height in the annulus and the ring; a crest of rock, a
corner or a knob is wider than a bar. Unlike the bar-piece prefilter
(``compute.bolts.prefilter``) this needs no linear piece: it finds the short bars on big
plates whose few processed points are not linear (validation drives 1090-1092: with the
pieces, 60 of 68 bolts inside the ROIs instead of 54, for 141 more ROIs on 323).

Heights are measured along the excavation surface normal (PCA of the processed cloud
within ``protrusion_normal_scale_m``), turned to point into the excavation: towards the
centroid of the scan's 1 m slice across the drive (whose axis is the direction that the
surface normals are square to), and along that axis towards the middle of the scan (a
face). So the detector assumes a drive or similar elongated opening, as scanned
underground; where that direction lies (nearly) in the surface (a lone flat patch), a
point may stand out on either side. On blocky rock one scale's normal follows a joint face
or an overbreak rather than the excavation (at 0.4 m, 22 of 82 bolts on validation drive
1080 had it 30 deg or more off the simulator's design normal; the 7 bolts it left outside
every ROI had it 15-61 deg off), so with ``protrusion_more_normal_scales_m`` a point also
counts when it stands out along the normal of another scale. No one scale is right for
every bolt: the design normal itself in place of the 0.4 m one put fewer validation bolts
in ROIs (389 of 438 against 398).

Only points among the highest curvature or linearity (the stage's percentiles, about a
fifth of the points) are queried: on the validation drives every bolt with a protruding
point has one among them. The counts come from every point. One ROI
per connected group of protruding points, unless a bar-piece ROI lies within
``protrusion_skip_m``. All local frame, metres.

On by default (``bolts.protrusion``), with the detection verifier (``compute.bolts.verify``)
deciding which detections are bolts; one of its features is whether a detection was seen
only in these ROIs, where the network meets more rock steps and knobs. Validation drives
1090-1092 with both (when introduced): 47 TP / 1 FP against 44 / 6 for the bar pieces and
the 0.85 score threshold; held out (s201-s203, 1050) 197 / 9 against 179 / 6 (model card,
which has the current figures). With the verifier off, a detection none of whose points
lies in a bar-piece ROI must reach ``protrusion_min_bolt_score`` (0.88) instead of
``min_bolt_score`` (0.85). Retrained on these ROIs (``train-bolts --protrusion``) the
network did no better on validation.
"""
from __future__ import annotations

import numpy as np

MAX_DEPTH_M = 0.15  # annulus points further than this along the normal are not counted
SLICE_M = 1.0  # slice of the drive whose centroid marks the inside
SEED_CELL_M = 0.1  # points of one such cell share its normal
THIN_CELL_M = 0.05  # the normals' PCA runs over one centroid per such cell
SIDE_MIN_DEG = 15.0  # inward direction at least this far out of the surface: its side is known


def inward(centres: np.ndarray, weights: np.ndarray, normals: np.ndarray, slice_m: float = SLICE_M) -> np.ndarray:
    """Directions (S, 3) from each of centres (S, 3) (with point counts weights (S,) and
    unit surface normals (S, 3)) into the excavation. The drive's axis is the direction
    the walls and back do not face (least eigenvector of the normals' orientation tensor,
    whatever the scan's length); across it, to the weighted centroid of the centres in the
    same ``slice_m`` slice along it; along it, to the centroid of all of them."""
    w = np.asarray(weights, dtype=np.float64)
    cm = (centres * w[:, None]).sum(0) / w.sum()
    axis = np.linalg.eigh((normals * w[:, None]).T @ normals)[1][:, 0]
    q = centres - cm
    t = q @ axis
    sl = np.floor((t - t.min()) / slice_m).astype(np.int64)
    n = int(sl.max()) + 1
    sw = np.bincount(sl, w, minlength=n)
    sc = np.stack([np.bincount(sl, centres[:, k] * w, minlength=n) for k in range(3)], 1) / sw[:, None]
    d = sc[sl] - centres
    d -= np.outer(d @ axis, axis)  # across the drive: to the slice centroid
    return d - np.outer(t, axis)  # along it: to the middle


def _reach(cfg) -> float:
    """Radius (m) that holds a query point's annulus and ring: the annulus' outer radius
    laterally and ``MAX_DEPTH_M`` along the normal."""
    return float(np.hypot(cfg.protrusion_annulus_outer_m, MAX_DEPTH_M))


def _grid(xyz: np.ndarray, cell: float):
    """(points (N, 3) in cell order, ``neighbours.CellGrid``) of xyz bucketed in cells of ``cell``."""
    from compute.neighbours import grid_dims, sorted_cells

    p = np.ascontiguousarray(xyz, dtype=np.float64)
    lo, dims = grid_dims(p, cell, parallel=True)
    g = sorted_cells(p, cell, lo, dims)
    return np.ascontiguousarray(p[g.order]), g


def _centroids(ps: np.ndarray, g) -> np.ndarray:
    """Centroid (C, 3) of each occupied cell of ``_grid``'s (points in cell order, grid)."""
    return np.add.reduceat(ps, g.start, axis=0) / (g.end - g.start)[:, None]


def surface_normals(xyz: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Unit excavation-surface normal (N, 3) per point of xyz (N, 3), pointing into the
    excavation: least-variance direction, within ``scale`` of the centroid of the point's
    ``SEED_CELL_M`` grid cell, of the cloud thinned to one centroid per ``THIN_CELL_M``
    cell, oriented by ``inward``; (0, 0, 0) where that ball holds fewer than 10 of them. Also
    (N,) bool: the side is known, i.e. the inward direction lies ``SIDE_MIN_DEG`` or more
    out of the surface's plane (on a lone flat patch it lies in the plane, and either side
    may be the open one)."""
    return next(surface_normals_at(xyz, (scale,)))


def surface_normals_at(xyz: np.ndarray, scales):
    """``surface_normals`` for each of ``scales`` (m) in turn (a generator of (normals (N, 3),
    known (N,)) pairs); the thinned cloud and the seed cells are computed once for all of
    them."""
    from compute.bolts.kernel import ball_moments

    fine = _centroids(*_grid(xyz, THIN_CELL_M))  # the surface, thinned
    pg, g = _grid(xyz, SEED_CELL_M)
    per = g.end - g.start
    seeds = _centroids(pg, g)
    S = len(seeds)
    for scale in scales:
        ps, b = _grid(fine, scale / 2)
        count, mean, cov = np.zeros(S, np.int64), np.zeros((S, 3)), np.zeros((S, 3, 3))
        ball_moments(ps, b.keys, b.start, b.end, b.lo, b.cell, b.dims, seeds, float(scale), count, mean, cov)
        n = np.linalg.eigh(cov)[1][:, :, 0]
        n[count < 10] = 0.0
        d = inward(seeds, per.astype(np.float64), n)  # the drive's axis comes from these normals
        cos = np.einsum("ij,ij->i", n, d) / np.maximum(np.linalg.norm(d, axis=1), 1e-12)
        n *= np.where(cos < 0, -1.0, 1.0)[:, None]
        known = np.abs(cos) >= np.sin(np.radians(SIDE_MIN_DEG))
        out, side = np.empty((len(xyz), 3)), np.empty(len(xyz), bool)
        out[g.order] = np.repeat(n, per, axis=0)
        side[g.order] = np.repeat(known, per)
        yield out, side


def protrudes_reference(xyz: np.ndarray, query: np.ndarray, normal: np.ndarray, cfg) -> np.ndarray:
    """(Q,) bool per query point xyz[query] (Q,) with unit normal (Q, 3): at least
    ``protrusion_min_annulus_points`` points in the lateral annulus (within ``MAX_DEPTH_M``
    along the normal), at most ``protrusion_max_above`` of them less than
    ``protrusion_min_height_m`` below the point, and no point in the ring beside it at its
    own height. Plain KD-tree loop."""
    from scipy.spatial import cKDTree

    out = np.zeros(len(query), bool)
    if len(query) == 0:
        return out
    tree = cKDTree(xyz)
    for k, near in enumerate(tree.query_ball_point(xyz[query], _reach(cfg))):
        q = xyz[near] - xyz[query[k]]
        h = q @ normal[k]
        lat2 = np.einsum("ij,ij->i", q, q) - h * h
        inr = (lat2 > cfg.protrusion_ring_inner_m ** 2) & (lat2 < cfg.protrusion_ring_outer_m ** 2)
        ring = np.count_nonzero(inr & (np.abs(h) < cfg.protrusion_ring_height_m))
        ina = ((lat2 >= cfg.protrusion_annulus_inner_m ** 2) & (lat2 <= cfg.protrusion_annulus_outer_m ** 2)
               & (np.abs(h) <= MAX_DEPTH_M))
        ann = np.count_nonzero(ina)
        up = np.count_nonzero(ina & (h > -cfg.protrusion_min_height_m))
        out[k] = ring == 0 and ann >= cfg.protrusion_min_annulus_points and up <= cfg.protrusion_max_above * ann
    return out


def protrudes(xyz: np.ndarray, query: np.ndarray, normal: np.ndarray, cfg, grid=None) -> np.ndarray:
    """``protrudes_reference`` from one numba pass over xyz bucketed in grid cells
    (``grid``: ``_grid(xyz, cell)`` for any cell, by default the neighbourhood's reach;
    ``kernel.protrudes`` stops each query as soon as its answer is known)."""
    from compute.bolts.kernel import protrudes as kern

    out = np.zeros(len(query), bool)
    if len(query) == 0:
        return out
    reach = _reach(cfg)
    ps, g = grid if grid is not None else _grid(xyz, reach)
    rank = np.empty(len(ps), np.int64)
    rank[g.order] = np.arange(len(ps))
    kern(ps, g.keys, g.start, g.end, g.lo, g.cell, g.dims, rank[np.asarray(query, np.int64)],
         np.ascontiguousarray(normal, dtype=np.float64), reach, float(cfg.protrusion_annulus_inner_m),
         float(cfg.protrusion_annulus_outer_m), float(cfg.protrusion_min_height_m), MAX_DEPTH_M,
         float(cfg.protrusion_max_above), int(cfg.protrusion_min_annulus_points),
         float(cfg.protrusion_ring_inner_m), float(cfg.protrusion_ring_outer_m),
         float(cfg.protrusion_ring_height_m), out)
    return out


def normal_scales(cfg) -> tuple[float, ...]:
    """The surface-normal scales (m) a point may protrude along: ``protrusion_normal_scale_m``
    then ``protrusion_more_normal_scales_m``."""
    return (float(cfg.protrusion_normal_scale_m), *(float(v) for v in cfg.protrusion_more_normal_scales_m))


def protrusion_centres(xyz: np.ndarray, curvature: np.ndarray, linearity: np.ndarray, cfg,
                       covered: np.ndarray | None = None, reference: bool = False) -> np.ndarray:
    """ROI centres (C, 3): one per connected group (``protrusion_link_m``) of protruding
    points of the processed cloud xyz (N, 3) (curvature, linearity (N,)); a point protrudes
    if it does along the surface normal at any of ``normal_scales``. Except groups
    within ``protrusion_skip_m`` of a centre in ``covered`` (K, 3). ``cfg``: BoltsConfig;
    ``reference``: the plain ``protrudes_reference`` instead of the kernel."""
    from scipy.spatial import cKDTree

    from compute.neighbours import radius_components

    if len(xyz) == 0:
        return np.zeros((0, 3))
    query = np.flatnonzero((curvature > np.percentile(curvature, cfg.curvature_percentile))
                           | (linearity > np.percentile(linearity, cfg.bar_linearity_percentile)))
    if reference:
        def test(q, n):
            return protrudes_reference(xyz, q, n, cfg)
    else:
        grid = _grid(xyz, _reach(cfg))

        def test(q, n):
            return protrudes(xyz, q, n, cfg, grid)
    keep = np.zeros(len(query), bool)
    for normal, known in surface_normals_at(xyz, normal_scales(cfg)):
        normal, known = normal[query], known[query]
        todo = np.flatnonzero(~keep & np.any(normal != 0, axis=1))
        keep[todo] = test(query[todo], normal[todo])
        u = todo[~keep[todo] & ~known[todo]]  # the open side unknown: standing out on either side
        if len(u):
            keep[u] = test(query[u], -normal[u])
    top = query[keep]
    if len(top) == 0:
        return np.zeros((0, 3))
    pts = xyz[top]
    comp = radius_components(pts, cfg.protrusion_link_m)
    size = np.bincount(comp).astype(np.float64)
    centres = np.stack([np.bincount(comp, pts[:, k]) for k in range(3)], 1) / size[:, None]
    if covered is not None and len(covered):
        d, _ = cKDTree(covered).query(centres, k=1)
        centres = centres[d > cfg.protrusion_skip_m]
    return centres
