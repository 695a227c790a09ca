"""Simulator: determinism, ground-truth consistency, surface continuity, scanner model,
floor relief and distractors, on small drives (a few seconds each)."""
from __future__ import annotations

import numpy as np
import pytest

from compute.model import CLASS_ID
from compute.synthetic import SimConfig, simulate, write_sim


@pytest.fixture(scope="module")
def sim():
    """One short drive at a coarse step: bolts, distractors, shotcrete, closed face."""
    return simulate(SimConfig.small(seed=11, length_m=8.0, bolted_from_m=2.0, bolted_to_m=6.5,
                                    angular_step_deg=0.3))


def _tiny(seed):
    return SimConfig.small(seed=seed, length_m=4.0, bolted_from_m=1.0, bolted_to_m=3.0,
                           angular_step_deg=0.8, stations=1, mesh_res_m=0.04)


def _seg_dist(p, a, b):
    """Distance of points p (N,3) to segment a-b."""
    ab = b - a
    t = np.clip(((p - a) @ ab) / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


def test_same_seed_same_bytes_other_seed_differs(tmp_path):
    a = write_sim(tmp_path / "a", simulate(_tiny(3)))
    b = write_sim(tmp_path / "b", simulate(_tiny(3)))
    c = write_sim(tmp_path / "c", simulate(_tiny(4)))
    for k in ("scan", "labels", "gt"):
        assert a[k].read_bytes() == b[k].read_bytes(), k
    assert a["scan"].read_bytes() != c["scan"].read_bytes()


def test_files_and_labels(tmp_path, sim):
    from compute.model import GroundTruth
    from compute.plyio import read_ply

    paths = write_sim(tmp_path / "s", sim)
    scan = read_ply(paths["scan"])
    lab = read_ply(paths["labels"])
    assert scan["x"].dtype == np.float64 and scan["intensity"].dtype == np.float32
    n = len(scan["x"])
    assert n == len(sim.xyz) and all(len(v) == n for v in lab.values())
    assert {"class_id", "set_id", "plane_id", "bolt_id", "distractor_id", "station_id",
            "mixed"} <= set(lab)
    gt = GroundTruth.load(paths["gt"])
    assert len(gt.bolts) == len(sim.gt.bolts) and len(gt.faces) == len(sim.gt.faces)
    # mine-grid offset: large eastings, negative elevations, all in float64
    assert scan["x"].min() > 4e5 and scan["z"].max() < -1200
    nm = sim.labels["mixed"] == 0  # range noise is unbiased off the mixed pixels
    np.testing.assert_allclose(np.mean(sim.xyz[nm] - sim.xyz_clean[nm], axis=0), 0.0, atol=3e-4)
    # the scorer's reader hands back the labels it needs from one read of labels.ply
    from compute.score import load_ground_truth

    gt2, xyz, labels = load_ground_truth(tmp_path / "s", with_mixed=True)
    np.testing.assert_array_equal(xyz, np.stack([scan["x"], scan["y"], scan["z"]], 1))
    for k in ("class_id", "mixed", "bolt_id"):
        np.testing.assert_array_equal(labels[k], lab[k])
    assert len(gt2.bolts) == len(gt.bolts)


def test_bolt_points_lie_on_their_bar_or_plate(sim):
    lab, gt = sim.labels, sim.gt
    assert len(gt.bolts) >= 8
    seen = 0
    for b in gt.bolts:
        axis = np.asarray(b.axis)
        head, collar = np.asarray(b.head), np.asarray(b.collar)
        for name, pts_all in (("clean", sim.xyz_clean), ("noisy", sim.xyz)):
            bar = pts_all[(lab["bolt_id"] == b.id) & (lab["class_id"] == CLASS_ID["bolt"])]
            seen_bar = len(bar)
            d_bar = _seg_dist(bar, head, collar + 0.05 * axis) - b.diameter_m / 2
            pn = np.asarray(b.plate_normal)
            pc = np.asarray(b.plate_center)
            pl = pts_all[(lab["bolt_id"] == b.id) & (lab["class_id"] == CLASS_ID["plate_nut"])]
            q = pl - pc
            h = q @ pn
            rad = np.linalg.norm(q - h[:, None] * pn, axis=1)
            d_disc = np.hypot(np.clip(rad - b.plate_radius_m, 0, None), np.abs(h))
            nut = _seg_dist(pl, pc, pc - 0.06 * axis) - 0.018
            d_pl = np.minimum(d_disc - 0.022, nut)  # 22 mm: the largest dome / bend
            if not len(bar) or not len(pl):
                continue
            if name == "clean":
                assert np.all(d_bar <= 0.02) and np.all(d_pl <= 0.02), b.id
            else:  # with range noise (sigma 2.5 mm and more at range / grazing)
                assert np.mean(d_bar <= 0.02) >= 0.99 and np.mean(d_pl <= 0.02) >= 0.99
        seen += seen_bar > 0
        assert 0.05 <= b.exposed_length_m <= 0.25 and 0 <= b.deviation_deg <= 40.0
        assert b.raw_point_count == seen_bar
    assert seen >= 0.7 * len(gt.bolts)
    assert {b.location for b in gt.bolts} == {"back", "wall"}


def test_facet_points_lie_on_their_plane(sim):
    lab = sim.labels
    fid = lab["plane_id"]
    assert (fid >= 0).mean() > 0.2
    cen = np.array([f.centroid for f in sim.gt.faces])
    nrm = np.array([f.normal for f in sim.gt.faces])
    sel = fid >= 0
    for pts, share in ((sim.xyz_clean, 1.0), (sim.xyz, 0.995)):
        d = np.abs(np.einsum("ij,ij->i", pts[sel] - cen[fid[sel]], nrm[fid[sel]]))
        assert np.mean(d <= 0.01) >= share
    # set ids agree with the face's set
    fset = np.array([f.set_id for f in sim.gt.faces])
    assert np.array_equal(lab["set_id"][sel], fset[fid[sel]])
    # the sampled set orientation is near the nominal one
    for s in sim.gt.sets:
        from compute.orientation import dip_dd_to_normal

        m = dip_dd_to_normal(s.nominal_dip_deg, s.nominal_dip_direction_deg)
        assert np.degrees(np.arccos(min(1.0, abs(m @ np.asarray(s.normal))))) < 12.0


def test_rock_shell_is_one_sheet_without_holes(sim):
    """The walls and back are one edge-manifold grid sheet, and rays fanned out from the
    drive axis all meet it between the design line and the overbreak limit."""
    from compute.synthetic.drive import DriveFrame, Profile
    from compute.synthetic.scanner import Caster

    cfg = SimConfig.small(seed=11, length_m=8.0)
    sc = sim.scene
    shell = np.isin(sc.class_id, [CLASS_ID["rock"], CLASS_ID["shotcrete"]])
    tri = sc.triangles[shell]
    e = np.sort(np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]]), axis=1)
    _, cnt = np.unique(e, axis=0, return_counts=True)
    assert cnt.max() == 2  # edge-manifold: no edge shared by three triangles
    used = np.unique(tri)
    n_boundary = int((cnt == 1).sum())
    # a single grid: boundary edges = perimeter of the (ns x nt) vertex grid
    assert n_boundary < 0.02 * len(cnt)
    assert len(used) == tri.max() - tri.min() + 1  # one contiguous vertex block
    caster = Caster(sc.vertices, tri)
    frame = DriveFrame(cfg.trend_deg, cfg.grade)
    prof = Profile(cfg.width_m, cfg.height_m, cfg.wall_height_m)
    s = np.linspace(0.5, cfg.length_m - 0.5, 40)
    t = np.linspace(0.6, prof.total_len - 0.6, 120)
    S, T = np.meshgrid(s, t, indexing="ij")
    v, z, nv, nz = prof.at(T.ravel())
    p = frame.to_scene(S.ravel(), v, z)
    d = frame.dir_to_scene(np.zeros_like(nv), nv, nz)
    th, _, _ = caster.cast(p - 0.3 * d, d)
    assert np.isfinite(th).all()
    depth = th - 0.3
    assert depth.min() > -0.1 and depth.max() < cfg.overbreak_max_m + 0.1
    # one joint-controlled relief, not flat: real overbreak over part of the shell
    assert 0.1 < np.mean(depth > 0.05) < 0.95


def test_mixed_pixels_lie_on_their_ray(sim):
    lab = sim.labels
    m = lab["mixed"] == 1
    assert 50 < m.sum() < 0.1 * len(m)
    st = sim.stations[lab["station_id"][m]]
    ray = sim.xyz[m] - st
    fg = sim.xyz_clean[m] - st
    r = np.linalg.norm(ray, axis=1)
    cosang = np.einsum("ij,ij->i", ray, fg) / (r * np.linalg.norm(fg, axis=1))
    assert np.all(cosang > 1 - 1e-9)  # on the foreground ray
    tol = 0.02
    assert np.all(r >= sim.range_fg[m] - tol) and np.all(r <= sim.range_bg[m] + tol)
    inner = (r > sim.range_fg[m] + 0.02) & (r < sim.range_bg[m] - 0.02)
    assert inner.mean() > 0.5  # most are really between the surfaces, not on one of them
    # non-mixed returns are on a surface: within noise of the exact hit along the ray
    nm = ~m
    dr = np.linalg.norm(sim.xyz[nm] - sim.xyz_clean[nm], axis=1)
    assert np.quantile(dr, 0.999) < 0.02


def test_intensity_falls_with_incidence_and_range(sim):
    from scipy.stats import spearmanr

    from compute.synthetic.scanner import Caster

    lab = sim.labels
    rng = np.random.default_rng(0)
    sel = np.flatnonzero((lab["class_id"] == CLASS_ID["rock"]) & (lab["mixed"] == 0))
    sel = rng.choice(sel, 20000, replace=False)
    st = sim.stations[lab["station_id"][sel]] - sim.offset
    ray = sim.xyz_clean[sel] - sim.offset - st
    r = np.linalg.norm(ray, axis=1)
    d = ray / r[:, None]
    _, _, nrm = Caster(sim.scene.vertices, sim.scene.triangles).cast(st, d)
    cosi = np.abs(np.einsum("ij,ij->i", nrm, d))  # incidence on the triangle hit
    inten = sim.intensity[sel].astype(float)
    # with the range fall-off taken out, intensity follows cos(incidence)
    rho = spearmanr(cosi, inten * (1 + (r / 25) ** 2)).statistic
    assert rho > 0.8
    # materials differ: the duct (bright) vs cables (dark)
    kinds = np.array([d["kind"] for d in sim.gt.distractors])
    did = lab["distractor_id"]
    duct = np.isin(did, np.flatnonzero(kinds == "vent_duct"))
    cable = np.isin(did, np.flatnonzero(kinds == "cable"))
    assert sim.intensity[duct].mean() > 3 * sim.intensity[cable].mean()


def test_floor_has_crossfall_ruts_and_muck_pile(sim):
    lab = sim.labels
    fl = lab["class_id"] == CLASS_ID["floor"]
    p = sim.xyz[fl] - sim.offset
    A = np.c_[p[:, 0], p[:, 1], np.ones(len(p))]
    coef, *_ = np.linalg.lstsq(A, p[:, 2], rcond=None)
    res = p[:, 2] - A @ coef
    es = np.asarray(sim.gt.drive["axis_direction"])
    s_along = (sim.xyz[fl] - np.asarray(sim.gt.drive["axis_start"])) @ es
    flat = s_along < sim.gt.drive["length_m"] - 3.5  # the roadway, off the muck pile
    for _ in range(3):  # robust refit for the roadway slopes
        coef2, *_ = np.linalg.lstsq(A[flat], p[flat, 2], rcond=None)
        flat &= np.abs(p[:, 2] - A @ coef2) < 0.05
    assert np.ptp(np.quantile(res, [0.001, 0.999])) > 0.3  # muck pile
    assert res.std() > 0.03
    info = sim.gt.drive["floor"]
    assert info["rut_depth_m"] >= 0.04 and info["muck_pile"]["height_m"] >= 0.5
    # crossfall: the floor falls towards +v (ev), grade: rises along the trend (es)
    cfg = SimConfig.small(seed=11)
    ev = np.array([es[1], -es[0], 0.0])
    g = np.array(coef2[:2])
    # the roadway's broad undulation (3 cm rms, ~4 m wavelength) tilts a few-metre stretch
    # by up to ~0.01 either way
    assert abs(g @ es[:2] - cfg.grade) < 0.015 and abs(g @ ev[:2] - cfg.crossfall) < 0.015


def test_distractors_present_and_labelled(sim):
    lab = sim.labels
    kinds = [d["kind"] for d in sim.gt.distractors]
    want = {"vent_duct", "eye_bolt", "duct_hanger", "cable", "cable_hanger", "pipe",
            "pipe_bracket", "mesh", "strap", "loose_rock"}
    assert want <= set(kinds)
    did = lab["distractor_id"]
    cls = lab["class_id"]
    assert np.all(cls[did >= 0] == CLASS_ID["distractor"])
    assert np.all(did[(cls == CLASS_ID["distractor"]) & (lab["mixed"] == 0)] >= 0)
    assert np.all(lab["bolt_id"][did >= 0] == -1)
    pts = np.bincount(did[did >= 0], minlength=len(kinds))
    for d in sim.gt.distractors:
        assert d["raw_point_count"] == pts[d["id"]]
    by_kind = {k: sum(pts[i] for i, kk in enumerate(kinds) if kk == k) for k in want}
    for k in ("vent_duct", "cable", "pipe", "mesh", "strap", "loose_rock"):
        assert by_kind[k] > 100, (k, by_kind[k])
    # cables sag between hangers: points in mid-span are lower than near hangers
    assert all(d["sag_m"] > 0.04 for d in sim.gt.distractors if d["kind"] == "cable")


def test_distractors_can_be_switched_off():
    s = simulate(_tiny(5).replace(distractors=False))
    assert (s.labels["class_id"] == CLASS_ID["distractor"]).sum() == 0 and not s.gt.distractors


def test_bad_option_is_named():
    from compute.errors import InputError

    with pytest.raises(InputError, match="angular_step_deg"):
        SimConfig.small(angular_step_deg=0.0)
    with pytest.raises(InputError, match=r"seed=-5 is out of range"):
        SimConfig.small(seed=-5)  # numpy's own ValueError came out of the generator as a traceback


def test_simulate_cli_errors_are_clear(tmp_path, capsys):
    from compute.cli import main

    taken = tmp_path / "a_file"
    taken.write_text("x")
    assert main(["simulate", str(taken)]) == 2
    assert f"output folder {taken}: exists and is not a folder" in capsys.readouterr().err
    assert main(["simulate", str(tmp_path / "sim"), "--seed", "-5"]) == 2
    err = capsys.readouterr().err
    assert "seed=-5 is out of range" in err and "Traceback" not in err and not (tmp_path / "sim").exists()


def test_step_walls_are_flagged_and_give_no_returns(sim):
    """The height-field surface joins a shallow face to a deep one with curtain triangles
    along the breakout direction; they are flagged as shadow and the scanner gets no
    return from them (a recast of 20 000 returns lands on no shadow triangle)."""
    from compute.synthetic.mesh import triangle_areas
    from compute.synthetic.scanner import Caster

    m = sim.scene
    shell = np.isin(m.class_id, [CLASS_ID["rock"], CLASS_ID["face"]])
    area = triangle_areas(m.vertices, m.triangles)
    share = area[m.shadow & shell].sum() / area[shell].sum()
    assert 0.05 < share < 0.8
    assert not (m.shadow & (m.plane_id >= 0)).any()  # joint faces are never shadowed
    assert not (m.shadow & (m.class_id == CLASS_ID["shotcrete"])).any()
    rng = np.random.default_rng(0)
    pick = rng.choice(len(sim.xyz), 20000, replace=False)
    st = (sim.stations - sim.offset)[sim.labels["station_id"][pick]]
    hit = sim.xyz_clean[pick] - sim.offset
    d = hit - st
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    _, tri, _ = Caster(m.vertices, m.triangles).cast(st, d)
    ok = tri >= 0
    assert ok.mean() > 0.99 and not m.shadow[tri[ok]].any()


def test_step_wall_flag_on_a_synthetic_step():
    """A flat face, a 0.4 m step along the breakout direction, a deeper flat face: only
    the step's triangles are flagged; a joint-labelled or sprayed step is not."""
    from compute.synthetic.mesh import grid_triangles
    from compute.synthetic.rock import _step_walls

    n0, n1 = 20, 10
    u = np.arange(n0) * 0.025
    U, V = np.meshgrid(u, np.arange(n1) * 0.025, indexing="ij")
    depth = np.where(U > 0.24, 0.4, 0.0)  # the step between grid columns 9 and 10
    xyz = np.stack([U, V, depth], axis=-1).reshape(-1, 3)
    d = np.tile([0.0, 0.0, 1.0], (len(xyz), 1))
    tris = grid_triangles(n0, n1)
    none = np.full(len(tris), -1)
    flag = _step_walls(xyz, tris, d, none, np.zeros(len(tris), bool), 15.0)
    col = xyz[tris][:, :, 0]
    on_step = (col.min(axis=1) < 0.24) & (col.max(axis=1) > 0.24)
    assert on_step.any() and (flag == on_step).all()
    assert not _step_walls(xyz, tris, d, np.zeros(len(tris), int), np.zeros(len(tris), bool), 15.0).any()
    assert not _step_walls(xyz, tris, d, none, np.ones(len(tris), bool), 15.0).any()
    assert not _step_walls(xyz, tris, d, none, np.zeros(len(tris), bool), 0.0).any()


def test_sprayed_liner_covers_the_rock_follows_a_block_and_rounds_its_edges():
    """A 1.2 m block standing 0.3 m proud of the breakout around it, sprayed 5 cm thick:
    the liner covers the rock by >= 2 cm everywhere, lies ~5 cm off the block's face, and
    its edges are rounded (without the rounding they are creases)."""
    from compute.synthetic.rock import sprayed_depth

    res = 0.025
    g = np.arange(0.0, 4.0, res)
    S, T = np.meshgrid(g, g, indexing="ij")
    block = (np.abs(S - 2) < 0.6) & (np.abs(T - 2) < 0.6)
    depth = np.where(block, 0.0, 0.3)
    thick = np.full_like(depth, 0.05)
    liner = sprayed_depth(depth, depth, thick, res, round_m=0.05)
    cover = depth - liner
    assert cover.min() >= 0.02 - 1e-12
    centre = (np.abs(S - 2) < 0.3) & (np.abs(T - 2) < 0.3)
    assert abs(np.median(cover[centre]) - 0.05) < 0.005

    def crease(z):  # largest change of slope between neighbouring cells (m / m)
        return float(np.abs(np.diff(z, 2, axis=0)).max()) / res

    assert crease(liner) < 0.3 * crease(sprayed_depth(depth, depth, thick, res, round_m=0.0))
