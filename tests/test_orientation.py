"""Orientation conventions (DEVELOPERS.md): dip/dd from upward normals, axial statistics."""
import numpy as np
import pytest

from compute import orientation as o


@pytest.mark.parametrize("dip,dd", [(0, 0), (30, 0), (45, 90), (60, 180), (75, 235), (89.5, 359), (90, 10)])
def test_dip_dd_round_trip_either_sense(dip, dd):
    n = o.dip_dd_to_normal(dip, dd)
    for s in (1, -1):
        d, a = o.normal_to_dip_dd(s * n)
        assert d == pytest.approx(dip, abs=1e-9)
        if 0 < dip < 90:
            assert a == pytest.approx(dd, abs=1e-9)


def test_dip_direction_is_azimuth_of_downward_dip_line():
    # plane dipping 30 towards east: upward normal tilts east, so dd = 90
    n = np.array([np.sin(np.radians(30)), 0.0, np.cos(np.radians(30))])
    dip, dd = o.normal_to_dip_dd(n)
    assert dip == pytest.approx(30) and dd == pytest.approx(90)


def test_pole_and_line_trend_plunge():
    t, p = o.pole_trend_plunge(60, 100)
    assert t == pytest.approx(280) and p == pytest.approx(30)
    # vertical roof bolt (axis up into the rock) plots at the centre
    t, p = o.line_trend_plunge(np.array([0, 0, 1.0]))
    assert p == pytest.approx(90)
    # a bolt pointing up and to the north: its downward sense points south
    t, p = o.line_trend_plunge(np.array([0, np.cos(np.radians(60)), np.sin(np.radians(60))]))
    assert t == pytest.approx(180) and p == pytest.approx(60)
    v = o.trend_plunge_to_vector(t, p)
    assert o.axial_angle_deg(v, [0, 0.5, np.sqrt(3) / 2]) == pytest.approx(0, abs=1e-6)


def test_axial_mean_of_subvertical_set_does_not_split():
    rng = np.random.default_rng(0)
    mean = o.dip_dd_to_normal(88, 40)
    n = o.unit(mean + rng.normal(0, 0.05, (2000, 3)))
    n *= rng.choice([-1, 1], size=(2000, 1))  # random senses, as normals come out of PCA
    m = o.orientation_tensor_mean(n)
    assert o.axial_angle_deg(m, mean) < 0.5
    k, a95 = o.fisher_stats(n)
    # tangent-plane scatter sigma = 0.05 rad per component -> Fisher K ~ 1/sigma^2 = 400
    assert 350 < k < 450
    # alpha95 ~ 140 / sqrt(K N) degrees
    assert a95 == pytest.approx(140 / np.sqrt(k * 2000), rel=0.1)


def test_result_json_and_points_round_trip(tmp_path):
    from compute.model import InputInfo, JointSet, PointCloud, Result

    pts = PointCloud(
        xyz=np.array([[402310.123456, 7005120.5, -1240.25], [402311.0, 7005121.0, -1239.0]]),
        set_id=np.array([0, -1], np.int32), plane_id=np.array([3, -1], np.int32),
        bolt_id=np.array([-1, 7], np.int32), intensity=np.array([0.5, 0.25], np.float32),
    )
    r = Result(input=InputInfo(path="x.ply", points_raw=10, frame_offset=[402300.0, 7005100.0, -1300.0]),
               sets=[JointSet(0, 68.0, 114.0, [0.8, -0.3, 0.37], 50.0, 1.2, 1000)], points=pts)
    (tmp_path / "results.json").write_text(r.to_json())
    pts.save(tmp_path / "points.ply")
    back = Result.load(tmp_path, with_points=True)
    assert back.sets[0].dip_direction_deg == 114.0 and back.bolts is None
    assert np.array_equal(back.points.xyz, pts.xyz)  # float64 kept exactly at mine-grid offsets
    assert back.points.bolt_id.tolist() == [-1, 7]


def test_plane_basis_is_orthonormal_and_the_same_one_or_batched():
    """One basis for every stage: e1, e2 unit, perpendicular to n and to each other, right
    handed (e1 x e2 = n); a single normal gives the same bits as its row of a batch, and
    both equal the np.cross form (n x a / |n x a|, a = x or y) the stages used before."""
    rng = np.random.default_rng(3)
    n = o.unit(rng.normal(size=(2000, 3)))
    n[:4] = [[1, 0, 0], [0, 1, 0], [0, 0, -1], [0.9, 0.43589, 0]]
    n = o.unit(n)
    e1, e2 = o.plane_basis(n)
    assert e1.shape == e2.shape == (2000, 3)
    for v in (e1, e2):
        assert np.allclose(np.linalg.norm(v, axis=1), 1, atol=1e-12)
        assert np.abs(np.einsum("ij,ij->i", v, n)).max() < 1e-12
    assert np.abs(np.einsum("ij,ij->i", e1, e2)).max() < 1e-12
    assert np.allclose(np.cross(e1, e2), n, atol=1e-12)
    a = np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
    r1 = o.unit(np.cross(n, a))
    assert np.array_equal(e1, r1) and np.array_equal(e2, np.cross(n, r1))
    for i in range(0, 2000, 97):
        s1, s2 = o.plane_basis(n[i])
        assert s1.shape == (3,) and np.array_equal(s1, e1[i]) and np.array_equal(s2, e2[i])
