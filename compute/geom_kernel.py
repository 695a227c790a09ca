"""numba kernels of compute.neighbours and compute.joints (imported lazily: numba is heavy).
Cached on disk. Plain references live beside their callers and tests compare them."""
import numba as nb
import numpy as np


@nb.njit(cache=True, inline="always")
def _root(parent, i):
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@nb.njit(cache=True, inline="always")
def _link_close(data, parent, a, b, r2):
    """Union points a and b of data (N, 3) when they lie within sqrt(r2) -> whether they do."""
    dx = data[b, 0] - data[a, 0]
    dy = data[b, 1] - data[a, 1]
    dz = data[b, 2] - data[a, 2]
    if dx * dx + dy * dy + dz * dz > r2:
        return False
    ra = _root(parent, a)
    rb = _root(parent, b)
    if ra != rb:
        parent[max(ra, rb)] = min(ra, rb)
    return True


@nb.njit(cache=True, inline="always")
def neighbour_cells(ci, cj, ck, dims, keys, min_key, out):
    """Cells that exist among the 27 around cell (ci, cj, ck) of a grid of ``dims``, with a
    linear key >= ``min_key``: their indices into the sorted ``keys`` go to out[:m]; -> m."""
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
                if key < min_key:
                    continue
                pos = np.searchsorted(keys, key)
                if pos < len(keys) and keys[pos] == key:
                    out[m] = pos
                    m += 1
    return m


@nb.njit(cache=True)
def grid_union(data, order, keys, start, end, key3, dims, r2):
    """Union-find over points closer than sqrt(r2): data (N, 3) sorted by cell, cells of
    edge r with sorted keys (C,), point ranges start/end (C,), integer coords key3 (C, 3).
    Returns labels (N,) in the original order (``order`` maps sorted -> original), numbered
    0.. by the lowest original index of each component.

    First every cell with itself; a cell whose points then form one component needs only
    one link to a neighbouring cell of one component (on a dense surface nearly all cells),
    so that pair stops at its first close pair, or is skipped when the two are joined."""
    n = len(data)
    parent = np.arange(n)
    cells = np.empty(27, np.int64)
    nc = len(keys)
    for c in range(nc):  # each cell with itself
        for a in range(start[c], end[c]):
            for b in range(a + 1, end[c]):
                _link_close(data, parent, a, b, r2)
    whole = np.zeros(nc, np.bool_)  # the cell's points are one component
    for c in range(nc):
        r0 = _root(parent, start[c])
        ok = True
        for a in range(start[c] + 1, end[c]):
            if _root(parent, a) != r0:
                ok = False
                break
        whole[c] = ok
    for c in range(nc):
        # each pair of distinct cells once: neighbours with a larger key
        m = neighbour_cells(key3[c, 0], key3[c, 1], key3[c, 2], dims, keys, keys[c] + 1, cells)
        for t in range(m):
            pos = cells[t]
            one = whole[c] and whole[pos]
            if one and _root(parent, start[c]) == _root(parent, start[pos]):
                continue
            done = False
            for a in range(start[c], end[c]):
                for b in range(start[pos], end[pos]):
                    if _link_close(data, parent, a, b, r2) and one:
                        done = True
                        break
                if done:
                    break
    # labels in original index order
    root_of = np.empty(n, np.int64)
    for s in range(n):
        root_of[order[s]] = _root(parent, s)
    lab_of_root = np.full(n, -1, np.int64)
    out = np.empty(n, np.int64)
    nxt = 0
    for i in range(n):
        r = root_of[i]
        if lab_of_root[r] < 0:
            lab_of_root[r] = nxt
            nxt += 1
        out[i] = lab_of_root[r]
    return out


@nb.njit(cache=True)
def longest_loop(a, b, nv):
    """Longest closed walk through directed boundary edges a[i] -> b[i] (E,), vertices < nv.

    Each edge is used once; at a vertex with several outgoing edges the first unused one is
    taken (the order of the input), as the plain reference does. Returns vertex indices."""
    e = len(a)
    order = np.argsort(a, kind="mergesort")
    first = np.full(nv + 1, e, np.int64)
    for t in range(e - 1, -1, -1):
        first[a[order[t]]] = t
    # first[v] = position in order of v's first outgoing edge, or e
    used = np.zeros(e, np.bool_)
    best = np.zeros(0, np.int64)
    buf = np.empty(e + 1, np.int64)
    for s in range(e):
        if used[s]:
            continue
        used[s] = True
        v0 = a[s]
        buf[0] = v0
        m = 1
        cur = b[s]
        while cur != v0 and m < e + 1:
            buf[m] = cur
            m += 1
            t = first[cur]
            found = -1
            while t < e and a[order[t]] == cur:
                if not used[order[t]]:
                    found = order[t]
                    break
                t += 1
            if found < 0:
                break
            used[found] = True
            cur = b[found]
        if m > len(best):
            best = buf[:m].copy()
    return best


@nb.njit(parallel=True, cache=True)
def voxel_keys(xyz, lo, size, dims, out):
    """Linear cell key per point (N,) int64 of the grid (origin lo (3,), cell ``size``)."""
    for i in nb.prange(len(xyz)):
        a = np.int64(np.floor((xyz[i, 0] - lo[0]) / size))
        b = np.int64(np.floor((xyz[i, 1] - lo[1]) / size))
        c = np.int64(np.floor((xyz[i, 2] - lo[2]) / size))
        a = min(max(a, 0), dims[0] - 1)  # the maximum point may round onto the far face
        b = min(max(b, 0), dims[1] - 1)
        c = min(max(c, 0), dims[2] - 1)
        out[i] = (a * dims[1] + b) * dims[2] + c


@nb.njit(parallel=True, cache=True)
def radix_argsort(keys, bits):
    """Stable argsort of non-negative int64 keys (N,) below 2**bits, 11 bits per pass
    (``np.argsort(keys, kind="stable")``, the same order). Each pass counts digits per
    chunk of the keys in parallel, gives every (digit, chunk) its slot range (digit
    first, chunks in order: stable), then scatters the chunks in parallel."""
    n = len(keys)
    T = max(1, min(64, n // 65536))  # chunks; small inputs in one
    idx = np.arange(n)
    ks = keys.copy()
    tidx = np.empty(n, np.int64)
    tks = np.empty(n, np.int64)
    shift = 0
    while shift < bits:
        hist = np.zeros((T, 2048), np.int64)
        for t in nb.prange(T):
            for i in range(t * n // T, (t + 1) * n // T):
                hist[t, (ks[i] >> shift) & 2047] += 1
        run = 0
        for d in range(2048):
            for t in range(T):
                c = hist[t, d]
                hist[t, d] = run
                run += c
        for t in nb.prange(T):
            for i in range(t * n // T, (t + 1) * n // T):
                d = (ks[i] >> shift) & 2047
                p = hist[t, d]
                tidx[p] = idx[i]
                tks[p] = ks[i]
                hist[t, d] = p + 1
        idx, tidx = tidx, idx
        ks, tks = tks, ks
        shift += 11
    return idx


@nb.njit(parallel=True, cache=True)
def group_sorted(keys, order, xyz, values):
    """Voxels of points sorted by key: -> (inverse (N,), counts (V,), centroids (V, 3),
    value sums (V,)).

    keys (N,) per point, order (N,) a stable argsort of them, xyz (N, 3), values (N,) a
    per-point scalar to sum per voxel (or empty: sums 0). The runs of equal keys are found
    in parallel, then each voxel's sums are taken by one iteration over its run: in
    increasing point index (the sort is stable), the order of a plain loop over the
    points, so centroids and sums are the same to the bit."""
    n = len(order)
    head = np.empty(n, np.bool_)
    for t in nb.prange(n):
        head[t] = t == 0 or keys[order[t]] != keys[order[t - 1]]
    nv = 0
    for t in range(n):
        if head[t]:
            nv += 1
    start = np.empty(nv + 1, np.int64)
    g = 0
    for t in range(n):
        if head[t]:
            start[g] = t
            g += 1
    start[nv] = n
    inv = np.empty(n, np.int64)
    counts = np.empty(nv, np.int64)
    cent = np.empty((nv, 3))
    sums = np.zeros(nv)
    has_values = len(values) == n and n > 0
    for g in nb.prange(nv):
        sx = 0.0
        sy = 0.0
        sz = 0.0
        sv = 0.0
        for t in range(start[g], start[g + 1]):
            i = order[t]
            inv[i] = g
            sx += xyz[i, 0]
            sy += xyz[i, 1]
            sz += xyz[i, 2]
            if has_values:
                sv += values[i]
        c = start[g + 1] - start[g]
        counts[g] = c
        cent[g, 0] = sx / c
        cent[g, 1] = sy / c
        cent[g, 2] = sz / c
        sums[g] = sv
    return inv, counts, cent, sums


@nb.njit(parallel=True, cache=True)
def grid_knn_mean(data, keys, start, end, key3, dims, h, k, origin, out):
    """Mean distance from each point to its k nearest other points, exact, on a grid.

    data (N, 3) sorted by cell (edge h, grid corner ``origin`` (3,)); cells: sorted keys
    (C,), point ranges start/end (C,), integer coords key3 (C, 3). A point's 27 surrounding
    cells hold every point within h of it, so the answer is exact when its k-th distance is
    <= h; otherwise the point gets NaN (the caller asks a KD-tree). Its own cell is searched
    first; a neighbour cell whose box lies farther than the k-th distance so far is skipped
    (it cannot hold a nearer point, so the result is the same)."""
    for c in nb.prange(len(keys)):
        cells = np.empty(27, np.int64)
        m = neighbour_cells(key3[c, 0], key3[c, 1], key3[c, 2], dims, keys, -1, cells)
        for b in range(m):  # own cell first
            if cells[b] == c:
                cells[b] = cells[0]
                cells[0] = c
                break
        best = np.empty(k + 1)
        for i in range(start[c], end[c]):
            px, py, pz = data[i, 0], data[i, 1], data[i, 2]
            best[:] = np.inf  # the k + 1 smallest squared distances, self included
            for b in range(m):
                pos = cells[b]
                if b > 0 and _box_d2(origin, key3[pos, 0], key3[pos, 1], key3[pos, 2], h, px, py, pz) > best[k]:
                    continue
                _scan_cell(data, start[pos], end[pos], px, py, pz, best, k)
            if best[k] > h * h:
                out[i] = np.nan
                continue
            out[i] = _mean_sqrt(best, k)


@nb.njit(cache=True)
def _box_d2(origin, i, j, k, h, px, py, pz):
    """Squared distance from (px, py, pz) to cell (i, j, k) (edge h, grid corner origin
    (3,)), its box grown by 1e-6 m against rounding in the cell index."""
    pad = 1e-6
    bx = origin[0] + i * h
    by = origin[1] + j * h
    bz = origin[2] + k * h
    ex = max(0.0, bx - pad - px, px - (bx + h + pad))
    ey = max(0.0, by - pad - py, py - (by + h + pad))
    ez = max(0.0, bz - pad - pz, pz - (bz + h + pad))
    return ex * ex + ey * ey + ez * ez


@nb.njit(cache=True)
def _scan_cell(data, j0, j1, px, py, pz, best, k):
    """Insert the squared distances from (px, py, pz) to data[j0:j1] into ``best`` (k + 1,),
    the k + 1 smallest so far in ascending order."""
    for j in range(j0, j1):
        dx = data[j, 0] - px
        dy = data[j, 1] - py
        dz = data[j, 2] - pz
        d2 = dx * dx + dy * dy + dz * dz
        if d2 < best[k]:
            q = k
            while q > 0 and best[q - 1] > d2:
                best[q] = best[q - 1]
                q -= 1
            best[q] = d2


@nb.njit(cache=True)
def _mean_sqrt(best, k):
    """Mean of sqrt(best[1..k]): the k nearest others' mean distance (best[0] is the point)."""
    s = 0.0
    for q in range(1, k + 1):
        s += np.sqrt(best[q])
    return s / k


@nb.njit(parallel=True, cache=True)
def grid_knn_mean_far(data, keys, start, end, key3, dims, h, k, origin, rows, max_ring, out):
    """``grid_knn_mean`` for the points rows (Q,) (positions in the cell-sorted data) it
    left NaN: cube shells of cells R = 1, 2, ... around the point's cell, until its k-th
    distance is <= R h (every point that near lies within R cells: exact) or the shells
    cover the grid; NaN stays where R would pass ``max_ring``. Writes out[rows]."""
    big = max(dims[0], max(dims[1], dims[2]))
    for t in nb.prange(len(rows)):
        i = rows[t]
        c = np.searchsorted(start, i, side="right") - 1  # the point's cell
        ci, cj, ck = key3[c, 0], key3[c, 1], key3[c, 2]
        px, py, pz = data[i, 0], data[i, 1], data[i, 2]
        best = np.full(k + 1, np.inf)
        _scan_cell(data, start[c], end[c], px, py, pz, best, k)
        out[i] = np.nan
        for r in range(1, max_ring + 1):
            for di in range(-r, r + 1):
                ii = ci + di
                if ii < 0 or ii >= dims[0]:
                    continue
                for dj in range(-r, r + 1):
                    jj = cj + dj
                    if jj < 0 or jj >= dims[1]:
                        continue
                    side = abs(di) == r or abs(dj) == r  # on the shell: the whole column
                    step = 1 if side else 2 * r
                    for dk in range(-r, r + 1, step):
                        kk = ck + dk
                        if kk < 0 or kk >= dims[2]:
                            continue
                        key = (ii * dims[1] + jj) * dims[2] + kk
                        pos = np.searchsorted(keys, key)
                        if pos >= len(keys) or keys[pos] != key:
                            continue
                        if _box_d2(origin, ii, jj, kk, h, px, py, pz) > best[k]:
                            continue
                        _scan_cell(data, start[pos], end[pos], px, py, pz, best, k)
            if best[k] <= (r * h) ** 2 or r >= big:
                out[i] = _mean_sqrt(best, k)
                break


@nb.njit(parallel=True, cache=True)
def nearest_axial(n, means, cos_min, out):
    """Per unit vector n[i] (N, 3): index of the mean (K, 3) with the largest |n . m|
    (the first on ties), or -1 when that is below cos_min -> out (N,) int32."""
    for i in nb.prange(len(n)):
        best, bc = -1, -1.0
        for k in range(len(means)):
            c = abs(n[i, 0] * means[k, 0] + n[i, 1] * means[k, 1] + n[i, 2] * means[k, 2])
            if c > bc:
                best, bc = k, c
        out[i] = best if bc >= cos_min else -1


@nb.njit(parallel=True, cache=True)
def bounds(xyz, chunks):
    """Per-axis minimum and maximum (3,) each of xyz (N, 3), N > 0; ``chunks`` pieces."""
    n = len(xyz)
    size = (n + chunks - 1) // chunks
    lo = np.full((chunks, 3), np.inf)
    hi = np.full((chunks, 3), -np.inf)
    for c in nb.prange(chunks):
        for i in range(c * size, min(n, (c + 1) * size)):
            for a in range(3):
                v = xyz[i, a]
                if v < lo[c, a]:
                    lo[c, a] = v
                if v > hi[c, a]:
                    hi[c, a] = v
    out_lo = np.empty(3)
    out_hi = np.empty(3)
    for a in range(3):
        out_lo[a] = lo[:, a].min()
        out_hi[a] = hi[:, a].max()
    return out_lo, out_hi


@nb.njit(parallel=True, cache=True)
def keep_by_voxel(xyz, inv, keep_voxel, chunks, values):
    """Rows of xyz (N, 3) whose voxel inv[i] is kept (keep_voxel (V,) bool), in order ->
    ((M, 3), the same as xyz[keep_voxel[inv]]; values (N,) alike, or empty if values is
    empty); ``chunks`` parallel pieces."""
    n = len(xyz)
    size = (n + chunks - 1) // chunks
    counts = np.zeros(chunks + 1, np.int64)
    for c in nb.prange(chunks):
        s = 0
        for i in range(c * size, min(n, (c + 1) * size)):
            if keep_voxel[inv[i]]:
                s += 1
        counts[c + 1] = s
    for c in range(chunks):
        counts[c + 1] += counts[c]
    out = np.empty((counts[chunks], 3))
    has_values = len(values) == n and n > 0
    out_values = np.empty(counts[chunks] if has_values else 0, values.dtype)
    for c in nb.prange(chunks):
        t = counts[c]
        for i in range(c * size, min(n, (c + 1) * size)):
            if keep_voxel[inv[i]]:
                out[t, 0] = xyz[i, 0]
                out[t, 1] = xyz[i, 1]
                out[t, 2] = xyz[i, 2]
                if has_values:
                    out_values[t] = values[i]
                t += 1
    return out, out_values


@nb.njit(cache=True)
def plane_hypothesis_counts(p, n, hyp, ev, inlier, cos_min, out):
    """Per hypothesis j (a point p[hyp[j]] (N, 3) and its unit normal n[hyp[j]]): how many
    of the points p[ev] lie within ``inlier`` of its plane with normals within acos(cos_min)
    of it -> out (H,) int64. Serial: it runs in the forked joint-plane workers."""
    for j in range(len(hyp)):
        a = hyp[j]
        n0, n1, n2 = n[a, 0], n[a, 1], n[a, 2]
        off = n0 * p[a, 0] + n1 * p[a, 1] + n2 * p[a, 2]
        c = 0
        for e in ev:
            if (abs(n0 * p[e, 0] + n1 * p[e, 1] + n2 * p[e, 2] - off) <= inlier
                    and abs(n0 * n[e, 0] + n1 * n[e, 1] + n2 * n[e, 2]) >= cos_min):
                c += 1
        out[j] = c


@nb.njit(cache=True)
def plane_inlier_mask(p, n, c, m, inlier, cos_min, out):
    """out[i] (N,) bool: point p[i] (N, 3) within ``inlier`` of the plane through c (3,)
    with unit normal m (3,), and its normal n[i] within acos(cos_min) of m. Serial."""
    for i in range(len(p)):
        out[i] = (abs((p[i, 0] - c[0]) * m[0] + (p[i, 1] - c[1]) * m[1] + (p[i, 2] - c[2]) * m[2]) <= inlier
                  and abs(n[i, 0] * m[0] + n[i, 1] * m[1] + n[i, 2] * m[2]) >= cos_min)


@nb.njit(cache=True)
def plane_moments(p):
    """Centroid (3,) and biased covariance (3, 3) of points p (M, 3), M > 0. Serial."""
    m = len(p)
    c = np.zeros(3)
    for i in range(m):
        for a in range(3):
            c[a] += p[i, a]
    c /= m
    cov = np.zeros((3, 3))
    for i in range(m):
        d0, d1, d2 = p[i, 0] - c[0], p[i, 1] - c[1], p[i, 2] - c[2]
        cov[0, 0] += d0 * d0
        cov[0, 1] += d0 * d1
        cov[0, 2] += d0 * d2
        cov[1, 1] += d1 * d1
        cov[1, 2] += d1 * d2
        cov[2, 2] += d2 * d2
    cov[1, 0], cov[2, 0], cov[2, 1] = cov[0, 1], cov[0, 2], cov[1, 2]
    return c, cov / m


@nb.njit(cache=True)
def plane_fit(p):
    """Least-squares plane of points p (M, 3), M > 0: centroid (3,), unit normal (3,) (the
    covariance's least eigenvector, upward) and rms residual (m). Serial."""
    c, cov = plane_moments(p)
    w, v = np.linalg.eigh(cov)
    n = v[:, 0].copy()
    if n[2] < 0.0:
        n = -n
    return c, n, np.sqrt(max(w[0], 0.0))
