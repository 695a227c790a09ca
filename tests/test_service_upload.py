"""Service, scans side: chunked upload (>= 100 MB), dedup, corruption, limits, bad inputs,
scan roots, unknown ids, deadlines, reflection, health, token and TLS. A real server runs
in a subprocess on 127.0.0.1, port 0."""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import grpc
import numpy as np
import pytest

from compute.plyio import write_ply
from compute.service.client import Client, ServiceError
from compute.service.testing import ServerProcess, serving
from rocksupport.v1 import service_pb2 as spb

MiB = 1 << 20


def _ply(path: Path, n: int = 2000, seed: int = 0) -> Path:
    rng = np.random.default_rng(seed)
    xyz = rng.uniform(0, 4, (n, 3)) + [402300.0, 7005100.0, -1240.0]
    write_ply(path, {"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2],
                     "intensity": rng.uniform(0, 1, n).astype(np.float32)})
    return path


def _junk_ply(path: Path, size_mib: int) -> Path:
    """A PLY header over random bytes (4 doubles a vertex): upload payload, never run."""
    n = size_mib * MiB // 32
    hdr = (f"ply\nformat binary_little_endian 1.0\nelement vertex {n}\nproperty double x\n"
           "property double y\nproperty double z\nproperty double intensity\nend_header\n").encode()
    rng = np.random.default_rng(1)
    with open(path, "wb") as f:
        f.write(hdr)
        for _ in range(size_mib):
            f.write(rng.bytes(MiB))
    return path


def _stored_files(data: Path) -> list[str]:
    return sorted(str(p.relative_to(data)) for p in (data / "scans").rglob("*") if p.is_file())


def _code(call) -> grpc.StatusCode:
    with pytest.raises(ServiceError) as e:
        call()
    return e.value.code


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    base = tmp_path_factory.mktemp("svc_upload")
    roots = base / "roots"
    (roots / "sub").mkdir(parents=True)
    (base / "outside").mkdir()
    _ply(roots / "sub" / "good.ply")
    _ply(base / "outside" / "secret.ply", seed=2)
    os.symlink(base / "outside" / "secret.ply", roots / "link.ply")
    (roots / "garbage.ply").write_bytes(os.urandom(5000))
    srv = ServerProcess(base / "data", "--scan-root", str(roots), "--max-upload-mb", "120", jobs=1)
    with serving(srv) as (srv, client):
        yield {"base": base, "roots": roots, "srv": srv, "c": client, "data": base / "data"}
    shutil.rmtree(base, ignore_errors=True)


def test_health_serving_and_reflection_discovery(env):
    from google.protobuf.descriptor_pool import DescriptorPool
    from grpc_reflection.v1alpha.proto_reflection_descriptor_database import ProtoReflectionDescriptorDatabase

    c = env["c"]
    assert c.health() == "SERVING"
    assert c.health("rocksupport.v1.RockSupport") == "SERVING"
    db = ProtoReflectionDescriptorDatabase(c.channel)
    services = db.get_services()
    assert "rocksupport.v1.RockSupport" in services and "grpc.health.v1.Health" in services
    pool = DescriptorPool(db)
    svc = pool.FindServiceByName("rocksupport.v1.RockSupport")
    methods = {m.name: m for m in svc.methods}
    assert {"UploadScan", "SubmitJob", "WatchJob", "CancelJob", "GetResult", "FetchArtifact",
            "EvaluateLayout", "RegisterScan"} <= set(methods)
    assert methods["WatchJob"].server_streaming and methods["UploadScan"].client_streaming
    result = pool.FindMessageTypeByName("rocksupport.v1.Result")
    assert {"sets", "planes", "bolts", "assessment"} <= set(result.fields_by_name)


def test_upload_100mb_chunked_then_dedup(env, tmp_path):
    c, data = env["c"], env["data"]
    path = _junk_ply(tmp_path / "big.ply", 100)
    size = path.stat().st_size
    assert size >= 100 * MiB
    sha = hashlib.sha256(path.read_bytes()).hexdigest()
    chunks = []
    t0 = time.perf_counter()
    info = c.upload(path, sha256=sha, progress=lambda sent, total: chunks.append(sent))
    dt = time.perf_counter() - t0
    print(f"\nupload {size / 1e6:.1f} MB in {dt:.2f} s = {size / 1e6 / dt:.0f} MB/s ({len(chunks)} chunks)")
    assert len(chunks) == -(-size // MiB) and chunks[-1] == size
    assert info.sha256 == sha and info.size_bytes == size and not info.deduplicated
    stored = data / "scans" / sha / "scan.ply"
    assert stored.stat().st_size == size
    assert hashlib.sha256(stored.read_bytes()).hexdigest() == sha
    before = _stored_files(data)
    again = c.upload(path, sha256=sha, reuse=False)  # all bytes sent again: the server deduplicates
    assert again.scan_id == info.scan_id and again.deduplicated
    assert _stored_files(data) == before  # nothing stored twice, no leftovers
    calls = []
    quick = c.upload(path, sha256=sha, progress=lambda sent, total: calls.append(sent))
    assert quick.scan_id == info.scan_id and quick.deduplicated and calls == [size]  # nothing sent
    assert _stored_files(data) == before
    assert c._call("GetScan", spb.ScanRef(scan_id=info.scan_id)).sha256 == sha
    shutil.rmtree(stored.parent)  # keep the data dir small for later tests


def test_corrupted_chunk_is_rejected_and_nothing_stored(env, tmp_path):
    c, data = env["c"], env["data"]
    path = _ply(tmp_path / "scan.ply", n=200_000)
    raw = path.read_bytes()
    sha = hashlib.sha256(raw).hexdigest()
    before = _stored_files(data)

    def requests(flip_at: int):
        yield spb.UploadScanRequest(header=spb.UploadHeader(file_name="scan.ply", sha256=sha, size_bytes=len(raw)))
        for off in range(0, len(raw), MiB):
            block = bytearray(raw[off:off + MiB])
            if off == flip_at:
                block[100] ^= 0xFF
            yield spb.UploadScanRequest(chunk=spb.UploadChunk(offset=off, data=bytes(block)))

    e = _code_and_msg(lambda: c._call("UploadScan", requests(2 * MiB)))
    assert e[0] == grpc.StatusCode.INVALID_ARGUMENT and "sha256 mismatch" in e[1]
    assert _stored_files(data) == before
    assert _code(lambda: c._call("GetScan", spb.ScanRef(scan_id=f"u{sha[:24]}"))) == grpc.StatusCode.NOT_FOUND

    def out_of_order():
        reqs = list(requests(-1))
        yield reqs[0]
        yield from reqs[2:]  # first chunk missing

    e = _code_and_msg(lambda: c._call("UploadScan", out_of_order()))
    assert e[0] == grpc.StatusCode.INVALID_ARGUMENT and "offset" in e[1]
    assert _stored_files(data) == before
    info = c._call("UploadScan", requests(-1))  # the intact stream is accepted
    assert info.sha256 == sha


def _code_and_msg(call):
    with pytest.raises(ServiceError) as e:
        call()
    return e.value.code, e.value.details


def test_upload_over_the_limit_is_resource_exhausted(env):
    c, data = env["c"], env["data"]
    before = _stored_files(data)
    hdr = spb.UploadHeader(file_name="huge.ply", sha256="0" * 64, size_bytes=121 * MiB)
    e = _code_and_msg(lambda: c._call("UploadScan", iter([spb.UploadScanRequest(header=hdr)])))
    assert e[0] == grpc.StatusCode.RESOURCE_EXHAUSTED and "limit" in e[1]
    block = b"\x01" * MiB

    def undeclared():  # no size in the header: the server stops it once past the limit
        yield spb.UploadScanRequest(header=spb.UploadHeader(file_name="huge.ply", sha256="0" * 64))
        for i in range(125):
            yield spb.UploadScanRequest(chunk=spb.UploadChunk(offset=i * MiB, data=block))

    assert _code(lambda: c._call("UploadScan", undeclared())) == grpc.StatusCode.RESOURCE_EXHAUSTED
    assert _stored_files(data) == before


@pytest.mark.parametrize("name,payload,word", [
    ("junk.ply", os.urandom(4096), "not a PLY"),
    ("junk.xyz", os.urandom(4096), "x y z"),
    ("junk.las", os.urandom(4096), "LAS"),
    ("words.txt", b"hello world\nthis is not a scan\n", "x y z"),
    ("empty.ply", b"", "empty"),
    ("novert.ply", b"ply\nformat binary_little_endian 1.0\nelement vertex 0\nproperty double x\nend_header\n",
     "empty"),
    ("short.ply", b"ply\nformat binary_little_endian 1.0\nelement vertex 1000\nproperty double x\n"
                  b"property double y\nproperty double z\nend_header\n" + b"\0" * 800, "truncated"),
    ("scan.docx", b"PK\x03\x04", "unsupported"),
])
def test_bad_scans_are_invalid_argument(env, tmp_path, name, payload, word):
    c, data = env["c"], env["data"]
    before = _stored_files(data)
    p = tmp_path / name
    p.write_bytes(payload)
    code, msg = _code_and_msg(lambda: c.upload(p))
    assert code == grpc.StatusCode.INVALID_ARGUMENT and word in msg and name in msg
    assert _stored_files(data) == before


def test_register_scan_only_inside_roots(env):
    c, roots, base = env["c"], env["roots"], env["base"]
    info = c.register(str(roots / "sub" / "good.ply"))
    assert info.origin == "registered" and info.file_name == "good.ply"
    assert c.register("sub/good.ply").scan_id == info.scan_id  # relative to the first root; deduplicated
    denied = grpc.StatusCode.PERMISSION_DENIED
    assert _code(lambda: c.register(str(base / "outside" / "secret.ply"))) == denied
    assert _code(lambda: c.register(str(roots / ".." / "outside" / "secret.ply"))) == denied
    assert _code(lambda: c.register("../outside/secret.ply")) == denied
    assert _code(lambda: c.register(str(roots / "link.ply"))) == denied  # symlink out of the root
    assert _code(lambda: c.register("/etc/passwd")) == denied
    assert _code(lambda: c.register(str(roots / "sub" / "missing.ply"))) == grpc.StatusCode.NOT_FOUND
    assert _code(lambda: c.register(str(roots / "garbage.ply"))) == grpc.StatusCode.INVALID_ARGUMENT


def test_unknown_ids_are_not_found(env):
    c = env["c"]
    nf = grpc.StatusCode.NOT_FOUND
    assert _code(lambda: c.submit("u" + "0" * 24)) == nf
    assert _code(lambda: c.job("jdoesnotexist")) == nf
    assert _code(lambda: c.cancel("jdoesnotexist")) == nf
    assert _code(lambda: c.result("jdoesnotexist")) == nf
    assert _code(lambda: c.artifacts("jdoesnotexist")) == nf
    assert _code(lambda: list(c.watch("jdoesnotexist"))) == nf
    assert _code(lambda: c.fetch("jdoesnotexist", "results.json", env["base"] / "x")) == nf
    assert not (env["base"] / "x").exists()
    assert _code(lambda: c.evaluate_layout("jdoesnotexist", [])) == nf


def test_bad_options_are_invalid_argument_and_create_no_job(env, tmp_path):
    c = env["c"]
    scan = c.upload(_ply(tmp_path / "opt.ply", seed=5))
    n_jobs = len(c.jobs())
    for opts, word in [({"voxel": {"size_m": 5.0}}, "voxel.size_m"), ({"outliers": {"k": 0}}, "outliers.k"),
                       ({"assessment": {"cone_half_angle_deg": 120.0}}, "cone_half_angle_deg"),
                       ({"nosuchstage": {"x": 1}}, "nosuchstage"), ({"voxel": {"bogus": 1}}, "voxel.bogus"),
                       ({"outliers": {"k": "six"}}, "outliers.k")]:
        code, msg = _code_and_msg(lambda: c.submit(scan.scan_id, opts))
        assert code == grpc.StatusCode.INVALID_ARGUMENT and word in msg, (opts, msg)
    bad_key = spb.SubmitJobRequest(scan_id=scan.scan_id, options={"size_m": spb.OptionValue(double_value=1.0)})
    assert _code(lambda: c._call("SubmitJob", bad_key)) == grpc.StatusCode.INVALID_ARGUMENT
    assert len(c.jobs()) == n_jobs


def test_deadline_on_a_stalled_upload_leaves_nothing(env):
    c, data = env["c"], env["data"]
    before = _stored_files(data)

    def stalled():
        yield spb.UploadScanRequest(header=spb.UploadHeader(file_name="slow.ply", sha256="0" * 64))
        yield spb.UploadScanRequest(chunk=spb.UploadChunk(offset=0, data=b"ply\n" + b"\0" * 1000))
        time.sleep(3)

    t0 = time.perf_counter()
    assert _code(lambda: c._call("UploadScan", stalled(), timeout=1.0)) == grpc.StatusCode.DEADLINE_EXCEEDED
    assert time.perf_counter() - t0 < 2.5
    deadline = time.monotonic() + 5
    while list((data / "scans" / ".incoming").iterdir()) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert _stored_files(data) == before
    assert c.health() == "SERVING"


def test_non_loopback_bind_requires_a_token(tmp_path):
    r = subprocess.run([sys.executable, "-m", "compute.cli", "serve", "--host", "0.0.0.0", "--port", "0",
                        "--data-dir", str(tmp_path / "d")], capture_output=True, text=True, timeout=60,
                       env={k: v for k, v in os.environ.items() if k != "ROCKSUPPORT_TOKEN"})
    assert r.returncode == 2 and "token" in r.stderr and "Traceback" not in r.stderr


def _self_signed(tmp: Path) -> tuple[Path, Path] | None:
    if shutil.which("openssl") is None:
        return None
    cert, key = tmp / "cert.pem", tmp / "key.pem"
    r = subprocess.run(["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "1",
                        "-subj", "/CN=localhost", "-addext", "subjectAltName=IP:127.0.0.1,DNS:localhost",
                        "-keyout", str(key), "-out", str(cert)], capture_output=True, timeout=60)
    return (cert, key) if r.returncode == 0 else None


def test_token_checked_on_every_call_and_tls(tmp_path):
    tls = _self_signed(tmp_path)
    args = ["--tls-cert", str(tls[0]), "--tls-key", str(tls[1])] if tls else []
    with ServerProcess(tmp_path / "data", *args, host="0.0.0.0", env={"ROCKSUPPORT_TOKEN": "s3cret"}) as srv:
        ca = tls[0] if tls else None
        good = Client(srv.target, token="s3cret", tls_ca=ca)
        good.wait_ready()
        unauth = grpc.StatusCode.UNAUTHENTICATED
        for c in (Client(srv.target, tls_ca=ca), Client(srv.target, token="wrong", tls_ca=ca)):
            assert _code(c.health) == unauth
            assert _code(lambda: c.jobs()) == unauth
            assert _code(lambda: c.upload(_ply(tmp_path / "t.ply"))) == unauth
            assert _code(lambda: list(c.watch("jx"))) == unauth
            c.close()
        assert good.health() == "SERVING" and good.jobs() == []
        assert _code(lambda: good.job("jx")) == grpc.StatusCode.NOT_FOUND  # past the token check
        if tls:  # a plaintext client cannot talk to the TLS port
            plain = Client(srv.target, token="s3cret", timeout_s=3)
            assert _code(plain.health) == grpc.StatusCode.UNAVAILABLE
            plain.close()
        good.close()
