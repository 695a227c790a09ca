"""`rocksupport run` end to end on a small synthetic scan, and its errors for bad scans."""
import json
import subprocess
import sys

import numpy as np
import pytest

from compute.cli import main
from compute.model import PointCloud, Result
from compute.plyio import write_ply

from test_joints import facets


def _write(path, xyz):
    write_ply(path, {"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2],
                     "intensity": np.linspace(0, 1, len(xyz)).astype(np.float32)})
    return path


@pytest.fixture(scope="module")
def run_out(tmp_path_factory):
    d = tmp_path_factory.mktemp("run")
    xyz, _, _, truth = facets([(68, 114), (35, 112), (86, 20)], n_per_set=2, seed=5)
    scan = _write(d / "scan.ply", xyz)
    out = d / "out"
    rc = main(["run", str(scan), "-o", str(out), "--no-floor", "--no-bolts", "-q"])
    return rc, out, xyz, truth


def test_run_writes_results_and_points(run_out):
    rc, out, xyz, truth = run_out
    assert rc == 0
    r = Result.load(out, with_points=True)
    assert r.schema == "rocksupport.results/1"
    assert len(r.sets) == 3 and len(r.planes) == 6
    assert r.bolts is None and r.assessment is None  # --no-bolts: absent, not empty
    for k in ("read", "outliers", "voxel", "spacing", "features", "joint_sets", "joint_planes", "write", "total"):
        assert k in r.timings_s
    pc = r.points
    assert len(pc) == r.input.points_processed
    assert pc.xyz.dtype == np.float64 and np.abs(pc.xyz.mean(0) - xyz.mean(0)).max() < 5  # input frame
    assert set(np.unique(pc.set_id)) <= {-1, 0, 1, 2} and (pc.bolt_id == -1).all()
    for p in r.planes:  # plane points carry their plane's set
        assert (pc.set_id[pc.plane_id == p.id] == p.set_id).all()
        assert (pc.plane_id == p.id).sum() == p.point_count
    assert pc.normals is not None and pc.intensity is not None
    raw = json.loads((out / "results.json").read_text())
    assert "bolts" not in raw and raw["input"]["frame_offset"] == r.input.frame_offset
    assert not [f for f in out.iterdir() if f.name.startswith(".")]  # no temp files left


@pytest.mark.parametrize("case,match", [("ten", "only 10 points"), ("nan", "non-finite"), ("empty", "empty file"),
                                        ("coincident", "only 1 occupied 0.02 m voxel(s) from 500 points")])
def test_bad_scans_exit_2_with_clear_message(tmp_path, case, match, capsys):
    p = tmp_path / "bad.ply"
    if case == "empty":
        p.write_bytes(b"")
    else:
        xyz = np.random.default_rng(0).uniform(0, 1, (10 if case == "ten" else 500, 3))
        if case == "nan":
            xyz[3, 2] = np.nan
        if case == "coincident":  # one point repeated: read passes, nothing is left to compute on
            xyz[:] = [402310.0, 7005120.0, -1240.0]
        _write(p, xyz)
    rc = main(["run", str(p), "-o", str(tmp_path / "out"), "--no-bolts", "-q"])
    err = capsys.readouterr().err
    assert rc == 2 and match in err and "Traceback" not in err
    assert not (tmp_path / "out" / "results.json").exists()


def test_an_output_path_that_is_a_file_is_a_clear_error_before_any_work(tmp_path, capsys):
    scan = tmp_path / "scan.ply"
    _write(scan, np.random.default_rng(1).uniform(0, 1, (500, 3)))
    out = tmp_path / "taken.txt"
    out.write_text("keep me")
    rc = main(["run", str(scan), "-o", str(out), "--no-bolts", "-q"])
    err = capsys.readouterr().err
    assert rc == 2 and f"output folder {out}: exists and is not a folder" in err and "Traceback" not in err
    assert out.read_text() == "keep me"


def test_bad_config_option(tmp_path, run_out, capsys):
    cfgf = tmp_path / "o.json"
    cfgf.write_text(json.dumps({"joint_sets": {"planarity_min": 3}}))
    rc = main(["run", str(run_out[1].parent / "scan.ply"), "-o", str(tmp_path / "o"), "--config", str(cfgf), "--no-bolts", "-q"])
    assert rc == 2 and "joint_sets.planarity_min" in capsys.readouterr().err


@pytest.mark.parametrize("opts, match", [
    ({"features": {"radius_m": "abc"}}, "option features.radius_m='abc' must be a number or null"),
    ({"bolts": {"protrusion": 1}}, "option bolts.protrusion=1 must be true or false"),
    ({"bolts": {"min_bolt_points": 20.5}}, "option bolts.min_bolt_points=20.5 must be an integer"),
    ({"bolts": {"method": 3}}, "option bolts.method=3 must be a string"),
    ({"bolts": 3}, "options: bolts must be an object"),
    ({"validate": {}}, "options: unknown stage 'validate'"),
    ({"__class__": {}}, "options: unknown stage '__class__'"),
])
def test_config_values_of_the_wrong_kind_are_named(opts, match):
    """The same check serves the CLI's --config and the service's job options."""
    from compute.errors import InputError
    from compute.pipeline import config_from_dict

    with pytest.raises(InputError) as e:
        config_from_dict(opts)
    assert match in str(e.value)


def test_typed_option_leaves_kinds_it_does_not_know_to_validate():
    from compute.config import typed_option

    assert typed_option("x.pair", "tuple[float, float]", [1, 2]) == [1, 2]
    assert typed_option("x.size", "float | None", 2) == 2.0


def test_config_takes_an_integer_for_a_float_and_null_where_allowed():
    from compute.pipeline import config_from_dict

    cfg = config_from_dict({"bolts": {"roi_radius_m": 1, "weights": None}, "features": {"radius_m": None}})
    assert cfg.bolts.roi_radius_m == 1.0 and isinstance(cfg.bolts.roi_radius_m, float)
    assert cfg.bolts.weights is None and cfg.features.radius_m is None


def test_help_is_import_light():
    code = ("import sys; from compute.cli import build_parser; build_parser('run');"
            "print(any(m in sys.modules for m in ('scipy', 'numba', 'fast_hdbscan', 'open3d')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_same_scan_same_results(tmp_path, run_out):
    """Reproducible run to run (floor removal on): results.json equal apart from timings."""
    scan = run_out[1].parent / "scan.ply"
    cfgf = tmp_path / "o.json"
    cfgf.write_text(json.dumps({"reports": {"enabled": False}, "usd": {"enabled": False}}))
    docs = []
    for k in range(2):
        out = tmp_path / f"o{k}"
        assert main(["run", str(scan), "-o", str(out), "--no-bolts", "-q", "--config", str(cfgf)]) == 0
        d = json.loads((out / "results.json").read_text())
        d.pop("timings_s")
        docs.append(d)
    assert docs[0] == docs[1]
    assert (tmp_path / "o0" / "points.ply").read_bytes() == (tmp_path / "o1" / "points.ply").read_bytes()


def test_slow_imports_are_prefetched_only_for_enabled_stages():
    import sys

    from compute.pipeline import PREFETCH, _prefetch_imports, default_config

    cfg = default_config()
    t = _prefetch_imports(cfg)
    assert t is not None and t.daemon
    t.join(timeout=120)
    assert all(m in sys.modules for m in PREFETCH.values())
    cfg.joint_sets.enabled = False
    assert _prefetch_imports(cfg) is None


def test_read_config_names_the_file_and_the_problem(tmp_path):
    """One reader of options files serves `run --config` and the bolt tools."""
    from compute.config import PipelineConfig
    from compute.errors import InputError
    from compute.pipeline_cli import read_config

    assert read_config(None) == PipelineConfig()
    ok = tmp_path / "ok.json"
    ok.write_text(json.dumps({"bolts": {"min_verifier_prob": 0.9}}))
    assert read_config(str(ok)).bolts.min_verifier_prob == 0.9
    for text, match in (("[1, 2]", "expected a JSON object"), ("{", "cannot read options"),
                        ('{"bolts": {"nope": 1}}', "unknown option bolts.nope"), (b"\xff\xfe{", "cannot read options")):
        f = tmp_path / "bad.json"
        f.write_bytes(text if isinstance(text, bytes) else text.encode())
        with pytest.raises(InputError, match=match) as e:
            read_config(str(f))
        assert str(f) in str(e.value)
    with pytest.raises(InputError, match="cannot read options"):
        read_config(str(tmp_path / "missing.json"))


def test_missing_bolt_model_files_fail_before_the_first_stage(tmp_path):
    """A mistyped weights or verifier path is named before the scan is even read (it was
    found at the bolt stage, after the structure work); a run that stops before the bolt
    stage, or has it off, does not need the files."""
    from compute.errors import InputError
    from compute.pipeline import config_from_dict, run_pipeline

    never_read = tmp_path / "no_such_scan.ply"
    for opts, match in (({"bolts": {"weights": "/nowhere.pt"}}, "bolts.weights: no weights file at /nowhere.pt"),
                        ({"bolts": {"verifier_weights": "/nowhere.json"}},
                         "bolts.verifier_weights: no verifier file at /nowhere.json")):
        with pytest.raises(InputError, match=match):
            run_pipeline(never_read, None, config_from_dict(opts))
        with pytest.raises(InputError, match="no_such_scan.ply"):  # only the scan's own error
            run_pipeline(never_read, None, config_from_dict(opts), stop_after="joint_planes")
    off = config_from_dict({"bolts": {"weights": "/nowhere.pt", "enabled": False}})
    with pytest.raises(InputError, match="no_such_scan.ply"):
        run_pipeline(never_read, None, off)
