"""Service, jobs side, on a real simulated drive and the real pipeline (no mocks): two
clients at once plus a watcher, re-attaching, cancelling mid-stage, results equal to an
in-process run, artefacts, EvaluateLayout, and the ``rocksupport submit`` command."""
from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import grpc
import pytest

from compute import model as m
from compute.service.client import ServiceError
from compute.service.testing import COMPUTE_STAGES, ServerProcess, comparable, serving, sim_scan
from rocksupport.v1 import service_pb2 as spb

pytestmark = pytest.mark.slow  # a two-worker server, jobs side by side, each also run in-process

# geometric bolts (no trained weights needed), no reports/USD: a job takes seconds here
OPTS = {"bolts": {"method": "geometric"}, "reports": {"enabled": False}, "usd": {"enabled": False}}
# job b also extracts its planes in forked worker processes (inside the service's worker)
OPTS_B = {**OPTS, "joint_sets": {"planarity_min": 0.85}, "joint_planes": {"workers": 2, "parallel_min_points": 0}}


def state(x) -> str:
    return spb.JobState.Name(x.state)


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    base = tmp_path_factory.mktemp("svc_jobs")
    scan = sim_scan(base / "sim", seed=3)
    with serving(ServerProcess(base / "data", "--no-warm-up", jobs=2)) as (srv, c):  # both workers idle at once
        yield {"base": base, "scan": scan, "srv": srv, "c": c, "data": base / "data"}
    shutil.rmtree(base, ignore_errors=True)


@pytest.fixture(scope="module")
def reference(env):
    """The same scan through run_pipeline in this process, for both option sets."""
    from compute.pipeline import config_from_dict, run_pipeline

    return {k: run_pipeline(env["scan"], None, config_from_dict(o))[0] for k, o in (("a", OPTS), ("b", OPTS_B))}


@pytest.fixture(scope="module")
def two_jobs(env, reference):
    """Client 1 = `rocksupport submit` (subprocess), client 2 = the Python API, submitted
    together; a third client watches both streams. -> job ids and what the watcher saw."""
    c, srv, out = env["c"], env["srv"], env["base"] / "cli_out"
    seen: dict[str, list] = {}
    errors: list = []

    def watcher():
        try:
            w = srv.client()
            deadline = time.monotonic() + 120
            while len(w.jobs()) < 2 and time.monotonic() < deadline:
                time.sleep(0.05)
            ids = [j.job_id for j in w.jobs()][:2]
            threads = [threading.Thread(target=lambda i=i: seen.__setitem__(i, list(w.watch(i)))) for i in ids]
            for t in threads:
                t.start()
            for t in threads:
                t.join(180)
            w.close()
        except Exception as e:  # noqa: BLE001 - reported by the test
            errors.append(e)

    wt = threading.Thread(target=watcher)
    wt.start()
    cmd = [sys.executable, "-m", "compute.cli", "submit", str(env["scan"]), "--server", srv.target,
           "-o", str(out), "--no-progress"] + [f"--option={s}.{k}={json.dumps(v)}" for s, d in OPTS.items()
                                                for k, v in d.items()]
    cli = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    api_scan = c.upload(env["scan"])
    job_b = c.submit(api_scan.scan_id, OPTS_B, label="api")
    assert state(job_b) in ("QUEUED", "RUNNING")  # SubmitJob returned at once
    running_seen = _code_while_running(c, job_b.job_id)
    final_b = c.wait(job_b.job_id, timeout=240)
    cli_out, _ = cli.communicate(timeout=240)
    wt.join(240)
    assert not errors, errors
    jobs = {j.label: j for j in c.jobs()}
    return {"a": jobs[""].job_id, "b": final_b.job_id, "cli_rc": cli.returncode, "cli_out": cli_out,
            "out": out, "seen": seen, "running_code": running_seen}


def _code_while_running(c, job_id):
    """GetResult before the job is done -> its status code (FAILED_PRECONDITION expected)."""
    try:
        c.result(job_id)
    except ServiceError as e:
        return e.code
    return None


def test_no_warm_up_leaves_the_workers_idle(env, two_jobs):
    """``serve --no-warm-up``: the workers never warm themselves (nothing in the log), so
    two jobs submitted together start at once on the two workers."""
    log = env["srv"].log_tail(500_000)
    assert "warmed up in" not in log and "dropped its warm-up" not in log, log[-2000:]


def test_two_clients_at_once_both_correct(env, reference, two_jobs):
    c = env["c"]
    assert two_jobs["cli_rc"] == 0, two_jobs["cli_out"]
    assert two_jobs["running_code"] == grpc.StatusCode.FAILED_PRECONDITION
    ja, jb = c.job(two_jobs["a"]), c.job(two_jobs["b"])
    assert state(ja) == state(jb) == "DONE"
    # both ran at the same time (two workers)
    assert ja.started_unix < jb.finished_unix and jb.started_unix < ja.finished_unix
    for key, job in (("a", ja), ("b", jb)):
        got = c.result(job.job_id)
        assert comparable(got) == comparable(reference[key]), key
        assert got.sets and got.planes and got.bolts is not None
    assert comparable(c.result(ja.job_id)) != comparable(c.result(jb.job_id))  # different options
    # the CLI downloaded the job's artefacts; results.json equals GetResult
    out = two_jobs["out"]
    names = {a.name for a in c.artifacts(ja.job_id)}
    assert {"results.json", "points.ply"} <= names and names == {p.name for p in out.iterdir()}
    assert comparable(m.Result.load(out)) == comparable(reference["a"])
    pts = m.PointCloud.load(out / "points.ply")
    assert len(pts) == reference["a"].input.points_processed


def test_third_client_watched_both_to_the_end(two_jobs):
    seen = two_jobs["seen"]
    assert set(seen) == {two_jobs["a"], two_jobs["b"]}
    for job_id, events in seen.items():
        seqs = [e.seq for e in events]
        assert seqs == list(range(1, len(seqs) + 1)), job_id  # complete, in order
        assert state(events[-1]) == "DONE"
        stages = [e.stage for e in events if e.stage]
        assert {"read", "features", "joint_sets", "bolts", "write"} <= set(stages)
        prog = [e.progress for e in events]
        assert prog == sorted(prog) and prog[-1] == pytest.approx(1.0)
        assert events[-1].timings_s["features"] > 0


def test_disconnect_mid_stream_and_reattach(env, two_jobs):
    c = env["c"]
    job = c.submit(c.upload(env["scan"]).scan_id, OPTS)
    first = []
    for ev in c.watch(job.job_id):  # leave the stream once the pipeline is under way
        first.append(ev)
        if ev.stage == "features":
            break
    assert state(first[-1]) == "RUNNING"
    rest = list(c.watch(job.job_id, after_seq=first[-1].seq))  # re-attach where we left
    assert rest[0].seq == first[-1].seq + 1 and state(rest[-1]) == "DONE"
    full = list(c.watch(job.job_id))  # and a late watcher replays everything
    assert [e.seq for e in full] == [e.seq for e in first + rest]
    got = c.wait(job.job_id)  # wait() re-attaches too: at once, already done
    assert state(got) == "DONE"


def test_cancel_mid_stage_stops_quickly_and_leaves_nothing(env):
    c, data = env["c"], env["data"]
    job = c.submit(c.upload(env["scan"]).scan_id, {**OPTS, "reports": {"enabled": True}})
    # cancel inside a compute stage, not at its edges
    early = COMPUTE_STAGES
    for ev in c.watch(job.job_id):
        if ev.stage in early and 0 < ev.fraction < 1:
            break
    assert state(ev) == "RUNNING" and ev.stage in early, ev
    later = early[early.index(ev.stage) + 2:] + ("bolts", "assessment", "write", "reports")
    t0 = time.perf_counter()
    c.cancel(job.job_id)
    final = list(c.watch(job.job_id, after_seq=ev.seq))[-1]
    dt = time.perf_counter() - t0
    print(f"\ncancel -> CANCELLED in {dt:.2f} s (stage {final.stage})")
    assert state(final) == "CANCELLED" and dt <= 5.0
    ran = set(final.timings_s)
    assert not ran & set(later), (ev.stage, sorted(ran))  # stopped there: later stages never ran
    assert not (data / "jobs" / job.job_id).exists()
    assert not (data / "jobs" / ".work" / job.job_id).exists()
    with pytest.raises(ServiceError) as e:
        c.result(job.job_id)
    assert e.value.code == grpc.StatusCode.CANCELLED
    with pytest.raises(ServiceError) as e:
        c.fetch(job.job_id, "results.json", env["base"] / "nope.json")
    assert e.value.code == grpc.StatusCode.CANCELLED and not (env["base"] / "nope.json").exists()
    assert state(c.cancel(job.job_id)) == "CANCELLED"  # cancelling again is harmless
    assert c.health() == "SERVING"
    # the worker pool still runs jobs after a cancel
    again = c.wait(c.submit(c.upload(env["scan"]).scan_id, OPTS).job_id, timeout=240)
    assert state(again) == "DONE"


def test_fetch_artifacts_verified_and_unknown_names(env, two_jobs, tmp_path):
    c = env["c"]
    job_id = two_jobs["a"]
    arts = {a.name: a for a in c.artifacts(job_id)}
    p = c.fetch(job_id, "points.ply", tmp_path / "p.ply")
    assert p.stat().st_size == arts["points.ply"].size_bytes
    for bad in ("../rocksupport.sqlite3", "/etc/passwd", "nope.txt", ""):
        with pytest.raises(ServiceError) as e:
            c.fetch(job_id, bad, tmp_path / "x")
        assert e.value.code == grpc.StatusCode.NOT_FOUND
    assert not (tmp_path / "x").exists()


def _layout(env) -> list[m.Bolt]:
    """A layout to edit: the simulator's bolts of the test scan as proposed bolts.
    EvaluateLayout takes any layout, and on this coarse scan (0.9 deg step) the detector
    rightly finds few or no bolts, so the job's own detections are not enough to edit."""
    gt = json.loads((env["scan"].parent / "gt.json").read_text())
    out = [m.Bolt(id=100 + i, centroid=b["head"], head=b["head"], collar=b["collar"], axis=b["axis"],
                  exposed_length_m=b["exposed_length_m"], roof_deviation_deg=None, trend_deg=0.0,
                  plunge_deg=90.0, status="proposed", length_m=b["length_m"])
           for i, b in enumerate(gt["bolts"])]
    assert len(out) >= 3
    return out


def _moved(b: m.Bolt, dz: float, tilt_deg: float, new_id: int) -> m.Bolt:
    t = math.radians(tilt_deg)
    axis = [math.sin(t), 0.0, math.cos(t)]
    collar = [b.collar[0], b.collar[1], b.collar[2] + dz]
    return m.Bolt(id=new_id, centroid=collar, head=collar, collar=collar, axis=axis,
                  exposed_length_m=b.exposed_length_m, roof_deviation_deg=None, trend_deg=0.0,
                  plunge_deg=90.0 - tilt_deg, status="proposed", length_m=3.0)


def test_evaluate_layout_matches_the_assessment_function(env, two_jobs):
    from compute.assessment import assess
    from compute.config import AssessmentConfig

    c = env["c"]
    job_id = two_jobs["a"]
    r = c.result(job_id)
    # the as-built layout reproduces the job's own assessment
    bolts, a, _ = c.evaluate_layout(job_id, r.bolts)
    assert a.to_dict() if hasattr(a, "to_dict") else True
    assert _adict(a) == _adict(r.assessment)
    assert [b.crossed_plane_ids for b in bolts] == [b.crossed_plane_ids for b in r.bolts]
    # a proposal: every bolt moved and tilted, plus new ones; and a different cone
    base = _layout(env)
    proposal = [_moved(b, 0.1 * (i % 3), 5.0 * i, 1000 + i) for i, b in enumerate(base)] + \
               [_moved(base[0], 0.0, 60.0, 5000)]
    got_bolts, got, ms = c.evaluate_layout(job_id, proposal, cone_half_angle_deg=25.0)
    want = assess(r.sets, r.planes, proposal, AssessmentConfig(cone_half_angle_deg=25.0))
    assert _adict(got) == _adict(want.assessment) and got.cone_half_angle_deg == 25.0
    for b in got_bolts:
        assert b.inside_cone_set_ids == want.per_bolt[b.id].inside_cone_set_ids
        assert b.crossed_plane_ids == want.per_bolt[b.id].crossed_plane_ids
    # round-trip latency for 200 bolts (benchmark figure; printed, not asserted)
    many = [_moved(base[i % len(base)], 0.01 * i, (7 * i) % 45, i) for i in range(200)]
    times = []
    for _ in range(20):
        t0 = time.perf_counter()
        c.evaluate_layout(job_id, many)
        times.append((time.perf_counter() - t0) * 1e3)
    print(f"\nEvaluateLayout 200 bolts round trip: median {sorted(times)[10]:.1f} ms")


def _adict(a) -> dict:
    import dataclasses

    return json.loads(json.dumps(dataclasses.asdict(a)))


def test_evaluate_layout_bad_inputs(env, two_jobs):
    from compute.service.convert import to_proto

    c = env["c"]
    job_id = two_jobs["a"]
    base = _layout(env)
    with pytest.raises(ServiceError) as e:
        c.evaluate_layout(job_id, base[:1], cone_half_angle_deg=200.0)
    assert e.value.code == grpc.StatusCode.INVALID_ARGUMENT and "cone_half_angle_deg" in e.value.details
    no_axis = to_proto(base[0])
    no_axis.ClearField("axis")
    req = spb.EvaluateLayoutRequest(job_id=job_id, bolts=[no_axis])
    with pytest.raises(ServiceError) as e:
        c._call("EvaluateLayout", req)
    assert e.value.code == grpc.StatusCode.INVALID_ARGUMENT and "axis" in e.value.details
    twice = spb.EvaluateLayoutRequest(job_id=job_id, bolts=[to_proto(base[0])] * 2)
    with pytest.raises(ServiceError) as e:
        c._call("EvaluateLayout", twice)
    assert e.value.code == grpc.StatusCode.INVALID_ARGUMENT and "twice" in e.value.details


def test_watch_deadline_is_honoured(env):
    c = env["c"]
    job = c.submit(c.upload(env["scan"]).scan_id, OPTS)
    t0 = time.perf_counter()
    with pytest.raises(ServiceError) as e:
        for _ in c.watch(job.job_id, timeout=1.0):
            pass
    assert e.value.code == grpc.StatusCode.DEADLINE_EXCEEDED and time.perf_counter() - t0 < 3
    c.cancel(job.job_id)
    assert state(c.wait(job.job_id, timeout=30)) == "CANCELLED"


def test_viewer_server_path_fetches_and_evaluates_through_the_service(env, two_jobs, tmp_path):
    """`rocksupport view --server --job`: artefacts come from FetchArtifact, every what-if
    edit from EvaluateLayout, with the same answer as the in-process assessment."""
    import argparse
    import dataclasses

    from compute.assessment import assess
    from viewer import cli

    p = argparse.ArgumentParser()
    cli.configure(p)
    job_id = two_jobs["a"]
    model, info = cli.build(p.parse_args(["--server", env["srv"].target, "--job", job_id,
                                          "--cache", str(tmp_path / "cache"), "--cone-half-angle", "25"]))
    names = {a.name for a in env["c"].artifacts(job_id)}
    assert {q.name for q in (tmp_path / "cache").iterdir()} == names
    moved = [dataclasses.replace(b, axis=[0.3, 0.0, 0.954]) for b in _layout(env)]
    moved[0] = dataclasses.replace(moved[0], status="removed")
    remote = model.evaluate_fn(model.sets, model.planes, moved, model.config)
    local = assess(model.sets, model.planes, moved, model.config)
    assert _adict(remote.assessment) == _adict(local.assessment)
    assert remote.per_bolt.keys() == local.per_bolt.keys() and moved[0].id not in remote.per_bolt
    for k, o in local.per_bolt.items():
        assert dataclasses.asdict(remote.per_bolt[k]) == dataclasses.asdict(o), k
