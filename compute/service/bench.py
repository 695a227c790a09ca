"""Service benchmark (a section of ``rocksupport bench``; also ``python -m compute.service.bench SCAN``).

On one scan it measures:

- **overhead**: the same pipeline (same options, all artefacts written) called in-process
  with ``run_pipeline`` vs through the service as a client sees it (SubmitJob until the
  terminal WatchJob event: queueing, the worker process, progress streaming, the atomic
  rename). Target <= 5 % on the paper-sized scan. Upload and download are reported apart.
- **upload** MB/s of UploadScan (1 MiB chunks, server-side sha256 + fsync), and the time of
  a deduplicated second upload; **fetch** MB/s of FetchArtifact.
- **EvaluateLayout** round trip for a 200-bolt proposal on the job's own sets and planes
  (median and p95 over repeated calls; target <= 30 ms) and the server's compute share.
- **cancel latency**: CancelJob in the middle of a stage until the CANCELLED event.

Runs are alternated (in-process, service, ...) when ``repeats`` > 1 and the best of each is
compared, so load from other processes on a shared machine biases both sides alike; run it
under ``nice`` there. ``bench_service`` returns a dict; ``rows`` turns it into table rows.
"""
from __future__ import annotations

import argparse
import gc
import math
import os
import shutil
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

OVERHEAD_TARGET_PCT = 5.0
LAYOUT_TARGET_MS = 30.0


def _proposal(bolts: list, n: int) -> list:
    """``n`` proposed bolts derived from the as-built ones (shifted and tilted copies)."""
    import dataclasses

    out = []
    for i in range(n):
        b = bolts[i % len(bolts)]
        t = math.radians((7 * i) % 40)
        a = math.radians((37 * i) % 360)
        axis = [math.sin(t) * math.cos(a), math.sin(t) * math.sin(a), math.cos(t)]
        dz = 0.02 * (i // max(len(bolts), 1))
        collar = [b.collar[0] + dz, b.collar[1] - dz, b.collar[2]]
        out.append(dataclasses.replace(b, id=i, collar=collar, head=collar, centroid=collar, axis=axis,
                                       status="proposed", length_m=2.4))
    return out


def _self_cpu() -> float:
    import resource

    ru = resource.getrusage(resource.RUSAGE_SELF)
    return ru.ru_utime + ru.ru_stime


def _tree_cpu(pid: int) -> float:
    """CPU seconds (user + system) used so far by process ``pid`` and its live children."""
    import psutil

    total = 0.0
    root = psutil.Process(pid)
    for p in [root] + root.children(recursive=True):
        try:
            t = p.cpu_times()
            total += t.user + t.system
        except psutil.NoSuchProcess:
            pass
    return total


def _inprocess(scan: Path, cfg_dict: dict, out: Path) -> tuple[float, float]:
    """-> (wall s, CPU s) of run_pipeline in this process, all artefacts written."""
    from compute.pipeline import config_from_dict, run_pipeline

    shutil.rmtree(out, ignore_errors=True)
    cpu0, t0 = _self_cpu(), time.perf_counter()
    result, ctx = run_pipeline(scan, out, config_from_dict(cfg_dict))
    dt, cpu = time.perf_counter() - t0, _self_cpu() - cpu0
    del result, ctx
    gc.collect()
    return dt, cpu


def _service_job(c, server_pid: int, scan_id: str, options: dict,
                 client_cpu: bool = True) -> tuple[float, float, object]:
    """-> (wall s as the client sees it, CPU s of server + workers (+ this client), final JobInfo)."""
    from rocksupport.v1 import service_pb2 as spb

    own = _self_cpu if client_cpu else (lambda: 0.0)
    cpu0, t0 = _tree_cpu(server_pid) + own(), time.perf_counter()
    job = c.submit(scan_id, options)
    final = c.wait(job.job_id)
    dt, cpu = time.perf_counter() - t0, _tree_cpu(server_pid) + own() - cpu0
    if spb.JobState.Name(final.state) != "DONE":
        raise RuntimeError(f"bench job {job.job_id} ended {spb.JobState.Name(final.state)}: {final.error}")
    return dt, cpu, final


def _cancel_latency(c, scan_id: str, options: dict, stage: str) -> dict:
    """Cancel a job once ``stage`` is under way -> seconds until the CANCELLED event."""
    from rocksupport.v1 import service_pb2 as spb

    from compute.pipeline import STAGES

    order = [name for name, _, _ in STAGES]
    job = c.submit(scan_id, options)
    ev = None
    for ev in c.watch(job.job_id):  # inside the stage (or past it, if it sent no inner event)
        inside = ev.stage == stage and 0 < ev.fraction < 1
        past = ev.stage in order and order.index(ev.stage) > order.index(stage)
        if inside or past or spb.JobState.Name(ev.state) not in ("QUEUED", "RUNNING"):
            break
    t0 = time.perf_counter()
    c.cancel(job.job_id)
    last = list(c.watch(job.job_id, after_seq=ev.seq))[-1]
    return {"stage": ev.stage, "fraction": round(ev.fraction, 3), "state": spb.JobState.Name(last.state),
            "latency_s": round(time.perf_counter() - t0, 3), "job_id": job.job_id}


def bench_service(scan: str | Path, *, options: dict | None = None, repeats: int = 1,
                  layout_bolts: int = 200, layout_calls: int = 30, cancel_stage: str | None = "features",
                  work_dir: str | Path | None = None, concurrent: bool = False, say=print) -> dict:
    """Measure the service against the in-process pipeline on ``scan`` -> dict of figures.

    ``options``: pipeline options for both sides (default: the defaults, with the geometric
    bolt baseline while no trained weights exist). ``cancel_stage``: where to cancel a job
    for the latency figure (None: skip). ``concurrent``: run the in-process pipeline and the
    service job at the same time (each sees the other's load: a fair comparison on a busy
    machine, and half the wall time); the in-process CPU figure then includes this client's
    small share of the service stream, the service one only the server and its workers.
    """
    from compute.demo import pipeline_options
    from compute.service.client import sha256_file
    from compute.service.testing import ServerProcess

    scan = Path(scan)
    if options is None:
        options, _ = pipeline_options()
    base = Path(work_dir) if work_dir else Path(tempfile.mkdtemp(prefix="rocksupport-svc-bench-"))
    base.mkdir(parents=True, exist_ok=True)
    size = scan.stat().st_size
    out: dict = {"scan": str(scan), "scan_mb": round(size / 1e6, 1), "options": options, "repeats": repeats,
                 "concurrent": concurrent,
                 "cpus": os.cpu_count(), "nice": os.nice(0), "loadavg_start": [round(x, 2) for x in os.getloadavg()]}
    t0 = time.perf_counter()
    digest = sha256_file(scan)
    out["client_sha256_s"] = round(time.perf_counter() - t0, 3)

    srv = ServerProcess(base / "data", log=base / "server.log", jobs=1)
    t0 = time.perf_counter()
    srv.start()
    c = srv.client(timeout_s=600)
    c.wait_ready()
    out["server_start_s"] = round(time.perf_counter() - t0, 2)
    try:
        t0 = time.perf_counter()
        info = c.upload(scan, sha256=digest)
        up = time.perf_counter() - t0
        t0 = time.perf_counter()
        again = c.upload(scan, sha256=digest)
        out["upload"] = {"mb": round(size / 1e6, 1), "s": round(up, 3), "mb_per_s": round(size / 1e6 / up, 1),
                         "dedup_s": round(time.perf_counter() - t0, 3), "deduplicated": again.deduplicated,
                         "same_id": again.scan_id == info.scan_id}
        say(f"upload: {size / 1e6:.1f} MB in {up:.2f} s = {size / 1e6 / up:.0f} MB/s "
            f"(dedup upload {out['upload']['dedup_s']:.2f} s)")

        inproc, service, cpu_in, cpu_svc, finals = [], [], [], [], []
        for i in range(repeats):
            if concurrent:  # both at once: the same machine load on both sides
                box: dict = {}

                def svc_side():
                    try:
                        box["r"] = _service_job(c, srv.proc.pid, info.scan_id, options, client_cpu=False)
                    except Exception as e:  # noqa: BLE001 - re-raised below
                        box["e"] = e

                th = threading.Thread(target=svc_side)
                th.start()
                dt, cpu = _inprocess(scan, options, base / "inprocess")
                th.join()
                if "e" in box:
                    raise box["e"]
            else:
                dt, cpu = _inprocess(scan, options, base / "inprocess")
            inproc.append(dt)
            cpu_in.append(cpu)
            say(f"run {i + 1}/{repeats}: in-process {dt:.2f} s wall, {cpu:.2f} s CPU")
            dt, cpu, final = box["r"] if concurrent else _service_job(c, srv.proc.pid, info.scan_id, options)
            service.append(dt)
            cpu_svc.append(cpu)
            finals.append(final)
            say(f"run {i + 1}/{repeats}: service    {dt:.2f} s wall, {cpu:.2f} s CPU (worker pipeline total "
                f"{final.timings_s.get('total', 0):.2f} s)")
        best_in, best_svc = min(inproc), min(service)
        final = finals[service.index(best_svc)]
        worker_total = final.timings_s.get("total", 0.0)
        out["overhead"] = {
            "inprocess_s": [round(x, 3) for x in inproc], "service_s": [round(x, 3) for x in service],
            "inprocess_cpu_s": [round(x, 3) for x in cpu_in], "service_cpu_s": [round(x, 3) for x in cpu_svc],
            "worker_pipeline_total_s": [round(f.timings_s.get("total", 0.0), 3) for f in finals],
            "best_inprocess_s": round(best_in, 3), "best_service_s": round(best_svc, 3),
            "overhead_s": round(best_svc - best_in, 3),
            "overhead_pct": round(100 * (best_svc - best_in) / best_in, 2),
            # load-robust views: CPU time spent, and wall time outside the worker's pipeline
            "cpu_overhead_pct": round(100 * (min(cpu_svc) - min(cpu_in)) / min(cpu_in), 2),
            "dispatch_and_stream_s": round(best_svc - worker_total, 3),
            "dispatch_and_stream_pct": round(100 * (best_svc - worker_total) / worker_total, 3) if worker_total else None,
            "target_pct": OVERHEAD_TARGET_PCT,
        }
        o = out["overhead"]
        say(f"overhead: service {best_svc:.2f} s vs in-process {best_in:.2f} s = {o['overhead_pct']:+.1f} % wall, "
            f"{o['cpu_overhead_pct']:+.1f} % CPU; outside the worker's pipeline {o['dispatch_and_stream_s']:.2f} s "
            f"(target <= {OVERHEAD_TARGET_PCT:.0f} %)")

        arts = c.artifacts(final.job_id)
        total = sum(a.size_bytes for a in arts)
        t0 = time.perf_counter()
        c.fetch_all(final.job_id, base / "fetched")
        dt = time.perf_counter() - t0
        out["fetch"] = {"files": len(arts), "mb": round(total / 1e6, 1), "s": round(dt, 3),
                        "mb_per_s": round(total / 1e6 / dt, 1) if dt else None}
        say(f"fetch: {len(arts)} artefacts, {total / 1e6:.1f} MB in {dt:.2f} s")

        r = c.result(final.job_id)
        if r.bolts:
            proposal = _proposal(r.bolts, layout_bolts)
            c.evaluate_layout(final.job_id, proposal)  # warm: the job's result is cached server-side
            rt, srv_ms = [], []
            for _ in range(layout_calls):
                t0 = time.perf_counter()
                _, _, ms = c.evaluate_layout(final.job_id, proposal)
                rt.append((time.perf_counter() - t0) * 1e3)
                srv_ms.append(ms)
            rt.sort()
            out["evaluate_layout"] = {
                "bolts": layout_bolts, "planes": len(r.planes or []), "sets": len(r.sets or []),
                "calls": layout_calls, "median_ms": round(statistics.median(rt), 2),
                "p95_ms": round(rt[min(len(rt) - 1, int(0.95 * len(rt)))], 2), "min_ms": round(rt[0], 2),
                "server_compute_median_ms": round(statistics.median(srv_ms), 2), "target_ms": LAYOUT_TARGET_MS}
            e = out["evaluate_layout"]
            say(f"EvaluateLayout {layout_bolts} bolts x {e['planes']} planes: median {e['median_ms']:.1f} ms, "
                f"p95 {e['p95_ms']:.1f} ms (server compute {e['server_compute_median_ms']:.1f} ms; "
                f"target <= {LAYOUT_TARGET_MS:.0f} ms)")
        else:
            out["evaluate_layout"] = {"skipped": "the job found no bolts"}

        if cancel_stage:
            cl = _cancel_latency(c, info.scan_id, options, cancel_stage)
            cl["left_job_folder"] = (base / "data" / "jobs" / cl["job_id"]).exists() or \
                (base / "data" / "jobs" / ".work" / cl["job_id"]).exists()
            out["cancel"] = cl
            say(f"cancel: in stage {cl['stage']} ({100 * cl['fraction']:.0f} %) -> {cl['state']} in "
                f"{cl['latency_s']:.2f} s (target <= 5 s); job folder left: {cl['left_job_folder']}")
        c.close()
    finally:
        t0 = time.perf_counter()
        try:
            out["server_stop_rc"] = srv.stop()
        finally:
            srv.kill()
        out["server_stop_s"] = round(time.perf_counter() - t0, 2)
        out["loadavg_end"] = [round(x, 2) for x in os.getloadavg()]
        if not work_dir:
            shutil.rmtree(base, ignore_errors=True)
    return out


def rows(d: dict) -> list[dict]:
    """Table rows (name, value, unit, target, ok) of a ``bench_service`` dict."""
    out = []
    if "overhead" in d:
        o = d["overhead"]
        for what, key in (("wall", "overhead_pct"), ("CPU", "cpu_overhead_pct")):
            out.append({"name": f"service overhead vs in-process, {what} ({d['scan_mb']:.0f} MB scan)",
                        "value": o[key], "unit": "%", "target": f"<= {o['target_pct']:.0f}",
                        "ok": o[key] <= o["target_pct"]})
        out.append({"name": "  of it outside the worker's pipeline (dispatch, streaming)",
                    "value": o["dispatch_and_stream_s"], "unit": "s", "target": "", "ok": None})
    if "upload" in d:
        out.append({"name": "UploadScan throughput", "value": d["upload"]["mb_per_s"], "unit": "MB/s",
                    "target": "", "ok": None})
    if "fetch" in d and d["fetch"].get("mb_per_s"):
        out.append({"name": "FetchArtifact throughput", "value": d["fetch"]["mb_per_s"], "unit": "MB/s",
                    "target": "", "ok": None})
    e = d.get("evaluate_layout", {})
    if "median_ms" in e:
        out.append({"name": f"EvaluateLayout round trip, {e['bolts']} bolts x {e['planes']} planes",
                    "value": e["median_ms"], "unit": "ms", "target": f"<= {e['target_ms']:.0f}",
                    "ok": e["median_ms"] <= e["target_ms"]})
    if "cancel" in d:
        out.append({"name": f"CancelJob mid-{d['cancel']['stage']} -> CANCELLED", "value": d["cancel"]["latency_s"],
                    "unit": "s", "target": "<= 5", "ok": d["cancel"]["latency_s"] <= 5.0
                    and d["cancel"]["state"] == "CANCELLED" and not d["cancel"]["left_job_folder"]})
    return out


def main(argv: list[str] | None = None) -> int:
    import json

    from compute.atomic import atomic_write_text

    p = argparse.ArgumentParser(prog="python -m compute.service.bench", description=__doc__.splitlines()[0])
    p.add_argument("scan", help="scan file (e.g. data/sim_paper_s201/scan.ply)")
    p.add_argument("--repeats", type=int, default=1, help="alternating in-process/service runs (best of each)")
    p.add_argument("--json", default=None, help="write the figures here")
    p.add_argument("--work-dir", default=None, help="keep the server data dir and outputs here")
    p.add_argument("--cancel-stage", default="features", help="stage to cancel a job in (default features)")
    p.add_argument("--no-cancel", action="store_true", help="skip the cancel-latency figure")
    p.add_argument("--option", action="append", default=[], metavar="STAGE.FIELD=VALUE",
                   help="pipeline option on both sides, over the defaults (repeatable)")
    p.add_argument("--concurrent", action="store_true",
                   help="run the in-process and the service pipeline at the same time (same load on both)")
    a = p.parse_args(argv)
    if not Path(a.scan).is_file():
        print(f"service bench: {a.scan}: no such scan file", file=sys.stderr)
        return 2
    from compute.demo import pipeline_options
    from compute.service.client import parse_options

    options, _ = pipeline_options()
    for stage, values in parse_options(a.option).items():
        options.setdefault(stage, {}).update(values)
    d = bench_service(a.scan, options=options, repeats=a.repeats, work_dir=a.work_dir, concurrent=a.concurrent,
                      cancel_stage=None if a.no_cancel else a.cancel_stage)
    for r in rows(d):
        ok = "" if r["ok"] is None else ("  ok" if r["ok"] else "  NOT MET")
        print(f"{r['name']:<60} {r['value']:>10} {r['unit']:<5} {r['target']}{ok}")
    if a.json:
        Path(a.json).parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(a.json, json.dumps(d, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
