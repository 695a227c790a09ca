"""Labelled triangle meshes: the scene the scanner ray-casts, plus primitive builders.

A ``Part`` is vertices (V,3) float64 in the scene frame, triangles (T,3) int64 and per
triangle int32 labels (class_id, set_id, plane_id, bolt_id). ``Scene`` concatenates parts.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from compute.model import CLASS_ID
from compute.orientation import plane_basis, unit


@dataclass
class Part:
    vertices: np.ndarray
    triangles: np.ndarray
    class_id: np.ndarray
    set_id: np.ndarray
    plane_id: np.ndarray
    bolt_id: np.ndarray
    reflectivity: np.ndarray  # (T,) float32 material albedo for the intensity model
    object_id: np.ndarray | None = None  # (T,) int32 distractor object id (None: all -1)
    shadow: np.ndarray | None = None  # (T,) bool: the scanner gets no return here (None: none)

    @classmethod
    def uniform(cls, vertices, triangles, cls_name: str, reflectivity: float,
                bolt_id: int = -1) -> "Part":
        t = len(triangles)
        full = lambda v: np.full(t, v, dtype=np.int32)  # noqa: E731
        return cls(np.asarray(vertices, np.float64), np.asarray(triangles, np.int64),
                   full(CLASS_ID[cls_name]), full(-1), full(-1), full(bolt_id),
                   np.full(t, reflectivity, np.float32))


@dataclass
class Scene:
    parts: list[Part] = field(default_factory=list)

    def add(self, part: Part | None) -> None:
        if part is not None and len(part.triangles):
            self.parts.append(part)

    def merged(self) -> Part:
        vs, ts, off = [], [], 0
        for p in self.parts:
            vs.append(p.vertices)
            ts.append(p.triangles + off)
            off += len(p.vertices)
        cat = lambda name: np.concatenate([getattr(p, name) for p in self.parts])  # noqa: E731
        obj = np.concatenate([p.object_id if p.object_id is not None
                              else np.full(len(p.triangles), -1, np.int32) for p in self.parts])
        shadow = np.concatenate([p.shadow if p.shadow is not None
                                 else np.zeros(len(p.triangles), bool) for p in self.parts])
        return Part(np.concatenate(vs), np.concatenate(ts), cat("class_id"), cat("set_id"),
                    cat("plane_id"), cat("bolt_id"), cat("reflectivity"), obj.astype(np.int32),
                    shadow)


def grid_triangles(n0: int, n1: int) -> np.ndarray:
    """Triangles of an n0 x n1 vertex grid (row-major), (2 (n0-1)(n1-1), 3)."""
    i, j = np.meshgrid(np.arange(n0 - 1), np.arange(n1 - 1), indexing="ij")
    a = (i * n1 + j).ravel()
    b, c, d = a + 1, a + n1, a + n1 + 1
    return np.concatenate([np.stack([a, c, b], 1), np.stack([b, c, d], 1)]).astype(np.int64)




def tube(path: np.ndarray, radius, n_around: int = 12, caps: bool = True):
    """A tube along polyline ``path`` (M,3) with radius (scalar or (M,)) -> (V,3), (T,3)."""
    path = np.asarray(path, np.float64)
    m = len(path)
    radius = np.broadcast_to(np.asarray(radius, np.float64), (m,))
    tang = np.gradient(path, axis=0)
    tang = unit(tang)
    e1, _ = plane_basis(tang[0])
    rings = []
    prev = e1
    ang = np.linspace(0, 2 * np.pi, n_around, endpoint=False)
    for k in range(m):  # parallel transport of the frame along the path
        u = unit(prev - (prev @ tang[k]) * tang[k])
        w = np.cross(tang[k], u)
        rings.append(path[k] + radius[k] * (np.cos(ang)[:, None] * u + np.sin(ang)[:, None] * w))
        prev = u
    v = np.concatenate(rings)
    tris = []
    for k in range(m - 1):
        a = k * n_around + np.arange(n_around)
        b = k * n_around + (np.arange(n_around) + 1) % n_around
        tris += [np.stack([a, b, a + n_around], 1), np.stack([b, b + n_around, a + n_around], 1)]
    t = np.concatenate(tris)
    if caps:
        c0, c1 = len(v), len(v) + 1
        v = np.concatenate([v, path[:1], path[-1:]])
        a = np.arange(n_around)
        b = (a + 1) % n_around
        last = (m - 1) * n_around
        t = np.concatenate([t, np.stack([np.full(n_around, c0), b, a], 1),
                            np.stack([np.full(n_around, c1), last + a, last + b], 1)])
    return v, t.astype(np.int64)


def cylinder(p0: np.ndarray, p1: np.ndarray, radius: float, n_around: int = 12):
    return tube(np.stack([p0, p1]), radius, n_around)


def disk_surface(centre, normal, radius, height_fn, n_r: int = 6, n_a: int = 24):
    """A surface of revolution z = height_fn(r) over a disk (fan grid) -> (V,3), (T,3)."""
    e1, e2 = plane_basis(unit(normal))
    rr = np.linspace(0, radius, n_r + 1)[1:]
    ang = np.linspace(0, 2 * np.pi, n_a, endpoint=False)
    R, A = np.meshgrid(rr, ang, indexing="ij")
    h = height_fn(R)
    pts = (centre + R[..., None] * (np.cos(A)[..., None] * e1 + np.sin(A)[..., None] * e2)
           + h[..., None] * normal)
    v = np.concatenate([[centre + height_fn(np.zeros(1))[0] * normal], pts.reshape(-1, 3)])
    tris = [np.stack([np.zeros(n_a, int), 1 + (np.arange(n_a) + 1) % n_a, 1 + np.arange(n_a)], 1)]
    for i in range(n_r - 1):
        a = 1 + i * n_a + np.arange(n_a)
        b = 1 + i * n_a + (np.arange(n_a) + 1) % n_a
        tris += [np.stack([a, b, a + n_a], 1), np.stack([b, b + n_a, a + n_a], 1)]
    return v, np.concatenate(tris).astype(np.int64)


def box(centre, axes, half):
    """Oriented box: axes (3,3) rows unit, half extents (3,) -> (8,3), (12,3)."""
    s = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    v = centre + (s * half) @ np.asarray(axes)
    t = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                  [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    return v, t


def triangle_areas(v: np.ndarray, t: np.ndarray) -> np.ndarray:
    return 0.5 * np.linalg.norm(np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]]), axis=1)
