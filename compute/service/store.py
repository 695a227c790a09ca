"""SQLite record of scans and jobs in the service's data dir (``rocksupport.sqlite3``).

One connection shared by the server's threads behind a lock; WAL journal, so a server
killed at any moment leaves a consistent database. On open, jobs left QUEUED or RUNNING by
a previous server process are marked FAILED with the reason (they were interrupted).
"""
from __future__ import annotations

import json
import sqlite3
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

TERMINAL = ("DONE", "FAILED", "CANCELLED")
INTERRUPTED = "interrupted: the server stopped before this job finished"

_SCHEMA = """
CREATE TABLE IF NOT EXISTS scans (
  scan_id TEXT PRIMARY KEY, sha256 TEXT NOT NULL, file_name TEXT NOT NULL, format TEXT NOT NULL,
  size_bytes INTEGER NOT NULL, path TEXT NOT NULL, origin TEXT NOT NULL, created REAL NOT NULL);
CREATE INDEX IF NOT EXISTS scans_sha ON scans(sha256);
CREATE TABLE IF NOT EXISTS jobs (
  key INTEGER PRIMARY KEY AUTOINCREMENT, job_id TEXT UNIQUE NOT NULL, scan_id TEXT NOT NULL,
  label TEXT NOT NULL DEFAULT '', options TEXT NOT NULL, state TEXT NOT NULL,
  stage TEXT NOT NULL DEFAULT '', fraction REAL NOT NULL DEFAULT 0, progress REAL NOT NULL DEFAULT 0,
  message TEXT NOT NULL DEFAULT '', error TEXT NOT NULL DEFAULT '', created REAL NOT NULL,
  started REAL NOT NULL DEFAULT 0, finished REAL NOT NULL DEFAULT 0,
  timings TEXT NOT NULL DEFAULT '{}', artifacts TEXT NOT NULL DEFAULT '[]');
"""


@dataclass
class ScanRow:
    scan_id: str
    sha256: str
    file_name: str
    format: str
    size_bytes: int
    path: str
    origin: str
    created: float


@dataclass
class JobRow:
    key: int
    job_id: str
    scan_id: str
    label: str
    options: dict
    state: str
    stage: str = ""
    fraction: float = 0.0
    progress: float = 0.0
    message: str = ""
    error: str = ""
    created: float = 0.0
    started: float = 0.0
    finished: float = 0.0
    timings: dict = field(default_factory=dict)
    artifacts: list = field(default_factory=list)  # [{name, size_bytes, sha256}]


class Store:
    def __init__(self, path: Path):
        self.path = Path(path)
        self._lock = threading.Lock()
        self._db = sqlite3.connect(str(self.path), check_same_thread=False, isolation_level=None)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=NORMAL")
        self._db.executescript(_SCHEMA)

    def close(self) -> None:
        with self._lock:
            self._db.close()

    def _exec(self, sql: str, args=()) -> list[tuple]:
        with self._lock:
            return self._db.execute(sql, args).fetchall()

    # ---- scans -----------------------------------------------------------------------
    def add_scan(self, s: ScanRow) -> None:
        self._exec("INSERT INTO scans VALUES (?,?,?,?,?,?,?,?)",
                   (s.scan_id, s.sha256, s.file_name, s.format, s.size_bytes, s.path, s.origin, s.created))

    def scan(self, scan_id: str) -> ScanRow | None:
        rows = self._exec("SELECT * FROM scans WHERE scan_id=?", (scan_id,))
        return ScanRow(*rows[0]) if rows else None

    def scan_by_sha(self, sha256: str, origin: str | None = None, path: str | None = None) -> ScanRow | None:
        sql, args = "SELECT * FROM scans WHERE sha256=?", [sha256]
        if origin is not None:
            sql, args = sql + " AND origin=?", args + [origin]
        if path is not None:
            sql, args = sql + " AND path=?", args + [path]
        rows = self._exec(sql + " ORDER BY created LIMIT 1", args)
        return ScanRow(*rows[0]) if rows else None

    # ---- jobs ------------------------------------------------------------------------
    def add_job(self, job_id: str, scan_id: str, options: dict, label: str) -> JobRow:
        now = time.time()
        with self._lock:
            cur = self._db.execute(
                "INSERT INTO jobs (job_id, scan_id, label, options, state, created) VALUES (?,?,?,?,?,?)",
                (job_id, scan_id, label, json.dumps(options), "QUEUED", now))
            key = cur.lastrowid
        return JobRow(key=key, job_id=job_id, scan_id=scan_id, label=label, options=options,
                      state="QUEUED", created=now)

    def update_job(self, job_id: str, **values) -> None:
        for k in ("timings", "artifacts"):
            if k in values:
                values[k] = json.dumps(values[k])
        cols = ", ".join(f"{k}=?" for k in values)
        self._exec(f"UPDATE jobs SET {cols} WHERE job_id=?", (*values.values(), job_id))

    def _job(self, row: tuple) -> JobRow:
        r = list(row)
        names = [c for c in JobRow.__dataclass_fields__]
        d = dict(zip(names, r))
        d["options"] = json.loads(d["options"])
        d["timings"] = json.loads(d["timings"])
        d["artifacts"] = json.loads(d["artifacts"])
        return JobRow(**d)

    _COLS = ("key, job_id, scan_id, label, options, state, stage, fraction, progress, message, error, "
             "created, started, finished, timings, artifacts")

    def job(self, job_id: str) -> JobRow | None:
        rows = self._exec(f"SELECT {self._COLS} FROM jobs WHERE job_id=?", (job_id,))
        return self._job(rows[0]) if rows else None

    def jobs(self) -> list[JobRow]:
        return [self._job(r) for r in self._exec(f"SELECT {self._COLS} FROM jobs ORDER BY key")]

    def mark_interrupted(self) -> list[str]:
        """Jobs a previous server left unfinished -> FAILED with the reason; their ids."""
        rows = self._exec("SELECT job_id FROM jobs WHERE state NOT IN (?,?,?)", TERMINAL)
        now = time.time()
        for (job_id,) in rows:
            self.update_job(job_id, state="FAILED", error=INTERRUPTED, finished=now)
        return [r[0] for r in rows]

    def integrity_ok(self) -> bool:
        return self._exec("PRAGMA integrity_check")[0][0] == "ok"
