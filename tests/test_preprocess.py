"""Preprocessing: voxel grid, outlier removal, spacing (kNN vs Delaunay), radius, floor."""
import numpy as np
import pytest

from compute.preprocess import (cloth_floor, knn_mean_distance, knn_mean_distance_reference,
                                point_spacing, statistical_outliers, support_radius, voxel_grid,
                                voxel_grid_reference, wall_foot)


def _surface(n=20000, seed=0):
    rng = np.random.default_rng(seed)
    u, v = rng.uniform(0, 2, n), rng.uniform(0, 2, n)
    # an oblique, gently curved surface (no axis-aligned lattice)
    return np.c_[u, v, 0.3 * u + 0.2 * v + 0.05 * np.sin(3 * u) + 0.002 * rng.standard_normal(n)]


def test_voxel_grid_centroids_and_inverse():
    xyz = np.array([[0.001, 0.001, 0.001], [0.009, 0.009, 0.009], [0.031, 0.0, 0.0]])
    cent, inv, cnt = voxel_grid(xyz, 0.02)
    assert len(cent) == 2 and sorted(cnt.tolist()) == [1, 2]
    assert inv[0] == inv[1] != inv[2]
    np.testing.assert_allclose(cent[inv[0]], [0.005, 0.005, 0.005])


def test_voxel_grid_fast_path_equals_reference():
    rng = np.random.default_rng(7)
    xyz = np.concatenate([_surface(30000), rng.uniform(0, 2, (500, 3))])
    xyz[:5] = xyz[5:10]  # duplicates
    for size in (0.02, 0.0731):
        for a, b in zip(voxel_grid(xyz, size), voxel_grid_reference(xyz, size)):
            assert a.shape == b.shape and (a == b).all()


@pytest.mark.parametrize("cell", [None, 0.01, 0.05])
def test_grid_knn_distance_equals_kd_tree(cell):
    """Exact at any search cell: points whose k-th neighbour is beyond it fall back."""
    rng = np.random.default_rng(8)
    xyz = np.concatenate([_surface(20000), rng.uniform([0, 0, -1], [2, 2, 2], (300, 3))])
    xyz[:3] = xyz[3:6]  # duplicates give zero distances
    a, b = knn_mean_distance(xyz, 6, cell), knn_mean_distance_reference(xyz, 6)
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_voxel_grid_mean_equals_voxel_mean(dtype):
    from compute.preprocess import voxel_grid_mean, voxel_mean

    rng = np.random.default_rng(6)
    xyz = _surface(20000)
    values = rng.random(len(xyz)).astype(dtype) * 1000
    cent, inv, cnt, mean = voxel_grid_mean(xyz, 0.02, values)
    ref = voxel_grid_reference(xyz, 0.02)
    assert all(np.array_equal(a, b) for a, b in zip((cent, inv, cnt), ref))
    assert mean.dtype == np.float32 and np.array_equal(mean, voxel_mean(values, inv, cnt))
    assert voxel_grid_mean(xyz, 0.02, None)[3] is None
    e = voxel_grid_mean(np.zeros((0, 3)), 0.02, np.zeros(0, dtype))
    assert e[0].shape == (0, 3) and e[3].shape == (0,)


def test_keep_by_voxel_equals_boolean_indexing():
    from compute.geom_kernel import keep_by_voxel

    rng = np.random.default_rng(9)
    xyz = _surface(5000)
    _, inv, cnt = voxel_grid(xyz, 0.05)
    keep = rng.random(len(cnt)) > 0.3
    values = rng.random(len(xyz)).astype(np.float32)
    for chunks in (1, 7, 64):
        out, none = keep_by_voxel(xyz, inv, keep, chunks, np.zeros(0, np.float32))
        assert (out == xyz[keep[inv]]).all() and none.shape == (0,)
        out, kept = keep_by_voxel(xyz, inv, keep, chunks, values)
        assert (out == xyz[keep[inv]]).all() and (kept == values[keep[inv]]).all()


def test_outliers_removed_surface_kept():
    rng = np.random.default_rng(1)
    surf = _surface()
    junk = rng.uniform([0, 0, -0.5], [2, 2, 1.5], (300, 3))
    junk = junk[np.abs(junk[:, 2] - (0.3 * junk[:, 0] + 0.2 * junk[:, 1])) > 0.2]
    keep = statistical_outliers(np.concatenate([surf, junk]), k=6, std_ratio=1.0)
    assert keep[len(surf):].mean() < 0.05
    assert keep[:len(surf)].mean() > 0.85


def test_outlier_stage_keeps_the_dropped_points_apart():
    """The stage's clean cloud and its dropped points (for the bolt prefilter) split the
    raw cloud: together every raw point once, the junk mostly among the dropped."""
    from pathlib import Path

    from compute.config import OutlierConfig
    from compute.pipeline import Context
    from compute.preprocess import outlier_stage

    rng = np.random.default_rng(1)
    surf = _surface()
    junk = rng.uniform([0, 0, -0.5], [2, 2, 1.5], (300, 3))
    junk = junk[np.abs(junk[:, 2] - (0.3 * junk[:, 0] + 0.2 * junk[:, 1])) > 0.2]
    raw = np.concatenate([surf, junk])
    ctx = Context(scan_path=Path("x.ply"), out_dir=None, progress=lambda *a: None, cancel=lambda: False)
    ctx.raw_xyz = raw
    outlier_stage(ctx, OutlierConfig())
    assert len(ctx.clean_xyz) + len(ctx.outlier_xyz) == len(raw)
    both = np.concatenate([ctx.clean_xyz, ctx.outlier_xyz])
    assert np.array_equal(np.unique(both, axis=0), np.unique(raw, axis=0))
    is_junk = {tuple(p) for p in junk}
    assert np.mean([tuple(p) in is_junk for p in ctx.outlier_xyz]) > 0.3
    assert sum(tuple(p) in is_junk for p in ctx.outlier_xyz) > 0.9 * len(junk)


def test_spacing_knn_agrees_with_delaunay():
    cent, _, _ = voxel_grid(_surface(40000), 0.02)
    knn = point_spacing(cent, method="knn")
    dl = point_spacing(cent, method="delaunay")
    assert abs(knn - dl) / dl < 0.05
    sub = point_spacing(cent, sample=2000, method="knn")
    assert abs(sub - dl) / dl < 0.05


@pytest.mark.parametrize("share", [0.9, 0.3, 0.02])
def test_spacing_of_a_subset_from_the_larger_clouds_tree_is_exact(share):
    # the spacing stage reuses the floor stage's tree (built before the floor was taken
    # out): same sample, same nearest-neighbour distances as a tree over the subset; at
    # 2 % kept most neighbours are dropped points (the fallback tree answers those)
    from compute.preprocess import spacing_tree

    rng = np.random.default_rng(3)
    cloud = np.concatenate([_surface(30000), _surface(200)])  # 200 points twice: duplicates
    cloud = np.concatenate([cloud, cloud[-200:]])
    keep = rng.random(len(cloud)) < share
    keep[-400:] = rng.random(400) < 0.5  # some duplicate pairs kept whole, some split
    sub = cloud[keep]
    tree = spacing_tree(cloud)
    for n in (len(sub), 500):
        want = point_spacing(sub, sample=n)
        assert point_spacing(sub, sample=n, tree=tree, keep=keep) == want
    assert point_spacing(sub, sample=800, tree=spacing_tree(sub)) == point_spacing(sub, sample=800)


def test_support_radius_paper_value_and_guard():
    assert support_radius(0.012) == pytest.approx(0.012 * (5 - 16 * 0.012))
    assert support_radius(0.012) == pytest.approx(0.0577, abs=1e-4)
    rs = [support_radius(ps) for ps in np.linspace(0.005, 0.4, 60)]
    assert all(b >= a - 1e-12 for a, b in zip(rs, rs[1:]))  # monotone where Eq. 1 falls off
    assert support_radius(0.3) > 2.5 * 0.3 - 1e-9 or support_radius(0.3) == 0.5
    assert support_radius(0.001) == 0.03  # clamped to the minimum


def test_cloth_floor_separates_floor_from_back():
    rng = np.random.default_rng(2)
    n = 30000
    x, y = rng.uniform(0, 10, n), rng.uniform(0, 4, n)
    floor = np.c_[x, y, 0.02 * x + 0.05 * rng.standard_normal(n)]  # grade and ruts-like noise
    t = rng.uniform(0, np.pi, n)
    back = np.c_[rng.uniform(0, 10, n), 2 + 2 * np.cos(t), 1.5 + 2.5 * np.sin(t)]
    xyz = np.concatenate([floor, back])
    m = cloth_floor(xyz, resolution=0.5, iterations=300, threshold=0.3)
    assert m[:n].mean() > 0.95
    lowwall = back[:, 2] < 0.3 + 0.2
    assert m[n:][~lowwall].mean() < 0.01


def test_wall_foot_gives_back_the_lowest_half_metre_of_the_walls():
    """CSF's 0.5 m threshold takes the foot of both walls with the floor; wall_foot gives
    the steep wall points back and keeps the floor, its ruts and a muck pile as floor."""
    rng = np.random.default_rng(5)
    n = 60000
    x, y = rng.uniform(0, 10, n), rng.uniform(0.0, 4.0, n)
    pile = np.clip(0.4 * (1 - ((x - 7) ** 2 + (y - 1.2) ** 2) / 1.0), 0, None)
    z0 = lambda x, y: 0.02 * x + 0.01 * y  # noqa: E731  (grade and crossfall)
    floor = np.c_[x, y, z0(x, y) + pile + 0.01 * rng.standard_normal(n)
                  - 0.06 * np.exp(-0.5 * ((y - 1.0) / 0.15) ** 2)]
    walls = []
    for wy in (0.0, 4.0):
        m = 20000
        wx, wz = rng.uniform(0, 10, m), rng.uniform(0, 3.0, m)
        walls.append(np.c_[wx, np.full(m, wy) + 0.003 * rng.standard_normal(m), z0(wx, wy) + wz])
    wall = np.concatenate(walls)
    xyz = np.concatenate([floor, wall])
    csf = cloth_floor(xyz, resolution=0.5, iterations=300, threshold=0.5)
    back = wall_foot(xyz, csf, radius=0.1, cell=0.25, min_height=0.1, max_normal_z=0.6)
    assert not (back & ~csf).any()  # only floor points are given back
    h = wall[:, 2] - z0(wall[:, 0], wall[:, 1])
    foot = csf[n:] & (h > 0.15)
    assert foot.sum() > 1000  # CSF did take the wall foot ...
    assert back[n:][foot].mean() > 0.9  # ... and it comes back
    flat, on_pile = pile == 0, pile > 0.05
    assert back[:n][flat].mean() < 0.002 and back[:n][on_pile].mean() < 0.02


def test_cloth_floor_prints_nothing_and_stdout_works_after(capfd):
    """CSF's C++ steps ("[0] Configuring terrain...") used to reach stdout under `run -q`."""
    rng = np.random.default_rng(3)
    xyz = np.c_[rng.uniform(0, 4, (4000, 2)), 0.02 * rng.standard_normal(4000)]
    print("before", flush=True)
    assert cloth_floor(xyz, resolution=0.5, iterations=50, threshold=0.3).mean() > 0.9
    print("after", flush=True)
    out = capfd.readouterr().out
    assert out == "before\nafter\n", out


def test_cloth_floor_is_deterministic():
    # a rough floor with many points near the class threshold: CSF's multi-threaded cloth
    # update gave a different floor on every run here (45.7 k..46.9 k of 100 k points)
    rng = np.random.default_rng(3)
    n = 100000
    x, y = rng.uniform(0, 10, n), rng.uniform(0, 4, n)
    floor = np.c_[x, y, 0.05 * rng.standard_normal(n) + 0.3 * np.sin(3 * x) * np.cos(2 * y)]
    t = rng.uniform(0, np.pi, n)
    back = np.c_[rng.uniform(0, 10, n), 2 + 2 * np.cos(t), 1.5 + 2.5 * np.sin(t)]
    xyz = np.concatenate([floor, back])
    masks = [cloth_floor(xyz, resolution=0.1, iterations=300, threshold=0.1) for _ in range(4)]
    for m in masks[1:]:
        assert np.array_equal(m, masks[0])


def test_csf_index_vector_copied_exactly():
    import CSF

    from compute.preprocess import _vec_int_array

    rng = np.random.default_rng(4)
    want = rng.integers(0, 2**31 - 1, 5000)
    v = CSF.VecInt()
    for i in want:
        v.push_back(int(i))
    got = _vec_int_array(v)
    assert got.dtype == np.int64 and np.array_equal(got, want)
    assert np.array_equal(got, np.fromiter(v, dtype=np.int64))
    assert _vec_int_array(CSF.VecInt()).shape == (0,)
