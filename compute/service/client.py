"""Python client of the RockSupport service and ``rocksupport submit``.

``Client`` is the small API the viewer, the demo and the tests use: upload or register a
scan, submit and watch jobs (re-attaching after a dropped stream), fetch the structured
result as ``compute.model.Result`` (no JSON parsing), download artefacts (sha256
checked, written atomically) and evaluate a proposed layout.
"""
from __future__ import annotations

import argparse
import hashlib
import os
import sys
import time
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from compute.atomic import sha256_file

CHUNK = 1 << 20
TERMINAL = ("DONE", "FAILED", "CANCELLED")


class ServiceError(RuntimeError):
    """A call failed: ``code`` is the grpc.StatusCode, the message says why."""

    def __init__(self, code, message: str):
        super().__init__(f"{code.name}: {message}")
        self.code, self.details = code, message


def _wrap(e) -> ServiceError:
    return ServiceError(e.code(), e.details() or "")




class Client:
    def __init__(self, target: str = "127.0.0.1:50051", *, token: str | None = None,
                 tls_ca: str | Path | None = None, timeout_s: float = 60.0):
        import grpc

        from rocksupport.v1 import service_pb2_grpc

        opts = [("grpc.max_receive_message_length", 256 << 20), ("grpc.max_send_message_length", 8 << 20)]
        if tls_ca is not None:
            creds = grpc.ssl_channel_credentials(Path(tls_ca).read_bytes())
            self.channel = grpc.secure_channel(target, creds, options=opts)
        else:
            self.channel = grpc.insecure_channel(target, options=opts)
        self.target, self.timeout_s = target, timeout_s
        self.metadata = (("authorization", f"Bearer {token}"),) if token else ()
        self.stub = service_pb2_grpc.RockSupportStub(self.channel)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self) -> None:
        self.channel.close()

    def _call(self, name: str, request, timeout: float | None = None):
        import grpc

        try:
            return getattr(self.stub, name)(request, timeout=timeout or self.timeout_s, metadata=self.metadata)
        except grpc.RpcError as e:
            raise _wrap(e) from None

    # ---- health --------------------------------------------------------------------
    def health(self, service: str = "", timeout: float = 5.0) -> str:
        """'SERVING', 'NOT_SERVING', ... of the server (grpc.health.v1)."""
        import grpc
        from grpc_health.v1 import health_pb2, health_pb2_grpc

        stub = health_pb2_grpc.HealthStub(self.channel)
        try:
            r = stub.Check(health_pb2.HealthCheckRequest(service=service), timeout=timeout, metadata=self.metadata)
        except grpc.RpcError as e:
            raise _wrap(e) from None
        return health_pb2.HealthCheckResponse.ServingStatus.Name(r.status)

    def wait_ready(self, timeout: float = 60.0) -> None:
        deadline = time.monotonic() + timeout
        while True:
            try:
                if self.health(timeout=2.0) == "SERVING":
                    return
            except ServiceError:
                pass
            if time.monotonic() > deadline:
                raise TimeoutError(f"server {self.target} not SERVING after {timeout:.0f} s")
            time.sleep(0.2)

    # ---- scans ---------------------------------------------------------------------
    def upload(self, path: str | Path, *, fmt: str = "", chunk_size: int = CHUNK,
               progress: Callable[[int, int], None] | None = None, sha256: str | None = None,
               timeout: float | None = None, reuse: bool = True):
        """Stream ``path`` to the server -> ScanInfo (``deduplicated`` if already there).

        ``reuse``: first ask whether the server already stores these bytes (GetScan by the
        hash-derived id) and skip the transfer if so; False always streams them (the
        server still deduplicates after verifying the hash).
        """
        from compute.service.scans import upload_id
        from rocksupport.v1 import service_pb2 as spb

        path = Path(path)
        size = path.stat().st_size
        digest = sha256 or sha256_file(path)
        if reuse:
            try:
                known = self._call("GetScan", spb.ScanRef(scan_id=upload_id(digest)))
            except ServiceError:
                known = None
            if known is not None and known.sha256 == digest and known.size_bytes == size:
                known.deduplicated = True
                if progress:
                    progress(size, size)
                return known

        def requests():
            yield spb.UploadScanRequest(header=spb.UploadHeader(file_name=path.name, format=fmt,
                                                                sha256=digest, size_bytes=size))
            sent = 0
            with open(path, "rb") as f:
                while block := f.read(chunk_size):
                    yield spb.UploadScanRequest(chunk=spb.UploadChunk(offset=sent, data=block))
                    sent += len(block)
                    if progress:
                        progress(sent, size)

        return self._call("UploadScan", requests(), timeout=timeout or max(self.timeout_s, size / 2e6))

    def register(self, server_path: str, fmt: str = ""):
        from rocksupport.v1 import service_pb2 as spb

        return self._call("RegisterScan", spb.RegisterScanRequest(path=server_path, format=fmt))

    # ---- jobs ----------------------------------------------------------------------
    def submit(self, scan_id: str, options: dict | None = None, label: str = ""):
        """Queue a job -> JobInfo. ``options``: {stage: {field: value}} (compute/config.py)."""
        from compute.service.convert import options_to_proto
        from rocksupport.v1 import service_pb2 as spb

        return self._call("SubmitJob", spb.SubmitJobRequest(scan_id=scan_id, options=options_to_proto(options),
                                                            label=label))

    def job(self, job_id: str):
        from rocksupport.v1 import service_pb2 as spb

        return self._call("GetJob", spb.JobRef(job_id=job_id))

    def jobs(self) -> list:
        from rocksupport.v1 import service_pb2 as spb

        return list(self._call("ListJobs", spb.ListJobsRequest()).jobs)

    def cancel(self, job_id: str):
        from rocksupport.v1 import service_pb2 as spb

        return self._call("CancelJob", spb.JobRef(job_id=job_id))

    def watch(self, job_id: str, after_seq: int = 0, timeout: float | None = None) -> Iterator:
        """Progress events (JobEvent) after ``after_seq`` until the job ends (one stream)."""
        import grpc

        from rocksupport.v1 import service_pb2 as spb

        stream = self.stub.WatchJob(spb.WatchJobRequest(job_id=job_id, after_seq=after_seq),
                                    timeout=timeout, metadata=self.metadata)
        try:
            yield from stream
        except grpc.RpcError as e:
            raise _wrap(e) from None
        finally:
            stream.cancel()

    def wait(self, job_id: str, on_event: Callable | None = None, timeout: float | None = None,
             retries: int = 5):
        """Follow a job to its end, re-attaching (from the last seen event) if the stream
        drops -> its final JobInfo."""
        import grpc

        from rocksupport.v1 import service_pb2 as spb

        seq, tries = 0, 0
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            left = None if deadline is None else max(deadline - time.monotonic(), 0.1)
            try:
                for ev in self.watch(job_id, seq, timeout=left):
                    seq, tries = ev.seq, 0
                    if on_event:
                        on_event(ev)
                    if spb.JobState.Name(ev.state) in TERMINAL:
                        return self.job(job_id)
                info = self.job(job_id)
                if spb.JobState.Name(info.state) in TERMINAL:
                    return info
            except ServiceError as e:
                if e.code not in (grpc.StatusCode.UNAVAILABLE, grpc.StatusCode.CANCELLED) or tries >= retries:
                    raise
                tries += 1
                time.sleep(0.5 * tries)

    # ---- results -------------------------------------------------------------------
    def result(self, job_id: str):
        """The job's structured result as ``compute.model.Result`` (points not included)."""
        from compute.model import Result
        from compute.service.convert import from_proto
        from rocksupport.v1 import service_pb2 as spb

        return from_proto(Result, self._call("GetResult", spb.JobRef(job_id=job_id)))

    def result_proto(self, job_id: str):
        from rocksupport.v1 import service_pb2 as spb

        return self._call("GetResult", spb.JobRef(job_id=job_id))

    def artifacts(self, job_id: str) -> list:
        from rocksupport.v1 import service_pb2 as spb

        return list(self._call("ListArtifacts", spb.JobRef(job_id=job_id)).artifacts)

    def fetch(self, job_id: str, name: str, dest: str | Path, timeout: float | None = None) -> Path:
        """Download artefact ``name`` to file ``dest`` (atomic; sha256 verified)."""
        import grpc

        from compute.atomic import atomic_path
        from rocksupport.v1 import service_pb2 as spb

        dest = Path(dest)
        stream = self.stub.FetchArtifact(spb.FetchArtifactRequest(job_id=job_id, name=name),
                                         timeout=timeout or max(self.timeout_s, 600), metadata=self.metadata)
        h, want, n = hashlib.sha256(), None, 0
        try:
            with atomic_path(dest) as tmp, open(tmp, "wb") as f:
                for chunk in stream:
                    if chunk.offset != n:
                        raise ServiceError(grpc.StatusCode.DATA_LOSS, f"{name}: chunk at {chunk.offset}, expected {n}")
                    f.write(chunk.data)
                    h.update(chunk.data)
                    n += len(chunk.data)
                    want = chunk.sha256
                if want is None or h.hexdigest() != want:
                    raise ServiceError(grpc.StatusCode.DATA_LOSS, f"{name}: downloaded bytes do not match "
                                       f"the server's sha256 {want}")
        except grpc.RpcError as e:
            raise _wrap(e) from None
        return dest

    def fetch_all(self, job_id: str, out_dir: str | Path, names: list[str] | None = None,
                  on_file: Callable[[str, int], None] | None = None) -> list[Path]:
        out_dir = Path(out_dir)
        paths = []
        for a in self.artifacts(job_id):
            if names is not None and a.name not in names:
                continue
            paths.append(self.fetch(job_id, a.name, out_dir / a.name))
            if on_file:
                on_file(a.name, a.size_bytes)
        return paths

    def evaluate_layout(self, job_id: str, bolts: list, cone_half_angle_deg: float | None = None,
                        bolt_length_m: float | None = None, persistence_margin_m: float | None = None,
                        timeout: float | None = None):
        """Assessment of a proposed layout -> (bolts with per-bolt lists, Assessment, server ms)."""
        from compute.model import Assessment, Bolt
        from compute.service.convert import from_proto, to_proto
        from rocksupport.v1 import service_pb2 as spb

        opts = spb.AssessmentOptions()
        for k, v in (("cone_half_angle_deg", cone_half_angle_deg), ("bolt_length_m", bolt_length_m),
                     ("persistence_margin_m", persistence_margin_m)):
            if v is not None:
                setattr(opts, k, float(v))
        req = spb.EvaluateLayoutRequest(job_id=job_id, options=opts)
        req.bolts.extend(to_proto(b) for b in bolts)
        r = self._call("EvaluateLayout", req, timeout=timeout)
        return [from_proto(Bolt, b) for b in r.bolts], from_proto(Assessment, r.assessment), r.compute_ms


# ---- rocksupport submit ---------------------------------------------------------------
def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("scan", help="scan file to upload (or, with --register, a path on the server)")
    p.add_argument("--server", default="127.0.0.1:50051", help="host:port (default 127.0.0.1:50051)")
    p.add_argument("-o", "--out", default=None, help="download the artefacts into this folder")
    p.add_argument("--register", action="store_true", help="SCAN is a server-side path under a scan root")
    p.add_argument("--option", action="append", default=[], metavar="STAGE.FIELD=VALUE",
                   help="pipeline option, e.g. voxel.size_m=0.03 or usd.enabled=false (repeatable)")
    p.add_argument("--token", default=None, help="bearer token (default: $ROCKSUPPORT_TOKEN)")
    p.add_argument("--tls-ca", default=None, help="PEM root certificate: connect with TLS")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def parse_options(items: list[str]) -> dict:
    """['voxel.size_m=0.03', ...] -> {'voxel': {'size_m': 0.03}} (JSON-ish values)."""
    import json

    from compute.errors import InputError

    out: dict = {}
    for item in items:
        key, eq, raw = item.partition("=")
        stage, dot, name = key.partition(".")
        if not eq or not dot:
            raise InputError(f"--option {item!r}: expected STAGE.FIELD=VALUE")
        low = raw.strip().lower()
        if low in ("true", "false"):
            val = low == "true"
        elif low in ("none", "null"):
            val = None
        else:
            try:
                val = json.loads(raw)
            except json.JSONDecodeError:
                val = raw
        out.setdefault(stage, {})[name] = val
    return out


class ProgressBar:
    """A tqdm bar over the whole job (0..100 %) labelled with the current stage; where
    stderr is not a terminal (CI logs), one plain line per stage instead."""

    def __init__(self, enabled: bool = True):
        from tqdm import tqdm

        self.tty = sys.stderr.isatty()
        self.enabled, self.stage = enabled, None
        self.bar = tqdm(total=100, unit="%", bar_format="{l_bar}{bar}| {n:.0f}% [{elapsed}]",
                        disable=not (enabled and self.tty), file=sys.stderr)

    def __call__(self, ev) -> None:
        if self.tty:
            self.bar.set_description_str(f"{ev.stage or 'queued':>12}")
            self.bar.n = round(100 * ev.progress, 1)
            self.bar.refresh()
        elif self.enabled and ev.stage and ev.stage != self.stage:
            self.stage = ev.stage
            print(f"  [{100 * ev.progress:3.0f}%] {ev.stage}", file=sys.stderr, flush=True)

    def close(self) -> None:
        self.bar.close()


def run_submit(client: Client, scan: str, options: dict, out: str | None, register: bool = False,
               show_progress: bool = True, say=print):
    """Upload (or register), submit, follow with a progress bar, download -> (JobInfo, files)."""
    from compute.errors import InputError
    from rocksupport.v1 import service_pb2 as spb

    if register:
        info = client.register(scan)
    else:
        if not Path(scan).is_file():
            raise InputError(f"{scan}: no such scan file")
        t0 = time.perf_counter()
        info = client.upload(scan)
        mb = info.size_bytes / 1e6
        say(f"uploaded {Path(scan).name} ({mb:.1f} MB{', already on the server' if info.deduplicated else ''}) "
            f"as scan {info.scan_id} in {time.perf_counter() - t0:.1f} s")
    job = client.submit(info.scan_id, options)
    say(f"job {job.job_id} submitted")
    bar = ProgressBar(show_progress)
    try:
        final = client.wait(job.job_id, on_event=bar)
    finally:
        bar.close()
    state = spb.JobState.Name(final.state)
    if state != "DONE":
        say(f"job {final.job_id} {state}: {final.error}")
        return final, []
    say(f"job {final.job_id} done in {final.timings_s.get('total', 0):.1f} s")
    files = client.fetch_all(final.job_id, out) if out else []
    if out:
        say(f"downloaded {len(files)} file(s) into {out}")
    return final, files


def main(args: argparse.Namespace) -> int:
    token = args.token or os.environ.get("ROCKSUPPORT_TOKEN") or None
    options = parse_options(args.option)
    try:
        with Client(args.server, token=token, tls_ca=args.tls_ca) as c:
            final, _ = run_submit(c, args.scan, options, args.out, args.register, not args.no_progress)
    except ServiceError as e:
        print(f"rocksupport submit: {e}", file=sys.stderr)
        return 1
    from rocksupport.v1 import service_pb2 as spb

    return 0 if spb.JobState.Name(final.state) == "DONE" else 1


# ---- one-call helpers (the viewer's `rocksupport view --server HOST:PORT --job ID`) ---
def _token() -> str | None:
    return os.environ.get("ROCKSUPPORT_TOKEN") or None


_clients: dict[str, Client] = {}


def _client(server: str) -> Client:
    """One cached channel per server (EvaluateLayout is called on every edit)."""
    c = _clients.get(server)
    if c is None:
        c = _clients[server] = Client(server, token=_token())
    return c


def fetch_artifacts(server: str, job_id: str, dest: str | Path) -> list[Path]:
    """Download every artefact of a finished job into ``dest``; InputError if the job is
    unknown, not finished or the server unreachable."""
    from compute.errors import InputError

    try:
        return _client(server).fetch_all(job_id, dest)
    except ServiceError as e:
        raise InputError(f"--server {server} --job {job_id}: {e}") from None


def evaluate_layout(server: str, job_id: str, bolts: list, config=None):
    """The viewer's evaluator over the server: ``bolts`` assessed on the job's sets and
    planes with ``config`` (AssessmentConfig) -> compute.assessment AssessmentOutcome."""
    from compute.assessment.outcome import AssessmentOutcome, BoltOutcome

    kw = {}
    if config is not None:
        kw = {k: getattr(config, k) for k in ("cone_half_angle_deg", "bolt_length_m", "persistence_margin_m")}
    c = _client(server)
    active = [b for b in bolts if getattr(b, "status", "") != "removed"]
    got, assessment, _ = c.evaluate_layout(job_id, active, **kw)
    psi = _cone_angles(c, job_id, got)
    per_bolt = {b.id: BoltOutcome(bolt_id=b.id, crossed_plane_ids=list(b.crossed_plane_ids or []),
                                  crossed_set_ids=list(b.crossed_set_ids or []),
                                  inside_cone_set_ids=list(b.inside_cone_set_ids or []), psi_deg=psi[b.id])
                for b in got}
    return AssessmentOutcome(assessment=assessment, per_bolt=per_bolt)


_sets: dict[tuple[str, str], list] = {}


def _cone_angles(c: Client, job_id: str, bolts: list) -> dict[int, dict[int, float]]:
    """psi (deg) of each bolt to each of the job's set poles, as the assessment defines it
    (the server answers only the lists; the angles are cheap here)."""
    from compute.assessment.core import cone_angles
    from compute.assessment.geometry import bolt_arrays, set_arrays

    key = (c.target, job_id)
    if key not in _sets:
        _sets[key] = list(c.result(job_id).sets or [])
    sa = set_arrays(_sets[key])
    psi = cone_angles(bolt_arrays(bolts, np.zeros(3), 1.0), sa)
    ids = sa.ids.tolist()
    return {b.id: {s: round(float(psi[i, j]), 6) for j, s in enumerate(ids)} for i, b in enumerate(bolts)}
