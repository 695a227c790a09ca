"""numba kernels for the bolt stage: which full-resolution points lie in wanted grid cells.
The wanted cells are marked in a dense table (each centre's block, no (C * block, 3) key
temporaries), then one pass over the (tens of millions of) points looks each point's cell
up; the plain numpy path is ``compute.bolts.roi.near_cells_mask_reference``."""
import numba as nb
import numpy as np


@nb.njit(cache=True)
def cells_in_table(xyz, lo, cell, pad, dims, table):
    """Mask (M,): the point's cell key (floor((xyz - lo) / cell) + pad, linearised over
    dims) is set in ``table`` (bool, prod(dims))."""
    out = np.zeros(xyz.shape[0], dtype=np.bool_)
    for i in range(xyz.shape[0]):
        a = np.int64(np.floor((xyz[i, 0] - lo[0]) / cell)) + pad
        b = np.int64(np.floor((xyz[i, 1] - lo[1]) / cell)) + pad
        c = np.int64(np.floor((xyz[i, 2] - lo[2]) / cell)) + pad
        out[i] = table[(a * dims[1] + b) * dims[2] + c]
    return out


@nb.njit(cache=True)
def mark_blocks(cc, blk, dims, table):
    """Set ``table`` (bool, prod(dims)) at every cell within blk[i] cells (per axis) of
    centre cell cc[i] (C, 3), for each centre i."""
    for i in range(cc.shape[0]):
        b = blk[i]
        for a in range(cc[i, 0] - b, cc[i, 0] + b + 1):
            for c in range(cc[i, 1] - b, cc[i, 1] + b + 1):
                base = (a * dims[1] + c) * dims[2]
                for e in range(cc[i, 2] - b, cc[i, 2] + b + 1):
                    table[base + e] = True


@nb.njit(cache=True)
def segment_counts(pts, keys, start, end, lo, cell, dims, centre, axis, length, core_m, sh_in, sh_out,
                   cap_gap, cap_end, core, shell, caps):
    """``prefilter.shell_counts`` over points bucketed in grid cells (``neighbours.CellGrid``
    of pts: sorted ``keys``, point ranges ``start``/``end``, pts already in cell order):
    per segment i the cells within length[i] / 2 + max(sh_out, cap_end) of centre[i] are
    visited and core, shell and caps (P, 2) counted by half (t <= 0, t > 0)."""
    reach_extra = max(sh_out, cap_end)
    for i in range(centre.shape[0]):
        R = length[i] / 2 + reach_extra
        R2 = R * R
        half = length[i] / 2
        c0, c1, c2 = centre[i, 0], centre[i, 1], centre[i, 2]
        d0, d1, d2 = axis[i, 0], axis[i, 1], axis[i, 2]
        a0 = int(np.floor((c0 - R - lo[0]) / cell))
        a1 = int(np.floor((c0 + R - lo[0]) / cell))
        b0 = int(np.floor((c1 - R - lo[1]) / cell))
        b1 = int(np.floor((c1 + R - lo[1]) / cell))
        e0 = int(np.floor((c2 - R - lo[2]) / cell))
        e1 = int(np.floor((c2 + R - lo[2]) / cell))
        for a in range(max(a0, 0), min(a1, dims[0] - 1) + 1):
            for b in range(max(b0, 0), min(b1, dims[1] - 1) + 1):
                for e in range(max(e0, 0), min(e1, dims[2] - 1) + 1):
                    key = (a * dims[1] + b) * dims[2] + e
                    j = np.searchsorted(keys, key)
                    if j >= keys.shape[0] or keys[j] != key:
                        continue
                    for p in range(start[j], end[j]):
                        q0, q1, q2 = pts[p, 0] - c0, pts[p, 1] - c1, pts[p, 2] - c2
                        qq = q0 * q0 + q1 * q1 + q2 * q2
                        if qq > R2:
                            continue
                        t = q0 * d0 + q1 * d1 + q2 * d2
                        r = np.sqrt(max(qq - t * t, 0.0))
                        hi = 1 if t > 0 else 0
                        if abs(t) <= half:
                            if r <= core_m:
                                core[i, hi] += 1
                            elif r > sh_in and r <= sh_out:
                                shell[i, hi] += 1
                        else:
                            beyond = abs(t) - half
                            if r <= core_m and beyond > cap_gap and beyond <= cap_end:
                                caps[i, hi] += 1
