"""Scorer correctness on hand-made ground truth and results (no simulator needed)."""
import copy
import dataclasses
import json

import numpy as np
import pytest

from compute import orientation as o
from compute.model import (CLASS_ID, Bolt, GroundTruth, GTBolt, GTFace, GTSet, InputInfo, JointSet,
                           Plane, PointCloud, Result)
from compute.score import ScoreConfig, match_one_to_one, point_segment_distance, score

OFFSET = np.array([402310.0, 7005120.0, -1240.0])  # mine-grid coordinates


def gt_set(i, dip, dd, **kw):
    return GTSet(id=i, dip_deg=dip, dip_direction_deg=dd, normal=o.dip_dd_to_normal(dip, dd).tolist(),
                 kappa=50.0, spacing_m=0.5, persistence_m=3.0, **kw)


def gt_bolt(i, collar, axis, exposed=0.15, points=40):
    axis = o.unit(np.asarray(axis, float))
    collar = np.asarray(collar, float)
    return GTBolt(id=i, head=(collar - exposed * axis).tolist(), collar=collar.tolist(),
                  tip=(collar + (2.4 - exposed) * axis).tolist(), axis=axis.tolist(), exposed_length_m=exposed,
                  length_m=2.4, diameter_m=0.022, surface_normal=(-axis).tolist(), deviation_deg=0.0,
                  location="back", raw_point_count=points)


def make_gt():
    sets = [gt_set(0, 68, 114), gt_set(1, 75, 235), gt_set(2, 35, 112)]
    faces = []
    for k, (s, c, area) in enumerate([(0, (1, 0, 3), 2.0), (1, (-1, 2, 3), 1.0), (2, (0, 5, 3.5), 0.8),
                                      (0, (0, 8, 3), 0.3)]):
        faces.append(GTFace(id=k, set_id=s, centroid=(OFFSET + c).tolist(), normal=sets[s].normal,
                            area_m2=area, extent_m=1.5))
    bolts = [gt_bolt(0, OFFSET + (0, 1, 3.0), (0, 0, 1), 0.15, 40),
             gt_bolt(1, OFFSET + (0, 2.3, 3.0), (0.2, 0, 1), 0.10, 30),
             gt_bolt(2, OFFSET + (1.4, 3.5, 2.8), (0.5, 0.1, 1), 0.20, 8)]  # poorly sampled
    return GroundTruth(seed=1, frame_offset=OFFSET.tolist(), sets=sets, faces=faces, bolts=bolts,
                       drive={"length_m": 10.0})


def make_scan(gt):
    """A tiny labelled 'raw scan': a rock roof at z = 3, bars, plates and a cable."""
    rng = np.random.default_rng(0)
    xy = rng.uniform([-2, 0], [2, 9], size=(4000, 2))
    pts = [np.c_[xy, np.full(len(xy), 3.0)] + OFFSET]
    cls = [np.full(len(xy), CLASS_ID["rock"])]
    bid = [np.full(len(xy), -1)]
    for b in gt.bolts:
        t = np.linspace(0, 1, 25)[:, None]
        pts.append(np.asarray(b.collar) + t * (np.asarray(b.head) - np.asarray(b.collar)))
        cls.append(np.full(25, CLASS_ID["bolt"]))
        bid.append(np.full(25, b.id))
        ang = np.linspace(0, 2 * np.pi, 12, endpoint=False)
        plate = np.asarray(b.collar) + np.c_[0.07 * np.cos(ang), 0.07 * np.sin(ang), np.full(12, -0.01)]
        pts.append(plate)
        cls.append(np.full(12, CLASS_ID["plate_nut"]))
        bid.append(np.full(12, b.id))
    cable = OFFSET + np.c_[np.full(30, 1.5), np.linspace(6, 8, 30), np.full(30, 2.7)]
    pts.append(cable)
    cls.append(np.full(30, CLASS_ID["distractor"]))
    bid.append(np.full(30, -1))
    return np.concatenate(pts), np.concatenate(cls).astype(np.int32), np.concatenate(bid).astype(np.int32)


def perfect_result(gt, xyz=None, cls=None, bid=None):
    sets = []
    for s in gt.sets:
        dip, dd = o.normal_to_dip_dd(s.normal)
        sets.append(JointSet(id=10 + s.id, dip_deg=float(dip), dip_direction_deg=float(dd), normal=s.normal,
                             fisher_k=50.0, alpha95_deg=1.0, point_count=1000))
    planes = []
    for f in gt.faces:
        dip, dd = o.normal_to_dip_dd(f.normal)
        planes.append(Plane(id=100 + f.id, set_id=10 + f.set_id, centroid=f.centroid, normal=f.normal,
                            dip_deg=float(dip), dip_direction_deg=float(dd), point_count=200, area_m2=f.area_m2,
                            outline=[]))
    bolts = []
    for b in gt.bolts:
        trend, plunge = o.line_trend_plunge(np.asarray(b.axis))
        mid = (np.asarray(b.head) + np.asarray(b.collar)) / 2
        bolts.append(Bolt(id=200 + b.id, centroid=mid.tolist(), head=b.head, collar=b.collar, axis=b.axis,
                          exposed_length_m=b.exposed_length_m, roof_deviation_deg=0.0, trend_deg=float(trend),
                          plunge_deg=float(plunge)))
    r = Result(input=InputInfo(path="scan.ply", points_raw=0), sets=sets, planes=planes, bolts=bolts)
    if xyz is not None:
        n = len(xyz)
        r.points = PointCloud(xyz=xyz.copy(), set_id=np.full(n, -1, np.int32), plane_id=np.full(n, -1, np.int32),
                              bolt_id=np.where(cls == CLASS_ID["bolt"], bid, -1).astype(np.int32))
    return r


@pytest.fixture
def case():
    gt = make_gt()
    xyz, cls, bid = make_scan(gt)
    return gt, xyz, cls, bid, perfect_result(gt, xyz, cls, bid)


# ---- the acceptance cases ----------------------------------------------------------------
def test_perfect_result_scores_one(case):
    gt, xyz, cls, _, r = case
    s = score(gt, r, xyz, cls)
    assert s["sets"]["found"] == 3 and s["sets"]["extra"] == 0 and s["sets"]["missing_gt_ids"] == []
    assert s["sets"]["mean_abs_ddip_deg"] == pytest.approx(0, abs=1e-9)
    assert s["sets"]["mean_abs_ddd_deg"] == pytest.approx(0, abs=1e-9)
    assert s["planes"]["recovery"] == 1.0 and s["planes"]["precision"] == 1.0
    assert s["planes"]["gt_count_over_min_area"] == 3  # the 0.3 m2 face is not in recovery
    for key in ("all", "min_20_points"):
        m = s["bolts"][key]
        assert (m["precision"], m["recall"], m["f1"]) == (1.0, 1.0, 1.0)
    assert s["bolts"]["min_20_points"]["tp"] == 2  # the 8-point bolt is outside the subset
    assert s["bolts"]["axis_error_deg"]["max"] == pytest.approx(0, abs=1e-6)
    assert s["bolts"]["exposed_length_abs_error_m"]["max"] == pytest.approx(0, abs=1e-12)
    bp = s["bolt_points"]
    assert (bp["iou"], bp["precision"], bp["recall"]) == (1.0, 1.0, 1.0)
    assert bp["gt"] == 75 and bp["ignored_plate_nut"] == 36
    json.dumps(s, allow_nan=False)  # plain JSON


def test_shifted_bolt_is_one_fn_and_one_fp(case):
    gt, xyz, cls, _, r = case
    b = r.bolts[0]  # GT bar is vertical: shift the detection 15 cm sideways
    b.centroid = (np.asarray(b.centroid) + [0.15, 0, 0]).tolist()
    m = score(gt, r, xyz, cls)["bolts"]
    assert (m["all"]["tp"], m["all"]["fp"], m["all"]["fn"]) == (2, 1, 1)
    assert m["fn_gt_ids"] == [0] and m["fp_ids"] == [200]
    assert m["all"]["precision"] == pytest.approx(2 / 3) and m["all"]["recall"] == pytest.approx(2 / 3)
    assert (m["min_20_points"]["tp"], m["min_20_points"]["fp"], m["min_20_points"]["fn"]) == (1, 1, 1)


@pytest.mark.parametrize("shift,tp", [(0.09, True), (0.11, False)])
def test_bolt_distance_is_to_the_exposed_bar_segment(case, shift, tp):
    gt, _, _, _, r = case
    b, g = r.bolts[0], gt.bolts[0]
    # beyond the head along the axis: distance to the segment is to the head point
    b.centroid = (np.asarray(g.head) - shift * np.asarray(g.axis)).tolist()
    m = score(gt, r)["bolts"]["all"]
    assert m["tp"] == (3 if tp else 2)
    # deeper than the collar (inside the rock, towards the tip) by the same amount
    b.centroid = (np.asarray(g.collar) + shift * np.asarray(g.axis)).tolist()
    assert score(gt, r)["bolts"]["all"]["tp"] == (3 if tp else 2)


def test_flipped_normal_still_matches_its_set_and_plane(case):
    gt, *_, r = case
    r.sets[1].normal = (-np.asarray(r.sets[1].normal)).tolist()
    r.planes[1].normal = (-np.asarray(r.planes[1].normal)).tolist()
    r.bolts[1].axis = (-np.asarray(r.bolts[1].axis)).tolist()
    s = score(gt, r)
    assert s["sets"]["found"] == 3
    m = {x["gt_id"]: x for x in s["sets"]["matches"]}[1]
    assert m["id"] == 11 and m["ddip_deg"] == pytest.approx(0, abs=1e-9)
    assert m["ddd_deg"] == pytest.approx(0, abs=1e-9)
    assert s["planes"]["recovery"] == 1.0 and s["planes"]["precision"] == 1.0
    assert s["bolts"]["axis_error_deg"]["max"] == pytest.approx(0, abs=1e-6)


def test_extra_and_duplicate_sets_are_counted(case):
    gt, *_, r = case
    far = o.dip_dd_to_normal(10, 300)  # far from every GT set
    near = o.dip_dd_to_normal(70, 118)  # ~4 deg from GT set 0: a duplicate, one-to-one
    r.sets += [JointSet(id=50, dip_deg=10, dip_direction_deg=300, normal=far.tolist(), fisher_k=1, alpha95_deg=1,
                        point_count=1),
               JointSet(id=51, dip_deg=70, dip_direction_deg=118, normal=near.tolist(), fisher_k=1, alpha95_deg=1,
                        point_count=1)]
    s = score(gt, r)["sets"]
    assert s["found"] == 3 and s["extra"] == 2 and sorted(s["extra_ids"]) == [50, 51]
    assert s["mean_abs_ddip_deg"] == pytest.approx(0, abs=1e-9)  # the exact copy won, not the duplicate


def test_missing_set_and_match_threshold(case):
    gt, *_, r = case
    r.sets = [r.sets[0], r.sets[2]]
    # tilt set 2's estimate by 19 deg (matched) then 21 deg (not matched)
    for tilt, found in [(19.0, 2), (21.0, 1)]:
        r.sets[1].normal = o.dip_dd_to_normal(35 + tilt, 112).tolist()
        s = score(gt, r)["sets"]
        assert s["found"] == found and 1 in s["missing_gt_ids"]
        assert (2 in s["missing_gt_ids"]) == (found == 1)


def test_dip_direction_wraps_around_north():
    gt = GroundTruth(seed=0, frame_offset=[0, 0, 0], sets=[gt_set(0, 60, 359)], faces=[], bolts=[])
    r = perfect_result(gt)
    r.sets[0].normal = o.dip_dd_to_normal(60, 1).tolist()
    m = score(gt, r)["sets"]["matches"][0]
    assert m["ddd_deg"] == pytest.approx(2.0) and score(gt, r)["sets"]["mean_abs_ddd_deg"] == pytest.approx(2.0)
    r.sets[0].normal = o.dip_dd_to_normal(60, 357).tolist()
    assert score(gt, r)["sets"]["matches"][0]["ddd_deg"] == pytest.approx(-2.0)


def test_subvertical_set_across_the_horizontal():
    # 88/040 and 89/220 are 3 deg apart; naive differences would say 1 deg dip and 180 deg dd
    gt = GroundTruth(seed=0, frame_offset=[0, 0, 0], sets=[gt_set(0, 88, 40)], faces=[], bolts=[])
    r = perfect_result(gt)
    r.sets[0].normal = o.dip_dd_to_normal(89, 220).tolist()
    m = score(gt, r)["sets"]["matches"][0]
    assert m["angle_deg"] == pytest.approx(3.0)
    assert m["ddip_deg"] == pytest.approx(3.0) and m["ddd_deg"] == pytest.approx(0.0, abs=1e-9)


def test_dip_direction_of_near_horizontal_set_is_not_scored():
    gt = GroundTruth(seed=0, frame_offset=[0, 0, 0], sets=[gt_set(0, 2, 10), gt_set(1, 60, 100)],
                     faces=[], bolts=[])
    r = perfect_result(gt)
    r.sets[0].normal = o.dip_dd_to_normal(3, 80).tolist()  # 70 deg of dd, ~1.2 deg of angle
    r.sets[1].normal = o.dip_dd_to_normal(60, 103).tolist()
    s = score(gt, r)["sets"]
    assert s["found"] == 2 and s["dd_not_scored_gt_ids"] == [0]
    m0 = s["matches"][0]
    assert m0["ddd_deg"] is None and m0["ddip_deg"] == pytest.approx(1.0)
    assert s["mean_abs_ddd_deg"] == pytest.approx(3.0)


@pytest.mark.parametrize("dist,angle,match", [(0.55, 0, True), (0.65, 0, False), (0, 9.5, True), (0, 10.5, False)])
def test_plane_criteria(case, dist, angle, match):
    gt, *_, r = case
    f, p = gt.faces[0], r.planes[0]
    p.centroid = (np.asarray(f.centroid) + [0, dist, 0]).tolist()
    n = np.asarray(f.normal)
    axis = o.unit(np.cross(n, [0, 0, 1.0]))
    c, s_ = np.cos(np.radians(angle)), np.sin(np.radians(angle))
    p.normal = (n * c + np.cross(axis, n) * s_).tolist()  # Rodrigues: rotate by `angle`
    s = score(gt, r)["planes"]
    assert s["recovered"] == (3 if match else 2)
    assert s["matching"] == (4 if match else 3)
    assert (0 in s["missed_gt_ids"]) != match


def test_plane_precision_counts_small_faces_and_fragments(case):
    gt, *_, r = case
    # a fragment of face 0 (0.3 m from its centroid) and a plane on nothing
    frag = copy.deepcopy(r.planes[0])
    frag.id, frag.centroid = 900, (np.asarray(frag.centroid) + [0.3, 0, 0]).tolist()
    junk = copy.deepcopy(r.planes[0])
    junk.id, junk.centroid = 901, (np.asarray(junk.centroid) + [0, 0, -2.0]).tolist()
    r.planes += [frag, junk]
    s = score(gt, r)["planes"]
    assert s["recovery"] == 1.0
    assert s["matching"] == 5 and s["precision"] == pytest.approx(5 / 6) and s["unmatched_ids"] == [901]
    assert s["one_to_one_matches"] == 4 and s["precision_one_to_one"] == pytest.approx(4 / 6)


def test_bolt_matching_is_one_to_one_and_maximal():
    a = gt_bolt(0, (0, 0, 0), (0, 0, 1), 0.1)
    b = gt_bolt(1, (0.07, 0, 0), (0, 0, 1), 0.1)
    gt = GroundTruth(seed=0, frame_offset=[0, 0, 0], sets=[], faces=[], bolts=[a, b])
    r = perfect_result(gt)
    # d0 is 2 cm from A and 5 cm from B; d1 is 8 cm from A only: greedy would pair d0-A
    r.bolts[0].centroid = [0.02, 0, -0.05]
    r.bolts[1].centroid = [-0.08, 0, -0.05]
    m = score(gt, r)["bolts"]
    assert m["all"]["tp"] == 2 and m["all"]["fp"] == 0
    assert {(x["gt_id"], x["id"]) for x in m["matches"]} == {(1, 200), (0, 201)}
    # two detections of one bolt: one TP, one FP
    r.bolts[1].centroid = r.bolts[0].centroid = [-0.01, 0, -0.05]
    gt.bolts = [a]
    m = score(gt, r)["bolts"]["all"]
    assert (m["tp"], m["fp"], m["fn"]) == (1, 1, 0)


def test_axis_and_exposed_length_errors(case):
    gt, *_, r = case
    ax = np.asarray(gt.bolts[0].axis)
    r.bolts[0].axis = o.unit(ax + [np.tan(np.radians(4.0)), 0, 0]).tolist()
    r.bolts[0].exposed_length_m += 0.02
    r.bolts[1].exposed_length_m -= 0.01
    m = score(gt, r)["bolts"]
    assert m["axis_error_deg"]["max"] == pytest.approx(4.0)
    assert m["axis_error_deg"]["median"] == pytest.approx(0.0, abs=1e-6)
    assert m["exposed_length_abs_error_m"]["median"] == pytest.approx(0.01)
    assert m["exposed_length_bias_m"] == pytest.approx(0.01 / 3)


def test_point_level_iou_ignores_plate_and_nut(case):
    gt, xyz, cls, bid, r = case
    bolt_idx = np.flatnonzero(cls == CLASS_ID["bolt"])
    r.points.bolt_id[cls == CLASS_ID["plate_nut"]] = 0  # predicting plate points costs nothing
    r.points.bolt_id[bolt_idx[::3]] = -1  # miss a third of the bar points
    rock = np.flatnonzero(cls == CLASS_ID["rock"])[:5]
    r.points.bolt_id[rock] = 1  # and claim 5 rock points
    bp = score(gt, r, xyz, cls)["bolt_points"]
    missed = len(bolt_idx[::3])
    inter = len(bolt_idx) - missed
    assert bp["intersection"] == inter
    assert bp["recall"] == pytest.approx(inter / len(bolt_idx))
    assert bp["precision"] == pytest.approx(inter / (inter + 5))
    assert bp["iou"] == pytest.approx(inter / (len(bolt_idx) + 5))


def test_bolt_points_without_mixed_pixels_leave_them_out(case):
    """Mixed pixels (class bolt but floating off the bar) the detector leaves out: the plain
    IoU counts them as missed, ``without_mixed`` ignores them; without a mixed flag (a plain
    class array) there is no such section."""
    gt, xyz, cls, bid, r = case
    bolt_idx = np.flatnonzero(cls == CLASS_ID["bolt"])
    mixed = np.zeros(len(xyz), np.int32)
    mixed[bolt_idx[::4]] = 1
    r.points.bolt_id[bolt_idx[::4]] = -1
    bp = score(gt, r, xyz, {"class_id": cls, "mixed": mixed})["bolt_points"]
    n = len(bolt_idx)
    assert bp["iou"] == pytest.approx((n - len(bolt_idx[::4])) / n)
    wm = bp["without_mixed"]
    assert wm["iou"] == 1.0 and wm["ignored_mixed"] == len(bolt_idx[::4]) and wm["gt"] == n - len(bolt_idx[::4])
    assert "without_mixed" not in score(gt, r, xyz, cls)["bolt_points"]


def test_processed_points_take_the_nearest_raw_label(case):
    gt, xyz, cls, bid, _ = case
    # a 'processed' cloud: every 2nd raw point, jittered by 2 mm (voxel centroids)
    rng = np.random.default_rng(1)
    sub = np.arange(0, len(xyz), 2)
    pxyz = xyz[sub] + rng.normal(0, 0.002, (len(sub), 3))
    pred = np.where(cls[sub] == CLASS_ID["bolt"], bid[sub], -1).astype(np.int32)
    r = perfect_result(gt)
    n = len(sub)
    pc = PointCloud(xyz=pxyz, set_id=np.full(n, -1, np.int32), plane_id=np.full(n, -1, np.int32), bolt_id=pred)
    bp = score(gt, r, xyz, cls, points=pc)["bolt_points"]
    assert bp["points"] == n and bp["gt"] == int(np.sum(cls[sub] == CLASS_ID["bolt"]))
    assert bp["iou"] == 1.0


def test_false_bolts_near_distractors_per_20_m(case):
    gt, xyz, cls, _, r = case
    cable = xyz[cls == CLASS_ID["distractor"]]
    r.bolts.append(copy.deepcopy(r.bolts[0]))
    r.bolts[-1].id, r.bolts[-1].centroid = 300, (cable[10] + [0, 0, -0.03]).tolist()
    r.bolts.append(copy.deepcopy(r.bolts[0]))  # a false bolt on bare rock
    r.bolts[-1].id, r.bolts[-1].centroid = 301, (OFFSET + [-1.5, 8.5, 2.95]).tolist()
    m = score(gt, r, xyz, cls)["bolts"]
    assert m["all"]["fp"] == 2 and m["fp_near_distractors"] == 1
    assert m["fp_near_distractors_per_length"] == pytest.approx(1 * 20 / 10.0)


def test_absent_sections_are_reported_not_faked(case):
    gt, xyz, cls, _, r = case
    r.bolts = None
    r.planes = None
    s = score(gt, r, xyz, cls)
    assert s["bolts"] == {"available": False, "reason": "result has no bolts"}
    assert not s["planes"]["available"] and not s["bolt_points"]["available"]
    assert s["sets"]["available"] and s["sets"]["found"] == 3
    r.sets, r.bolts = [], []  # ran but found nothing: scored, not absent
    s = score(gt, r)
    assert s["sets"]["found"] == 0 and s["sets"]["missing_gt_ids"] == [0, 1, 2]
    assert s["bolts"]["all"]["fn"] == 3 and s["bolts"]["all"]["precision"] is None
    assert s["bolts"]["all"]["recall"] == 0.0


def test_helpers():
    d = point_segment_distance([[0, 0, 0.5], [0, 0, 2], [1, 0, 0]], [[0, 0, 0]], [[0, 0, 1]])
    assert d[:, 0] == pytest.approx([0, 1, 1])
    assert match_one_to_one(np.array([[1.0, 2.0], [1.5, 9.0]]), 5.0) == [(0, 1), (1, 0)]
    assert match_one_to_one(np.zeros((0, 3)), 1.0) == []
    with pytest.raises(ValueError, match="bolt_max_dist_m"):
        ScoreConfig(bolt_max_dist_m=float("nan")).validate()


# ---- the command line ----------------------------------------------------------------------
def _write_case(tmp_path, gt, xyz, cls, bid, r):
    from compute.plyio import write_ply

    g, out = tmp_path / "gt", tmp_path / "out"
    g.mkdir()
    (g / "gt.json").write_text(gt.to_json())
    write_ply(g / "scan.ply", {"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2],
                               "intensity": np.ones(len(xyz), np.float32)})
    m1 = np.full(len(xyz), -1, np.int32)
    write_ply(g / "labels.ply", {"class_id": cls, "set_id": m1, "plane_id": m1, "bolt_id": bid})
    r.save(out / "results.json")
    r.points.save(out / "points.ply")
    return g, out


def test_cli_writes_json_and_prints_table(case, tmp_path, capsys):
    from compute.cli import main

    g, out = _write_case(tmp_path, *case)
    assert main(["score", str(g), str(out)]) == 0
    text = capsys.readouterr().out
    assert "joint sets" in text and "bolt points" in text and "100.0 %" in text
    s = json.loads((out / "score.json").read_text())
    assert s["bolt_points"]["iou"] == 1.0 and s["planes"]["recovery"] == 1.0
    assert main(["score", str(g), str(out), "--json", str(tmp_path / "s.json"), "--no-points"]) == 0
    s = json.loads((tmp_path / "s.json").read_text())
    assert not s["bolt_points"]["available"] and s["bolts"]["all"]["f1"] == 1.0


def test_cli_bad_inputs_give_clear_errors(case, tmp_path, capsys):
    from compute.cli import main

    g, out = _write_case(tmp_path, *case)
    assert main(["score", str(tmp_path), str(out)]) == 2
    assert "no gt.json" in capsys.readouterr().err
    (out / "results.json").write_text('{"schema": "other/9", "input": {}}')
    assert main(["score", str(g), str(out)]) == 2
    err = capsys.readouterr().err
    assert "unsupported schema" in err and "Traceback" not in err
    assert not (out / "score.json").exists()
    (g / "labels.ply").write_bytes(b"ply\nformat ascii 1.0\nelement vertex 2\nproperty int class_id\nend_header\n0\n1\n")
    assert main(["score", str(g), str(out)]) == 2
    assert "labels.ply has 2 points" in capsys.readouterr().err


def test_cli_refuses_a_result_of_another_scan(case, tmp_path, capsys):
    """The same result with its points moved 3 m (another scan, e.g. the neighbouring drive)
    is refused instead of being scored as a silent miss; 5 mm (voxel centroids) is fine."""
    from compute.cli import main

    g, out = _write_case(tmp_path, *case)
    r = case[4]
    pts = dataclasses.replace(r.points, xyz=r.points.xyz + [0.005, 0.0, 0.0])
    pts.save(out / "points.ply")
    assert main(["score", str(g), str(out)]) == 0
    pts = dataclasses.replace(r.points, xyz=r.points.xyz + [3.0, 0.0, 0.0])
    pts.save(out / "points.ply")
    capsys.readouterr()
    assert main(["score", str(g), str(out)]) == 2
    err = capsys.readouterr().err
    assert "do not lie on the scan of" in err and "another scan" in err and "Traceback" not in err


def test_recovery_scanned_leaves_out_faces_the_scanner_did_not_see(case):
    gt, xyz, cls, _, r = case
    big = [f for f in gt.faces if f.area_m2 > 0.5]
    hidden = big[0]
    hidden.point_count = 99  # seen by fewer raw points than the paper's smallest plane
    for f in big[1:]:
        f.point_count = 100
    r.planes = [p for p in r.planes if p.id != 100 + hidden.id]  # nobody finds it
    s = score(gt, r, xyz, cls)["planes"]
    assert s["recovery"] == pytest.approx((len(big) - 1) / len(big))
    assert (s["gt_count_scanned"], s["recovered_scanned"], s["recovery_scanned"]) == (len(big) - 1, len(big) - 1, 1.0)


def test_angle_to_the_scanned_faces_of_a_set_beside_the_scored_angle():
    # GT set 80/020 averages all its faces; the scanner hit only the two at 84/020 and 88/020
    # (unequal areas), so a set estimated at their tensor mean is off the GT but on the scanned faces
    sets = [gt_set(0, 80, 20)]
    faces = [GTFace(id=k, set_id=0, centroid=[0, k, 0], normal=o.dip_dd_to_normal(dip, 20).tolist(), area_m2=a,
                    extent_m=1.0, point_count=n)
             for k, (dip, a, n) in enumerate([(84, 1.0, 500), (88, 3.0, 50), (72, 4.0, 0)])]
    gt = GroundTruth(seed=0, frame_offset=[0, 0, 0], sets=sets, faces=faces, bolts=[])
    r = perfect_result(gt)
    seen = o.orientation_tensor_mean(np.array([faces[0].normal, faces[1].normal]), np.array([1.0, 3.0]))
    r.sets[0].normal = seen.tolist()
    s = score(gt, r)["sets"]
    m = s["matches"][0]
    assert m["angle_deg"] == pytest.approx(7.0, abs=0.05)  # the scored angle: to the GT set
    assert m["angle_to_scanned_deg"] == pytest.approx(0.0, abs=1e-6)
    assert s["mean_angle_to_scanned_deg"] == pytest.approx(0.0, abs=1e-6)
    faces[1].point_count = 0  # now only the 84/020 face was scanned
    assert score(gt, r)["sets"]["matches"][0]["angle_to_scanned_deg"] == pytest.approx(3.0, abs=0.05)
    faces[0].point_count = 0  # none scanned: no angle, and none in the mean
    s = score(gt, r)["sets"]
    assert s["matches"][0]["angle_to_scanned_deg"] is None and s["mean_angle_to_scanned_deg"] is None
