"""numba kernels of compute.features (imported lazily: numba is heavy). Cached on disk."""
import numba as nb
import numpy as np

from compute.geom_kernel import neighbour_cells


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
def grid_features(data, dkeys, dstart, dend, query, qorder, qcell_start, qcell_key3, dims, r2, ev, nrm, cnt):
    ncell = len(qcell_start) - 1
    for c in nb.prange(ncell):
        cells = np.empty(27, np.int64)
        m = neighbour_cells(qcell_key3[c, 0], qcell_key3[c, 1], qcell_key3[c, 2], dims, dkeys, -1, cells)
        lo = dstart[cells[:m]]
        hi = dend[cells[:m]]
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

