"""Geometry shared by the USD, GLB and USDZ writers: frames, bolt bars, quaternions,
polygon triangulation and colours. Pure numpy; no USD or trimesh imports.

Coordinates: *input frame* = the result model's frame (mine grid, float64); *local frame*
= input minus the stage's frame offset (what float32 geometry stores).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from compute.errors import InputError
from compute.model import Bolt, Result
from compute.orientation import plane_basis as _plane_basis, unit
from compute.stereonet import set_colour_rgb

DEFAULT_BOLT_LENGTH_M = 2.4  # same default as compute.config.AssessmentConfig
BOLT_VISIBLE_RADIUS_M = 0.03  # drawn radius (the bar is ~22 mm; thicker so it is seen)
LOCAL_LIMIT_M = 10_000.0  # float32 keeps < 1 mm up to here; beyond, pick another offset
ROUND_M = 100.0


def _finite(v, what: str) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64)
    if not np.all(np.isfinite(a)):
        raise InputError(f"usd export: {what} has non-finite values ({v!r})")
    return a


def stage_offset(result: Result) -> np.ndarray:
    """Frame offset (3,) float64 for float32 geometry: the result's frame offset, unless
    the geometry lies more than LOCAL_LIMIT_M from it (then its rounded minimum)."""
    off = _finite(result.input.frame_offset, "input.frame_offset").reshape(3)
    chunks = []
    if result.points is not None and len(result.points):
        chunks.append(np.asarray(result.points.xyz, dtype=np.float64))
    for p in result.planes or []:
        chunks.append(np.asarray(p.outline, dtype=np.float64).reshape(-1, 3))
    for b in result.bolts or []:
        chunks.append(np.asarray([b.head, b.collar], dtype=np.float64))
    if not chunks:
        return off
    allp = np.concatenate(chunks)
    allp = allp[np.all(np.isfinite(allp), axis=1)]
    if len(allp) == 0 or np.max(np.abs(allp - off)) <= LOCAL_LIMIT_M:
        return off
    return np.floor(allp.min(axis=0) / ROUND_M) * ROUND_M


@dataclass
class Bar:
    """A bolt drawn as the full bar from head (exposed end) to tip (embedded end).

    head, tip, mid: (3,) float64 input frame; direction: unit (3,) head -> tip;
    length: |tip - head| in m."""

    head: np.ndarray
    tip: np.ndarray
    mid: np.ndarray
    direction: np.ndarray
    length: float


def bolt_length(b: Bolt, default_m: float) -> float:
    """Total bar length (m): the bolt's own, else the assessment's default."""
    return float(b.length_m) if b.length_m is not None else float(default_m)


def bolt_bar(b: Bolt, default_length_m: float = DEFAULT_BOLT_LENGTH_M) -> Bar:
    """Bar of bolt ``b``: tip = collar + axis * (length - exposed), head as detected."""
    head = _finite(b.head, f"bolt {b.id} head")
    collar = _finite(b.collar, f"bolt {b.id} collar")
    axis = _finite(b.axis, f"bolt {b.id} axis")
    if np.linalg.norm(axis) < 1e-9:
        raise InputError(f"usd export: bolt {b.id} has a zero axis")
    axis = unit(axis)
    embedded = max(bolt_length(b, default_length_m) - float(b.exposed_length_m), 0.0)
    tip = collar + axis * embedded
    d = tip - head
    length = float(np.linalg.norm(d))
    direction = d / length if length > 1e-9 else axis
    return Bar(head=head, tip=tip, mid=0.5 * (head + tip), direction=direction, length=length)


def quat_from_z(d: np.ndarray) -> tuple[float, float, float, float]:
    """Shortest-arc unit quaternion (w, x, y, z) rotating +Z onto unit vector ``d``.

    The antiparallel case (d = -Z) uses the half turn about +X."""
    d = unit(np.asarray(d, dtype=np.float64))
    c = float(d[2])  # cos of the angle between +Z and d
    s2 = float(d[0] ** 2 + d[1] ** 2)
    if c < 0.0 and s2 == 0.0:
        return (0.0, 1.0, 0.0, 0.0)
    one_plus_c = 1.0 + c if c >= 0.0 else s2 / (1.0 - c)  # no cancellation near -Z
    # q = (1 + z.d, z x d) normalised; z x d = (-dy, dx, 0)
    q = np.array([one_plus_c, -d[1], d[0], 0.0])
    q /= np.linalg.norm(q)
    return tuple(float(x) for x in q)


def quat_rotate(q: tuple[float, float, float, float], v: np.ndarray) -> np.ndarray:
    """Rotate vector(s) v (..., 3) by unit quaternion q = (w, x, y, z)."""
    w, x, y, z = q
    r = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])
    return np.asarray(v, dtype=np.float64) @ r.T


def plane_basis(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors (3,) spanning the plane with the given normal."""
    return _plane_basis(unit(np.asarray(normal, dtype=np.float64)))


def _is_ear(p2: np.ndarray, idx: list[int], i: int) -> bool:
    """Whether corner i of the (counter-clockwise) polygon idx over points p2 is an ear."""
    n = len(idx)
    prev, nxt = (i - 1) % n, (i + 1) % n
    a, b, c = p2[idx[prev]], p2[idx[i]], p2[idx[nxt]]
    if (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]) <= 1e-15:
        return False  # reflex or degenerate corner
    others = p2[[idx[k] for k in range(n) if k not in (prev, i, nxt)]]
    if len(others) == 0:
        return True

    def side(p, q):
        return (q[0] - p[0]) * (others[:, 1] - p[1]) - (q[1] - p[1]) * (others[:, 0] - p[0])

    inside = (side(a, b) >= 0) & (side(b, c) >= 0) & (side(c, a) >= 0)
    return not np.any(inside)


def triangulate_polygon(outline: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Triangles (T, 3) int indexing the vertices of a simple polygon ``outline`` (V, 3).

    Ear clipping in the plane of ``normal``; falls back to a fan if the outline is not
    simple (self-intersecting)."""
    pts = np.asarray(outline, dtype=np.float64)
    v = len(pts)
    if v < 3:
        return np.zeros((0, 3), dtype=np.int32)
    u, w = plane_basis(normal)
    c = pts - pts.mean(axis=0)
    p2 = np.stack([c @ u, c @ w], axis=1)
    area2 = np.sum(p2[:, 0] * np.roll(p2[:, 1], -1) - np.roll(p2[:, 0], -1) * p2[:, 1])
    idx = list(range(v)) if area2 > 0 else list(range(v))[::-1]
    tris: list[tuple[int, int, int]] = []
    start = 0
    while len(idx) > 3:
        for k in range(len(idx)):
            i = (start + k) % len(idx)
            if _is_ear(p2, idx, i):
                tris.append((idx[i - 1], idx[i], idx[(i + 1) % len(idx)]))
                idx.pop(i)
                start = max(i - 1, 0)  # the next ear is usually a neighbour
                break
        else:  # no ear found: not a simple polygon
            return np.array([(0, k, k + 1) for k in range(1, v - 1)], dtype=np.int32)
    tris.append(tuple(idx))
    return np.asarray(tris, dtype=np.int32)


def cylinder_mesh(radius: float, height: float, sections: int = 12) -> tuple[np.ndarray, np.ndarray]:
    """A closed cylinder about +Z centred at the origin: vertices (2S+2, 3), faces (4S, 3)."""
    a = np.linspace(0.0, 2 * np.pi, sections, endpoint=False)
    ring = np.stack([radius * np.cos(a), radius * np.sin(a)], axis=1)
    h = 0.5 * height
    verts = np.concatenate([
        np.column_stack([ring, np.full(sections, -h)]),
        np.column_stack([ring, np.full(sections, h)]),
        [[0.0, 0.0, -h], [0.0, 0.0, h]],
    ])
    s = np.arange(sections)
    n = (s + 1) % sections
    bottom, top = 2 * sections, 2 * sections + 1
    faces = np.concatenate([
        np.stack([s, n, s + sections], axis=1),
        np.stack([n, n + sections, s + sections], axis=1),
        np.stack([np.full(sections, bottom), n, s], axis=1),
        np.stack([np.full(sections, top), s + sections, n + sections], axis=1),
    ])
    return verts, faces.astype(np.int32)


# ---- colours ---------------------------------------------------------------------------
NO_SET_COLOUR = (0.62, 0.62, 0.60)


def set_colour(set_id: int) -> tuple[float, float, float]:
    """Colour (r, g, b in 0..1) of joint set ``set_id``, the stereonet's and the report's
    palette (``compute.stereonet.SET_COLOURS``); grey for -1."""
    if set_id < 0:
        return NO_SET_COLOUR
    return set_colour_rgb(int(set_id))


def metric_colour(value: float | None, lo: float, hi: float) -> tuple[float, float, float]:
    """Blue (lo) -> yellow -> red (hi) ramp for a bolt metric; grey when unknown."""
    if value is None or not np.isfinite(value):
        return NO_SET_COLOUR
    t = 0.0 if hi <= lo else float(np.clip((value - lo) / (hi - lo), 0.0, 1.0))
    stops = np.array([[0.19, 0.33, 0.85], [0.98, 0.85, 0.20], [0.85, 0.15, 0.10]])
    k = min(int(t * 2), 1)
    f = t * 2 - k
    return tuple(float(x) for x in stops[k] * (1 - f) + stops[k + 1] * f)


EXPOSED_RAMP_M = (0.0, 0.30)  # colour ramp of exposed length (m) for bolt prims
