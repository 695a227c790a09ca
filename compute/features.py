"""Per-point PCA features over a fixed radius: eigenvalues, normal, planarity, curvature.

``compute_features(xyz, radius, query=None)`` is the fast path: a uniform grid of cell =
radius, query points processed cell by cell in parallel (numba, all cores), covariance
sums of offsets from the query point, and a closed-form symmetric 3x3 eigen solver.
``compute_features_reference`` is the plain version (KD-tree ball query + numpy eigh) that
the tests compare it with.

Definitions (l1 >= l2 >= l3 of the biased covariance of the neighbours within ``radius``,
the query point included when it belongs to ``xyz``):
planarity = (l2 - l3)/l1, linearity = (l1 - l2)/l1, curvature = l3/(l1 + l2 + l3);
normal = unit eigenvector of l3, upward. Points with fewer than 3 neighbours get zero
eigenvalues and features and the normal (0, 0, 1); ``count`` tells them apart.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Features:
    """Q query points: eigenvalues (Q, 3) float64 descending, normals (Q, 3) unit upward,
    planarity/linearity/curvature (Q,) float32, count (Q,) int32 neighbours within r."""

    eigenvalues: np.ndarray
    normals: np.ndarray
    planarity: np.ndarray
    linearity: np.ndarray
    curvature: np.ndarray
    count: np.ndarray


def _derived(ev: np.ndarray, normals: np.ndarray, count: np.ndarray) -> Features:
    l1, l2, l3 = ev[:, 0], ev[:, 1], ev[:, 2]
    ok = (count >= 3) & (l1 > 0)
    s = np.where(ok, l1, 1.0)
    tot = np.where(ok, l1 + l2 + l3, 1.0)
    z = np.float32(0)
    return Features(
        eigenvalues=ev,
        normals=normals,
        planarity=np.where(ok, (l2 - l3) / s, z).astype(np.float32),
        linearity=np.where(ok, (l1 - l2) / s, z).astype(np.float32),
        curvature=np.where(ok, l3 / tot, z).astype(np.float32),
        count=count.astype(np.int32),
    )


# ---- fast path ----------------------------------------------------------------------------
_KERNEL = None


def _kernel():
    """Compile (once, cached on disk) the numba kernel."""
    global _KERNEL
    if _KERNEL is not None:
        return _KERNEL
    import numba as nb

    @nb.njit(cache=True, fastmath=False, inline="always")
    def eig3(a00, a01, a02, a11, a12, a22, out_ev, out_n):
        # eigenvalues of a symmetric 3x3 (trigonometric method), descending
        p1 = a01 * a01 + a02 * a02 + a12 * a12
        q = (a00 + a11 + a22) / 3.0
        b00, b11, b22 = a00 - q, a11 - q, a22 - q
        p2 = b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * p1
        if p2 <= 1e-300:
            out_ev[0] = out_ev[1] = out_ev[2] = q
            out_n[0], out_n[1], out_n[2] = 0.0, 0.0, 1.0
            return
        p = np.sqrt(p2 / 6.0)
        det = (b00 * (b11 * b22 - a12 * a12) - a01 * (a01 * b22 - a12 * a02)
               + a02 * (a01 * a12 - b11 * a02))
        r = det / (2.0 * p * p * p)
        r = min(1.0, max(-1.0, r))
        phi = np.arccos(r) / 3.0
        e1 = q + 2.0 * p * np.cos(phi)
        e3 = q + 2.0 * p * np.cos(phi + 2.0943951023931953)
        e2 = 3.0 * q - e1 - e3
        out_ev[0], out_ev[1], out_ev[2] = e1, e2, e3
        # eigenvector of e3: the largest cross product of two rows of (A - e3 I)
        r0x, r0y, r0z = a00 - e3, a01, a02
        r1x, r1y, r1z = a01, a11 - e3, a12
        r2x, r2y, r2z = a02, a12, a22 - e3
        cax, cay, caz = r0y * r1z - r0z * r1y, r0z * r1x - r0x * r1z, r0x * r1y - r0y * r1x
        cbx, cby, cbz = r0y * r2z - r0z * r2y, r0z * r2x - r0x * r2z, r0x * r2y - r0y * r2x
        ccx, ccy, ccz = r1y * r2z - r1z * r2y, r1z * r2x - r1x * r2z, r1x * r2y - r1y * r2x
        na = cax * cax + cay * cay + caz * caz
        nb_ = cbx * cbx + cby * cby + cbz * cbz
        nc = ccx * ccx + ccy * ccy + ccz * ccz
        if na >= nb_ and na >= nc:
            vx, vy, vz, nn = cax, cay, caz, na
        elif nb_ >= nc:
            vx, vy, vz, nn = cbx, cby, cbz, nb_
        else:
            vx, vy, vz, nn = ccx, ccy, ccz, nc
        if nn <= 1e-300:
            out_n[0], out_n[1], out_n[2] = 0.0, 0.0, 1.0
            return
        s = 1.0 / np.sqrt(nn)
        if vz < 0.0:
            s = -s
        out_n[0], out_n[1], out_n[2] = vx * s, vy * s, vz * s

    @nb.njit(parallel=True, cache=True)
    def run(data, dkeys, dstart, dend, query, qorder, qcell_start, qcell_key3, dims, r2, ev, nrm, cnt):
        ncell = len(qcell_start) - 1
        for c in nb.prange(ncell):
            ci, cj, ck = qcell_key3[c, 0], qcell_key3[c, 1], qcell_key3[c, 2]
            # the 27 neighbour cell ranges in the sorted data
            lo = np.empty(27, np.int64)
            hi = np.empty(27, np.int64)
            m = 0
            for di in range(-1, 2):
                ii = ci + di
                if ii < 0 or ii >= dims[0]:
                    continue
                for dj in range(-1, 2):
                    jj = cj + dj
                    if jj < 0 or jj >= dims[1]:
                        continue
                    for dk in range(-1, 2):
                        kk = ck + dk
                        if kk < 0 or kk >= dims[2]:
                            continue
                        key = (ii * dims[1] + jj) * dims[2] + kk
                        pos = np.searchsorted(dkeys, key)
                        if pos < len(dkeys) and dkeys[pos] == key:
                            lo[m] = dstart[pos]
                            hi[m] = dend[pos]
                            m += 1
            evb = np.empty(3)
            nb3 = np.empty(3)
            for t in range(qcell_start[c], qcell_start[c + 1]):
                qi = qorder[t]
                qx, qy, qz = query[qi, 0], query[qi, 1], query[qi, 2]
                n = 0
                sx = sy = sz = 0.0
                sxx = sxy = sxz = syy = syz = szz = 0.0
                for b in range(m):
                    for j in range(lo[b], hi[b]):
                        dx = data[j, 0] - qx
                        dy = data[j, 1] - qy
                        dz = data[j, 2] - qz
                        if dx * dx + dy * dy + dz * dz <= r2:
                            n += 1
                            sx += dx
                            sy += dy
                            sz += dz
                            sxx += dx * dx
                            sxy += dx * dy
                            sxz += dx * dz
                            syy += dy * dy
                            syz += dy * dz
                            szz += dz * dz
                cnt[qi] = n
                if n < 3:
                    ev[qi, 0] = ev[qi, 1] = ev[qi, 2] = 0.0
                    nrm[qi, 0], nrm[qi, 1], nrm[qi, 2] = 0.0, 0.0, 1.0
                    continue
                inv = 1.0 / n
                mx, my, mz = sx * inv, sy * inv, sz * inv
                eig3(sxx * inv - mx * mx, sxy * inv - mx * my, sxz * inv - mx * mz,
                     syy * inv - my * my, syz * inv - my * mz, szz * inv - mz * mz, evb, nb3)
                for k in range(3):
                    ev[qi, k] = max(evb[k], 0.0)
                    nrm[qi, k] = nb3[k]

    _KERNEL = run
    return run


def compute_features(xyz: np.ndarray, radius: float, query: np.ndarray | None = None,
                     workers: int = 0) -> Features:
    """Features of ``query`` (Q, 3) (default: every point of ``xyz``) from the points of
    ``xyz`` (N, 3) within ``radius`` m. ``workers``: threads (0 = all cores)."""
    import numba as nb

    data = np.ascontiguousarray(xyz, dtype=np.float64)
    q = data if query is None else np.ascontiguousarray(query, dtype=np.float64)
    Q = len(q)
    ev = np.zeros((Q, 3))
    nrm = np.zeros((Q, 3))
    cnt = np.zeros(Q, dtype=np.int64)
    if Q == 0 or len(data) == 0:
        nrm[:, 2] = 1.0
        return _derived(ev, nrm, cnt)
    lo = np.minimum(data.min(axis=0), q.min(axis=0)) - radius
    dims = (np.floor((np.maximum(data.max(axis=0), q.max(axis=0)) - lo) / radius) + 1).astype(np.int64)

    def cells(p):
        ijk = np.floor((p - lo) / radius).astype(np.int64)
        return ijk, (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]

    _, dk = cells(data)
    order = np.argsort(dk, kind="stable")
    sdata = data[order]
    dkeys, dstart, dcount = np.unique(dk[order], return_index=True, return_counts=True)
    qijk, qk = cells(q)
    qorder = np.argsort(qk, kind="stable")
    qkeys, qstart = np.unique(qk[qorder], return_index=True)
    qcell_start = np.append(qstart, Q).astype(np.int64)
    qkey3 = qijk[qorder[qstart]]
    run = _kernel()
    old = nb.get_num_threads()
    if workers and workers > 0:
        nb.set_num_threads(min(workers, nb.config.NUMBA_NUM_THREADS))
    try:
        run(sdata, dkeys, dstart.astype(np.int64), (dstart + dcount).astype(np.int64), q,
            qorder.astype(np.int64), qcell_start, qkey3, dims, float(radius) ** 2, ev, nrm, cnt)
    finally:
        nb.set_num_threads(old)
    return _derived(ev, nrm, cnt)


def compute_features_reference(xyz: np.ndarray, radius: float, query: np.ndarray | None = None) -> Features:
    """Plain reference: KD-tree ball query, then numpy covariance and eigh per point."""
    from scipy.spatial import cKDTree

    xyz = np.asarray(xyz, dtype=np.float64)
    q = xyz if query is None else np.asarray(query, dtype=np.float64)
    tree = cKDTree(xyz)
    ev = np.zeros((len(q), 3))
    nrm = np.tile([0.0, 0.0, 1.0], (len(q), 1))
    cnt = np.zeros(len(q), dtype=np.int64)
    for i, nbrs in enumerate(tree.query_ball_point(q, radius)):
        cnt[i] = len(nbrs)
        if len(nbrs) < 3:
            continue
        p = xyz[nbrs]
        c = np.cov(p.T, bias=True)
        w, v = np.linalg.eigh(c)
        ev[i] = np.maximum(w[::-1], 0.0)
        n = v[:, 0]
        nrm[i] = n if n[2] >= 0 else -n
    return _derived(ev, nrm, cnt)


# ---- the stage ------------------------------------------------------------------------------
def features_stage(ctx, cfg) -> None:
    """Per-point features of the processed cloud over the support radius."""
    from compute.errors import InputError
    from compute.preprocess import point_spacing, processed, support_radius

    xyz = processed(ctx)
    r = cfg.radius_m
    if r is None:
        if ctx.radius is None:
            ctx.spacing = point_spacing(xyz)
            ctx.radius = support_radius(ctx.spacing)
        r = ctx.radius
    if len(xyz) < 3:
        raise InputError(f"{ctx.scan_path}: only {len(xyz)} points left after preprocessing")
    ctx.progress("features", 0.1, f"PCA over r = {r:.3f} m on {len(xyz):,} points")
    f = compute_features(xyz, r, workers=cfg.workers)
    ctx.check_cancel()
    ctx.eigenvalues, ctx.normals = f.eigenvalues, f.normals
    ctx.planarity, ctx.curvature, ctx.linearity = f.planarity, f.curvature, f.linearity
    ctx.extra["neighbour_count"] = f.count
