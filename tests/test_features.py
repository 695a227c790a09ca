"""PCA features: the fast numba path agrees with the plain reference; definitions hold."""
import numpy as np
import pytest

from compute.features import compute_features, compute_features_reference


def _scene(seed=0):
    rng = np.random.default_rng(seed)
    n = 2500
    plane = np.c_[rng.uniform(0, 1, n), rng.uniform(0, 1, n), 0.002 * rng.standard_normal(n)]
    wall = np.c_[rng.uniform(0, 1, n), 1.2 + 0.002 * rng.standard_normal(n), rng.uniform(0, 1, n)]
    t = rng.uniform(0, 1, 400)
    line = np.c_[t, 2.0 + 0.001 * rng.standard_normal(400), 0.5 + 0.001 * rng.standard_normal(400)]
    blob = rng.normal([0.5, 3.0, 0.5], 0.05, (800, 3))
    # mine-grid offset: the kernel works on offsets from the query point
    return np.concatenate([plane, wall, line, blob]) + [402310.0, 7005120.0, -1240.0], n


def test_fast_matches_reference():
    xyz, _ = _scene()
    a = compute_features(xyz, 0.08)
    b = compute_features_reference(xyz, 0.08)
    np.testing.assert_array_equal(a.count, b.count)
    np.testing.assert_allclose(a.eigenvalues, b.eigenvalues, rtol=1e-6, atol=1e-12)
    ok = (b.eigenvalues[:, 1] - b.eigenvalues[:, 2]) > 1e-3 * b.eigenvalues[:, 0]
    cos = np.abs(np.sum(a.normals[ok] * b.normals[ok], axis=1))
    assert cos.min() > 1 - 1e-9
    assert (a.normals[:, 2] >= 0).all()
    for k in ("planarity", "linearity", "curvature"):
        np.testing.assert_allclose(getattr(a, k), getattr(b, k), atol=1e-5)


def test_query_subset_and_single_thread_match():
    xyz, _ = _scene(1)
    q = xyz[::7] + 0.003
    a = compute_features(xyz, 0.06, query=q, workers=1)
    b = compute_features_reference(xyz, 0.06, query=q)
    np.testing.assert_array_equal(a.count, b.count)
    np.testing.assert_allclose(a.eigenvalues, b.eigenvalues, rtol=1e-6, atol=1e-12)


def test_feature_definitions_on_shapes():
    xyz, n = _scene(2)
    f = compute_features(xyz, 0.08)
    plane = slice(0, n)
    inner = (xyz[plane, 0] - xyz[:, 0].min() > 0.1) & (xyz[plane, 0] - xyz[:, 0].min() < 0.9)
    assert np.median(np.abs(f.normals[plane][inner, 2])) > 0.99  # horizontal plane: normal up
    assert np.median(np.abs(f.normals[n:2 * n, 1])) > 0.99  # wall normal along y
    assert np.median(f.curvature[plane]) < 0.01
    assert np.median(f.linearity[2 * n:2 * n + 400]) > 0.9
    assert np.median(f.curvature[-800:]) > 0.2  # isotropic blob
    ev = f.eigenvalues
    assert (ev[:, 0] >= ev[:, 1]).all() and (ev[:, 1] >= ev[:, 2]).all()


def test_sparse_points_flagged_by_count():
    xyz = np.array([[0.0, 0, 0], [5, 5, 5], [5.01, 5, 5]] + [[10 + i * 1e-3, 0, 0] for i in range(5)])
    f = compute_features(xyz, 0.05)
    assert f.count[0] == 1 and f.planarity[0] == 0 and f.normals[0].tolist() == [0, 0, 1]
    assert f.count[-1] == 5


@pytest.mark.parametrize("m", [np.eye(3), np.diag([3.0, 2.0, 1e-8]), np.diag([1.0, 1.0, 1.0]) * 2])
def test_closed_form_degenerate_cases(m):
    rng = np.random.default_rng(5)
    r = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    pts = rng.normal(size=(4000, 3)) @ np.sqrt(m) @ r.T * 0.01
    a = compute_features(pts, 1.0, query=np.zeros((1, 3)))
    b = compute_features_reference(pts, 1.0, query=np.zeros((1, 3)))
    np.testing.assert_allclose(a.eigenvalues, b.eigenvalues, rtol=1e-6, atol=1e-14)
