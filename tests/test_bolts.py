"""Bolt identification on tiny hand-built scenes: a rough rock surface with bolts (bar,
plate, nut) sampled like a dense scan. Real computations throughout; no training here
beyond a few optimiser steps on one batch."""
from __future__ import annotations

import numpy as np
import pytest

from compute.config import BoltsConfig
from compute.orientation import axial_angle_deg, plane_basis, unit


# ---- scene ---------------------------------------------------------------------------------
def _frame(axis):
    a = unit(np.asarray(axis, float))
    return (a, *plane_basis(a))


def _cylinder(rng, p0, axis, length, radius, spacing):
    a, u, v = _frame(axis)
    n = max(int(2 * np.pi * radius * length / spacing**2), 8)
    s = rng.uniform(0, length, n)
    th = rng.uniform(0, 2 * np.pi, n)
    return p0 + np.outer(s, a) + radius * (np.outer(np.cos(th), u) + np.outer(np.sin(th), v))


def _disc(rng, centre, normal, radius, spacing, dome=0.0):
    a, u, v = _frame(normal)
    n = max(int(np.pi * radius**2 / spacing**2), 8)
    r = radius * np.sqrt(rng.uniform(0, 1, n))
    th = rng.uniform(0, 2 * np.pi, n)
    h = dome * (1 - (r / radius) ** 2)
    return centre + np.outer(r * np.cos(th), u) + np.outer(r * np.sin(th), v) + np.outer(h, a)


def surface_z(x, y):
    """Rock surface height of the test roof: gently rough, 3 m up."""
    return 3.0 + 0.03 * np.sin(3.1 * x) * np.cos(2.3 * y) + 0.01 * np.sin(11 * x + 7 * y)


def make_roof(rng, size=1.6, spacing=0.006, noise=0.002):
    """Roof points (z = surface_z) over [0, size]^2, jittered grid, range noise."""
    g = np.arange(0, size, spacing)
    x, y = np.meshgrid(g, g)
    x = x.ravel() + rng.uniform(-spacing / 2, spacing / 2, x.size)
    y = y.ravel() + rng.uniform(-spacing / 2, spacing / 2, y.size)
    z = surface_z(x, y) + rng.normal(0, noise, x.size)
    return np.stack([x, y, z], 1)


def make_bolt(rng, collar, axis_into_rock, exposed, spacing=0.004):
    """(bar points, plate+nut points) of a bolt whose bar leaves the rock at ``collar``."""
    a = unit(axis_into_rock)
    head = collar - a * exposed
    bar = _cylinder(rng, head, a, exposed, 0.011, spacing)
    plate = _disc(rng, collar - a * 0.006, -a, 0.075, spacing, dome=-0.01)
    nut = _cylinder(rng, collar - a * 0.04, a, 0.03, 0.02, spacing)
    bar = bar[(bar - collar) @ (-a) > 0.045]  # the plate and nut cover the bar's root
    return bar, np.concatenate([plate, nut])


def roof_scene(rng, bolts):
    """Roof + bolts. bolts: list of (x, y, axis, exposed). Returns xyz (M, 3), cls (M,)
    with 0 rock, 3 bar, 4 plate/nut, and the GT list of (collar, axis, exposed)."""
    pts, cls, gt = [make_roof(rng)], [None], []
    for x, y, axis, exposed in bolts:
        collar = np.array([x, y, surface_z(x, y)])
        bar, pn = make_bolt(rng, collar, axis, exposed)
        pts += [bar, pn]
        cls += [3, 4]
        gt.append((collar, unit(axis), exposed))
    cls[0] = 0
    lab = np.concatenate([np.full(len(p), c) for p, c in zip(pts, cls)])
    return np.concatenate(pts), lab, gt


def processed(xyz):
    """Voxel centroids at 0.02 m and their curvature and linearity (the pipeline's processed
    cloud) -> (cent, curv, lin)."""
    from compute.features import compute_features
    from compute.preprocess import voxel_grid

    cent, _, _ = voxel_grid(xyz, 0.02)
    f = compute_features(cent, 0.058)
    return cent, f.curvature, f.linearity


def tilt(deg, azimuth_deg=0.0):
    """Unit axis into the roof (+z) tilted by ``deg`` towards ``azimuth_deg``."""
    t, az = np.radians(deg), np.radians(azimuth_deg)
    return np.array([np.sin(t) * np.sin(az), np.sin(t) * np.cos(az), np.cos(t)])


BOLTS = [(0.4, 0.4, tilt(0), 0.12), (1.2, 0.5, tilt(40, 90), 0.2), (0.6, 1.2, tilt(15, 200), 0.07)]


@pytest.fixture(scope="module")
def scene():
    rng = np.random.default_rng(7)
    xyz, cls, gt = roof_scene(rng, BOLTS)
    cent, curv, lin = processed(xyz)
    return xyz, cls, gt, cent, curv, lin


# ---- candidates and ROIs -------------------------------------------------------------------
@pytest.mark.parametrize("prefilter", [False, True])
def test_candidates_cover_every_bar_point(scene, prefilter):
    """The paper's path (curvature components) covers every bar point; the bar-piece
    prefilter covers every bar standing >= 10 cm out (not the 7 cm stub, whose 2.5 cm of
    bar above the nut is no free-standing bar) with at most one ROI per bolt."""
    from compute.bolts.stage import candidates_and_rois

    xyz, cls, gt, cent, curv, lin = scene
    cfg = BoltsConfig(prefilter=prefilter)
    cidx, rois = candidates_and_rois(cent, curv, xyz, cfg, lin)
    assert 0 < len(cidx) < 0.2 * len(cent)
    covered = np.zeros(len(xyz), bool)
    covered[rois.pool_idx] = True
    bar = cls == 3
    if prefilter:
        assert len(rois) <= len(gt)
        for collar, axis, exposed in gt:
            mine = bar & (np.linalg.norm(xyz - collar, axis=1) < 0.3)
            if exposed >= 0.1:
                assert covered[mine].mean() >= 0.99
    else:
        assert covered[bar].mean() >= 0.99
    # every ROI member lies within the ROI radius of its centre
    for r, m in enumerate(rois.members):
        d = np.linalg.norm(rois.pool_xyz[m] - rois.centres[r], axis=1)
        assert d.max() <= cfg.roi_radius_m + 1e-9


def test_prefilter_keeps_a_bar_and_rejects_a_rock_step():
    """A 6 cm rock step (30 cm long) gives a linear ridge of processed points as straight as a bar, but
    the rock continues beside it; the bar stands free. Only the bar's piece is kept."""
    from compute.bolts.prefilter import bar_pieces

    rng = np.random.default_rng(2)
    g = np.arange(0, 1.2, 0.006)
    x, y = [a.ravel() + rng.uniform(-0.003, 0.003, a.size) for a in np.meshgrid(g, g)]
    z = 3.0 + np.where((x > 0.8) & (y > 0.45) & (y < 0.75), 0.06, 0.0)  # a 6 cm step along y at x = 0.8
    rock = np.stack([x, y, z], 1)
    riser = np.stack([np.full(1500, 0.8), rng.uniform(0.45, 0.75, 1500), rng.uniform(3.0, 3.06, 1500)], 1)
    bar, pn = make_bolt(rng, np.array([0.35, 0.6, 3.0]), [0, 0, 1.0], 0.2)
    full = np.concatenate([rock, riser, bar, pn])
    cent, _, lin = processed(full)
    pc = bar_pieces(cent, lin, full, BoltsConfig(bar_max_surface_angle_deg=90))  # the shell test alone
    kept = pc.centre[pc.keep]
    assert len(kept) == 1
    assert np.linalg.norm(kept[0, :2] - [0.35, 0.6]) < 0.03
    # the step's edges made straight pieces that passed the shape test and were rejected
    # only by the full-resolution shell test
    on_step = (pc.core[:, 0] >= 0) & (pc.centre[:, 0] > 0.75)
    assert on_step.sum() >= 2 and not pc.keep[on_step].any()
    # they also run along the roof: the default surface-angle test rejects them first
    pc2 = bar_pieces(cent, lin, full, BoltsConfig())
    assert np.array_equal(pc2.centre[pc2.keep], kept)
    assert (pc2.surface_angle[on_step] > 65).all()


def test_prefilter_counts_the_points_outlier_removal_dropped():
    """Two identical bars; beside the second lie sparse returns (a grazing surface, mixed
    pixels) that outlier removal dropped. Counted (``bar_count_removed``, the default) they
    fill its shell and it is rejected; the counts equal those over the undivided cloud, on
    both the grid and the KD-tree path."""
    from scipy.spatial import cKDTree

    from compute.bolts.prefilter import bar_pieces

    rng = np.random.default_rng(9)
    g = np.arange(0, 1.2, 0.006)
    x, y = [a.ravel() + rng.uniform(-0.003, 0.003, a.size) for a in np.meshgrid(g, g)]
    rock = np.stack([x, y, np.full(x.size, 3.0)], 1)
    b1, p1 = make_bolt(rng, np.array([0.3, 0.6, 3.0]), [0, 0, 1.0], 0.2)
    b2, p2 = make_bolt(rng, np.array([0.9, 0.6, 3.0]), [0, 0, 1.0], 0.2)
    full = np.concatenate([rock, b1, p1, b2, p2])
    th, r, h = rng.uniform(0, 2 * np.pi, 400), rng.uniform(0.035, 0.055, 400), rng.uniform(2.8, 2.98, 400)
    removed = np.stack([0.9 + r * np.cos(th), 0.6 + r * np.sin(th), h], 1)
    cent, _, lin = processed(full)
    cfg = BoltsConfig()
    alone = bar_pieces(cent, lin, full, cfg)
    assert len(alone.centre[alone.keep]) == 2
    got = bar_pieces(cent, lin, full, cfg, removed_xyz=removed)
    kept = got.centre[got.keep]
    assert len(kept) == 1 and np.linalg.norm(kept[0, :2] - [0.3, 0.6]) < 0.03
    whole = np.concatenate([full, removed])
    both = bar_pieces(cent, lin, whole, cfg)
    tree = bar_pieces(cent, lin, full, cfg, full_tree=cKDTree(full), removed_xyz=removed)
    for a in (both, tree):
        for k in ("core", "shell", "caps", "keep"):
            np.testing.assert_array_equal(getattr(got, k), getattr(a, k))
    assert bar_pieces(cent, lin, whole, cfg, full_tree=cKDTree(whole)).keep.tolist() == got.keep.tolist()
    off = bar_pieces(cent, lin, full, BoltsConfig(bar_count_removed=False), removed_xyz=removed)
    np.testing.assert_array_equal(off.keep, alone.keep)


def test_prefilter_rejects_a_piece_whose_line_runs_on():
    """A free-standing wire (a cable span) whose processed points are linear over only
    15 cm passes the shape, core and shell tests like a bar, but at full resolution its
    line continues beyond both ends of the piece: the end caps reject it. The bar's head
    ends free and is kept."""
    from compute.bolts.prefilter import bar_pieces

    rng = np.random.default_rng(6)
    g = np.arange(0, 1.2, 0.006)
    x, y = [a.ravel() + rng.uniform(-0.003, 0.003, a.size) for a in np.meshgrid(g, g)]
    rock = np.stack([x, y, np.full(x.size, 3.0)], 1)
    wire = _cylinder(rng, np.array([0.75, 0.1, 2.85]), [0, 1.0, 0], 1.0, 0.011, 0.004)  # 15 cm below the roof
    bar, pn = make_bolt(rng, np.array([0.3, 0.6, 3.0]), [0, 0, 1.0], 0.2)
    full = np.concatenate([rock, wire, bar, pn])
    cent, _, lin = processed(full)
    on_wire = np.abs(cent[:, 2] - 2.85) < 0.03
    lin = np.where(on_wire & ((cent[:, 1] < 0.5) | (cent[:, 1] > 0.65)), 0.0, lin)  # linear over 15 cm only
    pc = bar_pieces(cent, lin, full, BoltsConfig(bar_max_surface_angle_deg=90))  # the end caps alone
    kept = pc.centre[pc.keep]
    assert len(kept) == 1 and np.linalg.norm(kept[0, :2] - [0.3, 0.6]) < 0.03
    w = np.flatnonzero((np.abs(pc.centre[:, 2] - 2.85) < 0.03) & (pc.core[:, 0] >= 0))
    assert len(w) == 1
    shell_ratio = np.min(pc.shell[w[0]] / np.maximum(pc.core[w[0]], 1))
    assert pc.core[w[0]].sum() >= 15 and shell_ratio <= 0.1  # bar-like but for its ends
    assert pc.caps[w[0]].min() > 20 and not pc.keep[w[0]]
    b = np.flatnonzero(pc.keep)[0]
    assert pc.caps[b].min() == 0
    # the wire also lies along the roof, 90 deg from its normal: the surface-angle test
    # alone rejects it before any full-resolution count, and keeps the bar (~0 deg)
    pc = bar_pieces(cent, lin, full, BoltsConfig())
    assert np.flatnonzero(pc.keep).tolist() == [b]
    assert pc.surface_angle[b] < 10 and pc.surface_angle[w[0]] > 80 and pc.core[w[0], 0] == -1


def test_prefilter_splits_a_bar_joined_to_mesh_wire():
    """Mesh wire pressed onto the rock under the plate joins the bar's linear points into one
    crooked piece, which fails the shape test; cut into straight segments, the bar's
    segment passes every test (the wire's lie in the rock surface) and is kept."""
    from compute.bolts.prefilter import bar_pieces

    rng = np.random.default_rng(8)
    g = np.arange(0, 1.2, 0.006)
    x, y = [a.ravel() + rng.uniform(-0.003, 0.003, a.size) for a in np.meshgrid(g, g)]
    rock = np.stack([x, y, np.full(x.size, 3.0)], 1)
    bar, pn = make_bolt(rng, np.array([0.6, 0.6, 3.0]), [0, 0, 1.0], 0.22)
    wire = _cylinder(rng, np.array([0.1, 0.6, 2.9972]), [1.0, 0, 0], 1.0, 0.0028, 0.002)  # 5.6 mm, on the rock
    full = np.concatenate([rock, bar, pn, wire])
    cent, _, lin = processed(full)
    near = np.linalg.norm(cent[:, :2] - [0.6, 0.6], axis=1) < 0.03
    on_wire = (np.abs(cent[:, 1] - 0.6) < 0.015) & (cent[:, 2] < 3.01)
    lin = np.where(near | on_wire, 1.0, 0.0)  # bar and wire linear, touching at the plate
    whole = bar_pieces(cent, lin, full, BoltsConfig(bar_split=False))
    assert not whole.keep.any()  # one crooked piece (bar + wire): too long for a bar
    pc = bar_pieces(cent, lin, full, BoltsConfig())
    kept = pc.centre[pc.keep]
    assert len(kept) == 1 and np.linalg.norm(kept[0, :2] - [0.6, 0.6]) < 0.03
    assert abs(pc.axis[pc.keep][0, 2]) > 0.95


def test_split_lines_kernel_equals_the_reference():
    """The numba ``split_lines`` gives the plain loop's segments on pieces of bars, bent
    wires, crossing lines and scatter."""
    from compute.bolts.kernel import split_lines
    from compute.bolts.prefilter import LINE_HYPOTHESES, split_lines_reference

    rng = np.random.default_rng(9)
    pieces = []
    for k in range(40):
        parts = []
        for _ in range(rng.integers(1, 4)):
            d = unit(rng.normal(size=3))
            t = rng.uniform(0, rng.uniform(0.05, 0.6), rng.integers(3, 60))
            parts.append(rng.uniform(-0.3, 0.3, 3) + np.outer(t, d) + rng.normal(0, 0.004, (len(t), 3)))
        if k % 5 == 0:
            parts.append(rng.uniform(-0.3, 0.3, (20, 3)))
        pieces.append(np.concatenate(parts))
    pts = np.concatenate(pieces)
    lens = np.array([len(p) for p in pieces])
    end = np.cumsum(lens)
    start = end - lens
    ref = split_lines_reference(pts, start, end, 0.012, 3, 0.05, 4)
    got = np.full(len(pts), -1, np.int64)
    n = split_lines(pts, start, end, 0.012, 3, 0.05, 4, LINE_HYPOTHESES, got)
    assert n == ref.max() + 1 > 40 and np.array_equal(got, ref)


def test_surface_angles_equal_the_kd_tree_reference():
    from compute.bolts.prefilter import surface_angles, surface_angles_reference

    rng = np.random.default_rng(10)
    roof = make_roof(rng, size=1.6, spacing=0.02)
    centre = np.c_[rng.uniform(0, 1.6, (50, 2)), np.full(50, 2.9)]
    centre[-1] = [5.0, 5.0, 5.0]  # nothing near: nan in both
    axis = unit(rng.normal(size=(50, 3)))
    ref = surface_angles_reference(roof, centre, axis, 0.3)
    got = surface_angles(roof, centre, axis, 0.3)
    assert np.isnan(ref[-1]) and np.isnan(got[-1])
    assert np.allclose(got[:-1], ref[:-1], atol=1e-6)


def test_shell_counts_grid_equals_the_kd_tree_counts():
    """The numba cell-grid counts of core, shell and end caps equal the plain KD-tree
    ``shell_counts`` for segments of every length and direction among dense random points."""
    from scipy.spatial import cKDTree

    from compute.bolts.prefilter import shell_counts, shell_counts_grid

    rng = np.random.default_rng(8)
    full = rng.uniform(0, 1.5, (60000, 3))
    full[:20000, 2] = 0.7 + rng.normal(0, 0.01, 20000)  # a surface through the box
    centre = np.vstack([rng.uniform(0.1, 1.4, (200, 3)), [[-0.3, 0.5, 0.5]]])  # one beyond the points
    axis = rng.normal(size=(201, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    length = rng.uniform(0.0, 0.45, 201)
    ref = shell_counts(cKDTree(full), full, centre, axis, length, 0.02, (0.03, 0.06), (0.02, 0.08))
    got = shell_counts_grid(full, centre, axis, length, 0.02, (0.03, 0.06), (0.02, 0.08))
    for a, b in zip(ref, got):
        assert a.sum() > 300 and np.array_equal(a, b)


def test_piece_lines_equal_a_plain_loop():
    from compute.bolts.prefilter import piece_lines

    rng = np.random.default_rng(4)
    xyz = rng.normal(size=(300, 3)) * [0.1, 0.01, 0.01] + rng.integers(0, 5, (300, 1))
    comp = rng.integers(0, 7, 300)
    cnt, c, axis, length, rms = piece_lines(xyz, comp, 8)
    assert cnt[7] == 0 and length[7] == 0
    for k in range(7):
        p = xyz[comp == k]
        m = p.mean(0)
        d = np.linalg.svd(p - m)[2][0]
        t = (p - m) @ d
        r = np.linalg.norm(p - m - np.outer(t, d), axis=1)
        assert cnt[k] == len(p)
        assert np.allclose(c[k], m) and abs(abs(axis[k] @ d) - 1) < 1e-9
        assert np.isclose(length[k], np.ptp(t)) and np.isclose(rms[k], np.sqrt(np.mean(r ** 2)))


def test_near_cells_mask_equals_the_reference_and_misses_nothing():
    """The numba cell-table mask equals the numpy reference (per-centre reach, centres
    outside the points' box too) and holds every point within reach of a centre."""
    from scipy.spatial import cKDTree

    from compute.bolts.roi import _near_cells_mask, near_cells_mask_reference

    rng = np.random.default_rng(9)
    xyz = rng.uniform(0, 3, (20000, 3))
    centres = np.vstack([xyz[:30], [[-0.4, 1, 1], [3.5, 3.2, 0]]])
    reach = rng.uniform(0.05, 0.3, len(centres))
    for cell in (None, 0.05):
        m = _near_cells_mask(xyz, centres, reach, cell=cell)
        assert np.array_equal(m, near_cells_mask_reference(xyz, centres, reach, cell=cell))
        within = np.zeros(len(xyz), bool)
        for c, r in zip(centres, reach):
            within[cKDTree(xyz).query_ball_point(c, r)] = True
        assert m[within].all() and m.sum() < len(xyz)


def test_an_roi_gets_the_same_probabilities_whatever_other_rois_there_are(scene):
    """Each ROI draws its samples from its own generator (``infer.roi_rng``): two ROIs far
    apart, cut and segmented alone, in either order or together, get the same probabilities
    (with one generator for all of them, adding an ROI anywhere changed every later one's)."""
    from compute.bolts.infer import DEFAULT_WEIGHTS, cached_model, predict_pool
    from compute.bolts.roi import cut_rois

    xyz, _, gt = scene[:3]
    model, meta = cached_model(str(DEFAULT_WEIGHTS))
    n, vox = int(meta.get("n_points", 512)), float(meta.get("sample_voxel_m", 0.01))
    a, b = gt[0][0], gt[2][0]  # two collars
    assert np.linalg.norm(a - b) > 0.4  # the ROIs do not overlap

    def probs(centres, which):
        rois = cut_rois(xyz, np.array(centres), 0.15, 0.025)
        p = predict_pool(model, rois, n, vox)
        return dict(zip(map(tuple, rois.pool_xyz[rois.members[which]]), p[rois.members[which]]))

    alone = probs([a], 0)
    for other in (probs([b, a], 1), probs([a, b], 0)):  # batched float sums differ in the last bits
        assert other.keys() == alone.keys()
        assert max(abs(other[k] - alone[k]) for k in alone) < 1e-5
    assert max(alone.values()) > 0.5  # the bolt is there


def test_further_draws_go_only_to_bar_like_rois_and_match_the_plain_version(scene):
    """``inference_draws``: an ROI whose first draw has a point at ``redraw_min_prob`` is
    drawn again and its points take the mean of the draws; an ROI with nothing bar-like
    keeps its first draw. With the test at 0 every ROI is redrawn and the fast path equals
    ``predict_pool_reference``; with one draw, or a test no ROI passes, nothing changes."""
    from compute.bolts.infer import DEFAULT_WEIGHTS, cached_model, predict_pool, predict_pool_reference
    from compute.bolts.roi import cut_rois
    from compute.bolts.stage import segment
    from compute.errors import InputError

    xyz, _, gt = scene[:3]
    model, meta = cached_model(str(DEFAULT_WEIGHTS))
    n, vox = int(meta.get("n_points", 512)), float(meta.get("sample_voxel_m", 0.01))
    collars = np.array([g[0] for g in gt])
    spots = xyz[::997]
    bare = spots[np.linalg.norm(spots[:, None] - collars[None], axis=2).min(axis=1) > 0.5][0]  # rock only
    rois = cut_rois(xyz, np.array([gt[0][0], bare]), 0.15, 0.025)
    one = predict_pool(model, rois, n, vox)
    bolt, rock = rois.members[0], rois.members[1]
    assert one[bolt].max() > 0.5 and one[rock].max() < 0.2
    three = predict_pool(model, rois, n, vox, draws=3, redraw_min_prob=0.2)
    assert np.abs(three[bolt] - one[bolt]).max() > 1e-3  # drawn again: another mean
    assert np.array_equal(three[rock], one[rock])  # not bar-like: its one draw
    assert np.array_equal(predict_pool(model, rois, n, vox, draws=3, redraw_min_prob=1.01), one)
    assert np.allclose(predict_pool(model, rois, n, vox, draws=3, redraw_min_prob=0.0),
                       predict_pool_reference(model, rois, n, vox, draws=3), atol=1e-6)
    assert np.array_equal(predict_pool_reference(model, rois, n, vox), one)
    assert np.array_equal(segment(rois, BoltsConfig(method="dgcnn", inference_draws=3, redraw_min_prob=0.2)),
                          three)
    for bad in ({"inference_draws": 0}, {"redraw_min_prob": 1.5}):
        with pytest.raises(InputError):
            BoltsConfig(**bad).validate()


def test_sampling_seed_is_another_draw_and_evaluate_names_it(scene):
    """``bolts.sampling_seed`` reaches the ROI generators (same seed: same probabilities;
    another: another draw), and evaluate's ``dgcnn@K`` selects it."""
    from compute.bolts.evaluate import method_config
    from compute.bolts.roi import cut_rois
    from compute.bolts.stage import segment
    from compute.errors import InputError

    xyz, _, gt = scene[:3]
    rois = cut_rois(xyz, np.array([gt[0][0]]), 0.15, 0.025)
    cfg = BoltsConfig(method="dgcnn")
    p0 = segment(rois, cfg)
    assert np.array_equal(segment(rois, cfg), p0)
    p1 = segment(rois, method_config(cfg, "dgcnn@1"))
    assert method_config(cfg, "dgcnn@1").sampling_seed == 1 and np.abs(p1 - p0).max() > 1e-3
    assert method_config(cfg, "geometric").method == "geometric"
    for bad in ("geometric@1", "dgcnn@x", "cnn"):
        with pytest.raises(InputError, match="dgcnn@SEED"):
            method_config(cfg, bad)


def test_sample_roi_is_fixed_size_and_spread_evenly():
    """The network's per-ROI sample: exactly n indices; one per occupied voxel cell before any
    second point of a cell; every point once before any repeat."""
    from compute.bolts.roi import sample_roi

    rng = np.random.default_rng(0)
    # a dense patch (2000 points in one 1 cm cell) beside a sparse bar (40 points, 40 cells)
    dense = rng.uniform(0, 0.0099, (2000, 3))
    bar = np.c_[np.linspace(0.05, 0.445, 40), np.full(40, 0.005), np.full(40, 0.005)]
    xyz = np.vstack([dense, bar])
    cells = {tuple(c) for c in np.floor(xyz / 0.01).astype(int)}
    for n in (20, 41, 512):
        s = sample_roi(xyz, n, 0.01, rng)
        assert len(s) == n and s.min() >= 0 and s.max() < len(xyz)
        assert len(np.unique(s)) == n  # M >= n: no repeats
        got = {tuple(c) for c in np.floor(xyz[s] / 0.01).astype(int)}
        if n >= len(cells):
            assert got == cells  # every cell (so the whole bar) is in the sample
        else:
            assert len(got) == n  # fewer cells than asked for: one point per cell
    few = sample_roi(xyz[:5], 16, 0.01, rng)  # M < n: every point, then repeats
    assert len(few) == 16 and set(few) == set(range(5))




def test_cell_leaders_are_what_the_plain_row_unique_picks():
    """One int64 key per cell picks the same first point per cell, in the same order, as
    np.unique over the (M, 3) cell rows, negative coordinates and mine-grid offsets included."""
    from compute.bolts.roi import cell_leaders

    g = np.random.default_rng(3)
    for m, shift in ((3000, 0.0), (300, -7.3), (40, 402310.0)):
        xyz = g.normal(0, 0.06, (m, 3)) + shift
        perm = g.permutation(m)
        _, first = np.unique(np.floor(xyz[perm] / 0.01).astype(np.int64), axis=0, return_index=True)
        assert np.array_equal(cell_leaders(xyz, perm, 0.01), perm[first])


# ---- geometry ------------------------------------------------------------------------------
def test_geometry_of_true_bar_points(scene):
    from scipy.spatial import cKDTree

    from compute.bolts.geometry import bolt_geometry

    xyz, cls, gt, cent, curv, lin = scene
    tree = cKDTree(cent)
    bar_pts = xyz[cls == 3]
    from compute.neighbours import radius_components

    lab = radius_components(bar_pts, 0.03)
    assert lab.max() + 1 == len(gt)
    for collar, axis, exposed in gt:
        k = np.argmin([np.linalg.norm(bar_pts[lab == i].mean(0) - collar) for i in range(len(gt))])
        g = bolt_geometry(bar_pts[lab == k], cent, tree)
        assert g is not None
        assert float(axial_angle_deg(g.axis, axis)) < 2.0
        assert np.dot(g.axis, axis) > 0  # collar -> into the rock
        assert abs(g.exposed_length_m - exposed) < 0.012
        assert np.linalg.norm(g.collar - collar) < 0.03
        assert abs(g.radius_m - 0.011) < 0.002  # the 22 mm bar
        dev = float(axial_angle_deg(axis, [0, 0, 1]))
        assert abs(g.roof_deviation_deg - dev) < 4.0


def test_cylinder_fit_jacobian_and_solver_equal_the_plain_ones():
    from compute.bolts.geometry import _line_dist, fit_cylinder
    from compute.bolts.kernel import cylinder_residuals

    rng = np.random.default_rng(5)
    axis = unit([0.3, -0.2, 1.0])
    a, u, v = _frame(axis)
    # the visible half of a 22 mm bar, 12 cm, with 1.5 mm noise
    s = rng.uniform(0, 0.12, 60)
    th = rng.uniform(0, np.pi, 60)
    pts = np.outer(s, a) + 0.011 * (np.outer(np.cos(th), u) + np.outer(np.sin(th), v))
    pts += rng.normal(0, 0.0015, pts.shape)
    d0 = unit(axis + [0.1, 0.05, 0])
    bu, bv = plane_basis(d0)
    c0 = pts.mean(0)

    def res(x):  # plain residuals: distance to the axis minus the radius (fixed, or x[4])
        r = x[4] if len(x) == 5 else 0.011
        return _line_dist(pts, c0 + x[2] * bu + x[3] * bv, unit(d0 + x[0] * bu + x[1] * bv)) - r

    h = 1e-7
    for x in (np.array([0.02, -0.03, 0.004, -0.002]), np.array([-0.01, 0.02, 0.001, 0.003, 0.009])):
        K = len(x)
        r, J = np.empty(len(pts)), np.empty((len(pts), K))
        cylinder_residuals(pts, x, c0, d0, bu, bv, 0.011, K == 5, r, J)
        num = np.stack([(res(x + h * e) - res(x - h * e)) / (2 * h) for e in np.eye(K)], axis=1)
        assert np.allclose(r, res(x), atol=1e-12)
        assert np.allclose(J, num, atol=1e-6)
    # the fitted axis is the same with either solver, and the true one
    fast = fit_cylinder(pts, 0.011, [d0], c0)
    plain = fit_cylinder(pts, 0.011, [d0], c0, reference=True)
    assert float(axial_angle_deg(fast[1], plain[1])) < 0.05
    assert float(axial_angle_deg(fast[1], axis)) < 2.0


@pytest.mark.parametrize("radius", [0.006, 0.008, 0.011, 0.018])
def test_free_cylinder_fit_measures_the_bar_radius(radius):
    from compute.bolts.geometry import fit_line, fit_radius
    from compute.bolts.stage import _valid
    from compute.bolts.geometry import BoltGeom

    rng = np.random.default_rng(int(radius * 1e4))
    axis = unit([0.2, 0.1, 1.0])
    a, u, v = _frame(axis)
    s = rng.uniform(0, 0.12, 40)
    th = rng.uniform(0.2, 0.2 + np.pi, 40)  # the half a scanner sees
    pts = np.outer(s, a) + radius * (np.outer(np.cos(th), u) + np.outer(np.sin(th), v))
    pts += rng.normal(0, 0.001, pts.shape)
    c, d = fit_line(pts)
    r = fit_radius(pts, c, d)
    assert abs(r - radius) < 0.0015
    assert abs(r - fit_radius(pts, c, d, reference=True)) < 1e-4  # scipy's least_squares
    # the default keeps bars of 15 mm and more
    g = BoltGeom(c, c, c, d, 0.12, 0.0, d, len(pts), 0.01, r)
    assert _valid(g, BoltsConfig()) == (radius >= 0.0075)


def test_geometry_of_a_short_bolt_in_a_hollow():
    """A bolt whose 9 cm of bar stand inside a 12 cm deep hollow (overbreak) of the roof:
    the rock 0.75 m around lies nearer the drive than the bar, so that side is no guide to
    the collar; the bar's ends are (plate, nut and rock beyond the inner end), and the rock
    just outside the plate gives the collar, not the hollow's rim."""
    from scipy.spatial import cKDTree

    from compute.bolts.geometry import bolt_geometry

    rng = np.random.default_rng(5)
    g = np.arange(-0.8, 0.8, 0.006)
    x, y = [a.ravel() + rng.uniform(-0.003, 0.003, a.size) for a in np.meshgrid(g, g)]
    z = 3.0 + np.where(np.hypot(x, y) < 0.25, 0.12, 0.0) + rng.normal(0, 0.002, x.size)
    th = rng.uniform(0, 2 * np.pi, 4000)
    wall = np.c_[0.25 * np.cos(th), 0.25 * np.sin(th), 3.0 + rng.uniform(0, 0.12, 4000)]
    collar = np.array([0.0, 0.0, 3.12])
    bar, pn = make_bolt(rng, collar, [0, 0, 1.0], 0.09)
    cent, _, _ = processed(np.concatenate([np.c_[x, y, z], wall, bar, pn]))
    gm = bolt_geometry(bar, cent, cKDTree(cent))
    assert gm is not None
    assert gm.axis[2] > 0.99  # collar -> into the rock (up)
    assert abs(gm.exposed_length_m - 0.09) < 0.012
    assert np.linalg.norm(gm.collar - collar) < 0.015
    assert gm.roof_deviation_deg < 3.0


def test_collar_of_a_bolt_on_a_knob_stays_near_the_plate():
    """A bolt set on a knob of rock 8.5 cm wide standing 15 cm out of the roof: the rock just
    outside the plate is the roof behind the knob, 15 cm deeper than the collar. The collar
    is held within ``collar_max_depth_m`` of the bar's inner end; unbounded it goes 15 cm deep."""
    from scipy.spatial import cKDTree

    from compute.bolts.geometry import bolt_geometry

    rng = np.random.default_rng(8)
    g = np.arange(-0.8, 0.8, 0.006)
    x, y = [a.ravel() + rng.uniform(-0.003, 0.003, a.size) for a in np.meshgrid(g, g)]
    z = 3.15 - np.where(np.hypot(x, y) < 0.085, 0.15, 0.0) + rng.normal(0, 0.002, x.size)
    th = rng.uniform(0, 2 * np.pi, 3000)
    side = np.c_[0.085 * np.cos(th), 0.085 * np.sin(th), 3.0 + rng.uniform(0, 0.15, 3000)]
    collar = np.array([0.0, 0.0, 3.0])
    bar, pn = make_bolt(rng, collar, [0, 0, 1.0], 0.12)
    cent, _, _ = processed(np.concatenate([np.c_[x, y, z], side, bar, pn]))
    tree = cKDTree(cent)
    free = bolt_geometry(bar, cent, tree)
    held = bolt_geometry(bar, cent, tree, collar_max_depth_m=BoltsConfig().collar_max_depth_m)
    assert free.exposed_length_m - 0.12 > 0.1  # the failure the bound is for
    inner = float(((bar - held.collar) @ held.axis).max())  # bar's inner end, relative to the collar
    assert inner >= -BoltsConfig().collar_max_depth_m - 1e-9
    assert abs(held.exposed_length_m - 0.12) <= BoltsConfig().collar_max_depth_m + 0.012
    assert held.axis[2] > 0.99 and np.allclose(held.axis, free.axis)


def test_head_cap_is_empty_beyond_a_bar_and_full_beyond_a_rib():
    """Past a bolt's head the line is empty; where the labelled piece is only the root of
    something that goes on (a rock rib, a hanger's bend) the cloud continues on the line."""
    from scipy.spatial import cKDTree

    from compute.bolts.geometry import bolt_geometry, head_cap_points

    rng = np.random.default_rng(12)
    roof = make_roof(rng, size=1.0)
    collar = np.array([0.5, 0.5, surface_z(0.5, 0.5)])
    bar, pn = make_bolt(rng, collar, [0, 0, 1.0], 0.15)
    cent, _, _ = processed(np.concatenate([roof, bar, pn]))
    tree = cKDTree(cent)
    g = bolt_geometry(bar, cent, tree)
    assert g is not None and abs(g.exposed_length_m - 0.15) < 0.012
    assert head_cap_points(g, cent, tree) == 0
    rib = _cylinder(rng, collar - [0, 0, 0.15], [0, 0, -1.0], 0.15, 0.011, 0.004)  # goes on 15 cm
    cent2, _, _ = processed(np.concatenate([roof, bar, pn, rib]))
    tree2 = cKDTree(cent2)
    assert head_cap_points(g, cent2, tree2) > 2


def test_instances_merge_a_split_bar_and_keep_neighbours_apart():
    from compute.bolts.geometry import instances

    rng = np.random.default_rng(3)
    a = _cylinder(rng, np.array([0, 0, 0.0]), [0, 0, 1], 0.05, 0.011, 0.004)
    b = _cylinder(rng, np.array([0, 0, 0.09]), [0, 0, 1], 0.06, 0.011, 0.004)  # 4 cm occlusion gap
    c = _cylinder(rng, np.array([0.05, 0, 0.0]), [1, 0, 0], 0.1, 0.011, 0.004)  # crossing, not collinear
    d = _cylinder(rng, np.array([1.0, 0, 0.0]), [0, 0, 1], 0.1, 0.011, 0.004)  # another bolt 1 m away
    lab = instances(np.concatenate([a, b, d]), 0.03)
    na, nb = len(a), len(b)
    assert len(np.unique(lab[: na + nb])) == 1
    assert lab[na + nb:].min() != lab[0] and len(np.unique(lab)) == 2
    lab2 = instances(np.concatenate([b, c]), 0.03)
    assert len(np.unique(lab2)) == 2


def test_instances_equal_the_plain_reference():
    """The pair-query instances give exactly the reference's labels on a cluttered set:
    bars split by gaps, crossing bars, scattered fragments."""
    from compute.bolts.geometry import instances, instances_reference

    rng = np.random.default_rng(8)
    parts = []
    for k in range(12):
        p0 = rng.uniform(0, 0.8, 3)
        axis = unit(rng.normal(size=3))
        bar = _cylinder(rng, p0, axis, rng.uniform(0.05, 0.25), 0.011, 0.006)
        t = (bar - p0) @ axis
        parts.append(bar[(t < 0.04) | (t > 0.04 + rng.uniform(0.0, 0.08))])  # occlusion gap
    parts.append(rng.uniform(0, 0.8, (40, 3)))  # fragments
    pts = np.concatenate(parts)
    a, b = instances(pts, 0.03), instances_reference(pts, 0.03)
    assert np.array_equal(a, b)
    assert 5 < a.max() + 1 < len(pts) / 5


# ---- the network ---------------------------------------------------------------------------
def test_dgcnn_shapes_and_a_few_steps_reduce_the_loss(tmp_path):
    import torch

    from compute.bolts.dgcnn import BoltDGCNN, load_model, save_model, weighted_bce

    torch.manual_seed(0)
    torch.set_num_threads(2)
    m = BoltDGCNN(k=8, width=16, emb=32)
    x = torch.randn(4, 6, 128)
    y = (x[:, 0] > 0.8).float()  # a learnable rule: "bolt" where x is large
    opt = torch.optim.Adam(m.parameters(), 1e-2)
    losses = []
    for _ in range(8):
        opt.zero_grad()
        loss = weighted_bce(m(x), y, pos_weight=3.0)
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert m(x).shape == (4, 128)
    assert losses[-1] < 0.8 * losses[0]
    save_model(m, tmp_path / "w.pt", {"n_points": 128})
    m2, meta = load_model(tmp_path / "w.pt")
    m.eval()
    with torch.no_grad():
        assert torch.allclose(m(x), m2(x), atol=1e-5)
    assert meta["n_points"] == 128


def test_edgeconv_split_equals_the_plain_edge_mlp():
    """W [x_j - x_i, x_i] computed the cheap way equals the textbook edge feature MLP."""
    import torch

    from compute.bolts.dgcnn import EdgeConv, gather_neighbours, knn

    torch.manual_seed(1)
    ec = EdgeConv(5, 7, 4).eval()
    x = torch.randn(2, 5, 30)
    idx = knn(x, 4)
    xj = gather_neighbours(x, idx)  # B C N k
    xi = x.unsqueeze(-1).expand_as(xj)
    e = torch.cat([xj - xi, xi], 1)
    w = torch.cat([ec.nb.weight[:, :, 0], ec.ctr.weight[:, :, 0]], 1)  # W [x_j - x_i, x_i]
    plain = ec.act(ec.bn(torch.einsum("oc,bcnk->bonk", w, e))).max(-1).values
    with torch.no_grad():
        assert torch.allclose(ec(x, idx), plain, atol=1e-5)
    # kNN: each point's first neighbour is itself
    assert torch.equal(idx[:, :, 0], torch.arange(30).expand(2, 30))


def test_knn_equals_the_torch_topk_reference():
    """The numba selection gives the same neighbours, nearest first, as torch.topk, on
    ROI-sized inputs and in the feature spaces of the later blocks."""
    import torch

    from compute.bolts.dgcnn import knn, knn_reference

    torch.manual_seed(2)
    for shape, k in (((3, 6, 512), 12), ((2, 32, 200), 12), ((1, 3, 20), 20), ((2, 3, 40), 1)):
        x = torch.randn(*shape)
        a, b = knn(x, k), knn_reference(x, k)
        assert a.shape == b.shape == (shape[0], shape[2], k)
        assert torch.equal(a, b)
    # a tensor that takes gradients (training) gives the same graph
    x = torch.randn(2, 6, 64, requires_grad=True)
    assert torch.equal(knn(x, 8), knn_reference(x.detach(), 8))
    with pytest.raises(ValueError):  # more neighbours than points, as torch.topk refuses
        knn(torch.randn(1, 3, 5), 6)


# ---- the geometric baseline, end to end ----------------------------------------------------
def test_geometric_baseline_finds_vertical_and_40_degree_bolts(scene):
    from compute.bolts.stage import detect

    xyz, cls, gt, cent, curv, lin = scene
    det = detect(cent, curv, xyz, BoltsConfig(method="geometric"), linearity=lin)
    found = 0
    for collar, axis, exposed in gt:
        d = [np.linalg.norm(g.collar - collar) for g in det.bolts]
        if d and min(d) < 0.05:
            g = det.bolts[int(np.argmin(d))]
            assert float(axial_angle_deg(g.axis, axis)) < 5
            found += 1
    assert found >= 2  # the 7 cm stub behind its nut may be too short for a bar test
    assert any(abs(g.roof_deviation_deg - 40) < 5 for g in det.bolts)
    assert len(det.bolts) <= len(gt)


def test_no_bolt_roof_gives_zero_bolts():
    from compute.bolts.stage import detect

    rng = np.random.default_rng(11)
    xyz = make_roof(rng)
    cent, curv, lin = processed(xyz)
    det = detect(cent, curv, xyz, BoltsConfig(method="geometric"), linearity=lin)
    assert det.bolts == []


# ---- the committed network -----------------------------------------------------------------
def test_committed_weights_load_safely_and_are_small():
    """The packaged weights load with weights_only=True (plain metadata) and stay small."""
    from compute.bolts.infer import DEFAULT_WEIGHTS
    from compute.bolts.dgcnn import load_model

    assert DEFAULT_WEIGHTS.is_file()
    assert DEFAULT_WEIGHTS.stat().st_size <= 10e6
    model, meta = load_model(DEFAULT_WEIGHTS)
    assert meta["n_points"] > 0 and meta["train_seeds"]
    assert all(s >= 1000 for s in meta["train_seeds"] + meta["val_seeds"])  # disjoint from evaluation


def test_training_stages_carry_their_own_seeds():
    """A run continued with --init lists every earlier run with the data it used; runs
    recorded before the data keys existed inherit them from the file that carried them."""
    from compute.bolts.train import stages_of

    old = {"train_seeds": [1000, 1007], "val_seeds": [1090], "epochs": 10, "lr": 1e-3, "history": [{}],
           "stages": [{"epochs": 5, "lr": 2e-3, "history": []}]}
    st = stages_of(old)
    assert [s["epochs"] for s in st] == [5, 10]
    assert all(s["train_seeds"] == [1000, 1007] and s["prefilter"] is False for s in st)
    new = {"train_seeds": [1000, 1019], "val_seeds": [1090], "epochs": 12, "lr": 1e-3, "history": [],
           "prefilter": True, "neg_ratio": 3.0, "stages": st}
    st2 = stages_of(new)
    assert [s["train_seeds"][-1] for s in st2] == [1007, 1007, 1019]
    assert [s["prefilter"] for s in st2] == [False, False, True]
    # hard-negative mining is recorded per run: earlier runs mined nothing
    hard = {**new, "stages": st2, "hard_neg_ratio": 1.0, "hard_min_points": 5}
    st3 = stages_of(hard)
    assert [s["hard_neg_ratio"] for s in st3] == [0.0, 0.0, 0.0, 1.0]
    assert [s["hard_pos_ratio"] for s in st3] == [0.0] * 4
    assert st3[-1]["hard_min_points"] == 5
    # so are the protrusion candidates (train-bolts --protrusion): runs recorded without the key had none
    prot = {**new, "stages": [{"epochs": 5, "lr": 2e-3, "history": []}], "protrusion": True}
    assert [bool(s["protrusion"]) for s in stages_of(prot)] == [False, True]
    # and the simulated liner (train-bolts --shotcrete-round): runs recorded without it had the
    # creased liner (0), the simulator's default until the rounded one
    rounded = {**new, "stages": st2, "shotcrete_round_m": 0.05}
    assert [s["shotcrete_round_m"] for s in stages_of(rounded)] == [0.0, 0.0, 0.0, 0.05]


def test_model_card_commands_read_back_as_each_runs_seeds(tmp_path):
    """The card's `train-bolts` commands give each run's own seeds, also when they are not
    one range (1000-1039 and 1100-1139 must not read as 1000-1139), and the text below the
    evaluation mark is kept when the card is written again."""
    import re

    from compute.bolts.card import MARK, write_card
    from compute.bolts.infer import DEFAULT_WEIGHTS
    from compute.bolts.train import _seeds, stages_of
    from compute.bolts.dgcnn import load_model
    from compute.config import PipelineConfig

    model, meta = load_model(DEFAULT_WEIGHTS)
    meta = {**meta, "train_seeds": [*range(1000, 1040), *range(1100, 1140)]}
    card = tmp_path / "docs" / "models" / "card.md"
    card.parent.mkdir(parents=True)
    card.write_text(f"old header\n{MARK}\nheld-out notes\n")
    write_card(card, meta, model, PipelineConfig().bolts)
    text = card.read_text()
    got = [_seeds(m) for m in re.findall(r"train-bolts --seeds (\S+)", text)]
    assert got == [st["train_seeds"] for st in stages_of(meta)] and len(got) >= 2
    assert got[-1] == meta["train_seeds"] and "--seeds 1000-1039,1100-1139 " in text
    assert "training seeds 1000-1039,1100-1139 (80 scans)" in text
    assert text.endswith(f"{MARK}\nheld-out notes\n") and "old header" not in text
    assert (tmp_path / "docs" / "img" / "bolt-dgcnn-loss.png").stat().st_size > 0


def test_training_drives_name_their_liner():
    """Scans simulated with another liner than the simulator's default get their own cache
    files (a creased-liner scan is never read back as a rounded one), and the simulator
    config carries the liner asked for."""
    from compute.bolts.dataset import liner_tag, training_sim_config
    from compute.synthetic import SimConfig

    assert SimConfig.small(1).shotcrete_round_m == 0.05
    assert liner_tag(None) == liner_tag(0.05) == ""
    assert liner_tag(0.0) == "_round0" and liner_tag(0.1) == "_round0.1"
    assert training_sim_config(1003).shotcrete_round_m == 0.05
    assert training_sim_config(1003, shotcrete_round_m=0.0).shotcrete_round_m == 0.0
    assert training_sim_config(1080, "paper", 0.0).shotcrete_round_m == 0.0
    assert training_sim_config(1003, shotcrete_round_m=0.0).angular_step_deg == training_sim_config(1003).angular_step_deg


def test_thinning_augmentation_samples_a_share_of_the_roi_with_its_own_eigenvalues():
    """train-bolts --thin: a thinned ROI is sampled from a random share of its points, and
    the eigenvalues of those points come from the points kept, not the full ROI."""
    from compute.bolts.roi import normalised_eigenvalues
    from compute.bolts.train import _samples
    from compute.model import CLASS_ID

    rng = np.random.default_rng(4)
    pts = rng.uniform(-0.1, 0.1, (400, 3)).astype(np.float32)
    d = {"pool_xyz": pts, "pool_feat": normalised_eigenvalues(pts, pts, 0.025),
         "pool_class": np.full(400, CLASS_ID["rock"], np.int8), "centres": np.zeros((1, 3), np.float32),
         "members": np.arange(400, dtype=np.int32), "starts": np.array([0, 400])}
    x0, _ = _samples(d, 0.15, 512, 0.01, np.random.default_rng(0), [0])
    assert len(np.unique(x0[0, :3].T, axis=0)) == 400  # every point, then repeats
    x, _ = _samples(d, 0.15, 512, 0.01, np.random.default_rng(0), [0], thin=(1.0, 0.3, 0.3))
    kept = np.unique(x[0, :3].T * 0.15, axis=0)
    assert 80 <= len(kept) <= 160  # ~30 % of 400
    ev = normalised_eigenvalues(kept, kept, 0.025)
    got = {tuple(np.round(p, 6)): f for p, f in zip(x[0, :3].T * 0.15, x[0, 3:].T)}
    for p, f in zip(kept, ev):
        np.testing.assert_allclose(got[tuple(np.round(p, 6))], f, atol=1e-5)
    assert not np.allclose(ev, normalised_eigenvalues(pts, kept, 0.025))  # sparser neighbourhoods
    # thin probability 0: the plain samples, draw for draw
    x2, _ = _samples(d, 0.15, 512, 0.01, np.random.default_rng(0), [0], thin=(0.0, 0.3, 0.3))
    np.testing.assert_array_equal(x2, x0)


def test_hard_negative_mining_counts_the_samples_labelled_bar():
    """mine_hard counts, per ROI, the samples that the model puts above the threshold."""
    import torch

    from compute.bolts.train import mine_hard

    rng = np.random.default_rng(0)
    n, rois = 64, 3
    d = {"pool_xyz": rng.normal(0, 0.05, (rois * n, 3)).astype(np.float32),
         "pool_feat": rng.random((rois * n, 3)).astype(np.float32), "centres": np.zeros((rois, 3), np.float32),
         "pool_class": np.zeros(rois * n, np.int8), "members": np.arange(rois * n, dtype=np.int32),
         "lens": np.full(rois, n)}
    d["starts"] = np.concatenate([[0], np.cumsum(d["lens"])])

    class Fixed(torch.nn.Module):  # logit > 0 exactly where the sample's x > 0
        def forward(self, x):
            return x[:, 0] * 100

    cnt = mine_hard(Fixed(), [d], [(0, 0), (0, 2)], n, 0.001, 0.15)
    assert cnt.shape == (2,)
    for k, r in enumerate((0, 2)):  # every point is sampled (voxel far below the spacing)
        assert cnt[k] == int((d["pool_xyz"][r * n:(r + 1) * n, 0] > 0).sum())


def _rot_x90(p):
    """Rotate points/vectors 90 deg about x: the roof (surface z = 3) becomes a wall (y = -3)."""
    p = np.asarray(p, float)
    return np.stack([p[..., 0], -p[..., 2], p[..., 1]], -1)


@pytest.fixture(scope="module")
def net_roof(scene):
    from compute.bolts.stage import detect

    xyz, cls, gt, cent, curv, lin = scene
    return detect(cent, curv, xyz, BoltsConfig(method="dgcnn"), linearity=lin), gt


@pytest.fixture(scope="module")
def net_wall(scene):
    """The same bolts standing horizontally out of a vertical wall."""
    from compute.bolts.stage import detect

    xyz, cls, gt = scene[:3]
    w = _rot_x90(xyz)
    cent, curv, lin = processed(w)
    gt_w = [(_rot_x90(c), _rot_x90(a), e) for c, a, e in gt]
    return detect(cent, curv, w, BoltsConfig(method="dgcnn"), linearity=lin), gt_w


def _match(det, collar, axis):
    d = [np.linalg.norm(g.collar - collar) for g in det.bolts]
    if not d or min(d) > 0.05:
        return None
    g = det.bolts[int(np.argmin(d))]
    return g if float(axial_angle_deg(g.axis, axis)) < 5 else None


@pytest.mark.parametrize("which", ["net_roof", "net_wall"])
def test_network_finds_the_vertical_and_the_40_degree_bolt(which, request):
    det, gt = request.getfixturevalue(which)
    for collar, axis, exposed in gt:
        if exposed < 0.1:  # the 7 cm stub behind its nut is not required
            continue
        g = _match(det, collar, axis)
        assert g is not None, f"{which}: bolt at {collar} not found"
        assert abs(g.exposed_length_m - exposed) < 0.02
        assert np.dot(g.axis, axis) > 0
    dev40 = _match(det, *gt[1][:2])
    assert abs(dev40.roof_deviation_deg - 40) < 5
    assert len(det.confidences) == len(det.bolts)  # the default verifier judged every reported bolt
    assert all(BoltsConfig().min_verifier_prob <= c <= 1 for c in det.confidences)


def test_network_no_bolt_roof_gives_zero_bolts_and_says_so():
    """The default bolt stage (network, verifier) on a bolt-free rough roof: no bolt, no
    labelled point, and the result says so."""
    from compute.bolts.stage import bolts_stage
    from compute.model import InputInfo, Result
    from compute.pipeline import Context

    rng = np.random.default_rng(11)
    xyz = make_roof(rng)
    cent, curv, lin = processed(xyz)
    ctx = Context(scan_path="<roof>", out_dir=None, progress=lambda *a: None, cancel=lambda: False)
    ctx.result = Result(input=InputInfo(path="<roof>", points_raw=len(xyz)))
    ctx.xyz, ctx.curvature, ctx.linearity, ctx.clean_xyz = cent, curv, lin, xyz
    bolts_stage(ctx, BoltsConfig())
    assert ctx.result.bolts == [] and (ctx.bolt_id == -1).all()
    assert "bolts: no rock bolts found" in ctx.result.messages


def test_processed_labels_and_rock_subset_equal_the_whole_cloud(net_roof, scene):
    """The bolt stage's two shortcuts give what the whole processed cloud gives: labels
    queried only near bolt points equal ``processed_labels_reference``, and each bolt's
    geometry from ``rock_near``'s subset tree equals that from a tree over every point."""
    from dataclasses import asdict

    from scipy.spatial import cKDTree

    from compute.bolts.geometry import bolt_geometry
    from compute.bolts.stage import processed_labels, processed_labels_reference, rock_near

    det, gt = net_roof
    cent = scene[3]
    assert len(det.bolts) >= 2
    lab = processed_labels(cent, det, 0.02)
    assert (lab >= 0).sum() > 20
    assert np.array_equal(lab, processed_labels_reference(cent, det, 0.02))
    bars = [det.rois.pool_xyz[det.pool_bolt_id == i] for i in range(len(det.bolts))]
    sub, tree = rock_near(cent, bars, 0.75)
    assert len(sub) < len(cent)
    whole = cKDTree(cent)
    for b in bars:
        a, w = asdict(bolt_geometry(b, sub, tree)), asdict(bolt_geometry(b, cent, whole))
        for k in a:
            assert np.array_equal(a[k], w[k]), k


def test_network_adds_no_false_bolts(net_roof):
    det, gt = net_roof
    assert len(det.bolts) <= len(gt)


def test_linearity_candidates_add_the_bar_points_that_curvature_misses():
    from compute.bolts.candidates import candidate_components

    rng = np.random.default_rng(5)
    plane = np.c_[rng.uniform(0, 2, (2000, 2)), np.zeros(2000)]
    bar = np.c_[np.full(10, 1.0), np.full(10, 1.0), np.linspace(0.02, 0.2, 10)]
    xyz = np.concatenate([plane, bar])
    curv = np.r_[rng.uniform(0, 0.1, 2000), np.full(10, 0.01)]  # the bar is not curved ...
    lin = np.r_[rng.uniform(0, 0.5, 2000), np.full(10, 0.9)]  # ... but linear
    idx, _ = candidate_components(xyz, curv, 90.0, 0.05, 3)
    assert not np.isin(np.arange(2000, 2010), idx).any()
    idx, _ = candidate_components(xyz, curv, 90.0, 0.05, 3, lin, 95.0)
    assert np.isin(np.arange(2000, 2010), idx).all()


# ---- protrusion candidates -----------------------------------------------------------------
ARCH_R = 2.5  # drive back: a half tube of this radius along x, axis at y = z = 0


def arch_scene(rng, spacing=0.008):
    """A 3 m length of a drive's back (points at ARCH_R from the x axis, 20-160 deg, 2 mm
    range noise) with a 7 cm stub bolt on its plate at the crown, a 6 cm rock step and a
    12 cm-wide knob of rock -> (full xyz (M, 3), bolt head (3,), step edge (3,), knob top (3,))."""
    x = np.arange(0, 3, spacing)
    th = np.arange(np.radians(20), np.radians(160), spacing / ARCH_R)
    X, T = [a.ravel() for a in np.meshgrid(x, th)]
    X = X + rng.uniform(-spacing / 2, spacing / 2, X.size)
    T = T + rng.uniform(-spacing / 2, spacing / 2, T.size) / ARCH_R
    r = ARCH_R + rng.normal(0, 0.002, X.size)
    step = (X > 0.4) & (X < 1.2) & (T > np.radians(105)) & (T < np.radians(125))
    r = r - 0.06 * step  # stands 6 cm into the drive
    knob = 0.06 * np.exp(-((X - 2.4) ** 2 + (ARCH_R * (T - np.radians(60))) ** 2) / (2 * 0.03 ** 2))
    r = r - knob
    rock = np.stack([X, r * np.cos(T), r * np.sin(T)], 1)
    collar = np.array([1.5, 0.0, ARCH_R])
    bar, pn = make_bolt(rng, collar, [0, 0, 1.0], 0.07)
    edge = np.array([0.8, ARCH_R * np.cos(np.radians(115)), ARCH_R * np.sin(np.radians(115))]) * [1, 0.976, 0.976]
    top = np.array([2.4, (ARCH_R - 0.06) * np.cos(np.radians(60)), (ARCH_R - 0.06) * np.sin(np.radians(60))])
    return np.concatenate([rock, bar, pn]), collar - [0, 0, 0.07], edge, top


@pytest.fixture(scope="module")
def arch():
    rng = np.random.default_rng(3)
    full, head, edge, top = arch_scene(rng)
    cent, curv, lin = processed(full)
    return full, head, edge, top, cent, curv, lin


def test_surface_normals_point_into_the_drive(arch):
    from compute.bolts.protrusion import surface_normals

    cent = arch[4]
    n, known = surface_normals(cent, 0.4)
    towards_axis = -np.c_[np.zeros(len(cent)), cent[:, 1:]]
    towards_axis /= np.linalg.norm(towards_axis, axis=1, keepdims=True)
    cos = np.einsum("ij,ij->i", n, towards_axis)
    assert known.mean() > 0.95
    assert np.mean(cos[known] > 0.9) > 0.97
    # several scales in one pass (shared thinning and seed cells): each as on its own
    from compute.bolts.protrusion import surface_normals_at

    for (nn, kk), sc in zip(surface_normals_at(cent, (0.2, 0.4)), (0.2, 0.4)):
        n1, k1 = surface_normals(cent, sc)
        assert np.array_equal(nn, n1) and np.array_equal(kk, k1)


def test_protrudes_kernel_equals_the_reference(arch):
    from compute.bolts.protrusion import protrudes, protrudes_reference, surface_normals

    cent, curv = arch[4], arch[5]
    q = np.r_[np.arange(0, len(cent), 37), np.argsort(curv)[-300:]]  # rock, and the curved points near the bolt
    n = surface_normals(cent, 0.4)[0][q]
    cfg = BoltsConfig()
    ref = protrudes_reference(cent, q, n, cfg)
    assert np.array_equal(protrudes(cent, q, n, cfg), ref)
    assert 0 < ref.sum() < 0.1 * len(q)
    loose = BoltsConfig(protrusion_max_above=0.5, protrusion_ring_height_m=0.001)
    ref2 = protrudes_reference(cent, q, n, loose)
    assert np.array_equal(protrudes(cent, q, n, loose), ref2) and ref2.sum() > ref.sum()


def test_protrusion_finds_a_stub_bolt_and_not_a_rock_step_or_knob(arch):
    """The 7 cm stub that the bar-piece prefilter cannot keep (``test_candidates_cover_every_bar_point``)
    stands clear of its plate and the rock; the step's upper face and the knob's flanks lie
    at their own height beside them, so neither gives a candidate."""
    from compute.bolts.protrusion import protrusion_centres

    full, head, edge, top, cent, curv, lin = arch
    for reference in (False, True):
        c = protrusion_centres(cent, curv, lin, BoltsConfig(), reference=reference)
        assert len(c) >= 1
        assert np.linalg.norm(c - head, axis=1).min() < 0.06
        assert np.linalg.norm(c - edge, axis=1).min() > 0.3 if len(c) else True
        assert np.linalg.norm(c - top, axis=1).min() > 0.2
        assert len(c) <= 2
    # a bar-piece ROI centre close by: no second ROI
    assert len(protrusion_centres(cent, curv, lin, BoltsConfig(), covered=head[None])) == 0


def test_a_point_protrudes_along_the_normal_of_any_scale(arch):
    """At 5 cm the thinned surface holds too few points for a normal anywhere, so that scale
    alone finds nothing; with 0.4 m among ``protrusion_more_normal_scales_m`` the stub is
    found as with 0.4 m alone, and nothing else is."""
    from compute.bolts.protrusion import normal_scales, protrusion_centres

    full, head, edge, top, cent, curv, lin = arch
    alone = BoltsConfig(protrusion_normal_scale_m=0.05, protrusion_more_normal_scales_m=())
    assert len(protrusion_centres(cent, curv, lin, alone)) == 0
    both = BoltsConfig(protrusion_normal_scale_m=0.05, protrusion_more_normal_scales_m=(0.4,))
    assert normal_scales(both) == (0.05, 0.4)
    c = protrusion_centres(cent, curv, lin, both)
    at_04 = BoltsConfig(protrusion_more_normal_scales_m=())
    assert np.allclose(np.sort(c, axis=0), np.sort(protrusion_centres(cent, curv, lin, at_04), axis=0))
    assert len(c) >= 1 and np.linalg.norm(c - head, axis=1).min() < 0.06


def test_protrusion_scales_option_is_checked():
    from compute.errors import InputError

    for bad in ((0.0,), (0.4,) * 5, ("a",), 0.8):
        with pytest.raises(InputError, match="protrusion_more_normal_scales_m"):
            BoltsConfig(protrusion_more_normal_scales_m=bad).validate()
    BoltsConfig(protrusion_more_normal_scales_m=[0.2, 0.8]).validate()  # a JSON list


def test_bar_piece_points_are_the_members_of_bar_piece_rois():
    from compute.bolts.roi import RoiSet
    from compute.bolts.stage import bar_piece_points

    z = np.zeros((6, 3))
    rois = RoiSet(z[:3], 0.15, np.arange(6), z, z.astype(np.float32), [np.array([0, 1]), np.array([1, 2]), np.array([4])])
    assert bar_piece_points(rois) is None  # no protrusion ROI: every ROI is a bar-piece one
    rois.from_protrusion = np.array([False, False, False])
    assert bar_piece_points(rois) is None
    rois.from_protrusion = np.array([False, True, False])
    assert bar_piece_points(rois).tolist() == [True, True, False, False, True, False]


def test_a_bolt_seen_only_in_a_protrusion_roi_needs_the_protrusion_score(arch):
    """The stub bolt's only ROI comes from the protrusion candidates, so its mean bar
    probability is held to ``protrusion_min_bolt_score``, not to ``min_bolt_score``."""
    from dataclasses import replace

    from compute.bolts.stage import detect

    full, head, edge, top, cent, curv, lin = arch
    cfg = replace(BoltsConfig(), verifier=False, protrusion=True, protrusion_min_bolt_score=0.0)
    det = detect(cent, curv, full, cfg, linearity=lin)
    assert det.rois.from_protrusion.all()
    assert len(det.bolts) == 1 and np.linalg.norm(det.bolts[0].head - head) < 0.02
    s = det.scores[0]
    assert not detect(cent, curv, full, replace(cfg, protrusion_min_bolt_score=s + 1e-6), linearity=lin).bolts
    strict = replace(cfg, min_bolt_score=0.999, protrusion_min_bolt_score=s - 1e-6)
    assert len(detect(cent, curv, full, strict, linearity=lin).bolts) == 1



def test_removed_near_counts_each_dropped_point_once_as_a_plain_distance_test():
    """Per group, the dropped points within the radius of any of its points, each once
    (two groups may share one), as a brute-force distance matrix counts them."""
    from compute.bolts.stage import removed_near

    rng = np.random.default_rng(5)
    removed = rng.uniform(0, 0.5, (3000, 3))
    groups = [rng.uniform(0, 0.5, (k, 3)) for k in (1, 4, 12)] + [removed[:3] + 0.001, np.array([[5.0, 5, 5]])]
    got = removed_near(groups, removed, 0.03)
    want = [int((np.linalg.norm(removed[:, None] - g[None], axis=2) <= 0.03).any(1).sum()) for g in groups]
    assert got.tolist() == want and want[3] >= 3 and want[4] == 0
    assert removed_near(groups, None, 0.03).tolist() == [0] * 5
    assert removed_near(groups, removed, 0.0).tolist() == [0] * 5
    assert removed_near([], removed, 0.03).tolist() == []


def test_points_outlier_removal_dropped_beside_a_bar_count_towards_its_size(arch):
    """A bar whose labelled points fall short of ``min_bolt_points`` is a bolt when the
    points outlier removal dropped beside it make up the difference (``removed_count_m``),
    not when they lie elsewhere or the option is off."""
    from dataclasses import replace

    from compute.bolts.stage import detect

    full, head, edge, top, cent, curv, lin = arch
    cfg = replace(BoltsConfig(), verifier=False, protrusion=True, protrusion_min_bolt_score=0.0, removed_count_m=0.02)
    det = detect(cent, curv, full, cfg, linearity=lin)
    assert len(det.bolts) == 1
    k = int((det.pool_bolt_id == 0).sum())
    short = replace(cfg, min_bolt_points=k + 6)
    assert not detect(cent, curv, full, short, linearity=lin).bolts
    bar = det.rois.pool_xyz[det.pool_bolt_id == 0]
    beside = bar[:6] + [0.005, 0, 0]  # dropped returns 5 mm off the bar
    found = detect(cent, curv, full, short, linearity=lin, removed_xyz=beside)
    assert len(found.bolts) == 1 and np.linalg.norm(found.bolts[0].head - det.bolts[0].head) < 1e-9
    assert not detect(cent, curv, full, short, linearity=lin, removed_xyz=beside + [0.3, 0, 0]).bolts
    assert not detect(cent, curv, full, replace(short, removed_count_m=0.0), linearity=lin, removed_xyz=beside).bolts
    from compute.errors import InputError

    for bad in (-0.01, 0.5):
        with pytest.raises(InputError, match="removed_count_m"):
            replace(cfg, removed_count_m=bad).validate()

# ---- detection verifier ----------------------------------------------------------------------
def test_verifier_probability_equals_sklearn_on_the_same_fit():
    """``Verifier.prob`` (numpy, over the exported trees) is scikit-learn's predict_proba of
    the fitted gradient-boosted trees, missing values included."""
    from sklearn.ensemble import HistGradientBoostingClassifier

    from compute.bolts.verify import FEATURES, TREE_SETTINGS, fit

    rng = np.random.default_rng(5)
    X = rng.normal(size=(400, len(FEATURES))) * rng.uniform(0.01, 3, len(FEATURES))
    y = (X[:, :20] @ rng.normal(size=20) + rng.normal(0, 0.5, 400)) > 0
    X[rng.random(X.shape) < 0.02] = np.nan  # the trees learn where a missing value goes
    v = fit(X, y, max_iter=40)
    ref = HistGradientBoostingClassifier(**{**TREE_SETTINGS, "max_iter": 40}, early_stopping=False,
                                         random_state=0).fit(X, y)
    Xt = rng.normal(size=(200, len(FEATURES))) * rng.uniform(0.01, 3, len(FEATURES))
    Xt[rng.random(Xt.shape) < 0.05] = np.nan
    assert len(v.trees) == 40 and v.meta["settings"]["max_iter"] == 40
    np.testing.assert_allclose(v.prob(Xt), ref.predict_proba(Xt)[:, 1], atol=1e-12)
    np.testing.assert_allclose(v.prob(X), ref.predict_proba(X)[:, 1], atol=1e-12)


def test_committed_verifier_loads_and_a_bad_file_is_named(tmp_path):
    import copy
    import json

    from compute.bolts.verify import DEFAULT_VERIFIER, FEATURES, load_verifier
    from compute.errors import InputError

    v = load_verifier(str(DEFAULT_VERIFIER))
    assert v.features == FEATURES and v.meta["true"] > 0 and min(v.meta["seeds"]) >= 1000
    f = tmp_path / "v.json"
    f.write_text(v.to_json())
    x = np.linspace(0.1, 1, len(FEATURES))
    assert load_verifier(str(f)).prob(x) == pytest.approx(v.prob(x))
    d = json.loads(v.to_json())
    cyclic = copy.deepcopy(d)
    cyclic["trees"][0]["left"][0] = 0  # the root's left child is the root: the walk would not end
    outside = copy.deepcopy(d)
    outside["trees"][0]["feature"][0] = -1  # would silently test the last feature
    for text, msg in (("{not json", "is not a verifier file"),
                      (json.dumps({**d, "features": ["score"]}), "fit it again"),
                      (json.dumps({**d, "trees": [{**d["trees"][0], "value": [0.0]}]}), "is not a verifier file"),
                      (json.dumps(cyclic), "is not a verifier file"),
                      (json.dumps(outside), "a feature outside")):
        bad = tmp_path / f"bad{len(text)}.json"
        bad.write_text(text)
        with pytest.raises(InputError, match=msg) as e:
            load_verifier(str(bad))
        assert str(bad) in str(e.value)
    with pytest.raises(InputError, match="no verifier file"):
        load_verifier(str(tmp_path / "missing.json"))


def test_axis_counts_of_a_bar_with_nut_and_plate():
    """Points placed in each counted zone around a bar standing 0.2 m out of a roof."""
    from compute.bolts.verify import axis_counts

    collar, axis = np.array([1.0, 2.0, 3.0]), np.array([0.0, 0.0, 1.0])  # into the rock: up
    out = -axis

    def at(t, r, n):  # n points at distance t out of the rock, radius r from the axis
        th = np.linspace(0, 2 * np.pi, n, endpoint=False)
        return collar + np.outer(np.full(n, t), out) + r * np.c_[np.cos(th), np.sin(th), np.zeros(n)]

    cloud = np.concatenate([at(0.15, 0.011, 7),  # bar core, outer half
                            at(0.05, 0.011, 5),  # bar core, inner half (not counted as outer)
                            at(0.15, 0.045, 3),  # shell on the outer half (also "near")
                            at(0.06, 0.045, 2),  # shell on the inner half: "near" only
                            at(0.02, 0.02, 4),  # nut ring
                            at(0.005, 0.06, 6),  # plate ring
                            at(0.3, 0.011, 9)])  # past the head: nothing
    assert axis_counts(cloud, collar, axis, 0.2) == (7, 3, 5, 4, 6)


def test_profile_counts_put_each_point_in_its_ring_and_slice():
    """Points at known (t, r) about a tilted bar land in exactly their profile bin; points past
    the last ring or the last slice are not counted."""
    from compute.bolts.verify import PROFILE_FEATURES, PROFILE_R_EDGES_M, PROFILE_T_EDGES_M, profile_counts

    collar, axis = np.array([3.0, -1.0, 2.0]), unit(np.array([0.3, -0.2, 1.0]))  # into the rock
    u, w = plane_basis(axis)
    nr = len(PROFILE_R_EDGES_M) - 1

    def at(t, r, n):
        th = np.linspace(0, 2 * np.pi, n, endpoint=False)
        return collar - t * axis + r * (np.outer(np.cos(th), u) + np.outer(np.sin(th), w))

    cloud = np.concatenate([at(0.15, 0.005, 7),  # bar core half-way out: slice 9, ring 0
                            at(-0.01, 0.07, 5),  # plate just inside the collar: slice 1, ring 5
                            at(0.33, 0.12, 3),  # far out, outer ring: slice 18 - 1, ring 7
                            at(0.20, 0.2, 4),  # beyond the last ring
                            at(0.36, 0.005, 6)])  # past the last slice
    c = profile_counts(cloud, collar, axis)
    assert c.shape == (len(PROFILE_FEATURES),) and c.sum() == 15
    assert c[9 * nr + 0] == 7 and c[1 * nr + 5] == 5 and c[(len(PROFILE_T_EDGES_M) - 2) * nr + 7] == 3


def test_the_verifier_keeps_a_detection_at_its_probability(arch):
    """With the verifier on, a detection is kept exactly when the verifier's probability of
    its features reaches ``min_verifier_prob``; the features are reported for what is kept."""
    from dataclasses import replace

    from compute.bolts.stage import detect
    from compute.bolts.verify import DEFAULT_VERIFIER, FEATURES, load_verifier

    full, head, edge, top, cent, curv, lin = arch
    cfg = replace(BoltsConfig(), verifier=True, protrusion=True, min_verifier_prob=0.0)
    det = detect(cent, curv, full, cfg, linearity=lin)
    assert len(det.bolts) == 1 and det.features.shape == (1, len(FEATURES))
    assert det.features[0, FEATURES.index("protrusion_only")] == 1.0
    p = float(load_verifier(str(DEFAULT_VERIFIER)).prob(det.features)[0])
    assert det.confidences == [pytest.approx(p, abs=1e-12)]  # reported as the bolt's ``confidence``
    assert detect(cent, curv, full, replace(cfg, verifier=False, protrusion_min_bolt_score=0.0),
                  linearity=lin).confidences == [None]  # no verifier decided
    assert not detect(cent, curv, full, replace(cfg, min_verifier_prob=p + 1e-6), linearity=lin).bolts
    assert len(detect(cent, curv, full, replace(cfg, min_verifier_prob=max(p - 1e-6, 0)), linearity=lin).bolts) == 1


def test_found_only_scores_the_segmentation_of_the_matched_bolts():
    """GT bolts 4 (found as detection 0) and 5 (missed); detection 1 is false. Over all
    points IoU 3 / 7; over the found bolt alone 3 / 4 (one of its bar points unlabelled)."""
    from compute.bolts.evaluate import found_only
    from compute.model import CLASS_ID
    from compute.score import score_bolt_points

    B, R, P = CLASS_ID["bolt"], CLASS_ID["rock"], CLASS_ID["plate_nut"]
    cls = np.array([B, B, B, B, B, B, R, R, P])
    gtb = np.array([4, 4, 4, 4, 5, 5, -1, -1, 4])
    pred = np.array([0, 0, 0, -1, -1, -1, 1, -1, 0])
    assert score_bolt_points(pred, cls)["iou"] == pytest.approx(3 / 7)
    p2, c2 = found_only(pred, cls, gtb, [{"gt_id": 4, "id": 0}])
    assert p2.tolist() == [0, 0, 0, -1, -1, -1, -1, -1, 0]
    assert score_bolt_points(p2, c2)["iou"] == pytest.approx(3 / 4)


def test_processed_bolt_ids_give_mixed_pixels_the_nearest_bar_id():
    """A processed bar point whose nearest raw point is a mixed pixel (class bolt, no id)
    takes the id of the nearest raw bar point that has one; rock stays -1."""
    from scipy.spatial import cKDTree

    from compute.bolts.evaluate import processed_bolt_ids
    from compute.model import CLASS_ID

    B, R = CLASS_ID["bolt"], CLASS_ID["rock"]
    raw = np.array([[0, 0, 0], [0, 0, 0.05], [1, 0, 0], [1, 0, 0.05], [5, 0, 0]], float)
    cls = np.array([B, B, B, B, R])
    bid = np.array([7, -1, 9, -1, -1])  # points 1 and 3: mixed pixels
    q = raw + [0.001, 0, 0]
    ids = processed_bolt_ids(cKDTree(raw).query(q)[1], raw, cls, bid, q)
    assert ids.tolist() == [7, 7, 9, 9, -1]


def test_evaluate_totals_pool_the_scans():
    from compute.bolts.evaluate import totals

    def scan(tp, fp, fn, rec, n):
        b = {"bolts": {"min_20_points": {"tp": tp, "fp": fp, "fn": fn}}}
        return {"dgcnn": b, "candidates": {"recalled": rec, "bolts": n}}

    t = totals([scan(63, 2, 24, 75, 87), scan(13, 0, 6, 17, 19)], ("dgcnn",))
    assert t["dgcnn"] == {"tp": 76, "fp": 2, "fn": 30, "precision": 76 / 78, "recall": 76 / 106}
    assert t["candidates"] == {"recalled": 92, "bolts": 106, "recall": 92 / 106}


def test_features_have_one_row_per_bolt_even_with_none():
    """The network method always reports a (bolts, features) array, also on a roof with no
    bolt (what ``verify.seed_rows`` stacks for training); the baseline reports none."""
    from compute.bolts.stage import detect
    from compute.bolts.verify import FEATURES

    rng = np.random.default_rng(11)
    xyz = make_roof(rng)
    cent, curv, lin = processed(xyz)
    det = detect(cent, curv, xyz, BoltsConfig(), linearity=lin)
    assert det.bolts == [] and det.features.shape == (0, len(FEATURES))
    assert detect(cent, curv, xyz, BoltsConfig(method="geometric"), linearity=lin).features is None


def test_prepared_training_scans_keep_the_dropped_points(tmp_path):
    """The cached prepared scans of training and verifier fitting carry the points that
    outlier removal dropped, so their ROIs and detections are those of the pipeline
    (``bolts.bar_count_removed``); a reload from the cache gives the same arrays."""
    from compute.bolts.dataset import prepared_scan
    from compute.synthetic.config import SimConfig
    from compute.synthetic.simulate import simulate

    sim = simulate(SimConfig.small(seed=1001, length_m=4.0, bolted_from_m=1.0, bolted_to_m=3.0,
                                   angular_step_deg=0.5, stations=1))
    d = prepared_scan(1001, "train", tmp_path, sim)
    assert len(d["clean_xyz"]) + len(d["outlier_xyz"]) == int(d["n_raw"][0]) == len(sim.xyz)
    assert len(d["outlier_xyz"]) > 0
    again = prepared_scan(1001, "train", tmp_path)
    np.testing.assert_array_equal(again["outlier_xyz"], d["outlier_xyz"])
    assert [p.name for p in tmp_path.iterdir()] == ["train_1001_prepared_v4.npz"]


def test_a_simulated_drive_without_bolts_reports_none(tmp_path):
    """A bolt-free 10 m drive scanned at 0.17 deg (the demo sample's density), with its
    cables, hangers, eye bolts, pipes, mesh and duct: the default pipeline reports no bolt
    and says so (the acceptance's zero-bolt scan, on a realistic drive).

    Not every realistic drive gives none: bar-like rock slivers (~2 cm thick, standing 6-9
    cm out of the back and thickening towards the rock like a bar, nut and plate), lumps of
    sprayed liner and a distractor pass the verifier now and then. Measured on the
    bolt-free drives 102-106 with the committed segmenter and verifier, sampling seeds
    0 / 1 / 2: 102 none at seeds 0 and 1, one at 2; 103 2, 2, 1 (liner lumps); 104 1, 1, 1
    (a distractor); 105 1, 1, 1; 106 none (model card: with the previous segmenter none at
    seed 0)."""
    from compute.pipeline import default_config, run_pipeline
    from compute.synthetic.config import SimConfig
    from compute.synthetic.simulate import simulate, write_sim

    sim = simulate(SimConfig.small(seed=102, angular_step_deg=0.17, bolts=False))
    assert not sim.gt.bolts and len(sim.gt.distractors) >= 10
    write_sim(tmp_path / "d", sim)
    cfg = default_config()
    cfg.assessment.enabled = False
    r, _ = run_pipeline(tmp_path / "d" / "scan.ply", None, cfg, stop_after="bolts")
    assert r.bolts == [] and "bolts: no rock bolts found" in r.messages


def test_bad_weights_and_seed_lists_are_named_before_any_work(tmp_path, capsys):
    """A weights file that torch cannot read, a missing verifier or a malformed seed or liner list
    is a one-line error from the bolt tools (evaluate, verify, train-bolts' seed parser),
    given before any scan is prepared; none is a traceback."""
    import json

    from compute.bolts import evaluate, verify
    from compute.bolts.infer import cached_model
    from compute.bolts.stage import check_models
    from compute.bolts.train import _seeds, seeds_text
    from compute.errors import InputError

    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a torch file")
    with pytest.raises(InputError, match=f"bolts.weights: {junk} is not a weights file"):
        cached_model(str(junk))
    with pytest.raises(InputError, match="bolts.verifier_weights: no verifier file at /nowhere.json"):
        check_models(BoltsConfig(verifier_weights="/nowhere.json"))
    check_models(BoltsConfig(method="geometric", weights=str(junk)))  # the baseline needs no network
    check_models(BoltsConfig(weights=str(junk)), load=False)  # exists: the no-load check passes it
    v = str(verify.DEFAULT_VERIFIER)
    assert verify.load_verifier(v) is verify.load_verifier(v)  # loaded once per process
    opts = tmp_path / "o.json"
    opts.write_text(json.dumps({"bolts": {"weights": str(junk)}}))
    for main, argv in ((evaluate.main, ["--config", str(opts), str(tmp_path / "no_scan_needed")]),
                       (verify.main, ["--config", str(opts)]), (verify.main, ["--seeds", "5"]),
                       (verify.main, ["--seeds", "1000-x"]), (verify.main, ["--max-leaf-nodes", "1"]),
                       (verify.main, ["--max-iter", "0"]), (verify.main, ["--shotcrete-round", "0,x"]),
                       (verify.main, ["--shotcrete-round", "0.9"]), (verify.main, ["--sampling-seeds", "0,x"])):
        with pytest.raises(SystemExit) as e:
            main(argv)
        err = capsys.readouterr().err
        assert e.value.code == 2 and "error: " in err and "Traceback" not in err
        if "--sampling-seeds" in argv:
            assert "--sampling-seeds: seeds '0,x'" in err
    assert verify._liners("0,0.05") == [0.0, 0.05] and verify._liners(None) == [0.05]
    assert _seeds("1000-1002, 1050") == [1000, 1001, 1002, 1050]
    for seeds in ([*range(1000, 1040), *range(1100, 1140)], [1090], [1005, 1003, 1004], [7, 8, 10]):
        assert _seeds(seeds_text(seeds)) == seeds  # the model card's commands read back
    assert seeds_text([*range(1000, 1040), *range(1100, 1140)]) == "1000-1039,1100-1139"
    for bad in ("x", "1005-1000", "1000-", ""):
        with pytest.raises(InputError, match="seeds"):
            _seeds(bad)
    from argparse import Namespace

    from compute.bolts.train import _thin

    assert _thin(Namespace(thin=0.0, thin_keep="0.35-1.0")) is None
    assert _thin(Namespace(thin=0.5, thin_keep="0.35-1.0")) == (0.5, 0.35, 1.0)
    for p_, keep in ((0.5, "x"), (0.5, "0.9-0.2"), (1.5, "0.35-1.0"), (0.5, "0-1")):
        with pytest.raises(InputError, match="--thin"):
            _thin(Namespace(thin=p_, thin_keep=keep))


def test_evaluate_runs_the_configuration_it_is_given(tmp_path, monkeypatch):
    """``evaluate --config`` (as ``rocksupport run --config``) reaches the evaluation of
    every scan: another segmenter or verifier can be scored with the shipped tool."""
    import json

    from compute.bolts import evaluate

    opts = tmp_path / "o.json"
    opts.write_text(json.dumps({"bolts": {"min_verifier_prob": 0.8, "roi_radius_m": 0.2}}))
    seen = []

    def fake_scan(d, methods, config):  # records what main passes; the scan itself is tested elsewhere
        seen.append((d, methods, config))
        return {"candidates": {"recalled": 0, "bolts": 0}}

    monkeypatch.setattr(evaluate, "evaluate_scan", fake_scan)
    assert evaluate.main(["--config", str(opts), "--methods", "dgcnn", "a", "b"]) == 0
    assert [s[0] for s in seen] == ["a", "b"] and all(s[1] == ("dgcnn",) for s in seen)
    assert all(s[2].bolts.min_verifier_prob == 0.8 and s[2].bolts.roi_radius_m == 0.2 for s in seen)
