"""Fast (vectorised numpy) cone and crossing tests.

Cone test: psi = axial angle between a bolt's axis and a set's normal (its pole); the
bolt is inside that set's cone when psi <= the half-angle.

Crossing test: the embedded bar (see ``geometry``) crosses a plane when the segment meets
the infinite plane at a depth 0 <= t <= embedded and the meeting point lies inside the
plane's outline polygon (even-odd rule) or within ``persistence_margin_m`` of its
boundary. Bars parallel to a plane (|axis . n| < 1e-9) never cross it. Per crossing
beta = 90 - psi, with psi the axial angle between the axis and that plane's normal.

Work: a (B, P) segment/plane pass, a bounding-circle cull, then an exact polygon test on
the surviving candidates over their own edges only (no padding).
"""
from __future__ import annotations

import numpy as np

from compute.orientation import axial_angle_deg

from .geometry import BoltArrays, PlaneArrays, SetArrays
from .outcome import RawTests

PARALLEL_EPS = 1e-9


def cone_angles(ba: BoltArrays, sa: SetArrays) -> np.ndarray:
    """psi (B, S) deg between every bolt axis and every set pole."""
    if not len(ba.ids) or not len(sa.ids):
        return np.zeros((len(ba.ids), len(sa.ids)))
    return axial_angle_deg(ba.axis[:, None, :], sa.normals[None, :, :])


def _group_index(counts: np.ndarray, starts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For K groups of ``counts`` (K,) items beginning at ``starts`` (K,) in a flat array:
    (group index, flat item index), each of length sum(counts)."""
    total = int(counts.sum())
    group = np.repeat(np.arange(len(counts)), counts)
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    item = np.arange(total) - np.repeat(first - starts, counts)
    return group, item


def _inside_polygons(pa: PlaneArrays, plane: np.ndarray, x: np.ndarray, y: np.ndarray,
                     margin: float) -> np.ndarray:
    """Point (x[k], y[k]) in the outline of plane index plane[k], grown by ``margin``. (K,) bool."""
    counts = pa.edge_count[plane]
    g, e = _group_index(counts, pa.edge_start[plane])
    px, py = x[g], y[g]
    ax, ay, bx, by = pa.ax[e], pa.ay[e], pa.bx[e], pa.by[e]
    straddle = (ay > py) != (by > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        xcross = ax + (py - ay) * (bx - ax) / (by - ay)
    hits = straddle & (px < xcross)
    inside = np.bincount(g, weights=hits, minlength=len(x)).astype(np.int64) % 2 == 1
    if margin > 0:
        dx, dy = bx - ax, by - ay
        ll = dx * dx + dy * dy
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.clip(np.where(ll > 0, ((px - ax) * dx + (py - ay) * dy) / ll, 0.0), 0.0, 1.0)
        d2 = (px - ax - s * dx) ** 2 + (py - ay - s * dy) ** 2
        first = np.concatenate([[0], np.cumsum(counts)[:-1]])
        inside |= np.minimum.reduceat(d2, first) <= margin * margin
    return inside


def crossings(ba: BoltArrays, pa: PlaneArrays, margin: float):
    """All bar/plane crossings: (bolt idx, plane idx, depth m, beta deg, point (K, 3))."""
    B, P = len(ba.ids), len(pa.ids)
    empty = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0), np.zeros(0), np.zeros((0, 3)))
    if not B or not P:
        return empty
    denom = ba.axis @ pa.normal.T  # (B, P)
    offset = np.einsum("pj,pj->p", pa.centroid, pa.normal)[None, :] - ba.collar @ pa.normal.T
    with np.errstate(divide="ignore", invalid="ignore"):
        t = offset / denom
    ok = (np.abs(denom) >= PARALLEL_EPS) & (t >= 0.0) & (t <= ba.embedded[:, None])
    ok &= (pa.edge_count >= 3)[None, :]
    b, p = np.nonzero(ok)
    if not len(b):
        return empty
    t = t[b, p]
    pt = ba.collar[b] + t[:, None] * ba.axis[b]
    w = pt - pa.centroid[p]
    x = np.einsum("kj,kj->k", w, pa.u[p])
    y = np.einsum("kj,kj->k", w, pa.v[p])
    reach = pa.radius[p] + margin
    near = x * x + y * y <= reach * reach
    b, p, t, pt, x, y = b[near], p[near], t[near], pt[near], x[near], y[near]
    if not len(b):
        return empty
    keep = _inside_polygons(pa, p, x, y, margin)
    b, p, t, pt = b[keep], p[keep], t[keep], pt[keep]
    beta = 90.0 - axial_angle_deg(ba.axis[b], pa.normal[p])
    return b, p, t, beta, pt


def raw_tests(ba: BoltArrays, sa: SetArrays, pa: PlaneArrays, margin: float) -> RawTests:
    b, p, t, beta, pt = crossings(ba, pa, margin)
    return RawTests(cone_angles(ba, sa), b, p, t, beta, pt)
