"""Support assessment: cone test, crossing test, the fast path against the loop reference."""
import numpy as np
import pytest

from compute.assessment import apply_assessment, assess, assess_result, assessment_stage
from compute.assessment.layouts import random_layout
from compute.config import AssessmentConfig
from compute.errors import InputError
from compute.model import Bolt, InputInfo, JointSet, Plane, Result
from compute.orientation import dip_dd_to_normal, line_trend_plunge, normal_to_dip_dd

OFF = np.array([402310.0, 7005120.0, -1240.0])  # mine-grid frame


def jset(i, dip, dd):
    return JointSet(id=i, dip_deg=dip, dip_direction_deg=dd, normal=dip_dd_to_normal(dip, dd).tolist(),
                    fisher_k=50.0, alpha95_deg=2.0, point_count=100)


def square_plane(pid, sid, centre, half=1.0, z_normal=True, outline=None):
    """Horizontal plane (normal +z) through ``centre`` (local), square outline of side 2*half."""
    c = OFF + np.asarray(centre, float)
    if outline is None:
        outline = [[-half, -half], [half, -half], [half, half], [-half, half]]
    pts = [(c + [x, y, 0.0]).tolist() for x, y in outline]
    return Plane(id=pid, set_id=sid, centroid=c.tolist(), normal=[0.0, 0.0, 1.0], dip_deg=0.0,
                 dip_direction_deg=0.0, point_count=100, area_m2=4 * half * half, outline=pts)


def bolt(bid, collar, axis, exposed=0.1, length=None, status="asBuilt"):
    c = OFF + np.asarray(collar, float)
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    t, p = line_trend_plunge(a)
    return Bolt(id=bid, centroid=(c - a * exposed / 2).tolist(), head=(c - a * exposed).tolist(),
                collar=c.tolist(), axis=a.tolist(), exposed_length_m=exposed, roof_deviation_deg=0.0,
                trend_deg=float(t), plunge_deg=float(p), length_m=length, status=status)


def test_vertical_bolt_crosses_horizontal_plane_at_right_depth_and_beta():
    sets = [jset(0, 0, 0)]
    planes = [square_plane(7, 0, [0, 0, 1.0])]
    out = assess(sets, planes, [bolt(1, [0.2, 0.3, 0.0], [0, 0, 1])])
    (c,) = out.assessment.crossings
    assert (c.bolt_id, c.plane_id, c.set_id) == (1, 7, 0)
    assert c.depth_m == pytest.approx(1.0, abs=1e-9)
    assert c.beta_deg == pytest.approx(90.0, abs=1e-6)
    assert np.allclose(c.point, OFF + [0.2, 0.3, 1.0], atol=1e-9)
    pb = out.per_bolt[1]
    assert pb.crossed_plane_ids == [7] and pb.crossed_set_ids == [0] and pb.inside_cone_set_ids == [0]
    assert out.assessment.per_set_crossing_count == {"0": 1}


def test_inclined_bolt_beta_is_90_minus_psi():
    planes = [square_plane(0, 0, [0, 0, 1.0], half=3)]
    a = np.array([np.sin(np.radians(25)), 0, np.cos(np.radians(25))])
    out = assess([jset(0, 0, 0)], planes, [bolt(0, [0, 0, 0], a)])
    (c,) = out.assessment.crossings
    assert c.beta_deg == pytest.approx(65.0, abs=1e-6)
    assert c.depth_m == pytest.approx(1 / np.cos(np.radians(25)), abs=1e-6)
    assert out.per_bolt[0].psi_deg[0] == pytest.approx(25.0, abs=1e-6)


def test_bar_length_and_exposed_part_limit_the_reach():
    planes = [square_plane(0, 0, [0, 0, 2.0])]
    sets = [jset(0, 0, 0)]
    # default 2.4 m bar, 0.3 m exposed -> 2.1 m embedded: reaches z = 2
    assert len(assess(sets, planes, [bolt(0, [0, 0, 0], [0, 0, 1], exposed=0.3)]).assessment.crossings) == 1
    # 0.5 m exposed -> 1.9 m embedded: short of the plane
    assert assess(sets, planes, [bolt(0, [0, 0, 0], [0, 0, 1], exposed=0.5)]).assessment.crossings == []
    # explicit bar length overrides the config, and the config default is honoured
    assert assess(sets, planes, [bolt(0, [0, 0, 0], [0, 0, 1], exposed=0.5, length=3.0)]).assessment.crossings
    cfg = AssessmentConfig(bolt_length_m=1.5)
    assert assess(sets, planes, [bolt(0, [0, 0, 0], [0, 0, 1], exposed=0.1)], cfg).assessment.crossings == []
    # plane behind the collar (in the drive) is not crossed
    behind = [square_plane(0, 0, [0, 0, -0.5])]
    assert assess(sets, behind, [bolt(0, [0, 0, 0], [0, 0, 1])]).assessment.crossings == []


def test_outline_and_persistence_margin():
    sets = [jset(0, 0, 0)]
    planes = [square_plane(0, 0, [0, 0, 1.0], half=1.0)]
    outside = [bolt(0, [1.15, 0, 0], [0, 0, 1])]  # 0.15 m beyond the edge
    assert assess(sets, planes, outside).assessment.crossings == []
    grown = assess(sets, planes, outside, AssessmentConfig(persistence_margin_m=0.2))
    assert len(grown.assessment.crossings) == 1 and grown.assessment.persistence_margin_m == 0.2
    assert assess(sets, planes, outside, AssessmentConfig(persistence_margin_m=0.1)).assessment.crossings == []


def test_concave_outline_notch_is_not_crossed():
    # L-shaped outline: the notch at (+0.5, +0.5) lies inside the convex hull but outside the polygon
    L = [[-1, -1], [1, -1], [1, 0], [0, 0], [0, 1], [-1, 1]]
    planes = [square_plane(0, 0, [0, 0, 1.0], outline=L)]
    sets = [jset(0, 0, 0)]
    assert assess(sets, planes, [bolt(0, [0.5, 0.5, 0], [0, 0, 1])]).assessment.crossings == []
    assert len(assess(sets, planes, [bolt(0, [-0.5, 0.5, 0], [0, 0, 1])]).assessment.crossings) == 1


def test_cone_test_unsupported_sets_and_outside_bolts():
    sets = [jset(0, 0, 0), jset(1, 80, 90), jset(2, 45, 180)]
    tilt = lambda deg: [np.sin(np.radians(deg)), 0, np.cos(np.radians(deg))]  # noqa: E731
    bolts = [bolt(0, [0, 0, 0], tilt(14.9)), bolt(1, [1, 0, 0], tilt(15.1)), bolt(2, [2, 0, 0], [0, 0, 1]),
             bolt(3, [3, 0, 0], [0, 0, 1], status="removed"), bolt(4, [4, 0, 0], [1, 0, 0.1])]
    a = assess(sets, [], bolts).assessment
    assert a.cone_half_angle_deg == 15.0
    # set 1 (80/090) pole is near horizontal east-west: bolt 4 (almost horizontal east) is inside
    assert a.per_set_bolt_count == {"0": 2, "1": 1, "2": 0}
    assert a.bolts_outside_all_cones == [1]
    assert a.unsupported_set_ids == [2]
    wide = assess(sets, [], bolts, AssessmentConfig(cone_half_angle_deg=50)).assessment
    assert wide.bolts_outside_all_cones == [] and wide.unsupported_set_ids == []
    # the cone test is axial: a bolt pointing down is the same line as one pointing up
    flipped = assess(sets, [], [bolt(0, [0, 0, 0], [0, 0, -1])]).assessment
    assert flipped.per_set_bolt_count["0"] == 1


def test_removed_bolts_are_ignored_and_cleared_in_the_result():
    sets = [jset(0, 0, 0)]
    planes = [square_plane(0, 0, [0, 0, 1.0])]
    b = bolt(5, [0, 0, 0], [0, 0, 1], status="removed")
    b.crossed_plane_ids, b.inside_cone_set_ids = [0], [0]
    r = Result(input=InputInfo(path="x", points_raw=0), sets=sets, planes=planes, bolts=[b])
    out = assess_result(r)
    assert out.per_bolt == {} and out.assessment.crossings == []
    assert out.assessment.unsupported_set_ids == [0]
    assert b.crossed_plane_ids == [] and b.inside_cone_set_ids == []


@pytest.mark.parametrize("seed,margin,half", [(0, 0.0, 15.0), (1, 0.25, 15.0), (2, 0.0, 25.0), (3, 0.6, 10.0)])
def test_fast_path_agrees_with_loop_reference(seed, margin, half):
    sets, planes, bolts = random_layout(40, 60, seed=seed)
    cfg = AssessmentConfig(cone_half_angle_deg=half, persistence_margin_m=margin)
    fast = assess(sets, planes, bolts, cfg)
    ref = assess(sets, planes, bolts, cfg, reference=True)
    assert len(ref.assessment.crossings) > 5  # the layout does exercise the crossing test
    key = lambda c: (c.bolt_id, c.plane_id)  # noqa: E731
    fc, rc = sorted(fast.assessment.crossings, key=key), sorted(ref.assessment.crossings, key=key)
    assert [key(c) for c in fc] == [key(c) for c in rc]
    for a, b in zip(fc, rc):
        assert a.depth_m == pytest.approx(b.depth_m, abs=1e-6)
        assert a.beta_deg == pytest.approx(b.beta_deg, abs=1e-5)
        assert np.allclose(a.point, b.point, atol=1e-6)
    for name in ("bolts_outside_all_cones", "unsupported_set_ids", "per_set_bolt_count", "per_set_crossing_count"):
        assert getattr(fast.assessment, name) == getattr(ref.assessment, name)
    for bid, o in fast.per_bolt.items():
        r = ref.per_bolt[bid]
        assert (o.crossed_plane_ids, o.crossed_set_ids, o.inside_cone_set_ids) == \
               (r.crossed_plane_ids, r.crossed_set_ids, r.inside_cone_set_ids)


def test_random_layout_is_drive_like():
    sets, planes, bolts = random_layout(200, 300, seed=1)
    out = assess(sets, planes, bolts)
    a = out.assessment
    assert 50 < len(a.crossings) < 2000
    assert all(0 <= c.beta_deg <= 90 and 0 <= c.depth_m <= 3.0 for c in a.crossings)
    assert len(out.per_bolt) == sum(b.status != "removed" for b in bolts)


def test_plane_orientation_in_layout_matches_its_normal():
    _, planes, _ = random_layout(1, 5, seed=4)
    for p in planes:
        d, dd = normal_to_dip_dd(np.array(p.normal))
        assert (float(d), float(dd)) == pytest.approx((p.dip_deg, p.dip_direction_deg))


def test_bad_inputs_give_clear_errors():
    sets = [jset(0, 0, 0)]
    b = bolt(3, [0, 0, 0], [0, 0, 1])
    b.axis = [0, 0, 0]
    with pytest.raises(InputError, match="bolt 3: axis"):
        assess(sets, [], [b])
    b = bolt(4, [0, 0, 0], [0, 0, 1])
    b.collar = [float("nan"), 0, 0]
    with pytest.raises(InputError, match="bolt 4: collar"):
        assess(sets, [], [b])
    with pytest.raises(InputError, match="duplicate bolt id 1"):
        assess(sets, [], [bolt(1, [0, 0, 0], [0, 0, 1]), bolt(1, [1, 0, 0], [0, 0, 1])])
    b = bolt(2, [0, 0, 0], [0, 0, 1], length=-1.0)
    with pytest.raises(InputError, match="bolt 2: length_m"):
        assess(sets, [], [b])
    p = square_plane(9, 0, [0, 0, 1])
    p.outline = [[0, 0, "a"]] * 4
    with pytest.raises(InputError, match="plane 9: outline"):
        assess(sets, [p], [])
    with pytest.raises(InputError, match="cone_half_angle_deg"):
        assess(sets, [], [], AssessmentConfig(cone_half_angle_deg=0))


class _Ctx:
    def __init__(self, result):
        self.result = result
        self.events = []

    def progress(self, *a):
        self.events.append(a)


def test_stage_fills_result_and_survives_json_round_trip():
    sets, planes, bolts = random_layout(30, 40, seed=5)
    r = Result(input=InputInfo(path="x", points_raw=0), sets=sets, planes=planes, bolts=bolts)
    ctx = _Ctx(r)
    assessment_stage(ctx, AssessmentConfig())
    assert r.assessment is not None and ctx.events
    back = Result.from_dict(r.to_dict())
    assert back.assessment.crossings == r.assessment.crossings
    assert [b.inside_cone_set_ids for b in back.bolts] == [b.inside_cone_set_ids for b in r.bolts]
    # re-assessing the loaded result reproduces it (pure function of the layout)
    again = assess(back.sets, back.planes, back.bolts)
    assert again.assessment == r.assessment
    apply_assessment(back, again)
    assert [b.crossed_plane_ids for b in back.bolts] == [b.crossed_plane_ids for b in r.bolts]


def test_stage_without_bolts_leaves_assessment_absent():
    r = Result(input=InputInfo(path="x", points_raw=0), sets=[jset(0, 0, 0)], planes=[], bolts=None)
    assessment_stage(_Ctx(r), AssessmentConfig())
    assert r.assessment is None and any("no bolts" in m for m in r.messages)
