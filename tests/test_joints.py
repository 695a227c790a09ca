"""Joint sets and planes on synthetic facets: sub-vertical sets, bedding, shotcrete."""
import numpy as np
import pytest

from compute import orientation as ori
from compute.config import JointPlanesConfig, JointSetsConfig
from compute.joints import (axial_embedding, cluster_poles, outline_2d, scaled_cluster_params,
                            set_spacing)

PAPER = [(68, 114), (75, 235), (70, 315), (62, 276), (35, 112), (66, 58)]


def facets(orients, n_per_set=3, size=1.4, step=0.01, noise=0.002, seed=0, kappa=None,
           offset=(402310.0, 7005120.0, -1240.0)):
    """Square planar facets (size m, jittered grid ``step``, gaussian ``noise`` m) per
    (dip, dd); normals scattered with Fisher-like ``kappa`` when given.
    -> (xyz, set id, face id, sampled set means (K, 3))."""
    rng = np.random.default_rng(seed)
    pts, sets, faces, means = [], [], [], []
    for s, (dip, dd) in enumerate(orients):
        fn = []
        for j in range(n_per_set):
            n = ori.dip_dd_to_normal(dip, dd)
            if kappa:
                n = ori.unit(n + rng.normal(0, 1 / np.sqrt(kappa), 3))
            fn.append(n)
            e1 = ori.unit(np.cross(n, [0.3, 0.5, 0.8]))
            e2 = np.cross(n, e1)
            g = np.arange(-size / 2, size / 2, step)
            u, v = (a.ravel() + rng.uniform(-step / 2, step / 2, a.size) for a in np.meshgrid(g, g))
            c = np.array([s * 3.0, j * 3.0, 0.0])
            pts.append(c + u[:, None] * e1 + v[:, None] * e2 + rng.normal(0, noise, u.size)[:, None] * n)
            sets.append(np.full(u.size, s))
            faces.append(np.full(u.size, s * n_per_set + j))
        means.append(ori.orientation_tensor_mean(np.array(fn)))
    return (np.concatenate(pts) + np.asarray(offset), np.concatenate(sets), np.concatenate(faces),
            np.array(means))


def _fisher(mean, kappa, n, rng):
    """n axial samples about ``mean`` with Fisher concentration kappa, random sense."""
    w = 1 + np.log(rng.uniform(np.exp(-2 * kappa), 1, n)) / kappa
    phi = rng.uniform(0, 2 * np.pi, n)
    s = np.sqrt(np.clip(1 - w ** 2, 0, 1))
    local = np.c_[s * np.cos(phi), s * np.sin(phi), w]
    m = ori.unit(mean)
    e1 = ori.unit(np.cross(m, [0.1, 0.2, 0.97]))
    e2 = np.cross(m, e1)
    v = local @ np.stack([e1, e2, m])
    return v * rng.choice([-1.0, 1.0], n)[:, None]


def test_axial_embedding_distance_is_axial():
    rng = np.random.default_rng(0)
    a, b = ori.unit(rng.normal(size=(200, 3))), ori.unit(rng.normal(size=(200, 3)))
    d = np.linalg.norm(axial_embedding(a) - axial_embedding(b), axis=1)
    ang = np.radians(ori.axial_angle_deg(a, b))
    np.testing.assert_allclose(d, np.sqrt(2) * np.sin(ang), atol=1e-12)
    np.testing.assert_allclose(axial_embedding(a), axial_embedding(-a))


def test_scaled_parameters_keep_the_paper_share():
    cfg = JointSetsConfig()
    assert scaled_cluster_params(300_000, cfg) == (10_000, 100)
    mcs, ms = scaled_cluster_params(60_000, cfg)
    assert (mcs, ms) == (2000, 20)
    assert scaled_cluster_params(100, cfg)[0] == cfg.min_cluster_floor


@pytest.mark.parametrize("dip", [80.0, 86.0, 89.5])
def test_sub_vertical_set_is_one_set_with_the_right_mean(dip):
    """Normals of a near-vertical set straddle the horizontal: upward flipping splits them
    across the primitive circle. The axial clustering must still give one set."""
    rng = np.random.default_rng(int(dip))
    sets = [(dip, 40.0), (35.0, 200.0), (60.0, 300.0)]
    normals = np.concatenate([_fisher(ori.dip_dd_to_normal(d, a), 150, 4000, rng) for d, a in sets])
    truth = np.repeat(np.arange(3), 4000)
    up = ori.upward(normals[truth == 0])
    assert min((up[:, :2] @ [np.sin(np.radians(40)), np.cos(np.radians(40))] > 0).mean(),
               (up[:, :2] @ [np.sin(np.radians(40)), np.cos(np.radians(40))] < 0).mean()) > 0.01
    means, lab = cluster_poles(normals, JointSetsConfig())
    assert len(means) == 3
    for k, (d, a) in enumerate(sets):
        j = np.argmin(ori.axial_angle_deg(means, ori.dip_dd_to_normal(d, a)))
        assert ori.axial_angle_deg(means[j], ori.dip_dd_to_normal(d, a)) < 1.0
        assert (lab[truth == k] == j).mean() > 0.9


def test_paper_fabric_sets_from_normals():
    rng = np.random.default_rng(7)
    normals = np.concatenate([_fisher(ori.dip_dd_to_normal(d, a), 80, 3000, rng) for d, a in PAPER])
    noise = ori.unit(rng.normal(size=(3000, 3)))
    means, _ = cluster_poles(np.concatenate([normals, noise]), JointSetsConfig())
    assert len(means) == 6
    for d, a in PAPER:
        assert ori.axial_angle_deg(means, ori.dip_dd_to_normal(d, a)).min() < 1.5


def test_a_set_on_few_poles_is_found_among_those_no_set_took():
    """Five large sets and one exposed on 2.3 % of the poles (below the paper's 3.3 %
    share, as 75/235 on drive 205): the first clustering misses it, the second one over
    the poles no set took finds it; residual_share 1 leaves it out."""
    rng = np.random.default_rng(5)
    big = [(d, a) for d, a in PAPER if (d, a) != (75, 235)]
    normals = np.concatenate([_fisher(ori.dip_dd_to_normal(d, a), 80, 5000, rng) for d, a in big]
                             + [_fisher(ori.dip_dd_to_normal(75, 235), 80, 600, rng)])
    small = ori.dip_dd_to_normal(75, 235)
    off, _ = cluster_poles(normals, JointSetsConfig(residual_share=1.0))
    assert len(off) == 5 and ori.axial_angle_deg(off, small).min() > 20
    means, lab = cluster_poles(normals, JointSetsConfig())
    assert len(means) == 6
    k = int(np.argmin(ori.axial_angle_deg(means, small)))
    assert ori.axial_angle_deg(means[k], small) < 2.0
    assert (lab[-600:] == k).mean() > 0.85
    for d, a in big:
        assert ori.axial_angle_deg(means, ori.dip_dd_to_normal(d, a)).min() < 1.5


def test_outline_concave_and_convex():
    rng = np.random.default_rng(0)
    uv = rng.uniform(0, 1, (6000, 2))
    uv = uv[~((uv[:, 0] > 0.5) & (uv[:, 1] > 0.5))]  # an L shape, area 0.75
    poly, area = outline_2d(uv, "concave", max_edge=0.05)
    assert area == pytest.approx(0.75, rel=0.05)
    assert len(poly) >= 6
    _, hull = outline_2d(uv, "convex")
    assert hull == pytest.approx(0.875, rel=0.03)  # the hull cuts the notch diagonally


def _inside(poly, q):
    """Even-odd point-in-polygon test of q (2,) against poly (V, 2)."""
    x, y = poly[:, 0], poly[:, 1]
    x2, y2 = np.roll(x, -1), np.roll(y, -1)
    cross = (y > q[1]) != (y2 > q[1])
    with np.errstate(divide="ignore", invalid="ignore"):
        xs = x + (q[1] - y) * (x2 - x) / (y2 - y)
    return bool(np.sum(cross & (xs > q[0])) % 2)


@pytest.mark.parametrize("shape", ["L", "hole"])
def test_cell_outline_agrees_with_the_alpha_shape_reference(shape):
    # a scan-like density (1.2 cm spacing); cells of 1.2 spacings, alpha edge 4 spacings
    ps = 0.012
    rng = np.random.default_rng(1)
    uv = rng.uniform(0, 1, (int(1 / ps ** 2), 2))
    if shape == "L":
        uv, true, outside = uv[~((uv[:, 0] > 0.5) & (uv[:, 1] > 0.5))], 0.75, [0.75, 0.75]
    else:
        uv, true, outside = uv[np.abs(uv - 0.5).max(axis=1) > 0.15], 0.91, None
    poly, area = outline_2d(uv, "cells", cell=1.2 * ps)
    _, ref = outline_2d(uv, "concave", max_edge=4 * ps)
    assert area == pytest.approx(ref, rel=0.03)
    assert area == pytest.approx(true, rel=0.04)
    assert 4 <= len(poly) <= 200
    # the longest loop is the outer border: it holds the face's corners, not the notch
    assert _inside(poly, [0.02, 0.02]) and _inside(poly, [0.98, 0.02]) and _inside(poly, [0.02, 0.98])
    if outside is not None:
        assert not _inside(poly, outside)
    # corners only: no vertex between two collinear edges
    d_in, d_out = poly - np.roll(poly, 1, axis=0), np.roll(poly, -1, axis=0) - poly
    assert (np.abs(d_in[:, 0] * d_out[:, 1] - d_in[:, 1] * d_out[:, 0]) > 1e-12).all()


def test_cell_outline_bounds_its_grid(monkeypatch):
    from compute import joints

    rng = np.random.default_rng(2)
    uv = np.column_stack([rng.uniform(0, 20, 40_000), rng.uniform(0, 0.5, 40_000)])  # a 20 m strip
    _, area = outline_2d(uv, "cells", cell=0.012)
    monkeypatch.setattr(joints, "MAX_OUTLINE_CELLS", 10_000)  # forces coarser cells
    g, _, cell = joints.plane_cells(uv, 0.012)
    assert g.size <= 2 * 10_000 and cell > 0.012
    poly, coarse = outline_2d(uv, "cells", cell=0.012)
    assert coarse == pytest.approx(area, rel=0.1) and len(poly) >= 4
    empty, a0 = outline_2d(uv[:2], "cells", cell=0.012)
    assert empty.shape == (0, 2) and a0 == 0.0


def test_set_spacing_along_pole():
    n = ori.dip_dd_to_normal(60, 120)
    along = ori.unit(np.cross(n, [0, 0, 1]))  # in the plane: offsets there do not count
    cents = np.array([n * d + 0.3 * i * along for i, d in enumerate([0, 0.5, 1.0, 1.52, 2.0, 2.01])])
    assert set_spacing(n, cents) == pytest.approx(0.5, abs=0.02)


def _run(tmp_path, xyz, **over):
    from compute.pipeline import default_config, run_pipeline
    from compute.plyio import write_ply

    p = tmp_path / "scan.ply"
    write_ply(p, {"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2]})
    cfg = default_config()
    for name in ("floor", "bolts", "assessment", "reports", "usd"):
        getattr(cfg, name).enabled = False
    for k, v in over.items():
        stage, opt = k.split("__")
        setattr(getattr(cfg, stage), opt, v)
    return run_pipeline(p, None, cfg, stop_after="joint_planes")


def test_bedding_and_sub_vertical_facets(tmp_path):
    """A sub-horizontal bedding set (10 deg) and a sub-vertical set (86 deg) in facets."""
    fab = [(10, 200), (86, 20), (55, 300)]
    xyz, _, _, truth = facets(fab, kappa=400, seed=3)
    r, ctx = _run(tmp_path, xyz)
    assert len(r.sets) == 3
    for m in truth:  # against the orientations actually sampled
        ang = [ori.axial_angle_deg(s.normal, m) for s in r.sets]
        assert min(ang) < 2.0
    assert sorted(s.plane_count for s in r.sets) == [3, 3, 3]
    for s in r.sets:  # dispersion from the 3 plane normals (K ~ 400 drawn), not ~50 000 points
        mine = np.array([pl.normal for pl in r.planes if pl.set_id == s.id])
        assert s.plane_fisher_k == pytest.approx(ori.fisher_stats(mine, np.array(s.normal))[0], rel=1e-3)
        assert s.plane_alpha95_deg > 5 * s.alpha95_deg
    for pl in r.planes:
        assert 1.0 < pl.area_m2 < 1.4 ** 2 * 1.05
        assert len(pl.outline) >= 4
        c = np.array(pl.centroid)
        assert np.abs(c - [402310.0, 7005120.0, -1240.0]).max() < 10  # input frame


def test_first_pass_on_a_share_of_the_points_gives_the_same_sets_and_planes(tmp_path):
    """The first pass only feeds the set means; half the points (link, spacing and size
    scaled) give the same sets and final planes as all of them."""
    xyz, _, _, _ = facets([(10, 200), (86, 20), (55, 300)], kappa=400, seed=3)
    half, _ = _run(tmp_path, xyz, joint_planes__first_pass_share=0.5)
    full, _ = _run(tmp_path, xyz, joint_planes__first_pass_share=1.0)
    assert len(half.sets) == len(full.sets) == 3
    for a, b in zip(half.sets, full.sets):
        assert ori.axial_angle_deg(a.normal, b.normal) < 0.2 and a.plane_count == b.plane_count
    assert [p.point_count for p in half.planes] == [p.point_count for p in full.planes]


def test_curved_smooth_surface_gives_no_sets(tmp_path):
    """Shotcrete-like: a smooth arched back and walls, planar locally but not a joint face."""
    rng = np.random.default_rng(4)
    n = 250_000
    t = rng.uniform(0, np.pi, n)
    x = rng.uniform(0, 8, n)
    R = 2.5 + 0.05 * np.sin(1.3 * x) * np.cos(2 * t)
    xyz = np.c_[x, R * np.cos(t), 1.5 + R * np.sin(t)] + rng.normal(0, 0.002, (n, 3))
    r, _ = _run(tmp_path, xyz)
    assert r.sets == []
    assert any("no joint sets" in m or "no planar rock" in m for m in r.messages)


@pytest.mark.parametrize("noise", [0.002, 0.005])
def test_a_scan_of_one_joint_face_gives_one_set_and_its_plane(tmp_path, noise):
    """One 3 m joint face: its tight pole cluster never splits, and HDBSCAN never selects
    its tree's root, so without the single-set fallback the scan had no set at all."""
    xyz, _, _, means = facets([(60, 120)], n_per_set=1, size=3.0, noise=noise, seed=6)
    r, _ = _run(tmp_path, xyz)
    assert len(r.sets) == 1 and len(r.planes) == 1, r.messages
    assert ori.axial_angle_deg(r.sets[0].normal, means[0]) < 0.2
    assert 0.9 * 9.0 < r.planes[0].area_m2 <= 9.0 * 1.01  # its border points are not planar


def test_no_set_gives_no_planes_and_no_error(tmp_path):
    """Zero sets (the curved surface) reach the plane stage: it returns no planes."""
    rng = np.random.default_rng(8)
    xyz = rng.uniform(0, 3, (60_000, 3))  # a volume of points: nothing planar
    r, _ = _run(tmp_path, xyz)
    assert r.sets == [] and r.planes == []


def _rough_patch(rng, n, size, amp, wavelength):
    """A horizontal patch (n points, size m) undulating by ``amp`` m at ``wavelength`` m."""
    u, v = rng.uniform(0, size, n), rng.uniform(0, size, n)
    ph = rng.uniform(0, 2 * np.pi, 4)
    z = amp * (np.sin(2 * np.pi * u / wavelength + ph[0]) * np.cos(2 * np.pi * v / wavelength + ph[1])
               + 0.5 * np.sin(2 * np.pi * (u + v) / (0.37 * wavelength) + ph[2]))
    return np.c_[u, v, z]


def test_cell_purity_tells_a_face_from_a_plane_cutting_rough_rock():
    from compute.joints import cell_purity, fit_plane

    rng = np.random.default_rng(4)
    face = _rough_patch(rng, 6000, 0.8, 0.0, 1.0) + rng.normal(0, 0.002, (6000, 3)) * [0, 0, 1]
    c, n, _ = fit_plane(face)
    assert cell_purity(face, np.arange(len(face)), c, n, 0.08, 0.03).min() == pytest.approx(1.0)
    rock = _rough_patch(rng, 6000, 0.8, 0.02, 0.3)
    inl = np.flatnonzero(np.abs(rock[:, 2]) <= 0.008)  # the points an 8 mm band keeps
    assert np.median(cell_purity(rock, inl, np.zeros(3), np.array([0, 0, 1.0]), 0.08, 0.03)) < 0.7


def test_split_component_takes_the_face_out_of_broken_rock():
    """A smooth face (2 mm noise) touching undulating broken rock (~12 mm rms): one component
    whose least-squares plane is poor; the split returns the face and not the rock."""
    from compute.joints import components, split_component

    rng = np.random.default_rng(5)
    face = _rough_patch(rng, 8000, 1.0, 0.0, 1.0) + rng.normal(0, 0.002, (8000, 3)) * [0, 0, 1]
    rock = _rough_patch(rng, 8000, 1.0, 0.02, 0.3) + [1.0, 0, 0]
    q = np.concatenate([face, rock])
    qn = np.tile([0.0, 0.0, 1.0], (len(q), 1))
    assert len(np.unique(components(q, 0.05))) == 1
    planes = split_component(q, qn, 0.05, 200, 0.008, 20.0, 0.006, min_purity=0.85)
    assert len(planes) >= 1
    big = max(planes, key=len)
    assert (big < 8000).mean() > 0.97 and len(big) > 0.9 * 8000
    # broken rock gives at most small scraps (< 5 % of it; min_area_m2 drops them)
    assert all(len(p) < 0.05 * 8000 for p in planes if (p >= 8000).mean() > 0.5)


def test_relabel_planes_area_weighted_mean():
    from compute.joints import relabel_planes

    a, b = ori.dip_dd_to_normal(60, 100), ori.dip_dd_to_normal(70, 100)
    far = ori.dip_dd_to_normal(20, 300)
    normals = np.array([a, b, b, far])
    areas = np.array([3.0, 1.0, 1.0, 2.0])
    lab, means = relabel_planes(normals, areas, np.array([0, 0, 1, 1]), 25.0)
    assert lab[0] == lab[1] == lab[2] and lab[3] != lab[0]  # the stray plane joins its peers
    dip, _ = ori.normal_to_dip_dd(means[lab[0]])
    assert 62 < dip < 66  # 3:2 area weights between 60 and 70


def test_set_pool_processes_give_the_serial_result():
    """The per-set plane extraction in worker processes returns what it does in-process."""
    from compute.joints import _SetPool

    xyz, sid, _, means = facets(PAPER[:3], n_per_set=2, step=0.02)
    xyz = xyz - xyz.min(axis=0)
    cfg = JointPlanesConfig()
    normals = means[np.maximum(sid, 0)]
    jobs = {k: (np.flatnonzero(sid == k), means[k], cfg, 0.06, 50, 0.02, 0.002, True) for k in range(3)}

    def run(workers):
        with _SetPool(workers, (xyz, normals), min_parallel=0) as pool:
            assert pool.n == workers
            return dict(pool.map_sets(jobs, lambda: None))

    serial, parallel = run(1), run(2)
    assert sorted(serial) == sorted(parallel) == [0, 1, 2]
    for k in serial:
        assert len(serial[k]) == len(parallel[k]) == 2
        for a, b in zip(serial[k], parallel[k]):
            assert (a.idx == b.idx).all() and np.allclose(a.normal, b.normal) and a.area == b.area


def test_mixture_planes_shares_the_border_of_touching_sets_by_likelihood():
    """A tight set and a loose one 26 deg apart: the bisector hands the loose set's steep
    planes to the tight set and drags both means; the mixture keeps them apart."""
    from compute.joints import mixture_planes, relabel_planes

    rng = np.random.default_rng(4)
    tight, loose = ori.dip_dd_to_normal(64, 114), ori.dip_dd_to_normal(38, 108)
    na, nb = _fisher(tight, 300.0, 60, rng), _fisher(loose, 25.0, 90, rng)
    n = np.concatenate([na, nb])
    area = rng.uniform(0.2, 1.5, len(n))
    truth = [ori.orientation_tensor_mean(na, area[:60]), ori.orientation_tensor_mean(nb, area[60:])]
    init = _assign_nearest(n, [tight, loose])
    _, hard = relabel_planes(n, area, init, 25.0, iterations=3)
    lab, em = mixture_planes(n, area, init, 25.0, iterations=30, background=0.05, kappa_range=(5.0, 1000.0))
    err_hard = [ori.axial_angle_deg(hard[k], truth[k]) for k in range(2)]
    err_em = [ori.axial_angle_deg(em[k], truth[k]) for k in range(2)]
    assert max(err_em) < 2.0 < max(err_hard)
    assert (lab[:60] == 0).mean() > 0.95


def test_mixture_planes_merges_one_widely_scattered_set_but_keeps_distinct_sets():
    """One set of K 60 whose planes the pole clustering split in two (steep and shallow
    halves, ~13 deg apart) is one set again with merge_spread 1; a second set 35 deg away
    stays apart; with merge_spread 0 the split stays."""
    from compute.joints import mixture_planes

    rng = np.random.default_rng(7)
    wide, other = ori.dip_dd_to_normal(70, 310), ori.dip_dd_to_normal(62, 276)
    na, nb = _fisher(wide, 60.0, 160, rng), _fisher(other, 60.0, 100, rng)
    n = np.concatenate([na, nb])
    area = rng.uniform(0.2, 1.5, len(n))
    dip = np.array([ori.normal_to_dip_dd(v)[0] for v in na])
    init = np.concatenate([np.where(dip > 70, 0, 1), np.full(len(nb), 2)])  # wide set split at its mean dip
    truth = ori.orientation_tensor_mean(na, area[:len(na)])
    lab, means = mixture_planes(n, area, init, 25.0, iterations=30, background=0.05, merge_spread=1.0)
    live = np.flatnonzero(np.isfinite(means[:, 0]))
    assert len(live) == 2
    k = live[np.argmin([ori.axial_angle_deg(means[j], truth) for j in live])]
    assert ori.axial_angle_deg(means[k], truth) < 1.5
    assert (lab[:len(na)] == k).mean() > 0.9 and (lab[len(na):] == k).mean() < 0.1
    _, split = mixture_planes(n, area, init, 25.0, iterations=30, background=0.05, merge_spread=0.0)
    assert np.isfinite(split[:, 0]).sum() == 3


def test_mixture_planes_leaves_planes_of_weight_zero_out_of_the_set_mean():
    """Bedding drive 303's case: a sub-vertical set (83/020) whose planes include sprayed
    liner facets about 15 deg off its pole, all on one side (the liner rounds its edges):
    with area weights they pull the mean ~3 deg; with mean_weight 0 on them the mean is the
    rock planes' own, they still belong to the set, and a set made only of them keeps its
    area-weighted mean (it is not dropped here; the rounded-share test decides)."""
    from compute.joints import mixture_planes

    rng = np.random.default_rng(11)
    rock, liner_dir = ori.dip_dd_to_normal(83, 20), ori.dip_dd_to_normal(88, 188)
    nr, nl = _fisher(rock, 150.0, 40, rng), _fisher(liner_dir, 400.0, 15, rng)
    other = _fisher(ori.dip_dd_to_normal(54, 107), 150.0, 40, rng)
    n = np.concatenate([nr, nl, other])
    area = np.concatenate([rng.uniform(0.1, 0.6, 40), rng.uniform(0.1, 0.5, 15), rng.uniform(0.1, 0.6, 40)])
    truth = ori.orientation_tensor_mean(nr, area[:40])
    init = np.concatenate([np.zeros(55, int), np.ones(40, int)])
    kw = dict(iterations=30, background=0.05)
    _, plain = mixture_planes(n, area, init, 25.0, **kw)
    w = np.concatenate([np.ones(40), np.zeros(15), np.ones(40)])
    lab, weighted = mixture_planes(n, area, init, 25.0, mean_weight=w, **kw)
    assert ori.axial_angle_deg(plain[0], truth) > 1.5
    assert ori.axial_angle_deg(weighted[0], truth) < 0.3
    assert ori.axial_angle_deg(weighted[1], plain[1]) < 0.05  # the other set is as before
    assert (lab[:40] == 0).all() and (lab[40:55] == 0).mean() > 0.5
    # a set of weight-0 planes only: the same as with area weights
    only = np.concatenate([np.ones(55), np.zeros(40)])
    _, m2 = mixture_planes(n, area, init, 25.0, mean_weight=only, **kw)
    assert np.isfinite(m2[1]).all() and ori.axial_angle_deg(m2[1], plain[1]) < 0.05


def _joint_fragments(normal, offset_m, count, rng, kappa=3000.0):
    """count planes of one joint: centroids on the plane normal.x = offset_m spread over
    ~30 m, normals within ~1 deg of ``normal`` -> (normals (count, 3), centroids (count, 3))."""
    m = ori.unit(normal)
    e1, e2 = ori.plane_basis(m)
    uv = rng.uniform(-15, 15, (count, 2))
    return _fisher(m, kappa, count, rng), offset_m * m + uv[:, :1] * e1 + uv[:, 1:] * e2


def _stack_parts(parts):
    """[(normals (k, 3), centroids (k, 3), areas (k,), truth set)] -> the four stacked (P, ...)."""
    return (np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]),
            np.concatenate([p[2] for p in parts]), np.concatenate([np.full(len(p[0]), p[3]) for p in parts]))


def test_mixture_planes_folds_a_lone_joint_into_the_set_it_belongs_to():
    """Drive 202's case: a shallow set (joints at 34-50 deg) whose largest exposure is one
    persistent joint at 27/125 (the others at 40-50 deg), fragmented into many planes, beside a tight set at 64/114.
    The lone joint is no set: its planes join the shallow set, whose mean is then the
    area-weighted mean of all its joints; single_joint_share 1 keeps it as a third set."""
    from compute.joints import largest_joint_share, mixture_planes

    rng = np.random.default_rng(11)
    parts = []  # (normals, centroids, areas, truth set)
    for k, (dip, dd) in enumerate([(42, 105), (50, 106), (40, 110), (45, 103)]):  # the shallow set
        nn, cc = _joint_fragments(ori.dip_dd_to_normal(dip, dd), 1.45 * k, 8, rng)
        parts.append((nn, cc, rng.uniform(0.3, 1.2, 8), 0))
    nn, cc = _joint_fragments(ori.dip_dd_to_normal(27, 125), -3.0, 30, rng)  # the lone joint
    parts.append((nn, cc, rng.uniform(0.3, 0.9, 30), 0))
    for k in range(6):  # the tight set
        nn, cc = _joint_fragments(ori.dip_dd_to_normal(64 + rng.normal(0, 2), 114 + rng.normal(0, 3)),
                                  1.05 * k, 10, rng)
        parts.append((nn, cc, rng.uniform(0.3, 1.2, 10), 1))
    n, c, area, truth = _stack_parts(parts)
    lone = np.zeros(len(n), bool)
    lone[sum(len(p[0]) for p in parts[:4]):sum(len(p[0]) for p in parts[:5])] = True
    init = _assign_nearest(n, [ori.dip_dd_to_normal(46, 105), ori.dip_dd_to_normal(64, 114),
                               ori.dip_dd_to_normal(27, 125)])
    assert (init[lone] == 2).all()  # the pole clustering's three clusters
    assert largest_joint_share(n[lone], c[lone], area[lone]) > 0.9
    assert largest_joint_share(n[truth == 1], c[truth == 1], area[truth == 1]) < 0.5  # six joints
    kw = dict(iterations=30, background=0.05, merge_spread=1.0, centroids=c)
    _, kept = mixture_planes(n, area, init, 25.0, single_joint_share=1.0, **kw)
    assert np.isfinite(kept[:, 0]).sum() == 3
    lab, means = mixture_planes(n, area, init, 25.0, **kw)
    live = np.flatnonzero(np.isfinite(means[:, 0]))
    assert len(live) == 2
    shallow = ori.orientation_tensor_mean(n[truth == 0], area[truth == 0])
    k = live[np.argmin([ori.axial_angle_deg(means[j], shallow) for j in live])]
    assert ori.axial_angle_deg(means[k], shallow) < 2.0
    assert (lab[lone] == k).all() and (lab[truth == 1] != k).mean() > 0.9



def test_a_persistent_joint_joins_the_set_nearest_it_by_the_means_without_it():
    """Drive 202's case: a persistent joint at 55.5/107.4 of the 64-68/114-118 set, exposed
    as 30 planes (a third of that set's area), which the pole clustering gave to the broad
    38/108 set. There it pulls that set's mean to itself and EM keeps it, both means 4-5 deg
    off; with ``persistent_joint_share`` it is one joint, nearer the steep set's mean than
    the shallow set's mean without it, and joins the steep set. The greedy ``joint_groups``
    puts all its planes and no other in one joint."""
    from compute.joints import joint_groups, mixture_planes

    rng = np.random.default_rng(0)
    parts = []  # (normals, centroids, areas, truth set)
    for k in range(5):  # the steep set
        nn, cc = _joint_fragments(ori.dip_dd_to_normal(66.5 + rng.normal(0, 2.5), 118.3 + rng.normal(0, 4)),
                                  1.05 * k, 8, rng)
        parts.append((nn, cc, rng.uniform(0.3, 0.7, 8), 0))
    nn, cc = _joint_fragments(ori.dip_dd_to_normal(55.5, 107.4), -2.0, 30, rng, kappa=30000.0)
    parts.append((nn, cc, rng.uniform(0.2, 0.45, 30), 0))  # the persistent joint
    for k in range(6):  # the shallow set
        nn, cc = _joint_fragments(ori.dip_dd_to_normal(38 + rng.normal(0, 4), 108 + rng.normal(0, 6)),
                                  10 + 1.45 * k, 8, rng)
        parts.append((nn, cc, rng.uniform(0.4, 0.9, 8), 1))
    n, c, area, truth = _stack_parts(parts)
    joint = np.zeros(len(n), bool)
    joint[40:70] = True
    g = joint_groups(n, c, area)
    assert len(np.unique(g[joint])) == 1 and not (g[~joint] == g[joint][0]).any()
    init = np.where(joint, 1, _assign_nearest(n, [ori.dip_dd_to_normal(66.5, 118.3), ori.dip_dd_to_normal(38, 108)]))
    truth_means = [ori.orientation_tensor_mean(n[truth == k], area[truth == k]) for k in (0, 1)]
    kw = dict(iterations=30, background=0.05, kappa_range=(5.0, 100.0), merge_spread=1.0, centroids=c)
    lab, off = mixture_planes(n, area, init, 25.0, **kw)
    assert (lab[joint] == 1).all() and min(ori.axial_angle_deg(off[k], truth_means[k]) for k in (0, 1)) > 3.0
    lab, on = mixture_planes(n, area, init, 25.0, persistent_joint_share=0.1, **kw)
    assert (lab == truth).all()
    assert max(ori.axial_angle_deg(on[k], truth_means[k]) for k in (0, 1)) < 0.01

def test_a_set_of_two_joints_folds_into_the_set_it_belongs_to():
    """Bedding drive 304's case: two persistent joints at 71/95 and 69/90 of a scattered
    58/110 set, 18 deg from its other joints, took a set of their own. Neither holds most of
    it (no lone joint), but the two hold all of it: no family of joints, so with
    ``two_joint_share`` its planes join the 58/110 set, whose mean is then the area-weighted
    mean of all its joints; a set of several joints is left alone."""
    from compute.joints import joint_shares, mixture_planes

    rng = np.random.default_rng(4)
    parts = []  # (normals, centroids, areas, truth set)
    for k, (dip, dd) in enumerate([(57, 111), (60, 108), (55, 114), (59, 106), (56, 112)]):  # the scattered set
        nn, cc = _joint_fragments(ori.dip_dd_to_normal(dip, dd), 1.2 * k, 10, rng)
        parts.append((nn, cc, rng.uniform(0.4, 1.2, 10), 0))
    for k, (dip, dd) in enumerate([(71, 95), (69, 90)]):  # the two persistent joints
        nn, cc = _joint_fragments(ori.dip_dd_to_normal(dip, dd), -4.0 - 3.0 * k, 12, rng, kappa=30000.0)
        parts.append((nn, cc, rng.uniform(0.2, 0.6, 12), 0))
    for k in range(6):  # a bedding set
        nn, cc = _joint_fragments(ori.dip_dd_to_normal(10 + rng.normal(0, 2), 205 + rng.normal(0, 8)), 0.8 * k, 8, rng)
        parts.append((nn, cc, rng.uniform(0.3, 1.2, 8), 1))
    n, c, area, truth = _stack_parts(parts)
    pair = np.zeros(len(n), bool)
    pair[50:74] = True
    init = np.where(pair, 2, _assign_nearest(n, [ori.dip_dd_to_normal(58, 110), ori.dip_dd_to_normal(10, 205)]))
    shares = joint_shares(n[pair], c[pair], area[pair])
    assert len(shares) == 2 and abs(shares.sum() - 1) < 1e-12 and shares[0] >= shares[1] > 0.3
    main = init == 0
    assert joint_shares(n[main], c[main], area[main])[:2].sum() < 0.6
    kw = dict(iterations=30, background=0.05, merge_spread=1.0, centroids=c)
    _, kept = mixture_planes(n, area, init, 25.0, **kw)
    assert np.isfinite(kept[:, 0]).sum() == 3  # off by default: the pair stays a set
    lab, means = mixture_planes(n, area, init, 25.0, two_joint_share=0.9, **kw)
    assert np.isfinite(means[:, 0]).sum() == 2 and (lab == truth).all()
    for k in (0, 1):
        assert ori.axial_angle_deg(means[k], ori.orientation_tensor_mean(n[truth == k], area[truth == k])) < 0.01


def test_mixture_planes_folds_a_candidate_set_that_drifted_onto_another_set():
    """A candidate from the second pole clustering (``tentative``) that EM pulls within
    30 deg of a set took that set's shallow planes (drive 1082): its planes join the set
    again, which keeps its mean; without the mark the split stays."""
    from compute.joints import mixture_planes

    rng = np.random.default_rng(3)
    na = _fisher(ori.dip_dd_to_normal(32, 108), 60.0, 150, rng)
    nb = _fisher(ori.dip_dd_to_normal(66, 114), 60.0, 150, rng)
    n = np.concatenate([na, nb])
    area = rng.uniform(0.2, 1.5, len(n))
    dip = np.array([ori.normal_to_dip_dd(v)[0] for v in na])
    init = np.concatenate([np.where(dip < 28, 2, 0), np.full(len(nb), 1)])  # set 2: the candidate
    truth = ori.orientation_tensor_mean(na, area[:len(na)])
    kw = dict(iterations=30, background=0.05, merge_spread=0.0)
    _, split = mixture_planes(n, area, init, 25.0, **kw)
    assert np.isfinite(split[:, 0]).sum() == 3
    lab, means = mixture_planes(n, area, init, 25.0, tentative=np.array([False, False, True]), **kw)
    assert np.isfinite(means[:, 0]).sum() == 2 and np.isnan(means[2, 0])
    assert ori.axial_angle_deg(means[0], truth) < 1.5
    assert (lab[:len(na)] == 0).mean() > 0.9


def test_surface_patch_share_flags_small_planes_along_the_wall_only():
    """A smooth-blasted wall (x = 0, 10 x 3 m) with small flat bits along it (set 0), small
    joints cutting it at 40 deg (set 1) and one large face along it (set 2): only set 0's
    planes are wall texture."""
    from compute.joints import surface_patch_share, surface_patches

    rng = np.random.default_rng(2)
    y, z = np.meshgrid(np.arange(0, 10, 0.02), np.arange(0, 3, 0.02))
    wall = np.c_[rng.normal(0, 0.005, y.size), y.ravel(), z.ravel()]
    cen = np.c_[np.zeros(12), rng.uniform(1, 9, 12), rng.uniform(0.5, 2.5, 12)]
    wall_n, oblique = np.array([1.0, 0, 0]), ori.unit(np.array([np.cos(np.radians(40)), np.sin(np.radians(40)), 0]))
    normals = np.array([ori.unit(wall_n + rng.normal(0, 0.03, 3)) for _ in range(5)]
                       + [ori.unit(oblique + rng.normal(0, 0.03, 3)) for _ in range(5)] + [wall_n, wall_n])
    areas = np.r_[rng.uniform(0.05, 0.12, 10), 0.9, 1.2]
    labels = np.r_[np.zeros(5), np.ones(5), 2, 2].astype(int)
    share = surface_patch_share(surface_patches(wall, cen, normals, areas), labels, 3)
    assert share[0] == 1.0 and share[1] == 0.0 and share[2] == 0.0


def test_surface_patch_area_share_keeps_a_set_with_many_patches_and_large_faces():
    """Bedding drive 305's case: a real set parallel to the excavation surface where the
    drive's shoulder cuts it has many small patches along the surface (34 % of its planes)
    but most of its area on large faces; a wall-texture set has both. The area share tells
    them apart; with areas None it is the count share."""
    from compute.joints import surface_patch_share

    patch = np.array([1, 1, 1, 0, 0, 0, 0, 1, 1, 1, 0, 0], bool)
    labels = np.array([0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, -1])
    areas = np.array([0.1, 0.1, 0.1, 2.0, 1.5, 0.5, 0.8, 0.1, 0.1, 0.1, 0.2, 5.0])
    count = surface_patch_share(patch, labels, 3)
    area = surface_patch_share(patch, labels, 3, areas)
    assert np.allclose(count, [3 / 7, 3 / 4, 0.0]) and np.allclose(area, [0.3 / 5.1, 0.3 / 0.5, 0.0])


def _assign_nearest(n, means):
    return np.argmax(np.abs(n @ np.array(means).T), axis=1)


def test_intermediate_pass_area_from_the_plane_cells_equals_the_outline_area():
    from compute.joints import set_planes

    xyz, _, _, means = facets(PAPER[:1], n_per_set=3, step=0.02)
    p = xyz - xyz.min(axis=0)
    pn = np.tile(means[0], (len(p), 1))
    for method in ("cells", "concave"):
        cfg = JointPlanesConfig(outline=method)
        full = set_planes(p, means[0], cfg, 0.06, 50, 0.02, pn=pn, sigma=0.002)
        quick = set_planes(p, means[0], cfg, 0.06, 50, 0.02, pn=pn, sigma=0.002, outline=False)
        assert len(full) == len(quick) == 3
        for f, g in zip(full, quick):
            assert f.outline is not None and g.outline is None
            if method == "cells":  # the same cells: the same area
                assert g.area == f.area
            assert abs(g.area - f.area) / f.area < 0.1  # 1.4 m squares


def _busy(_args):
    import time

    t = time.time()
    while time.time() - t < 20:
        pass
    return []


def _daemonic_pool_parent():
    import compute.joints as J

    J._set_planes_job = _busy  # a long stand-in job
    arrays = (np.zeros((1, 3)), np.zeros((1, 3)))
    with J._SetPool(2, arrays, min_parallel=0) as pool:  # inside a daemonic process, like a service worker
        list(pool.map_sets({0: ([0],), 1: ([0],)}, lambda: None))


def test_plane_workers_start_in_a_daemonic_process_and_die_with_it():
    import multiprocessing as mp
    import os
    import signal
    import time

    parent = mp.get_context("fork").Process(target=_daemonic_pool_parent, daemon=True)
    parent.start()
    kids: list[str] = []
    deadline = time.time() + 10
    while len(kids) < 2 and time.time() < deadline:
        time.sleep(0.2)
        kids = [k for k in os.listdir("/proc") if k.isdigit() and _ppid(k) == parent.pid]
    assert len(kids) == 2 and parent.is_alive()  # the pool started (daemon flag lifted)
    os.kill(parent.pid, signal.SIGKILL)
    parent.join()
    deadline = time.time() + 5
    while any(_alive(k) for k in kids) and time.time() < deadline:
        time.sleep(0.1)
    assert not any(_alive(k) for k in kids)


def _ppid(pid: str) -> int:
    try:
        return int(open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[1])
    except (OSError, IndexError, ValueError):
        return -1


def _alive(pid: str) -> bool:
    try:
        return open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def test_assign_kernel_equals_reference():
    """The parallel nearest-mean kernel gives the numpy labels, -1 beyond the angle included."""
    from compute.joints import _assign, _assign_reference

    rng = np.random.default_rng(12)
    n = ori.unit(rng.normal(size=(150_000, 3)))
    means = np.array([ori.dip_dd_to_normal(d, a) for d, a in PAPER])
    for angle in (10.0, 25.0, 90.0):
        fast, ref = _assign(n, means, angle), _assign_reference(n, means, angle)
        assert fast.dtype == ref.dtype == np.int32 and np.array_equal(fast, ref)
        assert (ref == -1).any() == (angle < 90)


@pytest.mark.parametrize("spread", [1.0, 400.0])  # dense cell keys (bincount) and sparse ones (unique)
def test_cell_purity_equals_a_plain_count_per_cell(spread):
    from compute.joints import cell_purity

    rng = np.random.default_rng(5)
    p = np.c_[rng.uniform(0, spread, (3000, 2)), rng.normal(0, 0.01, 3000)]
    p[:50, :2] = rng.uniform(0, 0.2, (50, 2))  # a dense corner
    c, n, cell, reach = np.zeros(3), np.array([0, 0, 1.0]), 0.08, 0.03
    inl = np.flatnonzero(np.abs(p[:, 2]) <= 0.006)
    got = cell_purity(p, inl, c, n, cell, reach)
    e1, e2 = ori.plane_basis(n)
    near = np.abs((p - c) @ n) <= reach
    cells = {}
    for i in np.flatnonzero(near):
        k = (int(np.floor((p[i] - c) @ e1 / cell)), int(np.floor((p[i] - c) @ e2 / cell)))
        cells.setdefault(k, []).append(i)
    is_in = np.isin(np.arange(len(p)), inl)
    want = []
    for i in inl:
        k = (int(np.floor((p[i] - c) @ e1 / cell)), int(np.floor((p[i] - c) @ e2 / cell)))
        want.append(is_in[cells[k]].mean())
    assert np.allclose(got, want, rtol=0, atol=1e-12)


def _patch(size_uv, radius_m, rng, n=3000, noise_m=0.002, along_u=True):
    """n points (uv (n, 2), h (n,)) on a size_uv (2,) m patch bent about one axis with
    ``radius_m`` (inf: flat), plus Gaussian noise."""
    uv = rng.uniform(-0.5, 0.5, (n, 2)) * np.asarray(size_uv)
    x = uv[:, 0] if along_u else uv[:, 1]
    h = np.zeros(n) if np.isinf(radius_m) else x * x / (2 * radius_m)
    return uv, h + rng.normal(0, noise_m, n)


def test_curved_tells_shotcrete_over_the_arch_from_a_flat_face():
    """Flat faces with 2 mm noise are no curve; shotcrete over the arched back (radius
    2.8 m) is, on a 1 m patch by its 45 mm sagitta, and on a 0.4 m one (7 mm, under
    max_bow_m) only with the radius test; a gently warped face (radius 20 m, 6 mm over
    1 m) is kept. A long, narrow flat face bends by noise only in each direction."""
    from compute.joints import bow, curved

    rng = np.random.default_rng(5)
    on = (0.03, 5.0, 1.5 * 0.002)
    for size in [(1.0, 1.0), (0.6, 0.4), (0.25, 0.2)]:
        uv, h = _patch(size, np.inf, rng)
        assert not curved(uv, h, 0.03) and not curved(uv, h, *on), size
    for size in [(2.4, 0.3), (0.3, 2.4)]:
        assert bow(*_patch(size, np.inf, rng))[2].max() < 0.002, size
    extent, k, sag = bow(*_patch((1.0, 1.0), 2.8, rng))
    assert abs(np.abs(k).max() - 1 / 2.8) < 0.02 and abs(sag.max() - 0.125 / 2.8) < 0.003
    assert abs(extent - 0.125 / 2.8) < 0.005
    arch = _patch((1.0, 1.0), 2.8, rng)
    assert curved(*arch, 0.03) and curved(*arch, *on)
    small = _patch((0.4, 0.3), 2.8, rng, along_u=False)  # bent across v, the short side
    assert bow(*small)[0] < 0.03 and not curved(*small, 0.03) and curved(*small, *on)
    assert not curved(*_patch((1.0, 0.6), 20.0, rng), *on)
    assert bow(np.zeros((5, 2)), np.zeros(5))[0] == 0.0  # too few points: no bend


def test_split_at_seams_parts_exposures_of_one_joint_and_keeps_a_face_whole():
    """Two coplanar 1 m faces 8 cm apart (a strip of broken rock between) are two planes
    at a 2.5 cm link; a face with 1.5 cm gaps in it stays one, and small pieces beside a
    face join it."""
    from compute.joints import PlaneFit, fit_plane, split_at_seams

    rng = np.random.default_rng(6)
    g = np.arange(0, 1.0, 0.01)
    u, v = (a.ravel() for a in np.meshgrid(g, g))
    face = np.c_[u, v, rng.normal(0, 0.001, u.size)]
    two = np.concatenate([face, face + [1.08, 0, 0]])
    c, nrm, rms = fit_plane(two)
    out = split_at_seams(two, PlaneFit(np.arange(len(two)), c, nrm, rms), 0.025, 200)
    assert sorted(len(f.idx) for f in out) == [len(face), len(face)]
    assert all(abs(f.centroid[0] - x) < 0.01 for f, x in zip(sorted(out, key=lambda f: f.centroid[0]), (0.495, 1.575)))
    gappy = face[(np.floor(u / 0.25) % 2 == 0) | (u % 0.25 < 0.235)]  # 1.5 cm gaps every 25 cm
    scrap = np.c_[rng.uniform(1.03, 1.05, 20), rng.uniform(0, 0.1, 20), np.zeros(20)]  # 20 points 4 cm off
    pts = np.concatenate([gappy, scrap])
    c, nrm, rms = fit_plane(pts)
    out = split_at_seams(pts, PlaneFit(np.arange(len(pts)), c, nrm, rms), 0.025, 200)
    assert len(out) == 1 and len(out[0].idx) == len(pts)


def test_plane_hypothesis_and_inlier_kernels_equal_their_references():
    from compute.joints import (hypothesis_counts, hypothesis_counts_reference, plane_inliers,
                                plane_inliers_reference)

    rng = np.random.default_rng(8)
    p = rng.uniform(-1, 1, (5000, 3)) * [1, 1, 0.02]  # a rough slab: many points near z = 0
    n = ori.unit(np.c_[rng.normal(0, 0.2, (5000, 2)), np.ones(5000)] * rng.choice([-1, 1], (5000, 1)))
    hyp, ev = rng.choice(5000, 48, replace=False), rng.choice(5000, 4000, replace=False)
    ref = hypothesis_counts_reference(p, n, hyp, ev, 0.008, np.cos(np.radians(20)))
    assert ref.min() > 0 and ref.max() < 4000
    assert np.array_equal(hypothesis_counts(p, n, hyp, ev, 0.008, np.cos(np.radians(20))), ref)
    c, m = p[hyp[0]], ori.unit(np.array([0.05, -0.02, 1.0]))
    ref = plane_inliers_reference(p, n, c, m, 0.008, np.cos(np.radians(20)))
    assert 0 < ref.sum() < len(p)
    assert np.array_equal(plane_inliers(p, n, c, m, 0.008, np.cos(np.radians(20))), ref)


def test_fit_plane_equals_its_reference():
    from compute.joints import fit_plane, fit_plane_reference

    rng = np.random.default_rng(9)
    for m, tilt in [(3, 0.0), (40, 0.3), (5000, -2.0)]:
        p = rng.normal(size=(m, 3)) * [1.0, 0.6, 0.01]
        p[:, 2] += tilt * p[:, 0]
        p += [402310.0, 7005120.0, -1240.0]  # mine-grid magnitudes: centring keeps precision
        (c, n, rms), (cr, nr, rmsr) = fit_plane(p), fit_plane_reference(p)
        assert np.allclose(c, cr, rtol=0, atol=1e-9) and n[2] >= 0
        assert np.allclose(n, nr, rtol=0, atol=1e-9) and rms == pytest.approx(rmsr, rel=1e-9, abs=1e-12)


def test_edge_sharpness_tells_a_joint_face_from_a_sprayed_one():
    """A flat top bounded by 40 deg slopes: bare (a joint face ending at block edges) and
    with its edges rounded at 5 cm (as a sprayed liner is): the surface along the first
    outline is far more curved than the face, along the second barely; and the features
    of both are computed as the pipeline does (support radius 6 cm, 2 mm noise)."""
    from compute.features import compute_features
    from compute.joints import PlaneFit, edge_sharpness, fit_plane, outline_cells
    from scipy.ndimage import gaussian_filter

    step, t = 0.0125, np.tan(np.radians(40))
    g = np.arange(-1.0, 1.0 + step / 2, step)
    U, V = np.meshgrid(g, g, indexing="ij")
    top = -t * np.maximum(np.maximum(np.abs(U), np.abs(V)) - 0.4, 0)
    rng = np.random.default_rng(5)
    out = []
    for z in (top, gaussian_filter(top, 0.05 / step, mode="nearest")):
        xyz = np.c_[U.ravel(), V.ravel(), z.ravel() + rng.normal(0, 0.002, z.size)]
        curv = compute_features(xyz, 0.06).curvature
        idx = np.flatnonzero((np.maximum(np.abs(xyz[:, 0]), np.abs(xyz[:, 1])) < 0.36) & (curv < 0.02))
        c, n, _ = fit_plane(xyz[idx])
        outline, _ = outline_cells(xyz[idx, :2], 0.015)
        fit = PlaneFit(idx, c, n, 0.0, outline=np.c_[outline, np.full(len(outline), c[2])])
        sharp, own = edge_sharpness(xyz, curv, [fit], 0.06, sample_share=1.0)
        out.append(sharp[0])
        assert own[0] < 0.01
    lim = JointPlanesConfig().min_edge_sharpness  # 3.5: bare 6.9, rounded 1.9
    assert out[0] > 1.5 * lim and out[1] < lim / 1.5, out


def test_rounded_share_counts_unmeasured_and_noisy_planes_as_not_rounded():
    from compute.joints import rounded_share

    sharp = np.array([1.5, 1.5, np.nan, 10.0, 1.2, 1.8])
    own = np.array([0.003, 0.003, np.nan, 0.003, 0.02, 0.003])  # plane 4: too noisy to tell
    areas = np.array([1.0, 1.0, 2.0, 4.0, 1.0, 3.0])
    labels = np.array([0, 0, 0, 1, 1, -1])
    share = rounded_share(sharp, own, areas, labels, 2, 2.5, 0.01)
    assert np.allclose(share, [0.5, 0.0])


@pytest.mark.slow
def test_all_shotcrete_drive_gives_no_sets_and_says_why(tmp_path):
    """A simulated drive sprayed all over (``shotcrete_fraction`` 1) by a liner that rounds
    its edges (``shotcrete_round_m`` 0.05): over the blocks it keeps their faces, but not
    their edges, so no set."""
    from compute.pipeline import default_config, run_pipeline
    from compute.plyio import write_ply
    from compute.synthetic.config import SimConfig
    from compute.synthetic.simulate import simulate

    sim = simulate(SimConfig.small(seed=7, shotcrete_fraction=1.0, shotcrete_round_m=0.05))
    p = tmp_path / "scan.ply"
    write_ply(p, {"x": sim.xyz[:, 0], "y": sim.xyz[:, 1], "z": sim.xyz[:, 2]})
    cfg = default_config()
    for name in ("bolts", "assessment", "reports", "usd"):
        getattr(cfg, name).enabled = False
    r, _ = run_pipeline(p, None, cfg, stop_after="joint_planes")
    assert r.sets == [] and r.planes == []
    assert any("end in rounded edges" in m for m in r.messages), r.messages
    assert any("no joint sets" in m for m in r.messages)


def test_pole_clustering_runs_hdbscan_on_one_thread_and_restores_the_count(monkeypatch):
    """fast_hdbscan's parallel tree build breaks ties differently from run to run (the demo
    sample gave other labels in 1 run of 6, and 221 instead of 223 planes), so
    ``joints.hdbscan_labels`` runs it on one numba thread and then gives the caller's thread
    count back; the labels are HDBSCAN's own."""
    import fast_hdbscan
    import numba

    from compute.joints import axial_embedding, hdbscan_labels

    seen = []
    real = fast_hdbscan.HDBSCAN

    class Spy(real):
        def fit_predict(self, X, y=None):
            seen.append(numba.get_num_threads())
            return super().fit_predict(X)

    monkeypatch.setattr(fast_hdbscan, "HDBSCAN", Spy)
    rng = np.random.default_rng(5)
    n = np.concatenate([ori.unit(m + 0.05 * rng.standard_normal((400, 3))) for m in
                        (np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.1]))])
    before = numba.get_num_threads()
    lab = hdbscan_labels(n, 50, 10, "eom")
    assert seen == [1] and numba.get_num_threads() == before
    assert lab.max() + 1 == 2
    expect = real(min_cluster_size=50, min_samples=10, cluster_selection_method="eom").fit_predict(axial_embedding(n))
    np.testing.assert_array_equal(lab, expect)
