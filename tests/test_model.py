"""The results contract (compute/model.py, docs/results.md): JSON round trips, forward
compatibility, schema checks, non-finite numbers and points.ply."""
import json

import numpy as np
import pytest

from compute.model import (GT_SCHEMA, SCHEMA, Assessment, Bolt, Crossing, GroundTruth, GTBolt, GTFace, GTSet,
                           InputInfo, JointSet, Plane, PointCloud, Result)

OFF = [402310.0, 7005120.0, -1240.0]


def _strict_loads(text):
    def bad(token):
        raise AssertionError(f"non-standard JSON token {token}")
    return json.loads(text, parse_constant=bad)


def full_result() -> Result:
    return Result(
        input=InputInfo(path="/data/scan.las", points_raw=22_000_000, points_processed=700_123, frame_offset=OFF,
                        format="las", point_spacing_m=0.0123, support_radius_m=0.0588),
        sets=[JointSet(id=0, dip_deg=68.2, dip_direction_deg=114.1, normal=[0.85, -0.38, 0.37], fisher_k=41.5,
                       alpha95_deg=0.21, point_count=81234, plane_count=12, spacing_m=0.8, persistence_m=2.7)],
        planes=[Plane(id=3, set_id=0, centroid=[402311.25, 7005121.5, -1236.125], normal=[0.85, -0.38, 0.37],
                      dip_deg=68.2, dip_direction_deg=114.1, point_count=2211, area_m2=1.75,
                      outline=[[402311.0, 7005121.0, -1236.0], [402311.5, 7005121.0, -1236.2],
                               [402311.5, 7005122.0, -1236.3]])],
        bolts=[Bolt(id=7, centroid=[402312.0, 7005122.0, -1236.5], head=[402312.0, 7005122.0, -1236.6],
                    collar=[402312.0, 7005122.0, -1236.4], axis=[0.0, 0.0, 1.0], exposed_length_m=0.2,
                    roof_deviation_deg=4.5, trend_deg=0.0, plunge_deg=90.0, point_count=14, score=0.97, confidence=0.88,
                    crossed_plane_ids=[3], crossed_set_ids=[0], inside_cone_set_ids=[0])],
        assessment=Assessment(cone_half_angle_deg=30.0, bolt_length_m=2.4, persistence_margin_m=0.0,
                              bolts_outside_all_cones=[], unsupported_set_ids=[], per_set_bolt_count={"0": 1},
                              crossings=[Crossing(bolt_id=7, plane_id=3, set_id=0, beta_deg=61.0, depth_m=0.4,
                                                  point=[402312.0, 7005122.0, -1236.0])],
                              per_set_crossing_count={"0": 1}),
        timings_s={"read": 1.5, "total": 9.25},
        messages=["ok"],
    )


def test_result_json_round_trip_is_exact():
    r = full_result()
    text = r.to_json()
    d = _strict_loads(text)
    assert d["schema"] == SCHEMA and list(d)[0] == "schema"
    back = Result.from_dict(d)
    assert back == r
    # mine-grid doubles survive to the last bit
    assert back.planes[0].centroid[1] == 7005121.5 and back.input.frame_offset == OFF


def test_result_save_load_with_points(tmp_path):
    r = full_result()
    n = 5
    r.points = PointCloud(xyz=np.array(OFF) + np.arange(15.0).reshape(5, 3) * 1e-3,
                          set_id=np.array([0, 0, -1, -1, 0], np.int32), plane_id=np.array([3, 3, -1, -1, -1], np.int32),
                          bolt_id=np.array([-1, -1, 7, 7, -1], np.int32), intensity=np.linspace(0, 1, n).astype(np.float32),
                          normals=np.tile(np.float32([0, 0, 1]), (n, 1)))
    r.save(tmp_path / "results.json")
    r.points.save(tmp_path / "points.ply")
    back = Result.load(tmp_path, with_points=True)
    p, back.points = back.points, None
    r_json_part = full_result()
    assert back == r_json_part
    assert p.xyz.dtype == np.float64 and np.array_equal(p.xyz, r.points.xyz)
    for k in ("set_id", "plane_id", "bolt_id"):
        assert getattr(p, k).dtype == np.int32 and np.array_equal(getattr(p, k), getattr(r.points, k))
    assert np.array_equal(p.intensity, r.points.intensity) and np.array_equal(p.normals, r.points.normals)
    assert "points" not in _strict_loads((tmp_path / "results.json").read_text())


def test_points_ply_without_optional_columns_and_missing_required(tmp_path):
    from compute.plyio import read_ply, write_ply

    pc = PointCloud(xyz=np.zeros((3, 3)), set_id=np.full(3, -1, np.int32), plane_id=np.full(3, -1, np.int32),
                    bolt_id=np.full(3, -1, np.int32))
    pc.save(tmp_path / "points.ply")
    assert set(read_ply(tmp_path / "points.ply")) == {"x", "y", "z", "set_id", "plane_id", "bolt_id"}
    back = PointCloud.load(tmp_path / "points.ply")
    assert back.intensity is None and back.normals is None and len(back) == 3
    write_ply(tmp_path / "bad.ply", {"x": np.zeros(2), "y": np.zeros(2), "z": np.zeros(2)})
    with pytest.raises(ValueError, match="set_id"):
        PointCloud.load(tmp_path / "bad.ply")


def test_absent_sections_and_none_fields_are_left_out():
    r = Result(input=InputInfo(path="s.ply", points_raw=10))
    r.bolts = [Bolt(id=0, centroid=[0, 0, 0], head=[0, 0, 0], collar=[0, 0, 0], axis=[0, 0, 1], exposed_length_m=0.1,
                    roof_deviation_deg=None, trend_deg=0, plunge_deg=90)]
    d = _strict_loads(r.to_json())
    assert "sets" not in d and "planes" not in d and "assessment" not in d
    assert "roof_deviation_deg" not in d["bolts"][0] and "length_m" not in d["bolts"][0]
    back = Result.from_dict(d)
    assert back.sets is None and back.planes is None and back.bolts[0].roof_deviation_deg is None
    # an empty list (stage ran, found nothing) is kept and differs from absent
    r.sets = []
    assert Result.from_dict(_strict_loads(r.to_json())).sets == []


def test_unknown_fields_are_ignored_at_every_level():
    d = _strict_loads(full_result().to_json())
    d["future_block"] = {"a": 1}
    d["input"]["scanner"] = "X7"
    d["sets"][0]["roughness_jrc"] = 8
    d["planes"][0]["waviness"] = 0.1
    d["bolts"][0]["grout"] = "resin"
    d["assessment"]["wedges"] = []
    d["assessment"]["crossings"][0]["shear_mm"] = 0.0
    assert Result.from_dict(d) == full_result()


def test_wrong_or_missing_schema_is_a_clear_error(tmp_path):
    d = _strict_loads(full_result().to_json())
    for bad in ("rocksupport.results/2", None):
        d["schema"] = bad
        with pytest.raises(ValueError, match=r"unsupported schema.*rocksupport\.results/1"):
            Result.from_dict(d)
    (tmp_path / "results.json").write_text("{not json")
    with pytest.raises(ValueError, match="results.json: cannot read results"):
        Result.load(tmp_path)
    with pytest.raises(ValueError, match="cannot read results"):
        Result.load(tmp_path / "nowhere")


def test_non_finite_numbers_become_null():
    r = full_result()
    r.sets[0].fisher_k = float("inf")
    r.sets[0].alpha95_deg = float("nan")
    r.bolts[0].score = np.float64("-inf")
    r.planes[0].normal = [float("nan"), 0.0, 1.0]
    r.timings_s["floor"] = np.float32(2.5)  # numpy scalars become plain numbers
    text = r.to_json()
    d = _strict_loads(text)  # no NaN / Infinity tokens
    assert d["sets"][0]["fisher_k"] is None and d["sets"][0]["alpha95_deg"] is None
    assert d["bolts"][0]["score"] is None and d["planes"][0]["normal"] == [None, 0.0, 1.0]
    assert d["timings_s"]["floor"] == 2.5


def make_gt() -> GroundTruth:
    return GroundTruth(
        seed=3, frame_offset=OFF,
        sets=[GTSet(id=0, dip_deg=68.0, dip_direction_deg=114.0, normal=[0.85, -0.38, 0.37], kappa=60.0,
                    spacing_m=0.7, persistence_m=3.0, nominal_dip_deg=68.0, nominal_dip_direction_deg=114.0)],
        faces=[GTFace(id=0, set_id=0, centroid=[402311.0, 7005121.0, -1236.0], normal=[0.85, -0.38, 0.37],
                      area_m2=1.2, extent_m=1.6, point_count=5000)],
        bolts=[GTBolt(id=0, head=[1.0, 2.0, 3.0], collar=[1.0, 2.0, 3.2], tip=[1.0, 2.0, 5.4], axis=[0, 0, 1.0],
                      exposed_length_m=0.2, length_m=2.4, diameter_m=0.022, surface_normal=[0, 0, -1.0],
                      deviation_deg=0.0, location="back", raw_point_count=48, plate_point_count=70)],
        drive={"length_m": 30.0, "width_m": 5.0}, distractors=[{"kind": "cable"}], stats={"points": 10})


def test_ground_truth_round_trip_forward_compatible_and_checked(tmp_path):
    gt = make_gt()
    d = _strict_loads(gt.to_json())
    assert d["schema"] == GT_SCHEMA
    d["bolts"][0]["rust"] = True
    d["faces"][0]["roughness"] = 1
    d["new_top_level"] = 1
    (tmp_path / "gt.json").write_text(json.dumps(d))
    assert GroundTruth.load(tmp_path) == gt
    d["schema"] = "rocksupport.groundtruth/0"
    (tmp_path / "gt.json").write_text(json.dumps(d))
    with pytest.raises(ValueError, match="unsupported ground-truth schema"):
        GroundTruth.load(tmp_path / "gt.json")


def test_missing_required_field_names_it_and_the_file(tmp_path):
    d = _strict_loads(full_result().to_json())
    del d["sets"][0]["dip_deg"]
    (tmp_path / "results.json").write_text(json.dumps(d))
    with pytest.raises(ValueError, match=r"results\.json: JointSet: missing field\(s\) dip_deg"):
        Result.load(tmp_path)
    del d["input"]
    with pytest.raises(ValueError, match="InputInfo: expected an object"):
        Result.from_dict(d)
