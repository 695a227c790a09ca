"""Terrestrial laser scanner model: ray casting the labelled scene from stations.

Per station a spherical raster (azimuth 0-360 deg, elevation -55..+90 deg, one angular
step) is cast with Embree (open3d RaycastingScene). Then, per return:
- max range and incidence-dependent dropout (grazing returns are lost), plus a small
  random dropout;
- mixed pixels: where neighbouring rays in the raster differ in range by > 4 cm (the beam
  footprint straddles an edge), the foreground ray returns, with ``mixed_pixel_p``, a range
  between the foreground and the background ranges along its own direction;
- range noise (sigma = range_noise_m, growing slightly with range and incidence);
- intensity = reflectivity x cos(incidence) x range fall-off, with speckle noise.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from compute.synthetic.mesh import Part


@dataclass
class Returns:
    """R returns, scene frame. xyz (R,3) noisy, clean (R,3) exact hit (fg hit for mixed)."""

    xyz: np.ndarray
    clean: np.ndarray
    intensity: np.ndarray
    triangle: np.ndarray  # (R,) int64 hit triangle (foreground for mixed pixels)
    mixed: np.ndarray  # (R,) bool
    station: np.ndarray  # (R,) int32
    range_fg: np.ndarray  # (R,) range of the foreground hit
    range_bg: np.ndarray  # (R,) background range for mixed pixels (nan otherwise)


class Caster:
    """Embree ray caster over one merged mesh (float32 internally, scene frame)."""

    def __init__(self, vertices: np.ndarray, triangles: np.ndarray):
        import open3d as o3d

        self._o3d = o3d
        self.scene = o3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(o3d.core.Tensor(vertices.astype(np.float32)),
                                 o3d.core.Tensor(triangles.astype(np.uint32)))

    def cast(self, origins: np.ndarray, dirs: np.ndarray, chunk: int = 2_000_000):
        """origins, dirs (N,3) -> t_hit (N,) (inf = miss), triangle id (N,), normal (N,3)."""
        n = len(origins)
        th = np.empty(n, np.float32)
        tri = np.empty(n, np.int64)
        nrm = np.empty((n, 3), np.float32)
        for a in range(0, n, chunk):
            b = min(n, a + chunk)
            rays = np.concatenate([origins[a:b], dirs[a:b]], axis=1).astype(np.float32)
            r = self.scene.cast_rays(self._o3d.core.Tensor(rays))
            th[a:b] = r["t_hit"].numpy()
            ids = r["primitive_ids"].numpy().astype(np.int64)
            ids[ids == np.iinfo(np.uint32).max] = -1
            tri[a:b] = ids
            nrm[a:b] = r["primitive_normals"].numpy()
        return th, tri, nrm


def raster(step_deg: float, el_min: float = -55.0, el_max: float = 90.0):
    """Unit directions (n_el, n_az, 3) of a spherical raster; azimuth 0 = +x."""
    az = np.radians(np.arange(0.0, 360.0, step_deg))
    el = np.radians(np.arange(el_min, el_max + 1e-9, step_deg))
    E, A = np.meshgrid(el, az, indexing="ij")
    return np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], axis=-1)


def _edge_background(rng_img: np.ndarray, jump: float = 0.04):
    """For each raster cell, the largest neighbour range exceeding its own by > jump.

    rng_img (n_el, n_az) with inf = miss. Azimuth wraps. Returns bg (n_el, n_az) (nan = none).
    """
    bg = np.full(rng_img.shape, np.nan)
    r = rng_img
    nbrs = [np.roll(r, 1, 1), np.roll(r, -1, 1)]
    up = np.full_like(r, np.inf)
    up[:-1] = r[1:]
    dn = np.full_like(r, np.inf)
    dn[1:] = r[:-1]
    nbrs += [up, dn]
    for nb in nbrs:
        ok = np.isfinite(nb) & np.isfinite(r) & (nb > r + jump)
        bg = np.where(ok & ~(bg >= nb), nb, bg)
    return bg


def scan(rng, cfg, merged: Part, caster: Caster, stations: np.ndarray) -> Returns:
    dirs = raster(cfg.angular_step_deg)
    shape = dirs.shape[:2]
    flat_dirs = dirs.reshape(-1, 3)
    out = []
    for si, st in enumerate(stations):
        origins = np.broadcast_to(st, flat_dirs.shape)
        th, tri, nrm = caster.cast(origins, flat_dirs)
        th = th.astype(np.float64)
        th[th > cfg.max_range_m] = np.inf
        img = th.reshape(shape)
        bg = _edge_background(img).ravel()
        hit = np.isfinite(th)
        cosi = np.abs(np.einsum("ij,ij->i", nrm.astype(np.float64), flat_dirs))
        inc = np.degrees(np.arccos(np.clip(cosi, 0, 1)))
        p_drop = 0.002 + 0.9 * np.clip((inc - 62.0) / 26.0, 0.0, 1.0) ** 2
        keep = hit & (rng.random(len(th)) >= p_drop)
        if merged.shadow is not None:  # unseen undercuts (rock.py: _step_walls)
            keep &= ~merged.shadow[np.maximum(tri, 0)]
        mixed = keep & np.isfinite(bg) & (rng.random(len(th)) < cfg.mixed_pixel_p)
        idx = np.flatnonzero(keep)
        r_fg = th[idx]
        w = rng.uniform(0.08, 0.92, len(idx))
        m = mixed[idx]
        r = np.where(m, r_fg + w * (np.nan_to_num(bg[idx]) - r_fg), r_fg)
        sigma = cfg.range_noise_m * (1.0 + r / 60.0) * (1.0 + 0.5 * (1 - cosi[idx]))
        r_noisy = r + sigma * rng.standard_normal(len(idx))
        d = flat_dirs[idx]
        clean = st + d * r_fg[:, None]
        xyz = st + d * r_noisy[:, None]
        refl = merged.reflectivity[tri[idx]].astype(np.float64)
        cos_eff = np.where(m, 0.5, 1.0) * np.clip(cosi[idx], 0.05, 1.0)
        inten = refl * cos_eff / (1.0 + (r_fg / 25.0) ** 2)
        inten = inten * (1 + 0.06 * rng.standard_normal(len(idx))) + 0.01 * rng.standard_normal(len(idx))
        out.append(Returns(xyz, clean, np.clip(inten, 0, 1).astype(np.float32), tri[idx], m,
                           np.full(len(idx), si, np.int32), r_fg, np.where(m, bg[idx], np.nan)))
    cat = lambda k: np.concatenate([getattr(o, k) for o in out])  # noqa: E731
    return Returns(*(cat(k) for k in ("xyz", "clean", "intensity", "triangle", "mixed",
                                      "station", "range_fg", "range_bg")))
