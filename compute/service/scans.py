"""Scans on the server: chunked uploads (verified, atomic, deduplicated) and registration
of files already on the server under configured roots.

Layout under the data dir: ``scans/.incoming/*.part`` while receiving, then
``scans/<sha256>/scan.<ext>`` (renamed into place only after the hash matched).
"""
from __future__ import annotations

import hashlib
import os
import re
import time
import uuid
from pathlib import Path
from typing import Iterable

import grpc

from compute.atomic import sha256_file
from compute.errors import InputError
from compute.service import errors as se
from compute.service import sniff
from compute.service.store import ScanRow, Store

_HEX64 = re.compile(r"^[0-9a-f]{64}$")


def upload_id(sha256: str) -> str:
    """The scan id of uploaded bytes: a function of their hash, so a client can ask for it."""
    return f"u{sha256[:24]}"




class Scans:
    def __init__(self, data_dir: Path, store: Store, roots: list[Path], max_upload_bytes: int):
        self.dir = data_dir / "scans"
        self.incoming = self.dir / ".incoming"
        self.incoming.mkdir(parents=True, exist_ok=True)
        for stale in self.incoming.glob("*.part"):  # a previous server died mid-upload
            stale.unlink()
        self.store = store
        self.roots = [Path(r).resolve() for r in roots]
        self.max_upload_bytes = max_upload_bytes

    def get(self, scan_id: str) -> ScanRow:
        row = self.store.scan(scan_id)
        if row is None:
            raise se.not_found(f"unknown scan id {scan_id!r}")
        if not Path(row.path).is_file():
            raise se.precondition(f"scan {scan_id}: its file {row.path} is gone")
        return row

    # ---- upload ----------------------------------------------------------------------
    def upload(self, requests: Iterable, is_active=lambda: True) -> tuple[ScanRow, bool]:
        """Consume an UploadScan stream -> (scan row, deduplicated)."""
        it = iter(requests)
        first = next(it, None)
        if first is None or first.WhichOneof("part") != "header":
            raise se.invalid("UploadScan: the first message must be the header (file_name, format, sha256)")
        hdr = first.header
        file_name = Path(hdr.file_name.replace("\\", "/")).name
        if not file_name or file_name in (".", ".."):
            raise se.invalid(f"UploadScan: header.file_name {hdr.file_name!r} is not a file name")
        want = hdr.sha256.lower()
        if not _HEX64.match(want):
            raise se.invalid(f"UploadScan: header.sha256 {hdr.sha256!r} is not a 64-digit hex digest")
        try:
            fmt = sniff.detect_format(file_name, hdr.format)
        except InputError as e:
            raise se.invalid(str(e)) from None
        if hdr.size_bytes > self.max_upload_bytes:
            raise se.exhausted(f"UploadScan: {file_name} is {hdr.size_bytes} bytes, over the server's "
                               f"upload limit of {self.max_upload_bytes} bytes")
        part = self.incoming / f"{uuid.uuid4().hex}.part"
        h, n = hashlib.sha256(), 0
        try:
            with open(part, "wb") as f:
                for req in it:
                    if req.WhichOneof("part") != "chunk":
                        raise se.invalid("UploadScan: a second header arrived after data")
                    c = req.chunk
                    if c.offset != n:
                        raise se.invalid(f"UploadScan: chunk at offset {c.offset}, expected {n} "
                                         "(chunks missing or out of order)")
                    n += len(c.data)
                    if n > self.max_upload_bytes:
                        raise se.exhausted(f"UploadScan: {file_name} exceeds the server's upload limit "
                                           f"of {self.max_upload_bytes} bytes")
                    h.update(c.data)
                    f.write(c.data)
                if not is_active():
                    raise se.ServiceError(grpc.StatusCode.CANCELLED, "upload cancelled")
                f.flush()
                os.fsync(f.fileno())
            if hdr.size_bytes and n != hdr.size_bytes:
                raise se.invalid(f"UploadScan: received {n} bytes, header.size_bytes says {hdr.size_bytes}")
            got = h.hexdigest()
            if got != want:
                raise se.invalid(f"UploadScan: sha256 mismatch for {file_name}: header {want}, "
                                 f"received bytes {got} (corrupted or incomplete upload)")
            try:
                sniff.probe(part, fmt, file_name)
            except InputError as e:
                raise se.invalid(str(e)) from None
            existing = self.store.scan_by_sha(got, origin="uploaded")
            if existing is not None and Path(existing.path).is_file():
                return existing, True
            target_dir = self.dir / got
            target_dir.mkdir(exist_ok=True)
            target = target_dir / f"scan.{sniff.EXTENSIONS.get(fmt, fmt)}"
            os.replace(part, target)
            _fsync_dir(target_dir)
            row = ScanRow(scan_id=upload_id(got), sha256=got, file_name=file_name, format=fmt,
                          size_bytes=n, path=str(target), origin="uploaded", created=time.time())
            if existing is not None:  # its file vanished: re-point the old record's id
                row.scan_id = existing.scan_id
                self.store._exec("DELETE FROM scans WHERE scan_id=?", (existing.scan_id,))
            self.store.add_scan(row)
            return row, False
        finally:
            if part.exists():
                part.unlink()

    # ---- register --------------------------------------------------------------------
    def register(self, path_str: str, fmt: str = "") -> tuple[ScanRow, bool]:
        if not self.roots:
            raise se.denied("RegisterScan: this server has no scan roots configured (--scan-root)")
        if not path_str or "\0" in path_str:
            raise se.invalid("RegisterScan: empty path")
        path = Path(path_str)
        if not path.is_absolute():
            path = self.roots[0] / path
        real = Path(os.path.realpath(path))  # resolves '..' and symlinks before the check
        if not any(real == r or real.is_relative_to(r) for r in self.roots):
            raise se.denied(f"RegisterScan: {path_str} is outside the server's scan roots")
        if not real.is_file():
            raise se.not_found(f"RegisterScan: no such file {path_str}")
        try:
            fmt = sniff.detect_format(real.name, fmt)
            sniff.probe(real, fmt, path_str)
        except InputError as e:
            raise se.invalid(str(e)) from None
        sha = sha256_file(real)
        existing = self.store.scan_by_sha(sha, origin="registered", path=str(real))
        if existing is not None:
            return existing, True
        sid = "r" + hashlib.sha256(f"{sha}:{real}".encode()).hexdigest()[:24]
        row = ScanRow(scan_id=sid, sha256=sha, file_name=real.name, format=fmt,
                      size_bytes=real.stat().st_size, path=str(real), origin="registered",
                      created=time.time())
        self.store.add_scan(row)
        return row, False


def _fsync_dir(d: Path) -> None:
    fd = os.open(d, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
