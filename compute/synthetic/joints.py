"""Joint planes and the joint-controlled overbreak (block model).

Each set is a family of finite joints: layers along the set pole at the set spacing, each
layer tiled by disks (diameter ~ persistence) whose normals scatter about the set mean
(Fisher). A disk is represented by its centre C, unit normal n and radius R; it exists
only inside the ball |x - C| <= R.

Breakout model: the joints cut the rock shell around the design profile into blocks. The
shell is sampled on the curvilinear grid (surface grid x outward depth steps); cells cut
by a joint are barriers, the remaining cells fall into connected components (blocks; a
finite joint does not separate the rock beyond its edge). A block that touches the design
surface fell out with probability ``block_removal_p``. Walking outwards from each design
point, the rock surface is where the first block that stayed begins; where a joint bounds
it, the surface point is the exact ray / joint intersection, so faces are planar, meet
neighbouring faces at creases, and the surface is one continuous sheet.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from compute.orientation import dip_dd_to_normal, plane_basis


@dataclass
class JointPlanes:
    """P joint disks. centre (P,3), normal (P,3) unit upward, radius (P,), set_id (P,)."""

    centre: np.ndarray
    normal: np.ndarray
    radius: np.ndarray
    set_id: np.ndarray
    layer: np.ndarray  # (P,) joint surface id: coplanar disks of one layer share it
    
    def __len__(self) -> int:
        return len(self.radius)

    @property
    def n_layers(self) -> int:
        return int(self.layer.max()) + 1 if len(self.layer) else 0

    def layer_normal(self) -> np.ndarray:
        """(L,3) upward unit normal of each joint layer."""
        out = np.zeros((self.n_layers, 3))
        out[self.layer] = self.normal
        return out

    def layer_set(self) -> np.ndarray:
        """(L,) set id of each joint layer."""
        out = np.full(self.n_layers, -1, np.int32)
        out[self.layer] = self.set_id
        return out


def fisher_sample(rng: np.random.Generator, mean: np.ndarray, kappa: float, n: int) -> np.ndarray:
    """n unit vectors (n,3) from a Fisher distribution about unit ``mean``."""
    u = rng.random(n)
    w = 1.0 + np.log(u + (1.0 - u) * np.exp(-2.0 * kappa)) / kappa  # cos of the angle
    phi = rng.random(n) * 2 * np.pi
    r = np.sqrt(np.clip(1 - w * w, 0, None))
    local = np.stack([r * np.cos(phi), r * np.sin(phi), w], axis=1)
    e1, e2 = plane_basis(mean)
    return local[:, :1] * e1 + local[:, 1:2] * e2 + local[:, 2:3] * mean


def generate_planes(rng: np.random.Generator, fabric, lo: np.ndarray, hi: np.ndarray, keep,
                    bridge_p: float = 0.05) -> JointPlanes:
    """Joints of every set whose ball meets the box [lo, hi] (scene frame, (3,) each).

    ``keep(centre (M,3), radius (M,)) -> bool (M,)`` prunes disks that cannot touch the shell;
    ``bridge_p`` is the share of disks left out of each layer (intact rock bridges).
    """
    cs, ns, rs, ss, ls = [], [], [], [], []
    nlayer = 0
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                        for z in (lo[2], hi[2])])
    for k, spec in enumerate(fabric):
        m = dip_dd_to_normal(spec.dip_deg, spec.dip_direction_deg)
        e1, e2 = plane_basis(m)
        d = corners @ m
        a1, a2 = corners @ e1, corners @ e2
        step = 0.6 * spec.persistence_m
        # layers along the pole with jittered spacing
        pos = []
        c = d.min() - spec.spacing_m * rng.random()
        while c < d.max() + spec.spacing_m:
            pos.append(c)
            c += spec.spacing_m * rng.uniform(0.55, 1.45)
        g1 = np.arange(a1.min() - step, a1.max() + step, step)
        g2 = np.arange(a2.min() - step, a2.max() + step, step)
        for c in pos:
            # one joint surface per layer (one Fisher normal), made of overlapping disks of
            # ~persistence diameter; dropped disks leave rock bridges (finite persistence)
            nl = fisher_sample(rng, m, spec.kappa, 1)[0]
            off = rng.random(2) * step
            u1, u2 = np.meshgrid(g1 + off[0], g2 + off[1], indexing="ij")
            u1 = u1.ravel() + rng.uniform(-0.2, 0.2, u1.size) * step
            u2 = u2.ravel() + rng.uniform(-0.2, 0.2, u2.size) * step
            cen = c * m + u1[:, None] * e1 + u2[:, None] * e2
            cen = cen - ((cen - c * m) @ nl)[:, None] * nl
            rad = 0.5 * spec.persistence_m * rng.uniform(0.7, 1.1, len(cen))
            ok = keep(cen, rad) & (rng.random(len(cen)) >= bridge_p)
            if not ok.any():
                continue
            cen, rad = cen[ok], rad[ok]
            cs.append(cen)
            rs.append(rad)
            ns.append(np.tile(nl, (len(cen), 1)))
            ss.append(np.full(len(cen), k, dtype=np.int32))
            ls.append(np.full(len(cen), nlayer, dtype=np.int32))
            nlayer += 1
    centre = np.concatenate(cs)
    normal = np.concatenate(ns)
    normal = normal * np.where(normal[:, 2:3] < 0, -1.0, 1.0)
    return JointPlanes(centre, normal, np.concatenate(rs), np.concatenate(ss),
                       np.concatenate(ls))


def bucket_planes(planes: JointPlanes, axis: np.ndarray, s_lo: float, cell: float, ncell: int,
                  margin: float = 0.0):
    """CSR lists of the joints whose ball, grown by ``margin``, spans each slab of ``cell``
    metres along ``axis`` (a ray that starts in a slab and moves <= margin along the axis
    finds every joint it can meet)."""
    s = planes.centre @ axis
    a = np.clip(np.floor((s - planes.radius - margin - s_lo) / cell).astype(np.int64), 0, ncell - 1)
    b = np.clip(np.floor((s + planes.radius + margin - s_lo) / cell).astype(np.int64), 0, ncell - 1)
    counts = np.zeros(ncell + 1, dtype=np.int64)
    lists = [[] for _ in range(ncell)]
    for j in range(len(s)):
        for c in range(a[j], b[j] + 1):
            lists[c].append(j)
    for c in range(ncell):
        counts[c + 1] = counts[c] + len(lists[c])
    flat = np.array([j for lst in lists for j in lst], dtype=np.int64)
    return counts, flat


def _kernels():
    import numba

    @numba.njit(cache=True)
    def candidates(p0, d, hmax, bucket, starts, flat, centre, radius, out):
        """Joints whose ball meets the segment p0 .. p0 + hmax d; returns the count."""
        m = 0
        for q in range(starts[bucket], starts[bucket + 1]):
            j = flat[q]
            cx = centre[j, 0] - p0[0]
            cy = centre[j, 1] - p0[1]
            cz = centre[j, 2] - p0[2]
            t = cx * d[0] + cy * d[1] + cz * d[2]
            t = min(max(t, 0.0), hmax)
            ex = cx - t * d[0]
            ey = cy - t * d[1]
            ez = cz - t * d[2]
            if ex * ex + ey * ey + ez * ez <= radius[j] * radius[j]:
                out[m] = j
                m += 1
        return m

    @numba.njit(cache=True)
    def barriers(p0, dirs, g0, g1, hmax, step, nk, bucket, starts, flat, centre, normal, radius):
        """(N, nk) joint index cutting each shell cell, -1 where none."""
        n = len(p0)
        out = np.full((n, nk), -1, dtype=np.int32)
        cand = np.empty(len(flat), dtype=np.int64)
        for i in range(n):
            d = dirs[i]
            m = candidates(p0[i], d, hmax, bucket[i], starts, flat, centre, radius, cand)
            for q in range(m):
                j = cand[q]
                nx, ny, nz = normal[j, 0], normal[j, 1], normal[j, 2]
                a0 = abs(nx * g0[i, 0] + ny * g0[i, 1] + nz * g0[i, 2])
                a1 = abs(nx * g1[i, 0] + ny * g1[i, 1] + nz * g1[i, 2])
                nd = nx * d[0] + ny * d[1] + nz * d[2]
                dist0 = ((p0[i, 0] - centre[j, 0]) * nx + (p0[i, 1] - centre[j, 1]) * ny
                         + (p0[i, 2] - centre[j, 2]) * nz)
                hmx = 0.55 * ((a0 + a1) * (1.0 + 0.6 * hmax) + abs(nd) * step)
                # cells whose centre can be within the band |dist0 + lam nd| <= half
                if abs(nd) > 1e-12:
                    l1 = (-hmx - dist0) / nd
                    l2 = (hmx - dist0) / nd
                    if l1 > l2:
                        l1, l2 = l2, l1
                    k0 = max(0, int(np.floor(l1 / step)))
                    k1 = min(nk - 1, int(np.ceil(l2 / step)))
                elif abs(dist0) <= hmx:
                    k0 = 0
                    k1 = nk - 1
                else:
                    continue
                for k in range(k0, k1 + 1):
                    lam = k * step
                    growth = 1.0 + 0.6 * lam  # rays diverge around the back
                    half = 0.55 * ((a0 + a1) * growth + abs(nd) * step)
                    x0 = p0[i, 0] + lam * d[0] - centre[j, 0]
                    x1 = p0[i, 1] + lam * d[1] - centre[j, 1]
                    x2 = p0[i, 2] + lam * d[2] - centre[j, 2]
                    dist = x0 * nx + x1 * ny + x2 * nz
                    if abs(dist) <= half and x0 * x0 + x1 * x1 + x2 * x2 <= radius[j] * radius[j]:
                        prev = out[i, k]
                        if prev < 0:
                            out[i, k] = j
                        else:  # keep the joint passing closest to the cell centre
                            pd = ((p0[i, 0] + lam * d[0] - centre[prev, 0]) * normal[prev, 0]
                                  + (p0[i, 1] + lam * d[1] - centre[prev, 1]) * normal[prev, 1]
                                  + (p0[i, 2] + lam * d[2] - centre[prev, 2]) * normal[prev, 2])
                            if abs(dist) < abs(pd):
                                out[i, k] = j
        return out

    @numba.njit(cache=True)
    def walk(p0, dirs, step, comp, barrier, removed, centre, normal):
        n, nk = comp.shape
        depth = np.empty(n)
        plane = np.full(n, -1, dtype=np.int64)
        kind = np.zeros(n, dtype=np.int8)
        for i in range(n):
            d = dirs[i]
            last_j = -1
            last_free = 0.0
            done = False
            for k in range(nk):
                lam = k * step
                if barrier[i, k] >= 0:
                    last_j = barrier[i, k]
                    continue
                c = comp[i, k]
                if removed[c]:
                    last_j = -1
                    last_free = lam
                    continue
                # the first cell of a block that stayed; a joint only bounds the surface
                # when a fallen block lay in front of it (else it is a trace on the line)
                if last_free == 0.0 and not removed[comp[i, 0]]:
                    depth[i] = 0.0
                    kind[i] = 1
                elif last_j >= 0:
                    j = last_j
                    den = normal[j, 0] * d[0] + normal[j, 1] * d[1] + normal[j, 2] * d[2]
                    t = -1.0
                    if abs(den) > 1e-9:
                        t = (normal[j, 0] * (centre[j, 0] - p0[i, 0])
                             + normal[j, 1] * (centre[j, 1] - p0[i, 1])
                             + normal[j, 2] * (centre[j, 2] - p0[i, 2])) / den
                    if t >= last_free - 1e-9 and t <= lam + 1e-9:
                        depth[i] = max(t, 0.0)
                        plane[i] = j
                        kind[i] = 0
                    else:
                        depth[i] = 0.5 * (last_free + lam)
                        kind[i] = 3
                else:
                    depth[i] = lam
                    kind[i] = 3
                done = True
                break
            if not done:
                depth[i] = (nk - 1) * step
                kind[i] = 2
        return depth, plane, kind

    return barriers, walk


_K = None


def breakout_depth(rng: np.random.Generator, planes: JointPlanes, p0: np.ndarray,
                   dirs: np.ndarray, shape: tuple[int, int], axis: np.ndarray, hmax: float,
                   p_remove: float, step: float = 0.015):
    """Overbreak depth along outward unit ``dirs`` from design points ``p0`` (N,3) that form
    a surface grid of ``shape`` (N = shape[0] * shape[1], row-major).

    Returns depth (N,) m, joint layer id (N,) (-1 where the boundary is not a joint) and kind
    (N,) int8: 0 joint face, 1 block stayed (surface on the design line), 2 breakout
    reached hmax (blast-fractured), 3 block boundary that is not a joint.
    """
    from scipy import ndimage

    global _K
    if _K is None:
        _K = _kernels()
    barriers, walk = _K
    nk = int(np.ceil(hmax / step)) + 1
    step = hmax / (nk - 1)
    s = p0 @ axis
    s_lo = s.min() - 1.0
    cell = 0.5
    ncell = max(1, int(np.ceil((s.max() + 1.0 - s_lo) / cell)))
    starts, flat = bucket_planes(planes, axis, s_lo, cell, ncell, margin=hmax)
    bucket = np.clip(np.floor((s - s_lo) / cell).astype(np.int64), 0, ncell - 1)
    grid = p0.reshape(shape[0], shape[1], 3)
    g0 = np.gradient(grid, axis=0).reshape(-1, 3) if shape[0] > 1 else np.zeros_like(p0)
    g1 = np.gradient(grid, axis=1).reshape(-1, 3) if shape[1] > 1 else np.zeros_like(p0)
    p0 = np.ascontiguousarray(p0, dtype=np.float64)
    dirs = np.ascontiguousarray(dirs, dtype=np.float64)
    bar = barriers(p0, dirs, np.ascontiguousarray(g0), np.ascontiguousarray(g1), hmax, step, nk,
                   bucket, starts, flat, planes.centre, planes.normal, planes.radius)
    free = (bar < 0).reshape(shape[0], shape[1], nk)
    comp, ncomp = ndimage.label(free)  # 6-connected blocks in the shell
    comp = comp.reshape(-1, nk)
    touches = np.zeros(ncomp + 1, bool)
    touches[np.unique(comp[:, 0])] = True
    deep = np.zeros(ncomp + 1, bool)  # blocks reaching the back of the shell stay in place
    deep[np.unique(comp[:, -1])] = True
    # blocks reaching the back of the shell mostly stay; those that fell leave a
    # blast-fractured breakout capped at hmax
    p = np.where(deep, 0.3 * p_remove, p_remove)
    removed = touches & (rng.random(ncomp + 1) < p)
    removed[0] = False
    depth, disk, kind = walk(p0, dirs, step, comp.astype(np.int32), bar, removed, planes.centre,
                             planes.normal)
    return depth, np.where(disk >= 0, planes.layer[np.maximum(disk, 0)], -1), kind
