"""USD stage: layout, validation, round trip, bolt cylinder ends at mine-grid offsets."""
from __future__ import annotations

import dataclasses
import hashlib

import numpy as np
import pytest

from compute.errors import InputError
from compute.model import InputInfo, Result
from usd_export import read_stage, write_stage
from usd_export.geometry import bolt_bar
from usd_export.sample import MINE_ORIGIN, sample_result
from usd_export.stage import write_georef
from usd_export.validation import cylinder_ends, validation_errors

pxr = pytest.importorskip("pxr")
from pxr import Sdf, Usd, UsdGeom  # noqa: E402

TOL_M = 1e-3  # bolt ends, input frame
OUTLINE_TOL_M = 1e-4  # float32 local geometry restored to the input frame


@pytest.fixture(scope="module")
def result():
    return sample_result(n_points=3000, n_planes=14, n_bolts=9, seed=3)


@pytest.fixture(scope="module")
def scene(result, tmp_path_factory):
    d = tmp_path_factory.mktemp("usd")
    write_stage(result, d / "scene.usdc")
    return d / "scene.usdc"


def test_scene_passes_every_validator(scene):
    assert validation_errors(scene, include_warnings=True) == []


def test_the_validators_are_loaded_and_catch_a_bad_stage(tmp_path):
    """Guards the zero-error checks against passing vacuously: every registered validator
    (usd-core's ~30, including the usdz package ones) is run and they do report errors."""
    from pxr import UsdValidation

    names = {v.GetMetadata().name for v in UsdValidation.ValidationRegistry().GetOrLoadAllValidators()}
    assert len(names) >= 20 and {"usdUtilsValidators:UsdzPackageValidator",
                                 "usdGeomValidators:StageMetadataChecker"} <= names
    bad = tmp_path / "bad.usda"
    s = Usd.Stage.CreateNew(str(bad))
    UsdGeom.Xform.Define(s, "/World")  # no metersPerUnit, upAxis or defaultPrim
    s.GetRootLayer().Save()
    errs = validation_errors(bad)
    assert any("MetersPerUnit" in e for e in errs) and any("DefaultPrim" in e for e in errs)


def test_layout_and_metadata(scene, result):
    stage = Usd.Stage.Open(str(scene))
    assert Sdf.FileFormat.FindByExtension("usdc") == stage.GetRootLayer().GetFileFormat()
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert stage.GetDefaultPrim().GetPath() == Sdf.Path("/World")
    meta = stage.GetRootLayer().customLayerData["rocksupport"]
    assert meta["resultsSchema"] == "rocksupport.results/1"
    world = stage.GetPrimAtPath("/World")
    off = world.GetAttribute("rocksupport:frameOffset")
    assert off.GetTypeName() == Sdf.ValueTypeNames.Double3
    assert list(off.Get()) == list(meta["frameOffset"]) == result.input.frame_offset
    scan = UsdGeom.Points(stage.GetPrimAtPath("/World/Scan"))
    assert scan.GetPointsAttr().GetTypeName() == Sdf.ValueTypeNames.Point3fArray
    assert scan.GetWidthsInterpolation() == UsdGeom.Tokens.constant
    pv = UsdGeom.PrimvarsAPI(scan)
    colour = pv.GetPrimvar("displayColor")
    assert colour.IsIndexed() and len(colour.GetIndices()) == len(result.points)
    for name in ("setId", "planeId", "boltId"):
        assert pv.GetPrimvar(name).GetTypeName() == Sdf.ValueTypeNames.IntArray
    for s in result.sets:
        sp = stage.GetPrimAtPath(f"/World/Sets/Set_{s.id:02d}")
        assert sp and sp.GetAttribute("rocksupport:fisherK").Get() == s.fisher_k
        assert sp.GetAttribute("rocksupport:dipDeg").Get() == s.dip_deg
        assert sp.GetAttribute("rocksupport:dipDirectionDeg").Get() == s.dip_direction_deg
    for p in result.planes:
        prim = stage.GetPrimAtPath(f"/World/Sets/Set_{p.set_id:02d}/Plane_{p.id:04d}")
        mesh = UsdGeom.Mesh(prim)
        assert mesh and mesh.GetDoubleSidedAttr().Get() is True
        assert list(mesh.GetFaceVertexCountsAttr().Get()) == [len(p.outline)]
        assert mesh.GetExtentAttr().Get() is not None
        assert prim.GetAttribute("rocksupport:areaM2").GetDocumentation().endswith("(m^2)")
        T = Sdf.ValueTypeNames
        for name, kind, unit in (("dipDeg", T.Double, "degrees"), ("dipDirectionDeg", T.Double, "degrees"),
                                 ("areaM2", T.Double, "m^2"), ("pointCount", T.Int, "count"), ("setId", T.Int, "")):
            a = prim.GetAttribute("rocksupport:" + name)
            assert a.GetTypeName() == kind and unit in a.GetDocumentation(), name
        assert prim.GetAttribute("rocksupport:setId").Get() == p.set_id
        mat = pxr.UsdShade.MaterialBindingAPI(prim).ComputeBoundMaterial()[0]
        shader = pxr.UsdShade.Shader(mat.GetSurfaceOutput().GetConnectedSource()[0])
        assert shader.GetIdAttr().Get() == "UsdPreviewSurface"
    for b in result.bolts:
        prim = stage.GetPrimAtPath(f"/World/Bolts/Bolt_{b.id:03d}")
        cyl = UsdGeom.Cylinder(prim)
        assert cyl and cyl.GetAxisAttr().Get() == "Z"
        ops = UsdGeom.Xformable(prim).GetOrderedXformOps()
        assert [o.GetOpType() for o in ops] == [UsdGeom.XformOp.TypeTranslate, UsdGeom.XformOp.TypeOrient]
        assert all(o.GetPrecision() == UsdGeom.XformOp.PrecisionDouble for o in ops)
        assert prim.GetAttribute("rocksupport:insideCone").Get() == bool(b.inside_cone_set_ids)
        for name in ("collar", "head"):
            assert prim.GetAttribute("rocksupport:" + name).GetTypeName() == Sdf.ValueTypeNames.Double3
        for name in ("exposedLengthM", "trendDeg", "plungeDeg") + (("roofDeviationDeg",) if b.roof_deviation_deg
                                                                     is not None else ()):
            assert prim.GetAttribute("rocksupport:" + name).GetTypeName() == Sdf.ValueTypeNames.Double, name
        assert prim.GetAttribute("rocksupport:status").Get() == b.status
        assert cyl.GetHeightAttr().Get() == pytest.approx(b.length_m or result.assessment.bolt_length_m)
        targets = prim.GetRelationship("rocksupport:crossedPlanes").GetTargets()
        crossed = [stage.GetPrimAtPath(t).GetAttribute("rocksupport:planeId").Get() for t in targets]
        assert crossed == b.crossed_plane_ids
    assert stage.GetPrimAtPath("/World/Assessment").GetAttribute("rocksupport:coneHalfAngleDeg").Get() \
        == result.assessment.cone_half_angle_deg


def _assert_same(a, b, path="result"):
    """Recursive equality: floats to 1e-9 relative, coordinate lists to OUTLINE_TOL_M."""
    if dataclasses.is_dataclass(a):
        assert type(a) is type(b), path
        for f in dataclasses.fields(a):
            if f.name != "points":
                _assert_same(getattr(a, f.name), getattr(b, f.name), f"{path}.{f.name}")
    elif isinstance(a, dict):
        assert a.keys() == b.keys(), path
        for k in a:
            _assert_same(a[k], b[k], f"{path}[{k}]")
    elif isinstance(a, (list, tuple)) and a and isinstance(a[0], (list, tuple)) and path.endswith("outline"):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=0, atol=OUTLINE_TOL_M, err_msg=path)
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            _assert_same(x, y, f"{path}[{i}]")
    elif isinstance(a, float):
        assert b == pytest.approx(a, rel=1e-12, abs=1e-12), path
    else:
        assert a == b, path


def test_round_trip_every_metric(scene, result):
    back = read_stage(scene)
    _assert_same(result, back)
    assert result.assessment.crossings, "the sample must exercise the crossing arrays"
    p0, p1 = result.points, back.points
    np.testing.assert_allclose(p1.xyz, p0.xyz, rtol=0, atol=OUTLINE_TOL_M)
    assert np.abs(p0.xyz).max() > 7e6 and p1.xyz.dtype == np.float64
    for k in ("set_id", "plane_id", "bolt_id"):
        np.testing.assert_array_equal(getattr(p1, k), getattr(p0, k))
    np.testing.assert_array_equal(p1.intensity, p0.intensity)
    np.testing.assert_array_equal(p1.normals, p0.normals)


def _bar_ends(b, default_len):
    bar = bolt_bar(b, default_len)
    tip = np.asarray(b.collar) + np.asarray(b.axis) * ((b.length_m or default_len) - b.exposed_length_m)
    return np.asarray(b.head), tip, bar


def test_cylinder_ends_at_mine_grid_offsets(scene, result, tmp_path):
    assert np.allclose(MINE_ORIGIN, (402310, 7005120, -1240))
    default_len = result.assessment.bolt_length_m
    georef = tmp_path / "georef.usda"
    write_georef(scene, georef, result.input.frame_offset)
    assert validation_errors(georef) == []
    local, world = Usd.Stage.Open(str(scene)), Usd.Stage.Open(str(georef))
    off = np.asarray(result.input.frame_offset)
    axes = set()
    for b in result.bolts:
        head, tip, bar = _bar_ends(b, default_len)
        path = f"/World/Bolts/Bolt_{b.id:03d}"
        lo, hi = cylinder_ends(local.GetPrimAtPath(path))
        assert np.linalg.norm(lo + off - head) < TOL_M and np.linalg.norm(hi + off - tip) < TOL_M, b.id
        glo, ghi = cylinder_ends(world.GetPrimAtPath(path))  # georef: already the input frame
        assert np.linalg.norm(glo - head) < TOL_M and np.linalg.norm(ghi - tip) < TOL_M, b.id
        assert abs(bar.length - (b.length_m or default_len)) < TOL_M  # head = collar - axis * exposed
        axes.add(tuple(np.round(b.axis, 6)))
    assert (0.0, 0.0, 1.0) in axes and (0.0, 0.0, -1.0) in axes  # identity and antiparallel quaternions


def test_absent_fields_and_no_scan_round_trip(tmp_path):
    r = Result(input=InputInfo(path="x.ply", points_raw=10, frame_offset=[402300.0, 7005100.0, -1300.0]),
               messages=["no planar rock"])
    write_stage(r, tmp_path / "s.usdc")
    back = read_stage(tmp_path / "s.usdc")
    assert back.sets is None and back.planes is None and back.bolts is None and back.assessment is None
    assert back.points is None and back.messages == ["no planar rock"] and back.input == r.input
    assert validation_errors(tmp_path / "s.usdc") == []


def test_far_geometry_gets_its_own_offset(tmp_path):
    """A hand-built result with frame_offset 0 but mine-grid coordinates must not lose
    precision to float32: the stage picks a nearby offset and restores the input frame."""
    r = sample_result(n_points=500, n_planes=4, n_bolts=3, seed=1)
    r.input.frame_offset = [0.0, 0.0, 0.0]
    write_stage(r, tmp_path / "s.usdc")
    back = read_stage(tmp_path / "s.usdc")
    assert back.input.frame_offset == [0.0, 0.0, 0.0]
    np.testing.assert_allclose(back.points.xyz, r.points.xyz, rtol=0, atol=OUTLINE_TOL_M)
    stage = Usd.Stage.Open(str(tmp_path / "s.usdc"))
    off = stage.GetPrimAtPath("/World").GetAttribute("rocksupport:frameOffset").Get()
    assert np.abs(np.asarray(off)).max() > 1e6


def _digest(p):
    return hashlib.sha256(p.read_bytes()).hexdigest()


@pytest.mark.parametrize("breakage,match", [
    (lambda r: setattr(r.bolts[0], "head", [np.nan, 0.0, 0.0]), "bolt 0 head"),
    (lambda r: setattr(r.bolts[1], "axis", [0.0, 0.0, 0.0]), "zero axis"),
    (lambda r: setattr(r.bolts[2], "status", "maybe"), "status"),
    (lambda r: setattr(r.bolts[2], "crossed_plane_ids", [999]), "unknown plane"),
    (lambda r: setattr(r.planes[0], "outline", [[0, 0, 0], [1, 1, 1]]), "outline"),
    (lambda r: setattr(r.planes[0], "id", -4), "id -4"),
])
def test_bad_results_are_refused_and_leave_the_old_file(tmp_path, breakage, match):
    r = sample_result(n_points=300, n_planes=4, n_bolts=3, seed=2)
    path = tmp_path / "scene.usdc"
    write_stage(r, path)
    before = _digest(path)
    breakage(r)
    with pytest.raises(InputError, match=match):
        write_stage(r, path)
    assert _digest(path) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scene.usdc"]  # no temp left


def test_read_stage_errors(tmp_path):
    with pytest.raises(InputError, match="no such USD file"):
        read_stage(tmp_path / "missing.usdc")
    junk = tmp_path / "junk.usdc"
    junk.write_bytes(b"not a crate file at all")
    with pytest.raises(InputError, match="junk.usdc"):
        read_stage(junk)
    other = tmp_path / "other.usda"
    s = Usd.Stage.CreateNew(str(other))
    UsdGeom.Xform.Define(s, "/World")
    s.GetRootLayer().Save()
    with pytest.raises(InputError, match="not a RockSupport stage"):
        read_stage(other)
