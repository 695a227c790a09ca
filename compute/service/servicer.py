"""The RockSupport gRPC servicer: thin handlers over Scans, JobManager and the result cache.

Every handler maps ServiceError to its status code with a one-line message; anything
else is a bug: logged with its traceback on the server, INTERNAL with a short line to the
client (never a Python traceback on the wire).
"""
from __future__ import annotations

import collections
import functools
import inspect
import logging
import threading
import time
from pathlib import Path

import grpc

from compute import model as m
from compute.errors import InputError
from compute.service import convert
from compute.service import errors as se
from compute.service.jobs import JobManager
from compute.service.scans import Scans
from compute.service.store import JobRow, ScanRow
from rocksupport.v1 import service_pb2 as spb
from rocksupport.v1 import service_pb2_grpc as sgrpc

log = logging.getLogger("rocksupport.service")
CHUNK = 1 << 20
MAX_LAYOUT_BOLTS = 20_000


def _guard(fn):
    """Status codes for ServiceError / InputError; INTERNAL (logged) for anything else."""

    def fail(context, e):
        if isinstance(e, se.ServiceError):
            context.abort(e.code, e.message)
        if isinstance(e, InputError):
            context.abort(grpc.StatusCode.INVALID_ARGUMENT, str(e))
        log.exception("internal error in %s", fn.__name__)
        context.abort(grpc.StatusCode.INTERNAL, f"internal error in {fn.__name__}: {type(e).__name__} "
                      "(details in the server log)")

    if inspect.isgeneratorfunction(fn):
        @functools.wraps(fn)
        def gen(self, request, context):
            try:
                yield from fn(self, request, context)
            except Exception as e:  # noqa: BLE001
                if not context.is_active():
                    return
                fail(context, e)
        return gen

    @functools.wraps(fn)
    def unary(self, request, context):
        try:
            return fn(self, request, context)
        except Exception as e:  # noqa: BLE001
            fail(context, e)
    return unary


def check_options(options: dict):
    """Validate nested pipeline options (names, kinds, ranges) -> PipelineConfig: the same
    checks as the CLI's --config (``pipeline.config_from_dict``)."""
    from compute.pipeline import config_from_dict

    try:
        return config_from_dict(options)
    except (TypeError, ValueError) as e:
        if isinstance(e, InputError):
            raise
        raise InputError(f"options: {e}") from None


def scan_info(row: ScanRow, dedup: bool = False) -> spb.ScanInfo:
    return spb.ScanInfo(scan_id=row.scan_id, sha256=row.sha256, file_name=row.file_name,
                        format=row.format, size_bytes=row.size_bytes, deduplicated=dedup,
                        origin=row.origin, created_unix=row.created)


def job_info(r: JobRow) -> spb.JobInfo:
    return spb.JobInfo(job_id=r.job_id, scan_id=r.scan_id, state=spb.JobState.Value(r.state), stage=r.stage,
                       fraction=r.fraction, progress=r.progress, message=r.message, error=r.error,
                       created_unix=r.created, started_unix=r.started, finished_unix=r.finished,
                       timings_s={k: float(v) for k, v in r.timings.items()}, label=r.label,
                       options=convert.options_to_proto(r.options))


def job_event(job_id: str, ev: dict) -> spb.JobEvent:
    return spb.JobEvent(job_id=job_id, seq=ev["seq"], state=spb.JobState.Value(ev["state"]),
                        stage=ev["stage"], stage_index=ev["stage_index"], stage_count=ev["stage_count"],
                        fraction=ev["fraction"], progress=ev["progress"], message=ev["message"],
                        timings_s={k: float(v) for k, v in ev["timings"].items()},
                        time_unix=ev["time"], error=ev["error"])


class ResultCache:
    """Finished jobs' results (sets/planes for EvaluateLayout), a few held in memory."""

    def __init__(self, size: int = 8):
        self.size, self._d, self._lock = size, collections.OrderedDict(), threading.Lock()

    def get(self, job_id: str, folder: Path) -> m.Result:
        with self._lock:
            if job_id in self._d:
                self._d.move_to_end(job_id)
                return self._d[job_id]
        path = folder / "results.json"
        if not path.is_file():
            raise se.precondition(f"job {job_id} wrote no results.json (was the write stage disabled?)")
        r = m.Result.load(path)
        with self._lock:
            self._d[job_id] = r
            while len(self._d) > self.size:
                self._d.popitem(last=False)
        return r


class RockSupportServicer(sgrpc.RockSupportServicer):
    def __init__(self, scans: Scans, jobs: JobManager):
        self.scans, self.jobs, self.results = scans, jobs, ResultCache()

    # ---- scans -----------------------------------------------------------------------
    @_guard
    def UploadScan(self, request_iterator, context):
        row, dedup = self.scans.upload(request_iterator, context.is_active)
        return scan_info(row, dedup)

    @_guard
    def RegisterScan(self, request, context):
        row, dedup = self.scans.register(request.path, request.format)
        return scan_info(row, dedup)

    @_guard
    def GetScan(self, request, context):
        return scan_info(self.scans.get(request.scan_id))

    # ---- jobs ------------------------------------------------------------------------
    @_guard
    def SubmitJob(self, request, context):
        scan = self.scans.get(request.scan_id)
        try:
            options = convert.options_from_proto(request.options)
        except ValueError as e:
            raise se.invalid(str(e)) from None
        check_options(options)
        return job_info(self.jobs.submit(scan, options, request.label))

    @_guard
    def GetJob(self, request, context):
        return job_info(self.jobs.get(request.job_id).row)

    @_guard
    def ListJobs(self, request, context):
        return spb.ListJobsResponse(jobs=[job_info(r) for r in self.jobs.list()])

    @_guard
    def WatchJob(self, request, context):
        self.jobs.get(request.job_id)  # NOT_FOUND before the stream starts
        for ev in self.jobs.watch(request.job_id, request.after_seq, context.is_active):
            yield job_event(request.job_id, ev)

    @_guard
    def CancelJob(self, request, context):
        return job_info(self.jobs.cancel(request.job_id))

    # ---- results ---------------------------------------------------------------------
    def _done(self, job_id: str) -> JobRow:
        row = self.jobs.get(job_id).row
        if row.state == "DONE":
            return row
        if row.state == "CANCELLED":
            raise se.ServiceError(grpc.StatusCode.CANCELLED, f"job {job_id} was cancelled: {row.error}")
        if row.state == "FAILED":
            raise se.precondition(f"job {job_id} failed: {row.error}")
        raise se.precondition(f"job {job_id} is {row.state}; its result is not ready yet")

    def _folder(self, job_id: str) -> Path:
        return self.jobs.jobs_dir / job_id

    @_guard
    def GetResult(self, request, context):
        self._done(request.job_id)
        return convert.result_to_proto(self.results.get(request.job_id, self._folder(request.job_id)))

    @_guard
    def ListArtifacts(self, request, context):
        row = self._done(request.job_id)
        return spb.ListArtifactsResponse(artifacts=[spb.Artifact(**a) for a in row.artifacts])

    @_guard
    def FetchArtifact(self, request, context):
        row = self._done(request.job_id)
        art = next((a for a in row.artifacts if a["name"] == request.name), None)
        if art is None:  # only names from the job's manifest: no path traversal possible
            names = ", ".join(a["name"] for a in row.artifacts) or "none"
            raise se.not_found(f"job {request.job_id} has no artefact {request.name!r} (has: {names})")
        path = self._folder(request.job_id) / art["name"]
        offset = 0
        with open(path, "rb") as f:
            while context.is_active():
                data = f.read(CHUNK)
                if not data and offset:
                    return
                yield spb.ArtifactChunk(name=art["name"], offset=offset, data=data,
                                        size_bytes=art["size_bytes"], sha256=art["sha256"])
                offset += len(data)
                if not data:
                    return

    # ---- what-if ---------------------------------------------------------------------
    @_guard
    def EvaluateLayout(self, request, context):
        from compute.service.layout import evaluate

        row = self._done(request.job_id)
        if len(request.bolts) > MAX_LAYOUT_BOLTS:
            raise se.exhausted(f"EvaluateLayout: {len(request.bolts)} bolts, limit {MAX_LAYOUT_BOLTS}")
        result = self.results.get(request.job_id, self._folder(request.job_id))
        t0 = time.perf_counter()
        bolts, assessment = evaluate(result, row.options, request.bolts, request.options)
        ms = (time.perf_counter() - t0) * 1e3
        resp = spb.EvaluateLayoutResponse(assessment=convert.to_proto(assessment), compute_ms=ms)
        resp.bolts.extend(convert.to_proto(b) for b in bolts)
        return resp
