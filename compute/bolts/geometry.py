"""Per-bolt geometry from labelled bar points: instances, axis, collar, head, metrics.

All inputs and outputs in the local frame, metres. The bar points (plate and nut are
not labelled bolt by the segmenter) give the axis (PCA, then a cylinder of the bar's
radius); the end of the bar with plate, nut and rock on its line beyond it is the collar
end; the surrounding rock (the processed cloud) gives the surface: a plane through the rock
just outside the plate (``collar_ring`` from the axis) gives the collar (a height field
over the wider ``ring`` where that rock is missing), a plane at ``surface_scale`` the
excavation normal for the roof deviation. ``head_cap_points`` counts the cloud on the line
past the head (a bar ends free there).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from compute.neighbours import radius_components
from compute.orientation import axial_angle_deg, plane_basis, unit


@dataclass
class BoltGeom:
    centroid: np.ndarray  # (3,) of the bar points
    head: np.ndarray  # (3,) exposed end
    collar: np.ndarray  # (3,) axis meets the rock surface
    axis: np.ndarray  # (3,) unit, collar -> into rock
    exposed_length_m: float
    roof_deviation_deg: float | None
    surface_normal: np.ndarray  # (3,) unit, into the drive
    point_count: int
    radial_rms_m: float  # RMS distance of bar points from the axis
    radius_m: float = float("nan")  # bar radius of a free cylinder fit (``fit_radius``)


def fit_line(pts: np.ndarray, iters: int = 2, keep_m: float = 0.025) -> tuple[np.ndarray, np.ndarray]:
    """Robust PCA line (centre (3,), unit direction (3,)) through pts (P, 3): points
    farther than ``keep_m`` from the current line are dropped and the fit repeated."""
    sel = pts
    c, d = pts.mean(0), np.array([0.0, 0.0, 1.0])
    for _ in range(iters + 1):
        c = sel.mean(0)
        if len(sel) >= 2:
            _, _, vt = np.linalg.svd(sel - c, full_matrices=False)
            d = vt[0]
        r = _line_dist(pts, c, d)
        nxt = pts[r <= keep_m]
        if len(nxt) < max(3, len(pts) // 2):
            break
        sel = nxt
    return c, unit(d)


def fit_cylinder(pts: np.ndarray, radius: float, inits: list[np.ndarray],
                 centre: np.ndarray, reference: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Axis (centre (3,), unit direction (3,)) of a bar of known ``radius`` through pts
    (P, 3): robust (soft L1, 4 mm) least squares of (distance to axis - radius), started
    from each direction in ``inits``; the lowest cost wins. Short stubs, where PCA is
    ambiguous, are decided by the known radius. Solved by ``kernel.cylinder_lm`` (numba
    Levenberg-Marquardt, analytic Jacobian); ``reference``: scipy's ``least_squares`` with
    finite differences (the plain path the test compares with)."""
    best = None
    for d0 in inits:
        d0 = unit(d0)
        x, cost = _fit_axis(pts, centre, d0, radius, np.zeros(4), 0.004, reference)
        if best is None or cost < best[0]:
            best = (cost, *_axis_of(x, centre, d0, *plane_basis(d0)))
    return best[1], best[2]


def fit_radius(pts: np.ndarray, centre: np.ndarray, axis: np.ndarray, radius0: float = 0.011,
               reference: bool = False) -> float:
    """Radius (m) of the cylinder best fitting pts (P, 3), its axis free near centre (3,)
    / axis (3,): robust (soft L1, 2 mm) least squares of (distance to axis - r) over axis
    and r, from ``radius0``. A scan sees half a bar, so a fixed-radius fit
    (``fit_cylinder``) cannot tell a 16 mm hanger bar from a 22 mm bolt; this fit can,
    given ~20 points. ``reference`` as in ``fit_cylinder``."""
    x, _ = _fit_axis(pts, centre, unit(axis), None, np.r_[0.0, 0.0, 0.0, 0.0, radius0], 0.002, reference)
    return float(x[4])


def _axis_of(x: np.ndarray, c0: np.ndarray, d0: np.ndarray, u: np.ndarray, v: np.ndarray):
    """The axis (point (3,), unit direction (3,)) of the fit parameters x[:4]: the start
    c0 / d0 moved by x2 u + x3 v and turned by x0 u + x1 v (u, v span the plane normal to d0)."""
    return c0 + x[2] * u + x[3] * v, unit(d0 + x[0] * u + x[1] * v)


def _fit_axis(pts: np.ndarray, c0: np.ndarray, d0: np.ndarray, radius: float | None, x0: np.ndarray,
              f_scale: float, reference: bool) -> tuple[np.ndarray, float]:
    """Soft-L1 fit of a cylinder axis near c0 (3,) / unit d0 (3,) to pts (P, 3), of fixed
    ``radius``, or with ``radius`` None of free radius x[4] -> (parameters x (4 or 5,), cost)."""
    u, v = plane_basis(d0)
    c0 = np.asarray(c0, dtype=np.float64)
    if not reference:
        from compute.bolts.kernel import cylinder_lm

        return cylinder_lm(np.ascontiguousarray(pts, dtype=np.float64), c0, d0, u, v,
                           0.0 if radius is None else float(radius), radius is None,
                           np.asarray(x0, dtype=np.float64), float(f_scale), 100, 1e-10)
    from scipy.optimize import least_squares

    def res(x):
        return _line_dist(pts, *_axis_of(x, c0, d0, u, v)) - (x[4] if radius is None else radius)

    sol = least_squares(res, x0, loss="soft_l1", f_scale=f_scale, max_nfev=200)
    return sol.x, float(sol.cost)


def _line_dist(pts: np.ndarray, c: np.ndarray, d: np.ndarray) -> np.ndarray:
    v = pts - c
    return np.linalg.norm(v - np.outer(v @ d, d), axis=1)


def _plane(pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    c = pts.mean(0)
    _, _, vt = np.linalg.svd(pts - c, full_matrices=False)
    return c, vt[2]


def _surface_crossing(c: np.ndarray, d: np.ndarray, rock: np.ndarray, sc: np.ndarray,
                      sn: np.ndarray, t_range: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """Where the line c + t d meets the rock surface: a quadratic height field
    w(u, v) fitted to ``rock`` in the frame of the surface plane (sc, sn), every sign change
    of the gap along |t| <= 0.6 m (5 mm steps) refined by bisection, and the crossing
    nearest the bar's own extent ``t_range`` (tmin, tmax along d) kept: the quadratic can
    meet the line a second time out in the drive. Falls back to the plane."""
    u, v = plane_basis(sn)
    q = rock - sc
    uu, vv, ww = q @ u, q @ v, q @ sn
    A = np.stack([np.ones_like(uu), uu, vv, uu * uu, uu * vv, vv * vv], 1)
    coef = np.linalg.lstsq(A, ww, rcond=None)[0]

    def gap(t):
        p = c + np.multiply.outer(t, d) - sc
        a, b = p @ u, p @ v
        return p @ sn - (coef[0] + coef[1] * a + coef[2] * b + coef[3] * a * a + coef[4] * a * b + coef[5] * b * b)

    ts = np.linspace(-0.6, 0.6, 241)
    g = gap(ts)
    roots = []
    for k in np.flatnonzero(np.sign(g[:-1]) * np.sign(g[1:]) <= 0):
        lo, hi, glo = ts[k], ts[k + 1], g[k]
        for _ in range(30):
            mid = 0.5 * (lo + hi)
            gm = float(gap(np.array(mid)))
            if gm * glo > 0:
                lo, glo = mid, gm
            else:
                hi = mid
        roots.append(0.5 * (lo + hi))
    if not roots:  # no crossing in range: intersect the plane instead
        return c + d * float(np.dot(sc - c, sn) / np.dot(d, sn))
    r = np.asarray(roots)
    away = np.maximum(np.maximum(t_range[0] - r, r - t_range[1]), 0.0)
    return c + float(r[np.argmin(away)]) * d


def _collinear(pa: np.ndarray, pb: np.ndarray, la, lb, merge_angle_deg: float, merge_offset_m: float) -> bool:
    """Two bar pieces (points pa, pb; lines la, lb = (centre, direction)) of one bar?"""
    (ca, da), (cb, db) = la, lb
    small = min(len(pa), len(pb)) < 4
    return bool((axial_angle_deg(da, db) <= merge_angle_deg or small)
                and _line_dist(cb[None], ca, da)[0] <= merge_offset_m
                and _line_dist(ca[None], cb, db)[0] <= merge_offset_m * (3 if small else 1))


def instances(pts: np.ndarray, link_m: float, merge_gap_m: float = 0.12,
              merge_angle_deg: float = 15.0, merge_offset_m: float = 0.025) -> np.ndarray:
    """Instance label (P,) per bar point: radius components, then components of one bar
    split by occlusion merged when collinear (axes within ``merge_angle_deg``, each
    centroid within ``merge_offset_m`` of the other's line, ends within ``merge_gap_m``).

    Same result as ``instances_reference``, which compares every pair of components
    after each merge; here only pairs with points within ``merge_gap_m`` (one pair query)
    are compared, in the same order, and lines are refitted only for merged components."""
    lab = radius_components(pts, link_m)
    if len(pts) == 0:
        return lab
    pp = cKDTree(pts).query_pairs(merge_gap_m, output_type="ndarray")
    lines: dict[int, tuple] = {}

    def line(i):
        if i not in lines:
            lines[i] = fit_line(pts[lab == i])
        return lines[i]

    checked: set[tuple[int, int]] = set()  # (a, b) pairs found not collinear, unchanged since
    while True:
        la, lb = lab[pp[:, 0]], lab[pp[:, 1]]
        pairs = np.unique(np.stack([np.minimum(la, lb), np.maximum(la, lb)], 1)[la != lb], axis=0)
        merged = False
        for a, b in pairs:
            a, b = int(a), int(b)
            if (a, b) in checked:
                continue
            if _collinear(pts[lab == a], pts[lab == b], line(a), line(b), merge_angle_deg, merge_offset_m):
                lab[lab == b] = a
                lines.pop(a, None)
                lines.pop(b, None)
                checked = {(x, y) for x, y in checked if a not in (x, y) and b not in (x, y)}
                merged = True
                break
            checked.add((a, b))
        if not merged:
            break
    _, lab = np.unique(lab, return_inverse=True)
    return lab


def instances_reference(pts: np.ndarray, link_m: float, merge_gap_m: float = 0.12,
              merge_angle_deg: float = 15.0, merge_offset_m: float = 0.025) -> np.ndarray:
    """Plain reference of ``instances``: every pair of components compared after each merge."""
    lab = radius_components(pts, link_m)
    if len(pts) == 0:
        return lab
    changed = True
    while changed:
        changed = False
        ids = np.unique(lab)
        if len(ids) < 2:
            break
        lines = {i: fit_line(pts[lab == i]) for i in ids}
        trees = {i: cKDTree(pts[lab == i]) for i in ids}
        for a in ids:
            for b in ids:
                if b <= a:
                    continue
                gap = trees[a].query(pts[lab == b], k=1)[0].min()
                if gap > merge_gap_m:
                    continue
                if _collinear(pts[lab == a], pts[lab == b], lines[a], lines[b], merge_angle_deg, merge_offset_m):
                    lab[lab == b] = a
                    changed = True
                    break
            if changed:
                break
    _, lab = np.unique(lab, return_inverse=True)
    return lab


def bolt_geometry(bar: np.ndarray, rock_xyz: np.ndarray, rock_tree: cKDTree,
                  ring: tuple[float, float] = (0.1, 0.3), surface_scale: float = 0.75,
                  exclude_m: float = 0.2, bar_radius: float | None = 0.011,
                  cap_m: tuple[float, float] = (0.05, 0.1),
                  collar_ring: tuple[float, float] = (0.09, 0.16),
                  collar_max_depth_m: float | None = None) -> BoltGeom | None:
    """Geometry of one bolt from its bar points (P, 3) and the rock cloud (N, 3) + tree.

    ``bar_radius``: known bar radius for a cylinder fit of the axis (None: PCA only).
    ``cap_m`` = (radius, length): the rock points within radius of the line and up to
    length beyond each end of the bar decide which end is the collar (the fuller side).
    ``collar_max_depth_m``: the collar lies at most this far along the axis beyond the bar
    points' inner end (the nut and plate under the visible bar are a few cm tall); None: no
    bound. None when there is no rock around it to define the surface.
    """
    c, d = fit_line(bar)
    near = np.sort(rock_tree.query_ball_point(c, surface_scale))  # sorted: same fit from any tree over these points
    if len(near) < 10:
        return None
    rock = rock_xyz[near]
    rd = _line_dist(rock, c, d)
    far = rock[rd > exclude_m]
    if len(far) < 10:
        far = rock[rd > ring[0]]
        if len(far) < 10:
            return None
    sc, sn = _plane(far)
    ringpts = rock[(rd >= ring[0]) & (rd <= ring[1])]
    if np.dot(sn, c - sc) < 0:  # surface normal points into the drive, towards the bar
        sn = -sn
    if bar_radius:
        c, d = fit_cylinder(bar, bar_radius, [d, sn], c)
    # orient the axis collar -> into the rock. The side of the rock's centroid 0.75 m
    # around is no guide for a short bar on a curved back; the bar's ends are: the plate,
    # the nut and the rock lie on the line beyond its inner end, nothing beyond its head
    t = (bar - c) @ d
    tr, on = (rock - c) @ d, _line_dist(rock, c, d) <= cap_m[0]
    inner = np.count_nonzero(on & (tr > t.max() + 0.005) & (tr <= t.max() + cap_m[1]))
    outer = np.count_nonzero(on & (tr < t.min() - 0.005) & (tr >= t.min() - cap_m[1]))
    if outer > 2 * inner + 2:
        d, t = -d, -t
    elif not inner > 2 * outer + 2 and np.dot(d, sn) > 0:  # undecided: the centroid's side
        d, t = -d, -t
    if np.dot(d, sn) > 0:
        sn = -sn
    surf = ringpts if len(ringpts) >= 12 else far
    collar = _surface_crossing(c, d, surf, sc, sn, (float(t.max()), float(t.max())))
    rd = _line_dist(rock, c, d)
    foot = rock[(rd >= collar_ring[0]) & (rd <= collar_ring[1]) & (np.abs((rock - c) @ d - t.max()) <= 0.3)]
    if len(foot) >= 12:
        # the rock just outside the plate, fitted by a plane: the quadratic over the wider
        # ring bends towards the rim of a hollow the bolt sits in and puts the collar deep
        fc, fn = _plane(foot)
        if abs(np.dot(d, fn)) > 0.2:
            collar = c + d * float(np.dot(fc - c, fn) / np.dot(d, fn))
    if (collar - c) @ d < t.max() - 0.02:
        # no crossing behind the bar's inner end (bar points would lie inside the rock):
        # the plane through the ring instead, else the bar's inner end itself
        pc_, pn = _plane(surf)
        tp = float(np.dot(pc_ - c, pn) / np.dot(d, pn)) if abs(np.dot(d, pn)) > 1e-6 else -np.inf
        collar = c + d * (tp if tp >= t.max() - 0.02 else float(t.max()))
    if collar_max_depth_m is not None and (collar - c) @ d > t.max() + collar_max_depth_m:
        # rock around the collar lying deeper than the plate (a bolt on a knob or rib): the
        # surface there is not where the bar enters the rock
        collar = c + d * (float(t.max()) + collar_max_depth_m)
    proj = (bar - collar) @ (-d)
    exposed = float(max(proj.max(), 0.0))
    head = collar - d * exposed
    return BoltGeom(
        centroid=bar.mean(0), head=head, collar=collar, axis=unit(d), exposed_length_m=exposed,
        roof_deviation_deg=float(axial_angle_deg(d, sn)), surface_normal=unit(sn),
        point_count=len(bar), radial_rms_m=float(np.sqrt(np.mean(_line_dist(bar, c, d) ** 2))),
        radius_m=fit_radius(bar, c, d, bar_radius or 0.011) if len(bar) >= 6 else float("nan"),
    )


def head_cap_points(g: BoltGeom, rock_xyz: np.ndarray, rock_tree: cKDTree, radius: float = 0.05,
                    span: tuple[float, float] = (0.01, 0.1)) -> int:
    """Rock-cloud points on the bolt's line beyond its head: within ``radius`` of the axis,
    span[0] < distance past the head <= span[1] (m). A bar ends free at its head; a
    protruding rock rib or a hanger's bend goes on."""
    near = rock_tree.query_ball_point(g.head, float(np.hypot(span[1], radius)))
    if not near:
        return 0
    q = rock_xyz[near]
    t = (q - g.head) @ (-g.axis)
    return int(np.count_nonzero((_line_dist(q, g.head, g.axis) <= radius) & (t > span[0]) & (t <= span[1])))

