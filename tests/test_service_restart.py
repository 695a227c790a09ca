"""Service, crash side: the server is SIGKILLed while a job is writing its artefacts, then
restarted on the same data dir. Finished jobs and their artefacts are still served, the
interrupted job is reported FAILED with the reason, and nothing corrupt or half-written
is left in the data dir. Real server subprocess, real pipeline, 127.0.0.1 port 0."""
from __future__ import annotations

import hashlib
import sqlite3
import threading
import time

import grpc
import psutil
import pytest

from compute.service.client import ServiceError
from compute.service.testing import COMPUTE_STAGES, ServerProcess, comparable, sim_scan
from rocksupport.v1 import service_pb2 as spb

pytestmark = pytest.mark.slow  # servers killed and restarted mid-job

FAST = {"bolts": {"method": "geometric"}, "reports": {"enabled": False}, "usd": {"enabled": False}}
FULL = {"bolts": {"method": "geometric"}}  # + reports and USD: seconds of writing to interrupt


def state(x) -> str:
    return spb.JobState.Name(x.state)


def _sha(p) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def scan(tmp_path_factory):
    return sim_scan(tmp_path_factory.mktemp("svc_restart_sim"), seed=3)


def test_sigkill_mid_job_then_restart(tmp_path, scan):
    data = tmp_path / "data"
    srv = ServerProcess(data, "--no-warm-up", jobs=2)
    srv.start()
    try:
        c = srv.client()
        c.wait_ready()
        scan_id = c.upload(scan).scan_id
        finished = c.submit(scan_id, FAST, label="finished")
        victim = c.submit(scan_id, FULL, label="victim")
        assert state(c.wait(finished.job_id, timeout=240)) == "DONE"
        before = comparable(c.result(finished.job_id))
        manifest = {a.name: a for a in c.artifacts(finished.job_id)}
        for ev in c.watch(victim.job_id):  # kill while the job writes report/USD files
            if ev.stage in ("reports", "usd") or state(ev) not in ("QUEUED", "RUNNING"):
                break
        assert state(ev) == "RUNNING" and state(c.job(victim.job_id)) == "RUNNING", ev
        workers = [psutil.Process(p) for p in srv.children()]
        assert workers
        c.close()
        srv.kill()  # SIGKILL: no shutdown handler runs
    finally:
        srv.kill()
    work = data / "jobs" / ".work" / victim.job_id
    assert work.is_dir() and any(work.iterdir())  # really interrupted mid-write
    _, alive = psutil.wait_procs(workers, timeout=5)  # workers die with their server
    assert not alive, alive

    with ServerProcess(data, "--no-warm-up", jobs=1) as srv2:
        c2 = srv2.client()
        c2.wait_ready()
        assert {j.job_id: state(j) for j in c2.jobs()} == {finished.job_id: "DONE", victim.job_id: "FAILED"}
        # the finished job: result and every artefact still served, bytes as recorded
        assert comparable(c2.result(finished.job_id)) == before
        for name, art in manifest.items():
            p = c2.fetch(finished.job_id, name, tmp_path / "fetched" / name)  # sha256-checked
            assert p.stat().st_size == art.size_bytes and _sha(p) == art.sha256
        # the interrupted one: FAILED with the reason, no result, no artefacts
        v = c2.job(victim.job_id)
        assert "interrupted" in v.error, v.error
        for call in (lambda: c2.result(victim.job_id), lambda: c2.artifacts(victim.job_id)):
            with pytest.raises(ServiceError) as e:
                call()
            assert e.value.code == grpc.StatusCode.FAILED_PRECONDITION and "interrupted" in e.value.details
        # the data dir: no half-written folder, no partial upload, every file intact
        assert not (data / "jobs" / victim.job_id).exists()
        assert list((data / "jobs" / ".work").iterdir()) == []
        assert list((data / "scans" / ".incoming").iterdir()) == []
        job_files = {p.relative_to(data / "jobs" / finished.job_id).as_posix(): p
                     for p in (data / "jobs" / finished.job_id).rglob("*") if p.is_file()}
        assert set(job_files) == set(manifest)
        assert all(_sha(p) == manifest[n].sha256 for n, p in job_files.items())
        for p in (data / "scans").glob("*/scan.*"):
            assert _sha(p) == p.parent.name
        db = sqlite3.connect(f"file:{data / 'rocksupport.sqlite3'}?mode=ro", uri=True)
        assert db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        db.close()
        # and the restarted server runs jobs again
        again = c2.wait(c2.submit(scan_id, FAST).job_id, timeout=240)
        assert state(again) == "DONE" and comparable(c2.result(again.job_id)) == before
        c2.close()


def test_sigterm_mid_job_stops_gracefully_and_queue_limit(tmp_path, scan):
    """SIGTERM while a job runs and another waits: the server exits 0 within seconds, a
    watcher receives the running job's final FAILED event with the reason, the queued job
    is failed too, no worker or half-written folder remains; and a full queue answers
    RESOURCE_EXHAUSTED without creating a job."""
    data = tmp_path / "data"
    srv = ServerProcess(data, "--max-queued", "1", "--no-warm-up", jobs=1)
    srv.start()
    try:
        c = srv.client()
        c.wait_ready()
        scan_id = c.upload(scan).scan_id
        running = c.submit(scan_id, FULL)
        queued = c.submit(scan_id, FAST)
        with pytest.raises(ServiceError) as e:
            c.submit(scan_id, FAST)
        assert e.value.code == grpc.StatusCode.RESOURCE_EXHAUSTED and "queued" in e.value.details
        assert len(c.jobs()) == 2
        seen: list = []
        for ev in c.watch(running.job_id):
            if ev.stage in COMPUTE_STAGES and 0 < ev.fraction < 1:
                break
        streaming = threading.Event()

        def watch():
            for e2 in c.watch(running.job_id, after_seq=ev.seq):
                seen.append(e2)
                streaming.set()

        watcher = threading.Thread(target=watch)
        watcher.start()
        # SIGTERM only once the watcher's stream is open (its first event came), or the
        # server may close its port before the watcher connects
        assert streaming.wait(60) and state(seen[-1]) == "RUNNING"
        workers = [psutil.Process(p) for p in srv.children()]
        t0 = time.perf_counter()
        rc = srv.stop(timeout=30)  # SIGTERM
        dt = time.perf_counter() - t0
        watcher.join(10)
    finally:
        srv.kill()
    print(f"\nSIGTERM mid-job -> exit {rc} in {dt:.2f} s")
    assert rc == 0 and dt < 15
    assert seen and state(seen[-1]) == "FAILED" and "shut down" in seen[-1].error, seen[-1:]
    _, alive = psutil.wait_procs(workers, timeout=5)
    assert not alive
    assert not (data / "jobs" / running.job_id).exists() and not (data / "jobs" / ".work").exists()
    db = sqlite3.connect(f"file:{data / 'rocksupport.sqlite3'}?mode=ro", uri=True)
    rows = {j: (s, err) for j, s, err in db.execute("SELECT job_id, state, error FROM jobs")}
    db.close()
    assert rows[running.job_id][0] == "FAILED" and "while the job was running" in rows[running.job_id][1]
    assert rows[queued.job_id][0] == "FAILED" and "before the job started" in rows[queued.job_id][1]
    assert "Traceback" not in srv.log_tail(20000), srv.log_tail()
