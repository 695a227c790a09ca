"""``rocksupport serve``: the gRPC compute service (see compute/service/README.md).

Binds 127.0.0.1 by default. Any other address needs a token (``--token`` or
ROCKSUPPORT_TOKEN), checked on every call from the ``authorization: Bearer <token>``
metadata; optional TLS with ``--tls-cert``/``--tls-key``. Workers are spawned before the
server starts; SIGTERM/SIGINT stop it gracefully (running jobs are marked failed with the
reason, no half-written artefacts remain).
"""
from __future__ import annotations

import argparse
import hmac
import ipaddress
import logging
import os
import signal
import sys
import threading
from concurrent import futures
from pathlib import Path

TOKEN_ENV = "ROCKSUPPORT_TOKEN"
SERVICE_NAME = "rocksupport.v1.RockSupport"
MiB = 1 << 20
# A chunk is 1 MiB; EvaluateLayout with 20 000 bolts is ~3 MiB. Results go out larger.
MAX_RECEIVE_BYTES = 8 * MiB
MAX_SEND_BYTES = 256 * MiB

log = logging.getLogger("rocksupport.service")


def is_loopback(host: str) -> bool:
    if host in ("localhost", "ip6-localhost"):
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def _token_interceptor(token: str):
    import grpc

    want = f"Bearer {token}".encode()

    def deny(handler):
        def abort(request, context):
            context.abort(grpc.StatusCode.UNAUTHENTICATED,
                          "missing or wrong token (send metadata 'authorization: Bearer <token>')")
        kinds = {"unary_unary": grpc.unary_unary_rpc_method_handler,
                 "unary_stream": grpc.unary_stream_rpc_method_handler,
                 "stream_unary": grpc.stream_unary_rpc_method_handler,
                 "stream_stream": grpc.stream_stream_rpc_method_handler}
        for attr, make in kinds.items():
            if getattr(handler, attr) is not None:
                return make(abort, request_deserializer=handler.request_deserializer,
                            response_serializer=handler.response_serializer)
        return None

    class TokenInterceptor(grpc.ServerInterceptor):
        def intercept_service(self, continuation, details):
            got = dict(details.invocation_metadata or ()).get("authorization", "")
            handler = continuation(details)
            if handler is not None and not hmac.compare_digest(got.encode(), want):
                return deny(handler)
            return handler

    return TokenInterceptor()


class Service:
    """The whole service in this process: store, scans, worker pool, gRPC server.

    ``start()`` spawns the workers, then binds and starts the server (port 0: any free
    port, see ``.port``); ``stop()`` shuts it down gracefully.
    """

    def __init__(self, data_dir: str | Path, host: str = "127.0.0.1", port: int = 50051, *,
                 jobs: int = 1, max_queued: int = 16, scan_roots: list[str | Path] = (),
                 max_upload_bytes: int = 8 << 30, token: str | None = None,
                 tls_cert: str | Path | None = None, tls_key: str | Path | None = None,
                 cancel_grace_s: float = 3.0, max_rpcs: int = 64, warm_up: bool = True):
        from compute.errors import InputError

        if not is_loopback(host) and not token:
            raise InputError(f"--host {host} is not a loopback address: a token is required "
                             f"(--token or {TOKEN_ENV})")
        if bool(tls_cert) != bool(tls_key):
            raise InputError("TLS needs both --tls-cert and --tls-key")
        self.data_dir = Path(data_dir).resolve()
        self.host, self.port, self.token = host, port, token
        self.tls = (Path(tls_cert), Path(tls_key)) if tls_cert else None
        self.jobs_n, self.max_queued, self.scan_roots = jobs, max_queued, list(scan_roots)
        self.max_upload_bytes, self.cancel_grace_s, self.max_rpcs = max_upload_bytes, cancel_grace_s, max_rpcs
        self.warm_up = warm_up
        self.server = None
        self._stopped = threading.Event()

    def start(self) -> int:
        import grpc
        from grpc_health.v1 import health, health_pb2, health_pb2_grpc
        from grpc_reflection.v1alpha import reflection

        from compute.service.jobs import JobManager
        from compute.service.scans import Scans
        from compute.service.servicer import RockSupportServicer
        from compute.service.store import Store
        from rocksupport.v1 import service_pb2, service_pb2_grpc

        self.data_dir.mkdir(parents=True, exist_ok=True)
        self.store = Store(self.data_dir / "rocksupport.sqlite3")
        self.scans = Scans(self.data_dir, self.store, self.scan_roots, self.max_upload_bytes)
        self.manager = JobManager(self.data_dir, self.store, self.jobs_n, self.max_queued, self.cancel_grace_s,
                                  warm_up=self.warm_up)
        self.manager.start()  # worker processes exist before the server accepts calls
        interceptors = [_token_interceptor(self.token)] if self.token else []
        self.server = grpc.server(
            futures.ThreadPoolExecutor(max_workers=self.max_rpcs + 8, thread_name_prefix="rpc"),
            interceptors=interceptors, maximum_concurrent_rpcs=self.max_rpcs,
            options=[("grpc.max_receive_message_length", MAX_RECEIVE_BYTES),
                     ("grpc.max_send_message_length", MAX_SEND_BYTES),
                     ("grpc.so_reuseport", 0)])
        service_pb2_grpc.add_RockSupportServicer_to_server(RockSupportServicer(self.scans, self.manager), self.server)
        self.health = health.HealthServicer()
        health_pb2_grpc.add_HealthServicer_to_server(self.health, self.server)
        names = (service_pb2.DESCRIPTOR.services_by_name["RockSupport"].full_name,
                 health_pb2.DESCRIPTOR.services_by_name["Health"].full_name, reflection.SERVICE_NAME)
        reflection.enable_server_reflection(names, self.server)
        addr = f"[{self.host}]:{self.port}" if ":" in self.host else f"{self.host}:{self.port}"
        if self.tls:
            creds = grpc.ssl_server_credentials([(self.tls[1].read_bytes(), self.tls[0].read_bytes())])
            self.port = self.server.add_secure_port(addr, creds)
        else:
            self.port = self.server.add_insecure_port(addr)
        if not self.port:
            self.manager.shutdown("could not bind")
            raise OSError(f"cannot bind {addr}")
        self.server.start()
        for name in ("", SERVICE_NAME):
            self.health.set(name, health_pb2.HealthCheckResponse.SERVING)
        return self.port

    def stop(self, grace_s: float = 5.0, reason: str = "server shut down") -> None:
        if self.server is None or self._stopped.is_set():
            return
        self._stopped.set()
        self.health.enter_graceful_shutdown()
        # refuses new calls at once; in-flight ones (watchers waiting for the final events of
        # the jobs shutdown() fails) get grace_s, at least the workers' cancel grace and a margin
        grace_s = max(grace_s, self.cancel_grace_s + 2.0)
        done = self.server.stop(grace_s)
        self.manager.shutdown(reason)  # watchers receive the jobs' final events
        done.wait(grace_s + 1)
        self.store.close()

    def wait(self) -> None:
        self._stopped.wait()


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1; "
                   f"any other needs a token)")
    p.add_argument("--port", type=int, default=50051, help="port (0: any free port; see --port-file)")
    p.add_argument("--data-dir", default="data/service", help="scans, jobs and the SQLite job store")
    p.add_argument("--jobs", type=int, default=1, help="jobs run at once (worker processes)")
    p.add_argument("--max-queued", type=int, default=16, help="queued jobs before RESOURCE_EXHAUSTED")
    p.add_argument("--scan-root", action="append", default=[], metavar="DIR",
                   help="a folder whose files RegisterScan may name (repeatable)")
    p.add_argument("--max-upload-mb", type=float, default=8192, help="largest accepted upload, MiB")
    p.add_argument("--token", default=None, help=f"required bearer token (default: ${TOKEN_ENV})")
    p.add_argument("--tls-cert", default=None, help="PEM certificate chain (enables TLS)")
    p.add_argument("--tls-key", default=None, help="PEM private key")
    p.add_argument("--cancel-grace-s", type=float, default=3.0,
                   help="a cancelled job's worker is killed (and replaced) after this long")
    p.add_argument("--port-file", default=None, help="write the bound port here once serving")
    p.add_argument("--no-warm-up", dest="warm_up", action="store_false",
                   help="workers wait idle instead of warming up (the pipeline once on a small synthetic "
                        "section, ~15 s of one core each); a worker's first job then pays its start-up costs")


def main(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    token = args.token or os.environ.get(TOKEN_ENV) or None
    svc = Service(args.data_dir, args.host, args.port, jobs=args.jobs, max_queued=args.max_queued,
                  scan_roots=args.scan_root, max_upload_bytes=int(args.max_upload_mb * MiB), token=token,
                  tls_cert=args.tls_cert, tls_key=args.tls_key, cancel_grace_s=args.cancel_grace_s,
                  warm_up=args.warm_up)
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda s, f: stop.set())
    port = svc.start()
    if args.port_file:
        from compute.atomic import atomic_write_text

        atomic_write_text(args.port_file, f"{port}\n")
    print(f"rocksupport serve: listening on {args.host}:{port} ({'TLS' if svc.tls else 'plaintext'}"
          f"{', token required' if token else ''}); data dir {svc.data_dir}; {args.jobs} worker(s)", flush=True)
    while not stop.wait(1.0):
        pass
    print("rocksupport serve: shutting down", flush=True)
    svc.stop(reason="server shut down (signal)")
    print("rocksupport serve: stopped", flush=True)
    return 0


if __name__ == "__main__":
    from compute.cli import main as cli_main

    sys.exit(cli_main(["serve", *sys.argv[1:]]))
