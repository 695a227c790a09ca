"""Array views of the model objects for the assessment: planes as flattened polygon edges,
bolts as embedded bar segments. Everything is shifted to a local origin (float64) so that
mine-grid coordinates do not cost precision.

Conventions: a bolt's embedded bar runs from ``collar`` along the unit ``axis`` (collar ->
into rock) for ``length - exposed_length`` metres, where ``length`` is ``Bolt.length_m`` or
the configured default. Bolts with status ``"removed"`` are left out. A plane's outline is a
polygon on (or near) the plane; it is projected onto the plane's own (u, v) basis about
the plane centroid. Planes with fewer than 3 outline vertices have no area and are never
crossed.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from compute.errors import InputError
from compute.model import Bolt, JointSet, Plane
from compute.orientation import plane_basis


def _rows(values: list, ids: list[int], what: str, field: str) -> np.ndarray:
    """Stack per-object 3-vectors into (N, 3) float64; InputError names the object and field."""
    try:
        a = np.array(values, dtype=np.float64).reshape(len(values), 3)
    except (TypeError, ValueError):
        for i, v in zip(ids, values):
            try:
                np.asarray(v, dtype=np.float64).reshape(3)
            except (TypeError, ValueError):
                raise InputError(f"{what} {i}: {field}: expected 3 numbers, got {v!r}") from None
        raise InputError(f"{what}: {field}: expected 3 numbers each") from None
    bad = ~np.all(np.isfinite(a), axis=1)
    if bad.any():
        k = int(np.argmax(bad))
        raise InputError(f"{what} {ids[k]}: {field}: non-finite value {values[k]!r}")
    return a


def _unit_rows(values: list, ids: list[int], what: str, field: str) -> np.ndarray:
    a = _rows(values, ids, what, field)
    norm = np.linalg.norm(a, axis=1)
    if len(a) and norm.min() < 1e-12:
        k = int(np.argmin(norm))
        raise InputError(f"{what} {ids[k]}: {field}: zero-length direction {values[k]!r}")
    return a / norm[:, None] if len(a) else a


@dataclass
class SetArrays:
    """S joint sets: ids (S,) int64, normals (S, 3) unit."""

    ids: np.ndarray
    normals: np.ndarray


@dataclass
class PlaneArrays:
    """P planes in the local frame, outlines flattened into E edges.

    ids, set_ids: (P,) int64; centroid, normal, u, v: (P, 3); radius: (P,) m, largest
    in-plane vertex distance from the centroid (0 for planes without an outline);
    edge_start, edge_count: (P,) offsets into the edge arrays; ax, ay, bx, by: (E,)
    in-plane coordinates (m) of each edge's ends, polygons closed.
    """

    ids: np.ndarray
    set_ids: np.ndarray
    centroid: np.ndarray
    normal: np.ndarray
    u: np.ndarray
    v: np.ndarray
    radius: np.ndarray
    edge_start: np.ndarray
    edge_count: np.ndarray
    ax: np.ndarray
    ay: np.ndarray
    bx: np.ndarray
    by: np.ndarray

    def polygon(self, i: int) -> list[tuple[float, float]]:
        """In-plane vertices of plane index ``i`` (not closed)."""
        s, c = int(self.edge_start[i]), int(self.edge_count[i])
        return list(zip(self.ax[s:s + c].tolist(), self.ay[s:s + c].tolist()))


@dataclass
class BoltArrays:
    """B active (not removed) bolts in the local frame.

    ids: (B,) int64; collar: (B, 3); axis: (B, 3) unit; embedded: (B,) m, bar length in
    the rock (0 when the exposed part is as long as the bar).
    """

    ids: np.ndarray
    collar: np.ndarray
    axis: np.ndarray
    embedded: np.ndarray


def set_arrays(sets: list[JointSet]) -> SetArrays:
    ids = [s.id for s in sets]
    return SetArrays(np.array(ids, dtype=np.int64), _unit_rows([s.normal for s in sets], ids, "set", "normal"))


def choose_origin(planes: list[Plane], bolts: list[Bolt]) -> np.ndarray:
    """A local origin near the data (first plane centroid, else first bolt collar), rounded."""
    for p in planes:
        return np.round(_rows([p.centroid], [p.id], "plane", "centroid")[0])
    for b in bolts:
        return np.round(_rows([b.collar], [b.id], "bolt", "collar")[0])
    return np.zeros(3)


def _outline_vertices(planes: list[Plane]) -> tuple[np.ndarray, np.ndarray]:
    """All outline vertices stacked (V, 3) and the per-plane vertex counts (P,) (0 if < 3)."""
    counts = np.array([len(p.outline or []) for p in planes], dtype=np.int64)
    counts[counts < 3] = 0
    flat = [v for p, c in zip(planes, counts) if c for v in p.outline]
    owners = [p.id for p, c in zip(planes, counts) if c for _ in range(c)]
    if not flat:
        return np.zeros((0, 3)), counts
    return _rows(flat, owners, "plane", "outline vertex"), counts


def plane_arrays(planes: list[Plane], origin: np.ndarray) -> PlaneArrays:
    ids = [p.id for p in planes]
    centroid = _rows([p.centroid for p in planes], ids, "plane", "centroid").reshape(-1, 3) - origin
    normal = _unit_rows([p.normal for p in planes], ids, "plane", "normal").reshape(-1, 3)
    u, v = plane_basis(normal) if len(planes) else (np.zeros((0, 3)), np.zeros((0, 3)))
    verts, counts = _outline_vertices(planes)
    owner = np.repeat(np.arange(len(planes)), counts)
    w = verts - origin - centroid[owner]
    ax = np.einsum("kj,kj->k", w, u[owner])
    ay = np.einsum("kj,kj->k", w, v[owner])
    start = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64) if len(planes) else counts
    # next vertex of each edge: the following one, wrapping to the polygon's first
    nxt = np.arange(len(ax)) + 1
    last = start + counts - 1
    nxt[last[counts > 0]] = start[counts > 0]
    radius = np.zeros(len(planes))
    if len(ax):
        np.maximum.at(radius, owner, np.hypot(ax, ay))
    return PlaneArrays(np.array(ids, dtype=np.int64), np.array([p.set_id for p in planes], dtype=np.int64),
                       centroid, normal, u, v, radius, start, counts, ax, ay, ax[nxt], ay[nxt])


def bolt_arrays(bolts: list[Bolt], origin: np.ndarray, default_length_m: float) -> BoltArrays:
    active = [b for b in bolts if b.status != "removed"]
    ids = [b.id for b in active]
    if len(set(ids)) != len(ids):
        dup = next(i for i in ids if ids.count(i) > 1)
        raise InputError(f"bolts: duplicate bolt id {dup}")
    collar = _rows([b.collar for b in active], ids, "bolt", "collar").reshape(-1, 3) - origin
    axis = _unit_rows([b.axis for b in active], ids, "bolt", "axis").reshape(-1, 3)
    try:
        length = np.array([default_length_m if b.length_m is None else b.length_m for b in active], dtype=np.float64)
        exposed = np.array([b.exposed_length_m for b in active], dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError("bolts: length_m and exposed_length_m must be numbers") from None
    bad_len = ~(np.isfinite(length) & (length > 0))
    if bad_len.any():
        b = active[int(np.argmax(bad_len))]
        raise InputError(f"bolt {b.id}: length_m={b.length_m!r} must be a positive number")
    bad_exp = ~(np.isfinite(exposed) & (exposed >= 0))
    if bad_exp.any():
        b = active[int(np.argmax(bad_exp))]
        raise InputError(f"bolt {b.id}: exposed_length_m={b.exposed_length_m!r} must be >= 0")
    return BoltArrays(np.array(ids, dtype=np.int64), collar, axis, np.maximum(length - exposed, 0.0))
