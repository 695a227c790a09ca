"""Job manager: the queue, the worker pool, job state, progress history and watchers.

One pump thread owns the worker pool: it reads worker events, updates the in-memory jobs
and the SQLite store, dispatches queued jobs to idle workers, enforces cancellation (a
worker that does not stop within ``cancel_grace_s`` is killed and replaced) and replaces
workers that died. Watchers block on one condition variable and read the event history,
so a client can re-attach at any time and resume after the last event it saw.
"""
from __future__ import annotations

import collections
import logging
import multiprocessing as mp
import queue
import shutil
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from compute.service import errors as se
from compute.service.store import TERMINAL, JobRow, ScanRow, Store
from compute.service.worker import worker_main

log = logging.getLogger("rocksupport.service")
MAX_EVENTS = 20_000  # per job kept in memory for re-attaching watchers


@dataclass
class Job:
    row: JobRow
    scan_path: str
    events: list[dict] = field(default_factory=list)
    seq0: int = 0  # seq of events[0] - 1 (history trimmed)
    slot: int | None = None
    cancel_at: float | None = None
    stage_count: int = 0
    stage_index: int = -1


@dataclass
class Slot:
    proc: mp.Process
    tasks: object
    cancel: object
    state: str = "starting"  # starting | idle | busy
    job_id: str | None = None


class JobManager:
    def __init__(self, data_dir: Path, store: Store, concurrency: int = 1, max_queued: int = 16,
                 cancel_grace_s: float = 3.0, start_timeout_s: float = 120.0, warm_up: bool = True):
        self.store = store
        self.warm_up = warm_up  # workers warm themselves while idle (compute.warmup)
        self.jobs_dir = data_dir / "jobs"
        self.work_dir = self.jobs_dir / ".work"
        self.concurrency = max(1, int(concurrency))
        self.max_queued = max_queued
        self.cancel_grace_s = cancel_grace_s
        self.start_timeout_s = start_timeout_s
        self.cond = threading.Condition()
        self.jobs: dict[str, Job] = {}
        self.by_key: dict[int, str] = {}
        self.pending: collections.deque[str] = collections.deque()
        self.slots: list[Slot] = []
        self._mp = mp.get_context("spawn")
        self._events = self._mp.Queue()
        self._stop = threading.Event()
        self._stop_reason = ""
        self._pump: threading.Thread | None = None
        self._recover()

    # ---- start-up and recovery -------------------------------------------------------
    def _recover(self) -> None:
        shutil.rmtree(self.work_dir, ignore_errors=True)  # half-written folders of dead jobs
        self.work_dir.mkdir(parents=True, exist_ok=True)
        interrupted = set(self.store.mark_interrupted())
        for row in self.store.jobs():
            if row.job_id in interrupted:
                shutil.rmtree(self.jobs_dir / row.job_id, ignore_errors=True)
            scan = self.store.scan(row.scan_id)
            job = Job(row=row, scan_path=scan.path if scan else "")
            self._append(job, self._terminal_event(job))
            self.jobs[row.job_id] = job
            self.by_key[row.key] = row.job_id
        if interrupted:
            log.warning("marked %d interrupted job(s) failed: %s", len(interrupted), ", ".join(sorted(interrupted)))

    def start(self) -> None:
        """Spawn the workers (before the gRPC server starts) and wait until they are ready."""
        import os

        for i in range(self.concurrency):
            self.slots.append(self._spawn(i, os.getpid()))
        deadline = time.monotonic() + self.start_timeout_s
        ready = 0
        while ready < self.concurrency:
            left = deadline - time.monotonic()
            if left <= 0:
                raise RuntimeError(f"workers did not start within {self.start_timeout_s:.0f} s")
            try:
                kind, slot, _ = self._events.get(timeout=min(left, 1.0))
            except queue.Empty:
                continue
            if kind == "ready":
                self.slots[slot].state = "idle"
                ready += 1
        self._pump = threading.Thread(target=self._run_pump, name="job-pump", daemon=True)
        self._pump.start()

    def _spawn(self, i: int, parent_pid: int) -> Slot:
        tasks = self._mp.Queue()
        cancel = self._mp.Value("q", 0, lock=False)
        proc = self._mp.Process(target=worker_main, args=(i, tasks, self._events, cancel, parent_pid, self.warm_up),
                                name=f"rocksupport-worker-{i}", daemon=True)
        proc.start()
        return Slot(proc=proc, tasks=tasks, cancel=cancel)

    # ---- public API (called from gRPC handler threads) -------------------------------
    def submit(self, scan: ScanRow, options: dict, label: str = "") -> JobRow:
        with self.cond:
            if len(self.pending) >= self.max_queued:
                raise se.exhausted(f"too many queued jobs ({len(self.pending)}; limit {self.max_queued}); "
                                   "retry when some have finished")
            job_id = "j" + uuid.uuid4().hex[:16]
            row = self.store.add_job(job_id, scan.scan_id, options, label)
            job = Job(row=row, scan_path=scan.path)
            self.jobs[job_id] = job
            self.by_key[row.key] = job_id
            self._append(job, self._event(job, message="queued"))
            self.pending.append(job_id)
            if self._pump is not None and not self._stop.is_set():
                self._dispatch()  # an idle worker starts now, not at the pump's next turn
            self.cond.notify_all()
        return row

    def get(self, job_id: str) -> Job:
        job = self.jobs.get(job_id)
        if job is None:
            raise se.not_found(f"unknown job id {job_id!r}")
        return job

    def list(self) -> list[JobRow]:
        with self.cond:
            return [j.row for j in self.jobs.values()]

    def cancel(self, job_id: str) -> JobRow:
        with self.cond:
            job = self.get(job_id)
            st = job.row.state
            if st in TERMINAL:
                return job.row
            if st == "QUEUED" and job_id in self.pending:
                self.pending.remove(job_id)
                self._finish(job, "CANCELLED", error="cancelled before it started")
            elif job.slot is not None and job.cancel_at is None:
                self.slots[job.slot].cancel.value = job.row.key
                job.cancel_at = time.monotonic()
                self._append(job, self._event(job, message="cancelling"))
            self.cond.notify_all()
            return job.row

    def watch(self, job_id: str, after_seq: int = 0, is_active=lambda: True, poll_s: float = 0.5):
        """Yield event dicts with seq > after_seq until the job's terminal event.

        During shutdown every unfinished job still gets its terminal event (``shutdown``
        fails it with the reason), so watchers wait for that, bounded by the cancel grace.
        """
        seq = max(0, int(after_seq))
        give_up = None
        while True:
            with self.cond:
                job = self.get(job_id)
                while job.seq0 + len(job.events) <= seq and is_active():
                    if self._stop.is_set():
                        give_up = give_up or time.monotonic() + self.cancel_grace_s + 5.0
                        if time.monotonic() > give_up:
                            return
                    self.cond.wait(poll_s)
                start = max(seq - job.seq0, 0)
                batch = job.events[start:]
            if not is_active():
                return
            for ev in batch:
                seq = ev["seq"]
                yield ev
                if ev["state"] in TERMINAL:
                    return

    def shutdown(self, reason: str = "server shutting down") -> None:
        """Stop dispatching, cancel running jobs (marked FAILED with ``reason``), stop workers."""
        with self.cond:
            self._stop_reason = reason
            self._stop.set()
            for job_id in list(self.pending):
                self._finish(self.jobs[job_id], "FAILED", error=f"{reason} before the job started")
            self.pending.clear()
            for i, s in enumerate(self.slots):
                if s.job_id:
                    s.cancel.value = self.jobs[s.job_id].row.key
            self.cond.notify_all()
        if self._pump is not None:
            self._pump.join(timeout=5)
        deadline = time.monotonic() + self.cancel_grace_s
        for s in self.slots:
            while s.job_id and s.proc.is_alive() and time.monotonic() < deadline:
                self._drain(0.1)
        with self.cond:
            for s in self.slots:
                if s.job_id:
                    self._finish(self.jobs[s.job_id], "FAILED", error=reason + " while the job was running")
                    s.job_id = None
        for s in self.slots:
            if s.proc.is_alive():
                try:
                    s.tasks.put(None)
                except (OSError, ValueError):
                    pass
        for s in self.slots:
            s.proc.join(timeout=2)
            if s.proc.is_alive():
                s.proc.kill()
                s.proc.join(timeout=2)
        shutil.rmtree(self.work_dir, ignore_errors=True)

    # ---- pump ------------------------------------------------------------------------
    def _run_pump(self) -> None:
        while not self._stop.is_set():
            try:
                self._drain(0.2)
                self._supervise()
                self._dispatch()
            except Exception:  # never let the pump die silently
                log.exception("job pump error")

    def _drain(self, timeout: float) -> None:
        try:
            ev = self._events.get(timeout=timeout)
        except queue.Empty:
            return
        while True:
            self._handle(*ev)
            try:
                ev = self._events.get_nowait()
            except queue.Empty:
                return

    def _handle(self, kind: str, ident: int, data: dict) -> None:
        with self.cond:
            if kind == "ready":
                self.slots[ident].state = "idle"
            elif kind == "idle":
                s = self.slots[ident]
                s.state, s.job_id = "idle", None
            elif kind == "warm":  # the worker's warm-up (compute.warmup) ended; its state is unchanged
                t = data.get("seconds")
                log.info("worker %d %s", ident, f"warmed up in {t:.1f} s" if t else
                         "dropped its warm-up (a job arrived, or the warm-up failed: see its stderr)")
            else:
                job = self.jobs.get(self.by_key.get(ident, ""))
                if job is None or job.row.state in TERMINAL:
                    return
                if kind == "started":
                    job.stage_count = data["stage_count"]
                    job.row.state, job.row.started = "RUNNING", time.time()
                    self.store.update_job(job.row.job_id, state="RUNNING", started=job.row.started)
                    self._append(job, self._event(job, message="started"))
                elif kind == "progress":
                    self._progress(job, data)
                elif kind == "done":
                    job.row.timings, job.row.artifacts = data["timings"], data["artifacts"]
                    self._finish(job, "DONE", progress=1.0, message="done")
                elif kind == "cancelled":
                    job.row.timings = data["timings"]
                    if job.cancel_at is None and self._stop.is_set():  # stopped by shutdown()
                        self._finish(job, "FAILED", error=self._stop_reason + " while the job was running")
                    else:
                        self._finish(job, "CANCELLED", error="cancelled by request")
                elif kind == "failed":
                    job.row.timings = data["timings"]
                    self._finish(job, "FAILED", error=data["error"])
            self.cond.notify_all()

    def _progress(self, job: Job, d: dict) -> None:
        r = job.row
        new_stage = d["stage"] != r.stage
        r.stage, r.fraction, r.message, r.timings = d["stage"], d["fraction"], d["message"], d["timings"]
        job.stage_index, job.stage_count = d["stage_index"], d["stage_count"]
        if job.stage_count:
            r.progress = (max(job.stage_index, 0) + r.fraction) / job.stage_count
        if new_stage:
            self.store.update_job(r.job_id, stage=r.stage, progress=r.progress, timings=r.timings)
        self._append(job, self._event(job, message=r.message))

    def _finish(self, job: Job, state: str, error: str = "", progress: float | None = None,
                message: str = "") -> None:
        r = job.row
        r.state, r.error, r.finished = state, error, time.time()
        r.message = message or state.lower()
        if progress is not None:
            r.progress, r.fraction = progress, 1.0
        job.slot, job.cancel_at = None, None  # the worker's "idle" event frees its slot
        self.store.update_job(r.job_id, state=state, error=error, finished=r.finished, stage=r.stage,
                              progress=r.progress, message=r.message, timings=r.timings,
                              artifacts=r.artifacts)
        self._append(job, self._terminal_event(job))

    def _supervise(self) -> None:
        """Replace dead workers; kill workers that ignore a cancel past the grace period."""
        import os

        with self.cond:
            for i, s in enumerate(self.slots):
                job = self.jobs.get(s.job_id) if s.job_id else None
                late = job is not None and job.cancel_at is not None and \
                    time.monotonic() - job.cancel_at > self.cancel_grace_s
                if late:
                    s.proc.kill()
                    s.proc.join(timeout=2)
                if s.proc.is_alive():
                    continue
                if job is not None and job.row.state not in TERMINAL:
                    shutil.rmtree(self.work_dir / job.row.job_id, ignore_errors=True)
                    if late:
                        self._finish(job, "CANCELLED", error="cancelled by request (worker stopped)")
                    else:
                        self._finish(job, "FAILED",
                                     error=f"worker process died (exit code {s.proc.exitcode}) during "
                                           f"stage {job.row.stage or 'start-up'!r}")
                log.warning("worker %d exited (code %s); starting a replacement", i, s.proc.exitcode)
                self.slots[i] = self._spawn(i, os.getpid())
            self.cond.notify_all()

    def _dispatch(self) -> None:
        with self.cond:
            for i, s in enumerate(self.slots):
                if not self.pending:
                    return
                if s.state != "idle" or s.job_id is not None:
                    continue
                job = self.jobs[self.pending.popleft()]
                s.state, s.job_id, job.slot = "busy", job.row.job_id, i
                s.tasks.put({"key": job.row.key, "job_id": job.row.job_id, "scan_path": job.scan_path,
                             "options": job.row.options,
                             "work_dir": str(self.work_dir / job.row.job_id),
                             "final_dir": str(self.jobs_dir / job.row.job_id)})

    # ---- events ----------------------------------------------------------------------
    def _event(self, job: Job, message: str = "") -> dict:
        r = job.row
        return {"state": r.state, "stage": r.stage, "stage_index": job.stage_index,
                "stage_count": job.stage_count, "fraction": r.fraction, "progress": r.progress,
                "message": message, "timings": dict(r.timings), "time": time.time(), "error": r.error}

    def _terminal_event(self, job: Job) -> dict:
        return self._event(job, message=job.row.message or job.row.state.lower())

    def _append(self, job: Job, ev: dict) -> None:
        ev["seq"] = job.seq0 + len(job.events) + 1
        job.events.append(ev)
        if len(job.events) > MAX_EVENTS:
            drop = len(job.events) - MAX_EVENTS
            del job.events[:drop]
            job.seq0 += drop
