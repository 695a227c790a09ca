"""Protocol: committed stubs are current; model <-> proto conversion is lossless."""
from pathlib import Path

import pytest

from compute import model as m
from compute.service import codegen, convert


def test_regenerating_stubs_changes_nothing(tmp_path):
    files = codegen.generate(out_root=tmp_path)
    assert len(files) == 3 * len(codegen.proto_files())
    for f in files:
        committed = codegen.PROTO_ROOT / f.relative_to(tmp_path)
        assert committed.is_file(), f"{committed} is not committed; run `make proto`"
        assert f.read_bytes() == committed.read_bytes(), f"{committed.name} is stale; run `make proto`"


def test_every_model_field_has_a_message_field():
    assert convert.unmirrored_fields() == []


def _result() -> m.Result:
    return m.Result(
        input=m.InputInfo(path="scan.ply", points_raw=12345, points_processed=999,
                          frame_offset=[402300.0, 7005100.0, -1240.0], format="ply",
                          point_spacing_m=0.012, support_radius_m=None),
        sets=[m.JointSet(id=0, dip_deg=68.0, dip_direction_deg=114.0, normal=[0.85, -0.38, 0.37],
                         fisher_k=80.5, alpha95_deg=0.4, point_count=5000, plane_count=2,
                         spacing_m=None, persistence_m=1.7)],
        planes=[m.Plane(id=3, set_id=0, centroid=[402310.123456789, 7005120.987654321, -1238.5],
                        normal=[0.85, -0.38, 0.37], dip_deg=68.0, dip_direction_deg=114.0,
                        point_count=321, area_m2=1.25,
                        outline=[[402310.0, 7005120.0, -1238.0], [402311.0, 7005120.5, -1238.2],
                                 [402310.5, 7005121.0, -1237.9]])],
        bolts=[m.Bolt(id=7, centroid=[1.0, 2.0, 3.0], head=[1.0, 2.0, 2.9], collar=[1.0, 2.0, 3.1],
                      axis=[0.0, 0.0, 1.0], exposed_length_m=0.2, roof_deviation_deg=None,
                      trend_deg=0.0, plunge_deg=90.0, point_count=40, score=0.93, confidence=0.81, length_m=None,
                      status="asBuilt", crossed_plane_ids=[3], crossed_set_ids=[0], inside_cone_set_ids=[])],
        assessment=m.Assessment(cone_half_angle_deg=15.0, bolt_length_m=2.4, persistence_margin_m=0.0,
                                bolts_outside_all_cones=[7], unsupported_set_ids=[0],
                                per_set_bolt_count={"0": 0},
                                crossings=[m.Crossing(7, 3, 0, 21.5, 0.84, [1.0, 2.0, 3.94])],
                                per_set_crossing_count={"0": 1}),
        timings_s={"read": 0.5, "total": 3.25},
        messages=["a note"],
    )


def test_result_round_trip_is_exact():
    r = _result()
    back = convert.from_proto(m.Result, convert.to_proto(r))
    assert back.to_dict() == r.to_dict()
    assert back.bolts[0].roof_deviation_deg is None and back.input.support_radius_m is None
    assert back.sets[0].spacing_m is None and back.sets[0].persistence_m == 1.7


def test_absent_lists_stay_absent_and_empty_lists_stay_empty():
    r = m.Result(input=m.InputInfo(path="x", points_raw=1), sets=[], planes=None, bolts=None)
    back = convert.from_proto(m.Result, convert.to_proto(r))
    assert back.sets == [] and back.planes is None and back.bolts is None and back.assessment is None


def test_round_trip_through_wire_bytes():
    from rocksupport.v1 import results_pb2

    msg = convert.to_proto(_result())
    again = results_pb2.Result.FromString(msg.SerializeToString())
    assert convert.from_proto(m.Result, again).to_dict() == _result().to_dict()


def test_options_round_trip_keeps_types():
    opts = {"voxel": {"size_m": 0.03}, "outliers": {"k": 8}, "usd": {"enabled": False},
            "bolts": {"method": "geometric", "weights": None, "protrusion_more_normal_scales_m": [0.2, 0.8]}}
    back = convert.options_from_proto(convert.options_to_proto(opts))
    assert back == opts
    assert type(back["outliers"]["k"]) is int and type(back["voxel"]["size_m"]) is float


def test_option_key_without_stage_is_rejected():
    from rocksupport.v1 import service_pb2 as spb

    with pytest.raises(ValueError, match="stage.field"):
        convert.options_from_proto({"size_m": spb.OptionValue(double_value=1.0)})


def test_service_options_check_names_types_and_ranges():
    from compute.errors import InputError
    from compute.service.servicer import check_options

    check_options({"voxel": {"size_m": 0.05}, "outliers": {"std_ratio": 2}})
    for bad, word in [({"voxel": {"size_m": 5.0}}, "voxel.size_m"), ({"nope": {}}, "nope"),
                      ({"voxel": {"bogus": 1}}, "voxel.bogus"), ({"outliers": {"k": "six"}}, "outliers.k"),
                      ({"outliers": {"k": True}}, "outliers.k"), ({"usd": {"enabled": 1}}, "usd.enabled")]:
        with pytest.raises(InputError, match=word.replace(".", r"\.")):
            check_options(bad)
