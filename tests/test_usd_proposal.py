"""Proposal layers over an as-built stage: overrides only, base untouched, recomputed
assessment, zero validation errors, moved cylinders' ends on their new bars."""
from __future__ import annotations

import copy
import hashlib

import numpy as np
import pytest

from compute.assessment import assess
from compute.config import AssessmentConfig
from compute.errors import InputError
from usd_export import read_stage, write_proposal, write_stage
from usd_export.geometry import bolt_bar
from usd_export.sample import sample_result
from usd_export.validation import cylinder_ends, validation_errors

from pxr import Sdf, Usd  # noqa: E402


@pytest.fixture()
def base(tmp_path):
    r = sample_result(n_points=1500, n_planes=12, n_bolts=8, seed=5)
    write_stage(r, tmp_path / "scene.usdc")
    return r, tmp_path / "scene.usdc"


def _shift(b, dx):
    for k in ("head", "collar", "centroid"):
        setattr(b, k, (np.asarray(getattr(b, k)) + dx).tolist())


def _layout(r):
    lay = copy.deepcopy(r.bolts)
    _shift(lay[2], [0.6, 0.0, 0.0])  # moved
    lay[2].status = "proposed"
    ax = np.asarray([0.3, -0.2, 1.0]) / np.linalg.norm([0.3, -0.2, 1.0])  # rotated about the collar
    lay[4].axis = ax.tolist()
    lay[4].head = (np.asarray(lay[4].collar) - ax * lay[4].exposed_length_m).tolist()
    lay[5].status = "removed"
    new = copy.deepcopy(r.bolts[6])
    new.id, new.status, new.length_m = -1, "proposed", 3.0
    _shift(new, [0.0, 0.5, 0.0])
    return lay + [new]


def test_proposal_overrides_and_recomputed_assessment(base):
    r, scene = base
    before = hashlib.sha256(scene.read_bytes()).hexdigest()
    path = scene.parent / "proposal.usda"
    written = write_proposal(scene, _layout(r), path)
    assert hashlib.sha256(scene.read_bytes()).hexdigest() == before  # never edits the base
    assert validation_errors(path, include_warnings=True) == []
    layer = Sdf.Layer.FindOrOpen(str(path))
    assert list(layer.subLayerPaths) == ["./scene.usdc"]
    assert layer.GetPrimAtPath("/World/Scan") is None  # no geometry copied
    assert layer.GetPrimAtPath("/World/Bolts/Bolt_001") is None  # untouched bolt: no opinion
    assert layer.GetPrimAtPath("/World/Bolts/Bolt_002").specifier == Sdf.SpecifierOver
    assert layer.GetPrimAtPath("/World/Bolts/Bolt_005").active is False
    assert layer.GetPrimAtPath("/World/Bolts/Bolt_008").specifier == Sdf.SpecifierDef  # new id after 0..7
    assert path.stat().st_size < 20_000

    back = read_stage(path)
    assert [(b.id, b.status) for b in back.bolts] == [(b.id, b.status) for b in written]
    assert [b.id for b in written] == list(range(9)) and written[8].status == "proposed"
    for w, b in zip(written, back.bolts):
        for k in ("head", "collar", "axis", "centroid"):
            assert getattr(b, k) == getattr(w, k), (b.id, k)
        assert b.length_m == w.length_m and b.crossed_plane_ids == w.crossed_plane_ids
    # the proposal's assessment is the assessment of its layout, not the base's
    a = r.assessment
    cfg = AssessmentConfig(cone_half_angle_deg=a.cone_half_angle_deg, bolt_length_m=a.bolt_length_m,
                           persistence_margin_m=a.persistence_margin_m)
    expect = assess(r.sets, r.planes, written, cfg).assessment
    assert back.assessment.bolts_outside_all_cones == expect.bolts_outside_all_cones
    assert back.assessment.per_set_crossing_count == expect.per_set_crossing_count
    assert [(c.bolt_id, c.plane_id) for c in back.assessment.crossings] == \
        [(c.bolt_id, c.plane_id) for c in expect.crossings]
    assert 5 not in [c.bolt_id for c in back.assessment.crossings]
    assert read_stage(scene).assessment == r.assessment  # base still reads as built
    assert back.points is not None and len(back.points) == len(r.points)


def test_moved_and_new_cylinders_follow_their_bars(base):
    r, scene = base
    path = scene.parent / "proposal.usda"
    written = write_proposal(scene, _layout(r), path)
    stage = Usd.Stage.Open(str(path))
    off = np.asarray(r.input.frame_offset)
    for b in written:
        if b.status == "removed":
            assert not stage.GetPrimAtPath(f"/World/Bolts/Bolt_{b.id:03d}").IsActive()
            continue
        bar = bolt_bar(b, r.assessment.bolt_length_m)
        lo, hi = cylinder_ends(stage.GetPrimAtPath(f"/World/Bolts/Bolt_{b.id:03d}"))
        assert np.linalg.norm(lo + off - bar.head) < 1e-3 and np.linalg.norm(hi + off - bar.tip) < 1e-3, b.id


def test_given_assessment_is_written_as_is_and_omitted_bolts_are_removed(base):
    r, scene = base
    a = copy.deepcopy(r.assessment)
    a.unsupported_set_ids = [0, 1, 2, 3, 4, 5]
    written = write_proposal(scene, r.bolts[:3], scene.parent / "p.usda", assessment=a)
    back = read_stage(scene.parent / "p.usda")
    assert back.assessment.unsupported_set_ids == [0, 1, 2, 3, 4, 5]
    assert [b.status for b in back.bolts] == ["asBuilt"] * 3 + ["removed"] * 5
    assert [b.status for b in written] == [b.status for b in back.bolts]


def test_proposal_errors(base):
    r, scene = base
    with pytest.raises(InputError, match="usda"):
        write_proposal(scene, r.bolts, scene.parent / "p.usdc")
    with pytest.raises(InputError, match="duplicate"):
        write_proposal(scene, [r.bolts[0], r.bolts[0]], scene.parent / "p.usda")
    bad = copy.deepcopy(r.bolts[0])
    bad.status = "planned"
    with pytest.raises(InputError, match="status"):
        write_proposal(scene, [bad], scene.parent / "p.usda")
    assert not (scene.parent / "p.usda").exists()
    assert sorted(p.name for p in scene.parent.iterdir()) == ["scene.usdc"]
