"""The excavation surface: walls and back (one continuous grid mesh) and the closed face.

Vertices sit on outward rays from the design profile at the joint-controlled breakout depth
(``joints.breakout_depth``), then get multi-scale roughness along the ray, shotcrete where
the shotcrete mask is on, and half-barrel drill traces where a block stayed at the design
line. Triangles whose three vertices lie on the same joint (and carry no shotcrete) are
labelled with that joint; all others are rock without a plane (or shotcrete).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from compute.model import CLASS_ID
from compute.synthetic.drive import DriveFrame, Profile
from compute.synthetic.joints import JointPlanes, breakout_depth
from compute.synthetic.mesh import Part, grid_triangles
from compute.synthetic.noise import fraction_mask, multiscale, smooth_field

REFLECT = {"rock": 0.55, "shotcrete": 0.75, "face": 0.55}


@dataclass
class SurfaceGrid:
    """Result of building one grid surface: the part and, per vertex, what made it."""

    part: Part
    plane_of_vertex: np.ndarray  # (V,) joint index or -1
    kind: np.ndarray  # (V,) int8 see joints.breakout_depth (+ 4 = shotcrete)
    shape: tuple[int, int]
    design: np.ndarray  # (V,3) design-surface points
    outward: np.ndarray  # (V,3) unit outward directions


def _roughness(rng, shape, res, kind, cfg):
    """Displacement along the ray (m): fine on joint faces, coarse on broken rock."""
    face = multiscale(rng, shape, res, [(0.06, cfg.roughness_m), (0.25, cfg.roughness_m)])
    face = np.clip(face, -3 * cfg.roughness_m, 3 * cfg.roughness_m)
    broken = multiscale(rng, shape, res, [(0.06, 0.004), (0.18, 0.010), (0.6, 0.022)])
    on_joint = (kind == 0).reshape(shape)
    return np.where(on_joint, face, broken)


def _half_barrels(rng, s, t, prof: Profile, res: float):
    """Outward displacement (m) of perimeter drill holes: half-cylinders along the drive.

    Holes (radius 24 mm) every ~0.6 m around the back and walls, each round ~3.5 m long;
    returns disp (ns, nt) >= 0 only inside a groove.
    """
    r = 0.024
    disp = np.zeros((len(s), len(t)))
    round_len = 3.5
    s0 = -rng.random() * round_len
    edges = np.arange(s0, s.max() + round_len, round_len)
    for a, b in zip(edges[:-1], edges[1:]):
        rows = (s >= a) & (s < b)
        if not rows.any():
            continue
        pos = np.arange(prof.wall_len * 0.35, t.max() - prof.wall_len * 0.35, 0.6)
        pos = pos + rng.uniform(-0.08, 0.08, len(pos))
        keep = rng.random(len(pos)) < 0.8
        for tc in pos[keep]:
            frac = (s[rows] - a) / round_len
            dt = np.abs(t[None, :] - tc)
            g = np.sqrt(np.clip(r * r - dt * dt, 0.0, None))
            vis = (frac < rng.uniform(0.6, 0.95))[:, None]  # trace lost towards the round end
            disp[rows] = np.maximum(disp[rows], g * vis)
    return disp


def profile_t_grid(prof: Profile, res: float) -> np.ndarray:
    n = int(np.ceil(prof.total_len / res)) + 1
    return np.linspace(0.0, prof.total_len, n)


def build_tube(rng, cfg, frame: DriveFrame, prof: Profile, planes: JointPlanes,
               s_max: float) -> SurfaceGrid:
    res = cfg.mesh_res_m
    s = np.linspace(0.0, s_max, int(np.ceil(s_max / res)) + 1)
    t = profile_t_grid(prof, res)
    v, z, nv, nz = prof.at(t)
    S, V = np.meshgrid(s, v, indexing="ij")
    _, Z = np.meshgrid(s, z, indexing="ij")
    _, NV = np.meshgrid(s, nv, indexing="ij")
    _, NZ = np.meshgrid(s, nz, indexing="ij")
    p0 = frame.to_scene(S, V, Z).reshape(-1, 3)
    d = frame.dir_to_scene(np.zeros_like(NV), NV, NZ).reshape(-1, 3)
    return _surface(rng, cfg, frame, planes, p0, d, (len(s), len(t)), res, "rock",
                    barrels=(s, t, prof))


def build_face(rng, cfg, frame: DriveFrame, prof: Profile, planes: JointPlanes,
               s_face: float) -> SurfaceGrid:
    """Closed end: a joint-controlled rough face normal to the drive at ``s_face``."""
    res = cfg.mesh_res_m
    m = cfg.overbreak_max_m + 0.15
    v = np.linspace(-prof.width / 2 - m, prof.width / 2 + m,
                    int(np.ceil((prof.width + 2 * m) / res)) + 1)
    z = np.linspace(prof.foot, prof.height + m, int(np.ceil((prof.height + m - prof.foot) / res)) + 1)
    V, Z = np.meshgrid(v, z, indexing="ij")
    p0 = frame.to_scene(np.full_like(V, s_face), V, Z).reshape(-1, 3)
    d = np.broadcast_to(frame.es, p0.shape).copy()
    return _surface(rng, cfg, frame, planes, p0, d, V.shape, res, "face", barrels=None)


def _step_walls(xyz, tris, d, tri_plane, sprayed, within_deg: float) -> np.ndarray:
    """(T,) bool: unlabelled bare-rock triangles standing within ``within_deg`` of the
    breakout direction ``d`` (V, 3): the grid joins a shallow face to a deep one there.

    The surface is a height field along d, so where the side of a block that stayed is
    (nearly) parallel to d or overhangs the hole beside it, the grid cannot follow that
    joint and joins the two faces with a "curtain". The curtain is not a real surface; a
    scanner would see the undercut joint at a grazing angle or not at all, so it gives no
    returns (a shadow), instead of a false planar wall at right angles to the excavation.
    """
    if within_deg <= 0:
        return np.zeros(len(tris), bool)
    a, b, c = xyz[tris[:, 0]], xyz[tris[:, 1]], xyz[tris[:, 2]]
    n = np.cross(b - a, c - a)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    dm = d[tris].mean(axis=1)
    dm /= np.maximum(np.linalg.norm(dm, axis=1, keepdims=True), 1e-12)
    steep = np.abs(np.einsum("ij,ij->i", n, dm)) < np.sin(np.radians(within_deg))
    return steep & (tri_plane < 0) & ~sprayed


def sprayed_depth(depth: np.ndarray, rock: np.ndarray, thick: np.ndarray, res: float,
                  fill_m: float = 0.12, round_m: float = 0.0, min_cover_m: float = 0.02) -> np.ndarray:
    """Depth (ns, nt) along the rays of a sprayed liner over rock at ``rock`` (ns, nt) m.

    depth: the breakout depth without roughness (ns, nt); thick: nominal thickness (ns, nt)
    m; res: grid cell (m). The liner lies ``thick`` inside the rock where the rock sticks
    out, and fills the hollows up to the breakout relief blurred at ``fill_m`` (gaussian
    sigma), so a block's faces show through. The spray spreads over every edge by
    ``round_m`` and rounds it at that scale, convex edges too, covering the rock by at
    least ``min_cover_m``: a bare joint face ends at a sharp edge, a sprayed one does not
    (``joints.edge_sharpness``). round_m 0: the liner copies the rock's creases, with no
    cover kept where ``thick`` runs out (the liner of the committed bolt weights' drives).
    """
    from scipy.ndimage import gaussian_filter, minimum_filter

    fill = gaussian_filter(depth, fill_m / res, mode="nearest")
    liner = np.minimum(rock, fill) - thick
    if round_m <= 0:
        return liner
    size = 2 * int(np.ceil(round_m / res)) + 1
    liner = gaussian_filter(minimum_filter(liner, size=size, mode="nearest"), round_m / res, mode="nearest")
    return np.minimum(liner, rock - min_cover_m)


def _surface(rng, cfg, frame, planes, p0, d, shape, res, base_class, barrels) -> SurfaceGrid:
    depth, plane, kind = breakout_depth(rng, planes, p0, d, shape, frame.es,
                                        cfg.overbreak_max_m, cfg.block_removal_p)
    depth = depth.reshape(shape)
    disp = _roughness(rng, shape, res, kind, cfg)
    if barrels is not None:
        hb = _half_barrels(rng, *barrels, res)
        disp = disp + np.where((kind == 1).reshape(shape), hb, 0.0)
    # shotcrete: a layer ~5 cm inside the rock surface that fills the relief (``sprayed_depth``)
    mask = fraction_mask(smooth_field(rng, shape, 1.2 / res), cfg.shotcrete_fraction)
    if base_class == "face" and cfg.shotcrete_fraction < 1.0:
        mask = np.zeros(shape)  # the fresh face is not sprayed, unless no rock is left bare
    if mask.any():
        thick = 0.04 + 0.015 * smooth_field(rng, shape, 0.5 / res)
        sc = sprayed_depth(depth, depth + disp, thick, res, round_m=cfg.shotcrete_round_m)
        sc = sc + multiscale(rng, shape, res, [(0.1, 0.0015), (0.5, 0.004)])
        total = mask * sc + (1 - mask) * (depth + disp)
    else:
        total = depth + disp
    xyz = p0 + total.reshape(-1, 1) * d
    tris = grid_triangles(*shape)
    mflat = mask.ravel()
    pl = np.where(mflat > 0, -1, plane)
    t0, t1, t2 = pl[tris[:, 0]], pl[tris[:, 1]], pl[tris[:, 2]]
    tri_plane = np.where((t0 == t1) & (t1 == t2), t0, -1).astype(np.int32)
    sc_tri = (mflat[tris] > 0.5).sum(1) >= 2
    cls = np.where(sc_tri, CLASS_ID["shotcrete"], CLASS_ID[base_class]).astype(np.int32)
    tri_set = np.where(tri_plane >= 0, planes.layer_set()[np.maximum(tri_plane, 0)], -1).astype(np.int32)
    refl = np.where(sc_tri, REFLECT["shotcrete"], REFLECT["rock"]).astype(np.float32)
    refl = refl * (1 + 0.08 * rng.standard_normal(len(tris))).astype(np.float32)
    part = Part(xyz, tris, cls, tri_set, tri_plane, np.full(len(tris), -1, np.int32), refl,
                shadow=_step_walls(xyz, tris, d, tri_plane, sc_tri, cfg.step_wall_shadow_deg))
    k = np.where(mflat > 0.5, 4, kind).astype(np.int8)
    return SurfaceGrid(part, plane, k, shape, p0, d)
