"""Distractors that fool naive bolt / plane detectors: services and debris in the drive.

All are labelled class ``distractor`` with a per-object id (index into ``gt.distractors``):
- ``vent_duct``: a flexible ventilation duct (r 0.30-0.42 m) high on one shoulder, ribbed,
  sagging a little between its hangers, ending some metres short of the face;
- ``eye_bolt``: short eye bolts in the back (a bolt-like bar with a ring) holding the duct,
  and ``duct_hanger``: the wire from each eye ring down to the duct;
- ``cable``: 2-4 power / communication cables (20-50 mm) on the other wall, sagging as
  parabolas between ``cable_hanger`` brackets (a bar out of the wall, a drop and a cradle);
- ``pipe``: 1-2 straight service pipes (50-150 mm) low on the duct-side wall, with wider
  couplings every ~6 m and ``pipe_bracket`` bars to the wall;
- ``mesh``: welded-mesh panels (5.6 mm wire, 100 mm grid) on the back, bridging hollows
  and pressed onto the rock under the bolt plates (pillowing between bolts);
- ``strap``: W-profile steel straps (0.2-0.3 m wide) along a bolt ring across the back,
  through two or three bolts whose plates hold them onto the rock;
- ``loose_rock``: angular fragments (60-450 mm) on the floor, mostly along the walls.

Units: metres; geometry in the scene frame (see ``drive.py``).
"""
from __future__ import annotations

import numpy as np

from compute.orientation import plane_basis, unit
from compute.synthetic.drive import DriveFrame, Profile
from compute.synthetic.mesh import Part, grid_triangles, tube

REFLECT = {"vent_duct": 0.80, "eye_bolt": 0.35, "duct_hanger": 0.30, "cable": 0.10,
           "cable_hanger": 0.35, "pipe": 0.40, "pipe_bracket": 0.35, "mesh": 0.45,
           "strap": 0.40, "loose_rock": 0.50}
UP = np.array([0.0, 0.0, 1.0])


class _Objects:
    """Collects distractor parts and their ground-truth entries (scene frame)."""

    def __init__(self):
        self.parts: list[Part] = []
        self.info: list[dict] = []

    def add(self, kind: str, vertices, triangles, **info) -> int:
        oid = len(self.info)
        p = Part.uniform(vertices, triangles, "distractor", REFLECT[kind])
        p.object_id = np.full(len(p.triangles), oid, np.int32)
        self.parts.append(p)
        v = np.asarray(vertices)
        self.info.append({"id": oid, "kind": kind, "centre": v.mean(0).tolist(),
                          "bbox_min": v.min(0).tolist(), "bbox_max": v.max(0).tolist(), **info})
        return oid

    def add_many(self, kind: str, pieces, **info) -> int:
        """One object made of several (vertices, triangles) pieces."""
        vs, ts, off = [], [], 0
        for v, t in pieces:
            vs.append(v)
            ts.append(t + off)
            off += len(v)
        return self.add(kind, np.concatenate(vs), np.concatenate(ts), **info)


def _wall_t(prof: Profile, side: int, z: float) -> float:
    """Arc length of the design profile on the left (-1) / right (+1) wall at height z."""
    if side < 0:
        return z - prof.foot
    return prof.wall_len + prof.arc_len + (prof.wall_height - z)


def _back_z(prof: Profile, v: float) -> float:
    """Design height of the back above lateral position v (|v| < width / 2)."""
    a = prof.width / 2.0
    return prof.wall_height + prof.rise * np.sqrt(max(0.0, 1.0 - (v / a) ** 2))


def _rock_depth(cast, frame: DriveFrame, prof: Profile, s, t):
    """Design points p, outward dirs d (...,3) and rock depth along d (m) at (s, t) grids."""
    s, t = np.broadcast_arrays(np.asarray(s, float), np.asarray(t, float))
    v, z, nv, nz = prof.at(t.ravel())
    p = frame.to_scene(s.ravel(), v, z)
    d = frame.dir_to_scene(np.zeros_like(nv), nv, nz)
    th, _ = cast(p - d, d)
    dep = np.where(np.isfinite(th), th - 1.0, 0.0)
    return p.reshape(s.shape + (3,)), d.reshape(s.shape + (3,)), dep.reshape(s.shape)


def _bridging(dep: np.ndarray, cells: int) -> np.ndarray:
    """Depth of a sheet laid over the rock: it spans hollows narrower than ``cells``.

    The minimum filter keeps the sheet in front of the rock everywhere; the light blur
    (sigma 1 cell, far below the filter radius) cannot push it back behind the rock."""
    from scipy.ndimage import gaussian_filter, minimum_filter

    return gaussian_filter(minimum_filter(dep, size=cells, mode="nearest"), 1.0, mode="nearest",
                           truncate=2.0)


def _ring(centre, normal, radius, r_tube, n=16):
    """A torus (closed ring) of ``radius`` around unit ``normal`` -> (V,3), (T,3)."""
    e1, e2 = plane_basis(unit(normal))
    a = np.linspace(0, 2 * np.pi, n + 1)
    path = centre + radius * (np.cos(a)[:, None] * e1 + np.sin(a)[:, None] * e2)
    return tube(path, r_tube, n_around=6, caps=False)


def _sag_path(s0, s1, hangers, z_of_s, v_of_s, sag, frame, step=0.05):
    """Polyline along the drive from s0 to s1 hanging in parabolas of depth ``sag`` between
    the hanger stations ``hangers`` (sorted s values) -> (M,3) scene frame."""
    s = np.linspace(s0, s1, max(2, int(np.ceil((s1 - s0) / step)) + 1))
    h = np.asarray(hangers, float)
    k = np.clip(np.searchsorted(h, s) - 1, 0, max(len(h) - 2, 0))
    if len(h) >= 2:
        a, b = h[k], h[k + 1]
        u = np.clip((s - a) / np.maximum(b - a, 1e-9), 0.0, 1.0)
        drop = 4.0 * sag * u * (1.0 - u) * ((b - a) / 2.5)
        # overhanging ends droop as half-spans
        drop = np.where(s < h[0], sag * ((h[0] - s) / 1.25) ** 2, drop)
        drop = np.where(s > h[-1], sag * ((s - h[-1]) / 1.25) ** 2, drop)
    else:
        drop = np.zeros_like(s)
    return frame.to_scene(s, v_of_s(s), z_of_s(s) - drop)


def _vent_duct(rng, cfg, frame, prof, cast, obj: _Objects, side: int) -> None:
    a = prof.width / 2.0
    r = rng.uniform(0.30, 0.42) * min(1.0, prof.width / 4.6)
    vc = side * (a - r - rng.uniform(0.28, 0.40))
    zc = _back_z(prof, abs(vc) + r * 0.7) - r - rng.uniform(0.18, 0.30)
    s1 = max(cfg.length_m * 0.5, cfg.length_m - rng.uniform(3.0, 6.0))
    span = rng.uniform(2.6, 3.4)
    hangers = np.arange(rng.uniform(0.3, 1.2), s1, span)
    sag = rng.uniform(0.02, 0.05)
    wander = rng.uniform(0, 2 * np.pi)
    path = _sag_path(0.0, s1, hangers, lambda s: np.full_like(s, zc),
                     lambda s: vc + 0.03 * np.sin(s / 3.1 + wander), sag, frame)
    s = np.linspace(0.0, s1, len(path))
    rib = rng.uniform(0.4, 0.7)
    radius = r * (1.0 - 0.02 * (0.5 + 0.5 * np.cos(2 * np.pi * s / rib)))
    v, t = tube(path, radius, n_around=36)
    obj.add("vent_duct", v, t, radius_m=float(r), length_m=float(s1), side=int(side))
    for sh in hangers:
        top = frame.to_scene(sh, vc + 0.03 * np.sin(sh / 3.1 + wander), zc) + UP * radius[0]
        th, _ = cast(top[None], UP[None])
        if not np.isfinite(th[0]) or th[0] > 2.0:
            continue
        hit = top + UP * th[0]
        out = rng.uniform(0.06, 0.10)
        end = hit - UP * out
        bar = tube(np.stack([hit + UP * 0.04, end]), 0.008, n_around=8)
        ring = _ring(end - UP * 0.022, frame.es, 0.022, 0.005)
        obj.add_many("eye_bolt", [bar, ring], protrusion_m=float(out))
        wire = tube(np.stack([end - UP * 0.04, top]), 0.003, n_around=5)
        obj.add("duct_hanger", *wire)


def _cables(rng, cfg, frame, prof, cast, obj: _Objects, side: int) -> None:
    a = prof.width / 2.0
    zh = prof.wall_height - rng.uniform(0.25, 0.65)
    v_line = side * (a - rng.uniform(0.18, 0.26))
    span = rng.uniform(2.0, 3.0)
    hangers = np.arange(rng.uniform(0.2, 1.0), cfg.length_m - 0.8, span)
    t_wall = _wall_t(prof, side, zh + 0.15)
    cradle_z = zh - 0.05
    for sh in hangers:
        p, d, dep = _rock_depth(cast, frame, prof, np.array([sh]), np.array([t_wall]))
        root = p[0] + (dep[0] + 0.04) * d[0]
        knee = frame.to_scene(sh, v_line - side * 0.14, zh + 0.15)
        low = frame.to_scene(sh, v_line - side * 0.14, cradle_z)
        tip = frame.to_scene(sh, v_line + side * 0.09, cradle_z)
        pieces = [tube(np.stack([root, knee]), 0.008, n_around=8),
                  tube(np.stack([knee, low]), 0.006, n_around=6),
                  tube(np.stack([low, tip]), 0.006, n_around=6)]
        obj.add_many("cable_hanger", pieces)
    n = int(rng.integers(2, 5))
    for k in range(n):
        rc = rng.uniform(0.010, 0.025)
        vk = v_line + side * 0.06 - side * k * 0.048
        z_rest = cradle_z + 0.006 + rc
        sag = rng.uniform(0.05, 0.16)
        s1 = cfg.length_m - rng.uniform(0.3, 1.2)
        path = _sag_path(0.0, s1, hangers, lambda s: np.full_like(s, z_rest),
                         lambda s: np.full_like(s, vk), sag, frame)
        v, t = tube(path, rc, n_around=10)
        obj.add("cable", v, t, diameter_m=float(2 * rc), sag_m=float(sag), side=int(side))


def _pipes(rng, cfg, frame, prof, cast, obj: _Objects, side: int) -> None:
    a = prof.width / 2.0
    n = int(rng.integers(1, 3))
    z0 = rng.uniform(1.0, 1.6)
    for k in range(n):
        rp = rng.uniform(0.025, 0.075)
        zp = z0 + k * 0.28
        vp = side * (a - 0.12 - rp - k * 0.02)
        s1 = cfg.length_m - rng.uniform(0.8, 2.5)
        s = np.array([0.0, s1])
        path = frame.to_scene(s, np.full(2, vp), np.full(2, zp))
        pieces = [tube(path, rp, n_around=20)]
        for sc in np.arange(rng.uniform(1.0, 5.0), s1 - 0.2, 6.0):  # couplings
            c = frame.to_scene(np.array([sc - 0.06, sc + 0.06]), np.full(2, vp), np.full(2, zp))
            pieces.append(tube(c, rp * 1.22 + 0.004, n_around=20))
        obj.add_many("pipe", pieces, diameter_m=float(2 * rp), side=int(side))
        for sb in np.arange(rng.uniform(0.5, 2.5), s1, 3.0):
            p, d, dep = _rock_depth(cast, frame, prof, np.array([sb]),
                                    np.array([_wall_t(prof, side, zp - rp - 0.012)]))
            root = p[0] + (dep[0] + 0.04) * d[0]
            end = frame.to_scene(sb, vp - side * rp, zp - rp - 0.012)
            obj.add("pipe_bracket", *tube(np.stack([root, end]), 0.007, n_around=6))


def _bolt_anchors(frame: DriveFrame, prof: Profile, collars: np.ndarray) -> np.ndarray:
    """(B, 2) design-profile coordinates (s, t) of bolt collars (B, 3) scene frame."""
    if not len(collars):
        return np.zeros((0, 2))
    s, v, z = frame.from_scene(collars)
    tt = np.linspace(0.0, prof.total_len, 4001)
    pv, pz, _, _ = prof.at(tt)
    k = np.argmin((v[:, None] - pv) ** 2 + (z[:, None] - pz) ** 2, axis=1)
    return np.stack([s, tt[k]], 1)


def _pin(lay, S, T, p, d, anchors, collars, sigma):
    """Pull a laid sheet (depths ``lay`` on the (S, T) grid, design points p, dirs d) back
    onto the rock at each bolt collar: the bolt plate presses it there (Gaussian, sigma m)."""
    for (bs, bt), c in zip(anchors, collars):
        r2 = (S - bs) ** 2 + (T - bt) ** 2
        near = r2 < (3 * sigma) ** 2
        if not near.any():
            continue
        target = np.einsum("...k,k->...", d, c) - np.einsum("...k,...k->...", p, d)
        w = np.exp(-0.5 * r2 / sigma ** 2) * near
        lay = lay + w * np.maximum(0.0, target - 0.003 - lay)
    return lay


def _mesh_panel(rng, frame, prof, cast, obj: _Objects, s0: float, t0: float, anchors,
                collars) -> None:
    """Welded mesh 2.4 m (along the drive) x 3.0 m (around the back), 100 mm grid, laid over
    the rock (spanning hollows) and pressed onto it under the bolt plates (pillowing)."""
    wire_r = 0.0028
    res = 0.05
    s = np.linspace(s0, s0 + 2.4, 49)
    t = np.linspace(t0, t0 + 3.0, 61)
    S, T = np.meshgrid(s, t, indexing="ij")
    p, d, dep = _rock_depth(cast, frame, prof, S, T)
    lay = _bridging(dep, int(round(0.45 / res)) | 1) - 0.012 - wire_r
    lay = _pin(lay, S, T, p, d, anchors, collars, 0.15)
    P = p + lay[..., None] * d
    pieces = []
    for j in range(0, P.shape[1], 2):
        pieces.append(tube(P[:, j], wire_r, n_around=4, caps=False))
    for i in range(0, P.shape[0], 2):
        pieces.append(tube(P[i], wire_r, n_around=4, caps=False))
    obj.add_many("mesh", pieces, s_range=[float(s0), float(s0 + 2.4)],
                 t_range=[float(t0), float(t0 + 3.0)], wire_diameter_m=2 * wire_r, grid_m=0.1)


def _strap(rng, frame, prof, cast, obj: _Objects, s_c: float, t0: float, length: float,
           anchors, collars) -> None:
    """W-strap across the back along a bolt ring: a ribbon with two ridges, spanning hollows,
    held onto the rock by the plates of the bolts through it."""
    width = rng.uniform(0.2, 0.3)
    s = np.linspace(s_c - width / 2, s_c + width / 2, 9)
    t = np.linspace(t0, t0 + length, max(2, int(round(length / 0.04)) + 1))
    S, T = np.meshgrid(s, t, indexing="ij")
    p, d, dep = _rock_depth(cast, frame, prof, S, T)
    # a rigid strap spans hollows along its length and is straight across its width
    lay = np.broadcast_to(_bridging(dep, 11).min(axis=0, keepdims=True), S.shape) - 0.006
    lay = _pin(lay, np.full_like(S, s_c), T, p, d, anchors, collars, 0.2)
    w = (s - s_c) / width
    ridge = 0.008 * (0.5 - 0.5 * np.cos(4 * np.pi * (w + 0.5)))
    V = p + (lay - ridge[:, None])[..., None] * d
    obj.add("strap", V.reshape(-1, 3), grid_triangles(len(s), len(t)), width_m=float(width),
            length_m=float(length), s=float(s_c))


def _rings(anchors: np.ndarray, gap: float = 0.5) -> list[np.ndarray]:
    """Indices of the bolts of each ring (anchors sorted by s, split at gaps > ``gap`` m)."""
    if not len(anchors):
        return []
    order = np.argsort(anchors[:, 0], kind="stable")
    cut = np.flatnonzero(np.diff(anchors[order, 0]) > gap) + 1
    return np.split(order, cut)


def _loose_rocks(rng, cfg, frame, prof, floor_cast, obj: _Objects) -> None:
    from scipy.spatial import ConvexHull

    a = prof.width / 2.0
    n = int(round(cfg.length_m * rng.uniform(0.9, 1.5)))
    for _ in range(n):
        size = float(np.clip(rng.lognormal(np.log(0.16), 0.5), 0.06, 0.45))
        s = rng.uniform(0.3, cfg.length_m - 0.3)
        if rng.random() < 0.75:  # along the walls (scaled off, pushed aside by traffic)
            v = rng.choice([-1, 1]) * (a - 0.08 - size / 2 - abs(rng.normal(0, 0.35)))
        else:
            v = rng.uniform(-a + 0.5, a - 0.5)
        top = frame.to_scene(s, v, 3.0)
        th, _ = floor_cast(top[None], -UP[None])
        if not np.isfinite(th[0]):
            continue
        ground = top - UP * th[0]
        m = 40
        u = unit(rng.standard_normal((m, 3)))
        axes = size / 2 * np.array([1.0, rng.uniform(0.55, 0.9), rng.uniform(0.3, 0.6)])
        pts = u * axes * rng.uniform(0.8, 1.05, (m, 1))
        rot = np.linalg.qr(rng.standard_normal((3, 3)))[0]
        pts = pts @ rot.T
        # keep the flattest axis roughly vertical: rocks lie on their broad side
        pts[:, 2] *= 0.7
        pts = pts + ground - np.array([0, 0, pts[:, 2].min()]) - UP * 0.25 * np.ptp(pts[:, 2])
        hull = ConvexHull(pts)
        obj.add("loose_rock", pts, hull.simplices.astype(np.int64), size_m=size)


def build_distractors(rng, cfg, frame: DriveFrame, prof: Profile, rock_cast, floor_cast,
                      bolted_range: tuple[float, float],
                      bolt_collars: np.ndarray | None = None) -> tuple[list[Part], list[dict]]:
    """Parts (class ``distractor``, per-object ``object_id``) and their ground truth.

    ``rock_cast(origins, dirs) -> (t_hit, normal)`` casts the rock mesh, ``floor_cast`` the
    floor mesh (both scene frame); ``bolt_collars`` (B, 3) pin mesh and straps to the rock."""
    obj = _Objects()
    collars = np.zeros((0, 3)) if bolt_collars is None else np.asarray(bolt_collars, float)
    anchors = _bolt_anchors(frame, prof, collars)
    side = int(rng.choice([-1, 1]))  # the duct and pipes on this side, cables opposite
    _vent_duct(rng, cfg, frame, prof, rock_cast, obj, side)
    _cables(rng, cfg, frame, prof, rock_cast, obj, -side)
    _pipes(rng, cfg, frame, prof, rock_cast, obj, side)
    # mesh panels on the bolted back; W-straps along bolt rings elsewhere
    s_from, s_to = bolted_range
    t_crown = prof.wall_len + prof.arc_len / 2
    n_mesh = max(1, int(round((s_to - s_from) / 9.0)))
    slots = np.arange(s_from, s_to - 2.4 + 1e-9, 2.6)
    taken = []
    if len(slots):
        for s0 in rng.choice(slots, size=min(n_mesh, len(slots)), replace=False):
            s0 = float(s0)
            _mesh_panel(rng, frame, prof, rock_cast, obj, s0,
                        t_crown - 1.5 + rng.uniform(-0.8, 0.8), anchors, collars)
            taken.append((s0 - 0.2, s0 + 2.6))
    n_strap = max(1, int(round((s_to - s_from) / 5.0)))
    rings = [r for r in _rings(anchors)
             if not any(lo <= np.median(anchors[r, 0]) <= hi for lo, hi in taken)]
    for k in rng.permutation(len(rings))[:n_strap]:
        ring = rings[int(k)]
        on_back = ring[np.abs(anchors[ring, 1] - t_crown) < 2.2]
        if len(on_back) < 2:
            continue
        ts = np.sort(anchors[on_back, 1])
        i0 = int(rng.integers(0, max(1, len(ts) - 2)))
        t0, t1 = ts[i0] - 0.25, ts[min(i0 + 2, len(ts) - 1)] + 0.25
        _strap(rng, frame, prof, rock_cast, obj, float(np.median(anchors[on_back, 0])),
               float(t0), float(t1 - t0), anchors, collars)
    _loose_rocks(rng, cfg, frame, prof, floor_cast, obj)
    return obj.parts, obj.info
