"""Warm-up of a long-lived process (compute.warmup): what it loads, and that a job drops it."""
import glob
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # fresh interpreters warming up: ~20-60 s a test

ROOT = Path(__file__).resolve().parents[1]

# in a fresh interpreter: nothing loaded before, the plane kernels, HDBSCAN, the bolt
# network and usd-core after
_PROBE = """
import sys
import compute.geom_kernel as g
from compute.bolts.infer import cached_model
from compute.warmup import warm_up
assert not g.plane_fit.signatures and not g.voxel_keys.signatures
assert "fast_hdbscan" not in sys.modules and "pxr" not in sys.modules
t = warm_up()
assert t is not None and t > 0, t
assert g.plane_fit.signatures and g.plane_hypothesis_counts.signatures and g.voxel_keys.signatures
assert g.grid_knn_mean.signatures and g.grid_knn_mean_far.signatures  # the large-cloud outlier path
assert cached_model.cache_info().currsize == 1
assert "fast_hdbscan" in sys.modules and "pxr" in sys.modules
print("ok", round(t, 1))
"""


def test_warm_up_loads_what_a_first_job_needs():
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.run([sys.executable, "-c", _PROBE], cwd=ROOT, env=env, capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
    assert any(line.startswith("ok ") for line in p.stdout.splitlines()), p.stdout  # (CSF prints too)


def test_warm_up_finds_the_bolts_and_planes_of_its_section(tmp_path):
    """The section is a real input: its run reaches the bolt network and the plane stage."""
    import numpy as np

    from compute.pipeline import run_pipeline
    from compute.warmup import warm_scan, write_warm_scan

    from dataclasses import replace

    from compute.bolts.stage import detect
    from compute.config import BoltsConfig

    assert len(warm_scan()) > 250_000
    res, ctx = run_pipeline(write_warm_scan(tmp_path / "w.ply"), None, stop_after="bolts")
    assert len(res.sets) >= 2 and len(res.planes) >= 3
    assert ctx.extra["bolts_timings_s"]["segment"] > 0  # the network ran on ROIs
    # it labels the four bars; the verifier then keeps few or none of them (a flat plate and
    # no nut: not the bolts of the training drives), so ask for every group it judged
    det = detect(ctx.xyz, np.asarray(ctx.curvature), ctx.clean_xyz, replace(BoltsConfig(), min_verifier_prob=0.0),
                 linearity=np.asarray(ctx.linearity))
    assert len(det.bolts) == 4 and det.features.shape[0] == 4
    z = np.array([b.centroid for b in det.bolts])[:, 2] + ctx.offset[2]
    assert np.abs(z - (-1240.0 + 3.42)).max() < 0.1


def test_a_job_drops_the_warm_up_and_nothing_is_left_behind(tmp_path, monkeypatch):
    from compute.warmup import warm_up

    # a temp folder of this test's own: a service test on the other worker warms up too
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    before = set(glob.glob(os.path.join(tempfile.gettempdir(), "rocksupport-warmup-*")))
    assert before == set()
    calls = []

    def job_arrived():  # true from the 3rd check on, i.e. inside the first stages
        calls.append(len(glob.glob(os.path.join(tempfile.gettempdir(), "rocksupport-warmup-*"))))
        return len(calls) >= 3

    assert warm_up(cancel=job_arrived) is None
    assert len(calls) == 3 and calls[-1] == 1  # its folder was there while it ran
    assert set(glob.glob(os.path.join(tempfile.gettempdir(), "rocksupport-warmup-*"))) == before


def test_a_service_worker_warms_up_while_idle_then_runs_its_first_job(tmp_path):
    """No job for a while: the worker finishes its warm-up (the server logs it), then the
    first job runs as usual."""
    from compute.service.testing import ServerProcess, serving
    from compute.warmup import write_warm_scan
    from rocksupport.v1 import service_pb2 as spb

    scan = write_warm_scan(tmp_path / "scan.ply", seed=1)  # the job: another draw of the same section
    with serving(ServerProcess(tmp_path / "data", jobs=1)) as (srv, c):
        assert srv.wait_warm(1), srv.log_tail()
        assert "worker 0 warmed up in" in srv.log_tail(20_000), srv.log_tail()
        opts = {"bolts": {"method": "geometric"}, "reports": {"enabled": False}, "usd": {"enabled": False}}
        final = c.wait(c.submit(c.upload(scan).scan_id, opts).job_id, timeout=240)
        assert spb.JobState.Name(final.state) == "DONE", final
        assert c.result(final.job_id).sets
