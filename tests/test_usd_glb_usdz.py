"""scene.glb (trimesh, from the in-memory result), scene.usdz (ARKit-safe) and the
pipeline's usd stage writing all four files atomically."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from compute.config import UsdConfig
from compute.errors import Cancelled
from compute.pipeline import Context
from usd_export import read_stage, write_glb, write_usdz
from usd_export.export import export_stage
from usd_export.geometry import bolt_bar
from usd_export.glb import Z_UP_TO_Y_UP
from usd_export.sample import sample_result
from usd_export.validation import validation_errors

trimesh = pytest.importorskip("trimesh")
from pxr import Usd, UsdGeom  # noqa: E402


@pytest.fixture(scope="module")
def result():
    return sample_result(n_points=4000, n_planes=10, n_bolts=7, seed=11)


def test_glb_reloads_with_the_same_counts_and_metrics(result, tmp_path):
    path = tmp_path / "scene.glb"
    write_glb(result, path)
    scene = trimesh.load(path)
    geoms = scene.geometry
    planes = sorted(k for k in geoms if k.startswith("Plane_"))
    bolts = sorted(k for k in geoms if k.startswith("Bolt_"))
    assert planes == [f"Plane_{p.id:04d}" for p in result.planes]
    assert bolts == [f"Bolt_{b.id:03d}" for b in result.bolts]
    assert isinstance(geoms["Scan"], trimesh.PointCloud) and len(geoms["Scan"].vertices) == len(result.points)
    meta = scene.metadata["rocksupport"]
    off = np.asarray(meta["frameOffset"])
    assert meta["resultsSchema"] == "rocksupport.results/1" and len(meta["sets"]) == len(result.sets)
    assert meta["assessment"]["bolts_outside_all_cones"] == result.assessment.bolts_outside_all_cones
    for b in result.bolts:
        g = geoms[f"Bolt_{b.id:03d}"]
        assert g.metadata["exposed_length_m"] == b.exposed_length_m and g.metadata["status"] == b.status
        # bar ends: node transform (with the Y-up root) applied to the cylinder's end caps
        world, _ = scene.graph[f"Bolt_{b.id:03d}"]
        to_z_up = np.linalg.inv(Z_UP_TO_Y_UP) @ world
        z = g.vertices[:, 2]
        ends = [np.mean(g.vertices[np.isclose(z, s)], axis=0) for s in (z.min(), z.max())]
        ends = [(to_z_up @ np.append(e, 1.0))[:3] + off for e in ends]
        bar = bolt_bar(b, result.assessment.bolt_length_m)
        assert np.linalg.norm(ends[0] - bar.head) < 1e-3 and np.linalg.norm(ends[1] - bar.tip) < 1e-3
    for p in result.planes:
        g = geoms[f"Plane_{p.id:04d}"]
        assert g.metadata["area_m2"] == p.area_m2
        assert g.area == pytest.approx(p.area_m2, rel=1e-4)  # triangulation covers the outline exactly
    # Y-up: the drive's "up" (+Z local) is +Y after the root rotation
    assert np.allclose(Z_UP_TO_Y_UP[:3, :3] @ [0, 0, 1], [0, 1, 0])


def test_usdz_is_arkit_safe_and_decimated(result, tmp_path):
    path = tmp_path / "scene.usdz"
    write_usdz(result, path, max_points=1000)
    assert validation_errors(path, include_warnings=True) == []
    stage = Usd.Stage.Open(str(path))
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y
    types = {p.GetTypeName() for p in stage.Traverse() if p.IsA(UsdGeom.Gprim)}
    assert types == {"Mesh"}
    scan = UsdGeom.Mesh(stage.GetPrimAtPath("/Root/Scan"))
    assert len(scan.GetFaceVertexCountsAttr().Get()) == 1000
    assert len([p for p in stage.Traverse() if p.GetName().startswith("Bolt_")]) == len(result.bolts)
    assert len([p for p in stage.Traverse() if p.GetName().startswith("Plane_")]) == len(result.planes)
    # up in the result (+Z) is +Y in the package
    m = UsdGeom.Xformable(stage.GetPrimAtPath("/Root")).ComputeLocalToWorldTransform(Usd.TimeCode.Default())
    assert np.allclose(list(m.TransformDir((0, 0, 1))), [0, 1, 0], atol=1e-12)
    write_usdz(result, tmp_path / "noscan.usdz", max_points=0)
    assert not Usd.Stage.Open(str(tmp_path / "noscan.usdz")).GetPrimAtPath("/Root/Scan")
    assert validation_errors(tmp_path / "noscan.usdz") == []


def _ctx(result, out_dir, cancel_after=None):
    calls = []

    def cancel():
        calls.append(1)
        return cancel_after is not None and len(calls) > cancel_after

    ctx = Context(scan_path=Path("x.ply"), out_dir=out_dir, progress=lambda s, f, m: None, cancel=cancel)
    ctx.result = result
    return ctx


def test_pipeline_stage_writes_all_four_files(result, tmp_path):
    ctx = _ctx(result, tmp_path)
    export_stage(ctx, UsdConfig(usdz_max_points=500))
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["georef.usda", "scene.glb", "scene.usdc", "scene.usdz"]
    assert validation_errors(tmp_path / "scene.usdc") == [] and validation_errors(tmp_path / "scene.usdz") == []
    assert validation_errors(tmp_path / "georef.usda") == []
    assert read_stage(tmp_path / "georef.usda").bolts == result.bolts
    assert set(ctx.extra["usd_files"]) == set(names)


def test_cancelled_stage_leaves_only_whole_files(result, tmp_path):
    ctx = _ctx(result, tmp_path, cancel_after=2)
    with pytest.raises(Cancelled):
        export_stage(ctx, UsdConfig())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["georef.usda", "scene.usdc"]
    back = read_stage(tmp_path / "scene.usdc")
    assert back.bolts == result.bolts and len(back.planes) == len(result.planes)


def test_empty_result_still_gives_valid_files(tmp_path):
    from compute.model import InputInfo, PointCloud, Result

    empty = np.zeros(0, np.int32)
    r = Result(input=InputInfo(path="x.ply", points_raw=0, frame_offset=[402300.0, 7005100.0, -1300.0]),
               sets=[], planes=[], bolts=[], points=PointCloud(xyz=np.zeros((0, 3)), set_id=empty,
                                                                plane_id=empty, bolt_id=empty))
    export_stage(_ctx(r, tmp_path), UsdConfig())
    assert validation_errors(tmp_path / "scene.usdc") == [] and validation_errors(tmp_path / "scene.usdz") == []
    back = read_stage(tmp_path / "scene.usdc")
    assert back.sets == [] and back.bolts == [] and len(back.points) == 0
    scene = trimesh.load(tmp_path / "scene.glb")
    assert len(scene.geometry) == 0 and scene.metadata["rocksupport"]["frameOffset"] == r.input.frame_offset
