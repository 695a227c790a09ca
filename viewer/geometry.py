"""Small geometry helpers of the viewer: bolts from a collar and an axis, quaternions,
plane outlines as triangle fans, and the unit bar mesh the batched bolt mesh instances."""
from __future__ import annotations

import dataclasses

import numpy as np

from compute.model import Bolt
from compute.orientation import axial_angle_deg, line_trend_plunge, unit


def make_bolt(bolt_id: int, collar, axis, exposed_length_m: float, *, length_m=None,
              surface_normal=None, status: str = "proposed", template: Bolt | None = None) -> Bolt:
    """A Bolt from its collar (input frame, (3,)), axis (collar -> into rock) and protrusion.

    head = collar - axis * exposed; trend/plunge from the axis (downward sense); roof
    deviation = axial angle between the axis and ``surface_normal`` when given.
    """
    collar = np.asarray(collar, dtype=np.float64)
    axis = unit(np.asarray(axis, dtype=np.float64))
    head = collar - axis * float(exposed_length_m)
    trend, plunge = line_trend_plunge(axis)
    dev = None if surface_normal is None else float(axial_angle_deg(axis, surface_normal))
    fields = dict(
        id=int(bolt_id), centroid=(0.5 * (collar + head)).tolist(), head=head.tolist(),
        collar=collar.tolist(), axis=axis.tolist(), exposed_length_m=float(exposed_length_m),
        roof_deviation_deg=dev, trend_deg=float(trend), plunge_deg=float(plunge),
        length_m=None if length_m is None else float(length_m), status=status,
        crossed_plane_ids=[], crossed_set_ids=[], inside_cone_set_ids=[],
    )
    if template is not None:
        return dataclasses.replace(template, **fields)
    return Bolt(point_count=0, score=1.0, **fields)


def bolt_tip(b: Bolt, default_length_m: float) -> np.ndarray:
    """Embedded end of the bar (input frame): collar + axis * (length - exposed)."""
    length = b.length_m if b.length_m is not None else default_length_m
    return np.asarray(b.collar) + np.asarray(b.axis) * max(length - b.exposed_length_m, 0.0)


def quat_from_z(v: np.ndarray) -> np.ndarray:
    """wxyz quaternions (..., 4) rotating +Z onto unit vectors v (..., 3) (shortest arc)."""
    v = unit(np.atleast_2d(v))
    z = np.array([0.0, 0.0, 1.0])
    w = 1.0 + v @ z
    xyz = np.cross(np.broadcast_to(z, v.shape), v)
    q = np.concatenate([w[:, None], xyz], axis=1)
    anti = w < 1e-9  # v = -z: half turn about x
    q[anti] = [0.0, 1.0, 0.0, 0.0]
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def rotate_z_by_quat(q: np.ndarray) -> np.ndarray:
    """The image of +Z under wxyz quaternion q (4,) -> (3,)."""
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])


def bar_mesh(segments: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """Unit cylinder along +Z from z=0 to z=1, radius 1: (vertices (V,3), faces (F,3))."""
    a = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    ring = np.stack([np.cos(a), np.sin(a)], axis=1)
    v = np.concatenate([np.c_[ring, np.zeros(segments)], np.c_[ring, np.ones(segments)],
                        [[0, 0, 0], [0, 0, 1]]])
    i = np.arange(segments)
    j = (i + 1) % segments
    side = np.concatenate([np.c_[i, j, i + segments], np.c_[j, j + segments, i + segments]])
    c0, c1 = 2 * segments, 2 * segments + 1
    caps = np.concatenate([np.c_[np.full(segments, c0), j, i], np.c_[np.full(segments, c1), i + segments, j + segments]])
    return v.astype(np.float32), np.concatenate([side, caps]).astype(np.uint32)


def fan_triangulate(outline: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Triangle fan of a closed polygon (K, 3) about its mean: (vertices (K+1,3), faces (K,3))."""
    outline = np.asarray(outline, dtype=np.float64)
    k = len(outline)
    v = np.vstack([outline.mean(axis=0), outline])
    i = np.arange(k)
    f = np.c_[np.zeros(k, dtype=np.int64), 1 + i, 1 + (i + 1) % k]
    return v, f.astype(np.uint32)


def planes_mesh(planes, origin: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """All outlines of ``planes`` (each with >= 3 vertices) in one mesh, scene frame."""
    verts, faces, n = [], [], 0
    for p in planes:
        if len(p.outline) < 3:
            continue
        v, f = fan_triangulate(np.asarray(p.outline) - origin)
        verts.append(v)
        faces.append(f + n)
        n += len(v)
    if not verts:
        return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint32)
    return np.vstack(verts).astype(np.float32), np.vstack(faces).astype(np.uint32)
