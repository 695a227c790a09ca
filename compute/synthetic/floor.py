"""The floor: crossfall, grade (via the drive frame), wheel ruts, roughness and a muck pile.

A height field z(s, v) in drive coordinates, wider than the excavation so that it meets
the walls (which continue below floor level) without gaps.
"""
from __future__ import annotations

import numpy as np

from compute.synthetic.drive import DriveFrame, Profile
from compute.synthetic.mesh import Part, grid_triangles
from compute.synthetic.noise import multiscale


def floor_height(rng, cfg, s: np.ndarray, v: np.ndarray, res: float) -> tuple[np.ndarray, dict]:
    """z (len(s), len(v)) in metres above the drive datum, and a description of features."""
    S, V = np.meshgrid(s, v, indexing="ij")
    z = cfg.crossfall * V
    # two wheel ruts, wandering slightly along the drive
    track = 0.95 + 0.1 * np.sin(S / 7.0 + rng.random() * 6)
    depth = rng.uniform(0.04, 0.09)
    for side in (-1, 1):
        z -= depth * np.exp(-0.5 * ((V - side * track) / 0.18) ** 2)
    # roadway base: gravel-scale roughness and broad undulation
    z += multiscale(rng, S.shape, res, [(0.12, 0.006), (0.6, 0.015), (4.0, 0.03)])
    # a muck pile (blasted rock) near the face, against one wall
    L = s.max()
    ps = L - rng.uniform(1.2, 2.5)
    pv = rng.choice([-1, 1]) * rng.uniform(0.6, 1.3)
    ph = rng.uniform(0.5, 1.0)
    pr = rng.uniform(1.0, 1.6)
    r2 = ((S - ps) / (1.3 * pr)) ** 2 + ((V - pv) / pr) ** 2
    lumps = multiscale(rng, S.shape, res, [(0.15, 0.03), (0.4, 0.05)])
    pile = np.clip(ph * (1 - r2) + lumps * np.clip(1 - r2, 0, 1) ** 0.5, 0, None)
    z += pile
    info = {"rut_depth_m": float(depth), "muck_pile": {"s": float(ps), "v": float(pv),
            "height_m": float(ph), "radius_m": float(pr)}, "crossfall": cfg.crossfall,
            "grade": cfg.grade}
    return z, info


def build_floor(rng, cfg, frame: DriveFrame, prof: Profile, s_max: float) -> tuple[Part, dict]:
    res = max(cfg.mesh_res_m * 1.6, 0.03)
    m = cfg.overbreak_max_m + 0.25
    s = np.linspace(-0.3, s_max, int(np.ceil((s_max + 0.3) / res)) + 1)
    v = np.linspace(-prof.width / 2 - m, prof.width / 2 + m,
                    int(np.ceil((prof.width + 2 * m) / res)) + 1)
    z, info = floor_height(rng, cfg, s, v, res)
    S, V = np.meshgrid(s, v, indexing="ij")
    xyz = frame.to_scene(S, V, z).reshape(-1, 3)
    part = Part.uniform(xyz, grid_triangles(len(s), len(v)), "floor", 0.45)
    part.reflectivity *= (1 + 0.1 * rng.standard_normal(len(part.triangles))).astype(np.float32)
    return part, info
