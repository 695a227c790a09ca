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


@nb.njit(cache=True)
def grid_union(data, order, keys, start, end, key3, dims, r2):
    """Union-find over points closer than sqrt(r2): data (N, 3) sorted by cell, cells of
    edge r with sorted keys (C,), point ranges start/end (C,), integer coords key3 (C, 3).
    Returns labels (N,) in the original order (``order`` maps sorted -> original), numbered
    0.. by the lowest original index of each component."""
    n = len(data)
    parent = np.arange(n)
    nc = len(keys)
    for c in range(nc):
        ci, cj, ck = key3[c, 0], key3[c, 1], key3[c, 2]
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
                    if key < keys[c]:
                        continue  # each pair of cells once (and a cell with itself)
                    pos = np.searchsorted(keys, key)
                    if pos >= nc or keys[pos] != key:
                        continue
                    same = pos == c
                    for a in range(start[c], end[c]):
                        ax, ay, az = data[a, 0], data[a, 1], data[a, 2]
                        b0 = a + 1 if same else start[pos]
                        for b in range(b0, end[pos]):
                            dx = data[b, 0] - ax
                            dy = data[b, 1] - ay
                            dz = data[b, 2] - az
                            if dx * dx + dy * dy + dz * dz <= r2:
                                ra = _root(parent, a)
                                rb = _root(parent, b)
                                if ra != rb:
                                    parent[max(ra, rb)] = min(ra, rb)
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
