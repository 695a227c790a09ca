"""Plain reference implementation of the cone and crossing tests: Python loops over
bolts, sets and planes, one point-in-polygon walk per candidate. Slow; it exists so that
tests can check the vectorised ``core`` against something obviously correct."""
from __future__ import annotations

import math

import numpy as np

from compute.orientation import axial_angle_deg

from .core import PARALLEL_EPS
from .geometry import BoltArrays, PlaneArrays, SetArrays
from .outcome import RawTests


def _dot(a, b) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _point_in_polygon(x: float, y: float, poly: list[tuple[float, float]]) -> bool:
    inside = False
    n = len(poly)
    for i in range(n):
        ax, ay = poly[i]
        bx, by = poly[(i + 1) % n]
        if (ay > y) != (by > y) and x < ax + (y - ay) * (bx - ax) / (by - ay):
            inside = not inside
    return inside


def _distance_to_boundary(x: float, y: float, poly: list[tuple[float, float]]) -> float:
    best = math.inf
    n = len(poly)
    for i in range(n):
        ax, ay = poly[i]
        bx, by = poly[(i + 1) % n]
        dx, dy = bx - ax, by - ay
        ll = dx * dx + dy * dy
        s = 0.0 if ll == 0 else min(max(((x - ax) * dx + (y - ay) * dy) / ll, 0.0), 1.0)
        best = min(best, math.hypot(x - ax - s * dx, y - ay - s * dy))
    return best


def raw_tests_reference(ba: BoltArrays, sa: SetArrays, pa: PlaneArrays, margin: float) -> RawTests:
    B, S = len(ba.ids), len(sa.ids)
    psi = np.zeros((B, S))
    for i in range(B):
        for j in range(S):
            psi[i, j] = float(axial_angle_deg(ba.axis[i], sa.normals[j]))
    rows = []
    for i in range(B):
        c, a, emb = ba.collar[i].tolist(), ba.axis[i].tolist(), float(ba.embedded[i])
        for p in range(len(pa.ids)):
            poly = pa.polygon(p)
            if len(poly) < 3:
                continue
            n, q = pa.normal[p].tolist(), pa.centroid[p].tolist()
            d = _dot(a, n)
            if abs(d) < PARALLEL_EPS:
                continue
            t = (_dot(q, n) - _dot(c, n)) / d
            if not (0.0 <= t <= emb):
                continue
            pt = [c[k] + t * a[k] for k in range(3)]
            w = [pt[k] - q[k] for k in range(3)]
            x, y = _dot(w, pa.u[p].tolist()), _dot(w, pa.v[p].tolist())
            if _point_in_polygon(x, y, poly) or (margin > 0 and _distance_to_boundary(x, y, poly) <= margin):
                beta = 90.0 - float(axial_angle_deg(ba.axis[i], pa.normal[p]))
                rows.append((i, p, t, beta, pt))
    return RawTests(
        psi=psi,
        cross_bolt=np.array([r[0] for r in rows], dtype=np.int64),
        cross_plane=np.array([r[1] for r in rows], dtype=np.int64),
        depth=np.array([r[2] for r in rows], dtype=np.float64),
        beta=np.array([r[3] for r in rows], dtype=np.float64),
        point=np.array([r[4] for r in rows], dtype=np.float64).reshape(-1, 3),
    )
