"""numba kernels for the bolt stage. Which full-resolution points lie in wanted grid
cells: the wanted cells are marked in a dense table (each centre's block, no (C * block, 3)
key temporaries), then one pass over the (tens of millions of) points looks each point's
cell up (the plain numpy path is ``compute.bolts.roi.near_cells_mask_reference``); the
prefilter's segment counts, line split and ball moments; the network's kNN selection
(``dgcnn.knn_reference`` is the plain one); the cylinder fits' Levenberg-Marquardt
(scipy's ``least_squares`` in ``geometry._fit_axis`` is the plain one)."""
import numba as nb
import numpy as np


@nb.njit(parallel=True, cache=True)
def cells_in_table(xyz, lo, cell, pad, dims, table):
    """Mask (M,): the point's cell key (floor((xyz - lo) / cell) + pad, linearised over
    dims) is set in ``table`` (bool, prod(dims)). Points in parallel."""
    out = np.zeros(xyz.shape[0], dtype=np.bool_)
    for i in nb.prange(xyz.shape[0]):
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
def _cells_in_box(c0, c1, c2, reach, lo, cell, dims, keys):
    """Positions (M,) among the sorted occupied cell ``keys`` of the cells (edge ``cell``,
    grid corner ``lo``, ``dims`` per axis) that meet the cube of half-width ``reach``
    about (c0, c1, c2), in (a, b, e) order."""
    a0 = max(int(np.floor((c0 - reach - lo[0]) / cell)), 0)
    a1 = min(int(np.floor((c0 + reach - lo[0]) / cell)), dims[0] - 1)
    b0 = max(int(np.floor((c1 - reach - lo[1]) / cell)), 0)
    b1 = min(int(np.floor((c1 + reach - lo[1]) / cell)), dims[1] - 1)
    e0 = max(int(np.floor((c2 - reach - lo[2]) / cell)), 0)
    e1 = min(int(np.floor((c2 + reach - lo[2]) / cell)), dims[2] - 1)
    out = np.empty(max(a1 - a0 + 1, 0) * max(b1 - b0 + 1, 0) * max(e1 - e0 + 1, 0), np.int64)
    m = 0
    for a in range(a0, a1 + 1):
        for b in range(b0, b1 + 1):
            for e in range(e0, e1 + 1):
                key = (a * dims[1] + b) * dims[2] + e
                j = np.searchsorted(keys, key)
                if j < keys.shape[0] and keys[j] == key:
                    out[m] = j
                    m += 1
    return out[:m]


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
        for j in _cells_in_box(c0, c1, c2, R, lo, cell, dims, keys):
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


@nb.njit(cache=True)
def _line_hypothesis(k, m):
    """The k-th pair (i, j) of positions among m remaining points (fixed, no RNG; shared
    with ``prefilter.split_lines_reference``)."""
    return (k * 7919 + 13) % m, (k * 104729 + 7 + m // 2) % m


@nb.njit(cache=True, inline="always")
def _near_line(pts, left, m, c0, c1, c2, d0, d1, d2, tol2, inl, ts):
    """Mark in inl[:m] the points pts[left[:m]] within sqrt(tol2) of the line through
    (c0, c1, c2) along unit (d0, d1, d2), their positions along it in ts[:m]; -> count."""
    cnt = 0
    for q in range(m):
        r = left[q]
        v0, v1, v2 = pts[r, 0] - c0, pts[r, 1] - c1, pts[r, 2] - c2
        t = v0 * d0 + v1 * d1 + v2 * d2
        inl[q] = v0 * v0 + v1 * v1 + v2 * v2 - t * t <= tol2
        ts[q] = t
        cnt += inl[q]
    return cnt


@nb.njit(cache=True)
def split_lines(pts, start, end, tol, min_pts, link, max_lines, hypotheses, labels):
    """``prefilter.split_lines_reference`` for all pieces at once: pts (K, 3) grouped by
    piece (rows start[p]:end[p]); labels (K,) int64 filled with the segment id (0.., in
    order of discovery) or -1. Returns the number of segments."""
    tol2 = tol * tol
    nseg = 0
    for p in range(start.shape[0]):
        s0, e0 = start[p], end[p]
        left = np.arange(s0, e0)
        m = e0 - s0
        inl = np.zeros(m, np.bool_)
        ts = np.empty(m)
        for _ in range(max_lines):
            if m < min_pts:
                break
            best, bi, bd0, bd1, bd2 = -1, -1, 0.0, 0.0, 0.0
            for k in range(hypotheses):
                a, b = _line_hypothesis(k, m)
                i, j = left[a], left[b]
                d0, d1, d2 = pts[j, 0] - pts[i, 0], pts[j, 1] - pts[i, 1], pts[j, 2] - pts[i, 2]
                L = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
                if L <= 0.01:
                    continue
                d0, d1, d2 = d0 / L, d1 / L, d2 / L
                cnt = _near_line(pts, left, m, pts[i, 0], pts[i, 1], pts[i, 2], d0, d1, d2, tol2, inl, ts)
                if cnt > best:
                    best, bi, bd0, bd1, bd2 = cnt, i, d0, d1, d2
            if best < min_pts:
                break
            # refit: centroid and principal direction of the hypothesis' inliers
            _near_line(pts, left, m, pts[bi, 0], pts[bi, 1], pts[bi, 2], bd0, bd1, bd2, tol2, inl, ts)
            sel = left[inl[:m]]
            c = np.zeros(3)
            for r in sel:
                c += pts[r]
            c /= sel.shape[0]
            cov = np.zeros((3, 3))
            for r in sel:
                v = pts[r] - c
                cov += np.outer(v, v)
            _, vec = np.linalg.eigh(cov)
            u = vec[:, 2].copy()
            _near_line(pts, left, m, c[0], c[1], c[2], u[0], u[1], u[2], tol2, inl, ts)
            pos = np.flatnonzero(inl[:m])
            o = pos[np.argsort(ts[pos], kind="mergesort")]
            g0 = 0
            for g in range(1, o.shape[0] + 1):
                if g == o.shape[0] or ts[o[g]] - ts[o[g - 1]] > link:
                    if g - g0 >= min_pts:
                        for q in o[g0:g]:
                            labels[left[q]] = nseg
                        nseg += 1
                    g0 = g
            left = left[~inl[:m]]
            m = left.shape[0]
    return nseg


@nb.njit(parallel=True, cache=True)
def ball_moments(pts, keys, start, end, lo, cell, dims, centre, radius, count, mean, cov):
    """Per centre i (C, 3), the points of pts (cell-sorted as in ``segment_counts``) within
    ``radius``: count (C,), mean (C, 3) and covariance sums (C, 3, 3) about that mean
    (two passes, so no cancellation in the local frame). Centres in parallel, each
    summed in the same order as one after another."""
    r2 = radius * radius
    for i in nb.prange(centre.shape[0]):
        c0, c1, c2 = centre[i, 0], centre[i, 1], centre[i, 2]
        cells = _cells_in_box(c0, c1, c2, radius, lo, cell, dims, keys)
        for rnd in range(2):
            for j in cells:
                for p in range(start[j], end[j]):
                    q0, q1, q2 = pts[p, 0] - c0, pts[p, 1] - c1, pts[p, 2] - c2
                    if q0 * q0 + q1 * q1 + q2 * q2 > r2:
                        continue
                    if rnd == 0:
                        count[i] += 1
                        mean[i, 0] += pts[p, 0]
                        mean[i, 1] += pts[p, 1]
                        mean[i, 2] += pts[p, 2]
                    else:
                        d0, d1, d2 = pts[p, 0] - mean[i, 0], pts[p, 1] - mean[i, 1], pts[p, 2] - mean[i, 2]
                        cov[i, 0, 0] += d0 * d0
                        cov[i, 0, 1] += d0 * d1
                        cov[i, 0, 2] += d0 * d2
                        cov[i, 1, 1] += d1 * d1
                        cov[i, 1, 2] += d1 * d2
                        cov[i, 2, 2] += d2 * d2
            if rnd == 0 and count[i] > 0:
                mean[i, 0] /= count[i]
                mean[i, 1] /= count[i]
                mean[i, 2] /= count[i]
        cov[i, 1, 0] = cov[i, 0, 1]
        cov[i, 2, 0] = cov[i, 0, 2]
        cov[i, 2, 1] = cov[i, 1, 2]


@nb.njit(parallel=True, cache=True)
def knn_rows(d, k, out):
    """Column indices of the k smallest values of each row of d (R, N), ascending ->
    out (R, k) int64 (the ``torch.topk(k, largest=False)`` of ``dgcnn.knn_reference``;
    ties may be chosen differently). One insertion pass per row, no sort of the row."""
    for r in nb.prange(d.shape[0]):
        best = np.empty(k, dtype=d.dtype)
        row = d[r]
        m = 0  # entries in best / out[r], kept ascending
        for j in range(row.shape[0]):
            v = row[j]
            if m == k and v >= best[k - 1]:
                continue
            p = m if m < k else k - 1  # slot to fill, then shift it down into place
            while p > 0 and best[p - 1] > v:
                best[p] = best[p - 1]
                out[r, p] = out[r, p - 1]
                p -= 1
            best[p] = v
            out[r, p] = j
            if m < k:
                m += 1


@nb.njit(cache=True)
def cylinder_residuals(pts, x, c0, d0, u, v, radius, free_radius, r, J):
    """Residuals r (P,) = distance of each point of pts (P, 3) to the axis - the radius,
    and their derivatives J (P, 4 or 5) by the parameters x: the axis direction
    d = unit(d0 + x0 u + x1 v), its point c = c0 + x2 u + x3 v (u, v span the plane normal
    to d0), and with ``free_radius`` the radius x4 (else ``radius``).

    With q = p - c, the foot offset e = q - (q.d) d and n = e / |e|: moving c by dc
    changes the distance by -n.dc; turning d by dd changes it by -(q.d) n.dd, where
    dd/dx0 = (u - d (d.u)) / |w| (likewise v) for w = d0 + x0 u + x1 v."""
    w = d0 + x[0] * u + x[1] * v
    s = np.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    if s == 0.0:
        s = 1.0
    d = w / s
    c = c0 + x[2] * u + x[3] * v
    du = d[0] * u[0] + d[1] * u[1] + d[2] * u[2]
    dv = d[0] * v[0] + d[1] * v[1] + d[2] * v[2]
    ddu = (u - d * du) / s
    ddv = (v - d * dv) / s
    rad = x[4] if free_radius else radius
    for i in range(pts.shape[0]):
        q0, q1, q2 = pts[i, 0] - c[0], pts[i, 1] - c[1], pts[i, 2] - c[2]
        t = q0 * d[0] + q1 * d[1] + q2 * d[2]
        e0, e1, e2 = q0 - t * d[0], q1 - t * d[1], q2 - t * d[2]
        dist = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
        m = max(dist, 1e-12)
        n0, n1, n2 = e0 / m, e1 / m, e2 / m
        r[i] = dist - rad
        J[i, 0] = -t * (n0 * ddu[0] + n1 * ddu[1] + n2 * ddu[2])
        J[i, 1] = -t * (n0 * ddv[0] + n1 * ddv[1] + n2 * ddv[2])
        J[i, 2] = -(n0 * u[0] + n1 * u[1] + n2 * u[2])
        J[i, 3] = -(n0 * v[0] + n1 * v[1] + n2 * v[2])
        if free_radius:
            J[i, 4] = -1.0


@nb.njit(cache=True)
def _soft_l1_cost(r, f):
    acc = 0.0
    for i in range(r.shape[0]):
        z = r[i] / f
        acc += np.sqrt(1.0 + z * z) - 1.0
    return f * f * acc


@nb.njit(cache=True)
def _solve_small(M, b):
    """x with M x = b for a small dense M (K, K) (Gaussian elimination, partial pivoting);
    ok False when M is singular."""
    K = b.shape[0]
    A = M.copy()
    y = b.copy()
    for col in range(K):
        p = col
        for row in range(col + 1, K):
            if abs(A[row, col]) > abs(A[p, col]):
                p = row
        if A[p, col] == 0.0 or not np.isfinite(A[p, col]):
            return y, False
        if p != col:
            for k in range(K):
                A[col, k], A[p, k] = A[p, k], A[col, k]
            y[col], y[p] = y[p], y[col]
        for row in range(col + 1, K):
            f = A[row, col] / A[col, col]
            for k in range(col, K):
                A[row, k] -= f * A[col, k]
            y[row] -= f * y[col]
    for col in range(K - 1, -1, -1):
        acc = y[col]
        for k in range(col + 1, K):
            acc -= A[col, k] * y[k]
        y[col] = acc / A[col, col]
    return y, True


@nb.njit(cache=True)
def cylinder_lm(pts, c0, d0, u, v, radius, free_radius, x0, f_scale, max_iter, tol):
    """Soft-L1 least squares of ``cylinder_residuals`` by Levenberg-Marquardt on
    iteratively reweighted residuals: each step solves (J'WJ + lam diag) dx = -J'Wr with
    W = 1 / sqrt(1 + (r / f)^2), taken only when the cost falls (lam x10 until it does,
    x0.3 after) -> (x (K,), cost as scipy's soft_l1: f^2 sum(sqrt(1 + (r/f)^2) - 1))."""
    P, K = pts.shape[0], x0.shape[0]
    x = x0.copy()
    r, J = np.empty(P), np.empty((P, K))
    rn, Jn = np.empty(P), np.empty((P, K))
    cylinder_residuals(pts, x, c0, d0, u, v, radius, free_radius, r, J)
    cost = _soft_l1_cost(r, f_scale)
    lam = 1e-3
    A = np.empty((K, K))
    g = np.empty(K)
    xn, dx, cn = x.copy(), np.zeros(K), cost
    for _ in range(max_iter):
        A[:] = 0.0
        g[:] = 0.0
        for i in range(P):
            z = r[i] / f_scale
            w = 1.0 / np.sqrt(1.0 + z * z)
            for a in range(K):
                ja = J[i, a] * w
                g[a] += ja * r[i]
                for b in range(K):
                    A[a, b] += ja * J[i, b]
        dA = np.empty(K)
        for a in range(K):
            dA[a] = A[a, a] if A[a, a] > 0 else 1e-12
        while True:
            M = A.copy()
            for a in range(K):
                M[a, a] += lam * dA[a]
            dx, ok = _solve_small(M, -g)
            if ok:
                xn = x + dx
                cylinder_residuals(pts, xn, c0, d0, u, v, radius, free_radius, rn, Jn)
                cn = _soft_l1_cost(rn, f_scale)
                if cn <= cost:
                    break
            lam *= 10.0
            if lam > 1e12:
                return x, cost
        done = (np.sqrt(np.sum(dx * dx)) <= tol * (np.sqrt(np.sum(x * x)) + tol)
                or cost - cn <= 1e-15 + 1e-12 * cost)
        x = xn
        r, rn = rn, r
        J, Jn = Jn, J
        cost = cn
        lam = max(lam * 0.3, 1e-9)
        if done:
            break
    return x, cost


@nb.njit(parallel=True, cache=True)
def protrudes(pts, keys, start, end, lo, cell, dims, query, normal, reach, ann_in, ann_out, min_height,
              max_depth, max_above, min_ann, ring_in, ring_out, ring_height, out):
    """``protrusion.protrudes_reference`` over points bucketed in grid cells (pts in cell
    order as in ``segment_counts``): out[k] (Q,) for query point query[k] (a row of pts)
    with unit surface normal normal[k] (Q, 3). Two passes, each stopping as soon as the
    answer is known: the ring (cells within the ring's reach; one point there, and the
    answer is no), then the annulus (cells within ``reach``; no, once more points lie above
    than ``max_above`` of every point left could outweigh). Queries in parallel."""
    ai2, ao2, ri2, ro2 = ann_in * ann_in, ann_out * ann_out, ring_in * ring_in, ring_out * ring_out
    ring_reach = np.sqrt(ring_out * ring_out + ring_height * ring_height)
    for k in nb.prange(query.shape[0]):
        i = query[k]
        c0, c1, c2 = pts[i, 0], pts[i, 1], pts[i, 2]
        n0, n1, n2 = normal[k, 0], normal[k, 1], normal[k, 2]
        clear = True
        for j in _cells_in_box(c0, c1, c2, ring_reach, lo, cell, dims, keys):
            for p in range(start[j], end[j]):
                q0, q1, q2 = pts[p, 0] - c0, pts[p, 1] - c1, pts[p, 2] - c2
                h = q0 * n0 + q1 * n1 + q2 * n2
                lat2 = q0 * q0 + q1 * q1 + q2 * q2 - h * h
                if ri2 < lat2 < ro2 and abs(h) < ring_height:
                    clear = False
                    break
            if not clear:
                break
        if not clear:
            out[k] = False
            continue
        cells = _cells_in_box(c0, c1, c2, reach, lo, cell, dims, keys)
        left = 0  # points in the cells not visited yet: at most that many more annulus points
        for j in cells:
            left += end[j] - start[j]
        a = 0
        u = 0
        for j in cells:
            left -= end[j] - start[j]
            for p in range(start[j], end[j]):
                q0, q1, q2 = pts[p, 0] - c0, pts[p, 1] - c1, pts[p, 2] - c2
                h = q0 * n0 + q1 * n1 + q2 * n2
                lat2 = q0 * q0 + q1 * q1 + q2 * q2 - h * h
                if lat2 < ai2 or lat2 > ao2 or abs(h) > max_depth:
                    continue
                a += 1
                if h > -min_height:
                    u += 1
            if u > max_above * (a + left):
                clear = False
                break
        out[k] = clear and a >= min_ann and u <= max_above * a
