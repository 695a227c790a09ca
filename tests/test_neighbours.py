"""Fast paths against their plain references: radius components, boundary loops."""
import numpy as np
import pytest

from compute.neighbours import radius_components, radius_components_reference


@pytest.mark.parametrize("seed,n,link", [(0, 2000, 0.05), (1, 500, 0.2), (2, 3000, 0.02)])
def test_radius_components_match_reference(seed, n, link):
    rng = np.random.default_rng(seed)
    # clumps and strands at mine-grid-like offsets, plus exact-distance pairs on the boundary
    c = rng.uniform(0, 2, (8, 3))
    p = c[rng.integers(0, 8, n)] + rng.normal(0, 0.08, (n, 3)) + [402310.0, 7005120.0, -1240.0]
    p = p - np.floor(p.min(0))
    p[:10] = np.array([[0.0, 0.0, 0.0]]) + np.arange(10)[:, None] * [link, 0.0, 0.0]  # a chain at exactly link
    a, b = radius_components_reference(p, link), radius_components(p, link)
    assert a.max() > 0 and (a == b).all()


def test_radius_components_match_reference_on_dense_surfaces():
    """Scanned-surface density (many points per cell: the one-link shortcut between cells
    of one component), with gaps a little wider and a little narrower than the link."""
    rng = np.random.default_rng(3)
    pts = []
    for k, gap in enumerate([0.07, 0.05, 0.061, 0.2]):
        u, v = rng.uniform(0, 0.6, (2, 4000))
        face = np.c_[u, v, 0.002 * rng.normal(size=4000)] + [k * 2.0, 0, 0]
        pts += [face, face + [0.6 + gap, 0, 0]]
    p = np.concatenate(pts)
    a, b = radius_components_reference(p, 0.06), radius_components(p, 0.06)
    assert len(np.unique(a)) >= 5 and (a == b).all()


def test_radius_components_edge_cases():
    assert len(radius_components(np.zeros((0, 3)), 0.1)) == 0
    assert (radius_components(np.zeros((5, 3)), 0.1) == 0).all()  # coincident points
    far = np.array([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0]])
    assert radius_components(far, 0.5).tolist() == [0, 1, 2]


def test_boundary_loop_matches_reference():
    from scipy.spatial import Delaunay

    from compute.joints import _longest_boundary_loop, _longest_boundary_loop_reference

    rng = np.random.default_rng(3)
    uv = rng.uniform(0, 1, (1500, 2))
    uv = uv[(np.linalg.norm(uv - 0.5, axis=1) > 0.2) | (uv[:, 0] > 0.6)]  # a notch and a hole
    tri = Delaunay(uv).simplices
    a, b, c = uv[tri[:, 0]], uv[tri[:, 1]], uv[tri[:, 2]]
    le = np.max([np.linalg.norm(a - b, axis=1), np.linalg.norm(b - c, axis=1), np.linalg.norm(c - a, axis=1)], axis=0)
    kept = tri[le < 0.06]
    fast, ref = _longest_boundary_loop(kept), _longest_boundary_loop_reference(kept)
    assert len(ref) > 50 and fast.tolist() == ref.tolist()


def test_grid_dims_parallel_bounds_equal_numpy():
    from compute.neighbours import grid_dims

    rng = np.random.default_rng(3)
    xyz = rng.normal(size=(100_003, 3)) * [30.0, 5.0, 2.0] + [402310.0, 7005120.0, -1240.0]
    for cell in (0.02, 0.37):
        lo_a, dims_a = grid_dims(xyz, cell)
        lo_b, dims_b = grid_dims(xyz, cell, parallel=True)
        assert np.array_equal(lo_a, lo_b) and np.array_equal(dims_a, dims_b)
    one = xyz[:1].copy()
    assert np.array_equal(grid_dims(one, 0.1, parallel=True)[0], one[0])


def test_cell_order_parallel_equals_the_plain_stable_argsort():
    """The numba keys + chunked parallel radix argsort give the keys and the stable order of
    the plain numpy path: empty, tiny, one chunk and many chunks, many equal keys."""
    from compute.geom_kernel import radix_argsort
    from compute.neighbours import cell_order, grid_dims

    g = np.random.default_rng(4)
    for n in (1, 7, 5000, 300_000):
        xyz = g.uniform(0, 3.0, (n, 3))
        lo, dims = grid_dims(xyz, 0.1)
        k1, o1 = cell_order(xyz, 0.1, lo, dims, parallel=True)
        k2, o2 = cell_order(xyz, 0.1, lo, dims, parallel=False)
        assert np.array_equal(k1, k2) and np.array_equal(o1, o2)
    for n, hi in ((0, 4), (200_000, 3), (1_000_003, 2**40)):
        k = g.integers(0, hi, n).astype(np.int64)
        assert np.array_equal(radix_argsort(k, max(1, int(np.ceil(np.log2(hi))))), np.argsort(k, kind="stable"))
