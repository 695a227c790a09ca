"""The viewer's logic without a browser: what-if edits against the real assessment,
undo/redo, LOD and float32 precision at mine-grid offsets, rock picking, proposals."""
from __future__ import annotations

import argparse

import numpy as np
import pytest

from compute.assessment import assess
from compute.errors import InputError
from compute.orientation import axial_angle_deg, unit
from viewer.design import DesignModel
from viewer.lod import lod_indices
from viewer.sample import OFFSET, sample_result


@pytest.fixture(scope="module")
def result():
    return sample_result(n_points=20_000, seed=3)


@pytest.fixture()
def model(result):
    return DesignModel(result)


def loc(model, p):
    """Sample-drive coordinates (floor at z=0, x across, y along) -> the model's scene frame."""
    return np.asarray(p, dtype=np.float64) + OFFSET - model.origin


def _fresh(model):
    """The assessment function run afresh on the model's active layout."""
    return assess(model.sets, model.planes, model.active(), model.config)


def test_initial_assessment_matches_assess(model):
    out = _fresh(model)
    assert model.assessment.unsupported_set_ids == out.assessment.unsupported_set_ids == [2]
    for b in model.layout:
        assert b.crossed_plane_ids == out.per_bolt[b.id].crossed_plane_ids
        assert b.inside_cone_set_ids == out.per_bolt[b.id].inside_cone_set_ids


def test_move_keeps_collar_on_rock_and_changes_crossings(model):
    b = model.bolt(2)  # back bolt at y = 7.5, under no bedding plane
    assert b.crossed_plane_ids == []
    target = model.to_scene(b.collar) + [0.0, -5.5, 0.3]  # off the rock, under plane 0
    moved = model.move_bolt(2, target)
    c = model.to_scene(moved.collar)
    d, _ = model.surface.tree.query(c)
    assert d < 0.02  # snapped onto the rock surface
    assert abs(c[1] - target[1]) < 0.1
    assert moved.axis == pytest.approx(b.axis)
    assert np.allclose(np.asarray(moved.collar) - np.asarray(moved.axis) * moved.exposed_length_m, moved.head)
    assert moved.crossed_plane_ids == _fresh(model).per_bolt[2].crossed_plane_ids == [0]
    unsnapped = model.move_bolt(2, target, snap=False)
    assert np.allclose(model.to_scene(unsnapped.collar), target)


def test_rotation_changes_cone_status(model):
    assert model.bolt(1).inside_cone_set_ids == [0]
    tilt = unit([0.0, np.sin(np.radians(40)), np.cos(np.radians(40))])
    from viewer.geometry import quat_from_z
    model.begin_gesture()
    b = model.pose_bolt(1, model.to_scene(model.bolt(1).collar), quat_from_z(tilt)[0])
    assert axial_angle_deg(b.axis, tilt) < 1e-6
    expect = _fresh(model)
    assert b.inside_cone_set_ids == expect.per_bolt[1].inside_cone_set_ids == []
    assert 1 in model.assessment.bolts_outside_all_cones
    assert model.undo() and model.bolt(1).inside_cone_set_ids == [0]


def test_add_remove_undo_redo(model):
    assert model.counts().unsupported_set_ids == [2]
    west = loc(model, [-2.5, 4.0, 1.5])  # on the west wall
    nb = model.add_bolt(west, "pole", set_id=2, length_m=3.0)
    assert nb.status == "proposed" and nb.length_m == 3.0
    assert axial_angle_deg(nb.axis, model.sets[2].normal) < 1e-6
    assert np.dot(nb.axis, model.surface.inward(model.to_scene(nb.collar))) < 0  # into the rock
    assert model.counts().unsupported_set_ids == _fresh(model).assessment.unsupported_set_ids == []
    model.remove_bolt(5)  # the only bolt in set 1's cone
    assert model.bolt(5).status == "removed"
    assert model.counts().unsupported_set_ids == [1]
    assert model.counts().bolts == 6
    assert model.undo() and model.counts().unsupported_set_ids == []
    assert model.undo() and model.counts().unsupported_set_ids == [2]
    assert model.redo() and model.counts().unsupported_set_ids == []
    nn = model.add_bolt(west, "normal")
    assert axial_angle_deg(nn.axis, [1.0, 0, 0]) < 5  # the wall's normal
    tp = model.add_bolt(loc(model, [0.0, 3.0, 5.0]), "trend_plunge", trend_deg=90.0, plunge_deg=-80.0)
    # typed upward (plunge -80 towards 090): reported by its downward sense, 270/80
    assert tp.trend_deg == pytest.approx(270.0) and tp.plunge_deg == pytest.approx(80.0)
    assert tp.axis[2] > 0.9
    assert model.counts("asBuilt").unsupported_set_ids == [2]  # as-built untouched


def test_bad_edits_are_clear_errors(model):
    with pytest.raises(InputError, match="unknown set"):
        model.add_bolt([0, 3, 5], "pole", set_id=99)
    with pytest.raises(InputError, match="trend/plunge"):
        model.add_bolt([0, 3, 5], "trend_plunge", trend_deg=10.0, plunge_deg=120.0)
    with pytest.raises(InputError, match="length"):
        model.set_length(0, 0.05)
    with pytest.raises(KeyError):
        model.move_bolt(999, [0, 0, 0])
    assert not model.can_undo


def test_lod_cap_and_float32_precision(result):
    xyz = result.points.xyz
    idx, voxel = lod_indices(xyz, 5_000)
    assert 2_500 < len(idx) <= 5_000 and voxel > 0
    model = DesignModel(result)
    local = (xyz - model.origin).astype(np.float32)
    err = np.abs(local.astype(np.float64) + model.origin - xyz).max()
    assert err < 1e-5  # float32 about the scene origin: < 0.01 mm
    half = np.abs(xyz.astype(np.float16).astype(np.float64) - xyz).max()
    assert half > 0.1  # what viser's float16 default would do at these coordinates
    assert np.abs(model.origin - OFFSET).max() < 20


def test_pick_ray_hits_first_surface_point(model):
    s = model.surface
    o = loc(model, [0.0, 6.0, 1.7])
    hit = s.pick(o, [0.0, 0.0, 1.0])
    assert hit is not None and abs(hit[2] - loc(model, [0, 0, 5.0])[2]) < 0.06  # the crown of the back
    side = s.pick(o, [1.0, 0.0, 0.0])
    assert abs(side[0] - loc(model, [2.5, 0, 0])[0]) < 0.06  # the east wall
    assert s.pick(o + [0, 0, 40], [0.0, 0.0, 1.0]) is None  # pointing away from the drive
    ori = s.orientation(side)
    assert ori["dip_deg"] == pytest.approx(90, abs=6) and ori["dip_direction_deg"] == pytest.approx(270, abs=6)


def test_proposal_csv_round_trip(model, tmp_path):
    from viewer import proposal

    model.move_bolt(2, model.to_scene(model.bolt(2).collar) + [0, -5.5, 0])
    model.add_bolt(loc(model, [-2.5, 4.0, 1.5]), "pole", set_id=2)
    model.remove_bolt(5)
    written = proposal.save(model, tmp_path / "p.usda", base_stage=None)
    assert written == [tmp_path / "p.csv"]
    fresh = DesignModel(model.result)
    fresh.set_layout(proposal.load(fresh, tmp_path / "p.csv"))
    a, b = model.assessment, fresh.assessment
    assert a.unsupported_set_ids == b.unsupported_set_ids
    assert a.bolts_outside_all_cones == b.bolts_outside_all_cones
    assert [(c.bolt_id, c.plane_id) for c in a.crossings] == [(c.bolt_id, c.plane_id) for c in b.crossings]
    assert fresh.bolt(5).status == "removed"
    (tmp_path / "bad.csv").write_text("id,status\n1,asBuilt\n")
    with pytest.raises(InputError, match="not a proposal"):
        proposal.load(fresh, tmp_path / "bad.csv")


def test_usd_proposal_round_trip(result, tmp_path):
    usd = pytest.importorskip("usd_export")
    from viewer import proposal
    from viewer.loader import load_result

    usd.write_stage(result, tmp_path / "scene.usdc")
    base = load_result(tmp_path)  # through read_stage
    assert len(base.points) == len(result.points)
    model = DesignModel(base)
    model.move_bolt(1, model.to_scene(model.bolt(1).collar) + [0, 3.0, 0])
    model.add_bolt(loc(model, [-2.5, 4.0, 1.5]), "pole", set_id=2)
    model.remove_bolt(5)
    written = proposal.save(model, tmp_path / "proposal.usda", tmp_path / "scene.usdc")
    assert (tmp_path / "proposal.usda") in written and (tmp_path / "proposal.csv").is_file()
    again = DesignModel(load_result(tmp_path))
    again.set_layout(proposal.load(again, tmp_path / "proposal.usda"))
    assert again.assessment.unsupported_set_ids == model.assessment.unsupported_set_ids
    assert again.assessment.bolts_outside_all_cones == model.assessment.bolts_outside_all_cones
    assert sorted((c.bolt_id, c.plane_id) for c in again.assessment.crossings) == \
        sorted((c.bolt_id, c.plane_id) for c in model.assessment.crossings)
    assert np.allclose(again.bolt(1).collar, model.bolt(1).collar, atol=1e-6)


def test_cli_errors(tmp_path):
    from viewer import cli

    p = argparse.ArgumentParser()
    cli.configure(p)
    with pytest.raises(InputError, match="no such"):
        cli.build(p.parse_args([str(tmp_path / "missing")]))
    with pytest.raises(InputError, match="no scene.usdc and no results.json"):
        cli.build(p.parse_args([str(tmp_path)]))
    with pytest.raises(InputError, match="go together"):
        cli.build(p.parse_args(["--server", "127.0.0.1:1"]))
    with pytest.raises(InputError, match="max-points"):
        cli.build(p.parse_args([str(tmp_path), "--max-points", "0"]))


def test_result_folder_loads(result, tmp_path):
    from viewer.loader import load_result

    result.save(tmp_path / "results.json")
    result.points.save(tmp_path / "points.ply")
    r = load_result(tmp_path)
    assert len(r.points) == len(result.points) and len(r.bolts) == len(result.bolts)


def test_navigation_poses_and_minimap(model):
    from viewer.navigation import Navigator, minimap

    nav = Navigator(model)
    s = model.surface
    for name, pose in nav.presets().items():
        assert np.all(np.isfinite(pose["position"])) and np.linalg.norm(np.subtract(pose["look_at"], pose["position"])) > 0.5, name
    up = nav.presets()["look up at the back"]
    assert up["look_at"][2] - up["position"][2] > 2.0  # looking up at the back
    assert up["position"][2] == pytest.approx(s.floor_z(*up["position"][:2]) + nav.eye)
    for bid in (0, 5):  # a back bolt and the east-wall bolt
        pose = nav.bolt_pose(bid)
        head = model.to_scene(model.bolt(bid).head)
        assert np.allclose(pose["look_at"], head)
        p = np.asarray(pose["position"])
        assert p[2] == pytest.approx(s.floor_z(p[0], p[1]) + nav.eye)  # standing, at eye height
        view = unit(head - p)
        assert axial_angle_deg(view, model.bolt(bid).axis) > 30  # the bar seen from the side, not end-on
    plane = model.planes[0]
    pp = nav.plane_pose(plane.id)
    assert np.allclose(pp["look_at"], model.to_scene(plane.centroid))
    img = minimap(model, model.surface.xyz.astype(np.float32), [(np.array(up["position"]), np.array(up["look_at"]))],
                  selected=0)
    assert img.shape == (220, 220, 3) and img.dtype == np.uint8
    assert (img.reshape(-1, 3) == (80, 160, 255)).all(axis=1).sum() > 10  # the user's position is drawn
    from viewer import colors
    assert (img.reshape(-1, 3) == colors.SELECTED).all(axis=1).sum() > 5  # the selected bolt


class _Camera:
    """The server's copy of one browser camera (what viser's CameraHandle holds)."""

    def __init__(self, position, look_at):
        self.position, self.look_at, self.up_direction = tuple(position), tuple(look_at), (0.0, 0.0, 1.0)
        self.sent = []  # positions sent to the browser

    def __setattr__(self, name, value):
        if name == "position" and "sent" in self.__dict__:
            self.sent.append(tuple(value))
        object.__setattr__(self, name, value)


class _Client:
    client_id = 7

    def __init__(self, position, look_at):
        self.camera = _Camera(position, look_at)

    def atomic(self):
        import contextlib
        return contextlib.nullcontext()

    def report(self, position, look_at):
        """A camera message from the browser: it replaces the server's copy (as in viser)."""
        object.__setattr__(self.camera, "position", tuple(position))
        object.__setattr__(self.camera, "look_at", tuple(look_at))


def test_walk_mode_does_not_undo_a_pose_the_browser_has_not_reported_yet(model):
    """Walk mode puts each reported camera back at eye height. A report sent before the
    browser received a pose set here (a preset) must not be corrected: the correction
    would send the old place back and the preset would be lost (seen in CI as a camera that
    never arrived)."""
    from viewer.navigation import Navigator

    nav = Navigator(model)
    along = nav.presets()["along the drive"]
    old_p = np.asarray(nav.presets()["reset"]["position"], dtype=np.float64)
    old_la = np.asarray(nav.presets()["reset"]["look_at"], dtype=np.float64)
    assert abs(old_p[2] - nav.eye_at(*old_p[:2])) > 0.05  # the reset view is not at eye height
    client = _Client(old_p, old_la)
    nav.apply(client, along)
    assert client.camera.sent == [tuple(float(v) for v in along["position"])]
    client.report(old_p, old_la)  # stale: the browser's last report before it got `along`
    assert not nav.keep_eye_height(client) and len(client.camera.sent) == 1
    client.report(along["position"], along["look_at"])  # the browser now has the preset
    assert not nav.keep_eye_height(client)  # at eye height already
    # from here on a report off eye height is the user's own move: it is corrected
    client.report(old_p, old_la)
    assert nav.keep_eye_height(client)
    assert client.camera.sent[-1][2] == pytest.approx(nav.eye_at(*old_p[:2]))
    assert np.allclose(client.camera.sent[-1][:2], old_p[:2])
    nav.apply(client, along)
    nav.forget(client)  # it disconnected: nothing is kept for it, no report is waited for
    client.report(old_p, old_la)
    assert nav.keep_eye_height(client)


def test_view_command_prints_both_urls_and_serves(result, tmp_path):
    """`rocksupport view FOLDER --port P`: viser on P, the XR page on P + 1 (both printed),
    the XR page's state is the model's assessment."""
    import json
    import socket
    import subprocess
    import sys
    import urllib.request

    from viewer.xr.server import NODE
    if not (NODE / "three" / "build" / "three.module.js").is_file():
        pytest.skip("viewer/xr/node_modules not installed")
    result.save(tmp_path / "results.json")
    result.points.save(tmp_path / "points.ply")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen([sys.executable, "-m", "compute.cli", "view", str(tmp_path), "--port", str(port)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        seen = []
        while not (seen and seen[-1].startswith("viewer:")) and len(seen) < 40:
            seen.append(proc.stdout.readline())  # viser prints its own banner first
        lines = [seen[-1], proc.stdout.readline()]
        text = "".join(seen + lines[1:])
        assert f"viewer:   http://localhost:{port}" in lines[0], text
        assert f"XR page:  http://localhost:{port + 1}/" in lines[1], text
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=20) as r:
            assert r.status == 200
        with urllib.request.urlopen(f"http://127.0.0.1:{port + 1}/state.json", timeout=20) as r:
            state = json.loads(r.read())
        expect = assess(result.sets, result.planes, result.bolts)
        assert state["counts"]["unsupported_set_ids"] == expect.assessment.unsupported_set_ids == [2]
        assert sorted(b["id"] for b in state["bolts"]) == sorted(b.id for b in result.bolts)
        with urllib.request.urlopen(f"http://127.0.0.1:{port + 1}/three/build/three.module.js", timeout=20) as r:
            assert r.status == 200
    finally:
        proc.terminate()
        proc.wait(20)


def test_bolt_table_sorts_by_confidence_and_the_selection_shows_it(result):
    """Least sure detections first (proposals, judged by no verifier, last); the selected
    bolt's panel gives its confidence, and none for a bolt without one."""
    import dataclasses
    import re

    from viewer import tables

    r = dataclasses.replace(result, bolts=[dataclasses.replace(b, confidence=None if i == 0 else 1 - 0.05 * i)
                                           for i, b in enumerate(result.bolts)])
    m = DesignModel(r)
    ids = [int(x) for x in re.findall(r"<tr style='[^']*'><td style='padding:1px 3px'>(\d+)\*?</td>",
                                      tables.bolts_html(m, "confidence"))]
    assert ids == [b.id for b in r.bolts[1:][::-1]] + [r.bolts[0].id]
    assert "detection confidence 0.95" in tables.selection_html(m, r.bolts[1].id)
    assert "confidence" not in tables.selection_html(m, r.bolts[0].id)
    from viewer import colors
    from viewer.scene import BOLT_COLOURINGS, bolt_colours

    assert "confidence" in BOLT_COLOURINGS
    col, rng = bolt_colours(m, r.bolts, "confidence")
    grey = colors.scalar(np.array([np.nan]))[0]
    assert rng == (0.5, 1.0) and (col[0] == grey).all() and not (col[1] == grey).all()
    assert not (col[1] == col[-1]).all()  # 0.95 and the least sure differ in colour
